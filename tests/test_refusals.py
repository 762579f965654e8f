"""Every class of bad input is refused cleanly through the command line, and nothing is written.

One table-driven test per class of failure: names that would break what comes after them, names
that would decide a path outside the output folder, sizes that would run away, values that
overflow, output folders that cannot be used, and commands that would be left half done. Each case
must exit with status 2 and one line naming the file or option, without a traceback, and leave
the output folder and the build folder (``GPCGEN_BUILD_DIR``, fresh per test) exactly as they were.
Generated cases (hypothesis) sit beside the hand-written ones for names and sizes.
"""

from __future__ import annotations

import os
import re

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cli
from controllers.experiments.scenario_file import MAX_HORIZON, MAX_SAMPLES, SCENARIO_DIR
from modelgen.cbuild import BUILD_DIR_VARIABLE
from modelgen.description import ROBOTS_DIR
from modelgen.names import NAME_MAX, name_problem


def snapshot(*folders) -> dict:
    """Every file below the folders with its size and modification time (a changed or new file shows)."""
    out = {}
    for folder in folders:
        for root, dirs, files in os.walk(folder):
            for f in files:
                p = os.path.join(root, f)
                st_ = os.lstat(p)      # a symbolic link as itself: a dangling one has no target
                out[p] = (st_.st_size, st_.st_mtime_ns)
            for d in dirs:
                out[os.path.join(root, d)] = "dir"
    return out


@pytest.fixture
def place(tmp_path, monkeypatch):
    """A fresh work folder (the current directory), output folder and build folder."""
    work, build = tmp_path / "work", tmp_path / "build"
    work.mkdir()
    build.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv(BUILD_DIR_VARIABLE, str(build))
    return work, build


def refused(place, args, *expected):
    work, build = place
    before = snapshot(work, build)
    res = CliRunner().invoke(cli.main, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in res.output, res.output
    for text in expected:
        assert text in lines[0], (text, lines[0])
    after = snapshot(work, build)
    written = {k for k in after if k not in before or after[k] != before[k]}
    assert not written - _inputs(work), f"written: {sorted(written)}"
    return lines[0]


def _inputs(work) -> set:
    return {str(p) for p in work.glob("*.toml")}


def _edited(source, work, name, edits):
    """``source`` with each ``(old, new)`` edit made once (``old`` must be there), written as ``work/name.toml``."""
    text = source.read_text(encoding="utf-8")
    for a, b in edits:
        assert a in text, a
        text = text.replace(a, b, 1)
    path = work / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _scenario(work, name, edits, kind_file="siso-offset"):
    return _edited(SCENARIO_DIR / f"{kind_file}.toml", work, name, edits)


def _robot(work, name, edits):
    return _edited(ROBOTS_DIR / "fivebar.toml", work, name, edits)


# -- names -----------------------------------------------------------------------------------------

ROBOT_NAMES = ["2link", "a--b", "ab-", "casadi-x", "GpcArm", "a" * (NAME_MAX + 1), "my arm", "x.y"]


@pytest.mark.parametrize("bad", ROBOT_NAMES)
def test_robot_names_that_break_generation_are_refused(place, bad):
    path = _robot(place[0], "robot", [('name = "fivebar"', f'name = "{bad}"')])
    for command in (["generate", str(path), "--out", "gen"], ["inspect", str(path)]):
        refused(place, command, str(path), "name: expected")


@pytest.mark.parametrize("key,bad", [("scenario", "../x"), ("scenario", "a/b"), ("controller", "../../etc"),
                                     ("controller", "x y"), ("case", ".."), ("case", "")])
def test_names_that_would_decide_a_path_are_refused(place, key, bad):
    old = {"scenario": 'name = "siso-offset"', "controller": 'name = "absolute"', "case": 'name = "input"'}[key]
    path = _scenario(place[0], "s", [(old, f'name = "{bad}"')])
    refused(place, ["simulate", str(path), "--backend", "python", "--out", "o"], str(path), "name: expected")


@settings(max_examples=200, suppress_health_check=[HealthCheck.function_scoped_fixture], deadline=None)
@given(st.one_of(st.text(min_size=0, max_size=60),
                 st.from_regex(r"[a-z][a-z0-9]{0,6}(-[a-z0-9]{1,4}){0,3}", fullmatch=True)))
def test_generated_names_accepted_only_if_every_use_accepts_them(text):
    """Judged by the uses, not by the rule's own pattern: an accepted name is taken by CasADi as a
    Function name (with '-' as '_'), is a C identifier, and is a plain file name; a name one of
    those uses refuses is never accepted."""
    import casadi as ca

    c_form = text.replace("-", "_")
    try:
        x = ca.SX.sym("x")
        ca.Function(f"{c_form}_mass_matrix", [x], [2 * x])
        casadi_ok = True
    except RuntimeError:
        casadi_ok = False
    usable = (casadi_ok and c_form.isidentifier() and c_form.isascii() and text not in ("", ".", "..")
              and os.sep not in text and len(text) <= NAME_MAX)
    if name_problem(text) is None:
        assert usable, text
    elif not usable:
        assert name_problem(text) is not None


# -- sizes and values ------------------------------------------------------------------------------

SIZE_CASES = [
    ("horizon", [("\nN = 10\n", f"\nN = {MAX_HORIZON + 1}\n")], "controller[0].N", f"at most {MAX_HORIZON}"),
    ("horizon-huge", [("\nN = 10\n", "\nN = 100000\n")], "controller[0].N", "at most"),
    ("duration", [("duration = 40.0", "duration = 1e12")], "scenario.duration", f"at most {MAX_SAMPLES:,}"),
    ("overflow", [("A = [[0.0, 1.0], [-1.0, -2.0]]", "A = [[1e300, 1.0], [0.0, -2.0]]")], "plant.A", "cannot be sampled"),
]


@pytest.mark.parametrize("case,edits,key,reason", SIZE_CASES, ids=[c[0] for c in SIZE_CASES])
def test_sizes_and_values_that_run_away_are_refused(place, case, edits, key, reason):
    path = _scenario(place[0], "s", edits)
    refused(place, ["simulate", str(path), "--backend", "python", "--out", "o"], str(path), key, reason)


def test_samples_that_run_away_in_mapc_are_refused(place):
    path = _scenario(place[0], "m", [("samples = 300", "samples = 100000000000")], "mapc-tracking")
    refused(place, ["simulate", str(path), "--out", "o"], "experiment.samples", "at most")


def test_robot_scenario_duration_that_runs_away_is_refused(place):
    import shutil

    shutil.copytree(SCENARIO_DIR / "robots", place[0] / "robots")
    path = _scenario(place[0], "r", [("duration = 2.5", "duration = 1e12")], "robot-s-curve")
    refused(place, ["simulate", str(path), "--out", "o"], "scenario.duration", "at most")


@settings(max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture], deadline=None)
@given(st.integers(min_value=MAX_HORIZON + 1, max_value=10**12))
def test_generated_horizons_are_refused_up_front(tmp_path_factory, N):
    from controllers.experiments.lti_scenario import ScenarioError, parse_scenario
    import tomllib

    data = tomllib.loads((SCENARIO_DIR / "siso-offset.toml").read_text(encoding="utf-8"))
    data["controller"][0]["N"] = N
    data["controller"][0]["Nu"] = 1
    with pytest.raises(ScenarioError, match="at most"):
        parse_scenario(data, "generated.toml")


def test_robot_values_that_make_the_model_not_finite_are_refused(place):
    path = _robot(place[0], "robot", [("inertia = 5.52e-4", "inertia = 1e308")])
    refused(place, ["inspect", str(path)], str(path), "(model)", "not finite")


# -- output folders --------------------------------------------------------------------------------


def test_output_folders_that_cannot_be_used_are_refused(place):
    work, _ = place
    (work / "afile").write_text("x", encoding="utf-8")
    scen = SCENARIO_DIR / "siso-offset.toml"
    refused(place, ["simulate", str(scen), "--backend", "python", "--out", "afile"], "--out", "not a folder")
    refused(place, ["simulate", str(scen), "--backend", "python", "--out", "afile/sub"], "--out", "which is a file")
    refused(place, ["demo", "--out", "afile"], "--out", "not a folder")
    refused(place, ["generate", "fivebar", "--out", "afile"], "--out", "not a folder")
    refused(place, ["bench", "model", "fivebar", "--json", "afile/x.json"], "--json", "which is a file")
    refused(place, ["bench", "controller", "--json", str(work)], "--json", "is a folder")
    refused(place, ["bench", "export", "--json", str(work)], "--json", "is a folder")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder: no unwritable folder to test")
def test_unwritable_output_folder_is_refused(place):
    work, _ = place
    locked = work / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        refused(place, ["simulate", str(SCENARIO_DIR / "siso-offset.toml"), "--backend", "python", "--out",
                        "locked/o"], "--out", "cannot be written")
    finally:
        locked.chmod(0o700)


# -- half-done commands and shipped files ----------------------------------------------------------


def test_generate_checks_every_robot_before_writing_any(place):
    work, _ = place
    good = _robot(work, "good", [('name = "fivebar"', 'name = "good-arm"')])
    bad = _robot(work, "bad", [('name = "fivebar"', 'name = "2bad"')])
    refused(place, ["generate", str(good), str(bad), "--out", "gen"], str(bad), "name: expected")
    assert not (work / "gen").exists()


def test_a_user_robot_named_like_a_shipped_one_never_replaces_its_code(place, monkeypatch):
    from modelgen import codegen

    work, _ = place
    same = _robot(work, "fivebar", [("mass = 0.10 ", "mass = 0.20 ")])
    monkeypatch.chdir(codegen.DEFAULT_OUT.parent)          # where ./generated is the shipped tree
    refused(place, ["generate", str(same)], "is a shipped robot's")
    monkeypatch.chdir(work)                                # elsewhere it goes to ./generated there
    res = CliRunner().invoke(cli.main, ["generate", str(same)])
    assert res.exit_code == 0, res.output
    assert (work / "generated" / "fivebar" / "manifest.json").is_file()
    check = CliRunner().invoke(cli.main, ["generate", str(same), "--check"])
    assert check.exit_code == 0 and "checking    generated" in check.output


# -- the Python API: the same rules as the files ---------------------------------------------------


def test_gpc_horizons_that_would_hang_are_refused_with_the_limit():
    import numpy as np

    from controllers.gpc.controller import GPC, GPCError
    from controllers.gpc.checks import MAX_STACK_BYTES

    with pytest.raises(GPCError, match=r"^N: horizons N = 1000000000.* GiB allowed"):
        GPC(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), N=10**9, Nu=1)
    assert MAX_STACK_BYTES == 1024**3


@pytest.mark.parametrize("where", ["gpc", "plant", "loop"])
def test_complex_arrays_are_refused_not_cut_to_their_real_part(where, tmp_path):
    import warnings

    import numpy as np

    A = np.array([[0.5, 0.1j], [0.0, 0.9]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")               # no ComplexWarning may be the only sign
        if where == "gpc":
            from controllers.gpc.controller import GPC, GPCError

            with pytest.raises(GPCError, match="^A: expected real numbers"):
                GPC(A, np.ones((2, 1)), np.ones((1, 2)), N=3, Nu=1)
        elif where == "plant":
            from controllers.engine.plants import LTIPlant, SimulationError

            with pytest.raises(SimulationError, match="^A: expected real numbers"):
                LTIPlant(A, np.ones((2, 1)), np.ones((1, 2)), 0.1)
        else:
            from controllers.loop.model import LoopError, lti_model

            with pytest.raises(LoopError, match="^A: expected real numbers"):
                lti_model("cplx", A, np.ones((2, 1)), np.ones((1, 2)), "discrete", tmp_path)


def test_a_step_with_arguments_of_the_wrong_shape_names_them(tmp_path):
    import numpy as np

    from controllers.loop.binding import CLibrary, CLoop
    from controllers.loop.build import build_library
    from controllers.loop.reference import ReferenceLoop
    from controllers.loop.model import LoopError, LoopSettings, lti_model

    spec = lti_model("shape_test", [[0.9]], [[0.1]], [[1.0]], "discrete", tmp_path)
    settings = LoopSettings.make(spec, N=4, Nu=2, Ts=0.1, Qu=0.1, Sq=np.eye(1), Sr=np.eye(1))
    loops = [ReferenceLoop(spec, settings), CLoop(CLibrary(build_library([spec], tmp_path)), spec, settings)]
    for loop in loops:
        with pytest.raises(LoopError, match=r"^y: expected 1 measurements"):
            loop.step(np.zeros(3), np.zeros((4, 1)))
        with pytest.raises(LoopError, match=r"^w: expected the reference over the horizon, shape \(4, 1\)"):
            loop.step(np.zeros(1), np.zeros((3, 1)))
        assert np.isfinite(loop.step(np.zeros(1), np.ones((4, 1)))).all()  # the right shapes still step
