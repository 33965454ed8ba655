"""What MAVLink 2 signing costs the autopilot link on this machine:

- per message [µs]: packing a SET_POSITION_TARGET_LOCAL_NED (the set-point
  the link streams) unsigned and signed (``Signing.stamp`` + pymavlink's
  SHA-256 signature), and receiving an ATTITUDE datagram through the
  link's whole receive path (parse, signature check, handling) on an
  unsigned and on a signed link;
- on the link's loop: the link against an in-process autopilot stand-in on
  loopback UDP (HEARTBEAT 4 Hz, ATTITUDE 100 Hz, LOCAL_POSITION_NED 50 Hz,
  signed when the link is) with a controller commanding at 20 Hz, for
  ``--seconds``, unsigned then signed: the send loop's tick duration and
  the latency from ``command()`` to the set-point leaving the socket.

Writes JSON with the load average and CPU count it ran under.

    python analysis/benchmark_signing.py [--out out/benchmark_signing.json]
        [--repeats 20000] [--seconds 5]
"""

import argparse
import os
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.analysis.machine import MachineInfo, Remeasure
from uam_drake.hardware import mavlink_link as ml
from uam_drake.hardware import mavlink_signing as ms
from uam_drake.hardware.config import MavlinkConfig, MavlinkSigningConfig
from uam_drake.logfile import JsonText

KEY = bytes(range(32))


def _us(seconds) -> dict:
    us = 1e6 * np.asarray(seconds, float)
    return dict(mean=float(us.mean()), p50=float(np.percentile(us, 50)),
                p95=float(np.percentile(us, 95)), max=float(us.max()),
                n=int(us.size))


def _config(key_file, **extra) -> MavlinkConfig:
    signing = (MavlinkSigningConfig(key_file=key_file) if key_file
               else MavlinkSigningConfig())
    return MavlinkConfig(connection="udpin:127.0.0.1:0", engage=True,
                         preflight_stream=1.0, signing=signing, **extra)


def Pack(repeats: int) -> dict:
    """Packing one set-point, unsigned and signed."""
    out = {}
    for signed in (False, True):
        mav = mavlink.MAVLink(None, 1, 191)
        signing = None
        if signed:
            signing = ms.Signing(KEY)
            signing.attach(mav)
        times = []
        for k in range(repeats):
            start = time.perf_counter()
            if signing is not None:
                signing.stamp(mav)
            mav.set_position_target_local_ned_encode(
                k, 1, 1, 8, 1479, 0, 0, 0, 0.1, 0.2, 0.3, 0, 0, 0, 0,
                0.05).pack(mav)
            times.append(time.perf_counter() - start)
        out["signed" if signed else "unsigned"] = _us(times)
    out["overhead_us"] = out["signed"]["mean"] - out["unsigned"]["mean"]
    return out


class _Null:
    datagrams = True
    peer = ("127.0.0.1", 1)

    def accepts(self, sender):
        return True

    def pin(self, sender):
        pass

    def send(self, data):
        return True

    def close(self):
        pass


def Receive(repeats: int, key_file: str) -> dict:
    """One ATTITUDE datagram through AutopilotLink._receive."""
    out = {}
    for signed in (False, True):
        link = ml.AutopilotLink(_config(key_file if signed else ""))
        link._transport = _Null()
        mav = mavlink.MAVLink(None, 1, 1)
        if signed:
            ms.Signing(KEY, 1).attach(mav)
        frames = []
        for k in range(repeats):
            mav.signing.timestamp += 1
            frames.append(bytes(mav.attitude_encode(
                k, 0.01, 0.02, 0.03, 0.1, 0.2, 0.3).pack(mav)))
        times = []
        for data in frames:
            start = time.perf_counter()
            link._receive(data, ("127.0.0.1", 2))
            times.append(time.perf_counter() - start)
        snap = link.latest()
        assert snap.received == repeats, snap
        out["signed" if signed else "unsigned"] = _us(times)
    out["overhead_us"] = out["signed"]["mean"] - out["unsigned"]["mean"]
    return out


class _Autopilot:
    """HEARTBEAT (4 Hz, offboard and armed once asked), ATTITUDE 100 Hz,
    LOCAL_POSITION_NED 50 Hz to the link's port; acknowledges commands."""

    def __init__(self, port: int, key: bytes = None):
        self.link = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.002)
        self.mav = mavlink.MAVLink(None, 1, 1)
        self.signing = None
        if key is not None:
            self.signing = ms.Signing(key, 1)
            self.signing.attach(self.mav)
        self.base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.custom_mode = 3 << 16
        self.setpoint_times = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def send(self, m):
        if self.signing is not None:
            self.signing.stamp(self.mav)
        self.sock.sendto(bytes(m.pack(self.mav)), self.link)

    def _run(self):
        t0 = time.monotonic()
        due = dict(hb=t0, att=t0, pos=t0)
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        while not self._stop.is_set():
            now = time.monotonic()
            boot = int(1e3 * (now - t0))
            for name, period, make in (
                    ("hb", 0.25, lambda: self.mav.heartbeat_encode(
                        2, 12, self.base_mode, self.custom_mode, 4)),
                    ("att", 0.01, lambda: self.mav.attitude_encode(
                        boot, 0, 0, 0, 0, 0, 0)),
                    ("pos", 0.02, lambda: self.mav.local_position_ned_encode(
                        boot, 0, 0, -1, 0, 0, 0))):
                if now >= due[name]:
                    due[name] = max(due[name] + period, now)
                    self.send(make())
            try:
                data = self.sock.recv(65535)
            except (socket.timeout, OSError):
                continue
            for m in parser.parse_buffer(data) or []:
                kind = m.get_type()
                if kind == "SET_POSITION_TARGET_LOCAL_NED":
                    self.setpoint_times.append(time.monotonic())
                elif kind == "COMMAND_LONG":
                    if m.command == mavlink.MAV_CMD_DO_SET_MODE:
                        self.custom_mode = int(m.param2) << 16
                    elif m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                        self.base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                    self.send(self.mav.command_ack_encode(m.command, 0, 0,
                                                          0, 0, 0))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def LinkLoop(seconds: float, key_file: str) -> dict:
    """The link's send-loop tick duration and command → wire latency,
    unsigned and signed, against the stand-in at the real rates."""
    out = {}
    for signed in (False, True):
        link = ml.AutopilotLink(_config(key_file if signed else ""))
        ticks, latencies = [], []
        original_tick = link._tick

        def tick(now):
            start = time.perf_counter()
            try:
                return original_tick(now)
            finally:
                ticks.append(time.perf_counter() - start)
        link._tick = tick
        link.start()
        transport = link.transport
        original_send = transport.send
        pending = {}

        def send(data):
            ok = original_send(data)
            if pending.get("t") is not None and data[7] == 84 and \
                    data[8] == 0 and data[9] == 0:    # SET_POSITION_TARGET
                latencies.append(time.perf_counter() - pending.pop("t"))
            return ok
        transport.send = send
        with _Autopilot(transport.local_address[1],
                        KEY if signed else None) as autopilot:
            deadline = time.monotonic() + 10.0
            while not link.latest().engaged and time.monotonic() < deadline:
                time.sleep(0.01)
            engaged = link.latest().engaged
            ticks.clear()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                pending["t"] = time.perf_counter()
                link.command([0.1, 0.0, 0.0, 0.0])
                time.sleep(0.05)
            snap = link.latest()
        link.stop()
        out["signed" if signed else "unsigned"] = dict(
            engaged=engaged, tick_us=_us(ticks),
            command_to_wire_us=_us(latencies),
            attitude_rate_hz=snap.attitude_rate,
            setpoint_rate_hz=snap.setpoint_rate,
            signing_counts=snap.signing_counts,
            rejected=snap.rejected)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/benchmark_signing.json")
    parser.add_argument("--repeats", type=int, default=20000)
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        key_file = os.path.join(folder, "k.key")
        ms.WriteSigningKey(key_file, KEY)
        results = dict(
            machine=MachineInfo(),
            pack_setpoint=Pack(args.repeats),
            receive_attitude=Receive(args.repeats, key_file),
            link_loop=LinkLoop(args.seconds, key_file))
    Remeasure(results["machine"])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(JsonText(results))
    loop = results["link_loop"]
    print(f"pack +{results['pack_setpoint']['overhead_us']:.1f} µs, "
          f"receive +{results['receive_attitude']['overhead_us']:.1f} µs "
          f"per message; command→wire p50 "
          f"{loop['unsigned']['command_to_wire_us']['p50']:.0f} → "
          f"{loop['signed']['command_to_wire_us']['p50']:.0f} µs")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
