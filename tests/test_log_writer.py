"""The flight logs that survive a crash: the chunked append-only log
(:class:`uam_drake.logfile.LogWriter`, read back by ``ReadChunks`` /
``ReadLog``) and the MAVLink telemetry log
(:class:`uam_drake.hardware.mavlink_transport.TelemetryLog`), with injected
clocks; a crash is imitated by cutting files short."""

import os
import struct
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from uam_drake import logfile
from uam_drake.logfile import (
    CHUNK_DIR, HEADER, LoadLog, LogWriter, ReadChunks, ReadLog)
from uam_drake.hardware.mavlink_transport import TelemetryLog


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t
        self._lock = threading.Lock()

    def __call__(self) -> float:
        with self._lock:
            return self.t

    def advance(self, dt: float):
        with self._lock:
            self.t += dt


COLUMNS = dict(time=["time [s]"], pose=["x [m]", "y [m]"],
               grid=["row 0", "row 1"], event_text=["text"])
AXES = dict(grid="sample, row, column [-]")


# The clock's step between rows: a binary fraction, so 8 steps are exactly
# the flush period.
STEP = 0.0625


def row(i: int) -> dict:
    return dict(time=STEP * i, pose=[i, -i],
                grid=np.arange(6.0).reshape(2, 3) + i)


def chunk_files(folder):
    return sorted(p.name for p in folder.glob("chunk_*.npz"))


# ----------------------------------------------------------------------------
# LogWriter.

def test_writer_cuts_a_chunk_every_flush_period_of_its_clock(tmp_path):
    clock = FakeClock()
    folder = tmp_path / CHUNK_DIR
    w = LogWriter(folder, COLUMNS, AXES, flush_period=0.5, clock=clock,
                  background=False)
    assert (folder / HEADER).is_file() and not chunk_files(folder)
    for i in range(8):              # 0 … 0.4375 s: not due yet
        w.append(**row(i))
        clock.advance(STEP)
    assert not chunk_files(folder)
    w.append(**row(8))              # the oldest row is 0.5 s old: a chunk
    assert chunk_files(folder) == ["chunk_000000.npz"]
    clock.advance(STEP)
    w.append(**row(9), event_text="engaged")    # another rate, a string
    clock.advance(7 * STEP)
    w.append(**row(10))             # the oldest pending is 0.4375 s old
    assert len(chunk_files(folder)) == 1
    clock.advance(STEP)
    w.append(**row(11))
    assert len(chunk_files(folder)) == 2
    # The chunks as they are on disk (the process could die here).
    arrays, columns, report = ReadChunks(folder)
    assert report == dict(chunks=2, skipped=[], missing=[])
    np.testing.assert_allclose(arrays["time"], STEP * np.arange(12))
    assert arrays["grid"].shape == (12, 2, 3)
    assert arrays["grid"][11, 1, 2] == 5.0 + 11
    assert list(arrays["event_text"]) == ["engaged"]
    assert columns["pose"] == ["x [m]", "y [m]"]
    # Readable with numpy alone: the header names the columns.
    header = np.load(folder / HEADER)
    assert list(header["pose.columns"]) == ["x [m]", "y [m]"]
    assert str(header["grid.axes"]) == AXES["grid"]
    first = np.load(folder / "chunk_000000.npz")
    assert first["time"].shape == (9,) and "event_text" not in first
    assert w.stats()["chunks"] == 2 and w.stats()["rows"]["time"] == 12


def test_writer_close_consolidates_a_self_describing_log(tmp_path):
    clock = FakeClock()
    folder = tmp_path / CHUNK_DIR
    w = LogWriter(folder, COLUMNS, AXES, clock=clock, background=False)
    for i in range(25):
        w.append(**row(i))
        clock.advance(2 * STEP)
    w.append(event_text="landed")
    path = w.close(consolidate=tmp_path / "log.npz")
    assert path == tmp_path / "log.npz"
    assert not folder.exists()      # the chunks are gone once consolidated
    arrays, columns = LoadLog(path)
    np.testing.assert_allclose(arrays["time"], STEP * np.arange(25))
    assert list(arrays["event_text"]) == ["landed"]
    raw = np.load(path)
    for name in arrays:
        assert name + ".columns" in raw.files
    assert str(raw["grid.axes"]) == AXES["grid"]
    assert ReadLog(tmp_path)[0].keys() == arrays.keys()
    with pytest.raises(RuntimeError, match="closed"):
        w.append(**row(0))


def test_a_chunk_cut_short_by_a_crash_leaves_the_others_readable(tmp_path):
    clock = FakeClock()
    folder = tmp_path / CHUNK_DIR
    w = LogWriter(folder, COLUMNS, AXES, clock=clock, background=False)
    for i in range(28):             # three chunks of 9 rows, 1 pending
        w.append(**row(i))
        clock.advance(STEP)
    assert chunk_files(folder) == [f"chunk_00000{i}.npz" for i in range(3)]
    # The process dies while the third chunk is being written: its bytes
    # stop in the middle (the rename makes this unlikely; damage later
    # on the card has the same effect), and a temporary file is left.
    last = folder / "chunk_000002.npz"
    data = last.read_bytes()
    last.write_bytes(data[:len(data) // 2])
    (folder / ".chunk_000003.npz.tmp").write_bytes(data[:100])
    arrays, columns, report = ReadChunks(folder)
    np.testing.assert_allclose(arrays["time"], STEP * np.arange(18))
    assert [name for name, _ in report["skipped"]] == ["chunk_000002.npz"]
    assert report["chunks"] == 2
    # ReadLog on the run's folder (no log.npz: a crash) reads the chunks.
    arrays, _ = ReadLog(tmp_path)
    assert len(arrays["time"]) == 18
    # An empty (zero-byte) chunk and a missing index are reported too.
    (folder / "chunk_000004.npz").write_bytes(b"")
    _, _, report = ReadChunks(folder)
    assert report["missing"] == [3]
    assert {n for n, _ in report["skipped"]} == {"chunk_000002.npz",
                                                 "chunk_000004.npz"}


def test_writer_keeps_the_chunks_when_one_is_unreadable_at_close(tmp_path):
    clock = FakeClock()
    folder = tmp_path / CHUNK_DIR
    w = LogWriter(folder, COLUMNS, AXES, clock=clock, background=False)
    for i in range(19):             # chunks of rows 0-8, 9-17; 18 at close
        w.append(**row(i))
        clock.advance(STEP)
    (folder / "chunk_000000.npz").write_bytes(b"PK\x03\x04 damaged")
    path = w.close(consolidate=tmp_path / "log.npz")
    np.testing.assert_allclose(LoadLog(path)[0]["time"],  # what could be read
                               STEP * np.arange(9, 19))
    assert (folder / "chunk_000001.npz").exists()    # kept for inspection


def test_a_failed_chunk_write_is_counted_and_the_log_goes_on(tmp_path,
                                                             monkeypatch):
    clock = FakeClock()
    w = LogWriter(tmp_path / CHUNK_DIR, COLUMNS, AXES, clock=clock,
                  background=False)
    original = logfile._write_npz_atomically
    calls = []

    def failing_once(path, entries, compressed):
        calls.append(path.name)
        if len(calls) == 1:
            raise OSError(28, "No space left on device")
        original(path, entries, compressed=compressed)
    monkeypatch.setattr(logfile, "_write_npz_atomically", failing_once)
    for i in range(19):
        w.append(**row(i))          # never raises into the flight
        clock.advance(STEP)
    assert len(w.errors) == 1 and "No space" in w.errors[0][1]
    arrays, _, report = ReadChunks(tmp_path / CHUNK_DIR)
    assert report["chunks"] == 1 and report["missing"] == [0]
    np.testing.assert_allclose(arrays["time"], STEP * np.arange(9, 18))


def test_background_writer_cuts_a_chunk_when_the_rows_stop(tmp_path):
    """A hung caller: the writer's thread cuts the pending rows once they
    are a flush period old on the writer's clock."""
    clock = FakeClock()
    folder = tmp_path / CHUNK_DIR
    w = LogWriter(folder, COLUMNS, AXES, flush_period=0.2, clock=clock)
    try:
        for i in range(3):
            w.append(**row(i))
        time.sleep(0.15)
        assert not chunk_files(folder)       # the clock has not moved
        clock.advance(0.2)
        deadline = time.monotonic() + 5.0
        while not chunk_files(folder) and time.monotonic() < deadline:
            time.sleep(0.01)
        arrays, _, _ = ReadChunks(folder)
        np.testing.assert_allclose(arrays["time"], STEP * np.arange(3))
        w.append(**row(3))
    finally:
        w.close(consolidate=tmp_path / "log.npz")
    assert LoadLog(tmp_path / "log.npz")[0]["time"].shape == (4,)


def test_writer_rejects_undocumented_or_inconsistent_rows(tmp_path):
    w = LogWriter(tmp_path / "a", COLUMNS, AXES, background=False)
    with pytest.raises(KeyError, match="'speed' was not declared"):
        w.append(speed=1.0)
    with pytest.raises(ValueError, match="3 .*2 column names|2 column"):
        w.append(pose=[1.0, 2.0, 3.0])
    w.append(pose=[1.0, 2.0])
    with pytest.raises(ValueError, match="the first had"):
        w.append(grid=np.zeros((2, 3)), pose=[[1.0, 2.0]])
    with pytest.raises(ValueError, match="axes"):
        LogWriter(tmp_path / "b", dict(grid=["r0", "r1"]),
                  background=False).append(grid=np.zeros((2, 3)))
    with pytest.raises(FileExistsError, match="already holds a log"):
        LogWriter(tmp_path / "a", COLUMNS, AXES, background=False)
    with pytest.raises(ValueError, match="flush_period"):
        LogWriter(tmp_path / "c", COLUMNS, flush_period=0.0)
    with pytest.raises(FileNotFoundError, match="no log"):
        ReadLog(tmp_path / "c")


# ----------------------------------------------------------------------------
# TelemetryLog.

def messages(n: int) -> list:
    mav = mavlink.MAVLink(None, 1, 1)
    out = []
    for i in range(n):
        m = (mav.heartbeat_encode(2, 12, 0, 0, 4) if i % 3 == 0 else
             mav.attitude_encode(10 * i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
        out.append(bytes(m.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


def parse_tlog(path) -> list:
    log = mavutil.mavlink_connection(str(path))
    out = []
    while True:
        m = log.recv_match()
        if m is None:
            return out
        out.append(m)


def test_tlog_is_timestamped_raw_messages_written_when_flushed(tmp_path):
    clock = FakeClock(1_700_000_000.25)
    path = tmp_path / "flight.tlog"
    tlog = TelemetryLog(path, clock=clock, background=False)
    raw = messages(6)
    for i, data in enumerate(raw):
        tlog.record(data, sent=i % 2 == 0)
        clock.advance(0.01)
    assert path.read_bytes() == b""          # buffered until a flush
    c = tlog.counts()
    assert (c["sent"], c["received"], c["flushed_bytes"]) == (3, 3, 0)
    tlog.flush()
    data = path.read_bytes()
    expected = b"".join(
        struct.pack(">Q", int((1_700_000_000.25 + 0.01 * i) * 1e6)) + m
        for i, m in enumerate(raw))
    assert data == expected
    c = tlog.counts()
    assert (c["flushed_sent"], c["flushed_received"],
            c["flushed_bytes"]) == (3, 3, len(data))
    tlog.close()
    parsed = parse_tlog(path)
    assert [m.get_type() for m in parsed] == [
        "HEARTBEAT", "ATTITUDE", "ATTITUDE"] * 2
    np.testing.assert_allclose([m._timestamp for m in parsed],
                               1_700_000_000.25 + 0.01 * np.arange(6),
                               atol=2e-6)
    tlog.record(raw[0], sent=True)           # after close: ignored
    assert tlog.counts()["sent"] == 3


def test_tlog_cut_mid_record_still_parses_every_whole_record(tmp_path):
    path = tmp_path / "flight.tlog"
    tlog = TelemetryLog(path, clock=FakeClock(1_700_000_000.0),
                        background=False)
    for data in messages(9):
        tlog.record(data, sent=False)
    tlog.close()
    data = path.read_bytes()
    path.write_bytes(data[:-5])               # a crash in the last write
    assert len(parse_tlog(path)) == 8


def test_tlog_background_flush_and_a_failed_write(tmp_path, monkeypatch):
    path = tmp_path / "flight.tlog"
    tlog = TelemetryLog(path, flush_period=0.05)
    try:
        for data in messages(4):
            tlog.record(data, sent=True)
        deadline = time.monotonic() + 5.0
        while (tlog.counts()["flushed_sent"] < 4
               and time.monotonic() < deadline):
            time.sleep(0.01)
        assert tlog.counts()["flushed_bytes"] == path.stat().st_size > 0
        # A full disk: the records are dropped and counted, nothing raises.
        def disk_full(fd, data):
            raise OSError(28, "No space left on device")
        monkeypatch.setattr(os, "write", disk_full)
        tlog.record(messages(1)[0], sent=False)
        tlog.flush()
        monkeypatch.undo()
        c = tlog.counts()
        assert c["dropped"] == 1 and c["errors"] == 1
        tlog.record(messages(1)[0], sent=False)
    finally:
        tlog.close()
    c = tlog.counts()
    assert (c["flushed_sent"], c["flushed_received"]) == (4, 1)
    assert len(parse_tlog(path)) == 5
