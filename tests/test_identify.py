"""Identification (controllers/robot/identification.py, physical_parameters.py, experiments/identify.py).

- exact data: the excitation's analytic pose, velocity and acceleration, the currents of the
  independent DAE's inverse dynamics (robot_reference.py) of a plant with other masses, inertias,
  centres of mass, rotors and friction: the identified base parameters are the plant's (its file's
  ``theta`` through the model's combinations ``K``) to 1e-6;
- the identified robot file reads back through the loader, builds, and gives the identified base
  parameters; an inconsistent solution is refused naming the parameter;
- bad logs (a missing column, too short, not exciting) are refused in one line naming what is missing;
- slow: through the filter on a closed-loop log without noise (a measured tolerance), and with the
  default noise over seeds, the errors against the deviations.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner

import cli
import modelgen
from controllers.experiments.identify import identify_log
from controllers.robot.excitation import FourierTrajectory, rest_projection
from controllers.robot.identification import IdentificationError, exact_data, identify
from controllers.robot.physical_parameters import ConsistencyError, consistent_parameters, with_parameters
from modelgen.base_parameters import base_parameters
from modelgen.description import load_description, parse_description
from modelgen.parameters import with_values
from modelgen.regressor import parameter_values
from modelgen.robot_writer import robot_file_text

from robot_reference import ReferenceRobot, inverse_dynamics_force, with_friction

# Exact data: each base parameter within 1e-6 of the plant's, relative to the larger of its value and
# its natural scale (the value at which its column alone would give the right-hand side's rms), as the
# issue asks; measured 1.0e-12 (platform-4rrr, condition 1.6e3 on this trajectory) and 1.2e-13
# (fivebar, condition 138): the normal equations keep about eps cond^2.
EXACT_RTOL = 1e-6


def _plant(desc):
    """Another robot of the same geometry: masses, inertias, centres of mass (also off the links' lines),
    rotors and friction changed."""
    values = {}
    for k, arm in enumerate(desc.arms, 1):
        for tag, link, f in (("p", arm.proximal, 1.1), ("d", arm.distal, 0.9)):
            values.update({f"m_{k}{tag}": link.mass * f, f"I_{k}{tag}": link.inertia * (2.1 - f),
                           f"lc_{k}{tag}": link.com * f, f"lo_{k}{tag}": 0.004 * (-1) ** k * (f - 1) / 0.1})
        if arm.drive is not None:
            values[f"Jr_{k}"] = arm.drive.rotor_inertia * 1.2
    values["m_platform"] = desc.platform.mass * 1.15
    if desc.dof == 3:
        values.update(I_platform=desc.platform.inertia * 1.1, xc_platform=0.004, yc_platform=-0.003)
    return with_friction(with_values(desc, values), scale=1.5)


def _trajectory(model, seed=2):
    rng = np.random.default_rng(seed)
    box = np.array([0.03, 0.03, 0.1][:model.dof])
    a, b = rest_projection(rng.uniform(-1, 1, (model.dof, 4)) * box[:, None] / 4,
                           rng.uniform(-1, 1, (model.dof, 4)) * box[:, None] / 4)
    return FourierTrajectory(center=model.home, period=2.0, a=a, b=b)


def _exact(model, plant_desc, points=300):
    traj = _trajectory(model)
    t = np.arange(points) * traj.period / points
    x, xd, xdd = traj.evaluate(t)
    ref = ReferenceRobot(plant_desc)
    drives = [j.drive for j in model.description.driven_joints]
    per_amp = np.array([d.gear_ratio * d.efficiency * d.torque_constant for d in drives])
    current = np.array([np.linalg.pinv(np.asarray(model.input_map(x[k]))) @ inverse_dynamics_force(ref, x[k], xd[k],
                        xdd[k])[0] for k in range(points)]) / per_amp
    return exact_data(t, np.hstack([x, xd, xdd]), current, model)


def _relative_errors(model, bp, est_values, truth, data):
    from controllers.robot.identification import _regression

    A, b = _regression(model, bp, data)
    A = A.reshape(-1, bp.rank)
    natural = np.sqrt(np.mean(b * b)) / np.sqrt(np.mean(A * A, axis=0))
    return np.abs(est_values - truth) / np.maximum(np.abs(truth), natural)


@pytest.mark.parametrize("name", ["platform-4rrr", "fivebar"])
def test_exact_data_give_the_plants_base_parameters(name):
    model = modelgen.load(name)
    bp = base_parameters(model)
    plant = _plant(model.description)
    data = _exact(model, plant)
    est = identify(model, data, bp)
    truth = bp.K @ parameter_values(plant)
    err = _relative_errors(model, bp, est.values, truth, data)
    assert np.max(err) <= EXACT_RTOL, dict(zip(est.names, err))
    assert est.relative_residual <= 1e-10
    # the comparison can fail: the nominal robot's base parameters are far from the plant's
    assert np.max(_relative_errors(model, bp, bp.K @ parameter_values(model.description), truth, data)) > 1e3 * EXACT_RTOL


@pytest.fixture(scope="module")
def exact_case():
    model = modelgen.load("platform-4rrr")
    bp = base_parameters(model)
    plant = _plant(model.description)
    return model, bp, plant, identify(model, _exact(model, plant), bp)


def test_the_identified_file_reads_back_with_the_identified_base_parameters(exact_case):
    model, bp, plant, est = exact_case
    theta, notes = consistent_parameters(model.description, bp, est.values)
    assert notes["clipped"] == [] and notes["constrained"] == []
    ident = with_parameters(model.description, theta, name="platform-4rrr-identified")
    text = robot_file_text(ident, ["a comment"], per_arm_drives=True)
    back = parse_description(text)
    written = bp.K @ parameter_values(back)             # the file's parameters through the model's combinations
    scale = np.maximum(np.abs(est.values), 1e-6)
    assert np.max(np.abs(written - est.values) / scale) <= 1e-10
    # the distal links' first moments across their lines come back (my_kd = m com_offset, base parameters
    # alone; the mass itself is regrouped, so the offset is the written mass's)
    assert [b.name for b in bp.base if b.name.startswith("my_")][:4] == ["my_1d", "my_2d", "my_3d", "my_4d"]
    for arm, true in zip(back.arms, plant.arms):
        assert true.distal.com_offset != 0.0
        assert arm.distal.mass * arm.distal.com_offset == pytest.approx(true.distal.mass * true.distal.com_offset,
                                                                        rel=1e-8)
    build = modelgen.model.build(back)
    assert build.name == "platform-4rrr-identified" and build.n_drives == 4
    # the plant's own friction and rotors come back (single-parameter combinations)
    for k, arm in enumerate(back.arms, 1):
        b_true = plant.arms[k - 1].drive
        b = b_true.joint_viscous_friction + b_true.gear_ratio ** 2 * b_true.motor_viscous_friction
        assert arm.drive.joint_viscous_friction == pytest.approx(b, rel=1e-8)


def test_consistency_by_the_constrained_solve_and_its_refusal(exact_case):
    from controllers.robot.physical_parameters import FLOOR

    model, bp, _, est = exact_case
    names = [b.name for b in bp.base]
    values = est.values.copy()
    values[names.index("fv_2")] = -0.01                 # zero friction within the noise: written as 0
    free, _ = consistent_parameters(model.description, bp, est.values)
    values[names.index("Io_2dR")] -= 0.004              # more than the closest solution gives consistently
    theta, notes = consistent_parameters(model.description, bp, values)
    assert [names[r] for r in notes["clipped"]] == ["fv_2"] and notes["constrained"]
    desc = with_parameters(model.description, theta)    # consistent: it does not raise
    assert desc.arms[1].drive.joint_viscous_friction == 0.0
    # every body at or above its floor, to the penalty's last weight: measured 4.6e-6 below it at most
    for arm, ref in zip(desc.arms, model.description.arms):
        for link, r in ((arm.proximal, ref.proximal), (arm.distal, ref.distal)):
            assert link.mass >= FLOOR * r.mass * (1 - 1e-4) and link.inertia >= FLOOR * r.inertia * (1 - 1e-4)
    keep = [r for r in range(bp.rank) if r not in notes["clipped"]]
    assert np.allclose((bp.K @ parameter_values(desc))[keep], values[keep], rtol=1e-8, atol=1e-14)
    # the constraint can fail: the closest solution without it is inconsistent
    D = np.abs(parameter_values(model.description))
    from controllers.robot.physical_parameters import _bodies, _inconsistent

    K = bp.K[keep]
    plain = free + np.linalg.pinv(K * np.where(D > 0, D, 1.0)) @ (values[keep] - K @ free) * np.where(D > 0, D, 1.0)
    assert _inconsistent(parameters_of(model), plain, _bodies(parameters_of(model)))
    # a base parameter no consistent solution can give is refused, naming the bodies
    values[names.index("Io_2dR")] -= 1.0
    with pytest.raises(ConsistencyError, match=r"no physically consistent solution .*bodies \S+"):
        consistent_parameters(model.description, bp, values)
    # and with_parameters names the parameter of an inconsistent theta
    theta[parameter_names_index(model, "Jm_3")] = -1e-4
    with pytest.raises(ConsistencyError, match=r"Jm_3 = -0\.0001 kg m\^2 \(must not be negative\)"):
        with_parameters(model.description, theta)


def parameters_of(model):
    from modelgen.regressor import parameters

    return parameters(model.description)


def parameter_names_index(model, name):
    from modelgen.regressor import parameter_names

    return parameter_names(model.description).index(name)


def _write_log(path, t, pose, current, names=("t", "x", "y", "phi", "i1", "i2", "i3", "i4")):
    table = np.column_stack([t, pose, current])
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in table) + "\n")
    return path


def _refusal(tmp_path, path):
    res = CliRunner().invoke(cli.main, ["identify", "platform-4rrr", "--data", str(path), "--out",
                                        str(tmp_path / "id.toml")])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    assert not (tmp_path / "id.toml").exists()
    return lines[0]


def test_bad_logs_are_refused_in_one_line(tmp_path):
    n = 400
    t = np.arange(n) * 1e-3
    traj = _trajectory(modelgen.load("platform-4rrr"))
    pose = traj.pose(t)
    current = np.full((n, 4), 0.1)
    missing = _write_log(tmp_path / "missing.csv", t, pose, current[:, :2], ("t", "x", "y", "phi", "i1", "i3"))
    assert "missing the columns i2, i4 (the drives' currents (A))" in _refusal(tmp_path, missing)
    short = _write_log(tmp_path / "short.csv", t[:100], pose[:100], current[:100])
    assert "100 samples; identification needs at least 145" in _refusal(tmp_path, short)
    still = _write_log(tmp_path / "still.csv", t, np.tile(pose[:1], (n, 1)), current)
    assert ("0 usable samples of 280 (away from the driven joints' speed reversals and stops) give 0 equations "
            "for 24 base parameters; slower than 3 coulomb_smoothing most of the time: arms 1, 2, 3, 4"
            in _refusal(tmp_path, still))
    line = pose.copy()
    line[:, 1:] = 0.0                                   # a motion along x alone: arms 1 and 3 hardly move
    assert "most of the time: arms 1, 3" in _refusal(tmp_path, _write_log(tmp_path / "x.csv", t, line, current))
    long_t = np.arange(3000) * 1e-3
    flat = traj.pose(long_t)
    flat[:, 2] = 0.0                                    # a translation: the platform does not turn
    refused = _refusal(tmp_path, _write_log(tmp_path / "xy.csv", long_t, flat, np.full((3000, 4), 0.1)))
    assert "do not excite the base parameter Io_platformR" in refused or "Io_platformR (" in refused, refused
    half = _write_log(tmp_path / "half.csv", t, np.hstack([pose, pose[:, :1]]), current,
                      ("t", "x", "y", "phi", "x_ref", "i1", "i2", "i3", "i4"))
    assert "missing the columns y_ref, phi_ref (the commanded pose)" in _refusal(tmp_path, half)
    uneven = _write_log(tmp_path / "uneven.csv", t ** 1.01, pose, current)
    assert "expected equal time steps" in _refusal(tmp_path, uneven)


@pytest.fixture(scope="module")
def heavy_plant(tmp_path_factory):
    """A plant file of platform-4rrr's geometry with other inertial parameters and friction."""
    desc = _plant(load_description("platform-4rrr"))
    desc = dataclasses.replace(desc, name="platform-4rrr-other")
    path = tmp_path_factory.mktemp("plant") / "other.toml"
    path.write_text(robot_file_text(desc))
    return path, desc


# Through the filter, noise-free closed-loop log of 12 s (instrumental variables, the log has the
# commanded pose): the prediction error of the identified base parameters, ||A (theta_hat - theta)|| /
# ||A theta||, measured 1.5e-3, and the largest parameter error against the larger of its value and its
# natural scale 1.7e-3 (the Gaussian filter's distortion of the nonlinear terms and of the closed
# loop's fast corrections); the tolerances about three and four times those.
FILTER_PREDICTION_RTOL = 5e-3
FILTER_PARAMETER_RTOL = 8e-3


@pytest.mark.slow
def test_through_the_filter_on_a_noise_free_closed_loop_log(tmp_path, heavy_plant):
    from controllers.experiments.excite import excite, write_log
    from controllers.robot.identification import _regression, filtered_data, read_log

    path, plant = heavy_plant
    run = excite("platform-4rrr", str(path), 12.0, noise="none")
    log = tmp_path / "log.csv"
    write_log(run, log)
    result = identify_log("platform-4rrr", log, tmp_path / "id.toml")
    model, bp = modelgen.load("platform-4rrr"), result.base
    truth = bp.K @ parameter_values(plant)
    data = filtered_data(read_log(log, model), model, bp)
    A, _ = _regression(model, bp, data)
    A = A[data.keep].reshape(-1, bp.rank)
    prediction = np.linalg.norm(A @ (result.estimate.values - truth)) / np.linalg.norm(A @ truth)
    assert prediction <= FILTER_PREDICTION_RTOL, prediction
    err = _relative_errors(model, bp, result.estimate.values, truth, data)
    assert np.max(err) <= FILTER_PARAMETER_RTOL, dict(zip(result.estimate.names, err))
    side = json.loads((tmp_path / "id.json").read_text())
    assert [b["name"] for b in side["base"]] == list(result.estimate.names)
    assert side["signals"] == ["pose", "currents"]
    back = load_description(tmp_path / "id.toml")
    assert back.name == "platform-4rrr-identified"
    # the same log without the pose and the currents: the encoders' angles and the voltages (the
    # same errors measured, 1.5e-3 and 1.7e-3)
    lines = log.read_text().splitlines()
    header = lines[0].split(",")
    drop = {"x", "y", "phi", "i1", "i2", "i3", "i4"}
    cols = [j for j, c in enumerate(header) if c not in drop]
    other = tmp_path / "encoders.csv"
    other.write_text("\n".join(",".join(line.split(",")[j] for j in cols) for line in lines) + "\n")
    second = identify_log("platform-4rrr", other, tmp_path / "id2.toml")
    assert second.summary["signals"] == ["joint angles", "voltages"]
    err = _relative_errors(model, bp, second.estimate.values, truth, data)
    assert np.max(err) <= FILTER_PARAMETER_RTOL, dict(zip(result.estimate.names, err))


def test_instrumental_variables_against_two_stage_least_squares_and_an_explicit_sandwich():
    """``_solve_iv`` and ``hac_covariance(Z=...)`` against 2SLS by ``lstsq`` and a loop over the lags.

    The data have errors in variables that least squares cannot see through: the regressor is
    measured with noise that also enters the right-hand side. The instruments are the true regressor
    plus independent noise.
    """
    from controllers.robot.identification import _solve, _solve_iv, hac_covariance

    rng = np.random.default_rng(3)
    n, i, r, lag = 4000, 2, 3, 4
    theta = np.array([1.0, -2.0, 0.5])
    X = rng.standard_normal((n, i, r))
    v = rng.standard_normal((n, i, r)) * 0.5
    b = np.einsum("kir,r->ki", X, theta) - 0.8 * np.einsum("kir,r->ki", v, theta) + 0.1 * rng.standard_normal((n, i))
    A, Z = X + v, X + 0.3 * rng.standard_normal((n, i, r))
    fA, fZ, fb = A.reshape(-1, r), Z.reshape(-1, r), b.ravel()
    first = np.linalg.lstsq(fZ, fA, rcond=None)[0]            # two-stage least squares: A on Z, then b
    ref = np.linalg.lstsq(fZ @ first, fb, rcond=None)[0]
    iv = _solve_iv(fZ, fA, fb)
    # conditioning of Z^T A here is about 3: 1e-12 leaves two orders over the rounding of the products
    assert np.allclose(iv, ref, rtol=1e-12, atol=0)
    assert np.max(np.abs(iv - theta)) < 0.05 < np.max(np.abs(_solve(fA, fb) - theta))
    e = b - np.einsum("kir,r->ki", A, iv)
    s = np.einsum("kir,ki->kr", Z, e)
    S = sum((1 - abs(l) / (lag + 1)) * (s[max(0, l):n + min(0, l)].T @ s[max(0, -l):n - max(0, l)])
            for l in range(-lag, lag + 1))
    G = fZ.T @ fA
    expected = np.linalg.solve(G, np.linalg.solve(G, S.T).T)
    assert np.allclose(hac_covariance(A, e, lag, Z), expected, rtol=1e-10, atol=0)


def test_a_rank_deficient_regressor_is_refused_naming_the_parameters():
    from controllers.robot.identification import _check_excitation

    model = modelgen.load("fivebar")
    bp = base_parameters(model)
    rng = np.random.default_rng(1)
    W = rng.standard_normal((200, bp.rank))
    assert _check_excitation(W, bp, "log") == pytest.approx(np.linalg.cond(W / np.linalg.norm(W, axis=0)), rel=1e-9)
    W[:, 3] = 2.0 * W[:, 1] - W[:, 0]                  # one combination the data cannot tell apart
    with pytest.raises(IdentificationError, match=rf"^log: the data do not excite every base parameter: the "
                                                  rf"regressor has rank {bp.rank - 1} of {bp.rank} .*not determined: "):
        _check_excitation(W, bp, "log")


@pytest.mark.slow
def test_the_identified_file_passes_validate(tmp_path, exact_case):
    model, bp, _, est = exact_case
    theta, _ = consistent_parameters(model.description, bp, est.values)
    path = tmp_path / "identified.toml"
    path.write_text(robot_file_text(with_parameters(model.description, theta, name="platform-4rrr-identified"),
                                    per_arm_drives=True))
    res = CliRunner().invoke(cli.main, ["validate", str(path)])
    assert res.exit_code == 0, res.output
    assert "FAIL" not in res.output and res.output.count(" ok") == 7


# With the default noise over seeds 1-6 (12 s logs of the plant above, instrumental variables),
# measured: all 144 errors within three of their stated deviations, the largest 2.5 of them; the
# seeds' mean error at most 0.80 deviation (six seeds: the mean of unbiased errors has a deviation of
# 0.41); the deviations' own check, the spread of the six estimates against the mean stated deviation,
# a median ratio of 1.00 over the 24 base parameters (from 0.56 to 1.42: six samples give a spread of
# the sample deviation of about 30 %). Least squares on the same logs (no commanded pose) had 92 % of
# the errors within three deviations, the largest 3.9, and a mean error up to 3.3. The bounds: at least 143 of the 144
# within three deviations, none beyond 4, the seeds' mean within 1.5, the median ratio within 0.7 to 1.5.
NOISE_WITHIN_3 = 143 / 144
NOISE_MAX_Z = 4.0
NOISE_MAX_MEAN_Z = 1.5
STD_RATIO = (0.7, 1.5)


@pytest.mark.slow
def test_with_noise_the_errors_against_the_deviations_over_seeds(tmp_path, heavy_plant):
    from controllers.experiments.excite import excite, write_log
    from controllers.robot.excitation import design_excitation

    path, plant = heavy_plant
    model = modelgen.load("platform-4rrr")
    design = design_excitation(model)
    values, stds = [], []
    for seed in range(1, 7):
        log = tmp_path / f"log{seed}.csv"
        write_log(excite("platform-4rrr", str(path), 12.0, noise="default", seed=seed, design=design), log)
        result = identify_log("platform-4rrr", log, tmp_path / f"id{seed}.toml")
        values.append(result.estimate.values)
        stds.append(result.estimate.std)
    truth = result.base.K @ parameter_values(plant)
    V, S = np.array(values), np.array(stds)
    z = (V - truth) / S
    assert result.estimate.estimator == "instrumental variables"
    assert np.mean(np.abs(z) <= 3) >= NOISE_WITHIN_3, np.abs(z).max(axis=1)
    assert np.max(np.abs(z)) <= NOISE_MAX_Z
    assert np.max(np.abs(z.mean(axis=0))) <= NOISE_MAX_MEAN_Z, z.mean(axis=0)
    ratio = V.std(axis=0, ddof=1) / S.mean(axis=0)
    assert STD_RATIO[0] <= np.median(ratio) <= STD_RATIO[1], ratio


def test_the_command_identifies_a_log_and_writes_a_robot_file_that_loads(tmp_path):
    """A log of exact fivebar data (the DAE's inverse dynamics on the analytic trajectory) through the filter."""
    from controllers.robot.excitation import design_excitation

    model = modelgen.load("fivebar")
    plant = _plant(model.description)
    traj = design_excitation(model, candidates=10, refine=20).trajectory
    t = np.arange(4000) * 1e-3
    x, xd, xdd = traj.evaluate(t)
    ref = ReferenceRobot(plant)
    drives = [j.drive for j in model.description.driven_joints]
    per_amp = np.array([d.gear_ratio * d.efficiency * d.torque_constant for d in drives])
    current = np.array([np.linalg.pinv(np.asarray(model.input_map(x[k]))) @ inverse_dynamics_force(ref, x[k], xd[k],
                        xdd[k])[0] for k in range(t.size)]) / per_amp
    log = _write_log(tmp_path / "log.csv", t, x, current, ("t", "x", "y", "i1", "i2"))
    out = tmp_path / "fivebar-identified.toml"
    res = CliRunner().invoke(cli.main, ["identify", "fivebar", "--data", str(log), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert res.stdout.splitlines()[0].startswith("identified 11 base parameters of fivebar")
    back = load_description(out)
    side = json.loads(out.with_suffix(".json").read_text())
    assert back.name == "fivebar-identified" and len(side["base"]) == 11
    bp = base_parameters(model)
    truth = bp.K @ parameter_values(plant)
    got = np.array([b["value"] for b in side["base"]])
    # through the filter on exact data of the excitation (least squares: the log has no commanded pose):
    # relative to the larger of the value and 5 % of the largest, measured 1.3e-2 at most (the
    # Gaussian's distortion of the nonlinear terms), the tolerance about twice that
    scale = np.maximum(np.abs(truth), np.max(np.abs(truth)) * 0.05)
    assert np.max(np.abs(got - truth) / scale) <= 3e-2, np.abs(got - truth) / scale
    assert modelgen.model.build(back).n_drives == 2
    # the encoders' angles instead of the pose give the same fit: the pose they give is the pose to
    # rounding (tests/test_log_signals.py), and the fit's condition (about 140) keeps that: measured
    # 1e-11 of the largest base parameter, the tolerance 1e-9
    idx = list(model.description.driven_joint_indices)
    joints = np.array([np.asarray(model.inverse_kinematics(p)).ravel()[idx] for p in x])
    log2 = _write_log(tmp_path / "joints.csv", t, joints, current, ("t", "th1p", "th2p", "i1", "i2"))
    res = CliRunner().invoke(cli.main, ["identify", "fivebar", "--data", str(log2), "--out", str(tmp_path / "j.toml")])
    assert res.exit_code == 0, res.output
    again = json.loads((tmp_path / "j.json").read_text())
    assert again["signals"] == ["joint angles", "currents"]
    assert np.allclose([b["value"] for b in again["base"]], got, rtol=0, atol=1e-9 * np.max(np.abs(truth)))
