"""The problem the benchmark gives acados: its JSON round trip and its posing, checked without acados.

The driver (:mod:`controllers.bench.peers.acados_driver`) poses the incremental GPC problem as an optimal
control problem with ``Nu`` shooting intervals and the outputs after ``Nu`` as a terminal cost
(the zero increments after the control horizon eliminated). Here that posing is condensed by hand
(the states as affine functions of the increments) and solved densely, with quadprog when it has
bounds, and its sequence is compared with the numpy GPC's (:class:`controllers.gpc.controller.GPC`) on the
same model with an affine term, which must be the same QP exactly.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers.gpc.controller import GPC
from controllers.bench.peers.acados_driver import FIELDS, ProblemError, load_problem, problem_dict, stage_layout


def _problem(N: int, Nu: int, bounded: bool, seed: int = 3) -> dict:
    rng = np.random.default_rng(seed)
    nx, nu, ny = 5, 2, 2
    A = rng.normal(size=(nx, nx))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    B, C = rng.normal(size=(nx, nu)), rng.normal(size=(ny, nx))
    e = 0.05 * rng.normal(size=nx)
    Qy, Qu = np.diag([3.0, 1.5]), 0.2 * np.eye(nu)
    x0, u_prev = rng.normal(size=nx + nu), 0.1 * rng.normal(size=nu)
    w = rng.normal(size=(N, ny))
    bounds = {}
    if bounded:
        bounds = dict(du_min=np.full(nu, -0.05), du_max=np.full(nu, 0.08), u_min=u_prev - 0.1, u_max=u_prev + 0.12)
    return problem_dict(A, B, C, e, Qy, Qu, N, 1, Nu, x0, u_prev, w, **bounds)


def _solve_posing(p: dict) -> np.ndarray:
    """The driver's posing condensed by hand: ``x_i = X0_i + G_i z`` over the increments ``z``."""
    lay = stage_layout(p)
    Ag, Bg, Cg, eg = lay["Ag"], lay["Bg"], lay["Cg"], lay["eg"]
    nxg, nu, Nu, nx = Ag.shape[0], Bg.shape[1], p["Nu"], lay["nx"]
    n = Nu * nu
    X0, G = p["x0"].copy(), np.zeros((nxg, n))
    H, g = np.zeros((n, n)), np.zeros(n)
    rows, lo, hi = [], [], []
    for i in range(Nu + 1):
        if i >= 1 and lay["lbx"] is not None:  # the u(k-1) part of the state at node i
            rows.append(G[nx:])
            lo.append(lay["lbx"][i - 1] - X0[nx:])
            hi.append(lay["ubx"][i - 1] - X0[nx:])
        if i == Nu:
            M, m0, W, ref = lay["Vx_e"] @ G, lay["Vx_e"] @ X0, lay["W_e"], lay["yref_e"]
        else:
            E = np.zeros((nu, n))
            E[:, i * nu:(i + 1) * nu] = np.eye(nu)
            M = np.vstack([Cg @ G, E])
            m0, W, ref = np.r_[Cg @ X0, np.zeros(nu)], lay["W"][i], lay["yref"][i]
            if lay["lbu"] is not None:
                rows.append(E)
                lo.append(lay["lbu"][i])
                hi.append(lay["ubu"][i])
        H += M.T @ W @ M
        g += M.T @ W @ (m0 - ref)
        if i < Nu:
            X0, G = Ag @ X0 + eg, Ag @ G + Bg @ E
    if not rows:
        return np.linalg.solve(H, -g).reshape(Nu, nu)
    import quadprog

    L = np.vstack(rows)
    Cq = np.vstack([L, -L]).T
    bq = np.concatenate([np.concatenate(lo), -np.concatenate(hi)])
    return quadprog.solve_qp(H, -g, Cq, bq)[0].reshape(Nu, nu)


def _solve_gpc(p: dict) -> np.ndarray:
    """The numpy GPC on the same problem, the affine term's free response taken off the reference."""
    A, B, C, e = p["A"], p["B"], p["C"], p["e"]
    bounds = {k: p[k] for k in ("du_min", "du_max", "u_min", "u_max") if p[k] is not None}
    gpc = GPC(A, B, C, N=p["N"], Nu=p["Nu"], N0=p["N0"], Qy=p["Qy"], Qu=p["Qu"], incremental=True, **bounds)
    fe, x = np.zeros_like(p["w"]), np.zeros(A.shape[0])
    for i in range(p["N"]):
        x = A @ x + e
        fe[i] = C @ x
    return np.array(gpc.solve(p["x0"], p["w"] - fe, u_prev=p["u_prev"]).sequence)


def test_problem_round_trip_through_json():
    d = _problem(8, 3, bounded=True)
    p = load_problem(json.loads(json.dumps(d)))
    assert set(p) == set(FIELDS)
    for name, value in d.items():
        if isinstance(value, list):
            np.testing.assert_array_equal(p[name], np.array(value), err_msg=name)
        else:
            assert p[name] == value, name
    assert load_problem(json.loads(json.dumps(_problem(8, 3, bounded=False))))["u_min"] is None


@pytest.mark.parametrize("edit, field", [
    ({"solver": "hpipm"}, "unknown fields ['solver']"),
    ({"format": "other"}, "format"),
    ({"N0": 8}, "N, N0, Nu"),
    ({"Nu": 9}, "N, N0, Nu"),
    ({"N": 8.0}, "N:"),
    ({"w": [[0.0, 0.0]] * 7}, "w: expected shape (8, 2)"),
    ({"x0": [0.0] * 5}, "x0: expected shape (7,)"),
    ({"e": None}, "e: missing"),
    ({"u_max": None}, "u_min, u_max: expected both or neither"),
    ({"du_min": [1.0, 1.0]}, "du_min, du_max: expected du_min <= du_max"),
    ({"A": [[float("nan")] * 5] * 5}, "A: expected finite numbers"),
    ({"condensing": "dense"}, "condensing: expected one of ['full', 'partial']"),
])
def test_a_bad_problem_names_its_field(edit, field):
    d = {**_problem(8, 3, bounded=True), **edit}
    with pytest.raises(ProblemError) as info:
        load_problem(d)
    assert field in str(info.value), str(info.value)


@pytest.mark.parametrize("N, Nu", [(8, 7), (8, 3), (8, 1), (8, 8), (3, 2)])
@pytest.mark.parametrize("bounded", [False, True])
def test_the_posing_is_the_gpc_problem(N, Nu, bounded):
    """Eliminated increments after Nu and the terminal cost of the held input: the numpy GPC's sequence."""
    p = load_problem(_problem(N, Nu, bounded))
    ours, posed = _solve_gpc(p), _solve_posing(p)
    scale = max(1.0, float(np.max(np.abs(ours))))
    assert np.max(np.abs(posed - ours)) <= 1e-8 * scale, (posed, ours)
    if bounded:  # a bound binds, or the check says nothing about the bounds' posing
        assert np.max(np.abs(_solve_posing(load_problem(_problem(N, Nu, False)))
                             - posed)) > 1e-6


def test_the_posing_has_no_bounds_without_the_problems():
    lay = stage_layout(load_problem(_problem(8, 3, bounded=False)))
    assert lay["lbu"] is None and lay["lbx"] is None
    assert lay["W"].shape[0] == 3 and lay["Vx_e"].shape[0] == (8 - 3 + 1) * 2


def test_the_driver_refuses_bad_arguments_before_loading_acados(tmp_path, capsys):
    from controllers.bench.peers.acados_driver import main

    path = tmp_path / "p.json"
    path.write_text(json.dumps({**_problem(8, 3, bounded=False), "Nu": 0}))
    with pytest.raises(SystemExit):
        main([str(path), str(tmp_path), "--repeats", "0"])
    assert "--repeats: expected an integer >= 1, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(path)])
    assert "PROBLEM and WORKDIR" in capsys.readouterr().err
    with pytest.raises(ProblemError, match="N, N0, Nu"):
        main([str(path), str(tmp_path)])


def test_a_missing_environment_is_a_one_line_reason(tmp_path):
    from controllers.bench.peers.acados_peer import PeerUnavailable, acados_python

    with pytest.raises(PeerUnavailable) as info:
        acados_python(tmp_path / "no-venv", install=False)
    assert "\n" not in str(info.value) and "not installed" in str(info.value)
