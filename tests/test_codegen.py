"""Generated C against the CasADi Functions, reproducibility, and the ZOH against scipy's expm."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest
import scipy.linalg
from click.testing import CliRunner

import cli
from modelgen import codegen, discretize
from modelgen.cbuild import compile_shared
from modelgen.discretize import DiscretizationError, zoh_function
from modelgen.model import FUNCTION_NAMES

from conftest import ROBOTS, random_states, require_tool

#: Generated C against the CasADi Function it was generated from (``codegen.written``: the model's
#: Function with the sines and cosines of the arm angles as algebra, which tests/test_trig_algebra.py
#: compares with the trigonometric one), normwise relative. Both evaluate
#: the same expression graph in the same order with the same libm, and the strict flags (ISO C99)
#: do not contract a*b + c into a fused multiply-add, so the outputs are bit-identical: measured
#: 0.0 on all 225 outputs (every Function of every shipped robot, three draws each). A few roundings
#: of the output's size are allowed for a compiler or libm that rounds one operation differently.
RTOL_C = 4 * np.finfo(float).eps


@pytest.fixture(scope="session")
def compiled(tmp_path_factory, models):
    """Each shipped robot's checked-in generated C, compiled with the strict flags into a .so (the
    object from the loop's cache of generated code, the one every library of the robot links)."""
    from controllers.loop.build import compile_model_objects

    libs = {}
    for name in ROBOTS:
        prefix = models[name].prefix
        source = codegen.DEFAULT_OUT / name / f"{prefix}.c"
        libs[name] = compile_shared(compile_model_objects([source]), tmp_path_factory.mktemp(prefix) / f"lib{prefix}.so")
    return libs


def sample_inputs(model, f, rng):
    """Inputs for Function ``f`` of ``model`` at a random reachable state (by input name)."""
    X = random_states(model, rng, 1)[0]
    x = X[:model.dof]
    Xg = np.concatenate([X, 0.02 * rng.standard_normal(model.n_drives)])
    Ac, Bc = (np.asarray(v) for v in model.exact_linearization(X))
    Ag, Bg, cg = (np.asarray(v) for v in model.global_linearization(Xg))
    values = {
        "x": x, "xd": X[model.dof:], "xdd": rng.standard_normal(model.dof), "X": X, "Xg": Xg,
        "s": np.asarray(model.inverse_kinematics(x)).ravel(),
        "tau": rng.standard_normal(model.n_drives), "u_r": rng.standard_normal(model.n_drives),
        "v": rng.standard_normal(model.n_drives), "Ts": 1e-3,
    }
    if f.name().endswith("discretize"):
        values.update(Ac=Ac, Bc=Bc)
    elif f.name().endswith("discretize_global"):
        values.update(Ac=Ag, Bc=Bg, c=cg)
    return [values[f.name_in(k)] for k in range(f.n_in())]


@pytest.mark.parametrize("name", ROBOTS)
def test_generated_c_equals_casadi_functions(name, models, compiled):
    model = models[name]
    rng = np.random.default_rng(11)
    for quantity in FUNCTION_NAMES:
        f = codegen.written(model.functions[quantity])
        ext = ca.external(f.name(), str(compiled[name]))
        for _ in range(3):
            args = sample_inputs(model, f, rng)
            for ref, got in zip(f.call(args), ext.call(args)):
                ref, got = np.asarray(ref), np.asarray(got)
                # normwise relative, no absolute floor: an exactly zero output must be zero in C too
                assert np.max(np.abs(got - ref)) <= RTOL_C * np.max(np.abs(ref)), \
                    (quantity, np.max(np.abs(got - ref)))


@pytest.mark.parametrize("name", ROBOTS)
def test_exported_symbols_carry_the_robot_prefix(name, models, compiled):
    out = subprocess.run([require_tool("nm"), "-g", "--defined-only", str(compiled[name])], capture_output=True,
                         text=True, check=True).stdout
    symbols = [line.split()[-1] for line in out.splitlines() if line.strip()]
    assert symbols
    assert [s for s in symbols if not s.startswith(models[name].prefix + "_")] == []


def test_generate_check_passes_for_every_shipped_robot():
    result = CliRunner().invoke(cli.main, ["generate", "--all", "--check"])
    assert result.exit_code == 0, result.output
    assert result.output.count("up to date") == len(ROBOTS)


def test_generation_is_reproducible_and_check_names_stale_files(tmp_path, models):
    model = models["fivebar"]
    first = codegen.render(model)
    assert first == codegen.render(model)
    assert set(first) == {"fivebar.c", "fivebar.h", "manifest.json"}
    runner = CliRunner()
    result = runner.invoke(cli.main, ["generate", "fivebar", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert runner.invoke(cli.main, ["generate", "fivebar", "--out", str(tmp_path), "--check"]).exit_code == 0
    source = tmp_path / "fivebar" / "fivebar.c"
    source.write_text(source.read_text() + "/* edited */\n")
    (tmp_path / "fivebar" / "notes.txt").write_text("stray")
    result = runner.invoke(cli.main, ["generate", "fivebar", "--out", str(tmp_path), "--check"])
    assert result.exit_code == 1
    assert "fivebar.c" in result.output and "notes.txt" in result.output
    assert "manifest.json" not in result.output
    # the hint names a command that works: run as printed, it makes --check pass
    hint = re.search(r"run '(gpcgen [^']+)' to refresh it", result.output)
    assert hint, result.output
    argv = shlex.split(hint.group(1))[1:]
    assert argv == ["generate", "fivebar", "--out", str(tmp_path)]
    assert runner.invoke(cli.main, argv).exit_code == 0
    (tmp_path / "fivebar" / "notes.txt").write_text("stray")
    result = runner.invoke(cli.main, ["generate", "fivebar", "--out", str(tmp_path), "--check"])
    assert result.exit_code == 1 and "notes.txt" in result.output
    shutil.rmtree(tmp_path / "fivebar")
    result = runner.invoke(cli.main, ["generate", "fivebar", "--out", str(tmp_path), "--check"])
    assert result.exit_code == 1 and "missing" in result.output


def test_manifest_records_versions_and_hashes(models):
    import hashlib

    for name in ROBOTS:
        directory = codegen.DEFAULT_OUT / name
        manifest = json.loads((directory / "manifest.json").read_text())
        assert manifest["casadi_version"] == ca.__version__
        assert manifest["robot_sha256"] == models[name].description.sha256
        for file, digest in manifest["files"].items():
            assert hashlib.sha256((directory / file).read_bytes()).hexdigest() == digest
        assert set(manifest["functions"]) == set(FUNCTION_NAMES)
        text = (directory / f"{models[name].prefix}.c").read_text()
        assert "/work" not in text and "/tmp" not in text


def test_generate_without_robots_is_a_usage_error():
    result = CliRunner().invoke(cli.main, ["generate"])
    assert result.exit_code == 2


# ---------------------------------------------------------------------------------------------
# zero-order hold
# ---------------------------------------------------------------------------------------------


def zoh_reference(Ac, Bc, Ts, c=None):
    """ZOH from scipy's expm of the augmented matrix."""
    nx = Ac.shape[0]
    inputs = Bc if c is None else np.hstack([Bc, c.reshape(-1, 1)])
    m = inputs.shape[1]
    aug = np.zeros((nx + m, nx + m))
    aug[:nx, :nx] = Ac * Ts
    aug[:nx, nx:] = inputs * Ts
    E = scipy.linalg.expm(aug)
    return E[:nx, :nx], E[:nx, nx:]


def rel_err(a, b):
    """Largest entry error relative to the largest entry of the reference (no absolute floor)."""
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


#: ZOH against scipy's expm, relative to the largest entry. Measured at most 9e-16 on the random
#: systems with ||Ac Ts|| <= 1 and on every shipped robot, so 5e-14 is within two orders of it;
#: at ||Ac Ts|| ~ 20 (scale 300) the scaling and squaring of both sides amplifies rounding and the
#: error is measured at 1.8e-13 (these draws; 7.9e-13 at most over 200), held at 1e-11, twelve
#: times the worst of the 200.
ZOH_RTOL = 5e-14
ZOH_RTOL_LARGE_NORM = 1e-11


@pytest.mark.parametrize("scale", [1e-3, 1.0, 30.0, 300.0])
def test_discretize_equals_scipy_expm_on_random_systems(scale):
    rng = np.random.default_rng(int(scale * 1000) % 2**31)
    for _ in range(10):
        nx, nu = rng.integers(1, 9), rng.integers(1, 5)
        Ac = rng.standard_normal((nx, nx)) * scale
        Bc = rng.standard_normal((nx, nu))
        c = rng.standard_normal(nx)
        A, B, e = discretize(Ac, Bc, 1e-2, c)
        A_ref, BE_ref = zoh_reference(Ac, Bc, 1e-2, c)
        tol = ZOH_RTOL if scale <= 30.0 else ZOH_RTOL_LARGE_NORM
        assert rel_err(A, A_ref) < tol
        assert rel_err(np.hstack([B, e[:, None]]), BE_ref) < tol
        zoh = zoh_function("zoh_test", int(nx), int(nu), affine=True)
        A2, B2, e2 = (np.asarray(v) for v in zoh(Ac, Bc, c, 1e-2))
        assert rel_err(A2, A_ref) < tol
        assert rel_err(np.hstack([B2, e2]), BE_ref) < tol


@pytest.mark.parametrize("name", ROBOTS)
def test_robot_zoh_equals_scipy_expm(name, models, compiled):
    model = models[name]
    rng = np.random.default_rng(12)
    ext = ca.external(f"{model.prefix}_discretize_global", str(compiled[name]))
    for X in random_states(model, rng, 3):
        Xg = np.concatenate([X, 0.01 * rng.standard_normal(model.n_drives)])
        Ac, Bc, c = (np.asarray(v) for v in model.global_linearization(Xg))
        c = c.ravel() + rng.standard_normal(model.nxg)     # an affine term that is not zero
        A_ref, BE_ref = zoh_reference(Ac, Bc, 1e-3, c)
        for A, B, e in (discretize(Ac, Bc, 1e-3, c), ext(Ac, Bc, c, 1e-3)):
            assert rel_err(A, A_ref) < ZOH_RTOL
            assert rel_err(np.hstack([np.asarray(B), np.asarray(e).reshape(-1, 1)]), BE_ref) < ZOH_RTOL


def test_generated_zoh_signals_failure_with_nan():
    """Ts <= 0, a non-finite input, or a norm beyond the squaring budget give NaN, never numbers."""
    zoh = zoh_function("zoh_fail", 2, 1, affine=True, max_squarings=16)
    Ac, Bc, c = np.eye(2), np.ones((2, 1)), np.ones(2)
    good = [np.asarray(v) for v in zoh(Ac, Bc, c, 0.1)]
    assert all(np.all(np.isfinite(v)) for v in good)
    rotation = np.array([[0.0, 1.0], [-1.0, 0.0]])   # expm is bounded however large the norm
    theta13 = 5.371920351148152
    for args in ((Ac, Bc, c, 0.0), (Ac, Bc, c, -0.1), (Ac, Bc, c, float("nan")),
                 (rotation * theta13 * 2**16 * 1.5, Bc, c, 1.0),     # needs 17 squarings
                 (Ac, Bc * np.nan, c, 0.1), (Ac, Bc, c * np.inf, 0.1)):
        outs = [np.asarray(v) for v in zoh(*args)]
        assert all(np.all(np.isnan(v)) for v in outs), args
    # 16 squarings, the last count inside the budget: finite, and a rotation
    A, B, e = (np.asarray(v) for v in zoh(rotation * theta13 * 2**15 * 1.5, Bc, c, 1.0))
    assert np.all(np.isfinite(A)) and np.all(np.isfinite(B))
    assert np.allclose(A @ A.T, np.eye(2), atol=1e-9)


def test_discretize_takes_numpy_scalars_and_refuses_booleans():
    A, _ = discretize(np.eye(2), np.ones((2, 1)), np.float32(0.1))
    assert np.allclose(A, np.exp(0.1) * np.eye(2), rtol=1e-7)
    with pytest.raises(DiscretizationError, match="Ts"):
        discretize(np.eye(2), np.ones((2, 1)), True)


def test_inspect_refuses_at_without_the_model():
    result = CliRunner().invoke(cli.main, ["inspect", "fivebar", "--no-model", "--at", "nan,0.3"])
    assert result.exit_code == 2 and "--no-model" in result.output


@pytest.mark.parametrize("bad, message", [
    (dict(Ac=np.ones((2, 3))), "Ac: expected a square matrix"),
    (dict(Bc=np.ones((3, 1))), "Bc: expected 2 rows"),
    (dict(Ts=0.0), "Ts: expected a positive"),
    (dict(Ts=float("nan")), "Ts: expected a positive"),
    (dict(Ac=np.array([[np.inf, 0], [0, 1]])), "Ac: contains non-finite"),
    (dict(c=np.ones(3)), "c: expected shape (2,)"),
])
def test_discretize_refuses_bad_arguments(bad, message):
    args = dict(Ac=np.eye(2), Bc=np.ones((2, 1)), Ts=0.1, c=None) | bad
    with pytest.raises(DiscretizationError, match=message.replace("(", r"\(").replace(")", r"\)")):
        discretize(args["Ac"], args["Bc"], args["Ts"], args["c"])


# ---------------------------------------------------------------------------------------------
# inspect
# ---------------------------------------------------------------------------------------------


def test_inspect_at_an_unreachable_pose_is_refused_clearly():
    result = CliRunner().invoke(cli.main, ["inspect", "platform-4rrr", "--at", "0,0.9,0"])
    assert result.exit_code == 2
    assert "cannot reach" in result.output and "arm" in result.output
    assert "Traceback" not in result.output


def test_inspect_at_with_the_wrong_number_of_coordinates():
    result = CliRunner().invoke(cli.main, ["inspect", "fivebar", "--at", "0,0.3,0"])
    assert result.exit_code == 2
    assert "expected 2 numbers" in result.output


def test_inspect_json_reports_matrices_at_the_pose(models):
    result = CliRunner().invoke(cli.main, ["inspect", "fivebar", "--json", "--at", "0.01,0.29"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    x = np.array([0.01, 0.29])
    assert np.allclose(info["at"]["R"], np.asarray(models["fivebar"].null_space(x)), rtol=1e-15)
    assert np.array(info["at"]["Ac"]).shape == (4, 4)
    assert info["functions"]["exact_linearization"]["symbol"] == "fivebar_exact_linearization"
