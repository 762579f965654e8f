"""Every benchmark of the project and its fixtures: figures printed, never asserted.

* :mod:`controllers.bench.commands`: the bodies of ``gpcgen bench controller`` (its ``--horizons``, its
  rows, the robot run after them), which the command line calls;
* :mod:`controllers.bench.model`: ``gpcgen bench model``, build, generation, compile and call times;
* :mod:`controllers.bench.python_controller`: ``gpcgen bench controller --backend python``;
* :mod:`controllers.bench.compiled_loop`: ``gpcgen bench controller --backend c``, the step of the
  compiled loop on every shipped robot;
* :mod:`controllers.bench.qp_peers`: the bounded step against DAQP and OSQP;
* :mod:`controllers.bench.worst_case`: the measured worst case (iterations, working set, step time)
  of those bounded rows and of the shipped constrained scenarios, beside the caps;
* :mod:`controllers.bench.horizons`, :mod:`controllers.bench.horizon_report`: long horizons per
  solver, against acados;
* :mod:`controllers.bench.solver_times`, :mod:`controllers.bench.solver_rule`: the measurements
  behind the ``auto`` solver rule and its fit;
* :mod:`controllers.bench.solvers`: the numpy solvers against each other;
* :mod:`controllers.bench.export_folder`: ``gpcgen bench export``, the exported controller on ARM;
* :mod:`controllers.bench.precision`: the loop in single against double precision on a robot case;
* :mod:`controllers.bench.robot_cases`: the robot cases these benchmarks and the tests run;
* :mod:`controllers.bench.peers`: peers run outside the project's environment (acados).
"""
