"""The compiled loop in single and in double precision on the same closed loop, measured.

A microcontroller with a single-precision FPU only (Cortex-M4F) runs the loop built with
``-DGPCGEN_SINGLE`` (``gpcgen_real`` = float, the model functions generated for ``casadi_real``
float). :func:`compare_precisions` runs a robot case of :mod:`controllers.bench.robot_cases`
in the C harness twice, in double and in single (:func:`controllers.engine.harness.build_harness`,
``precision``), on the same plant (double in both: it is the truth), noise and disturbance, and
reports how far the single run's tracking error, inputs and estimates are from the double run's,
relative to each signal's peak, and whether the single run stays stable.

The single run's Kalman tolerance is raised to
:data:`controllers.loop.precision.SINGLE_KALMAN_TOL` when the case asks for less
(:func:`controllers.loop.precision.single_settings`): a float cannot meet a double tolerance. Or, with
``initial_factor="double"``, both runs start from the initial covariance factor the double loop
computes at create (``gpcgen_initial_factor``), as an exported controller would be given it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.loop.model import LoopError
from controllers.loop.precision import single_settings

__all__ = ["SIGNALS", "PrecisionComparison", "compare_precisions"]

#: The signals compared: the tracking error ``y - w``, the inputs and the estimates.
SIGNALS = ("tracking_error", "u", "xhat")


@dataclass(frozen=True)
class PrecisionComparison:
    """Single against double on one closed loop.

    Attributes
    ----------
    case : str
        The robot case.
    samples : int
        Samples of each run.
    max_diff, rms_diff : dict
        Per signal of :data:`SIGNALS`, the largest and the RMS ``|single - double|`` over the run,
        each entry divided by its signal's peak ``max |double|`` (per column), then the largest
        over the columns (dimensionless).
    peak_error : dict
        ``{"double": m, "single": m}``: the largest tracking error ``max |y - w|`` of each run
        (the pose's units, m or rad).
    stable : bool
        The single run finished every sample with finite values and its largest tracking error is
        at most twice the double run's.
    initial_factor : str
        ``"own"`` (each run iterated at create) or ``"double"`` (both given the double loop's).
    """

    case: str
    samples: int
    max_diff: dict
    rms_diff: dict
    peak_error: dict
    stable: bool
    initial_factor: str

    def lines(self) -> list[str]:
        """A few lines of text for a report."""
        out = [f"{self.case}: {self.samples} samples, single vs double (initial factor: {self.initial_factor}), "
               f"relative to each signal's peak"]
        for s in SIGNALS:
            out.append(f"  {s:15s} max {self.max_diff[s]:.3g}  rms {self.rms_diff[s]:.3g}")
        out.append(f"  peak tracking error: double {self.peak_error['double']:.4g}, single "
                   f"{self.peak_error['single']:.4g}; stable: {self.stable}")
        return out


def _relative(single: np.ndarray, double: np.ndarray) -> tuple[float, float]:
    peak = np.max(np.abs(double), axis=0)
    peak = np.where(peak > 0, peak, 1.0)
    d = np.abs(single - double)
    return float(np.max(np.max(d, axis=0) / peak)), float(np.max(np.sqrt(np.mean(d ** 2, axis=0)) / peak))


def compare_precisions(case: str = "fivebar-global", workdir: Path | None = None, build_dir: Path | None = None,
                       duration: float | None = None, initial_factor: str = "own") -> PrecisionComparison:
    """Run a robot case in the C harness in double and in single and compare the two logs.

    Parameters
    ----------
    case : str
        A key of :data:`controllers.bench.robot_cases.ROBOT_CASES`.
    workdir : Path, optional
        Where the harness writes its files (default: a temporary folder, removed).
    build_dir : Path, optional
        The build folder (generated C and programs).
    duration : float, optional
        Seconds to run instead of the case's.
    initial_factor : {"own", "double"}
        ``"own"``: each run makes its initial covariance factor at create (single with
        :func:`single_settings`); ``"double"``: both get ``S0`` = the factor the double loop
        computes (through :class:`controllers.loop.binding.CLoop`).

    Returns
    -------
    PrecisionComparison

    Raises
    ------
    LoopError
        An unknown case or ``initial_factor``, or the double run failed.
    """
    import tempfile

    from controllers.engine import harness
    from controllers.bench import robot_cases

    if case not in robot_cases.ROBOT_CASES:
        raise LoopError(f"case: expected one of {sorted(robot_cases.ROBOT_CASES)}, got {case!r}")
    if initial_factor not in ("own", "double"):
        raise LoopError(f"initial_factor: expected 'own' or 'double', got {initial_factor!r}")
    rc = robot_cases.ROBOT_CASES[case]
    if duration is not None:
        rc = dataclasses.replace(rc, duration=float(duration))
    setup = robot_cases.robot_setup(rc, build_dir)
    settings = {"double": setup.settings, "single": single_settings(setup.settings)}
    if initial_factor == "double":
        from controllers.loop import binding
        from controllers.loop.build import build_library, default_build_dir

        lib = binding.CLibrary(build_library([setup.spec], Path(build_dir) if build_dir else default_build_dir()))
        S0 = binding.CLoop(lib, setup.spec, setup.settings).initial_factor
        settings = {k: dataclasses.replace(s, S0=S0) for k, s in settings.items()}
    with tempfile.TemporaryDirectory(prefix="gpcgen-precision-") as tmp:
        work = Path(workdir) if workdir is not None else Path(tmp)
        logs = {}
        for precision, s in settings.items():
            exe = harness.build_harness(setup.spec, setup.plant, setup.plant_sources, out_dir=build_dir,
                                        precision=precision)
            cfg = harness.harness_config(setup.spec, s, samples=rc.samples, W=setup.W[: rc.samples + s.N],
                                         preview=True, plant_x0=setup.X0, plant_C=setup.spec.C,
                                         noise_std=np.full(setup.spec.ny, rc.plant_noise), noise_seed=rc.seed,
                                         dist_input=setup.dist_input)
            logs[precision] = harness.run_harness(exe, cfg, work / precision, name=case)
    d, s = logs["double"], logs["single"]
    if d.returncode != 0 or d.table is None or d.table.shape[0] != rc.samples:
        raise LoopError(f"case: the double run of {case} failed (exit {d.returncode}): {d.stderr.strip()}")
    finished = s.returncode == 0 and s.table is not None and s.table.shape[0] == rc.samples
    signals = {}
    for run, log in (("double", d), ("single", s)):
        if log.table is None or log.table.shape[0] != rc.samples:
            continue
        signals[run] = {"tracking_error": log.column_block("y") - log.column_block("w"), "u": log.column_block("u"),
                        "xhat": log.column_block("xhat")}
    peak = {run: float(np.max(np.abs(sig["tracking_error"]))) for run, sig in signals.items()}
    peak.setdefault("single", float("inf"))
    max_diff, rms_diff = {}, {}
    for name in SIGNALS:
        if "single" in signals:
            max_diff[name], rms_diff[name] = _relative(signals["single"][name], signals["double"][name])
        else:
            max_diff[name] = rms_diff[name] = float("inf")
    finite = finished and all(np.all(np.isfinite(v)) for v in signals["single"].values())
    stable = bool(finite and peak["single"] <= 2.0 * peak["double"])
    return PrecisionComparison(case=case, samples=rc.samples, max_diff=max_diff, rms_diff=rms_diff, peak_error=peak,
                               stable=stable, initial_factor=initial_factor)
