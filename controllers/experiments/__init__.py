"""The experiments: the papers' reproductions and the scenario kinds they are written in.

A scenario file says its kind (:mod:`controllers.experiments.scenario_file`); the registry
(:mod:`controllers.experiments.registry`) reads the file and hands it to its kind:

* ``lti`` (paper 000): :mod:`~controllers.experiments.lti_scenario`, :mod:`~controllers.experiments.lti`
  (its C backend :mod:`~controllers.experiments.lti_c`);
* ``robot`` (paper 001): :mod:`~controllers.experiments.robot_scenario`,
  :mod:`~controllers.experiments.robot`, :mod:`~controllers.experiments.robot_report`;
* ``mapc`` (paper 002): :mod:`~controllers.experiments.mapc_scenario`,
  :mod:`~controllers.experiments.mapc`, :mod:`~controllers.experiments.mapc_claims`.

:mod:`~controllers.bench.robot_cases` holds the short robot runs defined in code that the
tests and the benchmark use.
"""
