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
from modelgen.model import PoseError, build

ROBOTS = shipped_robots()

# Hypothesis settings for the whole suite, loaded once here: no deadline (no test is timed; speed
# is for the benchmarks), 60 examples per property unless a test asks for another number, and the
# same examples on every run (derandomize), so that a CI run cannot fail on a draw no other run
# made; HYPOTHESIS_PROFILE=explore draws new examples for a local search.
settings.register_profile("gpcgen", max_examples=60, deadline=None, derandomize=True)
settings.register_profile("explore", max_examples=500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "gpcgen"))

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
        out[name] = build(desc)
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
