"""The one ``main`` of every node of this package: help, init, construct, run, shut down.

Shutdown (README "Stopping a node"): SIGINT (Ctrl-C, also to a whole process group as
``ros2 run`` and ``ros2 launch`` send it) and SIGTERM only set a stop request. The node's loop
sees it within ``POLL`` seconds, then the node is destroyed and ROS shut down in that order, so
no publish, wait set or service meets a context that is already gone; the process exits 0
without a traceback. A signal during start-up (imports, numba warm-up, construction) exits 0
as well.
"""

from __future__ import annotations

import gc
import math
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from adhesion_sensor.core.checks import checked_number
from adhesion_sensor.nodes import stopping

POLL = 0.1            # [s] longest the run loop waits before it looks at a stop request


@dataclass(frozen=True)
class NodeParam:
    """One declared parameter of a node: name, default (its type is the parameter's type),
    description with unit, optional range."""

    name: str
    default: object
    description: str
    low: float | None = None
    high: float | None = None

    def descriptor(self, read_only: bool = False) -> ParameterDescriptor:
        """Floats take integers too (``-p publish_rate:=1000``): dynamic typing, checked by
        ``check``."""
        d = ParameterDescriptor(description=self.description, read_only=read_only,
                                dynamic_typing=isinstance(self.default, float))
        if self.low is not None and isinstance(self.default, int):
            d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high),
                                            step=1)]
        elif self.low is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(self.low),
                                                         to_value=float(self.high))]
        return d

    def check(self, value: object) -> object:
        """The value in the parameter's type; ValueError naming the parameter if it is not."""
        if isinstance(self.default, float):
            value = checked_number(self.name, value)
            if self.low is not None and not self.low <= value <= self.high:
                raise ValueError(f"{self.name}={value} is outside its range "
                                 f"[{self.low}, {self.high}]")
        return value


def declare(node, params: Iterable[NodeParam], read_only: bool = False) -> dict:
    """Declare ``params`` on ``node``; returns their checked values (overrides applied).
    ``read_only``: the node reads them once at start-up, so ``ros2 param set`` is refused
    rather than silently ignored."""
    values = {}
    for p in params:
        node.declare_parameter(p.name, p.default, p.descriptor(read_only))
        values[p.name] = p.check(node.get_parameter(p.name).value)
    return values


def usage(executable: str, summary: str, params: Iterable, example: str) -> str:
    """``--help`` text: usage, the parameters (anything with name, default, description and
    optional low/high) and an example."""
    lines = [f"usage: {executable} [--ros-args -p NAME:=VALUE ... | --params-file FILE]",
             "", summary, "", "parameters (ROS 2, -p NAME:=VALUE or a params file):"]
    for p in params:
        default = "(required)" if getattr(p, "required", False) else repr(p.default)
        rng = f" [{p.low:g}, {p.high:g}]" if getattr(p, "low", None) is not None else ""
        lines.append(f"  {p.name} = {default}{rng}")
        lines.append(f"      {p.description}")
    lines += ["", "Stops on Ctrl-C (SIGINT) or SIGTERM and exits 0.", "", "example:",
              f"  {example}"]
    return "\n".join(lines)


def wants_help(argv: list[str]) -> bool:
    """``-h``/``--help`` among the arguments before ``--ros-args``."""
    user = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    return any(a in ("-h", "--help") for a in user)


def run_node(name: str, make: Callable, argv: list[str] | None,
             errors: tuple[type[BaseException], ...] = (ValueError,),
             run: Callable | None = None, help_text: str | None = None) -> int:
    """Construct a node with ``make()`` and run it until it is done or asked to stop.

    ``--help``: prints ``help_text``, returns 0. A configuration error (``errors`` or a
    rejected parameter value) prints ``name: error: ...`` and returns 2. Otherwise
    ``run(node, executor, stop)`` (default: serve the node's callbacks until ``stop``, the
    ``stopping.STOP`` event set by SIGINT/SIGTERM); returns 0, also when the stop came during
    start-up.
    """
    argv = list(sys.argv if argv is None else argv)
    if help_text is not None and wants_help(argv):
        try:
            print(help_text, flush=True)
        except BrokenPipeError:       # ``--help | head``
            sys.stdout = None
        return 0
    stop = stopping.install()         # already installed by the entry point: the same event
    if stop.is_set():                 # a signal during start-up
        return 0
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = make()
    except (*errors, InvalidParameterValueException, InvalidParameterTypeException) as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    # what was loaded so far (rclpy, numba, numpy, the node) lives as long as the process:
    # keep it out of the garbage collector's full passes, which otherwise stall callbacks
    gc.freeze()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if run is None:
            serve_until(executor, stop)
        else:
            run(node, executor, stop)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def take_queued(subscription, msg_type):
    """The next message already queued on ``subscription``, taken without a round through
    the executor, or None when none is queued or this rclpy lacks the call (then the executor
    delivers every message as usual). The one place that uses rclpy's internal
    ``Subscription.handle.take_message`` (rclpy 7, Jazzy)."""
    handle = getattr(subscription, "handle", None)
    if handle is None or not hasattr(handle, "take_message"):
        return None
    with handle:
        taken = handle.take_message(msg_type, subscription.raw)
    return None if taken is None else taken[0]


def serve_until(executor: SingleThreadedExecutor, stop: threading.Event,
                due: float = math.inf, clock: Callable[[], float] = time.monotonic) -> None:
    """Serve callbacks until ``stop`` is set or ``clock()`` reaches ``due`` [s], looking at
    ``stop`` at least every POLL seconds."""
    while not stop.is_set():
        remaining = due - clock()
        if remaining <= 0:
            return
        executor.spin_once(timeout_sec=min(remaining, POLL))
