"""The replay tool's output files: DIR/estimates.csv and the DIR/estimates rosbag2.

Every writer is an ``EstimateSink`` (the replay loop's output interface; the survey's Parquet
sink is another). ``OutputWriter`` writes both in this process. ``BackgroundWriter`` (the
replay tool's default) writes the CSV here and the bag in a second process fed through a
bounded queue, so the bag's sqlite inserts (the costliest output) overlap with reading,
estimating, the CSV and the plot (two cores); both write the same bytes (a test compares
them).
"""

from __future__ import annotations

import multiprocessing
import queue
import traceback
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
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
_CSV_FLOATS = ("mu", "mu_dot", "load_torque", "load_torque_dot")
_QUOTED = (",", '"', "\n", "\r")
ROWS_PER_WRITE = 4096       # message-path rows gathered before they are written
CSV_IN_FLIGHT = 4           # tables handed to the CSV thread and not yet written


def block_values(block: BlockOutput) -> dict[str, np.ndarray]:
    """The AdhesionEstimate fields of a block, plus the motor acceleration [rad/s^2], arrays
    (m, n); ``valid`` is the kernels' ``converged``."""
    values = {name: block.column(name) for name in (
        "mu", "mu_dot", "load_torque", "load_torque_dot", "motor_speed", "motor_accel",
        "peak")}
    values["valid"] = block.column("converged")
    return values


class CsvWriter:
    """DIR/estimates.csv: one row per estimated joint sample (CSV_COLUMNS), written by
    pyarrow's CSV writer (compiled; floats in the shortest text that reads back to the same
    float64, as Python's repr; stamp [s] likewise; peak and valid 0/1; a joint name is quoted
    only if it holds a comma, quote or line break). Rows of single messages are gathered and
    written in order before the next block. The text is formatted and written by a thread
    (pyarrow releases the GIL), at most CSV_IN_FLIGHT tables behind, so it overlaps with the
    replay's reading and estimating; a failed write is raised by the next call or ``close``."""

    def __init__(self, directory: Path):
        try:
            import pyarrow as pa
            import pyarrow.csv  # a dependency of the package; checked up front
        except ImportError as exc:
            raise OSError("writing estimates.csv needs pyarrow: pip install pyarrow") from exc
        self._file = pa.OSFile(str(directory / "estimates.csv"), "wb")   # no GIL to write
        self._file.write((",".join(CSV_COLUMNS) + "\n").encode())
        self._rows: dict[str, list] = {name: [] for name in CSV_COLUMNS}
        self._thread = ThreadPoolExecutor(1, thread_name_prefix="adhesion-replay-csv")
        self._in_flight: deque[Future] = deque()

    def __call__(self, out: SensorOutput) -> None:
        e, rows, n = out.output.estimate, self._rows, len(out.joints)
        rows["stamp"].extend([out.stamp] * n)
        rows["joint"].extend(out.joints)
        for name in _CSV_FLOATS:
            rows[name].extend(np.asarray(getattr(e, name), float).tolist())
        rows["peak"].extend(np.asarray(out.output.peak, bool).tolist())
        rows["valid"].extend(np.asarray(out.output.valid, bool).tolist())
        if len(rows["stamp"]) >= ROWS_PER_WRITE:
            self._flush()

    def block(self, block: BlockOutput) -> None:
        self._flush()
        values, m, n = block_values(block), len(block.stamp), len(block.joints)
        columns = {"stamp": np.repeat(block.stamp, n), "joint": block.joints * m}
        # copies: the thread formats them after the replay has reused the block's buffers
        columns.update({name: values[name].reshape(-1).copy() for name in _CSV_FLOATS})
        columns.update({name: values[name].reshape(-1) for name in ("peak", "valid")})
        self._write(columns, block.joints)

    def _flush(self) -> None:
        if self._rows["stamp"]:
            self._write(self._rows, self._rows["joint"])
            self._rows = {name: [] for name in CSV_COLUMNS}

    def _write(self, columns: dict, joints: list[str]) -> None:
        import pyarrow as pa
        import pyarrow.csv as pa_csv
        table = pa.table({name: pa.array(np.asarray(columns[name], np.int8))
                          if name in ("peak", "valid") else columns[name]
                          for name in CSV_COLUMNS})
        quoting = "needed" if any(c in j for j in set(joints) for c in _QUOTED) else "none"
        options = pa_csv.WriteOptions(include_header=False, quoting_style=quoting)
        while len(self._in_flight) >= CSV_IN_FLIGHT or (
                self._in_flight and self._in_flight[0].done()):
            self._in_flight.popleft().result()
        self._in_flight.append(self._thread.submit(pa_csv.write_csv, table, self._file,
                                                   options))

    def close(self, abort: bool = False) -> None:
        try:
            if not abort:
                self._flush()
                while self._in_flight:
                    self._in_flight.popleft().result()
        finally:        # (after an abort: what is queued is dropped, a running write waited for)
            self._thread.shutdown(wait=True, cancel_futures=True)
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
        self.encoded(*encode_block(block))

    def encoded(self, data: bytes, size: int, stamp_ns: np.ndarray) -> None:
        """Messages of ``size`` bytes each, already encoded (``encode_block``)."""
        self._bag.write_block(ESTIMATE_TOPIC, data, size, stamp_ns)

    def close(self, abort: bool = False) -> None:
        self._bag.__exit__(None, None, None)


def encode_block(block: BlockOutput) -> tuple[bytes, int, np.ndarray]:
    """(CDR bytes of the block's AdhesionEstimate messages, one message's size, log times
    [ns]) for ``EstimateBagWriter.encoded``."""
    stamp_ns = np.rint(block.stamp * 1e9).astype(np.int64)
    table, size = encode_estimates(stamp_ns, block.joints, block_values(block))
    return table.tobytes(), size, stamp_ns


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


QUEUE_BLOCKS = 8        # blocks in flight to the bag process (memory stays flat)
POLL = 0.5              # [s] how often a blocked hand-over checks that the bag process runs


def process_context():
    """The multiprocessing context of the replay's helper processes: fork (cheap, the
    parent's imports come along), spawn where fork is missing."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


class BackgroundWriter:
    """The CSV in this process, the estimate bag in a second one (forked; spawned where fork
    is missing) fed through a bounded queue, so its sqlite inserts (the costliest output)
    overlap with reading, estimating, the CSV and the plot. Outputs of the message path are
    batched and handed over before the next block; ``close`` waits for the bag and raises
    OSError with the bag process's error if it failed."""

    def __init__(self, directory: Path, storage: str):
        context = process_context()
        self._queue = context.Queue(QUEUE_BLOCKS)
        self._errors = context.Queue()
        self._process = context.Process(target=_write_bag, name="adhesion-replay-bag",
                                        args=(self._queue, self._errors, str(directory),
                                              storage), daemon=True)
        self._process.start()
        self._csv = CsvWriter(directory)
        self._pending: list[SensorOutput] = []

    def __call__(self, out: SensorOutput) -> None:
        self._csv(out)
        self._pending.append(out)
        if len(self._pending) >= 4096:
            self._flush()

    def block(self, block: BlockOutput) -> None:
        self._flush()
        self._hand_over(encode_block(block))     # bytes travel faster than the block
        self._csv.block(block)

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
            reason = f"the bag process ended with exit code {self._process.exitcode}"
        raise OSError(f"writing the estimates bag failed: {reason}")

    def close(self, abort: bool = False) -> None:
        """Finish both outputs (``abort``: stop the bag process without waiting)."""
        self._csv.close(abort)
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


def _write_bag(items, errors, directory: str, storage: str) -> None:
    """The bag process: an EstimateBagWriter fed from ``items`` until None."""
    try:
        writer = EstimateBagWriter(Path(directory), storage)
        for item in iter(items.get, None):
            if isinstance(item, list):
                for out in item:
                    writer(out)
            else:
                writer.encoded(*item)
        writer.close()
    except BaseException:
        errors.put(traceback.format_exc(limit=3))
        raise SystemExit(1) from None
