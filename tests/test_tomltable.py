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


def reason_of(read, data, path="top"):
    t = TomlTable("f.toml", path, data, error=OtherError)
    with pytest.raises(OtherError) as info:
        read(t)
    assert str(info.value) == f"f.toml: {info.value.key}: {info.value.reason}"
    return info.value.key, info.value.reason


def test_expect_reports_unknown_keys_before_missing_ones():
    # 'lenght' is unknown and 'length' is missing: the misspelling is the cause, so it is named
    assert reason_of(lambda t: t.expect(required=("length", "mass"), optional=("com",)),
                     {"mass": 1.0, "lenght": 0.2}) == \
        ("top.lenght", "unknown key (did you mean 'length'?); expected one of: length, mass, com")
    # no key close to it: no hint, still the list
    assert reason_of(lambda t: t.expect(required=("length",)), {"length": 1, "colour": 2}) == \
        ("top.colour", "unknown key; expected one of: length")
    # both required keys missing and one unknown: still the unknown one
    assert reason_of(lambda t: t.expect(required=("length", "mass")), {"com": 1}, path="") == \
        ("com", "unknown key; expected one of: length, mass")
    # nothing unknown: the first missing required key
    assert reason_of(lambda t: t.expect(required=("length", "mass")), {"length": 1}) == \
        ("top.mass", "required key is missing")


def test_expect_refuses_keys_with_their_reason_and_done_checks_every_declared_key_was_read():
    assert reason_of(lambda t: t.expect(required=("mass",), refused={"com": "only for dof = 3"}),
                     {"mass": 1, "com": [0, 0]}) == ("top.com", "only for dof = 3")
    t = TomlTable("f.toml", "", {"mass": 1, "com": 2}, error=OtherError)
    t.expect(required=("mass",), optional=("com",))
    assert t.number("mass") == 1.0
    with pytest.raises(OtherError, match=r"^f.toml: com: accepted by expect\(\) but never read"):
        t.done()
    t.raw("com")
    t.done()


def test_done_hints_from_the_keys_the_reader_asked_for():
    def read(t):
        t.number("lambda", default=0.0)     # optional and absent: still a key the table takes
        t.integer("N")
        t.done()
    # case is ignored for the hint, the list is in the order the reader asked
    assert reason_of(read, {"N": 3, "Lambda": 0.1, "colour": 1}) == \
        ("top.Lambda", "unknown key (did you mean 'lambda'?); expected one of: lambda, N; also unknown: colour")


def test_missing_key_asks_about_a_close_unread_key_only():
    assert reason_of(lambda t: t.number("lambda"), {"lamda": 0.1}) == \
        ("top.lambda", "required key is missing (is 'lamda' a misspelling of it?)")
    # a key already read is a valid key, and a mere two-letter neighbour is not close enough
    assert reason_of(lambda t: (t.integer("Nu"), t.integer("N")), {"Nu": 3}) == ("top.N", "required key is missing")
    assert reason_of(lambda t: t.integer("N"), {"Nu": 3}) == ("top.N", "required key is missing")


def test_entries_of_arrays_are_named_by_their_own_key():
    assert reason_of(lambda t: t.vector("v", 2, scalar=False), {"v": [1, "x"]}) == \
        ("top.v[1]", "expected a number, got a string ('x')")
    assert reason_of(lambda t: t.vector("v", 2), {"v": [-math.inf, 1]}) == \
        ("top.v[0]", "expected a finite number, got -inf")
    assert reason_of(lambda t: t.vector("v", 2, nonnegative=True), {"v": [1, -2]}) == \
        ("top.v[1]", "expected a number >= 0, got -2")
    assert reason_of(lambda t: t.vector("v", 2, scalar=False, what=" (x, y)"), {"v": 1.5}) == \
        ("top.v", "expected an array of 2 numbers (x, y), got a float (1.5)")
    assert reason_of(lambda t: t.matrix("m"), {"m": [[1, 2], [3, math.nan]]}) == \
        ("top.m[1][1]", "expected a finite number, got nan")
    assert reason_of(lambda t: t.matrix("m"), {"m": [[1, True]]}) == \
        ("top.m[0][1]", "expected a number, got a boolean (true)")
    assert reason_of(lambda t: t.number("a"), {"a": 10 ** 400})[1].startswith("number too large for a float")


def test_keys_that_are_not_bare_are_quoted_and_arrays_of_tables_may_count_from_one():
    t = TomlTable("f.toml", "drives", {"re 25": {"k": 1}, 'say "hi"': {}})
    assert t.table("re 25").key("k") == 'drives."re 25".k'
    assert t.key('say "hi"') == r'drives."say \"hi\""'
    arms = TomlTable("f.toml", "", {"arm": [{}, {}]}).tables("arm", start=1)
    assert [a.path for a in arms] == ["arm[1]", "arm[2]"]


@pytest.mark.parametrize("value, name", [(True, "a boolean (true)"), (3, "an integer (3)"), (0.25, "a float (0.25)"),
                                         ("x", "a string ('x')"), ([1], "an array"), ({}, "a table")])
def test_typename_names_the_toml_type_and_a_scalar_value(value, name):
    from modelgen.tomltable import typename

    assert typename(value) == name
