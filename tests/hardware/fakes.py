"""The hardware tests' shared fakes: a scripted fake autopilot (PX4 or
ArduPilot) on loopback UDP, the link configuration they engage with, and
the helpers more than one test module uses. Every socket is on 127.0.0.1
with an ephemeral port; every wait is bounded."""

import math
import os
import socket
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware import mavlink_link as ml
from uam_drake.hardware.config import MavlinkConfig

PX4_OFFBOARD = 6 << 16
PX4_POSCTL = 3 << 16
# PX4's STATUSTEXT on an arming refusal (Commander::arm), trailing tab and
# all.
PX4_ARMING_DENIED = "Arming denied: Resolve system health failures first\t"
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def context() -> str:
    """The machine's state for a timing assertion's message."""
    return (f"load average {os.getloadavg()}, {os.cpu_count()} CPUs")


def wait_for(predicate, timeout: float, step: float = 0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())


# ----------------------------------------------------------------------------
# A scripted fake autopilot (PX4 or ArduPilot) on loopback UDP.

class FakeAutopilot:
    """Sends HEARTBEAT, ATTITUDE and LOCAL_POSITION_NED to the link's UDP
    port and obeys SET_MESSAGE_INTERVAL, DO_SET_MODE, ARM and NAV_TAKEOFF
    like the real ones do (/tmp/research notes from their sources): PX4
    accepts any mode while disarmed, refuses offboard while armed and arming
    in offboard without a set-point younger than 1 s (COM_OF_LOSS_T) with
    TEMPORARILY_REJECTED and, for arming, the STATUSTEXT "Arming denied:
    Resolve system health failures first\t" (CRITICAL, after the ACK, in
    two chunks: it is 53 bytes); ArduPilot takes off only armed in GUIDED,
    else FAILED. Scripted: ``drop`` (command → how many to ignore, no ACK),
    ``refuse`` (command → [(result, text, severity)], one per attempt; the
    text before the ACK for ArduPilot, after it for PX4), ``in_progress``
    (command → delay [s]: IN_PROGRESS at once, the final ACK and the effect
    after the delay). Records the set-points, heartbeats and commands
    (``command_log``: time, command, confirmation, dropped) it receives."""

    def __init__(self, link_port: int, autopilot: str = "px4", *,
                 system: int = 1, component: int = 1,
                 heartbeat_rate: float = 4.0, attitude_rate: float = 10.0,
                 position_rate: float = 10.0, rpy=(0.0, 0.0, 0.0),
                 signing_key: bytes = None):
        self.autopilot = autopilot
        self.link = ("127.0.0.1", link_port)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.settimeout(0.005)
        self.mav = mavlink.MAVLink(None, system, component)
        # Signing (pymavlink's own, independent of the link's code): sign
        # what we send; check what we receive with pymavlink's verifier
        # (one parser: its per-stream timestamps persist).
        self._parser = None
        self.bad_signatures = 0
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 7
            self.mav.signing.timestamp = int(
                (time.time() - 1420070400) * 100_000)
            self._parser = mavlink.MAVLink(None)
            self._parser.robust_parsing = True
            self._parser.signing.secret_key = signing_key
        self.heartbeat_rate = heartbeat_rate
        self.attitude_rate = attitude_rate
        self.position_rate = position_rate
        self.heartbeat_on = True
        self.attitude_on = True
        self.position_on = True
        self.rpy = tuple(rpy)
        self.p_NED = [0.0, 0.0, 0.0]
        self.base_mode = CUSTOM
        self.custom_mode = PX4_POSCTL if autopilot == "px4" else 0
        self.climb_to = None
        # (height, target) [m] when a set-point ended the take-off.
        self.abandoned_at = None
        self.setpoints = []          # (time, message)
        self.link_heartbeats = []    # (time, message)
        # Boot time (time.monotonic) of the time_boot_ms sent; set it to
        # now to imitate a reboot.
        self.t0 = time.monotonic()
        self.commands = []           # (time, command, params)
        self.command_log = []        # (time, command, confirmation, dropped)
        self.drop = {}
        self.refuse = {}
        self.in_progress = {}
        self.statustexts_sent = []   # (time, severity, text)
        self._later = []             # (time, callable)
        self._text_id = 0
        self.intervals = {}
        self._stream_start = None
        self._last_setpoint = -math.inf
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2.0)
        self.socket.close()

    def send(self, message):
        # (pack() leaves the sequence number; an autopilot advances it)
        self.socket.sendto(bytes(message.pack(self.mav)), self.link)
        self.mav.seq = (self.mav.seq + 1) % 256

    def heartbeat(self):
        self.send(self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4 if self.autopilot == "px4"
            else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            self.base_mode, self.custom_mode, mavlink.MAV_STATE_ACTIVE))

    def _ack(self, command, result, progress=0):
        self.send(self.mav.command_ack_encode(command, result, progress))

    def statustext(self, text: str, severity=mavlink.MAV_SEVERITY_CRITICAL):
        """Sends ``text`` as STATUSTEXT, in chunks of 50 bytes (id, chunk_seq)
        when longer (with an empty last chunk after a multiple of 50)."""
        raw = text.encode("utf-8")
        self.statustexts_sent.append((time.monotonic(), severity, text))
        if len(raw) <= 50:
            self.send(self.mav.statustext_encode(severity, raw, 0, 0))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        for seq, chunk in enumerate(chunks):
            self.send(self.mav.statustext_encode(severity, chunk,
                                                 self._text_id, seq))

    def _refuse(self, command, result, text=None, severity=None):
        before = self.autopilot == "ardupilot"
        if text and before:
            self.statustext(text, severity)
        self._ack(command, result)
        if text and not before:
            self.statustext(text, severity)

    def _px4_signal(self, now) -> bool:
        return now - self._last_setpoint < 1.0

    def _command(self, m, now):
        params = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6,
                  m.param7]
        dropped = self.drop.get(m.command, 0) > 0
        self.command_log.append((now, m.command, m.confirmation, dropped))
        if dropped:
            self.drop[m.command] -= 1
            return
        self.commands.append((now, m.command, params))
        if self.refuse.get(m.command):
            self._refuse(m.command, *self.refuse[m.command].pop(0))
            return
        if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.intervals[int(m.param1)] = m.param2
            rate = 1e6 / m.param2
            if int(m.param1) == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                self.attitude_rate = rate
            if int(m.param1) == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                self.position_rate = rate
            self._ack(m.command, mavlink.MAV_RESULT_ACCEPTED)
        elif m.command == mavlink.MAV_CMD_DO_SET_MODE:
            if self.autopilot == "px4":
                if (self.base_mode & ARMED and int(m.param2) == 6
                        and not self._px4_signal(now)):
                    self._ack(m.command,
                              mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
                    return
                self.custom_mode = int(m.param2) << 16 | int(m.param3) << 24
            else:
                self.custom_mode = int(m.param2)
            self._ack(m.command, mavlink.MAV_RESULT_ACCEPTED)
            self.heartbeat()
        elif m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 1.0:
                if (self.autopilot == "px4"
                        and self.custom_mode == PX4_OFFBOARD
                        and not self._px4_signal(now)):
                    self._refuse(m.command,
                                 mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                 PX4_ARMING_DENIED)
                    return
                self.base_mode |= ARMED
            else:
                self.base_mode &= ~ARMED
            self._ack(m.command, mavlink.MAV_RESULT_ACCEPTED)
            self.heartbeat()
        elif m.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            ok = (self.autopilot == "px4" or self.custom_mode == 4
                  and self.base_mode & ARMED)
            if not ok:
                self._ack(m.command, mavlink.MAV_RESULT_FAILED)
                return

            def take_off(altitude=float(m.param7)):
                if self.autopilot == "ardupilot":
                    self.climb_to = -altitude
                self._ack(m.command, mavlink.MAV_RESULT_ACCEPTED)
            delay = self.in_progress.get(m.command)
            if delay is None:
                take_off()
            else:
                self._ack(m.command, mavlink.MAV_RESULT_IN_PROGRESS, 0)
                self._later.append((now + 0.5 * delay, lambda: self._ack(
                    m.command, mavlink.MAV_RESULT_IN_PROGRESS, 50)))
                self._later.append((now + delay, take_off))

    def _receive(self, now):
        try:
            data, _ = self.socket.recvfrom(65535)
        except (socket.timeout, BlockingIOError):
            return
        except OSError:
            return
        now = time.monotonic()          # the receipt time
        parser = self._parser
        if parser is None:
            parser = mavlink.MAVLink(None)
            parser.robust_parsing = True
        for m in parser.parse_buffer(data) or []:
            kind = m.get_type()
            if kind == "BAD_DATA" and "signature" in str(m.reason):
                self.bad_signatures += 1
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                if (self.autopilot == "ardupilot"
                        and self.climb_to is not None
                        and self.p_NED[2] > self.climb_to + 1e-9):
                    # ArduCopter's set_velaccel has no TakeOff guard: the
                    # climb is abandoned (at the hand-over too).
                    self.abandoned_at = (-self.p_NED[2], -self.climb_to)
                    self.climb_to = None
                if (self._stream_start is None
                        or now - self._last_setpoint > 0.5):
                    self._stream_start = now
                self._last_setpoint = now
                self.setpoints.append((now, m))
            elif kind == "HEARTBEAT":
                self.link_heartbeats.append((now, m))
            elif kind == "COMMAND_LONG":
                self._command(m, now)

    def _run(self):
        due = dict(heartbeat=0.0, attitude=0.0, position=0.0)
        while not self._stop.is_set():
            now = time.monotonic()
            t0 = self.t0
            for item in [i for i in self._later if now >= i[0]]:
                self._later.remove(item)
                item[1]()
            if self.climb_to is not None and self.p_NED[2] > self.climb_to:
                self.p_NED[2] = max(self.climb_to, self.p_NED[2] - 0.05)
            for name, on, rate, send in (
                    ("heartbeat", self.heartbeat_on, self.heartbeat_rate,
                     self.heartbeat),
                    ("attitude", self.attitude_on, self.attitude_rate,
                     lambda: self.send(self.mav.attitude_encode(
                         int(1e3 * (now - t0)), *self.rpy, 0.01, -0.02,
                         0.03))),
                    ("position", self.position_on, self.position_rate,
                     lambda: self.send(self.mav.local_position_ned_encode(
                         int(1e3 * (now - t0)), *self.p_NED, 0.1, 0.2,
                         -0.3)))):
                if now >= due[name]:
                    due[name] = max(due[name] + 1.0 / rate, now)
                    if on:
                        send()
            self._receive(now)


def link_config(**overrides) -> MavlinkConfig:
    """An engaging link's configuration (engage: true, as written in YAML;
    the default is false) on an ephemeral port."""
    values = dict(connection="udpin:127.0.0.1:0", preflight_stream=1.05,
                  attitude_rate=100.0, position_rate=50.0, engage=True)
    values.update(overrides)
    return MavlinkConfig(**values)


def _run_machine(config, script, takeoff_altitude=1.0):
    """Steps link_step through ``script`` [(now, observation kwargs)];
    returns [(now, phase, actions)]."""
    state = ml.LinkState()
    out = []
    for now, kwargs in script:
        state, actions = ml.link_step(
            state, ml.LinkObservation(now=now, **kwargs), config,
            takeoff_altitude=takeoff_altitude)
        out.append((now, state.phase, actions))
    return out, state


def _engage_commands(fake) -> list:
    """(command, confirmation) of the mode, arm and take-off commands the
    fake received, dropped ones included."""
    return [(c, k) for _, c, k, _ in fake.command_log
            if c in ml.ENGAGE_COMMANDS]


def _fuzz_datagrams(rng, n: int, sysid: int, compid: int) -> list:
    """Garbage for the link: random bytes, random bytes after a MAVLink 2
    marker, truncated and bit-flipped copies of messages claiming a mode
    change or an attitude (any copy that still decodes as a valid message
    — a flip undone, a CRC collision — is drawn again: it is no longer
    garbage), and well-formed heartbeats from another system."""
    own = mavlink.MAVLink(None, sysid, compid)
    other = mavlink.MAVLink(None, sysid + 1, compid)
    posctl = bytes(own.heartbeat_encode(2, 12, CUSTOM, PX4_POSCTL, 4
                                        ).pack(own))
    att = bytes(own.attitude_encode(0, 1.0, 1.0, 1.0, 0, 0, 0).pack(own))
    ack = bytes(own.command_ack_encode(176, 0).pack(own))
    foreign = bytes(other.heartbeat_encode(2, 12, CUSTOM | ARMED, PX4_POSCTL,
                                           4).pack(other))

    def valid(data) -> bool:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:
            return False
        return any(m.get_type() != "BAD_DATA"
                   and not m.get_type().startswith("UNKNOWN")
                   for m in messages)

    out = []
    i = 0
    while len(out) < n:
        kind = i % 5
        i += 1
        if kind == 0:
            d = rng.bytes(int(rng.integers(0, 300)))
        elif kind == 1:
            body = [posctl, att, ack][i % 3]
            d = body[:int(rng.integers(1, len(body)))]          # truncated
        elif kind == 2:
            body = bytearray([posctl, att][i % 2])
            for k in rng.choice(len(body), int(rng.integers(1, 4)),
                                replace=False):
                body[k] ^= 1 << int(rng.integers(0, 8))
            d = bytes(body)
        elif kind == 3:
            d = bytes([0xFD]) + rng.bytes(int(rng.integers(0, 40)))
        else:
            out.append(foreign)
            continue
        if not valid(d):
            out.append(d)
    return out


def _frames(n, w=64, h=48):
    return [np.full((h, w, 3), (10 * i) % 256, np.uint8) for i in range(n)]
