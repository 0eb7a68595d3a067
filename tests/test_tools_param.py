"""`auv param` round trips against the stand-in parameter node (any rclpy node would do).

Independent commands run concurrently: each one mostly waits for discovery.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import ProcessGroup  # noqa: E402
from rcl_interfaces.msg import ParameterType
from standin_nodes import auv_many, start, start_standin, tools_ros_env  # noqa: E402

from auv_bringup.graph_config import node_parameters
from auv_bringup.tools.param import parameter_file_text, parameter_value, value_of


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
        node_env,
        ("param", "list", "param_standin"),
        ("param", "get", "/param_standin", "kp"),
        ("param", "get", "param_standin", "count"),
        ("param", "get", "param_standin", "mode"),
        ("param", "get", "param_standin", "enabled"),
        ("param", "describe", "param_standin", "kp"),
    )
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
        node_env,
        ("param", "set", "param_standin", "kp", "1"),  # an int typed for a double
        ("param", "set", "param_standin", "kp", "2.5"),  # outside the floating_point_range
        ("param", "set", "param_standin", "mode", "bangbang"),  # vetoed by the on-set callback
        ("param", "set", "param_standin", "count", "7"),
        ("param", "set", "param_standin", "enabled", "false"),
    )
    assert (set_kp.returncode, set_kp.stdout.strip()) == (0, "Set parameter successful"), (
        set_kp.stderr
    )
    assert out_of_range.returncode == 1
    assert (
        "Setting parameter failed:" in out_of_range.stderr
        and "out of range" in out_of_range.stderr
    )
    assert vetoed.returncode == 1
    assert "Setting parameter failed: mode must be one of pd, lqr, smc" in vetoed.stderr
    assert set_count.returncode == 0 and set_enabled.returncode == 0

    kp, count, mode, enabled = auv_many(
        node_env,
        ("param", "get", "param_standin", "kp"),
        ("param", "get", "param_standin", "count"),
        ("param", "get", "param_standin", "mode"),
        ("param", "get", "param_standin", "enabled"),
    )
    assert kp.stdout.strip() == "Double value is: 1.0"
    assert count.stdout.strip() == "Integer value is: 7"
    assert mode.stdout.strip() == "String value is: pd"  # the rejected value was not applied
    assert enabled.stdout.strip() == "Boolean value is: False"


def test_unknown_node_and_parameter(node_env):
    """Each error names the node and the parameter (rclpy's own reason for a set of an
    undeclared parameter lists none: ``Invalid access to undeclared parameter(s): []``)."""
    (
        no_node,
        set_no_node,
        describe_no_node,
        dump_no_node,
        no_param,
        set_no_param,
        describe_no_param,
    ) = auv_many(
        node_env,
        ("param", "get", "/no_such_node", "kp", "--timeout", "2"),
        ("param", "set", "no_such_node", "kp", "1", "--timeout", "2"),
        ("param", "describe", "no_such_node", "kp", "--timeout", "2"),
        ("param", "dump", "no_such_node", "--timeout", "2"),
        ("param", "get", "param_standin", "no_such_param"),
        ("param", "set", "param_standin", "no_such_param", "1"),
        ("param", "describe", "param_standin", "no_such_param"),
    )
    assert no_node.returncode == 1 and "node '/no_such_node' not found" in no_node.stderr
    for r in (set_no_node, describe_no_node, dump_no_node):
        assert r.returncode == 1 and "node '/no_such_node' not found" in r.stderr, r.stderr
    # each gives up after its --timeout of 2 s: later than the failures that found the node
    # (the same start-up, under the same load), and not much later
    found = max(r.elapsed for r in (no_param, set_no_param, describe_no_param))
    for r in (no_node, set_no_node, describe_no_node, dump_no_node):
        assert 2.0 <= r.elapsed <= found + 2.0 + 2.0, (r.elapsed, found)
    for verb, r in (("get", no_param), ("set", set_no_param), ("describe", describe_no_param)):
        assert r.returncode == 1, (verb, r.stdout, r.stderr)
        assert r.stderr.strip() == (
            f"auv param {verb}: node '/param_standin' has no parameter "
            f"'no_such_param' (list them with: auv param list /param_standin)"
        )
        assert r.stdout == "", (verb, r.stdout)


DUMP_NODE = """
import rclpy
from rclpy.executors import ExternalShutdownException
rclpy.init()  # reads --ros-args from sys.argv: -p and --params-file
node = rclpy.create_node("dump_standin")
for name, value in [("kp", 0.4), ("count", 3), ("mode", "pd"), ("enabled", True), ("gains", [1.0, 2.0]),
                    ("ids", [1, 2]), ("flags", [True, False]), ("names", ["a", "b"]),
                    ("limits.depth.max", 100.0), ("label", "0.5"), ("empty", "x"), ("tiny", 1.0)]:
    node.declare_parameter(name, value)
print("dump standin ready", flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
"""

DUMPED = """/dump_standin:
  ros__parameters:
    count: 5
    empty: ''
    enabled: false
    flags:
    - false
    - true
    gains:
    - 3.5
    - -4.0
    ids:
    - 7
    kp: 0.7
    label: 'true'
    limits:
      depth:
        max: 50.0
    mode: smc
    names:
    - x
    - '1'
    - ''
    start_type_description_service: true
    tiny: -1.5e-12
    use_sim_time: false
"""


def test_dump_is_a_parameter_file_a_node_accepts(processes, tmp_path):
    """``param dump``: ros2's layout on stdout; the file (--output) reads back through the
    project's own loader and, given to a second node with --params-file, restores every value
    and type (quoted strings that read as other types, nested dotted names, arrays)."""

    first, second = tools_ros_env(), tools_ros_env()
    assert first["ROS_DOMAIN_ID"] != second["ROS_DOMAIN_ID"]
    overrides = [
        "-p",
        "kp:=0.7",
        "-p",
        "count:=5",
        "-p",
        "mode:=smc",
        "-p",
        "enabled:=false",
        "-p",
        "gains:=[3.5, -4.0]",
        "-p",
        "ids:=[7]",
        "-p",
        "flags:=[false, true]",
        "-p",
        "names:=[x, '1', '']",
        "-p",
        "limits.depth.max:=50.0",
        "-p",
        "label:='true'",
        "-p",
        "empty:=''",
        "-p",
        "tiny:=-1.5e-12",
    ]
    start(processes, first, sys.executable, "-c", DUMP_NODE, "--ros-args", *overrides)[1].wait_for(
        "dump standin ready"
    )
    path = tmp_path / "dump_standin.yaml"
    printed, written = auv_many(
        first,
        ("param", "dump", "dump_standin"),
        ("param", "dump", "/dump_standin", "--output", str(path)),
    )
    assert printed.returncode == 0, printed.stderr
    assert printed.stdout == DUMPED + "\n"  # ros2 prints yaml.dump's text: a blank line after
    assert written.returncode == 0, written.stderr
    assert written.stdout == "" and path.read_text() == DUMPED
    assert node_parameters(path, "dump_standin") == {
        "count": 5,
        "empty": "",
        "enabled": False,
        "flags": [False, True],
        "gains": [3.5, -4.0],
        "ids": [7],
        "kp": 0.7,
        "label": "true",
        "limits": {"depth": {"max": 50.0}},
        "mode": "smc",
        "names": ["x", "1", ""],
        "start_type_description_service": True,
        "tiny": -1.5e-12,
        "use_sim_time": False,
    }

    start(
        processes,
        second,
        sys.executable,
        "-c",
        DUMP_NODE,
        "--ros-args",
        "--params-file",
        str(path),
    )[1].wait_for("dump standin ready")
    again, kp, label, names, depth_max = auv_many(
        second,
        ("param", "dump", "dump_standin"),
        ("param", "get", "dump_standin", "kp"),
        ("param", "get", "dump_standin", "label"),
        ("param", "get", "dump_standin", "names"),
        ("param", "get", "dump_standin", "limits.depth.max"),
    )
    assert again.returncode == 0, again.stderr
    assert again.stdout == printed.stdout
    assert kp.stdout.strip() == "Double value is: 0.7"
    assert label.stdout.strip() == "String value is: true"
    assert names.stdout.strip() == "String values are: ['x', '1', '']"
    assert depth_max.stdout.strip() == "Double value is: 50.0"


def test_parameter_file_text_without_ros():
    assert parameter_file_text("/n", {"b": 1, "a.x": "on", "a.y": [1.0]}) == (
        "/n:\n  ros__parameters:\n    a:\n      x: 'on'\n      y:\n      - 1.0\n    b: 1\n"
    )
    with pytest.raises(ValueError, match="'a' and 'a.b' cannot both"):
        parameter_file_text("/n", {"a": 1, "a.b": 2})


def test_parameter_value_parsing_without_ros():
    assert parameter_value("3").type == ParameterType.PARAMETER_INTEGER
    pv = parameter_value("3", ParameterType.PARAMETER_DOUBLE)
    assert pv.type == ParameterType.PARAMETER_DOUBLE and pv.double_value == 3.0
    assert value_of(parameter_value("[1, 2]", ParameterType.PARAMETER_DOUBLE_ARRAY)) == [1.0, 2.0]
    assert value_of(parameter_value("true")) is True
    assert value_of(parameter_value("hello")) == "hello"
    assert value_of(parameter_value("[a, b]")) == ["a", "b"]
