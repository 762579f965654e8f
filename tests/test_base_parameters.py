"""The base parameters (modelgen/base_parameters.py) against independent checks.

- the regressor stacked at other random states has numpy's rank (its own threshold) equal to the
  number of base parameters, and ``Y_b theta_b = Y theta`` there for random ``theta``;
- the textbook regroupings, derived by hand: a rotor turns with its proximal link (``Jm_k`` enters
  ``Io_kpR`` with coefficient 1), a distal link's mass at the elbow acts as ``l_kp^2`` of inertia on
  the proximal angle, a mass on a fixed joint has no effect, and gravity makes a proximal first
  moment identifiable;
- the pivoted QR against scipy's, and the refusal of an unclear rank;
- ``gpcgen inspect ROBOT --base-parameters`` as text and JSON, and its refused combinations.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner

import cli
import modelgen.base_parameters as base_module
from modelgen.base_parameters import (MAX_CONDITION, BaseParameterError, base_parameters, from_regressor_matrix,
                                      ordered_pivoted_qr)
from modelgen.description import load_description, parse_description
from modelgen.model import build
from modelgen.regressor import RegressorParameter, parameter_names

from conftest import ROBOTS, random_states
from robot_reference import TEST_ROBOT, with_friction

EPS = np.finfo(float).eps
# Y_b (K theta) against Y theta at states the base parameters were not computed from, in units of
# eps times the sums of the terms' magnitudes, |Y_b| |theta_b| + |Y| |theta| (the cancellation in a
# combination such as Io_1p + 0.0625 m_1d + 0.69 Io_4d - 0.625 mx_platform makes a plain relative
# error meaningless): K's coefficients carry the rounding of R11^-1 R12 into the sum; measured up to
# 4.05 (platform-4rrr with gravity and friction, the tests' robot), the tolerance two orders above.
ULPS = 400.0


def _cases():
    out = {name: load_description(name) for name in ROBOTS}
    for name in ROBOTS:
        out[f"{name}+gravity+friction"] = with_friction(dataclasses.replace(load_description(name), gravity=(0.0, -9.81)))
    out["test-3rrr-passive"] = parse_description(TEST_ROBOT)
    return out


CASES = _cases()


_FOUND: dict = {}


def _found(case):
    """The model and base parameters of a case, computed once per module."""
    if case not in _FOUND:
        model = build(CASES[case])
        _FOUND[case] = (model, base_parameters(model))
    return _FOUND[case]


@pytest.mark.parametrize("case", list(CASES))
def test_rank_and_base_regressor_at_other_states(case):
    model, bp = _found(case)
    rng = np.random.default_rng(77)                       # not the states the base parameters came from
    Ys = [np.asarray(model.regressor(X[:model.dof], X[model.dof:], rng.standard_normal(model.dof)))
          for X in random_states(model, rng, 3 * len(bp.names) // model.dof)]
    W = np.vstack(Ys)
    norms = np.linalg.norm(W, axis=0)
    scaled = W[:, norms > 0] / norms[norms > 0]
    assert np.linalg.matrix_rank(scaled) == bp.rank
    assert {bp.names[j] for j in np.nonzero(norms == 0)[0]} == set(bp.no_effect)
    for _ in range(3):
        theta = rng.standard_normal(len(bp.names))
        theta_b = bp.K @ theta
        for Y in Ys[:5]:
            ref = Y @ theta
            Yb = bp.base_regressor(Y)
            scale = np.max(np.abs(Yb) @ np.abs(theta_b) + np.abs(Y) @ np.abs(theta))
            assert np.max(np.abs(Yb @ theta_b - ref)) <= ULPS * EPS * scale
        # the comparison can fail: one coefficient of K off by 1e-6 is seen
        K = bp.K.copy()
        row, col = next((r, c) for r in range(bp.rank) for c in range(len(bp.names))
                        if K[r, c] != 0 and c != bp.columns[r])
        K[row, col] *= 1 + 1e-6
        errors = [np.max(np.abs(bp.base_regressor(Y) @ (K @ theta) - Y @ theta)) for Y in Ys[:5]]
        assert max(errors) > 1e3 * ULPS * EPS * np.max(np.abs(Ys[0]) @ np.abs(theta))
    # and the base regressor has full rank: no combination is redundant
    assert np.linalg.matrix_rank(np.vstack([bp.base_regressor(Y) for Y in Ys]) / norms[list(bp.columns)]) == bp.rank


def _terms(bp, name):
    return dict(next(b for b in bp.base if b.terms[0][0] == name).terms)


@pytest.mark.parametrize("case", ["fivebar", "platform-4rrr+gravity+friction", "test-3rrr-passive"])
def test_textbook_regroupings(case):
    model, bp = _found(case)
    desc = model.description
    for k in (a + 1 for a in desc.driven):
        terms = _terms(bp, f"Io_{k}p")
        assert abs(terms[f"Jm_{k}"] - 1.0) <= 1e-12
        assert abs(terms[f"m_{k}d"] - desc.arms[k - 1].proximal.length ** 2) <= 1e-12
    names = set(bp.no_effect)
    assert {f"m_{k}p" for k in range(1, len(desc.arms) + 1)} <= names
    vertical = any(desc.gravity)
    assert ("mx_1p" in names) is not vertical        # gravity's torque sees the proximal first moment
    # every parameter with an effect is in some combination
    used = {n for b in bp.base for n, _ in b.terms}
    assert used | names == set(parameter_names(desc))


def test_ordered_pivoted_qr_against_scipy():
    sla = pytest.importorskip("scipy.linalg")
    rng = np.random.default_rng(4)
    B = rng.standard_normal((40, 5))
    A = np.column_stack([B[:, 0], B[:, 0] * 2.0, B[:, 1:], B[:, 1] - B[:, 2], B[:, 3] * 0.5])   # rank 5 of 8
    R, order, r = ordered_pivoted_qr(A)
    assert r == 5 == np.linalg.matrix_rank(A)
    assert order[:r] == [0, 2, 3, 4, 5]                    # the first independent columns, in their order
    Rs = sla.qr(A[:, order[:r]], mode="r")[0][:r]
    assert np.allclose(np.abs(np.diag(R[:, :r])), np.abs(np.diag(Rs)), rtol=1e-13, atol=0)
    beta = np.linalg.solve(R[:, :r], R[:, r:])
    assert np.max(np.abs(A[:, order[:r]] @ beta - A[:, order[r:]])) <= 1e-13 * np.max(np.abs(A))


def test_an_unclear_rank_is_refused_in_one_line():
    rng = np.random.default_rng(2)
    U, _ = np.linalg.qr(rng.standard_normal((30, 4)))
    W = U @ np.diag([1.0, 0.5, 1e-3, 1e-9]) @ np.linalg.qr(rng.standard_normal((4, 4)))[0]
    table = [RegressorParameter(f"p{j}", "kg", 1.0, "") for j in range(4)]
    with pytest.raises(BaseParameterError) as info:
        from_regressor_matrix(W, table)
    assert "\n" not in str(info.value) and "not clear" in str(info.value)
    # a clean gap is accepted
    W[:, 3] = W[:, 0] + W[:, 1]
    assert from_regressor_matrix(W, table).rank == 3


def test_inspect_base_parameters_text_and_json():
    runner = CliRunner()
    result = runner.invoke(cli.main, ["inspect", "fivebar", "--base-parameters"])
    assert result.exit_code == 0, result.output
    assert "base parameters of fivebar: 11 of 23 parameters" in result.output
    assert "Io_1pR = Io_1p + 0.04 m_1d + Jm_1" in result.output
    result = runner.invoke(cli.main, ["inspect", "fivebar", "--base-parameters", "--json"])
    data = json.loads(result.output)
    assert data["robot"] == "fivebar" and data["rank"] == len(data["base"]) == 11
    for bad in (["--symbolic"], ["--at", "0,0.3"], ["--no-model"], ["--what", "mass_matrix"]):
        result = runner.invoke(cli.main, ["inspect", "fivebar", "--base-parameters", *bad])
        assert result.exit_code == 2 and "--base-parameters" in result.output, (bad, result.output)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_a_combination_that_cancels_is_reported_as_zero(seed):
    """platform-4rrr is symmetric: Io_2dR = Io_2d - Io_4d + 0.9 (mx - my)_platform cancels exactly, and
    its value is 0, not the rounding of the sum (a few 1e-17 kg m^2), whatever the random states."""
    model = _found("platform-4rrr")[0]
    bp = base_parameters(model, seed=seed)
    (b,) = [b for b in bp.base if b.name == "Io_2dR"]
    assert dict(b.terms)["Io_4d"] == pytest.approx(-1.0, abs=1e-12)
    assert b.value == 0.0
    assert all(abs(other.value) > 1e-6 for other in bp.base if other.name.startswith("Io_1p"))


# The chosen columns' condition number over seeds 0-7 is at most 507 (tests' robot and platform-4rrr
# with gravity and friction); the bound is ten times that.
CONDITION_BOUND = 5e3


@pytest.mark.parametrize("case", ["platform-4rrr", "platform-4rrr+gravity+friction", "test-3rrr-passive"])
def test_the_same_well_conditioned_set_at_every_seed(case):
    model, bp = _found(case)
    for seed in (1, 2, 3):
        other = base_parameters(model, seed=seed)
        assert other.columns == bp.columns and [b.name for b in other.base] == [b.name for b in bp.base]
        assert other.condition <= CONDITION_BOUND
    assert bp.condition <= CONDITION_BOUND and f"condition number of the chosen columns {bp.condition:.3g}" in \
        "\n".join(bp.lines(case))


def _nearly_dependent_pair(eps):
    """Columns a, a + eps b, b: rank 2 with clean singular values, but a and a + eps b nearly parallel."""
    rng = np.random.default_rng(9)
    a, b = np.linalg.qr(rng.standard_normal((30, 2)))[0].T
    return np.column_stack([a, a + eps * b, b]), [RegressorParameter(f"p{j}", "kg", 1.0, "") for j in range(3)]


def test_a_nearly_dependent_column_is_not_a_pivot():
    W, table = _nearly_dependent_pair(1e-3)
    _, order, r = ordered_pivoted_qr(W)
    assert r == 2 and order[:2] == [0, 2]                     # b, not a + 1e-3 b, joins a
    _, order_first, _ = ordered_pivoted_qr(W, pivot_share=1e-9)   # first in order: the ill-conditioned pair
    assert order_first[:2] == [0, 1]
    found = from_regressor_matrix(W, table)
    assert found.columns == (0, 2) and found.condition == pytest.approx(1.0, abs=1e-12)   # orthonormal a, b


def test_ill_conditioned_chosen_columns_are_refused(monkeypatch):
    W, table = _nearly_dependent_pair(1e-6)
    monkeypatch.setattr(base_module, "PIVOT_SHARE", 1e-9)        # plain first-in-order pivoting
    with pytest.raises(BaseParameterError, match=rf"ill conditioned \(condition number .* above {MAX_CONDITION:g}\)"):
        from_regressor_matrix(W, table)
