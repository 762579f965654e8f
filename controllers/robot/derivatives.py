"""Zero-phase smoothing and differentiation of sampled signals: a Gaussian kernel and its derivatives.

The filtered signal, velocity and acceleration at sample ``k`` are

``x_f(t_k) = sum_j g(t_k - t_j) x_j Ts``,  ``x_f'(t_k) = sum_j g'(t_k - t_j) x_j Ts``,  ``x_f''(t_k) = sum_j g''(t_k - t_j) x_j Ts``

with ``g`` the Gaussian of standard deviation ``sigma`` (:data:`DEFAULT_SIGMA`), ``g' = -t g / sigma^2``,
``g'' = (t^2 / sigma^4 - 1 / sigma^2) g``, truncated at ``|t| <= TRUNCATION sigma`` (the tail left out
is 2e-9 of the kernel). The kernel is even, so the filter has no delay (zero phase), and the three
outputs are the value, first and second derivative of one smooth signal, ``g * x``: the velocity and
acceleration are exactly those of the smoothed pose, and the currents smoothed by the same ``g`` sit on
the same footing (``g * (M x'') = M (g * x'')`` for a constant ``M``), which is what lets identification
filter both sides of the equation of motion alike. Its gain is ``exp(-(2 pi f sigma)^2 / 2)``: 0.997 at
the excitation's highest harmonic (1.25 Hz) and 0.5 at 18.7 Hz with ``sigma`` = 10 ms. The first and last
``h = ceil(TRUNCATION sigma / Ts)`` samples have no whole window and are dropped: the outputs are for
samples ``h .. n - h - 1``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["DEFAULT_SIGMA", "TRUNCATION", "half_width", "gaussian_kernels", "gaussian_filter"]

#: Standard deviation (s) of the default kernel.
DEFAULT_SIGMA = 0.01
#: The kernel is cut at this many standard deviations.
TRUNCATION = 6.0


def half_width(sigma: float, Ts: float) -> int:
    """``h``: the kernel's half-width in samples."""
    return int(math.ceil(TRUNCATION * sigma / Ts - 1e-9))


def gaussian_kernels(sigma: float, Ts: float) -> np.ndarray:
    """The weights ``(3, 2 h + 1)`` of the value, first and second derivative at the centre of a window
    ``t_k + j Ts``, ``j = -h .. h``, in the window's sample order (per unit of the signal, per s, per s^2)."""
    if not (math.isfinite(sigma) and math.isfinite(Ts) and Ts > 0 and sigma >= 2 * Ts):
        raise ValueError(f"gaussian filter: expected sigma >= 2 Ts > 0, got sigma {sigma!r} s, Ts {Ts!r} s")
    h = half_width(sigma, Ts)
    s = -np.arange(-h, h + 1) * Ts                      # t_k - t_j for the window's samples j = k - h .. k + h
    g = np.exp(-s * s / (2 * sigma * sigma)) / (sigma * math.sqrt(2 * math.pi)) * Ts
    return np.vstack([g, -s / sigma**2 * g, (s * s / sigma**4 - 1 / sigma**2) * g])


def gaussian_filter(signal, Ts: float, sigma: float = DEFAULT_SIGMA):
    """Filtered signal, velocity and acceleration of ``signal`` (module docstring).

    Parameters
    ----------
    signal : array_like
        ``(n,)`` or ``(n, c)``: ``n`` samples at spacing ``Ts``, ``c`` signals.
    Ts : float
        Sample spacing (s).
    sigma : float
        The kernel's standard deviation (s), at least ``2 Ts``.

    Returns
    -------
    value, velocity, acceleration : numpy.ndarray
        ``(n - 2 h, c)`` (or ``(n - 2 h,)``): at samples ``h .. n - h - 1``, in the signal's unit, per
        second and per second squared.
    """
    x = np.asarray(signal, dtype=float)
    flat = x.ndim == 1
    x2 = x[:, None] if flat else x
    K = gaussian_kernels(sigma, Ts)
    n, width = x2.shape[0], K.shape[1]
    if n < width:
        raise ValueError(f"gaussian filter: expected at least {width} samples (the window), got {n}")
    # a correlation with the window: out[k] = sum_j K[j] x[k + j], j = 0 .. 2h
    out = [np.stack([np.convolve(x2[:, c], K[d][::-1], mode="valid") for c in range(x2.shape[1])], axis=1)
           for d in range(3)]
    return tuple(o[:, 0] for o in out) if flat else tuple(out)
