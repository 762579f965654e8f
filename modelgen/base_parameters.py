"""The base parameters: the identifiable linear combinations of the regressor's parameters.

``Y theta`` (:mod:`modelgen.regressor`, docs/conventions.md section 11) does not determine every
entry of ``theta``: some columns of ``Y`` vanish at every state (a proximal link's mass sits on its
fixed joint), others are linear combinations of the rest (a rotor turns with its proximal link, so
``Jm_k`` and ``Io_kp`` have the same column; a distal link's mass at the elbow acts on the proximal
angle as ``l_kp^2`` times an inertia). The base parameters are the largest set of combinations
``theta_b = K theta`` that data can determine, with ``Y theta = Y_b theta_b`` at every state,
``Y_b = Y[:, columns]``.

How they are found (:func:`base_parameters`), numerically, from the robot's generated regressor:

1. ``W``: ``Y`` stacked at :data:`DEFAULT_SAMPLES_PER_PARAMETER` ``* p / i`` random states (poses
   uniform within :data:`POSE_SPREAD` of home, velocities and accelerations standard normal, a
   seeded generator), with the file's gravity;
2. a column of norm at most :data:`ZERO_RTOL` times the largest is a parameter without effect; the
   others are scaled to unit norm, so that the rank does not depend on the parameters' units;
3. the rank ``r`` is the number of singular values of the scaled ``W`` above :data:`RANK_RTOL`
   times the largest. On the shipped robots and the tests' robot, with and without gravity and
   friction, the kept ones are at least 4.4e-3 of the largest and the dropped ones at most 2e-16 (rounding): the threshold sits between them, and a
   matrix with a singular value in the gap ``(GAP[0], GAP[1])`` is refused as of uncertain rank;
4. QR with threshold column pivoting picks the ``r`` independent columns: Householder steps in
   which the pivot is the first remaining column, in ``theta``'s order, whose share of its norm
   orthogonal to the columns already chosen is at least :data:`PIVOT_SHARE` of the largest such
   share and above :data:`RANK_RTOL` (:func:`ordered_pivoted_qr`). A dependent column is skipped and
   stays dependent; among the independent ones the order decides unless a column is nearly
   dependent on those chosen (plain first-in-order pivoting would take it, and the chosen columns
   would be ill conditioned: a condition of 3e3 to 4e4 where largest-norm pivoting has 20 to 300;
   with the share the chosen columns have 36 to 507, and the same set at every seed).
   A combination is named after its leading parameter (``Io_1p`` leads
   ``Io_1p + Jm_1 + l_1p^2 m_1d``), the regrouping towards the base of the classical tables. The
   pivoted QR must find the rank of step 3, and the chosen scaled columns' condition number
   (reported) must be at most :data:`MAX_CONDITION`, or the matrix is refused;
5. with ``R = [R11, R12]`` the dependent columns are ``W_d = W_c R11^-1 R12``, so
   ``theta_b = theta_c + R11^-1 R12 theta_d`` (unscaled), coefficients below :data:`COEFF_RTOL` of the
   scaled problem set to zero (rounding leaves them near 1e-15); a base parameter whose value is
   at most :data:`VALUE_RTOL` of the sum of its terms' magnitudes is reported as 0 (a combination
   that cancels by the robot's symmetry; the rounding of the coefficients leaves up to 1.5e-14 of
   that sum, measured on platform-4rrr).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modelgen.errors import GpcgenError
from modelgen.regressor import parameters

__all__ = ["BaseParameter", "BaseParameters", "BaseParameterError", "base_parameters", "ordered_pivoted_qr",
           "from_regressor_matrix", "RANK_RTOL", "GAP", "ZERO_RTOL", "COEFF_RTOL", "PIVOT_SHARE",
           "MAX_CONDITION", "VALUE_RTOL"]

#: Relative singular value (and pivot norm) below which a direction of the scaled regressor is rounding.
RANK_RTOL = 1e-8
#: A singular value relative to the largest must be below ``GAP[0]`` or above ``GAP[1]``: in between
#: the rank is not clear from the samples.
GAP = (1e-12, 1e-5)
#: A column of norm at most this times the largest column norm is a parameter without effect.
ZERO_RTOL = 1e-12
#: Coefficients of the scaled combinations at most this are rounding and are set to zero.
COEFF_RTOL = 1e-10
#: A pivot's share of its norm orthogonal to the chosen columns is at least this times the largest.
#: Measured over 8 seeds on the shipped robots (with and without gravity and friction) and the
#: tests' robot: 0.01 chooses one set per robot, of condition number at most 507; 0.1 and 0.03
#: choose up to 5 different sets as the samples change, 1e-3 conditions up to 4.5e4.
PIVOT_SHARE = 0.01
#: The largest condition number of the chosen scaled columns: 1 / GAP[1], the conditioning the rank
#: decision itself admits.
MAX_CONDITION = 1e5
#: A base parameter's value at most this times the sum of its terms' magnitudes is rounding: 0
#: (the coefficients' rounding, up to 1.5e-14 of that sum, with a factor of about 70).
VALUE_RTOL = 1e-12
#: States per parameter and degree of freedom: ``W`` has ``4 p`` rows and ``p`` columns.
DEFAULT_SAMPLES_PER_PARAMETER = 4
#: Half-width (m, and rad for phi) of the box around home the random poses are drawn from.
POSE_SPREAD = 0.03


class BaseParameterError(GpcgenError, ValueError):
    """The regressor's rank cannot be decided from the samples (a singular value in the gap)."""


@dataclass(frozen=True)
class BaseParameter:
    """One base parameter: ``lead + sum(coefficient * parameter)``.

    Attributes
    ----------
    name : str
        The leading parameter's name with ``R`` (regrouped) appended, ``Io_1pR``; the name itself when
        nothing is regrouped into it.
    terms : tuple of (str, float)
        Parameter names and coefficients, the lead first (coefficient 1), then in ``theta``'s order.
    unit : str
        The lead's unit.
    value : float
        Its value for the robot file.
    """

    name: str
    terms: tuple
    unit: str
    value: float

    def expression(self) -> str:
        """``Io_1p + Jm_1 + 0.04 m_1d - 0.2 mx_1d``: the combination with 6 significant digits."""
        out = self.terms[0][0]
        for name, c in self.terms[1:]:
            mag = f"{abs(c):.6g}"
            out += f" {'-' if c < 0 else '+'} " + (name if mag == "1" else f"{mag} {name}")
        return out


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters of a robot and how they were decided.

    Attributes
    ----------
    names : tuple of str
        ``theta``'s entries (p).
    base : tuple of BaseParameter
        The r combinations, in their leads' order in ``theta``.
    K : numpy.ndarray
        ``(r, p)``: ``theta_b = K theta``.
    columns : tuple of int
        The leads' indices in ``theta``: ``Y_b = Y[:, columns]``.
    no_effect : tuple of str
        Parameters whose column vanishes: they are in no combination.
    singular_values : numpy.ndarray
        Of the column-scaled ``W``, relative to the largest, descending.
    rows : int
        Rows of ``W``.
    condition : float
        The condition number of the chosen columns of the column-scaled ``W`` (``R11``'s).
    """

    names: tuple
    base: tuple
    K: np.ndarray
    columns: tuple
    no_effect: tuple
    singular_values: np.ndarray
    rows: int
    condition: float

    @property
    def rank(self) -> int:
        """The number of base parameters."""
        return len(self.base)

    def base_regressor(self, Y) -> np.ndarray:
        """``Y_b`` (i x r) from ``Y`` (i x p)."""
        return np.asarray(Y)[:, list(self.columns)]

    def as_dict(self) -> dict:
        """JSON-serialisable: names, rank, the combinations with coefficients, values and units."""
        sv = self.singular_values
        return {"parameters": list(self.names), "rank": self.rank, "rows": self.rows,
                "threshold": RANK_RTOL, "condition": self.condition, "no_effect": list(self.no_effect),
                "singular_values": sv.tolist(),
                "base": [{"name": b.name, "expression": b.expression(), "unit": b.unit, "value": b.value,
                          "terms": [[n, c] for n, c in b.terms]} for b in self.base]}

    def lines(self, robot: str) -> list[str]:
        """The text ``gpcgen inspect ROBOT --base-parameters`` prints."""
        sv = self.singular_values
        kept, dropped = sv[:self.rank], sv[self.rank:]
        out = [f"base parameters of {robot}: {self.rank} of {len(self.names)} parameters, the rank of the "
               f"regressor stacked at random states near home ({self.rows} rows)",
               f"  singular values of the column-scaled regressor, relative to the largest: smallest kept "
               f"{kept[-1]:.1e}, largest dropped {dropped[0] if dropped.size else 0.0:.1e} (threshold {RANK_RTOL:g}); "
               f"condition number of the chosen columns {self.condition:.3g}"]
        if self.no_effect:
            out.append(f"  without effect on the dynamics: {', '.join(self.no_effect)}")
        width = max(len(f"{b.name} = {b.expression()}") for b in self.base)
        for b in self.base:
            out.append(f"  {f'{b.name} = {b.expression()}':<{width}}   = {b.value:.6g} {b.unit}")
        return out


def ordered_pivoted_qr(A, tol: float = RANK_RTOL, pivot_share: float = PIVOT_SHARE):
    """Householder QR with threshold column pivoting in priority order: ``A[:, order] = Q R``.

    At each step, with ``share_j`` the norm of column j orthogonal to the chosen columns over its
    original norm, the pivot is the first remaining column (in the current order, which keeps the
    original order of the columns not yet chosen) with ``share_j > tol`` and
    ``share_j >= pivot_share * max share``; the step stops when no share exceeds ``tol``.

    Parameters
    ----------
    A : array_like, (rows, n)
    tol : float
    pivot_share : float
        In (0, 1]: 1 is largest-share pivoting, near 0 the first independent column in order.

    Returns
    -------
    R : numpy.ndarray
        ``(r, n)``, upper triangular in its first r columns (``R11``), ``R12`` after them.
    order : list of int
        The columns of ``A``: the r chosen ones in their original order, then the others in theirs.
    r : int
        The number of columns chosen (the numerical rank).
    """
    A = np.array(A, dtype=float)
    rows, n = A.shape
    norms = np.linalg.norm(A, axis=0)
    order = list(range(n))
    k = 0
    while k < min(rows, n):
        share = np.linalg.norm(A[k:, k:], axis=0) / np.where(norms[order[k:]] > 0.0, norms[order[k:]], 1.0)
        if not np.any(share > tol):
            break
        candidates = np.nonzero((share > tol) & (share >= pivot_share * share.max()))[0]
        j = k + int(candidates[0])
        A[:, k:j + 1] = np.roll(A[:, k:j + 1], 1, axis=1)        # column j to k, the others keep their order
        order[k:j + 1] = [order[j]] + order[k:j]
        v = A[k:, k].copy()
        alpha = -np.copysign(np.linalg.norm(v), v[0])
        v[0] -= alpha
        v /= np.linalg.norm(v)
        A[k:, k:] -= 2.0 * np.outer(v, v @ A[k:, k:])
        A[k + 1:, k] = 0.0
        k += 1
    return np.triu(A[:k, :]), order, k


def from_regressor_matrix(W, table) -> BaseParameters:
    """The base parameters of a stacked regressor ``W`` (rows, p) and its parameters (steps 2-5 of the
    module docstring).

    Parameters
    ----------
    W : array_like
    table : sequence of :class:`modelgen.regressor.RegressorParameter`
        ``theta``'s entries: names, units and values.

    Raises
    ------
    BaseParameterError
        A singular value in the gap :data:`GAP`, or a pivoted QR whose rank is not the singular values'.
    """
    W = np.asarray(W, dtype=float)
    names = tuple(p.name for p in table)
    norms = np.linalg.norm(W, axis=0)
    effect = np.nonzero(norms > ZERO_RTOL * norms.max())[0]
    scaled = W[:, effect] / norms[effect]
    sv = np.linalg.svd(scaled, compute_uv=False)
    sv = sv / sv[0]
    unclear = sv[(sv > GAP[0]) & (sv < GAP[1])]
    if unclear.size:
        raise BaseParameterError(
            f"the regressor's rank is not clear from its samples: relative singular values "
            f"{', '.join(f'{v:.1e}' for v in unclear)} lie between {GAP[0]:g} (rounding) and {GAP[1]:g}")
    rank = int(np.sum(sv > RANK_RTOL))
    R, order, r = ordered_pivoted_qr(scaled, RANK_RTOL, PIVOT_SHARE)
    if r != rank:
        raise BaseParameterError(f"the pivoted QR finds rank {r}, the singular values {rank}: the rank is not clear")
    condition = float(np.linalg.cond(R[:, :r])) if r else 1.0
    if condition > MAX_CONDITION:
        raise BaseParameterError(f"the chosen columns of the regressor are ill conditioned (condition number "
                                 f"{condition:.1e} above {MAX_CONDITION:g}): the rank is not clear")
    beta = np.linalg.solve(R[:, :r], R[:, r:])                   # scaled: W_d = W_c beta
    beta[np.abs(beta) <= COEFF_RTOL] = 0.0
    chosen, dependent = effect[order[:r]], effect[order[r:]]
    K = np.zeros((r, len(names)))
    K[np.arange(r), chosen] = 1.0
    K[:, dependent] = beta * norms[dependent] / norms[chosen][:, None]
    values = np.array([p.value for p in table], dtype=float)
    base = []
    for row, lead in zip(K, chosen):
        terms = [(names[lead], 1.0)] + [(names[j], float(row[j])) for j in range(len(names))
                                        if j != lead and row[j] != 0.0]
        name = names[lead] + ("R" if len(terms) > 1 else "")
        value = float(row @ values)        # a combination that cancels (a symmetric robot) is 0, not rounding
        value = 0.0 if abs(value) <= VALUE_RTOL * float(np.abs(row) @ np.abs(values)) else value
        base.append(BaseParameter(name=name, terms=tuple(terms), unit=table[lead].unit, value=value))
    no_effect = tuple(names[j] for j in range(len(names)) if j not in set(effect))
    return BaseParameters(names=names, base=tuple(base), K=K, columns=tuple(int(c) for c in chosen),
                          no_effect=no_effect, singular_values=sv, rows=W.shape[0], condition=condition)


def regressor_samples(model, count: int, seed: int = 0) -> np.ndarray:
    """``Y`` stacked at ``count`` random states (step 1 of the module docstring): ``(count i, p)``."""
    from modelgen.model import PoseError

    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(100 * count):
        if len(rows) == count:
            break
        x = model.home + rng.uniform(-POSE_SPREAD, POSE_SPREAD, model.dof)
        try:
            model.check_pose(x)
        except PoseError:
            continue
        rows.append(np.asarray(model.regressor(x, rng.standard_normal(model.dof), rng.standard_normal(model.dof))))
    if len(rows) < count:
        raise BaseParameterError(f"only {len(rows)} of {count} random poses near home are reachable")
    return np.vstack(rows)


def base_parameters(model, samples_per_parameter: int = DEFAULT_SAMPLES_PER_PARAMETER,
                    seed: int = 0) -> BaseParameters:
    """The base parameters of a built model (:class:`modelgen.model.RobotModel`), module docstring.

    Parameters
    ----------
    model : RobotModel
    samples_per_parameter : int
        ``W`` has ``samples_per_parameter * p`` rows (about that many; whole states of i rows each).
    seed : int
        Seed of the random states.
    """
    table = parameters(model.description)
    count = -(-samples_per_parameter * len(table) // model.dof)
    return from_regressor_matrix(regressor_samples(model, count, seed), table)


def report_lines(desc, as_json: bool = False) -> list[str]:
    """What ``gpcgen inspect ROBOT --base-parameters [--json]`` prints for a description: the text of
    :meth:`BaseParameters.lines`, or one JSON document (:meth:`BaseParameters.as_dict` and the robot's name)."""
    import json

    from modelgen.model import build

    found = base_parameters(build(desc))
    if as_json:
        return [json.dumps({"robot": desc.name, **found.as_dict()}, indent=2)]
    return found.lines(desc.name)
