"""The [constraints] tables of scenario files: every key, every refusal, and an LTI scenario on both backends."""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest

from controllers.experiments import lti
from controllers.experiments.lti_scenario import ScenarioError, parse_scenario
from controllers.experiments.robot_scenario import RobotExperimentError, parse_robot_scenario, prepare
from controllers.experiments.scenario_file import SCENARIO_DIR

LTI_FILE = SCENARIO_DIR / "siso-offset.toml"
ROBOT_FILE = SCENARIO_DIR / "robot-s-curve-limits.toml"


@pytest.fixture(scope="module")
def lti_data():
    return tomllib.loads(LTI_FILE.read_text())


@pytest.fixture(scope="module")
def robot_data():
    return tomllib.loads(ROBOT_FILE.read_text())


def _lti(data, absolute=None, incremental=None):
    d = copy.deepcopy(data)
    for c, cons in zip(d["controller"], (absolute, incremental)):
        if cons is not None:
            c["constraints"] = cons
    return d


# -- LTI: every key -------------------------------------------------------------------------------


def test_lti_constraints_every_key(lti_data):
    cons = {"u_min": -math.inf, "u_max": 2.0, "du_min": -0.5, "du_max": 0.5, "Cz": [[0.0, 1.0]],
            "z_min": -1.0, "z_max": [0.6], "soft_weight": 1e4, "max_iter": 7, "max_active": 3}
    sc = parse_scenario(_lti(lti_data, absolute=cons), LTI_FILE)
    c = sc.controllers[0].constraints
    assert sc.controllers[1].constraints is None
    assert c.u_min.tolist() == [-math.inf] and c.u_max.tolist() == [2.0]
    assert c.du_min.tolist() == [-0.5] and c.du_max.tolist() == [0.5]
    assert c.Cz.tolist() == [[0.0, 1.0]] and c.z_min.tolist() == [-1.0] and c.z_max.tolist() == [0.6]
    assert c.soft_weight.tolist() == [1e4] and c.max_iter == 7
    kw = c.gpc_kwargs()
    assert kw["max_iter"] == 7 and kw["soft_weight"].tolist() == [1e4] and kw["Cz"] is c.Cz
    assert c.max_active == 3 and kw["max_active"] == 3 and c.make_kwargs()["qp_cap"] == 3


def test_lti_constraints_absent_keys_are_none(lti_data):
    sc = parse_scenario(_lti(lti_data, incremental={"u_max": 1.0}), LTI_FILE)
    c = sc.controllers[1].constraints
    assert c.u_max.tolist() == [1.0]
    assert all(getattr(c, k) is None for k in ("u_min", "du_min", "du_max", "Cz", "z_min", "z_max", "soft_weight",
                                              "max_iter", "max_active"))
    assert not c.soft and c.make_kwargs() == {"u_min": None, "u_max": c.u_max, "du_min": None, "du_max": None}


@pytest.mark.parametrize("cons, key, reason", [
    ({"u_mx": 1.0}, "controller[0].constraints.u_mx", "u_max"),
    ({"u_min": 1.0, "u_max": 0.5}, "controller[0].constraints.u_max", "u_min <= u_max"),
    ({"u_min": math.inf}, "controller[0].constraints.u_min", "-inf"),
    ({"u_max": -math.inf}, "controller[0].constraints.u_max", "inf"),
    ({"u_max": math.nan}, "controller[0].constraints.u_max", "nan"),
    ({"u_max": "max_voltage"}, "controller[0].constraints.u_max", "no names"),
    ({"u_max": True}, "controller[0].constraints.u_max", "a boolean"),
    ({"u_max": [1.0, 2.0]}, "controller[0].constraints.u_max", "1 entries"),
    ({"du_min": 0.1}, "controller[0].constraints.du_min", "du_min <= 0"),
    ({"du_max": -0.1}, "controller[0].constraints.du_max", "du_max >= 0"),
    ({"z_min": 1.0, "z_max": 0.0}, "controller[0].constraints.z_max", "z_min <= z_max"),
    ({"Cz": [[1.0, 0.0, 0.0]], "z_max": 1.0}, "controller[0].constraints.Cz", "2 columns"),
    ({"Cz": [[1.0, 0.0]]}, "controller[0].constraints.Cz", "z_min or z_max"),
    ({"soft_weight": 10.0}, "controller[0].constraints.soft_weight", "z_min or z_max"),
    ({"z_max": 1.0, "soft_weight": 0.0}, "controller[0].constraints.soft_weight", "positive"),
    ({"z_max": [1.0, 2.0]}, "controller[0].constraints.z_max", "1 entries"),
    ({"max_iter": 0}, "controller[0].constraints.max_iter", ">= 1"),
    ({"max_iter": 2.5}, "controller[0].constraints.max_iter", "integer"),
    ({"max_active": 0}, "controller[0].constraints.max_active", ">= 1"),
    ({"max_active": 2.5}, "controller[0].constraints.max_active", "integer"),
    ({"max_active": 2**31}, "controller[0].constraints.max_active", "bounds in the active set"),
])
def test_lti_constraints_refusals_name_the_key(lti_data, cons, key, reason):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(_lti(lti_data, absolute=cons), LTI_FILE)
    assert exc.value.key == key
    assert reason in exc.value.reason


# -- LTI: both backends -----------------------------------------------------------------------------

BOUNDED = {"u_min": -math.inf, "u_max": 2.0, "du_min": -0.5, "du_max": 0.5, "z_max": 1.05, "soft_weight": 1e4}
BOUNDED_INC = {"u_min": -1.0, "u_max": 1.8, "du_max": 0.3, "Cz": [[0.0, 1.0]], "z_min": -1.0, "z_max": 0.6,
               "max_iter": 50}


def test_lti_scenario_with_constraints_agrees_on_both_backends(lti_data):
    """The bounds are active (the inputs sit on them) and the backends agree as unconstrained runs do.

    Tolerance: the unconstrained shipped scenario's logs agree to about 1e-12 between the backends
    (tests/test_c_lti.py); the constrained solve adds the active set's solve on the same QR factor,
    so the same 1e-9 absolute on inputs of order 1 keeps three orders of headroom above the
    3e-12 measured here and stays far below the bounds' effect (0.1 and more).
    """
    sc = parse_scenario(_lti(lti_data, absolute=BOUNDED, incremental=BOUNDED_INC), LTI_FILE)
    rp = lti.run_scenario(sc, None, backend="python", figures=False)
    rc = lti.run_scenario(sc, None, backend="c", figures=False)
    free = lti.run_scenario(parse_scenario(lti_data, LTI_FILE), None, backend="python", figures=False)
    for a, b, f in zip(rp.runs, rc.runs, free.runs):
        assert a.name == b.name == f.name
        np.testing.assert_allclose(a.log.u, b.log.u, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.log.y, b.log.y, rtol=0, atol=1e-9)
        cons = BOUNDED if a.controller == "absolute" else BOUNDED_INC
        # hard input bounds to rounding (the bound's eps), and an effect: the free run leaves them
        assert np.max(a.log.u) <= cons["u_max"] * (1 + 1e-12)
        assert np.max(f.log.u) > cons["u_max"]
        if a.controller == "absolute":
            assert np.max(np.abs(a.log.du[1:])) <= 0.5 * (1 + 1e-12)
            assert np.max(np.abs(f.log.du[1:])) > 0.5
        else:
            assert np.min(a.log.u) >= -1.0 * (1 + 1e-12)
            assert np.max(a.log.du) <= 0.3 * (1 + 1e-12)


def test_lti_max_active_caps_the_working_set_on_both_backends(lti_data):
    """``max_active = 1`` where the uncapped solve holds more bounds at once: the backends agree (as
    above: 1e-9 against the 3e-12 measured there), the capped run differs from the uncapped one, and
    the first move keeps the hard bounds (the projection of the cap's policy)."""
    capped = dict(BOUNDED_INC, max_active=1)
    sc = parse_scenario(_lti(lti_data, incremental=capped), LTI_FILE)
    rp = lti.run_scenario(sc, None, backend="python", figures=False)
    rc = lti.run_scenario(sc, None, backend="c", figures=False)
    full = lti.run_scenario(parse_scenario(_lti(lti_data, incremental=BOUNDED_INC), LTI_FILE), None,
                            backend="python", figures=False)
    for a, b, f in zip(rp.runs, rc.runs, full.runs):
        np.testing.assert_allclose(a.log.u, b.log.u, rtol=0, atol=1e-9)
        if a.controller == "incremental":
            assert np.max(np.abs(a.log.u - f.log.u)) > 1e-6         # the cap acts
            assert np.min(a.log.u) >= -1.0 * (1 + 1e-12) and np.max(a.log.u) <= 1.8 * (1 + 1e-12)
            assert np.max(a.log.du) <= 0.3 * (1 + 1e-12)


# -- robot: every key, every refusal -------------------------------------------------------------


def _robot(data, name="global-constrained", **cons):
    """The shipped file with ``cons`` as the constraints table of ``[gpc.<name>]`` (and no limits table)."""
    d = copy.deepcopy(data)
    d["gpc"][name].pop("limits", None)
    d["gpc"][name]["constraints"] = cons
    return d


def _limits(data, name="global-constrained", constraints=None, **limits):
    """The shipped file with ``limits`` as the limits table of ``[gpc.<name>]``."""
    d = copy.deepcopy(data)
    d["gpc"][name]["limits"] = limits
    if constraints is not None:
        d["gpc"][name]["constraints"] = constraints
    return d


def test_shipped_limits_scenario_resolves_from_the_robot_file(robot_data):
    sc = parse_robot_scenario(robot_data, ROBOT_FILE)
    assert list(sc.gpc) == ["global-clipped", "global-constrained", "mechanical-constrained"]
    assert [g.model for g in sc.gpc.values()] == ["global", "global", "mechanical"]
    assert sc.gpc["global-clipped"].clip == "max_voltage" and sc.gpc["global-clipped"].constraints is None
    prep = prepare(sc)
    drives = [prep.model.description.arms[a].drive for a in prep.model.description.driven]
    vmax = np.array([d.max_voltage for d in drives])
    imax = np.array([d.max_current for d in drives])
    tmax = np.array([d.gear_ratio * d.efficiency * d.torque_constant * d.max_current for d in drives])
    kt = np.array([d.torque_constant for d in drives])
    np.testing.assert_array_equal(prep.clip["global-clipped"], vmax)
    margin = robot_data["gpc"]["global-constrained"]["limits"]["margin"]
    R = np.array([d.resistance for d in drives])
    g = prep.constraints["global-constrained"]
    # the RE 25's L / R_a (0.10 ms) settles within Ts = 1 ms: the current is a hard bound on u_r
    np.testing.assert_allclose(g.u_max, R * imax * (1 - margin), rtol=2 * np.finfo(float).eps)
    np.testing.assert_array_equal(g.u_min, -g.u_max)
    np.testing.assert_allclose(g.u_out_max, vmax * (1 - margin), rtol=2 * np.finfo(float).eps)
    np.testing.assert_array_equal(g.u_out_min, -g.u_out_max)
    # over the horizon the terminal voltage as soft rows u_r + Cv X: Cz zero (the loop adds the
    # back-EMF's map), Dz the identity, at the same bound
    m = len(drives)
    assert g.z_output_offset and np.all(g.Cz == 0) and g.Cz.shape == (m, prep.model.nxg)
    np.testing.assert_array_equal(g.Dz, np.eye(m))
    np.testing.assert_array_equal(g.z_max, g.u_out_max)
    np.testing.assert_array_equal(g.z_min, g.u_out_min)
    notes = prep.limit_notes["global-constrained"]
    assert notes[0].startswith("current: hard bounds |u_r| <= R_a I_max") and notes[1].startswith("voltage:")
    mc = prep.constraints["mechanical-constrained"]
    mc_margin = robot_data["gpc"]["mechanical-constrained"]["limits"]["margin"]
    np.testing.assert_allclose(mc.u_max, tmax * (1 - mc_margin), rtol=4 * np.finfo(float).eps)
    np.testing.assert_array_equal(mc.u_min, -mc.u_max)
    assert mc.Cz is None and mc.z_max is None and mc.u_out_max is None
    del kt


def test_a_slow_armature_gets_soft_current_rows(robot_data):
    """At Ts = 0.5 ms the RE 25's transient keeps exp(-0.5 / 0.1026) = 7.6e-3 of its start after a
    sample, more than SETTLED: the current is bounded softly, as the model's drive-current states."""
    from controllers.experiments.limits_table import SETTLED

    d = _limits(robot_data, current="max_current", margin=0.05)
    d["scenario"]["Ts"] = 0.0005
    prep = prepare(parse_robot_scenario(d, ROBOT_FILE))
    g = prep.constraints["global-constrained"]
    drives = [prep.model.description.arms[a].drive for a in prep.model.description.driven]
    imax = np.array([dr.max_current for dr in drives])
    kt = np.array([dr.torque_constant for dr in drives])
    assert np.exp(-0.0005 * drives[0].resistance / drives[0].inductance) > SETTLED
    assert g.u_max is None and g.u_out_max is None
    np.testing.assert_allclose(g.z_max, 0.95 * imax, rtol=2 * np.finfo(float).eps)
    i, m = prep.model.dof, prep.model.n_drives
    # z = Cz X of the global state [x; x'; M_k] is the current M_k / k_t, drive by drive
    Mk = np.arange(1.0, m + 1)
    X = np.concatenate([np.zeros(2 * i), Mk])
    np.testing.assert_allclose(g.Cz @ X, Mk / kt, rtol=4 * np.finfo(float).eps)
    assert prep.limit_notes["global-constrained"][0].startswith("current: soft bounds")


def test_voltage_horizon_false_keeps_the_first_step_bound_alone(robot_data):
    prep = prepare(parse_robot_scenario(_limits(robot_data, current="max_current", voltage="max_voltage",
                                                margin=0.01, voltage_horizon=False), ROBOT_FILE))
    g = prep.constraints["global-constrained"]
    assert g.Cz is None and g.Dz is None and g.z_max is None and not g.z_output_offset
    assert g.u_out_max is not None
    assert "held over the later steps" in prep.limit_notes["global-constrained"][1]
    with pytest.raises(RobotExperimentError, match="voltage_horizon: expected a voltage limit with it"):
        parse_robot_scenario(_limits(robot_data, current="max_current", voltage_horizon=False), ROBOT_FILE)


def test_soft_current_rows_follow_the_voltage_rows(robot_data):
    """Both limits with a slow armature (Ts = 0.5 ms): z holds the terminal voltages first (the rows
    the loop's back-EMF map is added to), then the drive currents."""
    d = _limits(robot_data, current="max_current", voltage="max_voltage", margin=0.05)
    d["scenario"]["Ts"] = 0.0005
    prep = prepare(parse_robot_scenario(d, ROBOT_FILE))
    g = prep.constraints["global-constrained"]
    drives = [prep.model.description.arms[a].drive for a in prep.model.description.driven]
    m = len(drives)
    vmax = 0.95 * np.array([dr.max_voltage for dr in drives])
    imax = 0.95 * np.array([dr.max_current for dr in drives])
    assert g.z_output_offset and g.z_applied and g.Cz.shape == (2 * m, prep.model.nxg)
    assert np.all(g.Cz[:m] == 0)
    np.testing.assert_array_equal(g.Dz, np.vstack([np.eye(m), np.zeros((m, m))]))
    np.testing.assert_allclose(g.z_max, np.concatenate([vmax, imax]), rtol=2 * np.finfo(float).eps)
    np.testing.assert_array_equal(g.z_min, -g.z_max)


@pytest.mark.parametrize("name, limits, constraints, key, reason", [
    ("global-constrained", {"current": "max_currnt"}, None, "limits.current", "'max_current'"),
    ("global-constrained", {"current": -1.0}, None, "limits.current", "positive"),
    ("global-constrained", {"voltage": 0.0}, None, "limits.voltage", "positive"),
    ("mechanical-constrained", {"voltage": "max_voltage"}, None, "limits.voltage", "no terminal voltage"),
    ("global-constrained", {"margin": 0.1}, None, "limits", "current or voltage"),
    ("global-constrained", {"current": "max_current", "margin": 0.5}, None, "limits.margin", "below 0.5"),
    ("global-constrained", {"current": "max_current", "margin": -0.1}, None, "limits.margin", ">= 0"),
    ("global-constrained", {"current": "max_current", "curent": 1.0}, None, "limits.curent", "current"),
    ("global-constrained", {"current": "max_current"}, {"u_max": 1.0}, "constraints.u_max", "limits give them"),
])
def test_limits_refusals_at_parse(robot_data, name, limits, constraints, key, reason):
    with pytest.raises(RobotExperimentError) as exc:
        parse_robot_scenario(_limits(robot_data, name, constraints, **limits), ROBOT_FILE)
    assert exc.value.key.startswith(f"gpc.{name}.{key}")
    assert reason in exc.value.reason


def test_limits_beside_rate_bounds(robot_data):
    prep = prepare(parse_robot_scenario(_limits(robot_data, current=[1.0, 1.0, 1.0, 0.5],
                                                constraints={"du_min": -0.5, "du_max": 0.5, "max_active": 4}),
                                        ROBOT_FILE))
    g = prep.constraints["global-constrained"]
    assert g.du_max.tolist() == [0.5] * 4 and g.u_out_max is None and g.max_active == 4
    R = prep.model.description.arms[prep.model.description.driven[0]].drive.resistance
    np.testing.assert_allclose(g.u_max, R * np.array([1.0, 1.0, 1.0, 0.5]), rtol=2 * np.finfo(float).eps)


def test_robot_constraints_numbers_per_drive_and_every_key(robot_data):
    sc = parse_robot_scenario(_robot(robot_data, u_min=[-1.0, -2.0, -math.inf, -4.0], u_max="max_voltage",
                                     du_min=-0.5, du_max=[0.5, 0.5, 0.5, math.inf], z="current", z_max=1.0,
                                     soft_weight=[1.0, 2.0, 3.0, 4.0], max_iter=9, max_active=5), ROBOT_FILE)
    c = prepare(sc).constraints["global-constrained"]
    assert c.u_min.tolist() == [-1.0, -2.0, -math.inf, -4.0] and c.u_max.tolist() == [24.0] * 4
    assert c.du_min.tolist() == [-0.5] * 4 and c.du_max.tolist() == [0.5, 0.5, 0.5, math.inf]
    assert c.z_min is None and c.z_max.tolist() == [1.0] * 4
    assert c.soft_weight.tolist() == [1.0, 2.0, 3.0, 4.0] and c.max_iter == 9 and c.max_active == 5


def test_gpc_model_defaults_to_the_table_name_and_is_required_otherwise(robot_data):
    d = copy.deepcopy(robot_data)
    del d["gpc"]["global-clipped"]["model"]
    with pytest.raises(RobotExperimentError) as exc:
        parse_robot_scenario(d, ROBOT_FILE)
    assert exc.value.key == "gpc.global-clipped.model"
    shipped = parse_robot_scenario(tomllib.loads((SCENARIO_DIR / "robot-s-curve.toml").read_text()))
    assert [(n, g.model, g.plain) for n, g in shipped.gpc.items()] == [("mechanical", "mechanical", True),
                                                                      ("global", "global", True)]


@pytest.mark.parametrize("name, cons, key, reason", [
    ("global-constrained", {"u_max": "max_torque"}, "u_max", "max_voltage"),
    ("mechanical-constrained", {"u_max": "max_voltage"}, "u_max", "max_torque"),
    ("global-constrained", {"du_max": "max_voltage"}, "du_max", "increments"),
    ("mechanical-constrained", {"z": "current", "z_max": 1.0}, "z", "global model"),
    ("global-constrained", {"z": "voltage", "z_max": 1.0}, "z", "'current'"),
    ("global-constrained", {"z_max": "max_current"}, "z_max", 'z = "current"'),
    ("global-constrained", {"z": "current"}, "z", "z_min or z_max"),
    ("global-constrained", {"soft_weight": 5.0}, "soft_weight", 'z = "current"'),
    ("global-constrained", {"z": "current", "z_max": 1.0, "soft_weight": -1.0}, "soft_weight", "positive"),
    ("global-constrained", {"max_iter": 0}, "max_iter", ">= 1"),
    ("global-constrained", {"max_active": -2}, "max_active", ">= 1"),
    ("global-constrained", {"u_maxx": 1.0}, "u_maxx", "u_max"),
])
def test_robot_constraints_refusals_at_parse(robot_data, name, cons, key, reason):
    with pytest.raises(RobotExperimentError) as exc:
        parse_robot_scenario(_robot(robot_data, name, **cons), ROBOT_FILE)
    assert exc.value.key == f"gpc.{name}.constraints.{key}"
    assert reason in exc.value.reason


@pytest.mark.parametrize("cons, key, reason", [
    ({"u_min": "max_voltage", "u_max": "-max_voltage"}, "u_max", "u_min <= u_max"),
    ({"u_max": [1.0, 2.0]}, "u_max", "one per drive"),
    ({"du_min": 0.5}, "du_min", "du_min <= 0"),
    ({"z": "current", "z_min": "max_current", "z_max": "-max_current"}, "z_max", "z_min <= z_max"),
])
def test_robot_constraints_contradictions_at_prepare(robot_data, cons, key, reason):
    sc = parse_robot_scenario(_robot(robot_data, **cons), ROBOT_FILE)
    with pytest.raises(RobotExperimentError) as exc:
        prepare(sc)
    assert exc.value.key == f"gpc.global-constrained.constraints.{key}"
    assert reason in exc.value.reason


@pytest.mark.parametrize("table, key, value, reason", [
    ("global-clipped", "clip", "max_current", "'max_voltage'"),
    ("mechanical-constrained", "clip", "max_voltage", "mechanical"),
    ("global-constrained", "clip", "max_voltage", "not both"),
    ("global-clipped", "model", "drives", "'mechanical', 'global'"),
])
def test_robot_clip_and_model_refusals(robot_data, table, key, value, reason):
    d = copy.deepcopy(robot_data)
    d["gpc"][table][key] = value
    with pytest.raises(RobotExperimentError) as exc:
        parse_robot_scenario(d, ROBOT_FILE)
    assert exc.value.key == f"gpc.{table}.{key}"
    assert reason in exc.value.reason


def test_a_drive_without_the_named_value_is_an_error_naming_the_key(robot_data, tmp_path):
    """A robot file whose third drive has no max_current: the torque and current names are refused."""
    from modelgen.description import ROBOTS_DIR

    text = (ROBOTS_DIR / "platform-4rrr.toml").read_text()
    lines = text.splitlines()
    # a second drive entry without max_current, used by the third arm
    block = text[text.index("[drives.re25-gp32c]"):].split("\n\n")[0]
    bare = block.replace("[drives.re25-gp32c]", "[drives.bare]")
    bare = "\n".join(ln for ln in bare.splitlines() if not ln.startswith("max_current"))
    arms = [i for i, ln in enumerate(lines) if ln.startswith('drive = "re25-gp32c"')]
    lines[arms[2]] = 'drive = "bare"'
    robot = tmp_path / "nocurrent.toml"
    robot.write_text("\n".join(lines) + "\n\n" + bare + "\n")
    d = copy.deepcopy(robot_data)
    d["scenario"]["robot"] = d["scenario"]["plant"] = str(robot)
    sc = parse_robot_scenario(d, ROBOT_FILE)
    with pytest.raises(RobotExperimentError) as exc:
        prepare(sc)
    assert exc.value.key == "gpc.global-constrained.limits.current"
    assert "drive 3" in exc.value.reason and "max_current" in exc.value.reason
