"""Single robot steps of the loop against the criterion built element by element, and robots in the loop.

The numpy twin of the compiled loop (:class:`controllers.loop.reference.ReferenceLoop`) is held, one sample
at a time, to a reference that shares no code with it: the generalised mass matrix, gravity force
and input map come from energies written body by body from the robot file
(``robot_reference.py``), the drives' electrical rows and the back-EMF voltage from the file's
datasheet numbers, the zero-order hold from ``scipy.linalg.expm`` of the augmented matrix, and the
move from ``numpy.linalg.lstsq`` on the criterion of paper 000 eq 9, written by stepping the
sampled model forward with the decision vector. Only the velocity block ``A22`` of the exact
linearisation (paper 001 eqs 13-20, a factorisation the model chooses) and the filter gain (checked
against the DARE elsewhere) are taken from the code under test.

The robots run vertical as well (gravity along -y) so that the force offset and the affine term
are exercised, on the mechanical model (joint torques in, ``F0 = R^T g_r``) and on the global one
(compensated voltages in, ``c = [0; Mr^-1 R^T g_r; 0]``, output offset the back-EMF ``u_e``).
Then the redundant five-bar and the 4-RRR platform run short closed loops on both backends.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from controllers.engine import harness
from controllers.bench import robot_cases
from controllers.loop.model import LoopSettings, robot_model
from controllers.loop.reference import ReferenceLoop
from modelgen.description import load_description
from modelgen.model import build

from robot_reference import ReferenceRobot
from conftest import slow_beyond

EPS = np.finfo(float).eps
#: The step's move against lstsq: |u - u_ref| <= STEP_FACTOR eps kappa (1 + kappa rho) |u_ref|-scale,
#: the least-squares perturbation bound (Golub & Van Loan thm 5.3.1) on the column-equilibrated
#: criterion, with a factor for the model data's own rounding (the model is evaluated by two
#: independent constructions, each to a few eps: measured ratios of error to bound below 0.1).
STEP_FACTOR = 10.0
#: The next prior against the reference's prediction: a few eps of the state, times the gain of
#: the sampled model's entries (measured up to 3e-15 relative).
PRIOR_RTOL = 1e-13

ROBOTS = ["fivebar", "fivebar-redundant", "platform-4rrr"]
GENERATED = Path(__file__).resolve().parent.parent / "generated"


def _setup(name, kind, incremental, observer, gravity, out_dir, N=8, Nu=3, N0=1):
    desc = load_description(name)
    if gravity:
        desc = dataclasses.replace(desc, gravity=(0.0, -9.81))
    robot = build(desc)
    if gravity:
        spec = robot_model(robot, kind, out_dir=out_dir)
    else:
        spec = robot_model(robot, kind, source=GENERATED / name / f"{robot.prefix}.c")
    i, nx, nu = robot.dof, spec.nx, spec.nu
    nxp = nx + (nu if incremental else 0)
    sq = [1e-6] * i + [1e-4] * i + [1e-3] * (nx - 2 * i)
    G = None
    if incremental:
        # the random walk enters through pinv of the input's effect on the pose (as the shipped
        # robot scenarios): the internal-force direction of a redundant robot is not detectable
        T = np.array(robot.input_map(robot.home))
        if kind == "global":
            T = T @ np.diag([d[4] * d[5] for d in ReferenceRobot(desc).drive_constants()])
        G = np.zeros((nxp, nx + i))
        G[:nx, :nx] = np.eye(nx)
        G[nx:, nx:] = np.linalg.pinv(T)
        sq += [1e-2] * i
    x0 = np.zeros(nxp)
    x0[:i] = robot.home
    settings = LoopSettings.make(spec, N=N, Nu=Nu, N0=N0 if incremental else 0, incremental=incremental, Ts=1e-3,
                                 observer=observer, Qy=np.linspace(1e3, 2e3, i), Qu=np.linspace(0.05, 0.1, nu),
                                 G=G, Sq=np.diag(sq), Sr=1e-5 * np.eye(i), x0=x0, kalman_sweeps=1,
                                 kalman_tol=1e-10, kalman_max_iter=100_000)
    return robot, spec, settings


class StepReference:
    """The sampled model at the prior ``X`` and the criterion of one sample, element by element."""

    def __init__(self, ref: ReferenceRobot, robot, kind, X, Ts):
        i = ref.dof
        x, xd = X[:i], X[i:2 * i]
        Mr, Fg, T = ref.reduced(x)
        Minv = np.linalg.inv(Mr)
        drives = ref.drive_constants()
        m = len(drives)
        if kind == "mechanical":
            A22 = np.array(robot.exact_linearization(X)[0], dtype=float)[i:, i:]
            Ac = np.block([[np.zeros((i, i)), np.eye(i)], [np.zeros((i, i)), A22]])
            Bc = np.vstack([np.zeros((i, i)), Minv]) @ T                 # torques in
            c = np.concatenate([np.zeros(i), Minv @ Fg])                   # gravity: the force offset
            self.offset = np.zeros(m)
        else:
            A22 = np.array(robot.global_linearization(X)[0], dtype=float)[i:2 * i, i:2 * i]
            ratio_eta = np.diag([d[4] * d[5] for d in drives])
            Ac = np.block([
                [np.zeros((i, i)), np.eye(i), np.zeros((i, m))],
                [np.zeros((i, i)), A22, Minv @ T @ ratio_eta],
                [np.zeros((m, 2 * i)), -np.diag([d[0] / d[1] for d in drives])],
            ])
            Bc = np.vstack([np.zeros((2 * i, m)), np.diag([d[2] / d[1] for d in drives])])
            c = np.concatenate([np.zeros(i), Minv @ Fg, np.zeros(m)])
        n, nu = Ac.shape[0], Bc.shape[1]
        aug = np.zeros((n + nu + 1, n + nu + 1))
        aug[:n, :n], aug[:n, n:n + nu], aug[:n, -1] = Ac, Bc, c
        E = scipy.linalg.expm(aug * Ts)
        self.A, self.B, self.e = E[:n, :n], E[:n, n:n + nu], E[:n, -1]
        self.kind, self.i = kind, i


    def residual(self, X, u_prev, W, s, z, free=True):
        """Residual of eq 9 for decision ``z`` (Nu * nu): ``Qy (y(k+j) - w(k+j))`` for ``j > N0``, ``Qu z_j``.

        Absolute: ``u(k+j) = z_j`` held after ``Nu``; incremental: ``u(k+j) = u(k+j-1) + z_j``.
        With ``free=False`` the state, the previous input, the reference and the affine term are
        zero (the linear part, the columns of the criterion's matrix).
        """
        nu = self.B.shape[1]
        zs = np.asarray(z).reshape(s.Nu, nu)
        x = X.copy() if free else np.zeros_like(X)
        u = (u_prev.copy() if free else np.zeros(nu)) if s.incremental else None
        e = self.e if free else np.zeros_like(self.e)
        Qy, Qu = np.diag(s.Qy).copy() if np.ndim(s.Qy) == 2 else s.Qy, np.diag(s.Qu) if np.ndim(s.Qu) == 2 else s.Qu
        r = []
        for j in range(s.N):
            if s.incremental:
                u = u + zs[j] if j < s.Nu else u
            else:
                u = zs[min(j, s.Nu - 1)]
            x = self.A @ x + self.B @ u + e
            if j >= s.N0:
                r.extend(Qy * (x[:self.i] - (W[j] if free else 0.0)))
        for j in range(s.Nu):
            r.extend(Qu * zs[j])
        return np.array(r)

    def solve(self, X, u_prev, W, s):
        """Minimiser ``z`` of eq 9 by lstsq on equilibrated columns, and the first move's error bound.

        The bound is the least-squares perturbation bound for relative data errors of ``STEP_FACTOR
        eps``: ``kappa (|b_terms| / |M/d| + |z d| (1 + kappa rho))`` in the scaled variables ``z d``.
        The right side is a difference of a free response and the reference, both much larger than
        their difference, so its data error is eps times their sizes ``|b_terms|``, not times ``|b|``.
        """
        nu = self.B.shape[1]
        n = s.Nu * nu
        M = np.column_stack([self.residual(X, u_prev, W, s, col, free=False) for col in np.eye(n)])
        b = -self.residual(X, u_prev, W, s, np.zeros(n))
        d = np.linalg.norm(M, axis=0)
        zs, *_ = np.linalg.lstsq(M / d, b, rcond=None)
        z = zs / d
        kappa = np.linalg.cond(M / d)
        norm_M = np.linalg.norm(M / d, 2)
        rho = np.linalg.norm(M @ z - b) / (norm_M * np.linalg.norm(zs))
        free = self.residual(X, u_prev, np.zeros_like(W), s, np.zeros(n))
        b_terms = np.linalg.norm(free) + np.linalg.norm(b + free)      # free response, reference
        bound = STEP_FACTOR * EPS * kappa * (b_terms / norm_M + np.linalg.norm(zs) * (1 + kappa * rho))
        return z, d, bound, kappa


def back_emf(ref: ReferenceRobot, X):
    """``u_e = k_e ratio theta'`` (V) of the driven joints at state ``X``, ``theta' = (d theta/dx) x'``."""
    i = ref.dof
    T = ref.reduced(X[:i])[2]
    return np.diag([d[3] * d[4] for d in ref.drive_constants()]) @ T.T @ X[i:2 * i]


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("robot-step")


CASES = [
    (name, kind, inc, obs, grav)
    for name in ROBOTS
    for kind in ("mechanical", "global")
    for inc, obs in ((True, "corrector-predictor"), (False, "predictor"))
    for grav in (False, True)
]


# the default run: platform-4rrr's global model with the absolute algorithm only (its incremental
# cases take 6 to 10 s each; the other robots' incremental global cases run)
@pytest.mark.parametrize("name, kind, incremental, observer, gravity",
                         slow_beyond(CASES, keep=[c for c in CASES if c[:3] != ("platform-4rrr", "global", True)],
                                     ids=lambda c: "-".join(str(x) for x in c)))
def test_robot_step_equals_the_criterion_solved_by_least_squares(name, kind, incremental, observer, gravity,
                                                                 out_dir):
    robot, spec, s = _setup(name, kind, incremental, observer, gravity, out_dir)
    ref = ReferenceRobot(robot.description)
    loop = ReferenceLoop(spec, s)
    i, nx, nu = robot.dof, spec.nx, spec.nu
    rng = np.random.default_rng(21)
    home = robot.home
    move = np.array([0.01, -0.01, 0.03][:i])
    for k in range(40):
        # a pose measurement that moves and a reference ahead of it, with noise: the prior then
        # has velocities (A22 of a moving robot) and the correction is not zero
        y = home + move * min(k / 30, 1.0) + 1e-5 * rng.standard_normal(i)
        W = home + move * np.minimum((k + 1 + np.arange(s.N)) / 30, 1.0)[:, None]
        if k < 30:
            loop.step(y, W)
            continue
        xp, kfg, u_prev = loop.xp.copy(), loop.kfg.copy(), loop.u.copy()
        u_out = loop.step(y, W)
        C_pred = np.hstack([np.eye(i), np.zeros((i, xp.size - i))])
        xhat = xp + kfg @ (y - C_pred @ xp) if observer == "corrector-predictor" else xp
        if observer == "predictor":
            np.testing.assert_array_equal(loop.xhat, xp)
        step = StepReference(ref, robot, kind, xp[:nx], s.Ts)
        z, d, bound, kappa = step.solve(xhat[:nx], xhat[nx:], W, s)
        # eq 16: the move is added to the input applied at the last sample; the estimate's input
        # entries (which carry the random walk of the disturbance) enter the prediction only
        first = loop.move if incremental else loop.u
        err = np.linalg.norm((first - z[:nu]) * d[:nu])
        assert err <= bound, (k, err, bound, kappa)
        if incremental:
            assert np.max(np.abs(loop.u - (u_prev + loop.move))) <= 2 * EPS * np.max(np.abs(loop.u))
        # the applied input carries the back-EMF of the estimate (global model, eq 25)
        u_e = back_emf(ref, xhat[:nx]) if kind == "global" else np.zeros(nu)
        assert np.max(np.abs(u_out - (loop.u + u_e))) <= 4 * EPS * np.max(np.abs(u_out))
        if kind == "global":
            assert np.max(np.abs(u_e)) > 0     # the robot moves: the compensation is really there
        # and the next prior is the reference model's prediction from the corrected estimate
        xf = xp + kfg @ (y - C_pred @ xp)
        v = loop.move if incremental else loop.u
        x_next = step.A @ xf[:nx] + step.B @ v + step.e
        if incremental:
            x_next = step.A @ xf[:nx] + step.B @ (xf[nx:] + v) + step.e
        np.testing.assert_allclose(loop.xp[:nx], x_next, rtol=0, atol=PRIOR_RTOL * np.max(np.abs(x_next)))
    if gravity:
        assert np.max(np.abs(step.e)) > 0       # the force offset / affine term is exercised


# ---------------------------------------------------------------------------------------------
# redundant robots in the closed loop, both backends
# ---------------------------------------------------------------------------------------------

#: The same criterion as tests/test_c_robot.py: |c - r| <= RTOL |r| + RTOL max|r| per sample and entry.
LOOP_RTOL = 1e-9


@pytest.mark.parametrize("kind, name", slow_beyond([(k, n) for n in ("fivebar-redundant", "platform-4rrr")
                                                  for k in ("mechanical", "global")],
                                                 keep=[("mechanical", "fivebar-redundant"), ("global", "fivebar-redundant")],
                                                 ids=lambda v: f"{v[0]}-{v[1]}"))
def test_redundant_robot_in_the_loop_on_both_backends(name, kind, tmp_path, build):
    sc = robot_cases.RobotCase(f"{name}-{kind}-short", name, kind, N=10, duration=0.3, move_start=0.02,
                                move_time=0.2, disturbance_time=0.25)
    setup = robot_cases.robot_setup(sc, build)  # the session's build folder: harnesses shared with other files
    res = robot_cases.run_robot_c(setup, tmp_path, build_dir=build)
    assert res.returncode == 0, res.stderr
    log_c, log_p = harness.log_from_result(res), robot_cases.run_robot_python(setup)
    assert log_c.u.shape == (sc.samples, setup.spec.nu)
    for label in ("u", "du", "xhat"):
        c, p = getattr(log_c, label), getattr(log_p, label)
        scale = np.max(np.abs(p), axis=0, keepdims=True)
        ok = np.abs(c - p) <= LOOP_RTOL * np.abs(p) + LOOP_RTOL * scale
        assert ok.all(), (label, np.argwhere(~ok)[:3])
    # the platform follows the move (a fraction of a millimetre behind it)
    e = np.max(np.abs(log_c.y - log_c.w), axis=1)
    assert e[: harness.first_sample_at(sc.disturbance_time, sc.Ts, sc.samples)].max() < 0.5e-3
