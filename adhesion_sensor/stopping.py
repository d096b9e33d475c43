"""The process's stop request: SIGINT (Ctrl-C) and SIGTERM only set ``STOP``. Light enough to
install before any heavy import (rclpy, numpy, numba): a signal raised as an exception in the
middle of importing a C extension would surface as an ImportError traceback."""

from __future__ import annotations

import signal
import threading

STOP = threading.Event()
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def install() -> threading.Event:
    """Route SIGINT and SIGTERM to ``STOP`` (idempotent); returns it."""
    for sig in SIGNALS:
        signal.signal(sig, _request_stop)
    return STOP


def _request_stop(signum, frame) -> None:
    STOP.set()
