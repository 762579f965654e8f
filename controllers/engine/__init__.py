"""The one closed-loop engine: plants, controllers, the simulation loop, its log and its writer.

* :mod:`controllers.engine.plants`: every plant the experiments run against, with one interface
  (``step(u_prev) -> y``, ``reset()``): LTI, the generated nonlinear robot (ideal drives or DC
  drives), the polynomial and first-order-lag plants of paper 002;
* :mod:`controllers.engine.control`: every controller behind one interface (``step(y, w) -> u``,
  ``reset()``): the numpy GPC with its Kalman observer, the numpy twin of the compiled loop, the
  compiled loop itself (through ctypes), PID, MAPC and classical GPC;
* :mod:`controllers.engine.simulate`: :func:`~controllers.engine.simulate.simulate`, the one loop
  that runs any controller against any plant, with progress on long runs;
* :mod:`controllers.engine.log`: :class:`~controllers.engine.log.SimulationLog`, the one log type
  (the compiled harness, ``--backend c``, produces it too);
* :mod:`controllers.engine.output`: the one writer of CSV logs, JSON summaries and figures.
"""
