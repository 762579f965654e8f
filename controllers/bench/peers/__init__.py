"""Peers the benchmarks compare the loop with, run outside the project's environment.

* :mod:`controllers.bench.peers.acados_driver`: a script run by the python of acados' own virtual
  environment (the PyPI package ``comma-deps-acados`` vendors a CasADi other than the project's
  pinned one); it poses a GPC problem as an acados optimal control problem and prints its times;
* :mod:`controllers.bench.peers.acados_peer`: creates that environment, writes the problem, runs the
  driver and reads its answer.
"""
