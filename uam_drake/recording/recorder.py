"""``run.mcap`` written as a run goes, off the control path.

:class:`McapRecorder` owns one Foxglove SDK context (its own: two
recordings in one process never mix), the MCAP writer on it
(``foxglove.open_mcap``, zstd chunks) and one writer thread. The run only
hands work to it (:meth:`McapRecorder.Submit`: a callable that builds and
logs messages; a frame's copy, a log row's arrays): the JPEG encoding, the
JSON and protobuf serialization and the disk writes all happen on the
thread. Every ``flush_period`` seconds of its clock with something new
logged, the thread ends the chunk and flushes the file
(``MCAPWriter.flush``: "Finishes the current chunk (if any) and flushes the
underlying writer", foxglove/_foxglove_py/mcap.pyi), so a killed process
leaves a file whose complete chunks a reader reads (:mod:`.read`) and
loses at most the last flush period plus what was still queued. A clean
:meth:`McapRecorder.Close` writes the summary section (statistics, chunk
indexes) and the footer.

Queue policy: work marked ``droppable`` (camera frames) is dropped when
``max_pending`` droppable items are already waiting and ``when_full`` is
"drop" (real time: never wait for the disk), or waits for room when it is
"wait" (a simulation, which may as well wait, so every frame is kept);
other work (a log row, a few hundred numbers) is always queued.
"""

import collections
import json
import logging
import math
import threading
import time
from pathlib import Path

_log = logging.getLogger(__name__)

FLUSH_PERIOD = 0.5       # [s] between chunk flushes at most
MAX_PENDING_FRAMES = 16  # droppable items waiting at most
# The target uncompressed size of a chunk [bytes]; the flushes cut smaller
# ones.
CHUNK_SIZE = 4 * 1024 * 1024


def NanoSeconds(t: float) -> int:
    """``t`` [s] as integer nanoseconds (the MCAP log time)."""
    return int(round(float(t) * 1e9))


class McapRecorder:
    """An MCAP file at ``path`` written by a background thread.

    Args:
        path: the file (replaced if it exists); None: no file (the
            context's other sinks only, e.g. a live server).
        flush_period: [s] of ``clock`` between flushes at most.
        max_pending: droppable items waiting at most.
        when_full: "drop" or "wait" (see the module docstring).
        clock: the flush clock (injected in tests).
        metadata: {name: {key: value}} written as MCAP metadata records.
    """

    def __init__(self, path, *, flush_period: float = FLUSH_PERIOD,
                 max_pending: int = MAX_PENDING_FRAMES,
                 when_full: str = "wait", clock=time.monotonic,
                 metadata: dict = None):
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        if when_full not in ("drop", "wait"):
            raise ValueError(f"when_full must be 'drop' or 'wait', got "
                             f"{when_full!r}")
        if not (flush_period > 0 and math.isfinite(flush_period)):
            raise ValueError(f"flush_period must be positive, got "
                             f"{flush_period!r}")
        self.path = None if path is None else Path(path)
        self.context = foxglove.Context()
        self._writer = None
        if self.path is not None:
            self._writer = foxglove.open_mcap(
                self.path, allow_overwrite=True, context=self.context,
                writer_options=MCAPWriteOptions(
                    compression=MCAPCompression.Zstd, chunk_size=CHUNK_SIZE,
                    profile="", compression_threads=0))
            for name, values in (metadata or {}).items():
                self._writer.write_metadata(name, {
                    str(k): str(v) for k, v in values.items()})
        self.flush_period = float(flush_period)
        self.max_pending = int(max_pending)
        self.when_full = when_full
        self._clock = clock
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._room = threading.Condition(self._lock)
        self._queue = collections.deque()
        self._pending_droppable = 0
        self._busy = False
        self._closing = False
        self._closed = False
        self._dirty = False           # logged since the last flush
        self._last_flush = clock()
        self.channels = {}
        self.dropped = 0              # droppable items dropped
        self.errors = []              # repr of each failed item
        self.flushes = 0
        self.items = 0                # items done
        self._thread = threading.Thread(target=self._Run,
                                        name="mcap-writer", daemon=True)
        self._thread.start()

    # --- channels (made on the caller's thread, before or while running) --

    def Channel(self, topic: str, kind):
        """The well-known channel ``kind`` (a class of
        :mod:`foxglove.channels`, e.g. CompressedImageChannel) on
        ``topic``, made once."""
        if topic not in self.channels:
            self.channels[topic] = kind(topic, context=self.context)
        return self.channels[topic]

    def JsonChannel(self, topic: str, schema: dict):
        """A JSON channel on ``topic`` with the JSON schema ``schema``
        (``foxglove.Channel`` with a dict schema: message encoding json,
        schema encoding jsonschema), made once."""
        import foxglove
        if topic not in self.channels:
            self.channels[topic] = foxglove.Channel(
                topic, schema=schema, context=self.context)
        return self.channels[topic]

    # --- the run's side ----------------------------------------------------

    def Submit(self, work, *, droppable: bool = False) -> bool:
        """Queues ``work()`` for the writer thread; False when it was
        dropped (a droppable item with the queue full under "drop")."""
        with self._lock:
            if self._closing:
                raise RuntimeError("Submit to a closed McapRecorder")
            if droppable:
                if self._pending_droppable >= self.max_pending:
                    if self.when_full == "drop":
                        self.dropped += 1
                        return False
                    while (self._pending_droppable >= self.max_pending
                           and not self._closing):
                        self._room.wait(0.1)
                self._pending_droppable += 1
            self._queue.append((work, droppable))
            self._wake.notify()
        return True

    def Flush(self):
        """Returns when everything submitted so far is written and the
        file flushed."""
        with self._lock:
            while self._queue or self._busy:
                self._room.wait(0.05)
        self._FlushWriter()

    def Close(self):
        """Writes what is queued, the summary section and the footer."""
        if self._closed:
            return
        with self._lock:
            self._closing = True
            self._wake.notify()
            self._room.notify_all()
        self._thread.join()
        self._closed = True
        if self._writer is not None:
            self._writer.close()

    def stats(self) -> dict:
        with self._lock:
            return dict(items=self.items, dropped=self.dropped,
                        errors=len(self.errors), flushes=self.flushes,
                        pending=len(self._queue))

    # --- the writer thread -------------------------------------------------

    def _FlushWriter(self):
        with self._lock:
            dirty, self._dirty = self._dirty, False
            self._last_flush = self._clock()
        if dirty and self._writer is not None:
            self._writer.flush()
            with self._lock:
                self.flushes += 1

    def _Run(self):
        while True:
            with self._lock:
                while not self._queue and not self._closing:
                    self._wake.wait(self.flush_period / 4)
                    if (self._dirty and self._clock() - self._last_flush
                            >= self.flush_period):
                        break
                if not self._queue and self._closing:
                    break
                item = self._queue.popleft() if self._queue else None
                self._busy = item is not None
            if item is not None:
                work, droppable = item
                try:
                    work()
                except Exception as e:     # never into the run
                    with self._lock:
                        self.errors.append(repr(e))
                    if len(self.errors) == 1:
                        _log.warning("recording: %s failed: %r",
                                     getattr(self.path, "name", "live"), e)
                with self._lock:
                    self._busy = False
                    self.items += 1
                    self._dirty = True
                    if droppable:
                        self._pending_droppable -= 1
                    self._room.notify_all()
            if self._clock() - self._last_flush >= self.flush_period:
                self._FlushWriter()
        self._FlushWriter()


def JsonSchema(title: str, fields: dict) -> dict:
    """A JSON schema of an object whose ``fields`` ({name: description or
    nested dict of them}) are numbers or null (null: NaN), nested dicts
    objects."""
    def node(value):
        if isinstance(value, dict):
            return dict(type="object", properties={
                k: node(v) for k, v in value.items()})
        return dict(type=["number", "null"], description=str(value))
    schema = node(fields)
    schema["title"] = title
    return schema


def JsonText(message: dict) -> bytes:
    """A JSON message as the bytes a JSON channel logs (strict JSON)."""
    return json.dumps(message, allow_nan=False,
                      separators=(",", ":")).encode()
