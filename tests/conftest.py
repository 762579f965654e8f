"""Shared fixtures: built robot models, random reachable states, compiled generated C."""

from __future__ import annotations

import dataclasses
import os
import shutil

import numpy as np
import pytest
from hypothesis import settings

import modelgen
from modelgen.description import load_description, shipped_robots
from modelgen.model import PoseError
from modelgen.model import build as build_model

ROBOTS = shipped_robots()

# Hypothesis settings for the whole suite, loaded once here: no deadline (no test is timed; speed
# is for the benchmarks), 60 examples per property unless a test asks for another number, and the
# same examples on every run (derandomize), so that a CI run cannot fail on a draw no other run
# made; HYPOTHESIS_PROFILE=explore draws new examples for a local search.
settings.register_profile("gpcgen", max_examples=60, deadline=None, derandomize=True)
settings.register_profile("explore", max_examples=500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "gpcgen"))

def slow_beyond(values, keep, ids=None) -> list:
    """``values`` as parameters of which only those in ``keep`` run by default: the others are marked
    slow (``make test-slow``, in CI), so the default run takes one or two cases of a family whose
    every member exercises the same code.

    ``ids`` (a function of a value, or None for pytest's own) names the cases as before.
    """
    out = []
    for v in values:
        marks = () if v in keep else (pytest.mark.slow,)
        out.append(pytest.param(*(v if isinstance(v, tuple) else (v,)), marks=marks,
                                id=None if ids is None else ids(v)))
    return out


#: Set (to 1) by the CI entry point: a test that needs an external tool fails instead of skipping.
REQUIRE_TOOLS = "GPCGEN_REQUIRE_TOOLS"


def require_tool(name: str) -> str:
    """Path of the executable ``name``; skip the test when it is missing, fail under ``GPCGEN_REQUIRE_TOOLS=1``.

    So that CI never silently loses a check (valgrind, nm) because a tool is not installed.
    """
    path = shutil.which(name)
    if path is None:
        message = f"{name} is not installed"
        if os.environ.get(REQUIRE_TOOLS, "") not in ("", "0"):
            pytest.fail(f"{message}, and {REQUIRE_TOOLS} is set: this check must run", pytrace=False)
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def models():
    """Every shipped robot's model (paper's linearisation form), built once per session."""
    return {name: modelgen.load(name) for name in ROBOTS}


@pytest.fixture(scope="session")
def gravity_models():
    """The shipped robots turned vertical (gravity -9.81 m/s^2 along y), for gravity checks."""
    out = {}
    for name in ROBOTS:
        desc = dataclasses.replace(load_description(name), gravity=(0.0, -9.81))
        out[name] = build_model(desc)
    return out


def random_poses(model, rng, count, spread=0.03):
    """``count`` reachable poses around home: uniform offsets of ``spread`` m (and rad)."""
    poses = []
    while len(poses) < count:
        x = model.home + rng.uniform(-spread, spread, model.dof)
        try:
            model.check_pose(x)
        except PoseError:
            continue
        poses.append(x)
    return poses


def random_states(model, rng, count, speed=1.0):
    """Mechanical states ``X = [x; xd]`` at reachable poses with velocities of order ``speed``."""
    return [np.concatenate([x, speed * rng.standard_normal(model.dof)])
            for x in random_poses(model, rng, count)]


# ---------------------------------------------------------------------------------------------
# compiled C and robot set-ups shared by the test files
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def build(tmp_path_factory):
    """The session's one build folder for the compiled loop, the harnesses and the generated C.

    Every build function names its output by content (``controllers.loop.build.build_library``,
    ``controllers.engine.harness.build_harness``), so a library or harness that several test files
    need is compiled once per session when they all build into this folder. With several workers
    (``pytest -n 2``, pytest-xdist) each has a temporary folder of its own under one parent, and
    the folder is that parent's, so the workers share what one of them compiled (every build
    writes under a temporary name and renames into place, so two workers may build the same
    output at once).
    """
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent
    return base / "cloop-build"


_ROBOT_SETUPS: dict = {}


def shared_robot_setup(name: str, build) -> "object":
    """``robot_cases.robot_setup`` of the scenario ``name`` in ``build``, generated once per session.

    A shallow copy each call, so that a test replacing a field (``setup.settings = ...``) leaves
    the other tests' set-up as it was.
    """
    from controllers.bench import robot_cases

    key = (name, str(build))
    if key not in _ROBOT_SETUPS:
        _ROBOT_SETUPS[key] = robot_cases.robot_setup(robot_cases.ROBOT_CASES[name], build)
    return dataclasses.replace(_ROBOT_SETUPS[key])


#: The LTI scenarios the compiled-loop tests run (``tests/test_c_loop.py`` SCENARIOS).
LTI_SCENARIOS = ("siso-offset", "mimo-offset")


def random_lti_models(seed):
    """Random discrete LTI models ``(A, B, C)``, stable and not, for the one-step tests."""
    rng = np.random.default_rng(seed)
    out = []
    for nx, nu, ny in ((3, 1, 1), (5, 2, 2), (6, 3, 2)):
        A = rng.normal(size=(nx, nx))
        A *= rng.uniform(0.6, 1.2) / np.max(np.abs(np.linalg.eigvals(A)))
        out.append((A, rng.normal(size=(nx, nu)), rng.normal(size=(ny, nx))))
    return out


@pytest.fixture(scope="session")
def lti_library(build):
    """One compiled loop with the LTI scenario models and the random one-step models (seed 7):
    the library and the model specs by key (scenario name, ``rand0`` to ``rand2``). The compiled
    LTI tests of every file share it."""
    from controllers.experiments import lti_c
    from controllers.experiments.lti_scenario import load_scenario
    from controllers.experiments.scenario_file import scenario_path
    from controllers.loop import binding
    from controllers.loop import build as loopbuild
    from controllers.loop import model as loop_model

    specs = {}
    for name in LTI_SCENARIOS:
        specs[name] = lti_c.scenario_model(load_scenario(scenario_path(name)), build / "lti")
    for i, (A, B, C) in enumerate(random_lti_models(7)):
        specs[f"rand{i}"] = loop_model.lti_model(f"test_rand{i}", A, B, C, "discrete", build / "lti")
    return binding.CLibrary(loopbuild.build_library(list(specs.values()), build)), specs


@pytest.fixture(scope="session")
def lti_reference_runs():
    """The Python backend's runs of the LTI scenarios of ``tests/test_c_loop.py``, once per session."""
    from controllers.experiments.lti import run_scenario
    from controllers.experiments.lti_scenario import load_scenario
    from controllers.experiments.scenario_file import scenario_path

    return {name: run_scenario(load_scenario(scenario_path(name)), None, figures=False)
            for name in LTI_SCENARIOS}
