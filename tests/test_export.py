"""``gpcgen export``: the folder builds alone, strictly, and its example is ``simulate --backend c``.

* An LTI run (siso-offset, incremental, input disturbance) and robot GPCs (a short S-curve of
  fivebar, a scenario file written here: the global model on the plant with drives, and a
  constrained GPC on the mechanical plant) are exported through the command line;
  each folder is copied into an empty temporary directory, away from the project's files, and
  built there with CMake, with the plain Makefile and with the project's compiler driver, every
  file with the strict flags and warnings as errors (and with an embedded target's
  ``-fshort-enums -ffp-contract=off``). The example's CSV log is compared with the
  log ``gpcgen simulate --backend c`` writes of the same scenario and controller, header and
  every column (the reference: the project's harness, built from the project's tree, and for a
  robot the signals :mod:`controllers.experiments.robot_report` computes from the plant's state);
  a robot example's ``--harness-log`` with the harness's own log. The example's antagonistic
  torque (a Householder QR in its C) is checked against numpy's SVD on the input maps of the
  redundant robots.
* A single-precision export builds strictly (also under -Wdouble-promotion -Wfloat-conversion) and
  follows the double one closely. A second export is byte-identical; the exported controller carries only the model functions the
  loop calls (checked on the library's symbols with ``nm``); the static memory's run-time check
  refuses a too small buffer with its status; the stack bound is checked on a made-up call graph.
* Refusals: an unknown option, a MAPC scenario, an unknown or missing --controller, --out onto a
  file or onto a non-empty folder without --force: exit status 2 and one line naming the input.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import cli
from controllers.export.measure import worst_stack
from modelgen.cbuild import STRICT_FLAGS, compile_program

from conftest import require_tool

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
LTI_RUN = "incremental-corrector-predictor-input"
ROBOT_GPC = "gpc-global"

#: The exported loop and the harness are the same C sources compiled with the same flags by the
#: same compiler, and the example reads the same data (written as round-trip decimals), so the
#: logs agree bit for bit; 1e-12 relative leaves room only for a different instruction choice of
#: the compiler between two builds, far below any controller behaviour.
RTOL = 1e-12

#: The settings every GPC of the robot scenario below shares.
GPC_SETTINGS = """N = 10
Nu = 5
N0 = 0
Qy = [1000.0, 1000.0, 100.0]
lambda = 0.1
observer = "corrector-predictor"
kalman_sweeps = 1
"""

ROBOT_SCENARIO = """kind = "robot"

[scenario]
name = "fivebar-short"
title = "fivebar on a short S-curve (export test)"
Ts = 0.001
duration = 0.15
robot = "fivebar"
plant = "fivebar"

[trajectory]
kind = "s-curve"
center = [0.0, 0.30]
half_width = 0.01
amplitude = 0.005
t_start = 0.02
duration = 0.1

[noise]
pose_std = [1e-5, 1e-5, 1e-4]
joint_std = 1e-4
seed = 1

[pid]
w0 = 50.0
n_filter = 10.0

[kalman]
state_noise = [1e-6, 1e-3]
input_noise = [0.1, 0.1, 0.01]
measurement_noise = [1e-5, 1e-5, 1e-4]
tol = 1e-9
max_iter = 10000

[gpc.mechanical]
{GPC}
[gpc.global]
{GPC}
# torques bounded at 1 Nm, below the 3.5 Nm the unconstrained GPC asks for: active on most samples
[gpc.mechanical-constrained]
model = "mechanical"
{GPC}
[gpc.mechanical-constrained.constraints]
u_min = -1.0
u_max = 1.0
""".replace("{GPC}", GPC_SETTINGS)


def _invoke(args):
    return CliRunner().invoke(cli.main, [str(a) for a in args])


def _export(scenario, out, *extra):
    result = _invoke(["export", scenario, "--out", out, *extra])
    assert result.exit_code == 0, result.output
    return Path(out)


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as fh:
        head = fh.readline().strip().split(",")
    return head, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def _isolated_copy(folder: Path, tmp: Path) -> Path:
    """The folder copied alone into a fresh directory (nothing of the project around it)."""
    target = tmp / "alone" / folder.name
    shutil.copytree(folder, target)
    assert not (target.parent / "controllers").exists() and ROOT not in target.parents
    return target


def _make(folder: Path, cflags: str = "-O2") -> Path:
    require_tool("make")
    proc = subprocess.run(["make", f"CFLAGS={cflags}"], cwd=folder, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return folder / "closed_loop"


def _cmake(folder: Path, cflags: str = "") -> Path:
    cmake = require_tool("cmake")
    build = folder / "build"
    proc = subprocess.run([cmake, "-S", str(folder), "-B", str(build), f"-DCMAKE_C_FLAGS={cflags}"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = subprocess.run([cmake, "--build", str(build)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return build / "closed_loop"


def _run(exe: Path, log: Path, *args: str) -> tuple[list[str], np.ndarray]:
    with log.open("w") as fh:
        proc = subprocess.run([str(exe), *args], stdout=fh, stderr=subprocess.PIPE, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return _read_csv(log)


def _close(a: np.ndarray, b: np.ndarray, head: list[str] | None = None) -> None:
    """Every entry within RTOL relative (and absolute near zero); the message names the worst column."""
    assert a.shape == b.shape
    excess = np.abs(a - b) - RTOL * (1.0 + np.abs(b))
    worst = int(np.argmax(np.max(excess, axis=0)))
    name = head[worst] if head is not None else f"column {worst}"
    assert np.all(excess <= 0), f"{name}: {float(np.max(np.abs(a[:, worst] - b[:, worst])))}"


# ---------------------------------------------------------------------------------------------
# fixtures: one export and one simulation per scenario
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lti(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lti")
    folder = _export(SCENARIOS / "siso-offset.toml", tmp / "export", "--controller", LTI_RUN)
    sim = tmp / "sim"
    result = _invoke(["simulate", SCENARIOS / "siso-offset.toml", "--backend", "c", "--out", sim])
    assert result.exit_code == 0, result.output
    return folder, _read_csv(sim / f"{LTI_RUN}.csv")


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robot")
    scenario = tmp / "fivebar-short.toml"
    scenario.write_text(ROBOT_SCENARIO)
    folder = _export(scenario, tmp / "export", "--controller", ROBOT_GPC)
    sim = tmp / "sim"
    result = _invoke(["simulate", scenario, "--backend", "c", "--out", sim])
    assert result.exit_code == 0, result.output
    return scenario, folder, _read_csv(sim / f"{ROBOT_GPC}.csv"), sim


# ---------------------------------------------------------------------------------------------
# the LTI export
# ---------------------------------------------------------------------------------------------


def test_lti_export_builds_alone_with_make_and_its_log_is_simulate_c(lti, tmp_path):
    folder, (ref_head, ref) = lti
    alone = _isolated_copy(folder, tmp_path)
    head, log = _run(_make(alone), tmp_path / "make.csv")
    assert head == ref_head                      # t, w0, y0, u0, du0, xhat0..xhat2
    _close(log, ref)
    assert log.shape[0] == 401 and np.ptp(log[:, head.index("u0")]) > 0.1   # a run that does something


def test_lti_export_builds_alone_with_cmake_and_logs_the_same(lti, tmp_path):
    folder, (_, ref) = lti
    alone = _isolated_copy(folder, tmp_path)
    _, log = _run(_cmake(alone), tmp_path / "cmake.csv")
    _close(log, ref)


@pytest.mark.slow   # the default run builds the folder with make and CMake
def test_lti_export_builds_with_the_project_compiler_driver(lti, tmp_path):
    folder, (_, ref) = lti
    alone = _isolated_copy(folder, tmp_path)
    sources = sorted(p for p in alone.rglob("*.c"))
    exe = compile_program(sources, tmp_path / "closed_loop",
                          include=(alone, alone / "gpcgen", alone / "model", alone / "example"))
    _, log = _run(exe, tmp_path / "driver.csv")
    _close(log, ref)


#: The flags of an embedded target's build, as the loop's own precision tests use them: the ARM
#: EABI's short enums, and no fused multiply-add contraction (so a target with FMA rounds as the host).
EMBEDDED_FLAGS = "-fshort-enums -ffp-contract=off"


@pytest.mark.slow   # the default run: the constrained robot export is built with these flags
def test_export_builds_with_the_embedded_flags(lti, tmp_path):
    folder, (_, ref) = lti
    alone = _isolated_copy(folder, tmp_path)
    _, log = _run(_make(alone, f"-O2 {EMBEDDED_FLAGS}"), tmp_path / "make.csv")
    _close(log, ref)
    _, log = _run(_cmake(alone, EMBEDDED_FLAGS), tmp_path / "cmake.csv")
    _close(log, ref)


def test_the_folder_names_the_strict_flags_in_both_build_files(lti):
    folder, _ = lti
    for name in ("CMakeLists.txt", "Makefile"):
        text = (folder / name).read_text()
        assert " ".join(STRICT_FLAGS) in text, name


def test_a_second_export_is_byte_identical(lti, tmp_path):
    folder, _ = lti
    again = _export(SCENARIOS / "siso-offset.toml", tmp_path / "again", "--controller", LTI_RUN)
    files = sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again).as_posix() for p in again.rglob("*") if p.is_file())
    differing = [f for f in files if (folder / f).read_bytes() != (again / f).read_bytes()]
    assert not differing


def test_no_path_of_the_exporting_machine_in_the_folder(lti):
    folder, _ = lti
    for path in folder.rglob("*"):
        if path.is_file():
            text = path.read_text(encoding="utf-8")
            assert str(ROOT) not in text and str(folder) not in text, path.name


def _c_array(source: str, name: str) -> np.ndarray:
    body = re.search(rf"{name}\[(\d+)\] = \{{(.*?)\}};", source, re.S)
    values = np.array([float(v) for v in body[2].replace("\n", " ").split(",")])
    assert values.size == int(body[1])
    return values


def test_the_initial_factor_is_the_project_loops_bit_for_bit(lti):
    """S0 in the folder is what the project's loop computes at create for the same settings, so that
    the exported controller iterates nothing at setup and starts as the project's does."""
    from controllers.loop.binding import CLibrary, CLoop
    from controllers.loop.build import build_library
    from controllers.experiments.export_cases import lti_case
    from controllers.experiments.lti_scenario import load_scenario

    folder, _ = lti
    source = (folder / "controller_config.c").read_text()
    assert "settings.S0 = gpcgen_config_S0;" in source
    S0 = _c_array(source, "gpcgen_config_S0")
    case = lti_case(load_scenario(SCENARIOS / "siso-offset.toml"), LTI_RUN, Path(folder.parent / "gen"))
    loop = CLoop(CLibrary(build_library([case.model])), case.model, case.settings)
    expected = loop.initial_factor
    assert np.array_equal(S0, expected.ravel(order="F"))         # written to round trip: equal, not close
    assert np.all(np.triu(expected, 1) == 0) and np.all(np.diag(expected) > 0)


def test_a_too_small_static_memory_is_refused_with_its_status(lti, tmp_path):
    folder, _ = lti
    alone = _isolated_copy(folder, tmp_path)
    exe = _make(alone, "-O2 -DGPCGEN_CONFIG_MEMSIZE=64")
    proc = subprocess.run([str(exe)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "GPCGEN_CONFIG_MEMSIZE" in proc.stderr and "64 bytes given" in proc.stderr
    memsize = int(re.search(r"#define GPCGEN_CONFIG_MEMSIZE (\d+)", (folder / "controller_config.h").read_text())[1])
    assert f"{memsize} needed" in proc.stderr


# ---------------------------------------------------------------------------------------------
# the robot export
# ---------------------------------------------------------------------------------------------


#: The columns of simulate's CSV of fivebar's global GPC (controllers.experiments.robot_report.write_run_csv).
ROBOT_COLUMNS = ["t", "w_x", "w_y", "x_x", "x_y", "ymeas_x", "ymeas_y", "u1_V", "u2_V", "tau1", "tau2", "i1", "i2",
                 "v1", "v2", "antagonistic", "error"]


def test_robot_export_builds_alone_and_its_log_is_simulate_c(robot, tmp_path):
    """The header and every column of simulate's CSV: the loop's signals, and what the example
    computes from the plant's state as run_metrics does (torques, currents, voltages of the drive
    plant; the antagonistic torque, at rounding level on fivebar's square input map; the error)."""
    _, folder, (ref_head, ref), _ = robot
    alone = _isolated_copy(folder, tmp_path)
    head, log = _run(_make(alone), tmp_path / "make.csv")
    assert head == ref_head == ROBOT_COLUMNS
    _close(log, ref, head)
    assert log.shape[0] == 150 and np.ptp(log[:, head.index("u1_V")]) > 0.0 and np.ptp(log[:, head.index("i1")]) > 0


def test_constrained_mechanical_export_logs_simulates_columns_and_the_solvers_record(robot, tmp_path):
    """The mechanical plant (joint torques in: the static voltage needs the plant's null space) and
    a constrained GPC, whose CSV adds the controller's command, its model input and the solver's
    iterations, working set and cap flag (gpcgen_get_stats, gpcgen_input)."""
    scenario, _, _, sim = robot
    name = "gpc-mechanical-constrained"
    folder = _export(scenario, tmp_path / "export", "--controller", name)
    assert sorted(p.name for p in (folder / "example").glob("fivebar_*.c")) == [
        "fivebar_plant_input_map.c", "fivebar_plant_null_space.c", "fivebar_plant_step.c"]
    # built with an embedded target's flags: the robot log is strict-clean with them too
    head, log = _run(_make(_isolated_copy(folder, tmp_path), f"-O2 {EMBEDDED_FLAGS}"), tmp_path / "make.csv")
    ref_head, ref = _read_csv(sim / f"{name}.csv")
    assert head == ref_head
    assert head[7:9] == ["u1_Nm", "u2_Nm"] and head[-7:] == [
        "cmd1_Nm", "cmd2_Nm", "ur1_Nm", "ur2_Nm", "qp_iterations", "qp_active", "qp_capped"]
    _close(log, ref, head)
    # a run where the bounds act: the torques reach 1 Nm and the solver works on many samples
    assert np.max(np.abs(log[:, head.index("u1_Nm")])) == pytest.approx(1.0)
    assert np.sum(log[:, head.index("qp_active")] > 0) > 50 and np.max(log[:, head.index("qp_iterations")]) > 1


@pytest.mark.slow
def test_plain_mechanical_export_logs_simulates_columns(robot, tmp_path):
    """gpc-mechanical (simulate runs it in the harness, the plant replayed in Python): the same check."""
    scenario, _, _, sim = robot
    folder = _export(scenario, tmp_path / "export", "--controller", "gpc-mechanical")
    head, log = _run(_make(_isolated_copy(folder, tmp_path)), tmp_path / "make.csv")
    ref_head, ref = _read_csv(sim / "gpc-mechanical.csv")
    assert head == ref_head and "qp_iterations" not in head
    _close(log, ref, head)


@pytest.mark.slow   # --harness-log against the harness; the default run checks simulate's columns
def test_robot_export_logs_every_harness_column(robot, tmp_path):
    """xhat and du are not in simulate's robot CSV: the example's --harness-log is the harness's own
    log of the same run, which has them."""
    from controllers.engine import harness
    from controllers.experiments.robot import harness_inputs
    from controllers.experiments.robot_scenario import load_robot_scenario, prepare

    scenario, folder, _, _ = robot
    prep = prepare(load_robot_scenario(scenario))
    spec, _, plant, plant_sources, entries = harness_inputs(prep, ROBOT_GPC.removeprefix("gpc-"))
    res = harness.run_harness(harness.build_harness(spec, plant, plant_sources), entries, tmp_path / "h")
    assert res.returncode == 0, res.stderr
    alone = _isolated_copy(folder, tmp_path)
    head, log = _run(_cmake(alone), tmp_path / "cmake.csv", "--harness-log")
    assert head == res.columns
    _close(log, res.table, head)
    proc = subprocess.run([str(alone / "build" / "closed_loop"), "--bogus"], capture_output=True, text=True)
    assert proc.returncode == 1 and "usage" in proc.stderr and proc.stdout == ""


def test_robot_export_carries_only_the_functions_the_loop_calls(robot, tmp_path):
    _, folder, _, _ = robot
    nm = require_tool("nm")
    models = sorted(p.stem for p in (folder / "model").glob("*.c"))
    assert models == ["fivebar_back_emf", "fivebar_global_linearization"]    # the global model's two
    # the example's plant: its step, and the input map of the log (the drive plant needs no null space)
    assert sorted(p.name for p in (folder / "example").glob("fivebar_*.c")) == [
        "fivebar_plant_input_map.c", "fivebar_plant_step_drives.c"]
    alone = _isolated_copy(folder, tmp_path)
    _make(alone)
    out = subprocess.run([nm, "--defined-only", "-g", str(next(alone.glob("lib*.a")))], capture_output=True,
                         text=True, check=True).stdout
    symbols = {line.split()[-1] for line in out.splitlines() if len(line.split()) == 3}
    generated = {s for s in symbols if s.startswith("fivebar_")}
    assert generated and all(s.split("_SZ")[0].startswith(tuple(models)) for s in generated)
    assert not any("plant_step" in s or "exact_linearization" in s for s in symbols)


def test_robot_manifest_reports_the_size_of_every_model_function(robot):
    import json

    _, folder, _, _ = robot
    manifest = json.loads((folder / "manifest.json").read_text())
    readme = (folder / "README.md").read_text()
    sizes = manifest["sizes"]["model"]
    assert sorted(sizes) == ["model/fivebar_back_emf.c", "model/fivebar_global_linearization.c"]
    for rel, s in sizes.items():
        assert s["total"] == s["text"] + s["data"] + s["bss"] > 0
        assert f"| `{rel}` | {s['text']} | {s['data']} | {s['bss']} | {s['total']} |" in readme
    # the linearisation of the whole robot is far larger than the back-EMF voltage
    assert sizes["model/fivebar_global_linearization.c"]["text"] > 2 * sizes["model/fivebar_back_emf.c"]["text"]
    assert manifest["stack"]["gpcgen_step"] > 0 and f"{manifest['memsize']} bytes" in readme


# ---------------------------------------------------------------------------------------------
# the robot log's antagonistic torque against numpy's
# ---------------------------------------------------------------------------------------------

_QR_DRIVER = """#include <stdio.h>

#include "example_data.h"
#include "robot_log.h"

/* the rest of what robot_log.c refers to (never called here) */
const double example_gear[1] = {0.0}, example_kt[1] = {0.0}, example_ke_ratio[1] = {0.0};
const double example_resistance[1] = {0.0};
const int example_driven[1] = {0};
int example_input_map(const double *x, double *RtT) { (void)x; (void)RtT; return 1; }
const gpcgen_real *gpcgen_input(const gpcgen_controller *ctl) { (void)ctl; return NULL; }
void gpcgen_get_stats(const gpcgen_controller *ctl, gpcgen_stats *stats) { (void)ctl; (void)stats; }

@DATA@
int main(void)
{
    int c;
    for (c = 0; c < @CASES@; ++c) {
        printf("%.17g\\n", robot_antagonistic(&maps[c * EXAMPLE_DOF * EXAMPLE_DRIVES], &taus[c * EXAMPLE_DRIVES]));
    }
    return 0;
}
"""

#: The tolerance of the antagonistic torque over its first-order bound. Both computations are
#: backward stable (Householder QR here, numpy's SVD there): each finds the row space of an A + E
#: with |E| of order i m eps |A|, which turns the projection by |E| / s_r (Wedin), so the two
#: |tau_a| agree to about i m (s_1 / s_r + 1) eps |tau|, s_r the smallest nonzero singular value.
#: Safety factor 10 on that bound (the largest ratio measured here is reported on failure).
QR_SAFETY = 10.0


def _antagonistic_cases(name: str, rng) -> tuple[np.ndarray, np.ndarray]:
    """Input maps of a redundant robot at poses around home, and torques: random ones, ones nearly
    in the row space (|tau_a| 1e-6 of |tau|), and rank-deficient maps (a zero row, all zero)."""
    import modelgen
    from conftest import random_poses

    model = modelgen.load(name)
    maps, taus = [], []
    for x in random_poses(model, rng, 12):
        A = np.array(model.input_map(x), dtype=float)
        null = np.linalg.svd(A)[2][-1]
        for tau in (rng.standard_normal(A.shape[1]), A.T @ rng.standard_normal(A.shape[0]) + 1e-6 * null):
            maps.append(A)
            taus.append(tau)
        deficient = A.copy()
        deficient[rng.integers(A.shape[0])] = 0.0
        maps += [deficient, np.zeros_like(A)]
        taus += [rng.standard_normal(A.shape[1])] * 2
    return np.array(maps), np.array(taus)


@pytest.mark.parametrize("name", ["fivebar-redundant", "platform-4rrr"])
def test_the_logs_antagonistic_torque_is_numpys_on_redundant_robots(robot, name, tmp_path):
    """robot_log.c's Householder QR with its rank rule against run_metrics' SVD (numpy's rank rule)."""
    from controllers.experiments.robot_report import antagonistic_torque
    from controllers.export.cdata import c_array

    _, folder, _, _ = robot
    maps, taus = _antagonistic_cases(name, np.random.default_rng(3))
    i, m = maps.shape[1:]
    for rel in ("example/robot_log.c", "example/robot_log.h", "gpcgen/gpcgen.h"):
        shutil.copy(folder / rel, tmp_path / Path(rel).name)
    sizes = {"EXAMPLE_DOF": i, "EXAMPLE_DRIVES": m, "GPCGEN_CONFIG_NY": i, "GPCGEN_CONFIG_NU": m,
             "EXAMPLE_DRIVE_PLANT": 1, "EXAMPLE_RECORD": 0}      # the driver stubs the drive plant's functions
    for rel in ("example/example_data.h", "controller_config.h"):    # the folder's, at this robot's sizes
        text = (folder / rel).read_text()
        for macro, value in sizes.items():
            text = re.sub(rf"#define {macro} \d+", f"#define {macro} {value}", text)
        (tmp_path / Path(rel).name).write_text(text)
    data = (c_array("maps", np.transpose(maps, (0, 2, 1)).ravel()) + c_array("taus", taus.ravel()))
    driver = _QR_DRIVER.replace("@DATA@", data).replace("@CASES@", str(len(maps)))
    (tmp_path / "driver.c").write_text(driver)
    exe = compile_program([tmp_path / "driver.c", tmp_path / "robot_log.c"], tmp_path / "driver",
                          extra=EMBEDDED_FLAGS.split(), include=[tmp_path])
    ours = np.array(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split(), float)
    theirs = antagonistic_torque(maps, taus)
    eps = np.finfo(float).eps
    bound = np.empty(len(maps))
    for k, (A, tau) in enumerate(zip(maps, taus)):
        sv = np.linalg.svd(A, compute_uv=False)
        r = int(np.sum(sv > sv[0] * max(A.shape) * eps)) if sv[0] > 0 else 0
        bound[k] = i * m * ((sv[0] / sv[r - 1] if r else 0.0) + 1.0) * eps * np.linalg.norm(tau)
    ratio = np.abs(ours - theirs) / bound
    assert np.all(ratio <= QR_SAFETY), f"largest |difference| / bound {ratio.max():.3g}"
    # the rank-deficient maps: the same rank as numpy's rule, and all of tau antagonistic at rank 0
    assert np.allclose(ours[3::4], np.linalg.norm(taus[3::4], axis=1), rtol=4 * eps, atol=0.0)
    assert np.all(theirs[0::4] > 0.01 * np.linalg.norm(taus[0::4], axis=1))   # cases with a null space to find


#: Flags that reject any silent double arithmetic in a single build (a float promoted to double,
#: a double narrowed to float without a cast), on top of the strict set.
FLOAT_FLAGS = "-Wdouble-promotion -Wfloat-conversion"


@pytest.mark.slow   # the default run: single precision in test_c_precision; the embedded run builds it for the M4F
def test_single_precision_export_builds_strictly_and_runs_stably(robot, tmp_path):
    """The robot GPC in float: float model code, float data, the loop built with -DGPCGEN_SINGLE."""
    scenario, folder, _, _ = robot
    single = _export(scenario, tmp_path / "single", "--controller", ROBOT_GPC, "--precision", "single")
    config = (single / "controller_config.c").read_text()
    assert re.search(r"gpcgen_config_Qy\[\d+\] = \{\s*1000\.0f", config)
    for src in (single / "model").glob("*.c"):
        text = src.read_text()
        assert "#define casadi_real float" in text and not re.search(r"(?<![\w.])(sin|cos|sqrt)\(", text), src.name
    assert "-DGPCGEN_SINGLE" in (single / "Makefile").read_text()
    assert "GPCGEN_SINGLE" in (single / "CMakeLists.txt").read_text()
    alone = _isolated_copy(single, tmp_path)
    head, log = _run(_make(alone, f"-O2 {EMBEDDED_FLAGS} {FLOAT_FLAGS}"), tmp_path / "single.csv")
    _, log_cmake = _run(_cmake(alone, f"{EMBEDDED_FLAGS} {FLOAT_FLAGS}"), tmp_path / "single-cmake.csv")
    assert np.array_equal(log, log_cmake)
    _, ref = _run(_make(_isolated_copy(folder, tmp_path / "d")), tmp_path / "double.csv")
    assert np.all(np.isfinite(log)) and log.shape == ref.shape
    pose = [head.index("ymeas_x"), head.index("ymeas_y")]
    inputs = [head.index("u1_V"), head.index("u2_V")]
    # Stable and equivalent at the control level: the measured pose stays within a tenth of the
    # measurement noise (std 1e-5 m) of the double run over the whole move (float's resolution at
    # the 0.3 m pose is 1.8e-8 m; the loop amplifies its rounding, but by far less than this), and
    # the voltages within 0.1 % of their range.
    assert np.max(np.abs(log[:, pose] - ref[:, pose])) < 1e-6
    assert np.max(np.abs(log[:, inputs] - ref[:, inputs])) < 1e-3 * np.ptp(ref[:, inputs])


# ---------------------------------------------------------------------------------------------
# the stack bound
# ---------------------------------------------------------------------------------------------


def _ci(path: Path, nodes, edges) -> Path:
    lines = ['graph: { title: "x.c"']
    for title, name, size in nodes:
        extra = f"\\n{size} bytes (static)" if size is not None else ""
        lines.append(f'node: {{ title: "{title}" label: "{name}\\nx.c:1:1{extra}" }}')
    for src, dst in edges:
        lines.append(f'edge: {{ sourcename: "{src}" targetname: "{dst}" }}')
    path.write_text("\n".join(lines) + "\n}\n")
    return path


def test_worst_stack_follows_the_deepest_chain_and_the_pointer_calls(tmp_path):
    loop = _ci(tmp_path / "loop.ci", [("step", "step", 100), ("x.c:helper", "helper", 40), ("x.c:small", "small", 8)],
               [("step", "x.c:helper"), ("step", "x.c:small"), ("x.c:helper", "__indirect_call")])
    model = _ci(tmp_path / "model.ci", [("fa", "fa", 16), ("fb", "fb", 200), ("y.c:inner", "inner", 24)],
                [("fa", "y.c:inner")])
    # step -> helper -> (pointer) -> fb: 100 + 40 + 200, deeper than fa -> inner (16 + 24)
    assert worst_stack([loop, model], ["step"], ["fa", "fb"]) == {"step": 340}
    assert worst_stack([loop, model], ["step"], ["fa"]) == {"step": 180}


def test_worst_stack_refuses_recursion(tmp_path):
    from controllers.export.case import ExportError

    ci = _ci(tmp_path / "r.ci", [("a", "a", 10), ("b", "b", 10)], [("a", "b"), ("b", "a")])
    with pytest.raises(ExportError, match="recursive"):
        worst_stack([ci], ["a"], [])


# ---------------------------------------------------------------------------------------------
# refusals
# ---------------------------------------------------------------------------------------------


def _refused(args, *words):
    result = _invoke(args)
    assert result.exit_code == 2, result.output
    text = result.output.strip()
    assert "Traceback" not in text
    for w in words:
        assert w in text, text
    return text


def test_an_unknown_option_is_refused(tmp_path):
    text = _refused(["export", SCENARIOS / "siso-offset.toml", "--out", tmp_path / "x", "--bogus"], "--bogus")
    assert len(text.splitlines()) == 1 and not (tmp_path / "x").exists()


def test_a_scenario_without_a_gpc_is_refused(tmp_path):
    text = _refused(["export", SCENARIOS / "mapc-tracking.toml", "--out", tmp_path / "x"], "mapc", "no GPC")
    assert len(text.splitlines()) == 1 and not (tmp_path / "x").exists()


def test_an_unknown_controller_is_refused_with_the_names(tmp_path):
    text = _refused(["export", SCENARIOS / "siso-offset.toml", "--out", tmp_path / "x", "--controller", "nope"],
                    "'nope'", LTI_RUN, "absolute-predictor-output")
    assert len(text.splitlines()) == 1


def test_a_missing_controller_is_refused_with_the_names(tmp_path):
    text = _refused(["export", SCENARIOS / "siso-offset.toml", "--out", tmp_path / "x"], "--controller", LTI_RUN)
    assert len(text.splitlines()) == 1


def test_the_pid_and_a_clipped_gpc_are_refused(tmp_path):
    scenario = SCENARIOS / "robot-s-curve-limits.toml"
    _refused(["export", scenario, "--out", tmp_path / "x", "--controller", "pid"], "a PID, not a GPC")
    _refused(["export", scenario, "--out", tmp_path / "x", "--controller", "gpc-global-clipped"], "clipped")


def test_out_onto_a_file_is_refused(tmp_path):
    target = tmp_path / "file"
    target.write_text("keep")
    text = _refused(["export", SCENARIOS / "siso-offset.toml", "--out", target, "--controller", LTI_RUN], "--out")
    assert len(text.splitlines()) == 1 and target.read_text() == "keep"


def test_a_non_empty_folder_needs_force(tmp_path):
    target = tmp_path / "folder"
    target.mkdir()
    (target / "old.txt").write_text("keep")
    text = _refused(["export", SCENARIOS / "siso-offset.toml", "--out", target, "--controller", LTI_RUN],
                    "--force")
    assert len(text.splitlines()) == 1 and (target / "old.txt").read_text() == "keep"
    # --force replaces an empty folder or a previous export, never a file no export wrote
    text = _refused(["export", SCENARIOS / "siso-offset.toml", "--out", target, "--controller", LTI_RUN,
                     "--force"], "old.txt")
    assert len(text.splitlines()) == 1 and (target / "old.txt").read_text() == "keep"
    (target / "old.txt").unlink()
    _export(SCENARIOS / "siso-offset.toml", target, "--controller", LTI_RUN, "--force")
    assert (target / "controller_config.c").is_file()
    _export(SCENARIOS / "siso-offset.toml", target, "--controller", LTI_RUN, "--force")
    assert (target / "controller_config.c").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("horizon", [False, True])
def test_a_terminal_voltage_limit_reaches_the_export(tmp_path, horizon):
    """A limits table's terminal-voltage bound (gpcgen_settings.u_out_min, u_out_max; with the horizon's
    rows also the soft rows' Cz, Dz) is compiled into the folder, and its example logs simulate's run:
    the applied voltage never above the bound, and at it when the first step's bound acts alone (the
    horizon's rows make the controller slow down before it: 11.95 V)."""
    # gpc-global's settings, the terminal voltage limited to 12 V: below the 16.7 V and 19.1 V it applies
    block = ROBOT_SCENARIO[ROBOT_SCENARIO.index("[gpc.global]"):ROBOT_SCENARIO.index("# torques bounded")]
    limited = (ROBOT_SCENARIO + "\n" + block.replace("[gpc.global]", '[gpc.global-limited]\nmodel = "global"')
               + f"[gpc.global-limited.limits]\nvoltage = 12.0\nvoltage_horizon = {str(horizon).lower()}\n")
    scenario = tmp_path / "fivebar-limited.toml"
    scenario.write_text(limited)
    name = "gpc-global-limited"
    folder = _export(scenario, tmp_path / "export", "--controller", name)
    config = (folder / "controller_config.c").read_text()
    assert "settings.u_out_min = gpcgen_config_u_out_min;" in config and "settings.u_out_max" in config
    assert ("gpcgen_config_Dz[" in config) is horizon
    result = _invoke(["simulate", scenario, "--backend", "c", "--out", tmp_path / "sim"])
    assert result.exit_code == 0, result.output
    ref_head, ref = _read_csv(tmp_path / "sim" / f"{name}.csv")
    head, log = _run(_make(_isolated_copy(folder, tmp_path)), tmp_path / "make.csv")
    assert head == ref_head
    _close(log, ref, head)
    v = np.abs(log[:, [head.index("v1"), head.index("v2")]])
    assert np.max(v) <= 12.0 * (1 + 16 * np.finfo(float).eps)
    if not horizon:
        assert np.max(v) > 12.0 * (1 - 1e-9)
    else:       # the rows bind too (the unlimited GPC applies 16.7 V): measured 0.38 % below, within 1 %
        assert np.max(v) > 12.0 * (1 - 0.01)
