"""robot-s-curve (paper 001): the antagonistic torque, the scenario file, and the three-controller run."""

from __future__ import annotations

import copy
import dataclasses
import json
import tempfile
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg

import modelgen
from controllers.experiments.robot import run_experiment
from controllers.experiments.robot_report import CONFLICT_FRACTION, antagonistic_torque, format_table, run_metrics
from controllers.experiments.robot_report import claims as _claims
from controllers.experiments.robot_scenario import RobotExperimentError, parse_robot_scenario
from controllers.experiments.scenario_file import SCENARIO_DIR
from controllers.robot.noise import force_to_input

FILE = SCENARIO_DIR / "robot-s-curve.toml"
ATOL = 1e-12
RTOL = 1e-10
EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def robot():
    return modelgen.load("platform-4rrr")


@pytest.fixture(scope="module")
def data():
    return tomllib.loads(FILE.read_text())


def _short(data, duration=0.15):
    """The shipped scenario over a short, small S-curve at the shipped path's accelerations."""
    d = copy.deepcopy(data)
    d["scenario"]["duration"] = duration
    d["trajectory"].update(half_width=0.0015, amplitude=0.001, t_start=0.02, duration=duration - 0.05)
    return d


def _parse(d):
    return parse_robot_scenario(d, FILE)


# -- the antagonistic torque ----------------------------------------------------------------------


def test_antagonistic_torque_is_zero_for_row_space_torques_and_the_norm_of_a_null_vector(robot):
    # torques that produce a force without antagonism are those orthogonal to the null space of
    # R^T T, i.e. tau = (R^T T)^T v for any v: built so, with no minimum-norm solve
    rng = np.random.default_rng(11)
    for _ in range(20):
        x = robot.home + rng.uniform(-0.05, 0.05, 3)
        robot.check_pose(x)
        RtT = np.array(robot.input_map(x))
        tau_f = RtT.T @ (rng.standard_normal(3) * rng.choice([1e-3, 1.0, 1e3]))
        assert antagonistic_torque(RtT, tau_f) <= ATOL * (1 + np.linalg.norm(tau_f))
        n = scipy.linalg.null_space(RtT)           # independent basis (SVD in scipy)
        assert n.shape == (4, 1)
        tau_n = n[:, 0] * rng.uniform(-5, 5)
        ref = np.linalg.norm(tau_n)
        assert abs(antagonistic_torque(RtT, tau_n) - ref) <= ATOL + RTOL * ref
        # and of the sum: only the null-space part counts
        assert abs(antagonistic_torque(RtT, tau_f + tau_n) - ref) <= 1e-9 * (1 + np.linalg.norm(tau_f))


@pytest.mark.parametrize("name", ["platform-4rrr", "fivebar-redundant"])
@pytest.mark.parametrize("kind", ["mechanical", "global"])
def test_force_allocation_by_its_defining_property(name, kind):
    """``force_to_input`` gives, for every generalised force F, the input that produces it
    (``R^T T D P F = F``, ``D`` the drives' torque per volt for ``global``, I for ``mechanical``)
    with minimum norm: ``P F`` orthogonal to the null space of ``R^T T D`` (scipy's SVD basis).
    Tolerance: eps times the condition number of ``R^T T D`` (computed here) times a factor 10
    for the few roundings of the product; the measured error is below 3 eps cond.
    """
    model = modelgen.load(name)
    desc = model.description
    rng = np.random.default_rng(4)
    for _ in range(10):
        x = model.home + rng.uniform(-0.02, 0.02, model.home.size)
        RtT = np.array(model.input_map(x))
        if kind == "global":      # torque per volt at the joint, from each drive's own data
            drives = [desc.arms[a].drive for a in desc.driven]
            RtT = RtT @ np.diag([d.gear_ratio * d.efficiency * d.torque_constant / d.resistance for d in drives])
        P = force_to_input(model, kind, x)
        i, m = RtT.shape
        assert P.shape == (m, i)
        tol = 30 * EPS * np.linalg.cond(RtT)    # measured at most 2.7 eps cond: eleven times that
        np.testing.assert_allclose(RtT @ P, np.eye(i), rtol=0, atol=tol)
        null = scipy.linalg.null_space(RtT)
        assert null.shape == (m, m - i)
        assert np.abs(null.T @ P).max() <= tol * np.abs(P).max()


def test_antagonistic_torque_per_sample(robot):
    rng = np.random.default_rng(2)
    xs = [robot.home + rng.uniform(-0.03, 0.03, 3) for _ in range(5)]
    RtT = np.stack([np.array(robot.input_map(x)) for x in xs])
    tau = rng.standard_normal((5, 4))
    ref = [np.linalg.norm(tau[k] - RtT[k].T @ np.linalg.lstsq(RtT[k].T, tau[k], rcond=None)[0]) for k in range(5)]
    np.testing.assert_allclose(antagonistic_torque(RtT, tau), ref, atol=ATOL, rtol=RTOL)
    with pytest.raises(ValueError, match="tau"):
        antagonistic_torque(RtT, tau[:3])


# -- metrics from a constructed record ------------------------------------------------------------


def test_run_metrics_element_by_element(robot):
    rng = np.random.default_rng(4)
    n, Ts = 30, 1e-3
    X = np.zeros((n, 10))
    X[:, :3] = robot.home + rng.uniform(-0.01, 0.01, (n, 3))
    X[:, 3:6] = rng.standard_normal((n, 3)) * 0.1
    X[:, 6:] = rng.standard_normal((n, 4)) * 0.01          # motor torques M_k (Nm)
    U = rng.uniform(-5, 5, (n, 4))
    W = X[:, :3] + rng.standard_normal((n, 3)) * 1e-4
    sig, m = run_metrics(robot, Ts, W, X, U, drives_plant=True)
    d = robot.description.arms[0].drive
    copper = sum(d.resistance * (X[k, 6 + j] / d.torque_constant) ** 2 * Ts for k in range(n) for j in range(4))
    tau2 = sum((d.gear_ratio * d.efficiency * X[k, 6 + j]) ** 2 * Ts for k in range(n) for j in range(4))
    err = [np.hypot(X[k, 0] - W[k, 0], X[k, 1] - W[k, 1]) for k in range(n)]
    assert abs(m["copper_loss_J"] - copper) <= RTOL * copper
    assert abs(m["sum_tau2_Ts"] - tau2) <= RTOL * tau2
    assert abs(m["rms_error_m"] - np.sqrt(np.mean(np.square(err)))) <= RTOL * max(err)
    assert m["peak_voltage_V"] == np.max(np.abs(U))
    assert m["voltage_limit_exceeded"] == (np.max(np.abs(U)) > d.max_voltage)
    # ideal drives: the static voltage R i + k_e ratio theta'
    sig_m, m_m = run_metrics(robot, Ts, W, X[:, :6], U * 0.01, drives_plant=False)
    k = 7
    R = np.array(robot.null_space(X[k, :3]))
    theta_d = (R @ X[k, 3:6])[[0, 2, 4, 6]]
    i = U[k] * 0.01 / (d.gear_ratio * d.efficiency * d.torque_constant)
    np.testing.assert_allclose(sig_m["voltage"][k], d.resistance * i + d.speed_constant * d.gear_ratio * theta_d,
                               rtol=RTOL, atol=ATOL)


class _LimitsChanged:
    """``robot`` with the drives' ``max_voltage`` / ``max_current`` replaced (None: not given)."""

    def __init__(self, robot, vmax, imax):
        self._robot = robot
        desc = robot.description
        arms = list(desc.arms)
        for a, v, i in zip(desc.driven, vmax, imax):
            arms[a] = dataclasses.replace(arms[a], drive=dataclasses.replace(arms[a].drive, max_voltage=v,
                                                                             max_current=i))
        self.description = dataclasses.replace(desc, arms=tuple(arms))

    def __getattr__(self, name):
        return getattr(self._robot, name)


def _limit_record(robot, n=12):
    rng = np.random.default_rng(8)
    X = np.zeros((n, 10))
    X[:, :3] = robot.home + rng.uniform(-0.01, 0.01, (n, 3))
    U = np.full((n, 4), 5.0)                    # 5 V on drives 1, 3, 4
    U[:, 1] = 2.0                               # 2 V on drive 2
    X[:, 6:] = np.array([0.5, 0.2, 0.5, 0.5]) * robot.description.arms[0].drive.torque_constant  # 0.5 A, 0.2 A
    return X[:, :3], X, U


def test_limit_flags_are_drive_by_drive(robot):
    """Drive 2's 2 V above its own 1 V limit counts, though below the other drives' larger limits."""
    W, X, U = _limit_record(robot)
    plant = _LimitsChanged(robot, vmax=[24.0, 1.0, 24.0, 24.0], imax=[3.0, 0.1, 3.0, 3.0])
    _, m = run_metrics(plant, 1e-3, W, X, U, drives_plant=True)
    assert m["max_voltage_V"] == [24.0, 1.0, 24.0, 24.0]
    assert m["voltage_limit_exceeded_per_drive"] == [False, True, False, False]
    assert m["current_limit_exceeded_per_drive"] == [False, True, False, False]
    assert m["voltage_limit_exceeded"] is True and m["current_limit_exceeded"] is True
    plant = _LimitsChanged(robot, vmax=[24.0] * 4, imax=[3.0] * 4)
    _, m = run_metrics(plant, 1e-3, W, X, U, drives_plant=True)
    assert m["voltage_limit_exceeded"] is False and m["current_limit_exceeded"] is False


def test_missing_limit_is_unknown_not_kept(robot):
    W, X, U = _limit_record(robot)
    plant = _LimitsChanged(robot, vmax=[None] * 4, imax=[3.0, None, 3.0, 3.0])
    _, m = run_metrics(plant, 1e-3, W, X, U, drives_plant=True)
    assert m["max_voltage_V"] == [None] * 4 and m["max_current_A"] == [3.0, None, 3.0, 3.0]
    assert m["voltage_limit_exceeded"] is None and m["current_limit_exceeded"] is None
    assert m["voltage_limit_exceeded_per_drive"] == [None] * 4
    assert m["current_limit_exceeded_per_drive"] == [False, None, False, False]
    json.dumps(m, allow_nan=False)              # no NaN in the summary
    # a drive above its own limit decides, whatever the drives without one
    plant = _LimitsChanged(robot, vmax=[None, 1.0, None, None], imax=[None] * 4)
    _, m = run_metrics(plant, 1e-3, W, X, U, drives_plant=True)
    assert m["voltage_limit_exceeded"] is True and m["current_limit_exceeded"] is None


def test_table_marks_unknown_limits(robot):
    W, X, U = _limit_record(robot)
    plant = _LimitsChanged(robot, vmax=[None] * 4, imax=[3.0, 0.1, 3.0, 3.0])
    _, m = run_metrics(plant, 1e-3, W, X, U, drives_plant=True)
    summary = {"controllers": {"pid": m}, "claims": [], "path_length_m": 0.01, "plant": "p", "robot": "r",
               "backend": "python"}
    table = format_table(SimpleNamespace(summary=summary)).splitlines()
    assert "5?" in table[1] and "0.5!" in table[1]
    assert "limit ? V / 3/0.1/3/3 A" in table[2]


# -- the claims from constructed runs -------------------------------------------------------------


def _claim_runs(robot, scale):
    """Runs with the metrics of one record, each controller's scaled by ``scale[name]``."""
    W, X, U = _limit_record(robot)
    _, m = run_metrics(robot, 1e-3, W + 1e-4, X, U, drives_plant=True)
    keys = ("rms_error_m", "copper_loss_J", "sum_tau2_Ts", "rms_antagonistic_Nm")
    return {n: SimpleNamespace(metrics={**m, **{k: m[k] * f for k in keys}}) for n, f in scale.items()}


def _table(runs):
    summary = {"controllers": {n: r.metrics for n, r in runs.items()}, "claims": _claims(runs),
               "path_length_m": 0.01, "plant": "p", "robot": "r", "backend": "python"}
    return summary["claims"], format_table(SimpleNamespace(summary=summary))


def test_claims_are_judged_with_all_controllers_and_name_their_plants(robot):
    claims, table = _table(_claim_runs(robot, {"pid": 1.0, "gpc-mechanical": 1e-3, "gpc-global": 1e-3}))
    assert [c["reproduced"] for c in claims] == [True] * 4
    for c in claims:
        assert set(c["plants"]) == {"pid", "gpc-mechanical", "gpc-global"} and c["missing_controllers"] == []
        assert "ideal drives" in c["plants"]["gpc-mechanical"] and "i = tau / (ratio eta k_t)" in \
            c["plants"]["gpc-mechanical"]
        assert c["plants"]["pid"] == c["plants"]["gpc-global"] and "DC drives" in c["plants"]["pid"]
    assert table.count("REPRODUCED") == 4 and "NOT" not in table
    assert "pid, gpc-global: plant with DC drives" in table and "gpc-mechanical: mechanical plant with ideal" in table
    claims, _ = _table(_claim_runs(robot, {"pid": 1.0, "gpc-mechanical": 2.0, "gpc-global": 1e-3}))
    assert [c["reproduced"] for c in claims] == [False] * 4


@pytest.mark.parametrize("ran", [("pid", "gpc-global"), ("pid", "gpc-mechanical"), ("gpc-mechanical", "gpc-global"),
                                 ("gpc-global",)])
def test_claims_are_not_judged_unless_every_controller_ran(robot, ran):
    claims, table = _table(_claim_runs(robot, {n: (1.0 if n == "pid" else 1e-3) for n in ran}))
    assert [c["quantity"] for c in claims] == ["rms_error_m", "copper_loss_J", "sum_tau2_Ts", "rms_antagonistic_Nm"]
    missing = [n for n in ("pid", "gpc-mechanical", "gpc-global") if n not in ran]
    for c in claims:
        assert c["reproduced"] is None and c["missing_controllers"] == missing
        assert set(c["values"]) == set(ran) == set(c["plants"])
    assert table.count("NOT JUDGED") == 4 and "REPRODUCED" not in table
    assert f"not judged: {', '.join(missing)} did not run" in table


# -- the scenario file ----------------------------------------------------------------------------


def test_shipped_scenario_parses(data):
    sc = _parse(data)
    assert sc.name == "robot-s-curve" and sc.samples == round(sc.duration / sc.Ts)
    assert sc.plant.endswith("platform-4rrr-mismatch.toml") and sc.robot == "platform-4rrr"


@pytest.mark.parametrize("table, key", [("scenario", "sampling"), ("trajectory", "radius"), ("noise", "std"),
                                        ("pid", "Kp"), ("kalman", "G")])
def test_unknown_keys_are_errors(data, table, key):
    d = copy.deepcopy(data)
    d[table][key] = 1.0
    with pytest.raises(RobotExperimentError, match=rf"{table}\.{key}: unknown key"):
        _parse(d)


def test_unknown_gpc_key_is_an_error(data):
    d = copy.deepcopy(data)
    d["gpc"]["global"]["lamda"] = 0.1
    with pytest.raises(RobotExperimentError, match=r"gpc\.global\.lamda: unknown key"):
        _parse(d)


def test_motion_longer_than_the_run_is_refused(data):
    d = copy.deepcopy(data)
    d["trajectory"]["duration"] = 10.0
    with pytest.raises(RobotExperimentError, match="trajectory.duration"):
        _parse(d)


def test_trajectory_leaving_the_workspace_is_refused_before_anything_runs(data, tmp_path):
    d = copy.deepcopy(data)
    d["trajectory"]["amplitude"] = 0.35
    out = tmp_path / "run"
    with pytest.raises(RobotExperimentError, match=r"leaves the workspace of platform-4rrr at t = [0-9.]+ s"):
        run_experiment(_parse(d), out, backend="python")
    assert not out.exists()


def test_bad_backend_is_refused(data):
    with pytest.raises(RobotExperimentError, match="backend"):
        run_experiment(_parse(_short(data)), None, backend="fortran")


# -- runs -------------------------------------------------------------------------------------------


def test_short_run_writes_logs_summary_and_figures(data, tmp_path, monkeypatch):
    import controllers.engine.simulate as engine

    monkeypatch.setattr(engine, "PROGRESS_AFTER_S", 0.0)  # report this short run as a long one would be
    progress = []
    result = run_experiment(_parse(_short(data)), tmp_path, backend="python", progress=progress.append)
    names = {"pid", "gpc-mechanical", "gpc-global"}
    assert {p.name for p in tmp_path.glob("*.csv")} == {f"{n}.csv" for n in names}
    assert {p.name for p in result.figures} == {"path.png", "error.png", "torques.png"}
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["controllers"]) == names
    assert [c["quantity"] for c in summary["claims"]] == ["rms_error_m", "copper_loss_J", "sum_tau2_Ts",
                                                          "rms_antagonistic_Nm"]
    for c in summary["claims"]:
        assert isinstance(c["reproduced"], bool) and set(c["values"]) == names
    assert sum("100 %" in p for p in progress) == 3
    # the logged torques are the plant's: for the drive plant N M_k, for the mechanical plant the input
    log = np.genfromtxt(tmp_path / "gpc-mechanical.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(log["tau1"], log["u1_Nm"])
    # every GPC tracks this slow, small path (m): far below the PID's error
    m = summary["controllers"]
    assert m["gpc-global"]["rms_error_m"] < m["pid"]["rms_error_m"]


def test_c_backend_without_output_folder_leaves_nothing_behind(data, tmp_path, monkeypatch):
    """The C harness's work folder is removed after the run (the harness is stood in for by the
    reference loop, which writes a file into the folder it is given as the harness does)."""
    import controllers.experiments.robot as rx

    folders = []

    def fake_c(prep, kind, progress, work, precision="double"):
        work.mkdir(parents=True, exist_ok=True)
        (work / f"gpc-{kind}.csv").write_text("t\n", encoding="utf-8")
        folders.append(work)
        return rx._gpc_python(prep, kind, progress)

    monkeypatch.setattr(rx, "_gpc_c", fake_c)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    result = run_experiment(_parse(_short(data, duration=0.08)), None, backend="c", controllers=("gpc-global",))
    assert result.out_dir is None and "gpc-global" in result.runs
    assert len(folders) == 1 and not folders[0].exists()
    assert list(tmp_path.iterdir()) == []


def _nominal(data):
    d = copy.deepcopy(data)
    d["scenario"]["plant"] = "platform-4rrr"
    d["noise"] = {"pose_std": [0.0, 0.0, 0.0], "joint_std": 0.0, "seed": 0}
    return d


@pytest.mark.slow   # a 2 s robot run; the default run has the short runs above
def test_global_gpc_without_mismatch_or_noise_tracks_within_the_datasheet(data):
    """Shipped trajectory, plant = model, no noise: RMS error < 0.1 % of the path, limits kept."""
    result = run_experiment(_parse(_nominal(data)), None, backend="python", controllers=("gpc-global",))
    m = result.summary["controllers"]["gpc-global"]
    assert m["rms_error_m"] < 1e-3 * result.summary["path_length_m"]
    assert m["voltage_limit_exceeded"] is False and m["current_limit_exceeded"] is False, m
    assert all(pk <= lim for pk, lim in zip(m["peak_voltage_per_drive_V"], m["max_voltage_V"])), m
    assert all(pk <= lim for pk, lim in zip(m["peak_current_per_drive_A"], m["max_current_A"])), m


@pytest.mark.slow
def test_shipped_scenario_gpc_shares_the_torques_without_conflict(data, tmp_path):
    """The shipped run: each GPC's RMS antagonistic torque below 1 % of the PID's."""
    result = run_experiment(_parse(data), tmp_path, backend="python", figures=False)
    m = result.summary["controllers"]
    for g in ("gpc-mechanical", "gpc-global"):
        assert m[g]["rms_antagonistic_Nm"] < CONFLICT_FRACTION * m["pid"]["rms_antagonistic_Nm"], m


def _relative_differences(a, b, path=""):
    out = []
    if isinstance(a, dict) or isinstance(b, dict):
        if not (isinstance(a, dict) and isinstance(b, dict)) or set(a) != set(b):
            return [(path, a, b)]
        for k in a:
            out += _relative_differences(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) or isinstance(b, list):
        if not (isinstance(a, list) and isinstance(b, list)) or len(a) != len(b):
            return [(path, a, b)]
        for i, (x, y) in enumerate(zip(a, b)):
            out += _relative_differences(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        if abs(a - b) > 1e-8 * abs(a) + 1e-300:
            out.append((path, a, b))
    elif a != b and not path.endswith(".backend"):
        out.append((path, a, b))
    return out


def test_relative_differences_sees_extra_keys_and_lengths():
    a = {"x": 1.0, "l": [1.0, 2.0], "d": {"k": "v"}}
    assert _relative_differences(a, copy.deepcopy(a)) == []
    assert _relative_differences(a, {**a, "extra": 1.0}) == [("", a, {**a, "extra": 1.0})]
    assert _relative_differences({**a, "extra": 1.0}, a) != []
    assert _relative_differences(a, {**a, "l": [1.0, 2.0, 3.0]}) == [(".l", [1.0, 2.0], [1.0, 2.0, 3.0])]
    assert _relative_differences({**a, "l": [1.0]}, a) != []
    assert _relative_differences(a, {**a, "d": {"k": "v", "j": None}}) != []
    assert _relative_differences(a, {**a, "l": 1.0}) != []
    assert _relative_differences(a, {**a, "x": 1.0 + 1e-6}) == [(".x", 1.0, 1.0 + 1e-6)]


@pytest.mark.slow
def test_c_and_python_backends_give_the_same_summary(data, tmp_path):
    sc = _parse(_short(data, duration=0.2))
    py = run_experiment(sc, tmp_path / "py", backend="python", figures=False).summary
    c = run_experiment(sc, tmp_path / "c", backend="c", figures=False).summary
    assert c["backend"] == "c" and py["backend"] == "python"
    assert _relative_differences(py, c) == []


def test_conflict_claim_is_not_judged_on_rounding_noise():
    """Two antagonistic torques at rounding level (1.29e-15 against 1.28e-15) decide nothing."""
    from types import SimpleNamespace

    base = {"rms_error_m": 1e-4, "copper_loss_J": 1.0, "sum_tau2_Ts": 1.0, "rms_torque_Nm": 1.0}
    runs = {n: SimpleNamespace(metrics={**base, "rms_antagonistic_Nm": a})
            for n, a in (("pid", 1.28e-15), ("gpc-mechanical", 1.29e-15), ("gpc-global", 1e-16))}
    conflict = _claims(runs)[-1]
    assert conflict["applicable"] is False and conflict["reproduced"] is None
    runs["pid"].metrics["rms_antagonistic_Nm"] = 1e-3  # a real conflict is judged
    runs["gpc-mechanical"].metrics["rms_antagonistic_Nm"] = 1e-6
    conflict = _claims(runs)[-1]
    assert conflict["applicable"] is True and conflict["reproduced"] is True
