"""The adaptive predictive controllers of paper 002 (MAPC) and their classical GPC baseline.

* :mod:`controllers.adaptive.rls`: the recursive least-squares core with the robustness measures
  of the improved least squares, and the stable-region projection;
* :mod:`controllers.adaptive.estimators`: the estimators built on that core (the data filter, the
  process identifier, the residual model, extended least squares);
* :mod:`controllers.adaptive.siso_prediction`: the polynomial predictions of a SISO CARIMA model;
* :mod:`controllers.adaptive.mapc_settings`: the settings of MAPC (adaptation, commissioning,
  disturbance model, supervisor);
* :mod:`controllers.adaptive.mapc`: the multi-model adaptive predictive controller;
* :mod:`controllers.adaptive.classical_gpc`: the classical (polynomial) GPC with RELS.
"""
