"""Numerical building blocks shared by every controller family: nothing above them is imported.

* :mod:`controllers.numerics.arrays`: checks that turn user input into finite float arrays, naming
  the bad key;
* :mod:`controllers.numerics.linalg`: Householder QR, triangular solves and the rank-revealing
  helpers the GPC and the Kalman filter factor with;
* :mod:`controllers.numerics.polynomial`: polynomials in the backward shift operator (CARIMA models
  of paper 002 and the transfer-function plants).
"""
