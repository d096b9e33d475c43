"""The process's stop request: SIGINT (Ctrl-C) and SIGTERM only set ``STOP``. Light enough to
install before any heavy import (rclpy, numpy, numba): a signal raised as an exception in the
middle of importing a C extension would surface as an ImportError traceback.

A watchdog thread learns of the signal at C level (``signal.set_wakeup_fd``, so even while the
main thread is blocked in a C call), sets ``STOP`` too, and ends the process with exit 0 if it
is still alive ``GRACE`` seconds later (a shutdown that hung once in a test run, not
reproduced since: the promise "a stop signal ends the node with exit 0" holds regardless). If
even that thread cannot run (a C call that holds the GIL hangs), faulthandler's C thread dumps
every stack and exits 1, GRACE + 3 s after the signal: a hang becomes a diagnosable failure.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time

STOP = threading.Event()
SIGNALS = (signal.SIGINT, signal.SIGTERM)
GRACE = 5.0     # [s] after a stop signal, the watchdog ends a process still running
_installed = False


def install() -> threading.Event:
    """Route SIGINT and SIGTERM to ``STOP`` and start the watchdog (once); returns ``STOP``.
    Call from the main thread."""
    global _installed
    if not _installed:
        _installed = True
        for sig in SIGNALS:
            signal.signal(sig, _request_stop)
        read, write = os.pipe()
        os.set_blocking(write, False)
        signal.set_wakeup_fd(write)
        threading.Thread(target=_watchdog, args=(read,), name="stop-watchdog",
                         daemon=True).start()
    return STOP


def _request_stop(signum, frame) -> None:
    if not STOP.is_set():
        # the last resort, in C (needs no GIL): if even the watchdog thread cannot run (a C
        # call holding the GIL hangs), dump every thread's stack to stderr and exit 1 rather
        # than hang
        faulthandler.dump_traceback_later(GRACE + 3.0, exit=True)
    STOP.set()


def _watchdog(read: int) -> None:
    os.read(read, 1)            # a signal arrived
    STOP.set()
    time.sleep(GRACE)
    sys.stderr.write(f"stop requested {GRACE:g} s ago and the node has not ended: exiting\n")
    sys.stderr.flush()
    os._exit(0)
