"""Self-describing ``log.npz`` files, readable with numpy alone.

Every data array ``NAME`` in a log is stored beside a string array
``NAME.columns`` that names the entries of its axis 1 (units in brackets,
e.g. ``"x [m]"``); a 1-D array (one value per sample) has one column, the
quantity itself. An array with more than two axes names axis 1 in
``NAME.columns`` and describes all its axes in ``NAME.axes`` (e.g.
``"sample, point, (u, v) [px]"``). The key ``format`` holds
:data:`LOG_FORMAT`. Nothing needs pickling::

    log = np.load("log.npz")
    t = log["time"]
    names = list(log["camera_error.columns"])
    ex = log["camera_error"][:, names.index("x [m]")]

A flight (``uam-drake deploy``) is written as it goes by
:class:`LogWriter`: a folder ``log.chunks/`` with ``header.npz`` (the
``format`` and every ``NAME.columns``/``NAME.axes``, written first) and
``chunk_000000.npz``, ``chunk_000001.npz``, … (plain npz, one every
:data:`FLUSH_PERIOD` at most, each holding the rows of its period of every
array that grew). A clean close turns them into one ``log.npz`` as above
and removes the folder; after a crash or a SIGKILL the folder stays and
:func:`ReadLog` (or :func:`ReadChunks`) reassembles it. With numpy alone::

    import glob
    header = np.load("log.chunks/header.npz")
    chunks = [np.load(f) for f in sorted(glob.glob("log.chunks/chunk_*.npz"))]
    t = np.concatenate([c["time"] for c in chunks if "time" in c])
    names = list(header["time.columns"])
"""

import collections
import json
import math
import os
import threading
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np

LOG_FORMAT = "uam_drake log 1"
COLUMNS = ".columns"
AXES = ".axes"


def Columns(prefix: str, names) -> list[str]:
    """``[f"{prefix}{n}" for n in names]``: a helper for column lists."""
    return [f"{prefix}{n}" for n in names]


def LogArrays(arrays: dict, columns: dict, axes: dict = None) -> dict:
    """The npz entries of ``arrays`` with their ``.columns`` (and
    ``.axes``) arrays. Raises ValueError when an array has no column names
    or their count does not match its axis 1, so a log cannot be written
    undocumented."""
    axes = axes or {}
    out = {"format": np.array(LOG_FORMAT)}
    for name, value in arrays.items():
        value = np.asarray(value)
        if name not in columns:
            raise ValueError(f"log array '{name}' has no column names")
        names = [str(c) for c in columns[name]]
        width = 1 if value.ndim <= 1 else value.shape[1]
        if len(names) != width:
            raise ValueError(
                f"log array '{name}' of shape {value.shape} has "
                f"{len(names)} column names, axis 1 has {width}")
        if value.ndim > 2 and name not in axes:
            raise ValueError(f"log array '{name}' of shape {value.shape} "
                             "needs an axes description")
        out[name] = value
        out[name + COLUMNS] = np.array(names, dtype=str)
        if name in axes:
            out[name + AXES] = np.array(str(axes[name]))
    return out


def SaveLog(path, arrays: dict, columns: dict, axes: dict = None) -> Path:
    """Writes ``arrays`` (name → array) with their column names to the
    compressed npz ``path`` (see :func:`LogArrays`)."""
    path = Path(path)
    np.savez_compressed(path, **LogArrays(arrays, columns, axes))
    return path


def LoadLog(path) -> tuple[dict, dict]:
    """Reads a log written by :func:`SaveLog`: returns ``(arrays,
    columns)``, name → array and name → list of column names."""
    with np.load(path, allow_pickle=False) as data:
        keys = list(data.keys())
        arrays = {k: data[k] for k in keys
                  if not k.endswith((COLUMNS, AXES)) and k != "format"}
        columns = {k: list(data[k + COLUMNS]) for k in arrays
                   if k + COLUMNS in keys}
    return arrays, columns


# ----------------------------------------------------------------------------
# The append-only log of a flight (``uam-drake deploy``).

CHUNK_DIR = "log.chunks"
HEADER = "header.npz"
CHUNK_PREFIX = "chunk_"
FLUSH_PERIOD = 0.5     # [s] of wall time between chunks at most


def _fsync_dir(folder: Path):
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_npz_atomically(path: Path, entries: dict, *, compressed: bool):
    """Writes ``entries`` to ``path`` through a temporary file that is
    fsynced and then renamed (a crash leaves either the old state or the
    whole file, never a part under ``path``)."""
    tmp = path.with_name("." + path.name + ".tmp")
    with open(tmp, "wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **entries)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _chunk_path(folder: Path, index: int) -> Path:
    return folder / f"{CHUNK_PREFIX}{index:06d}.npz"


def _check_row(name: str, value: np.ndarray, columns: list, axes: dict):
    """Checks one row of ``name`` against its column names (the row is
    axis 1 onwards of the array)."""
    width = 1 if value.ndim == 0 else value.shape[0]
    if len(columns) != width:
        raise ValueError(f"log array '{name}': a row of shape {value.shape} "
                         f"for {len(columns)} column names")
    if value.ndim > 1 and name not in axes:
        raise ValueError(f"log array '{name}' with rows of shape "
                         f"{value.shape} needs an axes description")


class LogWriter:
    """An append-only log in a folder of chunk files, for a process that
    may be killed at any moment (``uam-drake deploy``).

    ``append(name=row, ...)`` adds one row to each named array (arrays
    may grow at different rates, e.g. samples and events). At most
    ``flush_period`` seconds of ``clock`` after the oldest unwritten row,
    the rows so far become one chunk ``chunk_NNNNNN.npz`` (plain
    ``np.savez``, written to a temporary file, fsynced, renamed, the
    folder fsynced), so a SIGKILL, a crash or a power cut loses at most
    the last ``flush_period`` plus one write. The column names (and axes)
    are in ``header.npz``, written once at the start the same way.

    With ``background`` (default) the chunks are written by a thread,
    which also cuts a chunk when the rows stop coming (a hung caller);
    without it ``append`` writes the chunk itself (tests, with an
    injected ``clock``). A failing write (a full disk) never raises into
    the caller: it is counted in ``errors`` and the rows are lost.

    :meth:`close` writes the remaining rows and, with ``consolidate``,
    the whole log as one compressed self-describing npz (:func:`SaveLog`
    layout), then removes the chunk folder. :func:`ReadChunks` reads a
    folder that was never closed.
    """

    def __init__(self, folder, columns: dict, axes: dict = None, *,
                 flush_period: float = FLUSH_PERIOD, clock=time.monotonic,
                 background: bool = True):
        if not (flush_period > 0 and math.isfinite(flush_period)):
            raise ValueError(f"flush_period must be positive, got "
                             f"{flush_period!r}")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        if (self.folder / HEADER).exists() or any(
                self.folder.glob(CHUNK_PREFIX + "*.npz")):
            raise FileExistsError(
                f"{self.folder} already holds a log (header or chunks); "
                "read it with ReadChunks or move it away first")
        self.columns = {k: [str(c) for c in v] for k, v in columns.items()}
        self.axes = dict(axes or {})
        for name in self.axes:
            if name not in self.columns:
                raise ValueError(f"log axes for '{name}', which has no "
                                 "column names")
        self.flush_period = float(flush_period)
        self._clock = clock
        header = {"format": np.array(LOG_FORMAT)}
        for name, names in self.columns.items():
            header[name + COLUMNS] = np.array(names, dtype=str)
            if name in self.axes:
                header[name + AXES] = np.array(str(self.axes[name]))
        _write_npz_atomically(self.folder / HEADER, header, compressed=False)
        self._lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending = {name: [] for name in self.columns}
        self._shapes = {}
        self._oldest = None           # clock time of the oldest pending row
        self._queue = collections.deque()
        self._next_index = 0
        self._closing = False
        self._closed = False
        self.rows = {name: 0 for name in self.columns}   # appended
        self.chunks = 0               # written
        self.errors = []              # (chunk index, repr of the error)
        self.write_seconds = 0.0      # spent writing chunks
        self.bytes = 0
        self._thread = None
        if background:
            self._thread = threading.Thread(target=self._run,
                                            name="log-writer", daemon=True)
            self._thread.start()

    # --- the caller's side ---------------------------------------------

    def append(self, **rows):
        """One row for each named array (a scalar or an array of the
        row's shape, the same at every call)."""
        if self._closed or self._closing:
            raise RuntimeError("append to a closed LogWriter")
        checked = {}
        for name, value in rows.items():
            if name not in self.columns:
                raise KeyError(f"log array '{name}' was not declared (known: "
                               f"{', '.join(self.columns)})")
            value = np.array(value)     # a copy: the caller may reuse it
            shape = self._shapes.get(name)
            if shape is None:
                _check_row(name, value, self.columns[name], self.axes)
            elif value.shape != shape:
                raise ValueError(f"log array '{name}': a row of shape "
                                 f"{value.shape}, the first had {shape}")
            checked[name] = value
        write = None
        with self._lock:
            now = self._clock()
            for name, value in checked.items():
                self._shapes.setdefault(name, value.shape)
                self._pending[name].append(value)
                self.rows[name] += 1
            if self._oldest is None and checked:
                self._oldest = now
            if self._due(now):
                write = self._cut()
                if self._thread is not None:
                    self._queue.append(write)
                    self._wake.notify()
                    write = None
        if write is not None:
            self._write(*write)

    def flush(self):
        """Writes the pending and queued rows now; returns when every chunk
        cut so far is on disk (or failed)."""
        with self._lock:
            write = self._cut()
            queued = list(self._queue)
            self._queue.clear()
        for item in queued + ([write] if write is not None else []):
            self._write(*item)
        with self._write_lock:      # the thread's write in progress
            pass

    def stats(self) -> dict:
        with self._lock:
            return dict(chunks=self.chunks, rows=dict(self.rows),
                        errors=len(self.errors), bytes=self.bytes,
                        write_ms_mean=(1e3 * self.write_seconds / self.chunks
                                       if self.chunks else 0.0))

    def close(self, consolidate=None, *, keep_chunks: bool = False):
        """Writes what is left; with ``consolidate`` (a path) also the whole
        log as one compressed npz, after which the chunk folder is removed
        (unless ``keep_chunks`` or a chunk could not be read back).
        Returns the consolidated path (None if not written: no rows)."""
        if self._closed:
            return None
        with self._lock:
            self._closing = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.join()
        self.flush()
        self._closed = True
        if consolidate is None:
            return None
        arrays, columns, report = ReadChunks(self.folder, axes_out=True)
        axes = report.pop("axes")
        path = None
        if arrays:
            path = Path(consolidate)
            _write_npz_atomically(path, LogArrays(arrays, columns, axes),
                                  compressed=True)
        if not keep_chunks and not report["skipped"] and not self.errors:
            for f in self.folder.glob(CHUNK_PREFIX + "*.npz"):
                f.unlink()
            (self.folder / HEADER).unlink()
            try:
                self.folder.rmdir()
            except OSError:
                pass       # something else in it: leave it
        return path

    # --- chunks ----------------------------------------------------------

    def _due(self, now: float) -> bool:
        return (self._oldest is not None
                and now - self._oldest >= self.flush_period)

    def _cut(self):
        """(index, arrays) of the pending rows, reset (under the lock)."""
        if self._oldest is None:
            return None
        arrays = {name: np.stack(rows) for name, rows in
                  self._pending.items() if rows}
        for rows in self._pending.values():
            rows.clear()
        self._oldest = None
        index = self._next_index
        self._next_index += 1
        return index, arrays

    def _write(self, index: int, arrays: dict):
        with self._write_lock:
            start = time.perf_counter()
            try:
                path = _chunk_path(self.folder, index)
                _write_npz_atomically(path, arrays, compressed=False)
                size = path.stat().st_size
            except Exception as e:   # a full disk must not stop the flight
                with self._lock:
                    self.errors.append((index, repr(e)))
                return
        with self._lock:
            self.chunks += 1
            self.bytes += size
            self.write_seconds += time.perf_counter() - start

    def _run(self):
        # Wakes for queued chunks, and at least 4 times per flush period to
        # cut the pending rows of a caller that stopped appending.
        while True:
            with self._lock:
                while not self._queue and not self._closing:
                    self._wake.wait(self.flush_period / 4)
                    if self._due(self._clock()):
                        cut = self._cut()
                        if cut is not None:
                            self._queue.append(cut)
                if not self._queue:
                    return          # closing, nothing queued
                item = self._queue.popleft()
            self._write(*item)


def _load(path) -> tuple:
    """(arrays, columns, axes) of one npz log file."""
    with np.load(path, allow_pickle=False) as data:
        keys = list(data.keys())
        arrays = {k: data[k] for k in keys
                  if not k.endswith((COLUMNS, AXES)) and k != "format"}
        columns = {k[:-len(COLUMNS)]: [str(c) for c in data[k]]
                   for k in keys if k.endswith(COLUMNS)}
        axes = {k[:-len(AXES)]: str(data[k]) for k in keys
                if k.endswith(AXES)}
    return arrays, columns, axes


# What reading a damaged npz can raise (a truncated zip, a truncated member,
# a corrupt header or deflate stream).
_DAMAGED = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile,
            zlib.error)


def ReadChunks(folder, *, axes_out: bool = False) -> tuple:
    """Reassembles a :class:`LogWriter` folder: ``(arrays, columns,
    report)`` with each array the concatenation of its chunks along axis
    0. An unreadable chunk (cut short by a crash mid-write, which the
    atomic rename makes unlikely, or damaged later) is skipped, so the
    others still read: ``report`` lists ``chunks`` (read), ``skipped``
    ([(file name, error)]) and ``missing`` (indices without a file before
    the last one: a write that failed). ``axes_out`` adds ``report["axes"]``.
    Raises FileNotFoundError without a header and ValueError when a chunk
    disagrees with it."""
    folder = Path(folder)
    if not (folder / HEADER).is_file():
        raise FileNotFoundError(f"{folder} holds no log header ({HEADER})")
    _, columns, axes = _load(folder / HEADER)
    parts = {name: [] for name in columns}
    report = dict(chunks=0, skipped=[], missing=[])
    indices = []
    for path in sorted(folder.glob(CHUNK_PREFIX + "*.npz")):
        stem = path.stem[len(CHUNK_PREFIX):]
        if not stem.isdigit():
            continue
        indices.append(int(stem))
        try:
            with np.load(path, allow_pickle=False) as data:
                chunk = {k: data[k] for k in data.keys()}
        except _DAMAGED as e:
            report["skipped"].append((path.name, f"{type(e).__name__}: {e}"))
            continue
        for name, value in chunk.items():
            if name not in columns:
                raise ValueError(f"{path.name}: array '{name}' is not in "
                                 f"the header")
            width = 1 if value.ndim <= 1 else value.shape[1]
            if width != len(columns[name]):
                raise ValueError(f"{path.name}: '{name}' of shape "
                                 f"{value.shape} for {len(columns[name])} "
                                 "column names")
            parts[name].append(value)
        report["chunks"] += 1
    if indices:
        present = set(indices)
        report["missing"] = [i for i in range(max(indices))
                             if i not in present]
    arrays = {name: np.concatenate(p) for name, p in parts.items() if p}
    columns = {name: columns[name] for name in arrays}
    if axes_out:
        report["axes"] = {k: v for k, v in axes.items() if k in arrays}
    return arrays, columns, report


def ReadLog(path) -> tuple:
    """``(arrays, columns)`` of a log: a ``log.npz`` file, a chunk folder,
    or an output folder holding either (``log.npz`` first; the chunks
    when it is missing or unreadable, i.e. after a crash)."""
    path = Path(path)
    if path.is_file():
        return LoadLog(path)
    if (path / HEADER).is_file():
        arrays, columns, _ = ReadChunks(path)
        return arrays, columns
    if (path / "log.npz").is_file():
        try:
            return LoadLog(path / "log.npz")
        except _DAMAGED:
            if not (path / CHUNK_DIR / HEADER).is_file():
                raise
    if (path / CHUNK_DIR / HEADER).is_file():
        arrays, columns, _ = ReadChunks(path / CHUNK_DIR)
        return arrays, columns
    raise FileNotFoundError(f"no log in {path} (log.npz or {CHUNK_DIR}/)")


def _Strict(value):
    """``value`` with numpy scalars and arrays as Python ones and every
    NaN or infinity as None, through dicts, lists and tuples."""
    if isinstance(value, dict):
        return {key: _Strict(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_Strict(item) for item in value]
    if isinstance(value, np.ndarray):
        return _Strict(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def JsonText(data) -> str:
    """``data`` as strict JSON text (RFC 8259, which has no NaN or
    infinity: those are written as null, so any JSON parser reads it),
    indented, with a final newline: every summary the package writes or
    prints goes through here."""
    return json.dumps(_Strict(data), indent=2, default=JsonDefault,
                      allow_nan=False) + "\n"


def JsonDefault(value):
    """``json.dumps(..., default=JsonDefault)`` for the summaries: numpy
    scalars as numbers or booleans, arrays as lists, anything else as its
    string."""
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)
