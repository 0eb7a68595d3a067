"""A ROS client in the test process, written against rclpy and the standard services only.

:class:`GraphClient` joins a test's domain with its own :class:`rclpy.Context` and calls the
standard parameter services of the nodes under test (``rcl_interfaces``), so a test checks
the node's behaviour with no tool of the project in between.
"""

from __future__ import annotations

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor

SERVICE_TIMEOUT = 30.0
"""s, backstop for a service to appear and answer."""


def parameter_value(value: object) -> ParameterValue:
    """The ``ParameterValue`` of a Python bool, int, float, str or list of str / float."""
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    if all(isinstance(v, str) for v in value):
        return ParameterValue(
            type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=list(value)
        )
    return ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[float(v) for v in value]
    )


class GraphClient:
    """One node of the test's own on ``domain_id``; use as a context manager."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("test_graph_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def __enter__(self) -> GraphClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def call(self, service_type, name: str, request):
        """Call service ``name`` and return its response (AssertionError when it never answers)."""
        client = self.node.create_client(service_type, name)
        try:
            assert client.wait_for_service(timeout_sec=SERVICE_TIMEOUT), f"{name} not available"
            future = client.call_async(request)
            self.executor.spin_until_future_complete(future, timeout_sec=SERVICE_TIMEOUT)
            assert future.done(), f"{name} did not answer in {SERVICE_TIMEOUT} s"
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_parameter(self, node: str, name: str, value: object) -> tuple[bool, str]:
        """``/node/set_parameters`` with one parameter: (successful, reason)."""
        request = SetParameters.Request(
            parameters=[Parameter(name=name, value=parameter_value(value))]
        )
        result = self.call(SetParameters, f"/{node}/set_parameters", request).results[0]
        return result.successful, result.reason

    def get_parameter(self, node: str, name: str) -> ParameterValue:
        """``/node/get_parameters`` of one name."""
        return self.call(
            GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=[name])
        ).values[0]
