"""The one ``main`` of every node of this package: init, construct, run, shut down."""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException


def run_node(name: str, make: Callable, argv: list[str] | None,
             errors: tuple[type[BaseException], ...] = (ValueError,),
             run: Callable | None = None) -> int:
    """Construct a node with ``make()``; a configuration error (``errors`` or a rejected
    parameter value) prints ``name: error: ...`` and returns 2. Then ``run(node)`` (default:
    spin) until it returns, Ctrl-C or shutdown; returns 0."""
    rclpy.init(args=argv)
    try:
        node = make()
    except (*errors, InvalidParameterValueException) as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        (run or rclpy.spin)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
