"""The replay tool's output files: DIR/estimates.csv and the DIR/estimates rosbag2.

Every writer is an ``EstimateSink`` (the replay loop's output interface; the survey's Parquet
sink is another). ``OutputWriter`` writes both in this process. ``BackgroundWriter`` (the
replay tool's default) writes the bag here and the CSV in a second process fed through a
bounded queue, so formatting the CSV (the costliest output) overlaps with reading, estimating
and the bag (two cores); both write the same bytes (a test compares them).
"""

from __future__ import annotations

import multiprocessing
import queue
import traceback
from pathlib import Path
from typing import Protocol

import numpy as np

from adhesion_sensor.core.pipeline import BlockOutput, SensorOutput
from adhesion_sensor.io.bagio import (
    ESTIMATE,
    ESTIMATE_TOPIC,
    BagWriter,
    encode_estimates,
    estimate_message,
)


class EstimateSink(Protocol):
    """Where the replay loop (``tools.replay_run.replay``) sends its estimates."""

    def __call__(self, out: SensorOutput) -> None:
        """One message's estimate (the axles that message advanced)."""

    def block(self, block: BlockOutput) -> None:
        """Estimates of a block of messages that each advanced every axle."""

    def close(self, abort: bool = False) -> None:
        """Finish the output (``abort``: after a failure, keep nothing half-written)."""


CSV_COLUMNS = ("stamp", "joint", "mu", "mu_dot", "load_torque", "load_torque_dot", "peak",
               "valid")
_CSV_ROW = "%.9f,%s,%r,%r,%r,%r,%d,%d"      # CSV_COLUMNS; floats round-trip exactly (repr)


def block_values(block: BlockOutput) -> dict[str, np.ndarray]:
    """The AdhesionEstimate fields of a block, plus the motor acceleration [rad/s^2], arrays
    (m, n); ``valid`` is the kernels' ``converged``."""
    values = {name: block.column(name) for name in (
        "mu", "mu_dot", "load_torque", "load_torque_dot", "motor_speed", "motor_accel",
        "peak")}
    values["valid"] = block.column("converged")
    return values


class CsvWriter:
    """DIR/estimates.csv: one row per estimated joint sample (CSV_COLUMNS); a block's rows
    are formatted in one pass."""

    def __init__(self, directory: Path):
        self._file = (directory / "estimates.csv").open("w", newline="")
        self._file.write(",".join(CSV_COLUMNS) + "\n")

    def __call__(self, out: SensorOutput) -> None:
        e = out.output.estimate
        rows = [_CSV_ROW % (out.stamp, joint, float(e.mu[k]), float(e.mu_dot[k]),
                            float(e.load_torque[k]), float(e.load_torque_dot[k]),
                            out.output.peak[k], out.output.valid[k])
                for k, joint in enumerate(out.joints)]
        self._file.write("\n".join(rows) + "\n")

    def block(self, block: BlockOutput) -> None:
        values, m, n = block_values(block), len(block.stamp), len(block.joints)
        stamps = np.repeat(block.stamp, n).tolist()
        columns = [values[f].reshape(-1).tolist() for f in ("mu", "mu_dot", "load_torque",
                                                             "load_torque_dot")]
        flags = [values[f].reshape(-1).astype(np.int8).tolist() for f in ("peak", "valid")]
        self._file.write("\n".join(map(_CSV_ROW.__mod__, zip(stamps, block.joints * m,
                                                              *columns, *flags))) + "\n")

    def close(self, abort: bool = False) -> None:
        self._file.close()


class EstimateBagWriter:
    """DIR/estimates: rosbag2 of AdhesionEstimate (log time = input stamp); a block is
    encoded at once (``bagio.encode_estimates``) and written in one batch."""

    def __init__(self, directory: Path, storage: str):
        self._bag = BagWriter(directory / "estimates", storage).__enter__()
        self._bag.open(ESTIMATE_TOPIC, ESTIMATE)

    def __call__(self, out: SensorOutput) -> None:
        self._bag.write(ESTIMATE_TOPIC, ESTIMATE, estimate_message(out.stamp, out.joints,
                                                                   out.output),
                        round(out.stamp * 1e9))

    def block(self, block: BlockOutput) -> None:
        stamp_ns = np.rint(block.stamp * 1e9).astype(np.int64)
        table, size = encode_estimates(stamp_ns, block.joints, block_values(block))
        self._bag.write_block(ESTIMATE_TOPIC, table.tobytes(), size, stamp_ns)

    def close(self, abort: bool = False) -> None:
        self._bag.__exit__(None, None, None)


class OutputWriter:
    """Both outputs, in this process."""

    def __init__(self, directory: Path, storage: str):
        self._writers = (CsvWriter(directory), EstimateBagWriter(directory, storage))

    def __call__(self, out: SensorOutput) -> None:
        for writer in self._writers:
            writer(out)

    def block(self, block: BlockOutput) -> None:
        for writer in self._writers:
            writer.block(block)

    def close(self, abort: bool = False) -> None:
        for writer in self._writers:
            writer.close(abort)


QUEUE_BLOCKS = 8        # blocks in flight to the CSV process (memory stays flat)
POLL = 0.5              # [s] how often a blocked hand-over checks that the CSV process runs


class BackgroundWriter:
    """The estimate bag in this process, the CSV in a second one (forked; spawned where
    fork is missing) fed through a bounded queue, so its formatting overlaps with reading,
    estimating and the bag. Outputs of the message path are batched and handed over before
    the next block; ``close`` waits for the CSV and raises OSError with the CSV process's
    error if it failed."""

    def __init__(self, directory: Path, storage: str):
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        self._queue = context.Queue(QUEUE_BLOCKS)
        self._errors = context.Queue()
        self._process = context.Process(target=_write_csv, name="adhesion-replay-csv",
                                        args=(self._queue, self._errors, str(directory)),
                                        daemon=True)
        self._process.start()
        self._bag = EstimateBagWriter(directory, storage)
        self._pending: list[SensorOutput] = []

    def __call__(self, out: SensorOutput) -> None:
        self._bag(out)
        self._pending.append(out)
        if len(self._pending) >= 4096:
            self._flush()

    def block(self, block: BlockOutput) -> None:
        self._flush()
        self._hand_over(block)
        self._bag.block(block)

    def _flush(self) -> None:
        if self._pending:
            self._hand_over(self._pending)
            self._pending = []

    def _hand_over(self, item) -> None:
        while True:
            try:
                self._queue.put(item, timeout=POLL)
                return
            except queue.Full:
                if not self._process.is_alive():
                    self._raise()

    def _raise(self) -> None:
        self._queue.cancel_join_thread()   # nobody reads what is still queued: do not wait
        try:
            reason = self._errors.get(timeout=1.0)
        except queue.Empty:
            reason = f"the CSV process ended with exit code {self._process.exitcode}"
        raise OSError(f"writing estimates.csv failed: {reason}")

    def close(self, abort: bool = False) -> None:
        """Finish both files (``abort``: stop the CSV process without waiting)."""
        self._bag.close(abort)
        if abort:
            self._process.kill()
            self._process.join()
            self._queue.cancel_join_thread()
            return
        self._flush()
        self._hand_over(None)
        self._process.join()
        if self._process.exitcode != 0:
            self._raise()


def _write_csv(items, errors, directory: str) -> None:
    """The CSV process: a CsvWriter fed from ``items`` until None."""
    try:
        writer = CsvWriter(Path(directory))
        for item in iter(items.get, None):
            if isinstance(item, list):
                for out in item:
                    writer(out)
            else:
                writer.block(item)
        writer.close()
    except BaseException:
        errors.put(traceback.format_exc(limit=3))
        raise SystemExit(1) from None
