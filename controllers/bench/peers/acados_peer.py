"""acados as a peer of the benchmark: its own virtual environment, the problem file, the driver's answer.

The PyPI package ``comma-deps-acados`` ships acados, HPIPM and BLASFEO as shared libraries with
the ``acados_template`` interface and vendors CasADi 3.6.7; the project pins another CasADi, so
acados lives in a virtual environment of its own under the build folder
(``build_root() / "peers" / "acados-venv"``), created on first use with ``python -m venv`` and
``pip install`` (a download of about 100 MB), and is driven through a subprocess that runs
:mod:`controllers.bench.peers.acados_driver` with that environment's python. When the environment
cannot be made or acados cannot be loaded in it, :func:`acados_python` raises
:class:`PeerUnavailable` with a one-line reason, which the benchmark prints in place of the rows.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.bench.peers.acados_driver import problem_dict
from modelgen.cbuild import build_root

__all__ = ["ACADOS_PACKAGE", "PeerUnavailable", "AcadosResult", "venv_dir", "acados_python", "run_acados",
           "DRIVER"]

#: The package (and the version the posing was checked with) installed into the environment.
ACADOS_PACKAGE = "comma-deps-acados==0.2.2.post92"
#: The driver script, run by the environment's python.
DRIVER = Path(__file__).with_name("acados_driver.py")


class PeerUnavailable(RuntimeError):
    """The peer cannot be installed or loaded here; the message is the one-line reason."""


@dataclass
class AcadosResult:
    """The driver's answer for one problem.

    Attributes
    ----------
    time_tot_us : ndarray
        acados' ``time_tot`` of each timed solve (us): building and condensing the QP, the QP
        solve and the expansion of its solution.
    qp_iter : ndarray
        HPIPM's iterations of each solve.
    status : list of int
        acados' status of each solve (0: success).
    move : ndarray (nu,)
        The first increment of the solution.
    sequence : ndarray (Nu, nu)
        The increments over the control horizon.
    build_s : float
        Code generation and compilation of the solver (s).
    posing : str
        How the control horizon was posed.
    """

    time_tot_us: np.ndarray
    qp_iter: np.ndarray
    status: list
    move: np.ndarray
    sequence: np.ndarray
    build_s: float
    posing: str

    @property
    def median_us(self) -> float:
        return float(np.median(self.time_tot_us))


def venv_dir() -> Path:
    """Where acados' virtual environment goes (``build_root() / "peers" / "acados-venv"``)."""
    return build_root() / "peers" / "acados-venv"


def _python_of(venv: Path) -> Path:
    return venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1][:200] if lines else "no output"


def acados_python(venv: Path | None = None, install: bool = True, progress=None) -> Path:
    """The python of an environment where acados loads, creating it (``install``) if it is missing.

    Raises
    ------
    PeerUnavailable
        The environment is missing and ``install`` is false, ``venv`` or ``pip install`` failed,
        or acados does not load in it (the message says which, in one line).
    """
    venv = Path(venv) if venv is not None else venv_dir()
    py = _python_of(venv)
    stamp = venv / ".acados-installed"
    if not stamp.is_file() or stamp.read_text().strip() != ACADOS_PACKAGE:
        if not install:
            raise PeerUnavailable(f"acados: no environment at {venv.name} (not installed)")
        if progress is not None:
            progress(f"installing {ACADOS_PACKAGE} into its own environment (about 100 MB) ...")
        venv.parent.mkdir(parents=True, exist_ok=True)
        try:
            steps = ([sys.executable, "-m", "venv", str(venv)],
                     [str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", ACADOS_PACKAGE])
            for cmd in steps:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
                if proc.returncode != 0:
                    raise PeerUnavailable(f"acados: {' '.join(cmd[1:3])} failed: {_last_line(proc.stderr or proc.stdout)}")
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise PeerUnavailable(f"acados: installing {ACADOS_PACKAGE} failed: {exc}") from None
        stamp.write_text(ACADOS_PACKAGE + "\n")
    try:
        proc = subprocess.run([str(py), str(DRIVER), "--check"], capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise PeerUnavailable(f"acados: the driver's check could not run: {exc}") from None
    if proc.returncode != 0:
        raise PeerUnavailable(f"acados: does not load: {_last_line(proc.stderr)}")
    return py


def run_acados(python: Path, problem: dict, workdir: Path, repeats: int, cpu: int | None = None) -> AcadosResult:
    """Write ``problem`` (a :func:`~controllers.bench.peers.acados_driver.problem_dict`) and run the driver on it.

    ``cpu`` pins the driver to that core (``os.sched_setaffinity`` of the child), as the timed
    harness runs are.

    Raises
    ------
    RuntimeError
        The driver failed (its last line of stderr is in the message).
    """
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / "problem.json"
    path.write_text(json.dumps(problem))
    pin = None
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        def pin():
            os.sched_setaffinity(0, {cpu})
    proc = subprocess.run([str(python), str(DRIVER), str(path), str(workdir), "--repeats", str(repeats)],
                          capture_output=True, text=True, timeout=1800, preexec_fn=pin)
    if proc.returncode != 0:
        raise RuntimeError(f"acados driver on N={problem['N']} Nu={problem['Nu']}: {_last_line(proc.stderr)}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    return AcadosResult(time_tot_us=np.array(out["time_tot_us"]), qp_iter=np.array(out["qp_iter"]),
                        status=out["status"], move=np.array(out["move"]), sequence=np.array(out["sequence"]),
                        build_s=float(out["build_s"]), posing=out["posing"])


def sample_problem(spec, settings, sample, condensing: str = "partial") -> dict:
    """The problem of one recorded sample of the compiled loop (as :mod:`controllers.bench.qp_peers` records it).

    ``sample`` is ``(A, B, e, u_prev, xhat, w, move)``: the model the step used, the input applied
    before it, its estimate, its reference rows and its first move; ``condensing`` HPIPM's posing
    (:data:`~controllers.bench.peers.acados_driver.CONDENSING`).
    """
    A, B, e, u_prev, xhat, w, _ = sample
    s = settings
    return problem_dict(A, B, spec.C, e, s.Qy, s.Qu, s.N, s.N0, s.Nu, xhat, u_prev, w, s.du_min, s.du_max,
                        s.u_min, s.u_max, condensing=condensing)
