"""Tests of the robot description loader (modelgen.description) and of ``gpcgen inspect``.

Every refusal is checked through the CLI on a file made by mutating a valid TOML text; the shipped
robots are checked against geometry computed here, element by element (law-of-cosines inverse
kinematics, rotation matrices, finite-difference Jacobians), not against stored numbers.
"""

from __future__ import annotations

import hashlib
import json
import math
import pathlib
import pickle
import re

import numpy as np
import pytest
import scipy.linalg
from click.testing import CliRunner

import cli
from modelgen import description as dm
from modelgen.description import (RobotFileError, arm_reach, attachment_point, load_description,
                                  parse_description, robot_path, shipped_robots)
from modelgen.inspection import describe

SHIPPED = ["fivebar", "fivebar-redundant", "platform-4rrr"]

# Tolerances, one per kind of comparison.
GEOM_ATOL, GEOM_RTOL = 1e-14, 1e-14      # closed-form geometry against its numpy reconstruction:
#                                          a few eps of coordinates up to 1 m (measured up to 4e-16)
FD_STEP = 1e-6                           # central differences of the inverse kinematics
DATASHEET_RTOL = 5e-3                    # datasheet values are given to 3 significant digits

# What "far from singularities" means for the shipped home poses.
COND_MAX = 2.0              # condition number of the inverse-kinematics Jacobian d(theta_p)/dx
SIN_ELBOW_MIN = 0.5         # |sin(theta_d - theta_p)| of every arm: far from stretched / folded
REACH_MARGIN_MIN = 0.25     # distance to either end of (|l1-l2|, l1+l2), as a fraction of its width
DISTAL_ANGLE_MIN = math.radians(30.0)  # smallest angle between two distal-link lines at the platform
DISTAL_OFFSET_MIN = 0.5     # or, for a rigid platform, their distance over the platform radius


# ---------------------------------------------------------------------------------------------
# valid base texts that the refusal cases mutate
# ---------------------------------------------------------------------------------------------

# dof 2: two driven arms and a passive third one; link tables differ per arm so that every line
# that a case replaces occurs once.
P2 = """\
schema = 1
name = "test-fivebar"
summary = "a five-bar for the loader tests"
dof = 2
gravity = [0.0, -9.81]

[platform]
mass = 0.1

[[arm]]
base = [-0.1, 0.0]
elbow = -1
proximal = { length = 0.2, mass = 0.16, com = 0.1, inertia = 5.5e-4 }
distal = { length = 0.25, mass = 0.135, com = 0.125, inertia = 7.1e-4 }
drive = "re25"

[[arm]]
base = [0.1, 0.0]
elbow = 1
proximal = { length = 0.20, mass = 0.161, com = 0.10, inertia = 5.51e-4 }
distal = { length = 0.250, mass = 0.136, com = 0.1250, inertia = 7.11e-4 }
drive = "re30"

[[arm]]
base = [0.0, 0.6]
elbow = 1
proximal = { length = 0.3, mass = 0.2, com = 0.15, inertia = 1.5e-3 }
distal = { length = 0.3, mass = 0.2, com = 0.15, inertia = 1.5e-3 }

[drives.re25]
resistance = 2.32
inductance = 0.238e-3
torque_constant = 23.4e-3
speed_constant = 23.405e-3
rotor_inertia = 11.6e-7
gear_ratio = 23.04
efficiency = 0.75
max_voltage = 24.0
max_current = 1.16

[drives.re30]
resistance = 0.611
inductance = 0.119e-3
torque_constant = 25.9e-3
speed_constant = 25.879e-3
rotor_inertia = 34.3e-7
gear_ratio = 10.0

[workspace]
home = [0.0, 0.3]
"""

# dof 3: four arms at the corners of a square, three driven, the fourth passive.
P3 = """\
schema = 1
name = "test-4rrr"
summary = "a rigid-platform robot for the loader tests"
dof = 3

[platform]
mass = 0.5
inertia = 1.4e-3
com = [0.01, -0.02]

[[arm]]
base = [-0.3, -0.3]
attach = [-0.05, -0.05]
elbow = 1
proximal = { length = 0.25, mass = 0.27, com = 0.125, inertia = 1.44e-3 }
distal = { length = 0.3, mass = 0.243, com = 0.15, inertia = 1.84e-3 }
drive = "re25"

[[arm]]
base = [0.3, -0.3]
attach = [0.05, -0.05]
elbow = 1
proximal = { length = 0.250, mass = 0.271, com = 0.1250, inertia = 1.45e-3 }
distal = { length = 0.30, mass = 0.244, com = 0.150, inertia = 1.85e-3 }
drive = "re25"

[[arm]]
base = [0.3, 0.3]
attach = [0.05, 0.05]
elbow = 1
proximal = { length = 0.2500, mass = 0.272, com = 0.12500, inertia = 1.46e-3 }
distal = { length = 0.300, mass = 0.245, com = 0.1500, inertia = 1.86e-3 }
drive = "re25"

[[arm]]
base = [-0.3, 0.3]
attach = [-0.05, 0.05]
elbow = 1
proximal = { length = 0.25000, mass = 0.273, com = 0.125000, inertia = 1.47e-3 }
distal = { length = 0.3000, mass = 0.246, com = 0.15000, inertia = 1.87e-3 }

[drives.re25]
resistance = 2.32
inductance = 0.238e-3
torque_constant = 23.4e-3
speed_constant = 23.405e-3
rotor_inertia = 11.6e-7
gear_ratio = 23.04

[workspace]
home = [0.01, -0.02, 0.1]
"""

BASES = {"P2": P2, "P3": P3}


def mutate(text: str, *edits: tuple[str, str]) -> str:
    """Apply (old, new) replacements; each ``old`` must occur exactly once (so no case is vacuous)."""
    if len(edits) == 1 and callable(edits[0]):
        return edits[0](text)
    for old, new in edits:
        assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in the base text"
        text = text.replace(old, new)
    return text


def without_arms(text: str) -> str:
    """The text with every [[arm]] section cut out."""
    return text[:text.index("[[arm]]")] + text[text.index("[drives."):]


def line_of(text: str, fragment: str) -> int:
    """1-based line number of the line holding ``fragment``."""
    for number, line in enumerate(text.splitlines(), start=1):
        if fragment in line:
            return number
    raise AssertionError(fragment)


# (id, base, edits, key, reason pattern)
REFUSALS = [
    # not TOML at all
    ("toml-syntax", "P2", [("dof = 2", "dof = = 2")], "(syntax)", r"not valid TOML: .*line 4"),
    ("toml-duplicate-key", "P2", [("dof = 2", "dof = 2\ndof = 3")], "(syntax)", r"not valid TOML: .*line 5"),
    # schema
    ("schema-missing", "P2", [("schema = 1\n", "")], "schema", r"required key is missing \(this reader knows schema = 1\)"),
    ("schema-2", "P2", [("schema = 1", "schema = 2")], "schema", r"unsupported schema 2"),
    ("schema-string", "P2", [("schema = 1", 'schema = "1"')], "schema", r"expected an integer, got a string"),
    ("schema-float", "P2", [("schema = 1", "schema = 1.0")], "schema", r"expected an integer, got a float"),
    # missing and unknown keys at every level
    ("missing-summary", "P2", [('summary = "a five-bar for the loader tests"\n', "")], "summary", r"required key is missing$"),
    ("missing-platform", "P2", [("[platform]\nmass = 0.1\n", "")], "platform", r"required key is missing$"),
    ("missing-drives", "P3", [lambda t: t[:t.index("[drives.re25]")] + t[t.index("[workspace]"):]],
     "drives", r"required key is missing$"),
    ("missing-arm", "P2", [lambda t: without_arms(t)], "arm", r"required key is missing$"),
    ("unknown-table", "P3", [("[drives.re25]", "[motors.re25]")], "motors", r"unknown key"),
    ("unknown-array", "P2", [("[[arm]]\nbase = [0.0, 0.6]", "[[limb]]\nbase = [0.0, 0.6]")], "limb",
     r"unknown key"),
    ("unknown-top", "P2", [("dof = 2", 'dof = 2\ncolour = "red"')], "colour", r"unknown key; expected one of"),
    ("unknown-platform", "P2", [("mass = 0.1\n", "mass = 0.1\nvolume = 1.0\n")], "platform.volume", r"unknown key"),
    ("unknown-arm", "P2", [("elbow = -1", "elbow = -1\nlift = 0.1")], "arm[1].lift", r"unknown key"),
    ("unknown-link", "P2", [("proximal = { length = 0.2,", "proximal = { lenght = 0.2,")],
     "arm[1].proximal.lenght", r"unknown key \(did you mean 'length'\?\); expected one of: length, mass, com, inertia, com_offset$"),
    ("unknown-drive-key-hint", "P2", [("gear_ratio = 23.04", "gear_raito = 23.04")], "drives.re25.gear_raito",
     r"unknown key \(did you mean 'gear_ratio'\?\); expected one of: resistance, inductance, "),
    ("quoted-drive-key", "P2", [("[drives.re30]", '[drives."re 30"]'), ('drive = "re30"', 'drive = "re 30"'),
                                ("gear_ratio = 10.0", "gear_ratio = -10.0")],
     'drives."re 30".gear_ratio', r"expected a number > 0, got -10$"),
    ("missing-link-key", "P2", [("distal = { length = 0.25, mass = 0.135, com = 0.125, inertia = 7.1e-4 }",
                                 "distal = { length = 0.25, mass = 0.135, com = 0.125 }")],
     "arm[1].distal.inertia", r"required key is missing$"),
    ("unknown-drive-key", "P2", [("max_current = 1.16", "max_current = 1.16\ncolour = 1")],
     "drives.re25.colour", r"unknown key"),
    ("missing-drive-key", "P2", [("gear_ratio = 10.0\n", "")], "drives.re30.gear_ratio", r"required key is missing$"),
    ("unknown-workspace", "P2", [("home = [0.0, 0.3]", "home = [0.0, 0.3]\nradius = 0.2")],
     "workspace.radius", r"unknown key"),
    ("missing-arm-base", "P2", [("base = [0.1, 0.0]\n", "")], "arm[2].base", r"required key is missing$"),
    ("missing-attach-dof3", "P3", [("attach = [0.05, -0.05]\n", "")], "arm[2].attach", r"required key is missing$"),
    ("missing-platform-inertia-dof3", "P3", [("inertia = 1.4e-3\n", "")], "platform.inertia", r"required key is missing$"),
    ("missing-platform-com-dof3", "P3", [("com = [0.01, -0.02]\n", "")], "platform.com", r"required key is missing$"),
    # wrong types (bool is not a number)
    ("type-length-string", "P2", [("length = 0.2,", 'length = "0.2",')],
     "arm[1].proximal.length", r"expected a number, got a string"),
    ("type-mass-bool", "P2", [("mass = 0.1\n", "mass = true\n")], "platform.mass", r"expected a number, got a boolean"),
    ("type-base-element", "P2", [("base = [-0.1, 0.0]", 'base = [-0.1, "0"]')], "arm[1].base[1]",
     r"expected a number, got a string"),
    ("type-base-not-array", "P2", [("base = [-0.1, 0.0]", "base = -0.1")], "arm[1].base",
     r"expected an array of 2 numbers"),
    ("type-link-not-table", "P2", [("distal = { length = 0.25, mass = 0.135, com = 0.125, inertia = 7.1e-4 }",
                                    "distal = 0.25")], "arm[1].distal", r"expected a table, got a float"),
    ("type-name", "P2", [('name = "test-fivebar"', "name = 5")], "name", r"expected a string, got an integer"),
    ("type-summary", "P2", [('summary = "a five-bar for the loader tests"', "summary = [1]")], "summary",
     r"expected a string, got an array"),
    ("type-drive-name", "P2", [('drive = "re25"', "drive = 25")], "arm[1].drive", r"expected a string"),
    ("type-drive-table", "P2", [("[drives.re30]\nresistance = 0.611\ninductance = 0.119e-3\n"
                                 "torque_constant = 25.9e-3\nspeed_constant = 25.879e-3\n"
                                 "rotor_inertia = 34.3e-7\ngear_ratio = 10.0\n", ""),
                                ("[drives.re25]", "[drives]\nre30 = 3\n[drives.re25]")],
     "drives.re30", r"expected a table, got an integer"),
    ("type-drives-not-table", "P3", [("[drives.re25]\nresistance = 2.32\ninductance = 0.238e-3\n"
                                      "torque_constant = 23.4e-3\nspeed_constant = 23.405e-3\n"
                                      "rotor_inertia = 11.6e-7\ngear_ratio = 23.04\n", ""),
                                     ("dof = 3", 'dof = 3\ndrives = "re25"')],
     "drives", r"expected a table, got a string"),
    ("type-arm-table", "P2", [lambda t: without_arms(t).replace("[drives.re25]", "[arm]\nelbow = 1\n\n[drives.re25]")],
     "arm", r"expected an array of tables \(\[\[arm\]\] sections\), got a table"),
    ("type-arm-integer", "P2", [lambda t: mutate(without_arms(t), ("dof = 2\n", "dof = 2\narm = 3\n"))],
     "arm", r"expected an array of tables .*got an integer"),
    ("type-arm-numbers", "P2", [lambda t: mutate(without_arms(t), ("dof = 2\n", "dof = 2\narm = [1, 2]\n"))],
     "arm[1]", r"expected a table \(one \[\[arm\]\] section\), got an integer"),
    ("type-workspace", "P2", [("[workspace]\nhome = [0.0, 0.3]\n", ""), ("dof = 2", "dof = 2\nworkspace = 1")],
     "workspace", r"expected a table, got an integer"),
    # non-positive lengths and masses, negative inertias
    ("length-zero", "P2", [("length = 0.2,", "length = 0.0,")], "arm[1].proximal.length", r"expected a number > 0, got 0$"),
    ("length-negative", "P3", [("distal = { length = 0.30,", "distal = { length = -0.3,")],
     "arm[2].distal.length", r"expected a number > 0, got -0.3$"),
    ("mass-zero", "P2", [("mass = 0.135,", "mass = 0,")], "arm[1].distal.mass", r"expected a number > 0, got 0$"),
    ("platform-mass-negative", "P3", [("mass = 0.5\n", "mass = -0.5\n")], "platform.mass", r"expected a number > 0, got"),
    ("inertia-negative", "P2", [("inertia = 5.5e-4", "inertia = -5.5e-4")], "arm[1].proximal.inertia",
     r"expected a number >= 0, got -0.00055$"),
    ("platform-inertia-negative", "P3", [("inertia = 1.4e-3\n", "inertia = -1e-3\n")], "platform.inertia",
     r"expected a number >= 0, got"),
    # non-finite numbers
    ("nan-length", "P2", [("length = 0.2,", "length = nan,")], "arm[1].proximal.length",
     r"expected a finite number, got nan"),
    ("inf-base", "P2", [("base = [-0.1, 0.0]", "base = [-inf, 0.0]")], "arm[1].base[0]",
     r"expected a finite number, got -inf"),
    ("nan-com", "P2", [("com = 0.1,", "com = nan,")], "arm[1].proximal.com", r"expected a finite number"),
    ("inf-gravity", "P2", [("gravity = [0.0, -9.81]", "gravity = [0.0, inf]")], "gravity[1]",
     r"expected a finite number, got inf"),
    ("inf-drive", "P2", [("resistance = 2.32", "resistance = inf")], "drives.re25.resistance",
     r"expected a finite number"),
    ("nan-home", "P3", [("home = [0.01, -0.02, 0.1]", "home = [0.01, -0.02, nan]")], "workspace.home[2]",
     r"expected a finite number"),
    # dof
    ("dof-4", "P2", [("dof = 2", "dof = 4")], "dof", r"expected 2 \(point platform\) or 3 \(rigid platform\), got 4"),
    ("dof-1", "P2", [("dof = 2", "dof = 1")], "dof", r"got 1"),
    ("dof-float", "P2", [("dof = 2", "dof = 2.0")], "dof", r"expected an integer, got a float"),
    ("dof-bool", "P2", [("dof = 2", "dof = true")], "dof", r"expected an integer, got a boolean"),
    ("dof-missing", "P2", [("dof = 2\n", "")], "dof", r"required key is missing$"),
    # name
    ("name-upper", "P2", [('name = "test-fivebar"', 'name = "Test-fivebar"')], "name", r"lower-case letters .* got 'Test-fivebar'"),
    ("name-space", "P2", [('name = "test-fivebar"', 'name = "test fivebar"')], "name", r"got 'test fivebar'"),
    ("name-underscore", "P2", [('name = "test-fivebar"', 'name = "test_fivebar"')], "name", r"joined by single '-'.* got 'test_fivebar'"),
    ("name-empty", "P2", [('name = "test-fivebar"', 'name = ""')], "name", r"expected a non-empty name"),
    # names that passed the old check and broke code generation or the file system
    ("name-digit", "P2", [('name = "test-fivebar"', 'name = "2link"')], "name", r"starting with a letter .* got '2link'"),
    ("name-dashes", "P2", [('name = "test-fivebar"', 'name = "a--b"')], "name", r"single '-'.* got 'a--b'"),
    ("name-trailing", "P2", [('name = "test-fivebar"', 'name = "ab-"')], "name", r"got 'ab-'"),
    ("name-long", "P2", [('name = "test-fivebar"', 'name = "' + "a" * 49 + '"')], "name", r"at most 48 characters, got 49"),
    ("name-casadi", "P2", [('name = "test-fivebar"', 'name = "casadi-arm"')], "name", r"not starting with 'casadi'"),
    # dof-3-only options given for dof 2
    ("attach-dof2", "P2", [("base = [0.1, 0.0]", "base = [0.1, 0.0]\nattach = [0.0, 0.0]")],
     "arm[2].attach", r"only for dof = 3"),
    ("platform-inertia-dof2", "P2", [("mass = 0.1\n", "mass = 0.1\ninertia = 0.0\n")], "platform.inertia",
     r"only for dof = 3"),
    ("platform-com-dof2", "P2", [("mass = 0.1\n", "mass = 0.1\ncom = [0.0, 0.0]\n")], "platform.com",
     r"only for dof = 3"),
    # elbow
    ("elbow-zero", "P2", [("elbow = -1", "elbow = 0")], "arm[1].elbow", r"expected \+1 or -1 .*got 0"),
    ("elbow-two", "P3", [("attach = [0.05, 0.05]\nelbow = 1", "attach = [0.05, 0.05]\nelbow = 2")],
     "arm[3].elbow", r"expected \+1 or -1"),
    ("elbow-float", "P2", [("elbow = -1", "elbow = -1.0")], "arm[1].elbow", r"expected an integer, got a float"),
    ("elbow-string", "P2", [("elbow = -1", 'elbow = "+1"')], "arm[1].elbow", r"expected an integer, got a string"),
    # drives: unknown key, too few, non-positive values
    ("drive-unknown", "P2", [('drive = "re25"', 'drive = "re26"')], "arm[1].drive",
     r"unknown drive 're26'; the \[drives\] table defines: re25, re30"),
    ("drives-too-few-dof2", "P2", [('drive = "re30"\n', "")], "arm", r"1 driven arm\(s\) for dof = 2"),
    ("drives-too-few-dof3", "P3", [('attach = [0.05, 0.05]\nelbow = 1\nproximal = { length = 0.2500, mass = 0.272, '
                                    'com = 0.12500, inertia = 1.46e-3 }\ndistal = { length = 0.300, mass = 0.245, '
                                    'com = 0.1500, inertia = 1.86e-3 }\ndrive = "re25"\n',
                                    'attach = [0.05, 0.05]\nelbow = 1\nproximal = { length = 0.2500, mass = 0.272, '
                                    'com = 0.12500, inertia = 1.46e-3 }\ndistal = { length = 0.300, mass = 0.245, '
                                    'com = 0.1500, inertia = 1.86e-3 }\n')],
     "arm", r"2 driven arm\(s\) for dof = 3"),
    ("resistance-zero", "P2", [("resistance = 2.32", "resistance = 0.0")], "drives.re25.resistance", r"expected a number > 0, got"),
    ("inductance-negative", "P2", [("inductance = 0.119e-3", "inductance = -0.119e-3")],
     "drives.re30.inductance", r"expected a number > 0, got"),
    ("torque-constant-zero", "P2", [("torque_constant = 23.4e-3", "torque_constant = 0")],
     "drives.re25.torque_constant", r"expected a number > 0, got"),
    ("speed-constant-negative", "P2", [("speed_constant = 23.405e-3", "speed_constant = -23.405e-3")],
     "drives.re25.speed_constant", r"expected a number > 0, got"),
    ("gear-ratio-zero", "P2", [("gear_ratio = 23.04", "gear_ratio = 0.0")], "drives.re25.gear_ratio", r"expected a number > 0, got"),
    ("rotor-inertia-negative", "P2", [("rotor_inertia = 11.6e-7", "rotor_inertia = -1e-7")],
     "drives.re25.rotor_inertia", r"expected a number >= 0, got"),
    ("efficiency-zero", "P2", [("efficiency = 0.75", "efficiency = 0.0")], "drives.re25.efficiency",
     r"expected a number in \(0, 1\], got 0$"),
    ("efficiency-above-one", "P2", [("efficiency = 0.75", "efficiency = 1.5")], "drives.re25.efficiency",
     r"expected a number in \(0, 1\], got 1.5$"),
    ("max-voltage-zero", "P2", [("max_voltage = 24.0", "max_voltage = 0.0")], "drives.re25.max_voltage",
     r"expected a number > 0, got"),
    ("max-current-negative", "P2", [("max_current = 1.16", "max_current = -1.16")], "drives.re25.max_current",
     r"expected a number > 0, got"),
    # vectors of the wrong length
    ("gravity-3", "P2", [("gravity = [0.0, -9.81]", "gravity = [0.0, -9.81, 0.0]")], "gravity",
     r"expected 2 entries \(gx, gy in m/s\^2\), got 3$"),
    ("gravity-1", "P2", [("gravity = [0.0, -9.81]", "gravity = [-9.81]")], "gravity", r"expected 2 entries .*, got 1$"),
    ("gravity-scalar", "P2", [("gravity = [0.0, -9.81]", "gravity = -9.81")], "gravity",
     r"expected an array of 2 numbers .*got a float"),
    ("base-3", "P2", [("base = [0.1, 0.0]", "base = [0.1, 0.0, 0.0]")], "arm[2].base", r"expected 2 entries \(x, y in the world frame, m\), got 3$"),
    ("attach-1", "P3", [("attach = [-0.05, 0.05]", "attach = [-0.05]")], "arm[4].attach", r"expected 2 entries .*, got 1$"),
    ("platform-com-3", "P3", [("com = [0.01, -0.02]", "com = [0.01, -0.02, 0.0]")], "platform.com",
     r"expected 2 entries \(x, y in the platform frame, m\), got 3$"),
    ("home-3-for-dof2", "P2", [("home = [0.0, 0.3]", "home = [0.0, 0.3, 0.0]")], "workspace.home",
     r"expected 2 entries \(x, y\), got 3$"),
    ("home-2-for-dof3", "P3", [("home = [0.01, -0.02, 0.1]", "home = [0.01, -0.02]")], "workspace.home",
     r"expected 3 entries \(x, y, phi\), got 2$"),
    ("home-string", "P2", [("home = [0.0, 0.3]", 'home = "centre"')], "workspace.home", r"got a string"),
    # unreachable home poses; each names the arm
    ("home-too-far", "P2", [("home = [0.0, 0.3]", "home = [0.0, 0.5]")], "workspace.home",
     r"out of reach of arm\[1\] \(too far\).*\(0\.05, 0\.45\) m"),
    ("home-stretched", "P2", [("home = [0.0, 0.3]", "home = [0.35, 0.0]")], "workspace.home",
     r"out of reach of arm\[1\] \(too far: the arm is stretched\): base-to-attachment distance 0\.45 m"),
    ("home-folded", "P2", [("home = [0.0, 0.3]", "home = [-0.05, 0.0]")], "workspace.home",
     r"out of reach of arm\[1\] \(too near: the arm is folded\)"),
    ("home-too-near", "P2", [("home = [0.0, 0.3]", "home = [-0.09, 0.0]")], "workspace.home",
     r"out of reach of arm\[1\] \(too near\)"),
    ("home-passive-arm", "P2", [("home = [0.0, 0.3]", "home = [0.0, -0.05]")], "workspace.home",
     r"out of reach of arm\[3\]"),
    ("home-rotated-away", "P3", [("home = [0.01, -0.02, 0.1]", "home = [0.1, 0.1, 3.14159]")], "workspace.home",
     r"out of reach of arm\[1\]"),
    ("home-default-unreachable", "P2", [("[workspace]\nhome = [0.0, 0.3]\n", ""),
                                        ("base = [-0.1, 0.0]", "base = [-0.7, 0.0]")], "workspace.home",
     r"not given, and the default \(mean of the base positions, phi = 0\) is unreachable: "
     r"pose \[-0\.2, 0\.2\] is out of reach of arm\[1\]"),
]


@pytest.fixture
def runner():
    return CliRunner()


def invoke(runner, *args):
    return runner.invoke(cli.main, list(args), catch_exceptions=True)


def assert_refused(result, file, key, pattern):
    """Exit 2, one line 'error: <file>: <key>: <reason>' on stderr, nothing on stdout, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert "Traceback" not in result.output
    assert result.stdout == ""
    message = result.stderr.rstrip("\n")
    assert "\n" not in message, message
    prefix = f"error: {file}: {key}: "
    assert message.startswith(prefix), (message, prefix)
    assert re.search(pattern, message[len(prefix):]), (message, pattern)


@pytest.mark.parametrize("case", REFUSALS, ids=[c[0] for c in REFUSALS])
def test_refusal_through_cli(case, tmp_path, runner):
    _, base, edits, key, pattern = case
    path = tmp_path / "robot.toml"
    path.write_text(mutate(BASES[base], *edits), encoding="utf-8")
    assert_refused(invoke(runner, "inspect", str(path)), str(path), key, pattern)


@pytest.mark.parametrize("case", REFUSALS, ids=[c[0] for c in REFUSALS])
def test_refusal_error_attributes(case):
    _, base, edits, key, pattern = case
    with pytest.raises(RobotFileError) as info:
        parse_description(mutate(BASES[base], *edits), file="mutated.toml")
    err = info.value
    assert isinstance(err, ValueError)
    assert (err.file, err.key) == ("mutated.toml", key)
    assert re.search(pattern, err.reason)
    assert str(err) == f"mutated.toml: {key}: {err.reason}"


def test_toml_error_carries_line_of_the_fault():
    fragment = "proximal = { length = 0.20, mass = 0.161"
    text = mutate(P2, (fragment, fragment.replace("length = 0.20", "length = 0.20 0.3")))
    with pytest.raises(RobotFileError) as info:
        parse_description(text)
    assert f"line {line_of(text, 'mass = 0.161')}" in info.value.reason


def test_not_utf8_through_cli(tmp_path, runner):
    path = tmp_path / "latin1.toml"
    path.write_bytes(mutate(P2, ("a five-bar", "a f\u00fcnf-bar")).encode("latin-1"))
    assert_refused(invoke(runner, "inspect", str(path)), str(path), "(encoding)", r"not UTF-8 text \(byte \d+ is 0x[0-9a-f]{2}\)")


@pytest.mark.parametrize("arg", ["no-such-robot", "fivebar.toml", "missing/dir/robot.toml"])
def test_unknown_name_or_path_through_cli(arg, tmp_path, runner, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke(runner, "inspect", arg)
    assert_refused(result, arg, "(file)", r"no such file, and not the name of a shipped robot "
                                          r"\(shipped robots: fivebar, fivebar-redundant, platform-4rrr\)")


def test_directory_is_refused(tmp_path, runner):
    assert_refused(invoke(runner, "inspect", str(tmp_path)), str(tmp_path), "(file)", r"is a directory")


# ---------------------------------------------------------------------------------------------
# what the valid texts give
# ---------------------------------------------------------------------------------------------


def test_base_texts_load():
    d2 = parse_description(P2)
    assert (d2.name, d2.dof, d2.n_arms, d2.n_drives, d2.driven) == ("test-fivebar", 2, 3, 2, (0, 1))
    assert d2.gravity == (0.0, -9.81)
    assert d2.arms[2].drive is None
    assert d2.arms[0].drive is d2.drives["re25"] and d2.arms[1].drive is d2.drives["re30"]
    assert d2.platform == dm.Platform(mass=0.1, inertia=0.0, com=(0.0, 0.0))
    assert all(arm.attach == (0.0, 0.0) for arm in d2.arms)
    assert d2.arms[0].proximal == dm.Link(length=0.2, mass=0.16, com=0.1, inertia=5.5e-4)
    assert d2.home == (0.0, 0.3)
    assert d2.path is None
    assert d2.source == P2
    assert d2.sha256 == hashlib.sha256(P2.encode("utf-8")).hexdigest()
    # optional drive values take their defaults
    assert d2.drives["re30"] == dm.Drive(name="re30", resistance=0.611, inductance=0.119e-3,
                                         torque_constant=25.9e-3, speed_constant=25.879e-3,
                                         rotor_inertia=34.3e-7, gear_ratio=10.0, efficiency=1.0,
                                         max_voltage=None, max_current=None)
    d3 = parse_description(P3)
    assert (d3.dof, d3.n_arms, d3.n_drives, d3.driven) == (3, 4, 3, (0, 1, 2))
    assert d3.gravity == (0.0, 0.0)  # default
    assert d3.platform == dm.Platform(mass=0.5, inertia=1.4e-3, com=(0.01, -0.02))
    assert d3.arms[3].attach == (-0.05, 0.05)
    assert d3.home == (0.01, -0.02, 0.1)


def test_coordinate_names():
    d2, d3 = parse_description(P2), parse_description(P3)
    assert d2.coordinates_x == ("x", "y")
    assert d2.coordinates_s == ("th1p", "th1d", "th2p", "th2d", "th3p", "th3d", "x", "y")
    assert d3.coordinates_x == ("x", "y", "phi")
    assert d3.coordinates_s == ("th1p", "th1d", "th2p", "th2d", "th3p", "th3d", "th4p", "th4d",
                                "x", "y", "phi")


def test_integers_are_fine_for_floats():
    text = mutate(P2, ("gear_ratio = 10.0", "gear_ratio = 10"), ("mass = 0.1\n", "mass = 1\n"),
                  ("base = [0.1, 0.0]", "base = [0.1, 0]"), ("efficiency = 0.75", "efficiency = 1"))
    desc = parse_description(text)
    for value in (desc.drives["re30"].gear_ratio, desc.platform.mass, desc.arms[1].base[1],
                  desc.drives["re25"].efficiency):
        assert type(value) is float
    assert (desc.drives["re30"].gear_ratio, desc.platform.mass, desc.drives["re25"].efficiency) == (10.0, 1.0, 1.0)


def test_huge_integer_is_a_float():
    text = mutate(P2, ("gear_ratio = 10.0", "gear_ratio = 9223372036854775807"))
    assert parse_description(text).drives["re30"].gear_ratio == float(9223372036854775807)


def test_boundary_values_are_accepted():
    """Zero inertias, efficiency 1, zero rotor inertia and a com outside the link are valid."""
    text = mutate(P2, ("inertia = 5.5e-4", "inertia = 0.0"), ("rotor_inertia = 11.6e-7", "rotor_inertia = 0"),
                  ("efficiency = 0.75", "efficiency = 1.0"), ("com = 0.1,", "com = -0.05,"),
                  ("com = 0.1250,", "com = 0.4,"))
    desc = parse_description(text)
    assert desc.arms[0].proximal.inertia == 0.0 and desc.arms[0].proximal.com == -0.05
    assert desc.arms[1].distal.com == 0.4 > desc.arms[1].distal.length
    assert desc.drives["re25"].rotor_inertia == 0.0 and desc.drives["re25"].efficiency == 1.0


def test_unused_drive_is_allowed():
    text = mutate(P2, ("[workspace]", "[drives.spare]\nresistance = 1\ninductance = 1e-3\n"
                                      "torque_constant = 0.01\nspeed_constant = 0.01\n"
                                      "rotor_inertia = 0\ngear_ratio = 1\n\n[workspace]"))
    desc = parse_description(text)
    assert set(desc.drives) == {"re25", "re30", "spare"} and desc.n_drives == 2


def test_home_near_the_reach_limits_is_accepted():
    """Just inside the interval (by much more than REACH_RTOL) is reachable."""
    eps = 1e-6
    # arm 1 sits at (-0.1, 0) with reach (0.05, 0.45); along 30 degrees from it the other two arms
    # reach the platform at both ends
    for reach in (0.45 - eps, 0.05 + eps):
        x, y = -0.1 + reach * math.cos(math.pi / 6), reach * math.sin(math.pi / 6)
        desc = parse_description(mutate(P2, ("home = [0.0, 0.3]", f"home = [{x!r}, {y!r}]")))
        assert math.isclose(arm_reach(desc, 0, desc.home), reach, rel_tol=1e-9)


def test_phi_matters_for_reach():
    """The pose refused in 'home-rotated-away' is accepted without the rotation."""
    desc = parse_description(mutate(P3, ("home = [0.01, -0.02, 0.1]", "home = [0.1, 0.1, 0.0]")))
    assert desc.home == (0.1, 0.1, 0.0)


@pytest.mark.parametrize("base", ["P2", "P3"])
def test_default_home_is_mean_of_bases(base):
    text = BASES[base]
    start = text.index("[workspace]")
    desc = parse_description(text[:start])
    bases = np.array([arm.base for arm in desc.arms])
    expected = list(bases.mean(axis=0)) + [0.0] * (desc.dof - 2)
    np.testing.assert_allclose(desc.home, expected, rtol=GEOM_RTOL, atol=GEOM_ATOL)
    # and an empty [workspace] table means the same
    assert parse_description(text[:start] + "[workspace]\n").home == desc.home


def test_robot_file_error_is_one_line_and_pickles():
    err = RobotFileError("a.toml", "arm[1].base", "expected\n  an array")
    assert str(err) == "a.toml: arm[1].base: expected an array"
    back = pickle.loads(pickle.dumps(err))
    assert (type(back), back.file, back.key, back.reason, str(back)) == \
        (RobotFileError, err.file, err.key, err.reason, str(err))


def test_descriptions_are_frozen_and_hashable():
    desc = parse_description(P2)
    with pytest.raises(AttributeError):
        desc.dof = 3
    with pytest.raises(AttributeError):
        desc.arms[0].proximal.length = 1.0
    assert hash(desc) == hash(parse_description(P2))
    assert desc == parse_description(P2)


# ---------------------------------------------------------------------------------------------
# locating files
# ---------------------------------------------------------------------------------------------


def test_shipped_robots_and_paths():
    assert shipped_robots() == SHIPPED
    files = sorted(p.stem for p in (pathlib.Path(dm.__file__).parent / "robots").glob("*.toml"))
    assert shipped_robots() == files
    for name in SHIPPED:
        path = robot_path(name)
        assert path.is_file() and path.name == f"{name}.toml"
        assert robot_path(str(path)) == path and robot_path(path) == path


def test_shipped_name_wins_over_a_local_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "fivebar").write_text(P2)
    assert robot_path("fivebar").parent == dm.ROBOTS_DIR
    assert robot_path(pathlib.Path("fivebar")) == pathlib.Path("fivebar")
    assert load_description(pathlib.Path("fivebar")).name == "test-fivebar"


def test_load_equals_parse(tmp_path):
    path = tmp_path / "r.toml"
    path.write_bytes(P3.encode("utf-8"))
    loaded = load_description(path)
    assert loaded.path == path
    assert loaded.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    parsed = parse_description(P3)
    assert loaded == type(parsed)(**{**parsed.__dict__, "path": path})


def test_errors_name_the_file_as_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.toml").write_text(mutate(P2, ("dof = 2", "dof = 5")))
    with pytest.raises(RobotFileError) as info:
        load_description("bad.toml")
    assert str(info.value).startswith("bad.toml: dof: ")


# ---------------------------------------------------------------------------------------------
# poses
# ---------------------------------------------------------------------------------------------


def rot(phi):
    return np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])


def test_attachment_point_and_reach_against_numpy():
    rng = np.random.default_rng(20240601)
    d2, d3 = parse_description(P2), parse_description(P3)
    for _ in range(50):
        x2 = rng.uniform(-1.0, 1.0, 2)
        x3 = np.r_[rng.uniform(-1.0, 1.0, 2), rng.uniform(-4 * math.pi, 4 * math.pi)]
        for i, arm in enumerate(d2.arms):
            np.testing.assert_allclose(attachment_point(d2, i, x2), x2, rtol=GEOM_RTOL, atol=GEOM_ATOL)
            ref = np.linalg.norm(x2 - np.array(arm.base))
            assert abs(arm_reach(d2, i, x2) - ref) <= GEOM_ATOL + GEOM_RTOL * ref
        for i, arm in enumerate(d3.arms):
            ref_p = x3[:2] + rot(x3[2]) @ np.array(arm.attach)
            np.testing.assert_allclose(attachment_point(d3, i, tuple(x3)), ref_p, rtol=GEOM_RTOL, atol=GEOM_ATOL)
            ref = np.linalg.norm(ref_p - np.array(arm.base))
            assert abs(arm_reach(d3, i, list(x3)) - ref) <= GEOM_ATOL + GEOM_RTOL * ref


def test_attachment_point_rejects_bad_arguments():
    desc = parse_description(P3)
    for bad in (-1, 4, 1.0, True, "0"):
        with pytest.raises(ValueError, match=r"arm_index: expected an integer in \[0, 4\)"):
            attachment_point(desc, bad, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"pose: expected 3 numbers \(x, y, phi\), got 2"):
        attachment_point(desc, 0, (0.0, 0.0))
    with pytest.raises(ValueError, match=r"pose: expected 3 numbers"):
        arm_reach(desc, 0, ("a", 0.0, 0.0))


# ---------------------------------------------------------------------------------------------
# the shipped robots
# ---------------------------------------------------------------------------------------------


def inverse_kinematics(desc, pose):
    """Absolute link angles (theta_p, theta_d) of every arm by the law of cosines."""
    angles = []
    for arm in desc.arms:
        l1, l2 = arm.proximal.length, arm.distal.length
        p = np.array(pose[:2]) + (rot(pose[2]) @ np.array(arm.attach) if desc.dof == 3 else 0.0)
        d = p - np.array(arm.base)
        r2 = d @ d
        q = arm.elbow * math.acos((r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2))  # theta_d - theta_p
        theta_p = math.atan2(d[1], d[0]) - math.atan2(l2 * math.sin(q), l1 + l2 * math.cos(q))
        angles.append((theta_p, theta_p + q))
    return np.array(angles)


def ik_jacobian(desc, pose, length_scale):
    """d(theta_p)/dx by central differences; the phi column times 1/length_scale (m per rad)."""
    pose = np.array(pose, dtype=float)
    J = np.empty((desc.n_arms, desc.dof))
    for j in range(desc.dof):
        step = np.zeros(desc.dof)
        step[j] = FD_STEP
        J[:, j] = (inverse_kinematics(desc, pose + step)[:, 0]
                   - inverse_kinematics(desc, pose - step)[:, 0]) / (2 * FD_STEP)
    if desc.dof == 3:
        J[:, 2] /= length_scale
    return J


# The project's inverse kinematics (modelgen.kinematics, through its own attachment-point helper)
# against the law of cosines above, on poses spread around home. Both are a few dozen flops on
# O(1) numbers; at the poses kept (|sin(theta_d - theta_p)| >= 0.1) the angles are conditioned
# by at most 1 / 0.1, so they agree to a few eps (measured up to 9e-16 rad).
IK_ATOL = 5e-14
IK_SIN_MIN = 0.1

# a test robot unlike the shipped ones: mixed elbows, an off-square attachment point, a rotated home
P3_MIXED = mutate(P3, ('attach = [-0.05, -0.05]\nelbow = 1', 'attach = [-0.04, -0.065]\nelbow = -1'),
                  ('attach = [0.05, 0.05]\nelbow = 1', 'attach = [0.05, 0.05]\nelbow = -1'))


def _project_ik(desc):
    import casadi as ca

    from modelgen.kinematics import inverse_kinematics as symbolic_ik

    x = ca.SX.sym("x", desc.dof)
    return ca.Function("ik", [x], [symbolic_ik(desc, x)])


@pytest.mark.parametrize("robot", SHIPPED + ["P2", "P3", "P3_MIXED"])
def test_project_inverse_kinematics_equals_the_law_of_cosines(robot):
    text = {"P2": P2, "P3": P3, "P3_MIXED": P3_MIXED}.get(robot)
    desc = load_description(robot) if text is None else parse_description(text)
    ik = _project_ik(desc)
    rng = np.random.default_rng(17)
    spread = np.array([0.03, 0.03, 0.1][:desc.dof])
    checked = 0
    for _ in range(60):
        pose = np.array(desc.home) + rng.uniform(-1, 1, desc.dof) * spread
        lo_hi = [(abs(a.proximal.length - a.distal.length), a.proximal.length + a.distal.length) for a in desc.arms]
        if not all(lo < arm_reach(desc, i, tuple(pose)) < hi for i, (lo, hi) in enumerate(lo_hi)):
            continue
        ref = inverse_kinematics(desc, pose)
        if np.min(np.abs(np.sin(ref[:, 1] - ref[:, 0]))) < IK_SIN_MIN:
            continue
        s = np.array(ik(pose), dtype=float).ravel()
        got = s[:2 * desc.n_arms].reshape(-1, 2)
        assert np.max(np.abs(np.angle(np.exp(1j * (got - ref))))) <= IK_ATOL, (robot, pose)
        np.testing.assert_array_equal(s[2 * desc.n_arms:], pose)
        checked += 1
    assert checked >= 40   # the spread keeps most poses reachable and regular


@pytest.fixture(params=SHIPPED)
def shipped(request):
    return load_description(request.param)


def test_shipped_robot_properties(shipped):
    desc = shipped
    path = robot_path(desc.name)
    assert desc.name == path.stem
    assert desc.path == path
    assert desc.source == path.read_text(encoding="utf-8")
    assert desc.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert desc.schema == 1 and desc.gravity == (0.0, 0.0)
    assert desc.n_arms == len(desc.arms)
    assert desc.driven == tuple(i for i, arm in enumerate(desc.arms) if arm.drive is not None)
    assert desc.n_drives == len(desc.driven) >= desc.dof
    assert len(desc.coordinates_s) == 2 * desc.n_arms + desc.dof
    assert desc.coordinates_s[-desc.dof:] == desc.coordinates_x
    assert len(desc.home) == desc.dof
    for arm in desc.arms:
        assert arm.drive is None or desc.drives[arm.drive.name] is arm.drive
        if desc.dof == 2:
            assert arm.attach == (0.0, 0.0)


def test_shipped_home_is_reachable_on_the_stated_branch(shipped):
    desc = shipped
    angles = inverse_kinematics(desc, desc.home)
    for i, (arm, (tp, td)) in enumerate(zip(desc.arms, angles)):
        l1, l2 = arm.proximal.length, arm.distal.length
        target = np.array(desc.home[:2]) + (rot(desc.home[2]) @ np.array(arm.attach) if desc.dof == 3 else 0)
        tip = np.array(arm.base) + l1 * np.array([math.cos(tp), math.sin(tp)]) \
            + l2 * np.array([math.cos(td), math.sin(td)])
        np.testing.assert_allclose(tip, target, rtol=GEOM_RTOL, atol=GEOM_ATOL)  # the chain closes
        assert np.sign(math.sin(td - tp)) == arm.elbow
        lo, hi = abs(l1 - l2), l1 + l2
        reach = np.linalg.norm(target - np.array(arm.base))
        assert min(reach - lo, hi - reach) >= REACH_MARGIN_MIN * (hi - lo), (i, reach, lo, hi)
        assert abs(math.sin(td - tp)) >= SIN_ELBOW_MIN, (i, math.sin(td - tp))


def test_shipped_home_is_well_conditioned(shipped):
    desc = shipped
    length_scale = max((math.hypot(*arm.attach) for arm in desc.arms), default=1.0) or 1.0
    sv = np.linalg.svd(ik_jacobian(desc, desc.home, length_scale), compute_uv=False)
    assert sv[-1] > 0 and sv[0] / sv[-1] <= COND_MAX, sv
    # no two distal links meet the platform along nearly the same line: for a point platform all
    # lines pass through (x, y), so their directions must differ; for a rigid platform parallel
    # lines are fine when they lie apart (they then carry a moment)
    td = inverse_kinematics(desc, desc.home)[:, 1]
    points = [np.array(attachment_point(desc, i, desc.home)) for i in range(desc.n_arms)]
    for a in range(desc.n_arms):
        for b in range(a + 1, desc.n_arms):
            diff = (td[a] - td[b]) % math.pi
            angle = min(diff, math.pi - diff)
            u = np.array([math.cos(td[a]), math.sin(td[a])])
            w = points[b] - points[a]
            offset = abs(u[0] * w[1] - u[1] * w[0])
            assert angle >= DISTAL_ANGLE_MIN or offset >= DISTAL_OFFSET_MIN * length_scale, \
                (a, b, math.degrees(angle), offset)


def test_shipped_links_are_physically_possible(shipped):
    """Inertia about the centre of mass at most that of the mass spread to the link's far end."""
    for arm in shipped.arms:
        for link in (arm.proximal, arm.distal):
            assert 0 <= link.com <= link.length
            far = max(link.com, link.length - link.com)
            assert 0 < link.inertia <= link.mass * far ** 2
    if shipped.dof == 3:
        radius = max(math.hypot(*arm.attach) for arm in shipped.arms)
        assert 0 < shipped.platform.inertia <= shipped.platform.mass * radius ** 2 * 2


def test_shipped_drives_are_consistent_datasheets(shipped):
    for drive in shipped.drives.values():
        # back-EMF constant (V s/rad) equals the torque constant (Nm/A) in SI units
        assert math.isclose(drive.speed_constant, drive.torque_constant, rel_tol=DATASHEET_RTOL)
        assert drive.gear_ratio == 576 / 25  # GP 32 C 166936
        assert 0 < drive.efficiency <= 1


# ---------------------------------------------------------------------------------------------
# the CLI
# ---------------------------------------------------------------------------------------------


def test_models_lists_the_shipped_robots(runner):
    result = invoke(runner, "models")
    assert result.exit_code == 0, result.output
    names = [line.split()[0] for line in result.stdout.splitlines() if line.strip()]
    assert names == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_inspect_json_is_describe(name, runner):
    result = invoke(runner, "inspect", name, "--json", "--no-model")
    assert result.exit_code == 0, result.output
    desc = load_description(name)
    assert json.loads(result.stdout) == json.loads(json.dumps(describe(desc)))
    # with the model, the description is still all there, next to the model's figures
    full = json.loads(invoke(runner, "inspect", name, "--json").stdout)
    assert {k: full[k] for k in describe(desc)} == json.loads(json.dumps(describe(desc)))
    assert {"model", "functions", "at"} <= set(full)


def test_describe_content():
    desc = parse_description(P3)
    info = describe(desc)
    assert info["coordinates"] == {"s": list(desc.coordinates_s), "x": list(desc.coordinates_x)}
    assert info["driven_arms"] == [1, 2, 3] and info["n_drives"] == 3 and info["file"] is None
    assert [a["number"] for a in info["arms"]] == [1, 2, 3, 4]
    assert info["arms"][3]["drive"] is None and info["arms"][0]["drive"] == "re25"
    for i, a in enumerate(info["arms"]):
        assert a["reach_home"] == arm_reach(desc, i, desc.home)
    d = desc.drives["re25"]
    entry = info["drives"]["re25"]
    assert entry["arms"] == [1, 2, 3]
    # the reflected rotor inertia is what the rotor adds to the joint's inertia in the dynamics:
    # the mass matrix of the model with and without the rotor
    import dataclasses

    from modelgen.model import build

    no_rotor = dataclasses.replace(desc, arms=tuple(
        dataclasses.replace(a, drive=None if a.drive is None else dataclasses.replace(a.drive, rotor_inertia=0.0))
        for a in desc.arms))
    s = np.array(build(desc).inverse_kinematics(desc.home)).ravel()
    added = np.array(build(desc).mass_matrix(s)) - np.array(build(no_rotor).mass_matrix(s))
    # M is summed from O(1e-3) terms: rounding of a few eps of them (the figure is 6e-4 kg m^2)
    assert abs(added[0, 0] - entry["reflected_rotor_inertia"]) <= 1e-16
    # the electrical time constant is where the current's step response L i' + R i = v reaches
    # 1 - 1/e of its final value: the response by the matrix exponential of the armature equation
    tau_e = entry["electrical_time_constant"]
    i_tau = scipy.linalg.expm(np.array([[-d.resistance / d.inductance, 1.0 / d.inductance], [0.0, 0.0]])
                              * tau_e)[0, 1]
    assert i_tau * d.resistance == pytest.approx(1.0 - math.exp(-1.0), rel=1e-14)
    assert entry["joint_torque_at_max_current"] is None
    assert info["platform"] == {"mass": 0.5, "inertia": 1.4e-3, "com": [0.01, -0.02]}
    assert describe(parse_description(P2))["platform"] == {"mass": 0.1}


def test_inspect_text(runner, tmp_path):
    path = tmp_path / "p2.toml"
    path.write_text(P2)
    result = invoke(runner, "inspect", str(path))
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert out.startswith("test-fivebar: a five-bar for the loader tests\n")
    assert "th1p th1d th2p th2d th3p th3d x y" in out
    assert "arm 3 (th3p, th3d): base [0, 0.6] m" in out and "drive none (passive)" in out
    assert "drive re25 (arms 1):" in out and "drive re30 (arms 2):" in out
    assert "home     x = 0, y = 0.3" in out
    assert f"sha256   {hashlib.sha256(path.read_bytes()).hexdigest()}" in out
