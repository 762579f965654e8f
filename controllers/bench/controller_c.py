"""The rows of ``gpcgen bench controller --backend c``: each family's run, progress and table.

The command line's ``bench controller --backend c`` calls :func:`run_rows` and writes its payload.
"""

from __future__ import annotations


def run_rows(quick: bool, which: str = "all", acados: bool = True, horizons=None, echo=print,
             progress=print) -> dict:
    """Run and print the constrained, long-horizon and unconstrained rows that ``which`` selects.

    The constrained rows end with the measured worst case over them and over every shipped
    constrained scenario (:mod:`controllers.bench.worst_case`).

    Parameters
    ----------
    quick : bool
        Few repetitions (a smoke run).
    which : {"all", "constrained", "horizons", "stress", "unconstrained"}
    acados : bool
        Long horizons and stress rows: time acados too.
    horizons : tuple of int or None
        Long horizons: these instead of the default ones.
    echo, progress : callable of str
        Where the tables go, and the progress lines (the command line's standard output and error).

    Returns
    -------
    dict
        The payload of ``--json``: ``backend``, ``quick`` and each family's rows.
    """
    from controllers.bench.compiled_loop import format_c_rows, rows_as_dicts, run_c_benchmarks
    from controllers.bench.qp_peers import format_qp_rows, qp_as_dict, run_qp_benchmarks

    def row_progress(r):
        progress(f"  {r.robot} {r.kind} N={r.N} Nu={r.Nu}: median {r.median_us:.1f} us")

    def qp_progress(r):
        progress(f"  platform-4rrr global N={r.N} Nu={r.Nu} {r.case}: median {r.median_us:.1f} us")

    payload = {"backend": "c", "quick": quick}
    if which in ("all", "constrained"):
        progress("backend c, constrained: platform-4rrr with bounds, against DAQP and OSQP ...")
        qp = run_qp_benchmarks(quick=quick, progress=qp_progress)
        echo("backend c, constrained GPC (platform-4rrr, global model; bounds on the voltages and their increments)")
        echo(format_qp_rows(qp))
        payload["constrained"] = qp_as_dict(qp)
        from controllers.bench.worst_case import collect, format_worst, worst_as_dict

        progress("backend c, constrained: the worst case over these rows and the constrained scenarios ...")
        worsts, notes = collect(qp, quick=quick, progress=progress)
        echo("")
        echo(format_worst(worsts, notes, quick))
        payload["worst_case"] = worst_as_dict(worsts, notes)
        if which == "all":
            echo("")
    if which in ("all", "horizons"):
        from controllers.bench.horizons import run_horizon_benchmarks
        from controllers.bench.horizon_report import format_horizon, horizon_as_dict

        progress("backend c, long horizons: platform-4rrr per solver, against acados ...")
        hb = run_horizon_benchmarks(quick=quick, horizons=horizons, acados=acados, progress=progress)
        echo("backend c, long horizons (platform-4rrr, global model; per solver, without and with bounds)")
        echo(format_horizon(hb))
        payload["horizons"] = horizon_as_dict(hb)
        if which == "all":
            echo("")
    if which in ("all", "stress"):
        from controllers.bench.stress import format_stress, run_stress_benchmarks, stress_as_dict

        progress("backend c, stress: a step at home binding tens of bounds, against acados and DAQP ...")
        sb = run_stress_benchmarks(quick=quick, acados=acados, progress=progress)
        echo("backend c, stress (platform-4rrr, global model; a step that binds tens of bounds; per solver)")
        echo(format_stress(sb))
        payload["stress"] = stress_as_dict(sb)
        if which == "all":
            echo("")
    if which in ("all", "unconstrained"):  # the same print-a-table steps as the constrained rows above
        progress("backend c (compiled loop, -O2); building and timing, this takes a few minutes ...")
        rows = run_c_benchmarks(quick=quick, progress=row_progress)
        echo("backend c (compiled GPC + square-root Kalman loop, incremental, corrector-predictor, 1 kHz)")
        echo(format_c_rows(rows))
        payload["rows"] = rows_as_dicts(rows)
    return payload
