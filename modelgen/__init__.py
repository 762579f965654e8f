"""Symbolic models of planar parallel robots, from a robot file to generated C.

``modelgen.load(name_or_path)`` builds a :class:`~modelgen.model.RobotModel` (paper 001, eqs 1-25);
``modelgen.discretize(Ac, Bc, Ts)`` is the zero-order hold.
"""

from modelgen.description import RobotFileError, load_description, shipped_robots
from modelgen.discretize import discretize
from modelgen.model import PoseError, RobotModel, build, load

__all__ = ["RobotFileError", "PoseError", "RobotModel", "build", "discretize", "load",
           "load_description", "shipped_robots"]
