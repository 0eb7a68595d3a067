"""`auv param` round trips against the stand-in parameter node (any rclpy node would do).

Independent commands run concurrently: each one mostly waits for discovery.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import ProcessGroup  # noqa: E402
from standin_nodes import tools_ros_env, auv_many, start_standin  # noqa: E402


@pytest.fixture(scope="module")
def node_env():
    env = tools_ros_env()
    group = ProcessGroup()
    try:
        start_standin(group, env, "params")
        yield env
    finally:
        group.stop_all()


def test_list_get_set_round_trips(node_env):
    listed, kp, count, mode, enabled, describe = auv_many(
        node_env, ("param", "list", "param_standin"), ("param", "get", "/param_standin", "kp"),
        ("param", "get", "param_standin", "count"), ("param", "get", "param_standin", "mode"),
        ("param", "get", "param_standin", "enabled"), ("param", "describe", "param_standin", "kp"))
    assert listed.returncode == 0, listed.stderr
    names = [line.strip() for line in listed.stdout.splitlines()]
    assert {"kp", "count", "mode", "enabled", "use_sim_time"} <= set(names)
    assert all(line.startswith("  ") for line in listed.stdout.splitlines())
    assert (kp.returncode, kp.stdout.strip()) == (0, "Double value is: 0.4"), kp.stderr
    assert count.stdout.strip() == "Integer value is: 3"
    assert mode.stdout.strip() == "String value is: pd"
    assert enabled.stdout.strip() == "Boolean value is: True"
    assert "Type: double" in describe.stdout and "Min value: 0.0" in describe.stdout
    assert "Max value: 1.0" in describe.stdout

    set_kp, out_of_range, vetoed, set_count, set_enabled = auv_many(
        node_env, ("param", "set", "param_standin", "kp", "1"),  # an int typed for a double
        ("param", "set", "param_standin", "kp", "2.5"),  # outside the floating_point_range
        ("param", "set", "param_standin", "mode", "bangbang"),  # vetoed by the on-set callback
        ("param", "set", "param_standin", "count", "7"),
        ("param", "set", "param_standin", "enabled", "false"))
    assert (set_kp.returncode, set_kp.stdout.strip()) == (0, "Set parameter successful"), set_kp.stderr
    assert out_of_range.returncode == 1
    assert "Setting parameter failed:" in out_of_range.stderr and "out of range" in out_of_range.stderr
    assert vetoed.returncode == 1
    assert "Setting parameter failed: mode must be one of pd, lqr, smc" in vetoed.stderr
    assert set_count.returncode == 0 and set_enabled.returncode == 0

    kp, count, mode, enabled = auv_many(
        node_env, ("param", "get", "param_standin", "kp"), ("param", "get", "param_standin", "count"),
        ("param", "get", "param_standin", "mode"), ("param", "get", "param_standin", "enabled"))
    assert kp.stdout.strip() == "Double value is: 1.0"
    assert count.stdout.strip() == "Integer value is: 7"
    assert mode.stdout.strip() == "String value is: pd"  # the rejected value was not applied
    assert enabled.stdout.strip() == "Boolean value is: False"


def test_unknown_node_and_parameter(node_env):
    t0 = time.monotonic()
    no_node, no_param = auv_many(node_env, ("param", "get", "/no_such_node", "kp", "--timeout", "2"),
                                 ("param", "get", "param_standin", "no_such_param"))
    assert no_node.returncode == 1 and "node '/no_such_node' not found" in no_node.stderr
    assert time.monotonic() - t0 < 8.0
    assert no_param.returncode == 1 and "Parameter not set." in no_param.stdout


def test_parameter_value_parsing_without_ros():
    from rcl_interfaces.msg import ParameterType

    from auv_bringup.tools.param import parameter_value, value_of
    assert parameter_value("3").type == ParameterType.PARAMETER_INTEGER
    pv = parameter_value("3", ParameterType.PARAMETER_DOUBLE)
    assert pv.type == ParameterType.PARAMETER_DOUBLE and pv.double_value == 3.0
    assert value_of(parameter_value("[1, 2]", ParameterType.PARAMETER_DOUBLE_ARRAY)) == [1.0, 2.0]
    assert value_of(parameter_value("true")) is True
    assert value_of(parameter_value("hello")) == "hello"
    assert value_of(parameter_value("[a, b]")) == ["a", "b"]
