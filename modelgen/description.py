"""Robot descriptions: a TOML robot file (schema 1) read into checked, immutable data.

A planar parallel robot is a platform joined to the ground by arms, each a chain of two rigid
links (proximal, distal) with revolute joints; a drive (DC motor and gearhead) may sit at an arm's
base joint. The file format is fixed by ``docs/robot-format.md`` (schema 1); this module
is its only reader, and it refuses every file that breaks the format with a
:class:`RobotFileError` whose one-line message names the file, the key and the reason. The file
is decoded and its tables are read by :mod:`modelgen.tomltable`, the reader of every scenario
file too, so a robot file and a scenario file are refused in the same words.

Conventions fixed here (``docs/robot-format.md`` repeats them):

* Keys in messages are dotted paths, ``arm[2].proximal.length``, ``drives.re25.gear_ratio``,
  ``workspace.home``. ``arm[k]`` counts the ``[[arm]]`` tables **from 1**, in file order, like the
  coordinate names ``th1p, th1d`` and the torque names ``tau1``; Python indices (``arm_index`` of
  :func:`attachment_point`, ``desc.arms[i]``) count from 0, so ``arm[k]`` is ``desc.arms[k - 1]``.
  Errors that concern no key use ``(file)`` (not found, not readable), ``(encoding)`` (a
  byte-order mark, a NUL byte, bytes that are not UTF-8) and ``(syntax)`` (not valid TOML, with
  tomllib's line and column). Entries of an array count from 0: ``arm[1].base[0]`` is the x of
  the first arm's base.
* Unknown keys are refused before missing ones (a misspelt key is the usual cause of a missing
  one), with a "did you mean" hint and the keys the table takes.
* A link's ``com`` may lie anywhere along the link's line, also outside ``[0, length]`` (a
  counterweight behind the proximal joint is common); it must be finite. The optional
  ``com_offset`` puts it off the line (counter-clockwise positive), default 0.
* ``attach`` of an arm and ``inertia``/``com`` of the platform belong to a rigid platform
  (``dof = 3``) only; for ``dof = 2`` they are refused, also when zero: options that have no meaning
  are errors, like unknown keys.
* Numbers: integers are accepted where a float is expected; booleans are not numbers; ``nan`` and
  ``inf`` are refused everywhere. ``schema``, ``dof`` and ``elbow`` must be integers.
* A drive's friction keys (``motor_/joint_`` ``viscous_/coulomb_friction``, ``coulomb_smoothing``)
  are optional: coefficients ``>= 0``, default 0, the smoothing ``> 0`` (:mod:`modelgen.friction`).
* A drive table that no arm uses is allowed (a file may keep a small library of drives);
  ``drives`` holds all of them, ``n_drives`` counts the driven arms.
* The home pose must be reachable by every arm, strictly inside the open interval
  ``(|l1 - l2|, l1 + l2)`` of base-to-attachment distances, with a relative margin of
  :data:`REACH_RTOL` so that a pose exactly at a stretched or folded arm is refused even when
  rounding puts it a few ulps inside. Without ``[workspace] home`` the home pose is the mean of the
  base positions (and ``phi = 0``), which must then be reachable too.
* Poses are the independent coordinates ``x`` of paper 001 (eq 3): ``(x, y)`` for ``dof = 2``,
  ``(x, y, phi)`` for ``dof = 3``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib
from dataclasses import dataclass, field

from modelgen import friction as _friction
from modelgen.errors import GpcgenError
from modelgen.geometry import REACH_RTOL, _reach_problem, arm_reach, attachment_point
from modelgen.names import name_problem
from modelgen.tomltable import TomlTable, decode_toml, file_problem, read_bytes

__all__ = [
    "SCHEMA",
    "REACH_RTOL",
    "RobotFileError",
    "Link",
    "Drive",
    "Arm",
    "DrivenJoint",
    "Platform",
    "RobotDescription",
    "shipped_robots",
    "robot_path",
    "load_description",
    "parse_description",
    "attachment_point",
    "arm_reach",
]

#: The only schema version this reader knows.
SCHEMA = 1


ROBOTS_DIR = pathlib.Path(__file__).resolve().parent / "robots"

class RobotFileError(GpcgenError, ValueError):
    """A robot file that breaks the format. ``str()`` is one line: ``'<file>: <key>: <reason>'``.

    Parameters
    ----------
    file : str or path-like
        The file as the user named it (or ``"<string>"`` for text given directly).
    key : str
        Dotted path of the offending key (``arm[2].proximal.length``), or ``(file)``,
        ``(encoding)`` / ``(syntax)`` for errors that concern no key.
    reason : str
        What is wrong: the expected and the actual value. Whitespace runs, newlines included, are
        folded into single spaces so that the message stays on one line.
    """

    def __init__(self, file, key, reason):
        self.file = str(file)
        self.key = str(key)
        self.reason = " ".join(str(reason).split())
        super().__init__(f"{self.file}: {self.key}: {self.reason}")

    def __reduce__(self):
        return (type(self), (self.file, self.key, self.reason))


# ---------------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Link:
    """A rigid link of an arm.

    Attributes
    ----------
    length : float
        Distance from its proximal joint to its distal joint, m, > 0.
    mass : float
        kg, > 0.
    com : float
        Distance of its centre of mass from its proximal joint along the link, m (any finite value).
    inertia : float
        Moment of inertia about its centre of mass, kg m^2, >= 0.
    com_offset : float
        Distance of its centre of mass from the link's line, m, counter-clockwise positive (to the
        left looking from the proximal to the distal joint); 0 when the file does not give it.
    """

    length: float
    mass: float
    com: float
    inertia: float
    com_offset: float = 0.0


@dataclass(frozen=True)
class Drive:
    """Datasheet values of a DC motor with its gearhead (paper 001, eqs 22-25).

    Attributes
    ----------
    name : str
        Key of the drive in the file's ``[drives]`` table.
    resistance : float
        Terminal resistance ``R``, ohm, > 0.
    inductance : float
        Terminal inductance ``L``, H, > 0.
    torque_constant : float
        ``k_t``, Nm/A, > 0.
    speed_constant : float
        Back-EMF constant ``k_e``, V s/rad, > 0 (``60 / (2 pi K_n)`` for ``K_n`` in rpm/V).
    rotor_inertia : float
        Rotor inertia at the motor shaft, kg m^2, >= 0 (may include the gearhead's own inertia).
    gear_ratio : float
        Motor angle / joint angle, > 0.
    efficiency : float
        Gearhead efficiency ``eta``, 0 < eta <= 1; joint torque ``tau = ratio * eta * k_t * i``.
    max_voltage, max_current : float or None
        Limits, V and A, > 0, or None when not given.
    motor_viscous_friction, motor_coulomb_friction, joint_viscous_friction, joint_coulomb_friction : float
        Friction at the motor shaft (Nm s/rad, Nm) and at the joint (Nm s/rad, Nm), >= 0, default 0.
    coulomb_smoothing : float
        ``v_s`` of the model's smooth Coulomb friction ``tanh(w / v_s)``, rad/s at the joint, > 0
        (:mod:`modelgen.friction`).
    """

    name: str
    resistance: float
    inductance: float
    torque_constant: float
    speed_constant: float
    rotor_inertia: float
    gear_ratio: float
    efficiency: float = 1.0
    max_voltage: float | None = None
    max_current: float | None = None
    motor_viscous_friction: float = 0.0
    motor_coulomb_friction: float = 0.0
    joint_viscous_friction: float = 0.0
    joint_coulomb_friction: float = 0.0
    coulomb_smoothing: float = _friction.DEFAULT_SMOOTHING


@dataclass(frozen=True)
class Arm:
    """One two-link arm: ground -> proximal link -> distal link -> platform.

    Attributes
    ----------
    base : tuple of 2 floats
        Base joint in the world frame, m.
    attach : tuple of 2 floats
        Attachment point in the platform frame, m; ``(0, 0)`` for a point platform (dof 2).
    elbow : int
        Inverse-kinematics branch: +1 when ``sin(theta_distal - theta_proximal) > 0``, -1 when < 0.
    proximal, distal : Link
    drive : Drive or None
        The drive at the base joint, None for a passive arm.
    """

    base: tuple[float, float]
    attach: tuple[float, float]
    elbow: int
    proximal: Link
    distal: Link
    drive: Drive | None


@dataclass(frozen=True)
class DrivenJoint:
    """The base joint of an arm that has a drive: one input of the model.

    Attributes
    ----------
    arm : int
        Index (from 0) of the arm in :attr:`RobotDescription.arms` (``arm[arm + 1]`` in messages).
    index : int
        Index of the joint's angle, the arm's proximal angle ``th<arm + 1>p``, in the physical
        coordinates ``s`` (:attr:`RobotDescription.coordinates_s`): the entry of the inverse
        kinematics' result, and the row of the null-space matrix ``R`` (``s' = R x'``) and of the
        input matrix ``T``, that belongs to this joint.
    drive : Drive
        The drive at the joint (its datasheet values: gear ratio, constants, limits).

    Examples
    --------
    The driven joints' angles and rates at a pose ``x`` with velocity ``xd``::

        idx = list(desc.driven_joint_indices)
        theta = np.asarray(model.inverse_kinematics(x)).ravel()[idx]
        theta_dot = (np.asarray(model.null_space(x)) @ xd)[idx]
    """

    arm: int
    index: int
    drive: Drive


@dataclass(frozen=True)
class Platform:
    """The moving platform.

    Attributes
    ----------
    mass : float
        kg, > 0. For dof 2 a point mass at ``(x, y)``.
    inertia : float
        About its centre of mass, kg m^2, >= 0; 0 for dof 2.
    com : tuple of 2 floats
        Centre of mass in the platform frame, m; ``(0, 0)`` for dof 2.
    """

    mass: float
    inertia: float
    com: tuple[float, float]


@dataclass(frozen=True)
class RobotDescription:
    """A checked robot description (robot file schema 1).

    Attributes
    ----------
    schema : int
        Always :data:`SCHEMA`.
    name : str
        ``[a-z0-9-]+``, used in generated file and symbol names.
    summary : str
    dof : int
        2 (point platform, ``x = (x, y)``) or 3 (rigid platform, ``x = (x, y, phi)``).
    gravity : tuple of 2 floats
        m/s^2 in the robot plane.
    platform : Platform
    arms : tuple of Arm
        In file order.
    drives : dict of str to Drive
        Every drive of the ``[drives]`` table, by key (also those no arm uses).
    home : tuple of floats, length dof
        A reachable pose (m, m[, rad]), the default initial state.
    source : str
        The file's text.
    path : pathlib.Path or None
        The file, None for text given to :func:`parse_description`.
    sha256 : str
        Hex digest of the file's bytes (of ``source`` encoded as UTF-8).
    """

    schema: int
    name: str
    summary: str
    dof: int
    gravity: tuple[float, float]
    platform: Platform
    arms: tuple[Arm, ...]
    drives: dict[str, Drive] = field(hash=False)
    home: tuple[float, ...]
    source: str = field(repr=False)
    path: pathlib.Path | None
    sha256: str

    @property
    def n_arms(self) -> int:
        """Number of arms."""
        return len(self.arms)

    @property
    def driven(self) -> tuple[int, ...]:
        """Indices (from 0) of the arms that have a drive, in file order; the order of the inputs."""
        return tuple(i for i, arm in enumerate(self.arms) if arm.drive is not None)

    @property
    def driven_joints(self) -> tuple[DrivenJoint, ...]:
        """The driven joints, one per driven arm in the order of :attr:`driven` (of the inputs)."""
        return tuple(DrivenJoint(arm=a, index=2 * a, drive=self.arms[a].drive) for a in self.driven)

    @property
    def driven_joint_indices(self) -> tuple[int, ...]:
        """Indices of the driven joints' angles in the physical coordinates ``s``, in input order
        (:attr:`DrivenJoint.index` of each of :attr:`driven_joints`)."""
        return tuple(j.index for j in self.driven_joints)

    @property
    def n_drives(self) -> int:
        """Number of driven arms (inputs of the model), >= dof."""
        return len(self.driven)

    @property
    def coordinates_x(self) -> tuple[str, ...]:
        """Names of the independent coordinates: ``('x', 'y')`` or ``('x', 'y', 'phi')``."""
        return ("x", "y", "phi")[: self.dof]

    @property
    def coordinates_s(self) -> tuple[str, ...]:
        """Names of the physical coordinates: ``th1p, th1d, ..., thNp, thNd``, then ``coordinates_x``."""
        angles = tuple(f"th{k}{part}" for k in range(1, self.n_arms + 1) for part in ("p", "d"))
        return angles + self.coordinates_x


# ---------------------------------------------------------------------------------------------
# locating and loading
# ---------------------------------------------------------------------------------------------


def shipped_robots() -> list[str]:
    """Names of the shipped robot files ``modelgen/robots/*.toml``, sorted."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.toml") if p.is_file())


def robot_path(name_or_path) -> pathlib.Path:
    """The file of a shipped robot name or of a path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A string that is a shipped robot's name (see :func:`shipped_robots`) means that robot, even
        if a file of that name exists in the working directory; any other string, and any
        ``os.PathLike``, is a path to a robot file.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    RobotFileError
        Neither a shipped name nor an existing file; the message lists the shipped robots.
    """
    if isinstance(name_or_path, str) and name_or_path in shipped_robots():
        return ROBOTS_DIR / f"{name_or_path}.toml"
    try:
        path = pathlib.Path(name_or_path)
    except TypeError:
        raise RobotFileError(repr(name_or_path), "(file)",
                             f"expected a shipped robot name or a file path, got "
                             f"{type(name_or_path).__name__}") from None
    if path.is_file():
        return path
    shipped = ", ".join(shipped_robots()) or "none"
    if path.is_dir():
        what = "is a directory, not a robot file"
    elif os.path.lexists(path):             # a device, a FIFO, a dangling link: say which
        what = file_problem(path) or "not a regular file"
    else:
        what = "no such file"
    raise RobotFileError(str(name_or_path), "(file)",
                         f"{what}, and not the name of a shipped robot (shipped robots: {shipped})")


def load_description(name_or_path) -> RobotDescription:
    """Load and check a robot file.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A shipped robot name or a path, as for :func:`robot_path`.

    Returns
    -------
    RobotDescription
        With ``path`` set and ``sha256`` of the file's bytes.

    Raises
    ------
    RobotFileError
        The file cannot be found or read, is not text (a byte-order mark, a NUL byte, bytes that
        are not UTF-8), is not valid TOML, or breaks the format.
    """
    path = robot_path(name_or_path)
    # Messages name the file as the user gave it; a shipped robot by its full path.
    shipped = isinstance(name_or_path, str) and name_or_path in shipped_robots()
    shown = str(path) if shipped else str(name_or_path)
    return dataclasses.replace(_parse(read_bytes(path, RobotFileError, shown), shown), path=path)


def parse_description(text: str, file: str = "<string>") -> RobotDescription:
    """Check the text of a robot file and build its description.

    Parameters
    ----------
    text : str
        The TOML text.
    file : str
        The name used in error messages.

    Returns
    -------
    RobotDescription
        With ``path = None`` and ``sha256`` of ``text`` encoded as UTF-8.

    Raises
    ------
    RobotFileError
        For every break of the format (see the module docstring); ``text`` is checked as the
        bytes of its UTF-8 encoding, like a file (a leading byte-order mark, a NUL character and
        a lone surrogate are refused).
    """
    if not isinstance(text, str):
        raise TypeError(f"text: expected str, got {type(text).__name__}")
    # surrogatepass: a lone surrogate becomes bytes that are not UTF-8, refused as for a file
    return _parse(text.encode("utf-8", errors="surrogatepass"), str(file))


def _parse(data: bytes, file: str) -> RobotDescription:
    """The description of a robot file's bytes; messages name ``file``."""
    doc = TomlTable(file, "", decode_toml(data, file, RobotFileError), RobotFileError)
    return _robot(doc, data.decode("utf-8"), hashlib.sha256(data).hexdigest())


# ---------------------------------------------------------------------------------------------
# the checks
# ---------------------------------------------------------------------------------------------


def _pair(t: TomlTable, name: str, meaning: str) -> tuple[float, float]:
    """A required array of 2 finite numbers, as a tuple of Python floats."""
    return tuple(t.vector(name, 2, what=f" ({meaning})", scalar=False).tolist())


def _robot(doc: TomlTable, text: str, sha256: str) -> RobotDescription:
    """The description of the robot file whose top table is ``doc`` (schema 1)."""
    # The schema first: another schema may have other keys.
    if not doc.has("schema"):
        raise doc.error("schema", f"required key is missing (this reader knows schema = {SCHEMA})")
    schema = doc.integer("schema")
    if schema != SCHEMA:
        raise doc.error("schema", f"unsupported schema {schema}; this reader knows schema = {SCHEMA}")
    doc.expect(required=("schema", "name", "summary", "dof", "platform", "arm", "drives"),
               optional=("gravity", "workspace"))

    name = doc.string("name")
    problem = name_problem(name, robot=True)
    if problem is not None:
        raise doc.error("name", f"expected {problem}")
    summary = doc.string("summary")
    dof = doc.integer("dof")
    if dof not in (2, 3):
        raise doc.error("dof", f"expected 2 (point platform) or 3 (rigid platform), got {dof}")
    gravity = _pair(doc, "gravity", "gx, gy in m/s^2") if doc.has("gravity") else (0.0, 0.0)

    drives = _drives(doc.table("drives"))
    platform = _platform(doc.table("platform"), dof)
    arms = _arms(doc.tables("arm", start=1), dof, drives)

    n_driven = sum(1 for arm in arms if arm.drive is not None)
    if n_driven < dof:
        raise doc.error("arm", f"{n_driven} driven arm(s) for dof = {dof}: at least {dof} arms "
                               f"must name a drive (key 'drive')")

    desc = RobotDescription(
        schema=schema, name=name, summary=summary, dof=dof, gravity=gravity, platform=platform,
        arms=arms, drives=drives, home=(0.0,) * dof, source=text, path=None, sha256=sha256)
    home = _home(doc, desc)
    doc.done()
    return dataclasses.replace(desc, home=home)


def _drives(table: TomlTable) -> dict[str, Drive]:
    drives = {}
    for key in table.names():
        t = table.table(key)
        t.expect(required=("resistance", "inductance", "torque_constant", "speed_constant",
                           "rotor_inertia", "gear_ratio"),
                 optional=("efficiency", "max_voltage", "max_current", *_friction.KEYS))
        efficiency = t.number("efficiency", default=1.0)
        if not 0.0 < efficiency <= 1.0:
            raise t.error("efficiency", f"expected a number in (0, 1], got {efficiency:g}")
        drives[key] = Drive(
            name=key,
            resistance=t.number("resistance", positive=True),
            inductance=t.number("inductance", positive=True),
            torque_constant=t.number("torque_constant", positive=True),
            speed_constant=t.number("speed_constant", positive=True),
            rotor_inertia=t.number("rotor_inertia", nonnegative=True),
            gear_ratio=t.number("gear_ratio", positive=True),
            efficiency=efficiency,
            max_voltage=t.number("max_voltage", default=None, positive=True),
            max_current=t.number("max_current", default=None, positive=True), **_friction.read_friction(t))
        t.done()
    table.done()
    return drives


def _platform(t: TomlTable, dof: int) -> Platform:
    if dof == 2:
        only3 = "only for dof = 3 (a rigid platform); for dof = 2 the platform is a point mass"
        t.expect(required=("mass",), refused={"inertia": only3, "com": only3})
        platform = Platform(mass=t.number("mass", positive=True), inertia=0.0, com=(0.0, 0.0))
    else:
        t.expect(required=("mass", "inertia", "com"))
        platform = Platform(mass=t.number("mass", positive=True), inertia=t.number("inertia", nonnegative=True),
                            com=_pair(t, "com", "x, y in the platform frame, m"))
    t.done()
    return platform


def _arms(tables: list[TomlTable], dof: int, drives: dict[str, Drive]) -> tuple[Arm, ...]:
    arms = []
    for t in tables:
        if dof == 2:
            t.expect(required=("base", "elbow", "proximal", "distal"), optional=("drive",),
                     refused={"attach": "only for dof = 3 (a rigid platform); for dof = 2 "
                                        "every arm joins the platform point (x, y)"})
            attach = (0.0, 0.0)
        else:
            t.expect(required=("base", "attach", "elbow", "proximal", "distal"), optional=("drive",))
            attach = _pair(t, "attach", "x, y in the platform frame, m")
        base = _pair(t, "base", "x, y in the world frame, m")
        elbow = t.integer("elbow")
        if elbow not in (1, -1):
            raise t.error("elbow", f"expected +1 or -1 (the inverse-kinematics branch), got {elbow}")
        drive = None
        if t.has("drive"):
            key = t.string("drive")
            if key not in drives:
                known = ", ".join(drives) or "none"
                raise t.error("drive", f"unknown drive {key!r}; the [drives] table defines: {known}")
            drive = drives[key]
        arms.append(Arm(base=base, attach=attach, elbow=elbow, proximal=_link(t.table("proximal")),
                        distal=_link(t.table("distal")), drive=drive))
        t.done()
    return tuple(arms)


def _link(t: TomlTable) -> Link:
    t.expect(required=("length", "mass", "com", "inertia"), optional=("com_offset",))
    link = Link(length=t.number("length", positive=True), mass=t.number("mass", positive=True),
                com=t.number("com"), inertia=t.number("inertia", nonnegative=True),
                com_offset=t.number("com_offset", default=0.0))
    t.done()
    return link


def _home(doc: TomlTable, desc: RobotDescription) -> tuple[float, ...]:
    workspace = doc.table("workspace", default=None)
    meaning = ", ".join(desc.coordinates_x)
    if workspace is not None:
        workspace.expect(optional=("home",))
        if workspace.has("home"):
            home = tuple(workspace.vector("home", desc.dof, what=f" ({meaning})", scalar=False).tolist())
            workspace.done()
            problem = _reach_problem(desc, home)
            if problem:
                raise workspace.error("home", problem)
            return home
        workspace.done()
    bx = sum(arm.base[0] for arm in desc.arms) / desc.n_arms
    by = sum(arm.base[1] for arm in desc.arms) / desc.n_arms
    home = (bx, by, 0.0)[: desc.dof]
    problem = _reach_problem(desc, home)
    if problem:
        raise RobotFileError(doc.file, "workspace.home",
                             f"not given, and the default (mean of the base positions, phi = 0) is "
                             f"unreachable: {problem}; give a reachable [workspace] home = [{meaning}]")
    return home
