"""How the test stand-ins stop: SIGINT/SIGTERM set a flag, and they spin in bounded steps.

A KeyboardInterrupt raised while rclpy converts a message comes out of its C++ as a
RuntimeError (seen at the end of a two-host run), so no stand-in lets SIGINT raise.
Plain rclpy, nothing of ``src/``.
"""

from __future__ import annotations

import signal
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (installed after ``rclpy.init``, replacing its handler)."""
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop


def spin_until_stopped(node: Node, stop: threading.Event) -> None:
    """Spin ``node`` until ``stop`` is set or the context shuts down."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
