"""State-space GPC in numpy (paper 000): the controller and its solvers.

* :mod:`controllers.gpc.controller`: :class:`~controllers.gpc.controller.GPC`, absolute and
  incremental, its prediction matrices and the orthogonal-triangular solve of the unconstrained
  criterion;
* :mod:`controllers.gpc.problem`: the model-dependent arrays the controller shares with its solvers;
* :mod:`controllers.gpc.prediction`: the prediction matrices ``F``, ``G`` of the stacked outputs;
* :mod:`controllers.gpc.checks`: validation of weights, horizons and bounds;
* :mod:`controllers.gpc.bounds`: input, rate and soft output bounds as a least-distance problem;
* :mod:`controllers.gpc.qp`: the dual active-set solver of those problems;
* :mod:`controllers.gpc.riccati`: the square-root Riccati recursion over the horizon;
* :mod:`controllers.gpc.ipm`: the interior point on the Riccati recursion, for bounds.
"""
