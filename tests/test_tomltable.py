"""The shared TOML table reader: typed reads, messages naming file, key and reason, unknown keys."""

import math

import numpy as np
import pytest

from controllers.experiments import lti_scenario as scenario
from controllers.experiments import mapc_scenario as mapc_experiments
from controllers.experiments import robot_scenario as robot_experiment
from modelgen.tomltable import REQUIRED, ScenarioError, TomlTable


class OtherError(ScenarioError):
    pass


def test_scenario_error_is_the_one_of_the_scenario_module():
    assert scenario.ScenarioError is ScenarioError
    assert issubclass(mapc_experiments.ExperimentError, ScenarioError)
    assert issubclass(robot_experiment.RobotExperimentError, ScenarioError)


def test_typed_reads_and_defaults():
    t = TomlTable("f.toml", "", {"s": "a", "b": True, "i": 3, "x": 2, "v": [1, 2], "m": [[1, 0], [0, 1]],
                                 "n": [0.5, 1], "l": ["p", "q"], "sub": {"k": 1}, "arr": [{"k": 1}, {"k": 2}]})
    assert t.string("s", choices=("a", "b")) == "a"
    assert t.boolean("b") is True
    assert t.integer("i", minimum=0) == 3
    assert t.number("x", positive=True) == 2.0 and isinstance(t.number("x"), float)
    np.testing.assert_array_equal(t.vector("v", 2), [1.0, 2.0])
    np.testing.assert_array_equal(t.matrix("m", rows=2, cols=2), np.eye(2))
    assert t.numbers("n", length=2) == [0.5, 1.0]
    assert t.strings("l") == ["p", "q"]
    assert t.table("sub").integer("k") == 1 and t.table("sub").key("k") == "sub.k"
    assert [a.key("k") for a in t.tables("arr")] == ["arr[0].k", "arr[1].k"]
    t.done()
    assert t.integer("none", None) is None and t.number("none", None) is None and t.numbers("none", None) is None
    assert t.table("none", default=None) is None and t.tables("none", required=False) == []
    np.testing.assert_array_equal(t.vector("none", 3, default=0.5), [0.5, 0.5, 0.5])
    assert t.raw("none", 7) == 7 and t.string("none2", "z") == "z"


@pytest.mark.parametrize("data, read, key, reason", [
    ({}, lambda t: t.raw("a", REQUIRED), "top.a", "required key is missing"),
    ({"a": "x"}, lambda t: t.integer("a"), "top.a", "expected an integer, got a string ('x')"),
    ({"a": 2.0}, lambda t: t.integer("a"), "top.a", "expected an integer"),
    ({"a": 0}, lambda t: t.integer("a", minimum=1), "top.a", "expected an integer >= 1, got 0"),
    ({"a": True}, lambda t: t.number("a"), "top.a", "expected a number, got a boolean (true)"),
    ({"a": math.inf}, lambda t: t.number("a"), "top.a", "expected a finite number"),
    ({"a": 0}, lambda t: t.number("a", positive=True), "top.a", "expected a number > 0, got 0"),
    ({"a": -1}, lambda t: t.number("a", nonnegative=True), "top.a", "expected a number >= 0"),
    ({"a": 0.5}, lambda t: t.number("a", minimum=1.0), "top.a", "expected a number >= 1, got 0.5"),
    ({"a": 1}, lambda t: t.string("a"), "top.a", "expected a string"),
    ({"a": "c"}, lambda t: t.string("a", choices=("x", "y")), "top.a", "expected one of 'x', 'y', got 'c'"),
    ({"a": 1}, lambda t: t.boolean("a"), "top.a", "expected true or false"),
    ({"a": 1}, lambda t: t.table("a"), "top.a", "expected a table"),
    ({"a": 1}, lambda t: t.tables("a"), "top.a", "expected an array of tables ([[top.a]] sections), got an integer"),
    ({"a": [{}, 1]}, lambda t: t.tables("a"), "top.a[1]", "expected a table (one [[top.a]] section), got an integer"),
    ({"a": [1]}, lambda t: t.tables("a", start=1), "top.a[1]", "expected a table"),
    ({"a": []}, lambda t: t.tables("a"), "top.a", "expected at least one entry"),
    ({"a": [1, 2]}, lambda t: t.vector("a", 3), "top.a", "expected 3 entries"),
    ({"a": [[1], [1, 2]]}, lambda t: t.matrix("a"), "top.a", "expected rows of one, non-zero length"),
    ({"a": [1, "x"]}, lambda t: t.numbers("a"), "top.a", "expected a non-empty array of finite numbers"),
    ({"a": [1]}, lambda t: t.strings("a"), "top.a", "expected an array of strings"),
    ({"a": 1, "b": 2}, lambda t: t.done(), "top.a", "unknown key; also unknown: b"),
])
def test_errors_name_file_key_and_reason(data, read, key, reason):
    t = TomlTable("f.toml", "top", data, error=OtherError)
    with pytest.raises(OtherError) as info:
        read(t)
    assert info.value.file == "f.toml" and info.value.key == key and reason in info.value.reason
    assert str(info.value).startswith(f"f.toml: {key}: ")


def test_sub_tables_raise_the_same_class_and_not_a_table_is_an_error():
    t = TomlTable("f.toml", "", {"sub": {"arr": [{"x": 1}]}}, error=OtherError)
    with pytest.raises(OtherError, match=r"^f.toml: sub.arr\[0\].x: unknown key$"):
        t.table("sub").tables("arr")[0].done()
    with pytest.raises(ScenarioError, match=r"^f.toml: \(top level\): expected a table, got an array$"):
        TomlTable("f.toml", "", [])
