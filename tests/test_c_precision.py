"""The loop in single precision: strict builds of both precisions, float model code, a measured run.

* every C file of the loop (the library and the harness main) compiles with the project's strict
  flags plus ``-fshort-enums`` (the ARM embedded ABI) and ``-ffp-contract=off`` in double and in
  single, the single build also clean under ``-Wdouble-promotion -Wfloat-conversion`` (no double
  arithmetic); so does the model code rendered for float;
* :func:`modelgen.codegen.render_functions` is reproducible and its float code calls no double
  math function;
* a robot case in the harness in single against double (:func:`controllers.bench.precision.compare_precisions`):
  the single run is stable, computed in float, and within a bound set from the measurement.
"""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

from controllers.bench.precision import SIGNALS, compare_precisions
from controllers.engine import harness
from controllers.engine.harness import ENGINE_DIR
from controllers.loop.build import C_DIR, LIBRARY_SOURCES
from controllers.loop.model import LoopError
from modelgen.cbuild import STRICT_FLAGS, compiler
from modelgen.codegen import render_functions

EMBEDDED_FLAGS = ("-fshort-enums", "-ffp-contract=off")
SINGLE_FLAGS = ("-DGPCGEN_SINGLE", "-Wdouble-promotion", "-Wfloat-conversion")
#: The harness's compile-time names (any symbol: the files are compiled, not linked).
HARNESS_DEFINES = ("-DGG_LINEARIZATION=f_lin", "-DGG_PLANT_STEP=f_plant", "-DGG_INPUT_MAP=f_map",
                   "-DGG_FORCE_OFFSET=f_force", "-DGG_OUTPUT_OFFSET=f_out")


def _compile(source, flags, tmp_path):
    cmd = [*compiler(), *STRICT_FLAGS, *EMBEDDED_FLAGS, *flags, "-O2", "-I", str(C_DIR), "-c", str(source), "-o",
           str(tmp_path / "out.o")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, (" ".join(cmd), proc.stderr)


@pytest.mark.parametrize("precision", ["double", "single"])
@pytest.mark.parametrize("name", [*LIBRARY_SOURCES, "harness.c"])
def test_loop_compiles_strictly_with_short_enums(name, precision, tmp_path):
    flags = SINGLE_FLAGS if precision == "single" else ()
    source = C_DIR / name
    if name == "harness.c":                 # the engine's compiled backend, beside its driver
        flags = (*flags, *HARNESS_DEFINES)
        source = ENGINE_DIR / name
    _compile(source, flags, tmp_path)


@pytest.fixture(scope="module")
def fivebar_functions():
    import modelgen.model as mm

    robot = mm.load("fivebar")
    # the inverse kinematics keeps atan2 and acos (its outputs are the angles), the mass matrix and
    # the relations' Jacobian of the physical coordinates cos and sin; the others have them written
    # as algebra
    return [robot.functions[q] for q in ("exact_linearization", "input_map", "gravity_force", "inverse_kinematics",
                                         "mass_matrix", "constraint_jacobian")]


def test_render_functions_for_float(fivebar_functions, tmp_path):
    files = render_functions(fivebar_functions, "fb_single", "float")
    assert files == render_functions(fivebar_functions, "fb_single", "float")  # byte for byte
    assert set(files) == {"fb_single.c", "fb_single.h"}
    source = files["fb_single.c"].decode()
    assert "#define casadi_real float" in source
    assert re.search(r"(?<![\w.])(sin|cos|sqrt|atan2|acos|pow|log|fabs|ceil|fmax)\(", source) is None
    assert "sinf(" in source and "atan2f(" in source
    assert re.search(r"(?<![\w.])\d+\.\d*(e[-+]?\d+)?(?![\w.f])", source) is None  # every literal a float
    double = render_functions(fivebar_functions, "fb_double", "double")["fb_double.c"].decode()
    assert "#define casadi_real double" in double and "sin(" in double
    path = tmp_path / "fb_single.c"
    path.write_bytes(files["fb_single.c"])
    (tmp_path / "fb_single.h").write_bytes(files["fb_single.h"])
    _compile(path, ("-Wdouble-promotion", "-Wfloat-conversion"), tmp_path)


def test_render_functions_refuses(fivebar_functions):
    with pytest.raises(ValueError, match="^real: "):
        render_functions(fivebar_functions, "x", "half")
    with pytest.raises(ValueError, match="^functions: "):
        render_functions([], "x", "float")


def test_build_harness_refuses_unknown_precision():
    with pytest.raises(LoopError, match="^precision: "):
        harness.build_harness(None, None, precision="quad")


#: Measured on fivebar-global over the case's 2 s (single against double, each relative to the
#: signal's peak): tracking error max 3.4e-3, rms 1.2e-3; u max 6.9e-3, rms 2.0e-3; xhat max 8.8e-3,
#: rms 2.5e-3. The float rounding of the measurement alone (1e-8 m at 0.2 m) moves u by 6e-4 in a
#: double run: the closed loop's gain from measurement to input (Qy = 1e3) sets the order of these
#: figures. The bounds are 10 times the measured ones.
BOUND_MAX = {"tracking_error": 0.034, "u": 0.069, "xhat": 0.088}
BOUND_RMS = {"tracking_error": 0.012, "u": 0.020, "xhat": 0.025}


def test_single_precision_robot_run_is_stable_and_close(tmp_path):
    result = compare_precisions("fivebar-global", workdir=tmp_path)
    assert result.stable, result.lines()
    for s in SIGNALS:
        assert result.max_diff[s] <= BOUND_MAX[s], result.lines()
        assert result.rms_diff[s] <= BOUND_RMS[s], result.lines()
        assert result.max_diff[s] > 0.0  # two different computations
    # the peak tracking error agrees to 1e-3 of itself (measured 2e-5)
    assert result.peak_error["single"] == pytest.approx(result.peak_error["double"], rel=1e-3)
    # the single run's inputs and estimates are floats: the chain ran in single precision
    log = np.loadtxt(tmp_path / "single" / "fivebar-global.csv", delimiter=",", skiprows=1)
    u = log[:, 1 + 2 * 2: 1 + 2 * 2 + 2]
    np.testing.assert_array_equal(u.astype(np.float32).astype(float), u)
    double = np.loadtxt(tmp_path / "double" / "fivebar-global.csv", delimiter=",", skiprows=1)
    ud = double[:, 1 + 2 * 2: 1 + 2 * 2 + 2]
    assert np.any(ud.astype(np.float32).astype(float) != ud)
