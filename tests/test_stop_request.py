"""A stop requested by a signal whose ``KeyboardInterrupt`` was lost (controllers.engine.stop).

The command line's handler raises the interrupt and records the request; an interrupt raised
inside a CasADi evaluation can be dropped there, and the run would go on to its end. The closed
loop checks the request once a sample, so the run stops at the sample that follows.
"""
from __future__ import annotations

import numpy as np
import pytest

from controllers.engine import stop
from controllers.engine.plants import LTIPlant
from controllers.engine.simulate import Progress, simulate

REQUEST_AT = 3


class _DroppingController:
    """Holds u = 0; at sample REQUEST_AT a stop is requested and its interrupt dropped, as CasADi may."""

    horizon, nu = 0, 1

    def __init__(self):
        self.k = 0

    def step(self, y, w):
        if self.k == REQUEST_AT:
            try:
                stop.request()
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                pass
        self.k += 1
        return np.zeros(1)

    def info(self):
        return {"du": np.zeros(1), "xhat": np.zeros(1), "cost": 0.0}


@pytest.fixture(autouse=True)
def _no_request_left():
    stop.reset()
    yield
    stop.reset()


def test_the_loop_raises_a_dropped_stop_at_its_sample():
    ctl = _DroppingController()
    plant = LTIPlant(np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]]), 0.01)
    with pytest.raises(KeyboardInterrupt):
        simulate(plant, ctl, np.zeros((50, 1)), 50)
    assert ctl.k == REQUEST_AT + 1      # the sample of the request ran, no later one


def test_the_signal_handler_records_the_stop_it_raises():
    with pytest.raises(KeyboardInterrupt):
        stop.on_signal(15, None)
    with pytest.raises(KeyboardInterrupt):  # still requested after the first was caught
        stop.check()


def test_progress_raises_only_a_requested_stop():
    report = Progress(None, "run", 10)
    report(0)                           # no request: nothing raised
    stop.request()
    with pytest.raises(KeyboardInterrupt):
        report(1)
    stop.reset()
    report(2)
