"""The limits part of a robot run's report: the drives' limits against every sample, computed from the logs.

For a robot scenario other than the paper's three controllers (:func:`robot_report.paper_controllers`),
``summary.json`` gains ``limits``: per controller the samples whose terminal voltage or current
exceeds the drive's datasheet value and by how much, for a constrained GPC the largest violation
of its own hard input bounds (on the model input: the compensated voltage ``u_r`` of the global
model, whose terminal voltage is ``v = u_r + u_e`` with the back-EMF ``u_e`` of the estimate, or the
joint torque of the mechanical model) and its solver's iterations, for a clipped GPC the samples
the clip acted on; then the tracking error of each constrained GPC against the clipped
(otherwise unconstrained) one, and sentences stating all of it with the numbers.

A GPC with a limits table (:mod:`controllers.experiments.limits_table`) also gets the sentences
saying which form each limit took, its terminal-voltage bound checked on the applied voltages, and,
where the current is a hard bound on ``u_r``, the measured departure of the plant's current from
``u_r / R_a`` (the back-EMF compensation's error and what the sampling does not see: what a margin
must cover). ``summary["limits"]["claim"]`` judges "the constrained GPC keeps the plant within its
drives' limits" on the plant's currents and terminal voltages at every sample, for every GPC with a
limits table.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.engine.output import save_figure

__all__ = ["ROUNDING_EPS", "gpc_extra", "limits_summary", "draw_limit_figures", "per_drive"]

#: A hard bound holds "to rounding" when no sample exceeds it by more than this many eps of the bound.
ROUNDING_EPS = 16


def gpc_extra(prep, name: str) -> dict:
    """The summary's extra keys of ``[gpc.<name>]``: model, clip and resolved bounds, when not the paper's."""
    g = prep.scenario.gpc[name]
    out = {}
    if g.model != name:
        out["model"] = g.model
    if g.clip is not None:
        out["clip"] = {"at": g.clip, "limit": prep.clip[name].tolist()}
    c = prep.constraints.get(name)
    if c is not None:
        cons = {k: getattr(c, k).tolist() for k in ("u_min", "u_max", "du_min", "du_max", "u_out_min", "u_out_max",
                                                     "z_min", "z_max", "soft_weight") if getattr(c, k) is not None}
        if c.z_output_offset:  # the terminal voltage's rows, then any soft current rows
            m = c.Dz.shape[1]
            cons["z"] = ["voltage"] * m + ["current"] * (c.Dz.shape[0] - m)
        elif c.Cz is not None:
            cons["z"] = "current"
        cons["max_iter"] = c.max_iter if c.max_iter is not None else 1000
        if c.max_active is not None:     # else the decision variables (the default)
            cons["max_active"] = c.max_active
        out["constraints"] = cons
    if g.limits is not None:
        out["limits"] = {"table": {k: (list(v) if isinstance(v, tuple) else v) for k, v in g.limits.items()
                                   if v is not None},
                         "formulation": list(prep.limit_notes.get(name, []))}
    return out


def _excess(values, limits) -> tuple[float, int]:
    """Largest ``|value| - limit`` over samples and drives (<= 0: within) and the samples above."""
    over = np.abs(values) - limits
    return float(np.max(over)), int(np.count_nonzero(np.any(over > 0, axis=1)))


def limits_summary(prep, runs: dict) -> dict:
    """``summary["limits"]``: the drives' limits against every sample of every run (module docstring)."""
    sc = prep.scenario
    per = {}
    baseline = None
    for n, r in runs.items():
        m = r.metrics
        vmax = np.array([np.nan if v is None else v for v in m["max_voltage_V"]])
        imax = np.array([np.nan if v is None else v for v in m["max_current_A"]])
        v_ex, v_n = _excess(r.signals["voltage"], vmax)
        i_ex, i_n = _excess(r.signals["current"], imax)
        e = {"voltage_excess_V": v_ex, "samples_over_voltage": v_n, "current_excess_A": i_ex,
             "samples_over_current": i_n, "samples": int(r.t.size)}
        gname = n.removeprefix("gpc-")
        g = sc.gpc.get(gname) if n != "pid" else None
        if g is not None and g.clip is not None:
            e["samples_clipped"] = int(np.count_nonzero(np.any(r.command != r.U, axis=1)))
            e["peak_command_V"] = float(np.max(np.abs(r.command)))
            baseline = baseline or n
        c = prep.constraints.get(gname) if g is not None else None
        if c is not None:
            ur = r.record["model_input"]
            lo = -np.inf if c.u_min is None else c.u_min
            hi = np.inf if c.u_max is None else c.u_max
            e["input_bound_excess"] = float(np.max(np.maximum(ur - hi, lo - ur)))
            e["input_bound_rounding"] = _rounding(lo, hi)
            e["input_bound_unit"] = "V (u_r)" if g.model == "global" else "Nm"
            e["peak_model_input"] = float(np.max(np.abs(ur)))
            it = r.record["iterations"]
            e["qp_iterations"] = {"max": int(np.max(it)), "mean": float(np.mean(it)),
                                  "samples_with_iterations": int(np.count_nonzero(it > 0)),
                                  "samples_capped": int(np.count_nonzero(r.record["capped"]))}
            act = r.record["active"]
            if np.all(np.isfinite(act)):
                e["qp_active"] = {"max": int(np.max(act)), "samples_active": int(np.count_nonzero(act > 0))}
            if c.u_out_max is not None:      # the terminal voltage: the applied input
                e["terminal_bound_excess_V"] = float(np.max(np.maximum(r.U - c.u_out_max, c.u_out_min - r.U)))
                e["terminal_bound_rounding"] = _rounding(c.u_out_min, c.u_out_max)  # u + v0: summed in floating point
            if g.limits is not None:
                e.update(_current_departure(prep, g, c, r))
                st = prep.stated_limits.get(gname, {})
                for key, sig, unit in (("current", "current", "A"), ("voltage", "voltage", "V")):
                    if st.get(key) is not None:
                        e[f"stated_{key}_limit_{unit}"] = st[key].tolist()
                        e[f"stated_{key}_excess_{unit}"] = _excess(r.signals[sig], st[key])[0]
        per[n] = e
    out = {"controllers": per, "baseline": baseline}
    if baseline is not None:
        b = runs[baseline].metrics
        out["tracking_against_baseline"] = {
            n: {"rms_error_ratio": r.metrics["rms_error_m"] / b["rms_error_m"],
                "peak_error_ratio": r.metrics["peak_error_m"] / b["peak_error_m"]}
            for n, r in runs.items() if n != baseline}
    out["statements"] = _statements(runs, per, out)
    judged = [n for n in runs if n != "pid" and sc.gpc[n.removeprefix("gpc-")].limits is not None]
    for n in judged:
        out["statements"].append(f"{n}: its limits table: " + "; ".join(prep.limit_notes.get(n.removeprefix("gpc-"), [])))
    if judged:
        within = {n: bool(all(per[n].get(f"stated_{k}", -1.0) <= 0 for k in ("current_excess_A", "voltage_excess_V")))
                  for n in judged}
        out["claim"] = {"statement": "the constrained GPC keeps the plant within its drives' limits (every sample, "
                                     "every drive, the plant's current and terminal voltage against the limits its "
                                     "table states)",
                        "per_controller": within, "verdict": all(within.values())}
    return out


def per_drive(values, spec: str = ".4g") -> str:
    """One number when every drive's is the same, else the list, each formatted by ``spec``."""
    v = np.atleast_1d(np.asarray(values, dtype=float))
    return f"{v[0]:{spec}}" if np.all(v == v[0]) else "[" + ", ".join(f"{x:{spec}}" for x in v) + "]"


def _rounding(lo, hi) -> float:
    """What "within a bound to rounding" allows: :data:`ROUNDING_EPS` eps of the largest finite bound.

    An input on its bound comes out of the active-set solve within a few eps of it (measured: 0.12
    eps |bound|), and an applied input ``u + v0`` on its bound within an eps of the sum.
    """
    finite = np.concatenate([np.abs(b[np.isfinite(b)]) for b in (np.atleast_1d(lo), np.atleast_1d(hi))])
    return float(ROUNDING_EPS * np.finfo(float).eps * (np.max(finite) if finite.size else 0.0))


def _current_departure(prep, g, c, r) -> dict:
    """Where the current is a hard bound on ``u_r`` (global model): how far the plant's current of a
    sample departs from the input's ``u_r / R_a``, largest over samples and drives (A, and as a
    share of the limit)."""
    if g.model != "global" or g.limits.get("current") is None or c.u_max is None:
        return {}
    R = np.array([j.drive.resistance for j in prep.model.description.driven_joints])  # the bound's R_a
    ur = r.record["model_input"]
    dep = np.abs(r.signals["current"][1:] - ur[:-1] / R)
    limit = np.array(r.metrics["max_current_A"], dtype=float)
    return {"current_departure_A": float(np.max(dep)), "current_departure_share": float(np.max(dep / limit))}


def _statements(runs, per, out) -> list[str]:
    lines = []
    base = out["baseline"]
    for n, e in per.items():
        m = runs[n].metrics
        vmax, imax = m["max_voltage_V"][0], m["max_current_A"][0]
        head = (f"{n}: peak terminal voltage {m['peak_voltage_V']:.3g} V (limit {vmax:g} V, over it on "
                f"{e['samples_over_voltage']} of {e['samples']} samples); peak current {m['peak_current_A']:.3g} A "
                f"(limit {imax:g} A, ")
        head += (f"exceeded by up to {e['current_excess_A']:.3g} A on {e['samples_over_current']} samples)"
                 if e["samples_over_current"] else "within it at every sample)")
        if "samples_clipped" in e:
            head += (f"; the clip acted on {e['samples_clipped']} samples (peak command {e['peak_command_V']:.3g} V"
                     + (", so this run is the unconstrained GPC's)" if e["samples_clipped"] == 0 else ")"))
        if "input_bound_excess" in e:
            ok = ("within them at every sample" if e["input_bound_excess"] <= 0 else
                  "within them to rounding at every sample" if e["input_bound_excess"] <= e["input_bound_rounding"]
                  else "OUTSIDE them")
            head += (f"; its hard input bounds ({e['input_bound_unit']}): {ok} (largest excess "
                     f"{e['input_bound_excess']:.3g}, peak {e['peak_model_input']:.4g})")
            q = e["qp_iterations"]
            head += (f"; QP iterations max {q['max']}, mean {q['mean']:.3g}, cap reached on {q['samples_capped']} "
                     f"samples")
        if "terminal_bound_excess_V" in e:
            x = e["terminal_bound_excess_V"]
            ok = ("within it" if x <= 0 else "within it to rounding" if x <= e["terminal_bound_rounding"]
                  else "OUTSIDE it")
            head += f"; its terminal-voltage bound: {ok} (largest excess {x:.3g} V)"
        for key, unit in (("current", "A"), ("voltage", "V")):
            if f"stated_{key}_excess_{unit}" in e:
                x = e[f"stated_{key}_excess_{unit}"]
                head += (f"; against its stated {key} limit {per_drive(e[f'stated_{key}_limit_{unit}'], 'g')} {unit}: "
                         + ("within it at every sample" if x <= 0 else f"OVER it by up to {x:.3g} {unit}"))
        if "current_departure_A" in e:
            head += (f"; the plant's current departs from u_r / R_a by at most {1e3 * e['current_departure_A']:.3g} mA "
                     f"({100 * e['current_departure_share']:.3g} % of the limit)")
        if base is not None and n != base:
            t = out["tracking_against_baseline"][n]
            head += (f"; RMS tracking error {1e3 * m['rms_error_m']:.4g} mm = {t['rms_error_ratio']:.4g} x "
                     f"{base}'s, peak {t['peak_error_ratio']:.4g} x")
        lines.append(head)
    return lines


def draw_limit_figures(plt, prep, runs: dict, out: Path) -> list[Path]:
    """``voltage.png`` and ``current.png`` (every drive against its limits) and ``qp.png``
    (the constrained solver's iterations per sample, and the active-set size where reported)."""
    files = []
    for key, unit, limit_key, fname in (("voltage", "V", "max_voltage_V", "voltage.png"),
                                        ("current", "A", "max_current_A", "current.png")):
        fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.4 * len(runs)), sharex=True, squeeze=False)
        for ax, (n, r) in zip(axes[:, 0], runs.items()):
            sig = r.signals[key]
            for j in range(sig.shape[1]):
                ax.plot(r.t, sig[:, j], lw=0.8, label=f"drive {j + 1}")
            for lim in {v for v in r.metrics[limit_key] if v is not None}:
                ax.axhline(lim, color="k", ls="--", lw=0.8)
                ax.axhline(-lim, color="k", ls="--", lw=0.8)
            ax.set_ylabel(f"{key} ({unit})")
            ax.set_title(n, fontsize=9)
            ax.legend(ncol=4, fontsize=7)
        axes[-1, 0].set_xlabel("t (s)")
        files.append(save_figure(fig, out / fname, bbox_inches="tight"))
    constrained = {n: r for n, r in runs.items() if r.record is not None and prep.constraints.get(n[4:]) is not None}
    if constrained:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for n, r in constrained.items():
            ax.step(r.t, r.record["iterations"], where="post", lw=0.8, label=f"{n}: iterations")
            if np.all(np.isfinite(r.record["active"])):
                ax.step(r.t, r.record["active"], where="post", lw=0.8, ls="--", label=f"{n}: active set size")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("per sample")
        ax.set_title("constrained GPC: active-set iterations (and active-set size where reported)")
        ax.legend(fontsize=7)
        files.append(save_figure(fig, out / "qp.png", bbox_inches="tight"))
    return files
