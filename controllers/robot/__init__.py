"""Helpers of the robot experiments that are not predictive control.

* :mod:`controllers.robot.pid`: the decentralised PID per drive, the baseline of paper 001;
* :mod:`controllers.robot.trajectory`: reference paths in the platform coordinates with their time
  scaling;
* :mod:`controllers.robot.noise`: the Kalman noise design of a robot model.
"""
