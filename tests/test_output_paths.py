"""Output paths through the command line: refused before any work, safe to replace, the user's modes.

* every command that writes, given an output it cannot write (``/proc`` refuses a new entry even to
  the superuser, who passes every permission check), exits 2 with one line before any work, and
  writes nothing;
* a write that fails after the checks (a full disk) is one line and exit 2, not a traceback;
* ``export --out`` onto the current folder, its parent, an empty path, a symbolic link or the
  project's own folders: one line, exit 2, and nothing left beside it; ``--force`` replaces an empty
  folder or a previous export only, and names a file it would otherwise delete;
* files and folders get the modes of the user's umask;
* a run stopped by SIGTERM says "aborted" and leaves no empty output folder behind.

Each refusal compares the work folder and the build folder before and after.
"""

from __future__ import annotations

import errno
import os
import signal
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

import cli
from controllers.export.folder import PROJECT_ROOT
from controllers.experiments.scenario_file import SCENARIO_DIR
from modelgen.cbuild import BUILD_DIR_VARIABLE
from test_refusals import snapshot
from conftest import slow_beyond

LTI_RUN = "incremental-corrector-predictor-input"
SISO = str(SCENARIO_DIR / "siso-offset.toml")
#: A place no one can create an entry in: mkdir and open fail with ENOENT even for root.
UNWRITABLE = "/proc/gpcgen-cannot-be-here"

pytestmark = pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")


@pytest.fixture
def place(tmp_path, monkeypatch):
    """A work folder (the current directory) inside a folder of its own, and a fresh build folder."""
    work, build = tmp_path / "parent" / "work", tmp_path / "build"
    work.mkdir(parents=True)
    build.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv(BUILD_DIR_VARIABLE, str(build))
    return work, build


def refused(place, args, *expected) -> str:
    """``args`` exit 2 with one line holding ``expected``; the parent of the work folder (the work
    folder included) and the build folder are unchanged."""
    work, build = place
    before = snapshot(work.parent, build)
    res = CliRunner().invoke(cli.main, [str(a) for a in args])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in res.output, res.output
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert snapshot(work.parent, build) == before
    return lines[0]


WRITERS = {
    "generate": ["generate", "fivebar", "--out", UNWRITABLE],
    "simulate": ["simulate", SISO, "--out", UNWRITABLE],
    "reproduce": ["reproduce", "siso-offset", "--out", UNWRITABLE],
    "demo": ["demo", "--validate-only", "--out", UNWRITABLE],
    "validate --json": ["validate", "fivebar", "--samples", "2", "--json", f"{UNWRITABLE}/v.json"],
    "bench model --json": ["bench", "model", "fivebar", "--json", f"{UNWRITABLE}/b.json"],
    "bench controller --json": ["bench", "controller", "--backend", "python", "--quick", "--no-robot",
                                "--json", f"{UNWRITABLE}/b.json"],
    "export": ["export", SISO, "--controller", LTI_RUN, "--out", UNWRITABLE],
}


@pytest.mark.parametrize("command", sorted(WRITERS))
def test_an_output_that_cannot_be_written_is_refused_before_any_work(place, command):
    line = refused(place, WRITERS[command], "cannot be written")
    assert "/proc" in line


def test_a_write_that_fails_after_the_checks_is_one_line(place, monkeypatch):
    import controllers.engine.output as output

    def full(path, folder):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(output, "publish", full)
    res = CliRunner().invoke(cli.main, ["simulate", SISO, "--backend", "python", "--out", "run"])
    assert res.exit_code == 2, res.output
    last = [ln for ln in res.output.splitlines() if ln.strip()][-1]
    assert last.startswith("error: ") and "No space left on device" in last and "Traceback" not in res.output
    assert "run/" in last     # the file it could not write, by its own name, not a temporary one


def test_an_os_error_escaping_a_command_is_one_line(monkeypatch):
    import controllers.experiments.registry as registry

    def gone(*args, **kwargs):
        raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), "out/somewhere")

    monkeypatch.setattr(registry, "run", gone)
    res = CliRunner().invoke(cli.main, ["reproduce", "siso-offset", "--out", "run"])
    assert res.exit_code == 2
    assert res.output.strip() == "error: out/somewhere: No such file or directory"


@pytest.mark.parametrize("out, expected", [
    (".", "the current folder or one of its parents"),
    ("..", "the current folder or one of its parents"),
    ("", "an empty path"),
    ("dangling", "a symbolic link to nothing"),
    ("link", "a symbolic link"),
    (str(PROJECT_ROOT), "a folder of the project itself"),
    (str(PROJECT_ROOT / "generated"), "a folder of the project itself"),
    (str(PROJECT_ROOT / "controllers" / "new"), "a folder of the project itself"),
])
def test_export_refuses_outputs_it_must_not_replace(place, out, expected):
    work, _ = place
    (work / "dangling").symlink_to(work / "nothing-here")
    (work.parent / "target").mkdir()
    (work / "link").symlink_to(work.parent / "target")
    for force in ([], ["--force"]):
        refused(place, ["export", SISO, "--controller", LTI_RUN, "--out", out, *force], "--out", expected)


def test_force_replaces_an_empty_folder_or_a_previous_export_only(place):
    work, _ = place
    (work / "empty").mkdir()
    res = CliRunner().invoke(cli.main, ["export", SISO, "--controller", LTI_RUN, "--out", "empty", "--force"])
    assert res.exit_code == 0, res.output
    first = (work / "empty" / "manifest.json").read_bytes()
    # a previous export: replaced whole
    res = CliRunner().invoke(cli.main, ["export", SISO, "--controller", LTI_RUN, "--out", "empty", "--force"])
    assert res.exit_code == 0, res.output
    assert (work / "empty" / "manifest.json").read_bytes() == first
    # a file the export did not write: refused, named, kept
    (work / "empty" / "example" / "notes.txt").write_text("mine")
    refused(place, ["export", SISO, "--controller", LTI_RUN, "--out", "empty", "--force"],
            "example/notes.txt", "no export wrote")
    assert (work / "empty" / "example" / "notes.txt").read_text() == "mine"
    # a folder that is not an export at all
    (work / "mine").mkdir()
    (work / "mine" / "thesis.tex").write_text("mine")
    refused(place, ["export", SISO, "--controller", LTI_RUN, "--out", "mine", "--force"], "thesis.tex")
    assert (work / "mine" / "thesis.tex").read_text() == "mine"


@pytest.mark.parametrize("mask", slow_beyond([0o022, 0o077, 0o002], keep=[0o077]))
def test_outputs_have_the_modes_of_the_umask(place, mask):
    work, _ = place
    old = os.umask(mask)
    try:
        res = CliRunner().invoke(cli.main, ["simulate", SISO, "--backend", "python", "--out", "run"])
        assert res.exit_code == 0, res.output
        res = CliRunner().invoke(cli.main, ["generate", "fivebar", "--out", "gen"])
        assert res.exit_code == 0, res.output
    finally:
        os.umask(old)
    paths = [*(work / "run").rglob("*"), work / "run", *(work / "gen").rglob("*")]
    assert len(paths) > 5
    for p in paths:
        want = (0o777 if p.is_dir() else 0o666) & ~mask
        assert stat.S_IMODE(p.stat().st_mode) == want, (p, oct(p.stat().st_mode), oct(want))


def test_an_interrupt_inside_a_c_extension_reads_aborted(capsys):
    """Ctrl-C or SIGTERM that lands in a C extension's call back into Python (CasADi's DM to numpy)
    reaches the command as a SystemError caused by the KeyboardInterrupt: it reads "aborted" as
    any interrupt; a SystemError of another cause is not hidden."""
    import click

    @click.group(cls=cli.OneLineGroup)
    def group():
        pass

    @group.command()
    def interrupted():
        raise SystemError("DM.__array__ returned a result with an exception set") from KeyboardInterrupt()

    @group.command()
    def broken():
        raise SystemError("a fault of its own")

    with pytest.raises(SystemExit) as stop:
        group.main(["interrupted"], prog_name="gpcgen")
    assert stop.value.code == 1 and capsys.readouterr().err.strip().endswith("aborted")
    with pytest.raises(SystemError, match="a fault of its own"):
        group.main(["broken"], prog_name="gpcgen")


def test_sigterm_stops_a_run_without_leaving_an_empty_output_folder(tmp_path):
    """A robot run on the numpy backend, stopped by SIGTERM at its first progress line."""
    build = tmp_path / "build"                      # a build folder of its own: nothing else writes there
    build.mkdir()
    env = {**os.environ, BUILD_DIR_VARIABLE: str(build)}
    out = tmp_path / "out" / "run"
    proc = subprocess.Popen([sys.executable, "-c", "import cli; cli.main()", "reproduce", "robot-s-curve",
                             "--backend", "python", "--out", str(out)], cwd=str(PROJECT_ROOT), env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:
            if "%" in line:                 # the first progress line: the run is under way
                break
        proc.send_signal(signal.SIGTERM)
        rest = proc.stderr.read()
        rc = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 1 and "aborted" in rest, (rc, rest)
    # no empty folder left: none at all when the signal came before the first result was written,
    # else only the folders holding what the run wrote (the PID's table, when it ran so fast that
    # its first progress line was also nearly its last)
    empty = [root for root, dirs, files in os.walk(tmp_path / "out") if not dirs and not files]
    assert not empty, empty
    # nothing half-made left in the output or the build folder: no temporary file or folder anywhere
    left = [os.path.join(r, n) for top in (tmp_path / "out", build) for r, dirs, files in os.walk(top)
            for n in (*dirs, *files) if n.startswith(".")]
    assert not left, left
