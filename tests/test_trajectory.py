"""The S-shaped reference path: time scaling, derivatives, length, preview and workspace refusal."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

import modelgen
from controllers.robot.trajectory import SCurve, TrajectoryError, quintic
from modelgen.model import PoseError

EPS = np.finfo(float).eps


def central_difference_bound(h: float, f_max: float, d3_max: float) -> float:
    """Error bound of ``(f(x + h) - f(x - h)) / (2 h)`` against ``f'(x)``.

    Rounding: each value of ``f`` carries a few ``eps |f|`` (30 allowed: with 10 the measured
    quotients reach 0.4 of the bound, so 30 is seven times the measurement), divided by ``h``;
    truncation: ``h^2 / 6 max |f'''|``.
    """
    return 30.0 * EPS * f_max / h + h**2 / 6.0 * d3_max


@pytest.fixture(scope="module")
def robot():
    return modelgen.load("platform-4rrr")


def _curve(**kw):
    args = dict(center=(0.01, -0.02), half_width=0.06, amplitude=0.04, phi=0.1, t_start=0.2, duration=1.5)
    args.update(kw)
    return SCurve(**args)


def test_quintic_boundary_and_derivatives():
    tau = np.linspace(0.0, 1.0, 401)
    s, ds, dds = quintic(tau)
    assert s[0] == 0.0 and s[-1] == 1.0
    # the derivatives vanish at the ends up to one rounding of their size (measured: exactly 0)
    for d in (ds, dds):
        assert abs(d[0]) <= EPS * np.max(np.abs(d)) and abs(d[-1]) <= EPS * np.max(np.abs(d))
    h = 1e-6
    inner = tau[1:-1]
    fd1 = (quintic(inner + h)[0] - quintic(inner - h)[0]) / (2 * h)
    fd2 = (quintic(inner + h)[1] - quintic(inner - h)[1]) / (2 * h)
    # Rounding dominates these difference quotients (|s| <= 1, |ds| <= 1.875; the truncation, with
    # |s'''| <= 60 and |s''''| <= 360, is 1e-11 and 6e-11): bounds 6.7e-9 and 1.3e-8, measured
    # 9.1e-10 and 6.4e-10 (largest over the grid).
    np.testing.assert_allclose(ds[1:-1], fd1, rtol=0, atol=central_difference_bound(h, 1.0, 60.0))
    np.testing.assert_allclose(dds[1:-1], fd2, rtol=0, atol=central_difference_bound(h, 1.875, 360.0))
    assert np.all(np.diff(s) >= 0)


def test_evaluate_velocity_and_acceleration_are_derivatives_of_the_pose():
    c = _curve()
    t = np.linspace(0.0, 2.0, 97)
    pose, vel, acc = c.evaluate(t)
    h = 1e-5
    fd_v = (c.pose(t + h) - c.pose(t - h)) / (2 * h)
    fd_a = (c.evaluate(t + h)[1] - c.evaluate(t - h)[1]) / (2 * h)
    scale_v, scale_a = np.max(np.abs(vel)), np.max(np.abs(acc))
    # The truncation error h^2/6 |p'''| of the difference quotients dominates (rounding is about
    # eps |p| / h = 2e-12): measured 1.1e-9 scale_v and 1.6e-9 scale_a, so 1e-7 is within two orders.
    np.testing.assert_allclose(vel, fd_v, rtol=0, atol=1e-7 * scale_v)
    np.testing.assert_allclose(acc, fd_a, rtol=0, atol=1e-7 * scale_a)
    # rest before the start and after the end, at the two end poses, orientation constant: a few
    # roundings of the pose's size (|p| <= 0.1; measured 1.0e-17 at the end, b sin(2 pi) is not 0)
    start = np.array([0.01 - 0.06, -0.02, 0.1])
    end = np.array([0.01 + 0.06, -0.02, 0.1])
    atol_pose = 4 * EPS * np.max(np.abs(pose))
    np.testing.assert_allclose(c.pose([0.0, 0.2])[0], start, rtol=0, atol=atol_pose)
    np.testing.assert_allclose(c.pose([0.2])[0], start, rtol=0, atol=atol_pose)
    np.testing.assert_allclose(c.pose([1.7, 3.0]), [end, end], rtol=0, atol=atol_pose)
    _, v_end, a_end = c.evaluate([0.2, 1.7])
    # at rest up to one rounding of the motion's speed and acceleration (measured: exactly 0)
    assert np.max(np.abs(v_end)) <= EPS * scale_v and np.max(np.abs(a_end)) <= EPS * scale_a
    np.testing.assert_array_equal(pose[:, 2], 0.1)


def test_path_length_against_quadrature():
    c = _curve(half_width=0.05, amplitude=-0.03)
    ref, _ = quad(lambda s: np.hypot(0.1, 2 * np.pi * 0.03 * np.cos(2 * np.pi * s)), 0.0, 1.0, epsabs=1e-13)
    # Trapezoidal rule on a smooth periodic integrand: its discretisation error is far below eps,
    # what is left is the pairwise sum of 20000 terms (about log2(20000) = 15 roundings). Measured
    # 1.7e-16 relative; 50 eps is within two orders of it.
    assert abs(c.path_length() - ref) <= 50 * EPS * ref


def test_sample_has_the_preview_rows():
    c = _curve()
    W = c.sample(1e-3, 50, horizon=7)
    assert W.shape == (57, 3)
    np.testing.assert_array_equal(W, c.pose(np.arange(57) * 1e-3))


def test_point_platform_has_two_coordinates():
    c = _curve(phi=None)
    assert c.dof == 2 and c.pose([0.5]).shape == (1, 2)


def test_check_accepts_the_reachable_path(robot):
    c = _curve()
    W = c.check(robot, 0.01, 200, horizon=5)
    assert W.shape == (205, 3)


def test_check_refuses_with_the_first_bad_time(robot):
    # starts and ends inside; the sine's crest leaves the reach of the lower arms
    c = SCurve(center=(0.0, 0.0), half_width=0.02, amplitude=0.30, phi=0.0, t_start=0.0, duration=1.0)
    Ts = 0.01
    W = c.sample(Ts, 120)
    first = None                       # independent scan: the first pose check_pose refuses
    for k, x in enumerate(W):
        try:
            robot.check_pose(x)
        except PoseError:
            first = k
            break
    assert first is not None and first > 0     # the path starts inside, leaves on the way
    with pytest.raises(TrajectoryError, match=rf"t = {first * Ts:.6g} s \(sample {first}\)"):
        c.check(robot, Ts, 120)


def test_check_refuses_a_path_that_leaves_in_the_middle(robot):
    # starts and ends inside, the sine's crest leaves the reach of the lower arms
    c = SCurve(center=(0.0, 0.0), half_width=0.02, amplitude=0.30, phi=0.0, t_start=0.0, duration=1.0)
    with pytest.raises(TrajectoryError, match="leaves the workspace"):
        c.check(robot, 0.01, 100)
    robot.check_pose(c.pose([0.0])[0])
    robot.check_pose(c.pose([1.0])[0])


def test_check_refuses_a_wrong_pose_size(robot):
    with pytest.raises(TrajectoryError, match="phi"):
        _curve(phi=None).check(robot, 0.01, 10)


@pytest.mark.parametrize("kw, name", [
    ({"half_width": 0.0}, "half_width"), ({"duration": -1.0}, "duration"), ({"t_start": -0.1}, "t_start"),
    ({"center": (0.0,)}, "center"), ({"amplitude": float("nan")}, "amplitude"), ({"phi": "0"}, "phi"),
])
def test_bad_parameters_are_named(kw, name):
    with pytest.raises(TrajectoryError, match=name):
        _curve(**kw)


def test_bad_sampling_is_named():
    with pytest.raises(TrajectoryError, match="Ts"):
        _curve().sample(0.0, 10)
    with pytest.raises(TrajectoryError, match="samples"):
        _curve().sample(0.01, 0)
    with pytest.raises(TrajectoryError, match="horizon"):
        _curve().sample(0.01, 10, horizon=-1)
