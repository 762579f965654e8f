"""A sample of the compiled closed loop stepped again from its state (controllers.bench.qp_peers.Replay).

The stress rows time the compared sample as the peers are timed, repeats on one problem: the
controller's memory (the caller's) is copied before the sample and restored before each repeat.
The repeats must be the loop's step itself: every one gives the loop's input to the bit (the
replay refuses otherwise), and the loop after a replayed sample goes on exactly as without it.
"""
from __future__ import annotations

import numpy as np

from controllers.bench import qp_peers, stress
from controllers.loop import binding
from controllers.loop.build import build_library


def test_a_replayed_sample_leaves_the_closed_loop_as_it_was(build):
    setup = stress._case(10, 5, build)
    s = stress._settings(setup, "condensed", True)
    lib = binding.CLibrary(build_library([setup.spec], build))
    samples = int(round(stress.STEP_TIME / setup.scenario.Ts)) + 6   # a few samples past the reference step
    _, its, act, rec, _ = qp_peers._closed_loop(lib, setup, s, samples, record=True)
    k = int(np.flatnonzero(act)[0])          # the first sample with a bound active: a solve that iterates
    assert its[k] > 0
    replay = qp_peers.Replay(sample=k, repeats=7)
    _, its2, act2, rec2, _ = qp_peers._closed_loop(lib, setup, s, samples, record=True, replay=replay)
    assert replay.ns.shape == (7,) and np.all(replay.ns > 0)
    np.testing.assert_array_equal(its2, its)
    np.testing.assert_array_equal(act2, act)
    for a, b in zip(rec, rec2):              # the estimate and the move of every sample, to the bit
        np.testing.assert_array_equal(a[4], b[4])
        np.testing.assert_array_equal(a[6], b[6])
