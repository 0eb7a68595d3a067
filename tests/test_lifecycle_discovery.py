"""`auv lifecycle`'s discovery offline, on a stand-in graph whose service list flickers."""

from __future__ import annotations

import argparse

from auv_bringup.tools import lifecycle

GET_STATE = ("/depth_autopilot/get_state", ["lifecycle_msgs/srv/GetState"])


class FlickeringGraph:
    """A node whose graph lists the lifecycle node's services on the 2nd and 3rd reads only."""

    def __init__(self) -> None:
        self.reads = 0

    def get_service_names_and_types(self) -> list[tuple[str, list[str]]]:
        self.reads += 1
        return [GET_STATE] if self.reads in (2, 3) else []


def test_a_listing_keeps_a_node_the_graph_reported_once():
    """With no node named, the listing is every lifecycle node seen before it settled (0.5 s
    after the first): r67's `auv lifecycle get` printed nothing after seeing the node."""
    graph = FlickeringGraph()
    args = argparse.Namespace(timeout=5.0, include_hidden_nodes=False)
    assert lifecycle._discover(graph, args, None) == ["/depth_autopilot"]
    assert graph.reads > 3  # it read the graph again, empty, after the node was seen
