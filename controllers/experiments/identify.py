"""``gpcgen identify``: a log of ``gpcgen excite`` (or any log with its columns) to an identified robot file.

The steps (each documented in its module):

1. the log's time, pose (or driven joints' angles) and current (or voltage) columns
   (:func:`controllers.robot.identification.read_log`; :mod:`controllers.robot.log_signals`);
2. the pose's velocity and acceleration and the smoothed currents by the Gaussian-derivative filter
   (:mod:`controllers.robot.derivatives`), samples near joint-speed reversals and stops left out
   (:func:`controllers.robot.identification.filtered_data`);
3. ``ROBOT``'s base parameters by weighted instrumental variables (the commanded pose's regressor the
   instruments, when the log has it) or weighted least squares, with their standard deviations and
   the residual (:func:`controllers.robot.identification.identify`);
4. the physical parameters closest to ``ROBOT``'s with those base parameters, checked for physical
   consistency (:mod:`controllers.robot.physical_parameters`);
5. the robot file: ``ROBOT``'s geometry and drives with those parameters, each driven arm with a drive
   table of its own (its rotor inertia and friction), named ``<robot>-identified``, the base parameters
   and their deviations in its leading comments; the same and more in a JSON beside it (``.json``).
   The file is read back through the loader and built before it is written.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["IdentifyResult", "identify_log", "default_out", "PROGRESS_SAMPLES"]

#: Logs of at least this many samples (a few seconds of work) get a progress line on the standard error.
PROGRESS_SAMPLES = 20000


@dataclass(frozen=True)
class IdentifyResult:
    """What :func:`identify_log` found and wrote."""

    estimate: object
    base: object
    description: object
    written_base: np.ndarray
    robot_file: Path | None
    json_file: Path | None
    summary: dict

    def lines(self) -> list[str]:
        """The command's table: each base parameter's value, deviation and the value written."""
        est = self.estimate
        out = [f"identified {len(est.names)} base parameters of {self.summary['robot']} from {self.summary['log']} "
               f"({est.samples} samples, {est.estimator}, condition number {est.condition:.4g}); residual "
               f"{', '.join(f'{r:.3g}' for r in est.residual_rms)} (N, N, Nm rms), {est.relative_residual:.3g} "
               f"of the right-hand side",
               f"  {'base parameter':<16} {'value':>13} {'std':>10} {'written':>13}  unit"]
        for b, v, s, w in zip(self.base.base, est.values, est.std, self.written_base):
            out.append(f"  {b.name:<16} {v:>13.6g} {s:>10.2g} {w:>13.6g}  {b.unit}")
        for key, text in (("clipped_to_zero", "friction identified negative, written as 0"),
                          ("consistency_active", "bodies held at their consistency floor (1 % of the file's mass "
                                                 "or inertia about the centre of mass)")):
            if self.summary[key]:
                out.append(f"  {text}: {', '.join(self.summary[key])}")
        return out


def default_out(robot: str) -> Path:
    """``<robot>-identified.toml`` in the current folder (``robot`` a shipped name or a file)."""
    return Path(f"{Path(str(robot)).stem}-identified.toml")


def _comments(robot_name, log, est, base, written) -> list[str]:
    out = [f"{robot_name}, identified by gpcgen identify from {log}:",
           f"{est.samples} samples, condition number {est.condition:.4g}, relative residual {est.relative_residual:.3g}.",
           "Base parameters (value +- standard deviation; the value this file gives):"]
    for b, v, s, w in zip(base.base, est.values, est.std, written):
        out.append(f"  {b.name} = {b.expression()}: {v:.8g} +- {s:.2g} {b.unit} (file {w:.8g})")
    out.append("Geometry and drive data as in the robot identified; friction at the joints.")
    return out


def identify_log(robot: str, data: str | Path, out: str | Path | None = None, write: bool = True,
                 progress=None) -> IdentifyResult:
    """Identify ``robot``'s base parameters from the log ``data`` and write the robot file (module docstring).

    Parameters
    ----------
    robot : str
        The robot identified: a shipped name or a robot file (its geometry and drive data are used).
    data : path
        The log (CSV, :mod:`controllers.experiments.excite`'s columns).
    out : path, optional
        The robot file to write (default :func:`default_out`); the JSON goes beside it.
    write : bool
        Write the files (False: only return what they would hold).

    Raises
    ------
    controllers.robot.identification.IdentificationError
        A log that lacks columns, is too short or does not excite every base parameter.
    controllers.robot.physical_parameters.ConsistencyError
        No physically consistent solution near the robot file's parameters.
    """
    import modelgen
    from controllers.engine.output import write_json, write_text
    from controllers.robot.derivatives import TRUNCATION
    from controllers.robot.identification import filtered_data, identify, read_log
    from controllers.robot.physical_parameters import consistent_parameters, with_parameters
    from modelgen.base_parameters import base_parameters
    from modelgen.description import parse_description
    from modelgen.model import build
    from modelgen.regressor import parameter_names
    from modelgen.robot_writer import robot_file_text

    model = modelgen.load(robot)
    desc = model.description
    base = base_parameters(model)
    log = read_log(data, model)
    if progress is not None and len(log["t"]) >= PROGRESS_SAMPLES:
        progress(f"identify: filtering {len(log['t'])} samples and fitting {base.rank} base parameters ...")
    filtered = filtered_data(log, model, base, source=str(data))
    est = identify(model, filtered, base)
    theta, notes = consistent_parameters(desc, base, est.values)
    ident = with_parameters(desc, theta, name=f"{desc.name}-identified",
                            summary=f"{desc.name} with its inertial parameters and friction identified")
    written = base.K @ theta
    text = robot_file_text(ident, _comments(desc.name, Path(data).name, est, base, written), per_arm_drives=True)
    target = Path(out) if out is not None else default_out(robot)
    check = parse_description(text, str(target))            # what the loader reads back
    build(check)
    summary = {"robot": desc.name, "log": str(data), "robot_file": str(target),
               "filter": {"kind": "gaussian derivatives", "sigma_s": filtered.sigma, "truncation_sigmas": TRUNCATION,
                          "reversal_exclusion": "samples within 2 h of a driven joint's speed reversal or stop "
                                                "left out"},
               "signals": list(filtered.signals),
               "weighting": "per degree of freedom, 1 / residual std of the first fit",
               "covariance": f"Newey-West, lag {est.lag} samples",
               **est.as_dict(),
               "base": [{"name": b.name, "expression": b.expression(), "unit": b.unit, "value": float(v),
                         "std": float(s), "written": float(w)}
                        for b, v, s, w in zip(base.base, est.values, est.std, written)],
               "clipped_to_zero": [base.base[r].name for r in notes["clipped"]],
               "consistency_active": list(notes["constrained"]),
               "theta": dict(zip(parameter_names(desc), map(float, theta)))}
    robot_file = json_file = None
    if write:
        robot_file = write_text(target, text)
        json_file = write_json(target.with_suffix(".json"), summary, strict=False)
    return IdentifyResult(estimate=est, base=base, description=check, written_base=written,
                          robot_file=robot_file, json_file=json_file, summary=summary)
