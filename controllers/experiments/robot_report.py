"""The report of a robot run: figures of merit, the paper's claims, the summary, the table, logs and figures.

Figures of merit (per run, from the plant's true states; :func:`run_metrics`):

* tracking error ``e(k) = |p(k) - p_ref(k)|`` of the platform position (m): RMS and peak; the
  orientation error's peak (rad);
* ``sum tau^2 Ts`` (N^2 m^2 s) of the joint torques;
* copper losses ``sum R_a i^2 Ts`` (J);
* peak terminal voltage and current, drive by drive against that drive's datasheet ``max_voltage``,
  ``max_current``; a drive without a limit makes the flag None ("unknown") unless another drive
  exceeds its own;
* antagonistic torque (:func:`antagonistic_torque`): the norm of the part of the joint torques in
  the null space of the plant's ``R^T T`` at its true pose (Nm): RMS and peak.

With ideal drives (``gpc-mechanical``) the current is ``i = tau / (ratio eta k_t)`` and the voltage
the static ``v = R_a i + k_e ratio theta'`` (the inductance's ``L di/dt`` neglected); with the drive
plant ``i = M_k / k_t`` and ``v`` is the applied terminal voltage.

The claims are judged by criteria fixed here, before any run:

* lower tracking error: each GPC's RMS error below the PID's;
* lower energy: each GPC's copper losses and ``sum tau^2 Ts`` below the PID's;
* no conflict of drives: each GPC's RMS antagonistic torque below 1 % of the PID's. On a robot
  with as many drives as degrees of freedom ``R^T T`` has no null space, no torque is
  antagonistic and the claim is not applicable (verdict None).

A claim is judged only when all three controllers ran (its verdict is None, "not judged",
otherwise), and each claim records the plant each controller's figure comes from (:data:`PLANTS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.engine.output import save_figure, write_csv

__all__ = ["CONTROLLERS", "CONFLICT_FRACTION", "PLANTS", "ControllerRun", "ExperimentResult", "antagonistic_torque",
           "drive_arrays", "run_metrics", "claims", "summary", "timing_summary", "format_timing", "format_table",
           "write_run_csv", "draw_figures"]

#: The controllers of a run, in table order.
CONTROLLERS = ("pid", "gpc-mechanical", "gpc-global")
#: The conflict criterion: GPC's RMS antagonistic torque below this fraction of the PID's.
CONFLICT_FRACTION = 0.01


def antagonistic_torque(RtT, tau) -> np.ndarray:
    """Norm of the part of the joint torques that moves nothing (Nm).

    ``tau_a = (I - pinv(R^T T) R^T T) tau``, the orthogonal projection of ``tau`` onto the null
    space of the input map ``R^T T`` (paper 001, eq 10: ``F = R^T T tau``): torques the drives
    exert against each other, the "mutual conflict of drives" of section 3.

    Parameters
    ----------
    RtT : array_like, shape (i, m) or (n, i, m)
        Input map at one pose, or one per sample.
    tau : array_like, shape (m,) or (n, m)
        Joint torques (Nm).

    Returns
    -------
    ndarray, shape () or (n,)
        ``|tau_a|`` per sample.
    """
    RtT = np.asarray(RtT, dtype=float)
    tau = np.asarray(tau, dtype=float)
    single = tau.ndim == 1
    if RtT.ndim == 2:
        RtT = np.broadcast_to(RtT, (1 if single else tau.shape[0],) + RtT.shape)
    tau2 = tau.reshape(-1, tau.shape[-1])
    if RtT.shape[0] != tau2.shape[0] or RtT.shape[2] != tau2.shape[1]:
        raise ValueError(f"tau: expected shape ({RtT.shape[0]}, {RtT.shape[2]}) to match RtT {RtT.shape}, "
                         f"got {tau.shape}")
    out = np.empty(tau2.shape[0])
    for k in range(tau2.shape[0]):
        A = RtT[k]
        # projection onto the row space by least squares (an orthonormal basis via SVD)
        _, sv, Vt = np.linalg.svd(A)
        rank = int(np.sum(sv > sv[0] * max(A.shape) * np.finfo(float).eps)) if sv.size and sv[0] > 0 else 0
        V = Vt[:rank].T
        out[k] = np.linalg.norm(tau2[k] - V @ (V.T @ tau2[k]))
    return out[0] if single else out


def drive_arrays(robot) -> dict:
    """Per driven arm: ``N`` = ratio eta, ``kt``, ``ke_ratio`` = k_e ratio, ``R``, ``L``, and the limits (NaN if none)."""
    drives = [j.drive for j in robot.description.driven_joints]
    return {
        "N": np.array([d.gear_ratio * d.efficiency for d in drives]),
        "kt": np.array([d.torque_constant for d in drives]),
        "ke_ratio": np.array([d.speed_constant * d.gear_ratio for d in drives]),
        "R": np.array([d.resistance for d in drives]),
        "L": np.array([d.inductance for d in drives]),
        "vmax": np.array([np.nan if d.max_voltage is None else d.max_voltage for d in drives]),
        "imax": np.array([np.nan if d.max_current is None else d.max_current for d in drives]),
    }


@dataclass
class ControllerRun:
    """One controller's run: plant states, inputs, derived signals and the figures of merit."""

    name: str
    t: np.ndarray            # (n,) s
    X: np.ndarray            # (n, nx) plant states
    U: np.ndarray            # (n, m) plant inputs (Nm or V)
    Y: np.ndarray            # (n, i) measured pose
    signals: dict            # tau, current, voltage, antagonistic, error (n, ...)
    metrics: dict
    step_times: np.ndarray   # (n,) s per control step
    wall_time: float
    csv: Path | None = None
    record: dict | None = None       # clipped / constrained GPC: iterations, active, capped, status, model_input
    command: np.ndarray | None = None  # (n, m) the controller's output before any clip


def _limit_flags(peaks, limits) -> tuple[list, bool | None]:
    """Drive by drive: is the peak above the drive's datasheet limit (None where the limit is missing)?

    The overall flag is True when some drive exceeds its limit, None ("unknown") when none of the
    drives with a limit exceeds it but some drive has none, else False.
    """
    per_drive = [None if np.isnan(lim) else bool(pk > lim) for pk, lim in zip(peaks, limits)]
    if any(f is True for f in per_drive):
        return per_drive, True
    if any(f is None for f in per_drive):
        return per_drive, None
    return per_drive, False


def run_metrics(plant, Ts: float, W, X, U, drives_plant: bool) -> tuple[dict, dict]:
    """Signals and figures of merit of one run from the plant's true states (module docstring).

    Parameters
    ----------
    plant : RobotModel
        The plant's model (its ``R^T T``, ``R`` and drive data).
    Ts : float
    W : ndarray (n, 3)
        Reference at the samples.
    X : ndarray (n, 2i) or (n, 2i + m)
        Plant states (mechanical or with drives).
    U : ndarray (n, m)
        Plant inputs: joint torques (mechanical) or terminal voltages (drives).
    drives_plant : bool
    """
    i, m = plant.dof, plant.n_drives
    d = drive_arrays(plant)
    idx = list(plant.description.driven_joint_indices)
    n = X.shape[0]
    RtT = np.empty((n, i, m))
    theta_d = np.empty((n, m))
    for k in range(n):
        RtT[k] = np.array(plant.input_map(X[k, :i]))
        theta_d[k] = (np.array(plant.null_space(X[k, :i])) @ X[k, i:2 * i])[idx]
    if drives_plant:
        Mk = X[:, 2 * i:]
        tau = Mk * d["N"]
        current = Mk / d["kt"]
        voltage = U
    else:
        tau = U
        current = U / (d["N"] * d["kt"])
        voltage = d["R"] * current + d["ke_ratio"] * theta_d
    anta = antagonistic_torque(RtT, tau)
    err = np.hypot(X[:, 0] - W[:, 0], X[:, 1] - W[:, 1])
    phi_err = np.abs(X[:, 2] - W[:, 2]) if i == 3 else np.zeros(n)
    vpk_d, ipk_d = np.max(np.abs(voltage), axis=0), np.max(np.abs(current), axis=0)
    v_over, v_exceeded = _limit_flags(vpk_d, d["vmax"])
    i_over, i_exceeded = _limit_flags(ipk_d, d["imax"])
    metrics = {
        "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "peak_error_m": float(np.max(err)),
        "peak_orientation_error_rad": float(np.max(phi_err)),
        "sum_tau2_Ts": float(np.sum(tau**2) * Ts),
        "copper_loss_J": float(np.sum(d["R"] * current**2) * Ts),
        "peak_voltage_V": float(np.max(vpk_d)),
        "peak_current_A": float(np.max(ipk_d)),
        "peak_voltage_per_drive_V": [float(v) for v in vpk_d],
        "peak_current_per_drive_A": [float(v) for v in ipk_d],
        "max_voltage_V": [None if np.isnan(v) else float(v) for v in d["vmax"]],
        "max_current_A": [None if np.isnan(v) else float(v) for v in d["imax"]],
        "voltage_limit_exceeded_per_drive": v_over,
        "current_limit_exceeded_per_drive": i_over,
        "voltage_limit_exceeded": v_exceeded,
        "current_limit_exceeded": i_exceeded,
        "rms_antagonistic_Nm": float(np.sqrt(np.mean(anta**2))),
        "peak_antagonistic_Nm": float(np.max(anta)),
        "rms_torque_Nm": float(np.sqrt(np.mean(np.sum(tau**2, axis=1)))),
    }
    signals = {"tau": tau, "current": current, "voltage": voltage, "antagonistic": anta, "error": err}
    return signals, metrics


@dataclass
class ExperimentResult:
    scenario: object         # the RobotScenario
    backend: str
    runs: dict
    summary: dict
    out_dir: Path | None
    figures: list = field(default_factory=list)
    figure_note: str | None = None


def write_run_csv(path: Path, run: ControllerRun, W, drives: bool) -> Path:
    """``<controller>.csv``: time, reference, true pose, measured pose, plant inputs, torques,
    currents, voltages, antagonistic torque and tracking error, one row per sample; for a clipped
    or constrained GPC then the controller's command, its model input ``u_r`` and the solver's
    iterations, active-set size (NaN: not reported) and cap flag."""
    i = W.shape[1]
    m = run.U.shape[1]
    unit = "V" if drives else "Nm"
    coords = ("x", "y", "phi")[:i]
    head = (["t"] + [f"w_{c}" for c in coords] + [f"x_{c}" for c in coords]
            + [f"ymeas_{c}" for c in coords] + [f"u{j + 1}_{unit}" for j in range(m)]
            + [f"tau{j + 1}" for j in range(m)] + [f"i{j + 1}" for j in range(m)]
            + [f"v{j + 1}" for j in range(m)] + ["antagonistic", "error"])
    s = run.signals
    table = np.column_stack([run.t, W, run.X[:, :i], run.Y, run.U, s["tau"], s["current"], s["voltage"],
                             s["antagonistic"], s["error"]])
    if run.record is not None:
        r = run.record
        head += ([f"cmd{j + 1}_{unit}" for j in range(m)] + [f"ur{j + 1}_{unit}" for j in range(m)]
                 + ["qp_iterations", "qp_active", "qp_capped"])
        table = np.column_stack([table, run.command, r["model_input"], r["iterations"], r["active"],
                                 r["capped"].astype(float)])
    return write_csv(path, head, table)


#: The plant each controller's figures come from: the currents (and so the copper losses) of the
#: ideal-drive plant are the static ``tau / (ratio eta k_t)``, those of the drive plant ``M_k / k_t``.
PLANTS = {
    "pid": "plant with DC drives (terminal voltages in; i = M_k / k_t)",
    "gpc-mechanical": "mechanical plant with ideal drives (joint torques in; i = tau / (ratio eta k_t), "
                      "static v = R_a i + k_e ratio theta')",
    "gpc-global": "plant with DC drives (terminal voltages in; i = M_k / k_t)",
}


#: The antagonistic torque the PID must exceed for the conflict claim to be judged, as a multiple of
#: eps times the PID's RMS joint torque: below it the null-space part is the rounding of the
#: projection itself (about 1e-15 of the torque), and comparing two such figures says nothing.
ROUNDING_FLOOR_EPS = 1e3


def scenario_controllers(sc) -> tuple:
    """The controllers of a robot scenario in table order: ``pid``, then ``gpc-<name>`` per ``[gpc.<name>]``."""
    return ("pid", *(f"gpc-{n}" for n in sc.gpc))


def paper_controllers(sc) -> bool:
    """Whether the scenario has exactly the three controllers of ``robot-s-curve`` (the claims' premise)."""
    return (tuple(sc.gpc) in (("mechanical", "global"), ("global", "mechanical"))
            and all(g.plain and g.model == n for n, g in sc.gpc.items()))


def claims(runs: dict, redundant: bool = True) -> list[dict]:
    """The paper's claims with their verdicts: True, False, or None (not judged) when a controller
    the claim speaks of (the PID and each GPC) did not run, or when the claim does not apply: the
    conflict of drives on a robot without redundant drives (``redundant=False``: ``R^T T`` has no
    null space), or with a PID whose antagonistic torque is at rounding level
    (:data:`ROUNDING_FLOOR_EPS`), so that there is no conflict for the GPC to avoid."""
    pid = runs["pid"].metrics if "pid" in runs else None
    gpcs = [n for n in ("gpc-mechanical", "gpc-global") if n in runs]
    ran = [n for n in CONTROLLERS if n in runs]
    missing = [n for n in CONTROLLERS if n not in runs]

    def entry(claim, criterion, key, test, applies=True):
        values = {n: runs[n].metrics[key] for n in ran}
        if missing or not applies:
            holds = None
        else:
            holds = all(test(runs[g].metrics[key], pid[key]) for g in gpcs)
        ratios = ({} if pid is None else
                  {g: (runs[g].metrics[key] / pid[key] if pid[key] > 0 else math.inf) for g in gpcs})
        return {"claim": claim, "criterion": criterion, "quantity": key, "values": values,
                "plants": {n: PLANTS[n] for n in ran}, "ratio_to_pid": ratios,
                "missing_controllers": missing, "applicable": applies, "reproduced": holds}

    conflict_defined = redundant
    if redundant and pid is not None:
        floor = ROUNDING_FLOOR_EPS * np.finfo(float).eps * pid["rms_torque_Nm"]
        conflict_defined = bool(pid["rms_antagonistic_Nm"] > floor)
    return [
        entry("GPC tracks the S-curve with a lower error than decentralised PID",
              "RMS tracking error of each GPC below the PID's", "rms_error_m", lambda g, p: g < p),
        entry("GPC has lower energetic demands (copper losses)",
              "sum R i^2 Ts of each GPC below the PID's", "copper_loss_J", lambda g, p: g < p),
        entry("GPC has lower energetic demands (torques)",
              "sum tau^2 Ts of each GPC below the PID's", "sum_tau2_Ts", lambda g, p: g < p),
        entry("the model-based design avoids the mutual conflict of drives",
              f"RMS antagonistic torque of each GPC below {CONFLICT_FRACTION:.0%} of the PID's",
              "rms_antagonistic_Nm", lambda g, p: g < CONFLICT_FRACTION * p, applies=conflict_defined),
    ]


def summary(prep, backend: str, runs: dict, pid_gains) -> dict:
    """``summary.json`` of a run: settings, every controller's figures of merit and the claims."""
    sc = prep.scenario
    from controllers.experiments.limits_report import gpc_extra, limits_summary

    gp = {k: {"N": g.N, "Nu": g.Nu, "N0": g.N0, "Qy": list(g.Qy), "lambda": g.lam, "observer": g.observer,
              "kalman_sweeps": g.kalman_sweeps, "algorithm": "incremental", "solver": g.solver,
              **gpc_extra(prep, k)}
          for k, g in sc.gpc.items()}
    out = {
        "scenario": sc.name,
        "file": Path(sc.file).name,
        "title": sc.title,
        "backend": backend,
        "Ts": sc.Ts,
        "samples": sc.samples,
        "robot": prep.model.name,
        "plant": prep.plant.name,
        "path_length_m": prep.path_length,
        "trajectory": {"kind": "s-curve", "center": list(sc.trajectory.center),
                       "half_width": sc.trajectory.half_width, "amplitude": sc.trajectory.amplitude,
                       "phi": sc.trajectory.phi, "t_start": sc.trajectory.t_start,
                       "duration": sc.trajectory.duration},
        "noise": {"pose_std": list(sc.pose_std), "joint_std": sc.joint_std, "seed": sc.seed},
        "kalman": {"state_noise": list(sc.kalman_state_noise), "input_noise": list(sc.kalman_input_noise),
                   "measurement_noise": list(sc.kalman_measurement_noise), "tol": sc.kalman_tol,
                   "max_iter": sc.kalman_max_iter},
        "gpc": gp,
        "pid": None if pid_gains is None else {
            "w0": sc.pid_w0, "n_filter": sc.pid_n_filter, "Kp": pid_gains.Kp.tolist(), "Ki": pid_gains.Ki.tolist(),
            "Kd": pid_gains.Kd.tolist(), "Tf": pid_gains.Tf.tolist(), "limit": pid_gains.limit.tolist(),
            "rule": "triple pole at -w0 of J theta'' + b theta' = K v per drive (controllers.robot.pid)"},
        "controllers": {n: {**r.metrics, "rms_error_over_path_length": r.metrics["rms_error_m"] / prep.path_length}
                        for n, r in runs.items()},
        "claims": claims(runs, redundant=prep.plant.n_drives > prep.plant.dof) if paper_controllers(sc) else [],
        "notes": list(sc.notes),
    }
    if not paper_controllers(sc):
        out["limits"] = limits_summary(prep, runs)
    return out


def timing_summary(result: ExperimentResult) -> dict:
    """Control-step time per sample (median, max, as a fraction of ``Ts``) and wall time per run."""
    Ts = result.scenario.Ts
    out = {}
    for n, r in result.runs.items():
        st = r.step_times
        out[n] = {"median_step_s": float(np.median(st)), "max_step_s": float(np.max(st)),
                  "median_fraction_of_Ts": float(np.median(st) / Ts), "wall_time_s": r.wall_time}
    return out


def format_timing(result: ExperimentResult) -> list[str]:
    """One line per controller: control-step time against the sampling period, and wall time."""
    return [f"{n:<16} control step median {1e6 * tm['median_step_s']:9.1f} us = "
            f"{tm['median_fraction_of_Ts']:.3f} Ts, max {1e6 * tm['max_step_s']:9.1f} us; "
            f"run wall time {tm['wall_time_s']:.2f} s"
            for n, tm in timing_summary(result).items()]


# ---------------------------------------------------------------------------------------------
# report and figures
# ---------------------------------------------------------------------------------------------


def _limit_mark(flag: bool | None) -> str:
    return "!" if flag is True else "?" if flag is None else " "


def _format_limits(limits: list) -> str:
    """The drives' limits: one number when all agree, else one per drive ('?' where missing)."""
    texts = ["?" if v is None else f"{v:g}" for v in limits]
    return texts[0] if len(set(texts)) == 1 else "/".join(texts)


def format_table(result: ExperimentResult) -> str:
    """The table of figures of merit, one row per controller, then the claims."""
    s = result.summary
    w = max(16, 1 + max(len(n) for n in s["controllers"]))
    rows = [f"{'controller':<{w}}{'RMS err mm':>11}{'peak mm':>9}{'sum tau^2 Ts':>14}{'R i^2 Ts J':>12}"
            f"{'peak V':>8}{'peak A':>8}{'antag RMS Nm':>14}{'antag peak':>12}"]
    for n, m in s["controllers"].items():
        flag_v = _limit_mark(m["voltage_limit_exceeded"])
        flag_i = _limit_mark(m["current_limit_exceeded"])
        rows.append(f"{n:<{w}}{1e3 * m['rms_error_m']:>11.4f}{1e3 * m['peak_error_m']:>9.4f}"
                    f"{m['sum_tau2_Ts']:>14.5g}{m['copper_loss_J']:>12.5g}{m['peak_voltage_V']:>7.3g}{flag_v}"
                    f"{m['peak_current_A']:>7.3g}{flag_i}{m['rms_antagonistic_Nm']:>14.4g}"
                    f"{m['peak_antagonistic_Nm']:>12.4g}")
    any_m = next(iter(s["controllers"].values()))
    rows.append(f"(path length {1e3 * s['path_length_m']:.1f} mm; '!' marks a drive's peak above its datasheet "
                f"limit {_format_limits(any_m['max_voltage_V'])} V / {_format_limits(any_m['max_current_A'])} A, "
                f"'?' a drive without a limit and none above; plant {s['plant']}, "
                f"model {s['robot']}, backend {s['backend']})")
    plants = {}
    for c in s["claims"]:
        vals = ", ".join(f"{k} {v:.4g}" for k, v in c["values"].items())
        if not c.get("applicable", True):
            verdict, why = "NOT APPLICABLE", ("; no conflict to avoid: the drives are not redundant (R^T T has no "
                                              "null space) or the PID's antagonistic torque is at rounding level")
        else:
            verdict = ("NOT JUDGED" if c["reproduced"] is None else
                       "REPRODUCED" if c["reproduced"] else "NOT REPRODUCED")
            why = f"; not judged: {', '.join(c['missing_controllers'])} did not run" if c["reproduced"] is None else ""
        rows.append(f"{verdict:<15} {c['claim']}: {c['criterion']} ({c['quantity']}: {vals}{why})")
        for n, p in c["plants"].items():
            if n not in plants.setdefault(p, []):
                plants[p].append(n)
    if plants:
        rows.append("(the claims' figures come from: "
                    + "; ".join(f"{', '.join(ns)}: {p}" for p, ns in plants.items()) + ")")
    for line in s.get("limits", {}).get("statements", []):
        rows.append(line)
    return "\n".join(rows)


def draw_figures(plt, prep, runs: dict, out: Path) -> list[Path]:
    """``path.png``, ``error.png`` and ``torques.png`` of a run."""
    files = []
    W = prep.W[: prep.scenario.samples]
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(1e3 * W[:, 0], 1e3 * W[:, 1], "k--", lw=2, label="reference")
    for n, r in runs.items():
        ax.plot(1e3 * r.X[:, 0], 1e3 * r.X[:, 1], lw=1, label=n)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    ax.set_title("platform path")
    files.append(save_figure(fig, out / "path.png", bbox_inches="tight"))
    fig, ax = plt.subplots(figsize=(8, 4))
    for n, r in runs.items():
        ax.semilogy(r.t, np.maximum(1e3 * r.signals["error"], 1e-9), lw=1, label=n)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|position error| (mm)")
    ax.legend()
    ax.set_title("tracking error")
    files.append(save_figure(fig, out / "error.png", bbox_inches="tight"))
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.6 * len(runs)), sharex=True, squeeze=False)
    for ax, (n, r) in zip(axes[:, 0], runs.items()):
        for j in range(r.signals["tau"].shape[1]):
            ax.plot(r.t, r.signals["tau"][:, j], lw=1, label=f"tau{j + 1}")
        ax.set_ylabel("joint torque (Nm)")
        ax.set_title(n)
        ax.legend(ncol=4, fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    files.append(save_figure(fig, out / "torques.png", bbox_inches="tight"))
    if not paper_controllers(prep.scenario):
        from controllers.experiments.limits_report import draw_limit_figures

        files += draw_limit_figures(plt, prep, runs, out)
    return files


