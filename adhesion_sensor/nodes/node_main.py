"""The one ``main`` of every node of this package: help, init, construct, run, shut down.

Shutdown (docs/nodes.md): SIGINT (Ctrl-C, also to a whole process group as ``ros2 run`` and
``ros2 launch`` send it) and SIGTERM only set a stop request. The node's loop sees it within
``POLL`` seconds, then the node is destroyed and ROS shut down in that order, so no publish,
wait set or service meets a context that is already gone; the process exits 0 without a
traceback. A signal during start-up (imports, numba warm-up, construction) exits 0 as well.
"""

from __future__ import annotations

import copy
import functools
import gc
import importlib.metadata
import math
import os
import sys
import threading
import time
from array import array
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, qos_profile_sensor_data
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


def spec_descriptor(spec) -> ParameterDescriptor:
    """The declaration of one ``parameters.SPECS`` entry. Numbers are dynamically typed (ROS
    users write integers for floats, axle_load:=25000; the node stores them as floats) with
    the range ``parameters.validate_value`` checks, so ``param describe`` states the real
    bounds; ``lock_parameters`` is read-only."""
    if spec.name == "joints" or isinstance(spec.default, str):
        return ParameterDescriptor(description=spec.description)
    if isinstance(spec.default, list):     # numbers per joint: integers or floats
        return ParameterDescriptor(description=spec.description, dynamic_typing=True)
    if isinstance(spec.default, bool):
        return ParameterDescriptor(description=spec.description, read_only=True)
    d = ParameterDescriptor(description=spec.description, dynamic_typing=True)
    if spec.low is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                     to_value=float(spec.high))]
    return d


def spec_declared_value(spec):
    """What a SPECS entry is declared with before overrides: a type for the joints, nothing
    for a required number (unset until given) or a list of numbers (unset: empty), else its
    default."""
    if spec.name == "joints":
        return Parameter.Type.STRING_ARRAY
    if spec.required or isinstance(spec.default, list):
        return None
    return float(spec.default) if isinstance(spec.default, (int, float)) \
        and not isinstance(spec.default, bool) else spec.default


def spec_value(spec, value):
    """A declared SPECS parameter's value as ``parameters.validate_value`` takes it: an array
    (rclpy hands them as ``array.array``; J_m, r and W may be one per joint) as a list, an
    unset list of numbers per joint as empty, others as they are."""
    if isinstance(value, array):
        return list(value)
    if value is None and isinstance(spec.default, list):
        return []
    return value


def sensor_data_qos() -> QoSProfile:
    """REP-2003's sensor-data profile (best effort, keep last 5), a new object for each
    endpoint: rclpy applies a ``qos_overrides.<topic>.<publisher|subscription>.*`` parameter to
    the profile object it is handed, in place, so one object shared by two endpoints would
    carry the override of one to the other."""
    return copy.copy(qos_profile_sensor_data)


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


#: what Fast DDS answers when ROS_SECURITY_ENABLE=true on a build without DDS-Security
NO_SECURITY_BUILD = "doesn't have the security libraries"


def participant_error(exc: Exception) -> str:
    """One line on why the node could not join DDS (``RCLError`` at construction)."""
    text = str(exc)
    if os.environ.get("ROS_SECURITY_ENABLE", "").lower() != "true":
        return f"cannot create the node: {text.splitlines()[0]}"
    if NO_SECURITY_BUILD in text:
        return ("ROS_SECURITY_ENABLE=true, but this ROS 2 build has no DDS-Security (the PyPI "
                "wheels have none): run secured on a build with it (docs/deployment.md)")
    keystore = os.environ.get("ROS_SECURITY_KEYSTORE", "KEYSTORE")
    return ("ROS_SECURITY_ENABLE=true and DDS-Security refused this node's enclave (the "
            "security log above names the cause): check it with `adhesion-keystore verify "
            f"{keystore}`")


def run_node(name: str, make: Callable, argv: list[str] | None,
             errors: tuple[type[BaseException], ...] = (ValueError,),
             run: Callable | None = None, help_text: str | None = None) -> int:
    """Construct a node with ``make()`` and run it until it is done or asked to stop.

    ``--help``: prints ``help_text``, returns 0. A configuration error (``errors``, a
    rejected parameter value, or DDS refusing the participant, e.g. a secured node whose
    enclave does not verify) prints ``name: error: ...`` and returns 2. Otherwise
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
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy_implementation.RCLError as exc:    # an unreadable --params-file, bad --ros-args
        print(f"{name}: error: {str(exc).split(', at ')[0]}", file=sys.stderr)
        return 2
    try:
        node = make()
    except (*errors, InvalidParameterValueException, InvalidParameterTypeException) as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except rclpy_implementation.RCLError as exc:
        print(f"{name}: error: {participant_error(exc)}", file=sys.stderr)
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


#: rclpy major versions whose internals ``SubscriptionWaiter`` was written against (Jazzy).
RCLPY_MAJORS = ("7",)
#: Environment variable: 0 makes every node use rclpy's normal delivery (docs/performance.md).
INTERNALS_SWITCH = "ADHESION_RCLPY_INTERNALS"
SERVE_INTERVAL = 0.05  # [s] longest a node's other callbacks wait while data streams


@functools.cache
def _rclpy_internals():
    """rclpy's C extension when it has what ``SubscriptionWaiter`` uses, rclpy is a known
    major version and INTERNALS_SWITCH is not 0; None otherwise (callers then let the executor
    deliver every message)."""
    if os.environ.get(INTERNALS_SWITCH, "1") == "0":
        return None           # the user's (or the benchmark's) choice: normal delivery
    try:
        version = importlib.metadata.version("rclpy")
    except importlib.metadata.PackageNotFoundError:
        version = ""          # a source install without metadata: judge by the calls alone
    if version and version.split(".")[0] not in RCLPY_MAJORS:
        return None
    from rclpy.impl.implementation_singleton import rclpy_implementation
    wait_set = getattr(rclpy_implementation, "WaitSet", None)
    needed = ("clear_entities", "add_subscription", "wait", "get_ready_entities")
    if wait_set is None or not all(hasattr(wait_set, name) for name in needed):
        return None
    return rclpy_implementation


class SubscriptionWaiter:
    """Waits on one subscription alone and takes what queued on it, without a round through
    the executor (which rebuilds a wait set over every entity of the node, about 0.25 ms of
    Python per message). The one place that uses rclpy internals: ``_rclpy.WaitSet`` and
    ``Subscription.handle.take_message`` (rclpy 7, Jazzy); ``SubscriptionWaiter.available()``
    is False on any other rclpy, and callers then rely on normal delivery."""

    def __init__(self, subscription, context):
        self.subscription = subscription
        self.context = context
        with context.handle:
            self._wait_set = _rclpy_internals().WaitSet(1, 0, 0, 0, 0, 0, context.handle)

    @staticmethod
    def available() -> bool:
        return _rclpy_internals() is not None

    def wait(self, timeout: float) -> bool:
        """True once a message is queued; waits at most ``timeout`` [s] (without the GIL)."""
        handle = self.subscription.handle
        with handle, self.context.handle:
            wait_set = self._wait_set
            wait_set.clear_entities()
            wait_set.add_subscription(handle)
            wait_set.wait(int(timeout * 1e9))
            return bool(wait_set.get_ready_entities("subscription"))

    def take(self):
        """The next queued message (bytes for a raw subscription), or None."""
        return take_queued(self.subscription)


def take_queued(subscription):
    """The next message already queued on ``subscription`` (bytes if it is raw), taken
    without the executor; None when none is queued or this rclpy lacks the call (then the
    executor delivers every message as usual)."""
    if not SubscriptionWaiter.available():
        return None
    with subscription.handle:
        taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    return None if taken is None else taken[0]


def serve_stream(executor: SingleThreadedExecutor, stop: threading.Event, context,
                 subscription: Callable, handle: Callable, burst: int = 200,
                 tick: Callable[[], None] | None = None) -> None:
    """Until ``stop``: hand every message of the subscription ``subscription()`` returns
    (None while there is none, e.g. an inactive lifecycle node) to ``handle``, waiting on that
    subscription alone; the node's other callbacks (parameters, timers, lifecycle) are served
    every SERVE_INTERVAL, and after each burst of messages, and so is ``tick`` (a check
    that costs no callback of the executor, which serves one per turn). Without
    ``SubscriptionWaiter`` the executor serves everything."""
    waiter = None
    served = time.monotonic()
    direct = SubscriptionWaiter.available()
    while not stop.is_set():
        sub = subscription() if direct else None
        if sub is None:
            waiter = None
            executor.spin_once(timeout_sec=POLL)
            if tick is not None:
                tick()
            continue
        if waiter is None or waiter.subscription is not sub:
            waiter = SubscriptionWaiter(sub, context)
        if waiter.wait(SERVE_INTERVAL):
            for _ in range(burst):
                message = waiter.take()
                if message is None:
                    break
                handle(message)
        now = time.monotonic()
        if now - served >= SERVE_INTERVAL:
            executor.spin_once(timeout_sec=0.0)
            if tick is not None:
                tick()
            served = now


def serve_until(executor: SingleThreadedExecutor, stop: threading.Event,
                due: float = math.inf, clock: Callable[[], float] = time.monotonic) -> None:
    """Serve callbacks until ``stop`` is set or ``clock()`` reaches ``due`` [s], looking at
    ``stop`` at least every POLL seconds."""
    while not stop.is_set():
        remaining = due - clock()
        if remaining <= 0:
            return
        executor.spin_once(timeout_sec=min(remaining, POLL))
