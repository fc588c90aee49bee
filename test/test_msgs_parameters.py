"""Parameter specs: validation, declaration with descriptors, live refusal with the reason."""
from __future__ import annotations

import math

import pytest
import rclpy
from rclpy.parameter import Parameter

from hammer_msgs_py import ContractError
from hammer_msgs_py.parameters import ParamSpec, declare

SPECS = (
    ParamSpec("gain", 1.0, "a gain", "1", min=0.0, max=10.0),
    ParamSpec("mode", "pid", "controller mode", choices=("tc", "pid")),
    ParamSpec("count", 3, "a count", min=1, max=5),
    ParamSpec("fixed", 2.0, "read-only value", "m", read_only=True),
    ParamSpec("table", [0.0, 1.0], "monotonic table", "V",
              check=lambda v: None if all(a < b for a, b in zip(v, v[1:])) else "not increasing"),
)


@pytest.mark.parametrize("spec, value, fragment", [
    (SPECS[0], math.nan, "finite"),
    (SPECS[0], math.inf, "finite"),
    (SPECS[0], -1.0, "minimum"),
    (SPECS[0], 11.0, "maximum"),
    (SPECS[0], "x", "float"),
    (SPECS[1], "fuzzy", "one of"),
    (SPECS[2], 2.5, "int"),
    (SPECS[2], True, "int"),
    (SPECS[4], [1.0, 0.5], "not increasing"),
])
def test_spec_refuses_with_reason(spec, value, fragment):
    with pytest.raises(ContractError) as err:
        spec.validate(value)
    assert err.value.field == spec.name and fragment in str(err.value)


def test_int_accepted_for_float():
    assert SPECS[0].validate(3) == 3.0


def test_declared_parameters_refuse_live_changes_with_reason(ros_context):
    node = rclpy.create_node("param_test", context=ros_context)
    try:
        changes = []
        values = declare(node, SPECS, on_change=lambda new: changes.append(new) or None)
        assert values == {"gain": 1.0, "mode": "pid", "count": 3, "fixed": 2.0, "table": [0.0, 1.0]}
        ok = node.set_parameters([Parameter("gain", value=2.5)])[0]
        assert ok.successful and changes == [{"gain": 2.5}]
        bad = node.set_parameters([Parameter("gain", value=float("nan"))])[0]
        assert not bad.successful and "finite" in bad.reason
        bad = node.set_parameters([Parameter("mode", value="bogus")])[0]
        assert not bad.successful and "one of" in bad.reason
        ro = node.set_parameters([Parameter("fixed", value=3.0)])[0]
        assert not ro.successful
        assert node.get_parameter("gain").value == 2.5 and node.get_parameter("mode").value == "pid"
        assert node.parameter_refusals["refused"] == 2
    finally:
        node.destroy_node()


def test_bad_startup_override_refused(ros_context):
    node = rclpy.create_node("param_test2", context=ros_context,
                             parameter_overrides=[Parameter("gain", value=50.0)])
    try:
        with pytest.raises(ContractError, match="gain"):
            declare(node, SPECS)
    finally:
        node.destroy_node()


def test_defaults_are_the_specs_defaults_by_name():
    from hammer_msgs_py.parameters import defaults

    specs = (ParamSpec("a_s", 0.5, "a"), ParamSpec("b", "x", "b"))
    assert defaults(specs) == {"a_s": 0.5, "b": "x"}
