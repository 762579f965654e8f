"""State estimation: the square-root Kalman filter (paper 000, eqs 25-30) and estimability checks.

* :mod:`controllers.estimation.kalman`: combined square-root updates, the steady-state gain, the
  predictor and corrector-predictor observers;
* :mod:`controllers.estimation.estimability`: whether an augmented model's disturbance states can
  be estimated from its outputs.
"""
