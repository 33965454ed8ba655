"""End to end over MAVLink, loopback only: ``uam-drake sitl`` (the simulated
station as a PX4-like vehicle, the arm on a Dynamixel pseudo-terminal, the
camera as an MJPEG stream) and ``uam-drake deploy`` (the unchanged
controller half against the hardware station).

- the mission completes its servo phase, directly and through a MAVProxy
  router;
- a hung controller → the vehicle receives zero set-points within 0.3 s of
  the controller's last update; a killed deploy process → the vehicle's own
  offboard-loss failsafe 1 s after the last set-point (COM_OBL_RC_ACT 0,
  Position mode, which with no RC is NAV_RCL_ACT's action, by default
  Return: it flies home, lands and disarms);
- the vehicle's heartbeats stop → deploy reports unhealthy within 3.5 s and
  commands no motion afterwards.

Every process and wait is bounded; ports are free ones on 127.0.0.1. The
failsafe tests put a recording UDP relay (``MavlinkTap``) between the two
sides.

Speed-up: the PX4 flights without rendering (the lost heartbeat, the
killed deploy, SIGKILL and SIGTERM) fly at ``sitl --speedup``
:data:`SPEEDUP` (the hardware file carries it to deploy); their wall-clock
bounds are flight-time bounds divided by it, or on the SITL's own clock.
Real time: the ArduPilot ones (:func:`flight_speedup`), the rendered missions (the
SITL's software render, about 35 ms a frame here, caps the SITL alone at
1.3 x real time at 20 frames per simulated second; without rendering it
reaches about 6 x) and the hung controller (its 0.3 s is the latency of
deploy's threads on the wall clock, kept as it is).
"""

import json
import math
import os
import re
import select
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.scenario import LoadScenario

SITL_START_TIMEOUT = 60.0   # [s] until the SITL has written its hardware file
# [s] deploy's --duration and the process timeout for a whole mission: the
# simulated default mission lands at 39.5 s with its precision hold (21.5 s
# without; docs/precision_hold.md), deploy's take-off over MAVLink takes
# longer, and deploy ends 1 s after landing, so the bound only costs time
# when a run goes wrong.
MISSION_DURATION = 90.0
MISSION_TIMEOUT = 150.0
# The speed-up of the unrendered flights (see the module docstring; 2 is
# what this 2-core machine sustained beside other work, load average 10:
# at 4 the SITL fell to 2.4 x and the heartbeat and arm-bus staleness
# margins, a quarter of their real-time size on the wall clock, broke).
# UAM_E2E_SPEEDUP overrides it.
SPEEDUP = float(os.environ.get("UAM_E2E_SPEEDUP", "2"))
# The seed of the lossy-link flight's fault shim (UAM_E2E_LINK_SEED
# overrides it, to fly other draws of the same faults).
LINK_SEED = int(os.environ.get("UAM_E2E_LINK_SEED", "3"))


def flight_speedup(autopilot: str) -> float:
    """The speed-up of an unrendered flight against ``autopilot``: PX4's
    at :data:`SPEEDUP`; ArduPilot's at real time (its GUIDED engage, the
    longer one, lost the vehicle's heartbeat at 2 x and 3 x on this machine
    under load, not yet understood: docs/hardware.md §7)."""
    return SPEEDUP if autopilot == "px4" else 1.0

# One flight at a time (pytest-xdist's loadgroup, pyproject.toml): each is
# a SITL and a deploy process pacing themselves by the wall clock, and two
# at once beside the other tests load two cores three times over.
pytestmark = pytest.mark.xdist_group("real-time flights")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cli(*args) -> list:
    return [sys.executable, "-m", "uam_drake.cli", *map(str, args)]


def stop(process: subprocess.Popen, timeout: float = 15.0):
    """SIGINT (clean shutdown), then kill after ``timeout``."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5.0)


class Sitl:
    """``uam-drake sitl`` in a subprocess, sending MAVLink to ``port``."""

    def __init__(self, folder: Path, port: int, *, render: bool,
                 duration: float, autopilot: str = "px4",
                 signing_key: Path = None, scenario: str = None,
                 speedup: float = 1.0, extra: tuple = ()):
        self.hardware_file = folder / "hardware.yaml"
        self.log_path = folder / "sitl.log"
        self.log = open(self.log_path, "w")
        args = ["sitl", "--autopilot", autopilot,
                "--mavlink", f"udpout:127.0.0.1:{port}",
                "--write-hardware", self.hardware_file,
                "--duration", duration, "--speedup", speedup,
                "--out", folder / "sitl"]
        if scenario is not None:
            args.append(scenario)
        if signing_key is not None:
            args += ["--signing-key", signing_key]
        if not render:
            args.append("--no-render")
        args += list(extra)
        self.process = subprocess.Popen(cli(*args), stdout=self.log,
                                        stderr=subprocess.STDOUT)
        deadline = time.monotonic() + SITL_START_TIMEOUT
        while not self.hardware_file.exists():
            if self.process.poll() is not None:
                raise RuntimeError("uam-drake sitl exited: " + (
                    folder / "sitl.log").read_text()[-2000:])
            if time.monotonic() > deadline:
                stop(self.process)
                raise TimeoutError("uam-drake sitl did not come up")
            time.sleep(0.1)

    def autopilot_in_hardware_file(self) -> str:
        return LoadScenario(self.hardware_file).hardware.mavlink.autopilot

    def close(self):
        stop(self.process)
        self.log.close()


@pytest.fixture
def sitl_factory(tmp_path):
    started = []

    def make(port, render=True, duration=120.0, autopilot="px4",
             signing_key=None, scenario=None, speedup=1.0, extra=()):
        sitl = Sitl(tmp_path, port, render=render, duration=duration,
                    autopilot=autopilot, signing_key=signing_key,
                    scenario=scenario, speedup=speedup, extra=extra)
        started.append(sitl)
        return sitl
    yield make
    for sitl in started:
        sitl.close()


def reroute(hardware_file: Path, companion_port: int, path: Path) -> Path:
    """A copy of the SITL's hardware file whose MAVLink connection listens
    on ``companion_port`` (for a relay or router in between)."""
    text, count = re.subn(r"udpin:127\.0\.0\.1:\d+",
                          f"udpin:127.0.0.1:{companion_port}",
                          hardware_file.read_text(), count=1)
    assert count == 1, "no MAVLink connection in the hardware file"
    path.write_text(text)
    return path


def run_deploy(hardware_file: Path, out: Path, duration: float,
               timeout: float) -> dict:
    result = subprocess.run(
        cli("deploy", hardware_file, "--engage", "--duration", duration,
            "--out", out,
            "--quiet"), capture_output=True, text=True, timeout=timeout)
    assert (out / "summary.json").exists(), result.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    summary["returncode"] = result.returncode
    return summary


def assert_servo_completed(summary: dict):
    why = json.dumps({k: summary.get(k) for k in (
        "returncode", "start_error", "exit_reason", "phases_visited",
        "health_events",
        "arm_outages", "overruns", "max_lag_ms")}, default=str)
    assert summary["returncode"] == 0, why
    assert summary["servo_reached"] and summary["servo_success"], why
    assert not summary["aborted"], why
    assert summary["link"]["engaged_ever"] and summary["healthy_final"], why
    assert summary["link"]["rejected"] == 0, why


# ----------------------------------------------------------------------------
# The mission over MAVLink.

AUTOPILOTS = ["px4", "ardupilot"]


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_sitl_and_deploy_complete_the_servo(sitl_factory, tmp_path,
                                            autopilot):
    """The whole mission over MAVLink against each personality: take-off
    (PX4: offboard climb; ArduPilot: GUIDED NAV_TAKEOFF, then set-points),
    approach, the servo on the rendered camera, landing."""
    port = free_udp_port()
    sitl = sitl_factory(port, autopilot=autopilot)
    summary = run_deploy(sitl.hardware_file, tmp_path / "deploy",
                         MISSION_DURATION, timeout=MISSION_TIMEOUT)
    assert_servo_completed(summary)
    assert summary["phase_reached"] == "landed"
    assert sitl.autopilot_in_hardware_file() == autopilot
    # The flight's calibration, read as OpenCV reads one, is the SITL
    # camera's (the default: α 800 px, the image centre, no distortion).
    import cv2
    storage = cv2.FileStorage(str(tmp_path / "deploy" /
                                  summary["camera_estimate_file"]),
                              cv2.FILE_STORAGE_READ)
    K = storage.getNode("camera_matrix").mat()
    D = storage.getNode("distortion_coefficients").mat().reshape(-1)
    assert (storage.getNode("image_width").real(),
            storage.getNode("image_height").real()) == (640, 480)
    storage.release()
    assert abs(K[0, 0] / 800.0 - 1.0) < 0.01, K
    assert np.hypot(K[0, 2] - 319.5, K[1, 2] - 239.5) < 3.0, K
    assert abs(D[0]) < 0.03 and D.size == 5, D
    assert summary["principal_point_estimate"] == [K[0, 2], K[1, 2]]


def no_hold_scenario(folder: Path) -> Path:
    """The default mission without its precision hold, for the tests of
    the link itself (signing, a router): they need the servo and the
    landing over MAVLink, not the hold, which
    test_sitl_and_deploy_complete_the_servo flies."""
    import uam_drake.scenarios
    default = Path(uam_drake.scenarios.__path__[0]) / "default.yaml"
    text = default.read_text()
    assert "\nmission:\n" in text and "hold_duration" not in text
    path = folder / "no_hold.yaml"
    path.write_text(text.replace("\nmission:\n",
                                 "\nmission:\n  hold_duration: 0.0\n"))
    assert LoadScenario(path).mission.hold_duration == 0.0
    return path


def sitl_local_port(sitl) -> int:
    """The local port of the SITL's offboard link (from its start line)."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        found = re.search(r"offboard udpout:\S+ \(from 127\.0\.0\.1:(\d+)\)",
                          sitl.log_path.read_text())
        if found:
            return int(found.group(1))
        time.sleep(0.1)
    raise AssertionError("no offboard link in the SITL's log")


def deploy_has_sent(tlog: Path) -> bool:
    """Whether ``tlog`` (a flight.tlog being written) holds a message sent
    by deploy (system 1, component 191)."""
    from pymavlink import mavutil
    if not tlog.exists() or tlog.stat().st_size == 0:
        return False
    log = mavutil.mavlink_connection(str(tlog))
    try:
        while True:
            m = log.recv_match()
            if m is None:
                return False
            if (m.get_srcSystem(), m.get_srcComponent()) == (1, 191):
                return True
    except Exception:
        return False
    finally:
        log.close()


class Intruder:
    """A process without the key (unsigned, or signed with another key)
    sending what would take the vehicle over, to the SITL's offboard port,
    10 times a second until stopped: LAND and RTL by command, disarm
    (forced), offboard/GUIDED by SET_MODE, descending set-points."""

    def __init__(self, port: int, key: bytes = None, after: Path = None):
        from uam_drake.hardware.mavlink_signing import Signing
        self.target = ("127.0.0.1", port)
        self.after = after
        self.mav = mavlink.MAVLink(None, 1, 191)   # deploy's own ids
        self.signing = None
        if key is not None:
            self.signing = Signing(key, 0)
            self.signing.attach(self.mav)
        self.sent = 0
        self.acks = 0
        self._stop = threading.Event()
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._socket.bind(("127.0.0.1", 0))
        self._socket.setblocking(False)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        e = self.mav
        messages = [
            lambda: e.command_long_encode(1, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0),
            lambda: e.command_long_encode(1, 1, 20, 0, 0, 0, 0, 0, 0, 0, 0),
            lambda: e.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0,
                                          0, 0),
            lambda: e.set_mode_encode(1, 1, 9),
            lambda: e.set_position_target_local_ned_encode(
                0, 1, 1, 8, 1479, 0, 0, 0, 0, 0, 2.0, 0, 0, 0, 0, 0)]
        # Only once deploy has talked to the vehicle (its flight.tlog holds
        # one of its own messages): the SITL, as PX4, answers the first
        # peer for good, and an intruder talking first would take the
        # replies (not the control) away.
        while not self._stop.wait(0.2):
            if deploy_has_sent(self.after):
                break
        k = 0
        while not self._stop.wait(0.1):
            if self.signing is not None:
                self.signing.stamp(e)
            self._socket.sendto(bytes(messages[k % len(messages)]().pack(e)),
                                self.target)
            self.sent += 1
            k += 1
            try:
                while self._socket.recv(65535):
                    self.acks += 1
            except (BlockingIOError, OSError):
                pass

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self._socket.close()


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_signed_sitl_and_deploy_fly_the_mission_past_intruders(
        sitl_factory, tmp_path, autopilot):
    """`uam-drake sitl --signing-key` and `uam-drake deploy` with the same
    key (named in the written hardware file) fly the mission (without
    its precision hold), every
    message signed both ways, while an unsigned and a wrongly keyed sender
    stream LAND, RTL, forced disarm, mode changes and descents at the
    vehicle: nothing of theirs is answered or obeyed (the vehicle counts
    them as dropped)."""
    from uam_drake.hardware.mavlink_signing import WriteSigningKey
    key_file = tmp_path / "signing.key"
    WriteSigningKey(key_file)
    port = free_udp_port()
    sitl = sitl_factory(port, autopilot=autopilot, signing_key=key_file,
                        scenario=no_hold_scenario(tmp_path))
    hardware = LoadScenario(sitl.hardware_file).hardware.mavlink
    assert hardware.signing.key_file == str(key_file)
    target = sitl_local_port(sitl)
    tlog = tmp_path / "deploy" / "flight.tlog"
    intruders = [Intruder(target, after=tlog),
                 Intruder(target, key=bytes(32), after=tlog)]
    try:
        summary = run_deploy(sitl.hardware_file, tmp_path / "deploy",
                             MISSION_DURATION, timeout=MISSION_TIMEOUT)
    finally:
        for intruder in intruders:
            intruder.close()
    assert_servo_completed(summary)
    assert summary["phase_reached"] == "landed"
    link = summary["link"]
    assert link["signing"] and link["signing_counts"]["signed"] >= \
        link["received"] > 1000
    assert sum(link["signing_counts"].get(k, 0) for k in (
        "bad_signature", "replayed", "stale", "unsigned_rejected")) == 0
    assert all(i.sent > 100 and i.acks == 0 for i in intruders)
    sitl.close()
    stats = json.loads(sitl.log_path.read_text()[
        sitl.log_path.read_text().index("\n{") + 1:])
    assert stats["signing"]["unsigned_rejected"] >= intruders[0].sent - 5
    assert stats["signing"]["bad_signature"] >= intruders[1].sent - 5


def mavproxy_command():
    script = Path(sys.executable).with_name("mavproxy.py")
    if script.exists():
        return [sys.executable, str(script)]
    found = shutil.which("mavproxy.py")
    return [found] if found else None


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_sitl_and_deploy_through_a_mavproxy_router(sitl_factory, tmp_path,
                                                   autopilot):
    """vehicle → udpout → MAVProxy (master udpin) → udpout → deploy
    (udpin); deploy's replies go back the same way."""
    command = mavproxy_command()
    if command is None:
        pytest.skip("MAVProxy is not installed (README: pip install "
                    "--no-deps MAVProxy)")
    vehicle_port, companion_port = free_udp_port(), free_udp_port()
    router_log = open(tmp_path / "mavproxy.log", "w")
    router = subprocess.Popen(
        command + [f"--master=udpin:127.0.0.1:{vehicle_port}",
                   f"--out=udpout:127.0.0.1:{companion_port}", "--daemon",
                   "--non-interactive", "--default-modules=",
                   f"--state-basedir={tmp_path}"],
        stdout=router_log, stderr=subprocess.STDOUT, cwd=tmp_path)
    try:
        sitl = sitl_factory(vehicle_port, autopilot=autopilot,
                            scenario=no_hold_scenario(tmp_path))
        routed = reroute(sitl.hardware_file, companion_port,
                         tmp_path / "routed.yaml")
        summary = run_deploy(routed, tmp_path / "deploy", MISSION_DURATION,
                             timeout=MISSION_TIMEOUT)
    finally:
        stop(router)
        router_log.close()
    assert_servo_completed(summary)


def tlog_sequence_loss(tlog: Path, sender=(1, 1)) -> tuple:
    """(distinct messages, missing ones, repeats) of ``sender``'s messages
    in a flight.tlog, from MAVLink's 8-bit sequence number unwrapped to the
    nearest count after the newest (a message late by fewer than 128 is
    placed back where it was sent): missing = the span of the counts less
    the distinct ones."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog))
    counts, top, total = set(), None, 0
    try:
        while True:
            m = log.recv_match()
            if m is None:
                break
            if (m.get_srcSystem(), m.get_srcComponent()) != sender:
                continue
            total += 1
            seq = m.get_seq()
            if top is None:
                top = seq
            step = (seq - top) % 256
            k = top + step if step < 128 else top + step - 256
            counts.add(k)
            top = max(top, k)
    finally:
        log.close()
    span = max(counts) - min(counts) + 1
    return len(counts), span - len(counts), total - len(counts)


def test_deploy_flies_the_mission_through_a_lossy_delayed_link(
        sitl_factory, tmp_path):
    """`uam-drake sitl --link-loss 0.2 --link-delay 50 --link-jitter 30
    --link-duplicate 0.05 --link-reorder 0.05` (both directions): deploy
    still flies the mission (without its precision hold) to the landing;
    its telemetry log shows the loss it flew through and holds each of the
    vehicle's messages once (the duplicates dropped, counted), and its log
    one row per control period and each health event once."""
    from uam_drake.logfile import ReadLog
    port = free_udp_port()
    sitl = sitl_factory(port, scenario=no_hold_scenario(tmp_path),
                        extra=("--link-loss", 0.2, "--link-delay", 50,
                               "--link-jitter", 30, "--link-duplicate", 0.05,
                               "--link-reorder", 0.05,
                               "--link-seed", LINK_SEED))
    # The hardware file as the SITL wrote it: the default heartbeat
    # timeout, which the measured loss stretches (6.5 s at 20 %:
    # uam_drake.hardware.mavlink_modes.heartbeat_limit).
    from uam_drake.hardware.config import MavlinkConfig
    mavlink, default = (LoadScenario(sitl.hardware_file).hardware.mavlink,
                        MavlinkConfig())
    assert [(m.heartbeat_timeout, m.heartbeat_timeout_max, m.attitude_timeout)
            for m in (mavlink, default)] == [(3.0, 10.0, 0.25)] * 2
    out = tmp_path / "deploy"
    summary = run_deploy(sitl.hardware_file, out, MISSION_DURATION,
                         timeout=MISSION_TIMEOUT)
    count, missing, repeated = tlog_sequence_loss(out / "flight.tlog")
    n = count + missing
    loss = missing / n
    link = summary["link"]
    print(f"through the shim: {summary['exit_reason']}, phases "
          f"{summary['phases_visited']}, {count} vehicle messages in the "
          f"tlog, sequence loss {loss:.3f} of {n} (the link's own count "
          f"{link['messages_lost']}, {link['message_loss']:.3f}), "
          f"{repeated} repeated, "
          f"{link['duplicates']} duplicates dropped, wall "
          f"{summary['wall_time']:.1f} s, sim {summary['sim_time']:.1f} s, "
          f"retransmissions {link['retransmissions']}")
    assert_servo_completed(summary)
    assert summary["phase_reached"] == "landed"
    # The vehicle's messages reached deploy at 1 − 0.2 (binomial, 5 σ)…
    assert abs(loss - 0.2) < 5 * math.sqrt(0.2 * 0.8 / n), (loss, n)
    # …and the link counted the same loss from the sequence numbers as
    # the tlog shows (its first messages overtaken by later ones aside).
    assert abs(link["messages_lost"] - missing) <= 0.01 * missing + 5, (
        link["messages_lost"], missing)
    # …each once in the tlog, the kept ones' duplicates (5 %) dropped.
    assert repeated == 0
    assert abs(link["duplicates"] - 0.05 * count) < 5 * math.sqrt(
        0.05 * 0.95 * count) + 1, (link["duplicates"], count)
    # The log: one row per period, in order, and each event once.
    arrays, _ = ReadLog(out)
    t = arrays["time"].reshape(-1)
    assert len(t) == summary["periods"] == summary["log"]["samples"]
    assert np.allclose(np.diff(t), summary["period"])
    events = [(float(a), b) for a, b in zip(arrays["event_time"][:, 0],
                                             arrays["event_text"])]
    assert len(events) == len(set(events)) == len(summary["health_events"])


# ----------------------------------------------------------------------------
# Failsafes, with a recording relay between the vehicle and deploy.

class MavlinkTap:
    """A UDP relay between the vehicle (it sends to ``vehicle_port``) and the
    companion (listening on ``companion_port``), recording every message
    with its arrival time (time.monotonic) and dropping the vehicle's
    heartbeats while ``drop_heartbeats`` is set."""

    def __init__(self, companion_port: int):
        self._vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle.bind(("127.0.0.1", 0))
        self.vehicle_port = self._vehicle.getsockname()[1]
        self._companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._companion.bind(("127.0.0.1", 0))
        self._companion_address = ("127.0.0.1", companion_port)
        self._vehicle_address = None
        self.drop_heartbeats = threading.Event()
        self.setpoints = []        # (t, SET_POSITION_TARGET_LOCAL_NED)
        self.heartbeats = []       # (t, HEARTBEAT) forwarded from the vehicle
        self.positions = []        # (t, LOCAL_POSITION_NED) from the vehicle
        self._lock = threading.Lock()
        self._running = True
        self._parsers = {"up": mavlink.MAVLink(None),
                         "down": mavlink.MAVLink(None)}
        for parser in self._parsers.values():
            parser.robust_parsing = True
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _parse(self, direction, data):
        try:
            return self._parsers[direction].parse_buffer(data) or []
        except Exception:
            return []

    def _loop(self):
        while self._running:
            ready, _, _ = select.select([self._vehicle, self._companion], [],
                                        [], 0.1)
            now = time.monotonic()
            for sock in ready:
                data, address = sock.recvfrom(65535)
                if sock is self._vehicle:
                    self._vehicle_address = address
                    messages = self._parse("down", data)
                    beats = [m for m in messages
                             if m.get_type() == "HEARTBEAT"]
                    if beats and self.drop_heartbeats.is_set() and \
                            len(beats) == len(messages):
                        continue
                    with self._lock:
                        self.heartbeats += [(now, m) for m in beats]
                        self.positions += [
                            (now, m) for m in messages
                            if m.get_type() == "LOCAL_POSITION_NED"]
                    self._companion.sendto(data, self._companion_address)
                else:
                    with self._lock:
                        self.setpoints += [
                            (now, m) for m in self._parse("up", data)
                            if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
                    if self._vehicle_address is not None:
                        self._vehicle.sendto(data, self._vehicle_address)

    def setpoints_after(self, t: float) -> list:
        with self._lock:
            return [(s, m) for s, m in self.setpoints if s > t]

    def close(self):
        self._running = False
        self._thread.join(2.0)
        self._vehicle.close()
        self._companion.close()


def is_zero(setpoint) -> bool:
    return (setpoint.vx, setpoint.vy, setpoint.vz, setpoint.yaw_rate) == \
        (0.0, 0.0, 0.0, 0.0)


class DeployThread:
    """RunDeploy in a thread of this process (so a test can hang its
    controller), against ``hardware_file`` with the MAVLink connection
    moved to ``companion_port``."""

    def __init__(self, hardware_file: Path, companion_port: int, out: Path,
                 duration: float):
        from uam_drake.deploy.deploy import RunDeploy
        scenario = LoadScenario(hardware_file)
        scenario.hardware.mavlink.connection = \
            f"udpin:127.0.0.1:{companion_port}"
        scenario.hardware.mavlink.engage = True       # --engage
        self.stop_event = threading.Event()
        self.summary = None
        self.started = time.monotonic()

        def run():
            self.summary = RunDeploy(scenario, duration=duration, status=None,
                                     out=out, stop_event=self.stop_event)
        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()

    def join(self, timeout: float):
        self.stop_event.set()
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "deploy did not stop"


def context(**measured) -> dict:
    """What a real-time assertion reports on failure: the measured values
    and the machine's load."""
    return dict(measured, load_average=os.getloadavg(),
                cpus=os.cpu_count())


def wait_for(condition, timeout: float, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(step)
    return condition()


def climbing(tap, since) -> bool:
    """Engaged and climbing: a set-point with vz < 0 (NED up) after
    ``since``."""
    return any(m.vz < -0.05 for _, m in tap.setpoints_after(since))


def commanding(tap, since) -> bool:
    """Engaged: a non-zero set-point after ``since`` (both personalities:
    PX4's offboard climb, or ArduPilot's set-points after its GUIDED
    take-off)."""
    return any(not is_zero(m) for _, m in tap.setpoints_after(since))


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_hung_controller_zero_setpoints_reach_the_vehicle_within_0_3_s(
        sitl_factory, tmp_path, monkeypatch, autopilot):
    """The controller half hangs mid-climb (its supervisor blocks inside a
    discrete update, so the Drake loop stops) while the link's threads go
    on: the set-point watchdog's zero reaches the vehicle within 0.3 s of
    the last controller update."""
    from uam_drake.control import mission
    original = mission.MissionSupervisor._update
    hang, release = threading.Event(), threading.Event()
    last_update = [0.0]

    def update(self, context, discrete_state):
        if hang.is_set():
            release.wait(30.0)
        original(self, context, discrete_state)
        last_update[0] = time.monotonic()
    monkeypatch.setattr(mission.MissionSupervisor, "_update", update)

    companion_port = free_udp_port()
    tap = MavlinkTap(companion_port)
    deploy = None
    try:
        sitl = sitl_factory(tap.vehicle_port, render=False, duration=60.0,
                            autopilot=autopilot)
        deploy = DeployThread(sitl.hardware_file, companion_port,
                              tmp_path / "deploy", duration=40.0)
        assert wait_for(lambda: commanding(tap, deploy.started), 30.0), \
            "the vehicle never got a motion set-point"
        hang.set()
        time.sleep(0.05)            # the supervisor is now stuck
        t_last = last_update[0]
        assert wait_for(lambda: any(is_zero(m) for _, m in
                                    tap.setpoints_after(t_last)), 1.0)
        first_zero = next(t for t, m in tap.setpoints_after(t_last)
                          if is_zero(m))
        print(f"zero set-point {first_zero - t_last:.3f} s after the last update")
        assert first_zero - t_last <= 0.3, context(
            delay=first_zero - t_last,
            setpoints=[(round(t - t_last, 3), is_zero(m))
                       for t, m in tap.setpoints_after(t_last - 0.2)][:20])
        # And it stays zero while the controller is hung.
        time.sleep(0.3)
        assert all(is_zero(m) for _, m in tap.setpoints_after(first_zero))
    finally:
        release.set()
        if deploy is not None:
            deploy.join(20.0)
        tap.close()


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_lost_vehicle_heartbeat_is_unhealthy_within_3_5_s_and_stops_motion(
        sitl_factory, tmp_path, autopilot):
    speedup = flight_speedup(autopilot)
    companion_port = free_udp_port()
    tap = MavlinkTap(companion_port)
    deploy = None
    try:
        sitl = sitl_factory(tap.vehicle_port, render=False, duration=60.0,
                            autopilot=autopilot, speedup=speedup)
        deploy = DeployThread(sitl.hardware_file, companion_port,
                              tmp_path / "deploy", duration=40.0)
        assert wait_for(lambda: commanding(tap, deploy.started), 30.0)
        with tap._lock:
            t_drop = tap.heartbeats[-1][0]   # the last one that got through
        tap.drop_heartbeats.set()
        # No motion is commanded 3.5 s (of the flight) after the last
        # heartbeat.
        time.sleep(max(0.0, t_drop + 4.1 / speedup - time.monotonic()))
        late = tap.setpoints_after(t_drop + 3.5 / speedup)
        assert late and all(is_zero(m) for _, m in late), context(
            nonzero_after=[round((t - t_drop) * speedup, 3) for t, m in late
                           if not is_zero(m)][:10], late=len(late))
    finally:
        if deploy is not None:
            deploy.join(20.0)
        tap.close()
    summary = deploy.summary
    assert summary["failed"] and not summary["healthy_final"]
    failures = [t for t, text in summary["health_events"]
                if "failed" in text and "heartbeat lost" in text]
    assert failures, summary["health_events"]
    # Event times count from summary["monotonic_start"] (this process's
    # time.monotonic) in seconds of the flight (speedup × the wall clock).
    delay = (failures[0] / speedup + summary["monotonic_start"]
             - t_drop) * speedup
    print(f"unhealthy {delay:.3f} s (of the flight) after the last "
          "heartbeat")
    assert delay <= 3.5, context(delay=delay,
                                 events=summary["health_events"])
    # The relay's dropped heartbeats are all the link loses (about 1 of
    # the vehicle's 160 messages a second), under the 1 % at which the
    # heartbeat limit starts to grow past heartbeat_timeout.
    assert summary["link"]["message_loss"] < 0.01, summary["link"]
    assert summary["link"]["final_phase"] == "failed"


def px4_mode(heartbeat) -> tuple:
    """(main, sub) of a PX4 heartbeat's custom_mode (main << 16 | sub << 24,
    PX4's px4_custom_mode union)."""
    return ((heartbeat.custom_mode >> 16) & 0xFF,
            (heartbeat.custom_mode >> 24) & 0xFF)


def launch_deploy_process(sitl_factory, tap, companion_port, tmp_path,
                          autopilot):
    """A SITL (``autopilot``, no rendering) sending to ``tap``, and
    ``uam-drake deploy`` as a subprocess listening behind it; returns
    (the process, its start time)."""
    sitl = sitl_factory(tap.vehicle_port, render=False, duration=60.0,
                        autopilot=autopilot,
                        speedup=flight_speedup(autopilot))
    routed = reroute(sitl.hardware_file, companion_port,
                     tmp_path / "routed.yaml")
    started = time.monotonic()
    deploy = subprocess.Popen(
        cli("deploy", routed, "--engage", "--duration", 40, "--out",
            tmp_path / "deploy", "--quiet"),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return deploy, started


def sitl_time(tap, t: float) -> float:
    """The SITL's clock [s] (time_boot_ms of its newest LOCAL_POSITION_NED
    through ``tap``) at the tap's time ``t``."""
    with tap._lock:
        boot = [m.time_boot_ms for s, m in tap.positions if s <= t]
    return 1e-3 * boot[-1] if boot else math.nan


def recent_speed(tap, window: float = 0.5) -> float:
    """The vehicle's largest |vx| + |vy| + |vz| [m/s] over the last
    ``window`` of LOCAL_POSITION_NED through ``tap`` (inf if none)."""
    with tap._lock:
        recent = [m for t, m in tap.positions
                  if t > time.monotonic() - window]
    return max((abs(m.vx) + abs(m.vy) + abs(m.vz) for m in recent),
               default=math.inf)


def test_killed_deploy_leaves_the_vehicle_to_its_offboard_loss_return(
        sitl_factory, tmp_path):
    """SIGKILL of the whole deploy process mid-climb: nothing can send a
    last zero, so the vehicle's own PX4 rule takes over 1 s after the last
    set-point — COM_OBL_RC_ACT 0 (Position mode) with no RC is NAV_RCL_ACT's
    action, by default Return (AUTO.RTL, main 4, sub 5): over the take-off
    point it descends, lands and disarms."""
    companion_port = free_udp_port()
    tap = MavlinkTap(companion_port)
    deploy = None
    try:
        deploy, started = launch_deploy_process(
            sitl_factory, tap, companion_port, tmp_path, "px4")
        assert wait_for(lambda: climbing(tap, started), 30.0)
        with tap._lock:
            assert px4_mode(tap.heartbeats[-1][1]) == (6, 0)   # OFFBOARD
        deploy.kill()
        deploy.wait(5.0)
        t_last = tap.setpoints[-1][0]

        def return_since():
            with tap._lock:
                return next((t for t, m in tap.heartbeats
                             if t > t_last and px4_mode(m) == (4, 5)), None)
        assert wait_for(lambda: return_since() is not None, 3.0)
        # PX4's 1 s offboard loss (COM_OF_LOSS_T) on the SITL's own clock:
        # the time_boot_ms of the vehicle's positions around the last
        # set-point and the Return (a SITL behind its pace, or catching
        # up, stretches or squeezes its clock against the wall clock's
        # SPEEDUP ×; one position period of slack each side).
        t_return = return_since()
        delay = sitl_time(tap, t_return) - sitl_time(tap, t_last)
        assert 0.9 <= delay <= 2.0, context(
            delay=delay, wall_delay=t_return - t_last)

        # Home is right below (it was climbing over the take-off point):
        # it lands and disarms (COM_DISARM_LAND 2 s), about 9 s after the
        # Return on a quiet machine. A CI run on a loaded machine did not see
        # the disarm within 30 s (the SITL paces real time and lags when
        # overloaded), so the wait is generous: this checks the outcome;
        # the 1 s rule's timing is checked above. On failure it says where
        # the vehicle was.
        def disarmed():
            with tap._lock:
                return any(t > t_return and not m.base_mode & 128
                           for t, m in tap.heartbeats)
        def where():
            with tap._lock:
                last = tap.positions[-1][1] if tap.positions else None
                mode = px4_mode(tap.heartbeats[-1][1])
            return context(mode=mode, since_return=time.monotonic() - t_return,
                           position_ned=None if last is None else (
                               last.x, last.y, last.z))
        assert wait_for(disarmed, 60.0), where()
        assert recent_speed(tap) < 0.1
    finally:
        if deploy is not None and deploy.poll() is None:
            deploy.kill()
            deploy.wait(5.0)
        tap.close()


def test_killed_deploy_leaves_the_ardupilot_vehicle_braking_to_a_hold(
        sitl_factory, tmp_path):
    """SIGKILL of deploy against the ArduPilot personality: ArduCopter has
    no offboard-loss mode change; GUIDED's GUID_TIMEOUT (3 s) zeroes the
    velocity target and the vehicle brakes to a hold, still in GUIDED
    (custom_mode 4). Until the timeout it keeps the last target."""
    from uam_drake.sitl.ardupilot import PARAM_DEFS
    timeout = PARAM_DEFS["GUID_TIMEOUT"][1]
    companion_port = free_udp_port()
    tap = MavlinkTap(companion_port)
    deploy = None
    try:
        deploy, started = launch_deploy_process(
            sitl_factory, tap, companion_port, tmp_path, "ardupilot")

        def moving_fast():
            with tap._lock:
                return any(t > started and abs(m.vx) + abs(m.vy)
                           + abs(m.vz) > 0.2 for t, m in tap.positions)
        assert wait_for(lambda: commanding(tap, started) and moving_fast(),
                        40.0), "never engaged and moving"
        deploy.kill()
        deploy.wait(5.0)
        t_last = tap.setpoints[-1][0]
        # GUID_TIMEOUT and 4 s of braking on the SITL's own clock.
        since = sitl_time(tap, t_last)
        assert wait_for(lambda: sitl_time(tap, time.monotonic())
                        >= since + timeout + 4.0, 30.0)
        with tap._lock:
            modes = {m.custom_mode for t, m in tap.heartbeats if t > t_last}
        assert modes == {4}, modes                      # still GUIDED
        assert recent_speed(tap) < 0.1
    finally:
        if deploy is not None and deploy.poll() is None:
            deploy.kill()
            deploy.wait(5.0)
        tap.close()


# ----------------------------------------------------------------------------
# Flight logs that survive: a killed deploy leaves its log and
# its telemetry log readable; SIGTERM ends the flight like Ctrl-C.

def tlog_counts(path: Path, source_component: int) -> dict:
    """What mavutil reads back from a telemetry log: messages sent by us
    (our component id) and received (every other sender), the bad records
    and the last timestamp [unix s]."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(path))
    out = dict(sent=0, received=0, bad=0, setpoints=0, last_stamp=None)
    try:
        while (m := log.recv_match()) is not None:
            if m.get_type() == "BAD_DATA":
                out["bad"] += 1
                continue
            out["last_stamp"] = m._timestamp
            if m.get_srcComponent() == source_component:
                out["sent"] += 1
                out["setpoints"] += (m.get_type()
                                     == "SET_POSITION_TARGET_LOCAL_NED")
            else:
                out["received"] += 1
    finally:
        log.close()
    return out


def assert_columns(path: Path):
    """Every data array of an npz log carries its column names (as many as
    its axis 1)."""
    raw = np.load(path)
    data = [k for k in raw.files
            if not k.endswith((".columns", ".axes")) and k != "format"]
    assert data
    for name in data:
        assert name + ".columns" in raw.files, name
        width = 1 if raw[name].ndim <= 1 else raw[name].shape[1]
        assert len(raw[name + ".columns"]) == width, name


def test_sigkilled_deploy_leaves_its_log_within_1_s_and_a_whole_tlog(
        sitl_factory, tmp_path):
    """SIGKILL of deploy mid-flight (past take-off, a few log chunks on
    disk): the log reads back from its chunks, its last sample no more than
    1 s before the kill, and flight.tlog parses with mavutil.

    Clocks: the kill time and the log's ``unix_time`` are both
    ``time.time()`` on this machine (the log's ``wall`` is the deploy
    process's own monotonic origin, not comparable from here).

    Counts: a SIGKILL leaves no summary; what was counted survives in the
    log: each sample carries the telemetry log's counters taken under its
    lock, ``flushed_bytes`` on disk holding exactly ``flushed_sent`` +
    ``flushed_received`` messages. So mavutil must read exactly those
    counts, ours (our component id) and the vehicle's apart, in the
    first ``flushed_bytes`` of the file; the rest of the file (flushed
    after the last log chunk, < 1 s of traffic) must also be whole
    records, its last one within 1 s of the kill."""
    from uam_drake.control.mission import APPROACH
    from uam_drake.logfile import ReadChunks, ReadLog

    port = free_udp_port()
    sitl = sitl_factory(port, render=False, duration=60.0, speedup=SPEEDUP)
    out = tmp_path / "deploy"
    deploy = subprocess.Popen(
        cli("deploy", sitl.hardware_file, "--engage", "--duration", 40,
            "--out", out,
            "--quiet"), stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)

    def mid_flight() -> bool:
        if deploy.poll() is not None:
            return True                 # fails below, without waiting
        try:
            arrays, _, report = ReadChunks(out / "log.chunks")
        except FileNotFoundError:
            return False
        return (report["chunks"] >= 3 and "phase" in arrays
                and arrays["phase"].max() >= APPROACH)
    try:
        assert wait_for(mid_flight, 30.0, step=0.2), "never past take-off"
        assert deploy.poll() is None, "deploy ended before the kill"
        t_kill = time.time()
        deploy.kill()
        deploy.wait(5.0)
    finally:
        if deploy.poll() is None:
            deploy.kill()
            deploy.wait(5.0)
    assert not (out / "summary.json").exists()
    assert not (out / "log.npz").exists()
    arrays, columns = ReadLog(out)
    assert set(columns) == set(arrays)
    lost = t_kill - arrays["unix_time"][-1]
    print(f"log: {len(arrays['time'])} samples, the last {lost:.3f} s "
          "before the kill")
    assert 0.0 <= lost <= 1.0, context(lost=lost,
                                       samples=len(arrays["time"]))
    assert arrays["phase"][-1] >= APPROACH
    assert np.all(np.diff(arrays["unix_time"]) > 0)
    from uam_drake.hardware.station import STATUS
    assert arrays["hardware_status"][-1, STATUS["engaged"]] == 1.0
    # The autopilot's clock: its time_boot_ms advances with ours, its
    # boot (epoch) before the first sample.
    clock = dict(zip(columns["autopilot_clock"], arrays["autopilot_clock"].T))
    boot_ms = clock["time_boot_ms of the autopilot's newest message [ms]"]
    known = np.isfinite(boot_ms)        # NaN before the first message
    # (the newest of several streams may step back a little)
    assert known[-1] and np.all(np.diff(boot_ms[known]) >= -100)
    assert boot_ms[-1] > boot_ms[known][0]
    boot_unix = clock["autopilot boot, estimated: min(arrival - "
                      "time_boot_ms) [unix s]"][-1]
    assert boot_unix <= arrays["unix_time"][known][0]
    # The telemetry log against the counters the log persisted.
    source = LoadScenario(sitl.hardware_file).hardware.mavlink \
        .source_component
    names = columns["tlog"]
    last = dict(zip(names, arrays["tlog"][-1]))
    flushed = int(last["flight.tlog bytes on disk [-]"])
    data = (out / "flight.tlog").read_bytes()
    assert len(data) >= flushed > 0
    prefix = tmp_path / "persisted.tlog"
    prefix.write_bytes(data[:flushed])
    persisted = tlog_counts(prefix, source)
    whole = tlog_counts(out / "flight.tlog", source)
    print(f"tlog: {persisted['sent']} sent + {persisted['received']} "
          f"received parsed in the persisted {flushed} bytes (counted "
          f"{int(last['sent messages on disk [-]'])} + "
          f"{int(last['received messages on disk [-]'])}); the whole file "
          f"{whole['sent']} + {whole['received']}, its last message "
          f"{t_kill - whole['last_stamp']:.3f} s before the kill")
    assert (persisted["sent"], persisted["received"], persisted["bad"]) == (
        int(last["sent messages on disk [-]"]),
        int(last["received messages on disk [-]"]), 0)
    assert persisted["sent"] > 0 and persisted["received"] > 0
    assert whole["bad"] == 0
    assert whole["sent"] >= persisted["sent"]
    assert whole["received"] >= persisted["received"]
    assert 0.0 <= t_kill - whole["last_stamp"] <= 1.0, context(
        lost=t_kill - whole["last_stamp"], tlog=whole)
    # run.mcap, cut by the kill: no footer, its flushed chunks read (mcap's
    # streaming reader); its samples the log's (either may hold a few more:
    # they flush apart), the last no more than 1 s before the kill (or a
    # few ms after t_kill: the signal lands after it was read).
    from uam_drake.recording.read import ReadMcap
    contents = ReadMcap(out / "run.mcap")
    assert not contents.complete
    stamps = np.array([t for t, _ in contents.messages["/log/unix_time"]])
    unix = np.array([m["wall_clock_time_unix_s"]
                     for _, m in contents.messages["/log/unix_time"]])
    m = min(len(unix), len(arrays["time"]))
    assert m > 20 and len(contents.messages["/log/phase"]) == len(unix)
    np.testing.assert_allclose(stamps[:m] / 1e9, arrays["time"][:m],
                               atol=1e-9)
    np.testing.assert_allclose(unix[:m], arrays["unix_time"][:m],
                               rtol=1e-15)
    print(f"run.mcap: {len(unix)} samples, the last "
          f"{t_kill - unix[-1]:.3f} s before the kill")
    assert -0.1 <= t_kill - unix[-1] <= 1.0, context(lost=t_kill - unix[-1])


def test_sigterm_ends_the_flight_safely_and_closes_the_logs(sitl_factory,
                                                           tmp_path):
    """SIGTERM mid-climb: deploy stops like on the first Ctrl-C (zero
    set-point last, the vehicle leaves offboard on its own rule: hold),
    exits 0 with summary.json, a consolidated self-describing log.npz (no
    chunks left) and a flight.tlog holding exactly the messages counted
    sent and received, every set-point the vehicle got among them."""
    from uam_drake.logfile import LoadLog

    companion_port = free_udp_port()
    tap = MavlinkTap(companion_port)
    out = tmp_path / "deploy"
    deploy = None
    try:
        sitl = sitl_factory(tap.vehicle_port, render=False, duration=60.0,
                            speedup=SPEEDUP)
        routed = reroute(sitl.hardware_file, companion_port,
                         tmp_path / "routed.yaml")
        started = time.monotonic()
        deploy = subprocess.Popen(
            cli("deploy", routed, "--engage", "--duration", 40, "--out", out, "--quiet"),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        assert wait_for(lambda: climbing(tap, started), 30.0)
        t_term = time.monotonic()
        deploy.send_signal(signal.SIGTERM)
        assert deploy.wait(15.0) == 0
        with tap._lock:
            t_last, last = tap.setpoints[-1]
        assert is_zero(last)
        print(f"last set-point (zero) {t_last - t_term:.3f} s after SIGTERM")

        def return_since():
            with tap._lock:
                return next((t for t, m in tap.heartbeats
                             if t > t_last and px4_mode(m) == (4, 5)), None)
        assert wait_for(lambda: return_since() is not None, 3.0)
        with tap._lock:
            setpoints_seen = len(tap.setpoints)
    finally:
        if deploy is not None and deploy.poll() is None:
            deploy.kill()
            deploy.wait(5.0)
        tap.close()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["signal"] == "SIGTERM"
    assert summary["exit_reason"] == "interrupted (SIGTERM)"
    assert summary["exit_code"] == 0 and not summary["failed"]
    assert not (out / "log.chunks").exists()
    assert_columns(out / "log.npz")
    arrays, columns = LoadLog(out / "log.npz")
    log = summary["log"]
    assert log["consolidated"] and log["chunks"] > 0
    assert log["samples"] == len(arrays["time"]) > 0
    assert log["events"] == len(arrays["event_text"])
    assert any("engaged" in str(e) for e in arrays["event_text"])
    source = LoadScenario(routed).hardware.mavlink.source_component
    parsed = tlog_counts(out / "flight.tlog", source)
    counted = summary["tlog"]
    print(f"tlog: parsed {parsed['sent']} sent + {parsed['received']} "
          f"received, counted {counted['messages_sent']} + "
          f"{counted['messages_received']}; {setpoints_seen} set-points "
          "reached the vehicle")
    assert parsed["bad"] == 0
    assert (parsed["sent"], parsed["received"]) == (
        counted["messages_sent"], counted["messages_received"]) == (
        summary["link"]["messages_sent"],
        summary["link"]["messages_received"])
    assert parsed["setpoints"] == setpoints_seen
