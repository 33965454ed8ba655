"""The autopilot link: MAVLink 2 (pymavlink's codec) between the companion
computer and a PX4 or ArduPilot autopilot.

We are an onboard controller (``MAV_TYPE_ONBOARD_CONTROLLER``, heartbeat at
1 Hz). On the autopilot's first heartbeat we ask for ``ATTITUDE`` and
``LOCAL_POSITION_NED`` at the configured rates
(``MAV_CMD_SET_MESSAGE_INTERVAL``, repeated while the measured rate is
under half the asked one, at most :data:`MAX_INTERVAL_REQUESTS` times).
Velocity set-points go out at once on each new command (the controller
paces them) and otherwise at ``setpoint_rate`` (at least), as
``SET_POSITION_TARGET_LOCAL_NED`` in ``MAV_FRAME_BODY_NED`` (8) with
``type_mask`` 1479 (vx, vy, vz and yaw rate), the tilted-body command
rotated into the heading frame first
(:func:`uam_drake.hardware.frames.body_command_to_heading_ned`).

Phases (:func:`link_step`, a pure function of the state and an
observation; the threads only feed it):

- ``connecting``: no heartbeat and fresh attitude yet; heartbeats only.
- ``preflight``: zero set-points streamed for ``preflight_stream`` [s]
  (PX4 refuses offboard without a stream older than 1 s).
- ``engaging`` (``engage: true``): PX4 — ``MAV_CMD_DO_SET_MODE`` with the
  custom-mode flag and main mode 6 (offboard), then arm; ArduPilot — mode
  GUIDED (4), arm, ``MAV_CMD_NAV_TAKEOFF`` to the mission's take-off
  altitude, set-points held back from the take-off request on (any
  set-point, zero too, cancels the take-off) until 80 % of it is climbed. A command is requested again
  (a new one, ``confirmation`` 0) a second after the last request while
  the heartbeat does not show its result and it is not pending (below);
  :data:`ENGAGE_TIMEOUT` without success fails the link, with the last
  refusal in the reason. With ``engage: false`` (either autopilot) the
  link never sends a mode, arm or take-off command: it streams zero
  set-points in ``preflight`` until the pilot has armed and selected the
  mode (offboard/GUIDED; on ArduPilot the pilot also takes off), then
  follows.
- ``engaged``: the controller's commands go out (zero after
  ``setpoint_watchdog`` [s] without an update).
- ``disengaged``: the pilot (or the autopilot's own failsafe) took the
  mode away, or the vehicle disarmed. Terminal: zero set-points keep
  streaming (harmless outside offboard/GUIDED; a hover if the pilot
  switches back), no mode or arm command is ever sent again.
- ``failed``: the autopilot heartbeat is older than ``heartbeat_timeout``
  or ``ATTITUDE`` older than ``attitude_timeout`` after the link was up.
  Terminal (no automatic re-engage): zero set-points, ``healthy`` false.

Commands (:class:`CommandTracker`): a COMMAND_LONG without a
COMMAND_ACK after :data:`ACK_TIMEOUT` is sent again with ``confirmation``
incremented (0, 1, 2, 3: :data:`COMMAND_RETRANSMISSIONS`), then given up
(an event). After ``MAV_RESULT_IN_PROGRESS`` nothing is sent again; the
final ACK is awaited for :data:`IN_PROGRESS_TIMEOUT` after the newest
IN_PROGRESS (``progress`` kept), at most :data:`IN_PROGRESS_LIMIT`. A
refusal (any other result than ACCEPTED/IN_PROGRESS) is reported in the
autopilot's words: the STATUSTEXTs of WARNING or worse received within
:data:`DENIAL_TEXT_WINDOW` of the ACK, e.g. ``arming refused: Arming
denied: Resolve system health failures first (TEMPORARILY_REJECTED)``
(PX4), ``arming refused: Arm: Need Position Estimate (FAILED)``
(ArduPilot), ``mode change refused: …``, ``take-off refused: …``.

STATUSTEXT: every one (chunks reassembled by ``id``/``chunk_seq``; an
unfinished one given out after :data:`STATUSTEXT_CHUNK_TIMEOUT`) goes to
the module logger at its severity's level, to ``events`` (``STATUSTEXT
CRITICAL: …``, PX4's trailing tab stripped) and to
:attr:`AutopilotLink.statustexts` (text as sent); like every message it
is in the telemetry log.

Signing (``config.signing.key_file`` set;
:mod:`uam_drake.hardware.mavlink_signing`): every message sent is signed;
every message received is checked first (signature, then the stream's
timestamp), and one that fails is dropped before anything else looks at
it — never used, never pinning the UDP peer — and counted
(:attr:`LinkSnapshot.signing_counts`; an event on the first drop of each
kind). RADIO_STATUS passes unsigned (:data:`LINK_UNSIGNED_IDS`).

Only messages from ``target_system``/``target_component`` are used; UDP
replies go to the address of the last such message
(:mod:`uam_drake.hardware.mavlink_transport`). A datagram is parsed on its
own; whatever the codec raises on garbage is caught and counted. NED/FRD
are converted to the project's frames by :mod:`uam_drake.hardware.frames`
when a snapshot is taken (:meth:`AutopilotLink.latest`).
"""

import collections
import logging
import math
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware import frames
from uam_drake.hardware.mavlink_signing import (
    CheckMessage, LoadSigningKey, Signing)
from uam_drake.hardware.mavlink_transport import OpenTransport
from uam_drake.hardware.config import MavlinkConfig

CONNECTING, PREFLIGHT, ENGAGING, ENGAGED, DISENGAGED, FAILED = range(6)
LINK_PHASE_NAMES = ("connecting", "preflight", "engaging", "engaged",
                    "disengaged", "failed")

PX4_MAIN_MODE_OFFBOARD = 6
ARDUPILOT_MODE_GUIDED = 4
# SET_POSITION_TARGET_LOCAL_NED: ignore position (bits 0-2), acceleration
# (6-8) and yaw (10); use velocity and yaw rate.
TYPE_MASK_VELOCITY_YAW_RATE = 1479
FRAME = mavlink.MAV_FRAME_BODY_NED   # 8

HEARTBEAT_PERIOD = 1.0      # [s]
COMMAND_RETRY = 1.0         # [s] between repeats of a mode/arm command
ENGAGE_TIMEOUT = 15.0       # [s] of `engaging` before the link fails
INTERVAL_RETRY = 2.0        # [s] between SET_MESSAGE_INTERVAL requests
MAX_INTERVAL_REQUESTS = 5
POSITION_TIMEOUT = 0.5      # [s] odometry older than this is "lost" (NaN)
ARDUPILOT_TAKEOFF_FRACTION = 0.8
ARDUPILOT_TAKEOFF_TIMEOUT = 20.0  # [s] after the take-off was accepted
RATE_WINDOW = 1.0           # [s] of the measured message rates
# time_boot_ms this far back [ms] is a reboot of the autopilot (messages
# of different streams may arrive slightly out of order).
REBOOT_BACKSTEP_MS = 1000
# Commands faster than this fraction of the set-point period are merged.
MIN_SETPOINT_SPACING = 0.25
# After a command's set-point the periodic one waits this many periods.
COMMAND_HOLDOFF = 1.5
# Incoming messages accepted unsigned on a signed link: the ones both
# autopilots accept (RADIO_STATUS, from the telemetry radio; PX4's
# mavlink_sign_control.cpp and ArduPilot's GCS_Signing.cpp).
LINK_UNSIGNED_IDS = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})

# Actions of link_step.
REQUEST_INTERVALS, SET_MODE, ARM, TAKEOFF = ("request_intervals", "set_mode",
                                             "arm", "takeoff")
# The MAV_CMD each action sends.
ACTION_COMMAND = {REQUEST_INTERVALS: mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                  SET_MODE: mavlink.MAV_CMD_DO_SET_MODE,
                  ARM: mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                  TAKEOFF: mavlink.MAV_CMD_NAV_TAKEOFF}
ENGAGE_COMMANDS = frozenset(ACTION_COMMAND[a] for a in (SET_MODE, ARM,
                                                        TAKEOFF))


# ----------------------------------------------------------------------------
# Pure functions.

def decode_mode(autopilot: str, custom_mode: int) -> tuple:
    """(main, sub) mode of a HEARTBEAT's ``custom_mode``: PX4 packs
    main = bits 16-23, sub = bits 24-31; ArduPilot's is the mode number
    (sub 0)."""
    custom_mode = int(custom_mode) & 0xFFFFFFFF
    if autopilot == "px4":
        return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return custom_mode, 0


def in_control_mode(autopilot: str, base_mode: int, custom_mode: int
                    ) -> bool:
    """Whether a HEARTBEAT shows the mode our set-points fly in (PX4
    offboard, ArduPilot GUIDED)."""
    if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return False
    main, _ = decode_mode(autopilot, custom_mode)
    return main == (PX4_MAIN_MODE_OFFBOARD if autopilot == "px4"
                    else ARDUPILOT_MODE_GUIDED)


def is_armed(base_mode: int) -> bool:
    return bool(int(base_mode) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def set_mode_params(autopilot: str) -> tuple:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE: the custom-mode
    flag and the main (PX4: 6, sub 0) or mode number (ArduPilot: 4)."""
    flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if autopilot == "px4":
        return flag, float(PX4_MAIN_MODE_OFFBOARD), 0.0
    return flag, float(ARDUPILOT_MODE_GUIDED), 0.0


def setpoint(command_B, rpy_NED) -> tuple:
    """(frame, type_mask, vx, vy, vz, yaw_rate) of the station command
    (ν_x, ν_y, ν_z [m/s] in the tilted body B (FLU), ω_z [rad/s]) at the
    autopilot's attitude (ATTITUDE roll, pitch, yaw)."""
    vx, vy, vz, yaw_rate = frames.body_command_to_heading_ned(command_B,
                                                              rpy_NED)
    return FRAME, TYPE_MASK_VELOCITY_YAW_RATE, vx, vy, vz, yaw_rate


ZERO_SETPOINT = (FRAME, TYPE_MASK_VELOCITY_YAW_RATE, 0.0, 0.0, 0.0, 0.0)


def choose_setpoint(phase: int, command, command_time, rpy_NED, now: float,
                    watchdog: float) -> tuple:
    """(setpoint tuple, reason it is zero or "") for one send tick: the
    command only when engaged, fresh (``watchdog``), finite and with an
    attitude to rotate it by."""
    if phase != ENGAGED:
        return ZERO_SETPOINT, "not engaged"
    if command is None or command_time is None:
        return ZERO_SETPOINT, "no command yet"
    if now - command_time > watchdog:
        return ZERO_SETPOINT, "watchdog"
    if rpy_NED is None:
        return ZERO_SETPOINT, "no attitude"
    command = np.asarray(command, float)
    if command.shape != (4,) or not np.all(np.isfinite(command)):
        return ZERO_SETPOINT, "non-finite command"
    return setpoint(command, rpy_NED), ""


def health_reason(now: float, heartbeat_time, attitude_time,
                  config: MavlinkConfig) -> str:
    """"" when the autopilot heartbeat and ATTITUDE are fresh, else why
    not."""
    if heartbeat_time is None:
        return "no autopilot heartbeat"
    if now - heartbeat_time > config.heartbeat_timeout:
        return (f"autopilot heartbeat lost ({now - heartbeat_time:.1f} s > "
                f"{config.heartbeat_timeout:g} s)")
    if attitude_time is None:
        return "no ATTITUDE"
    if now - attitude_time > config.attitude_timeout:
        return (f"ATTITUDE stale ({1e3 * (now - attitude_time):.0f} ms > "
                f"{1e3 * config.attitude_timeout:.0f} ms)")
    return ""


# ----------------------------------------------------------------------------
# STATUSTEXT, COMMAND_ACK and command retransmission (pure: times passed in).

STATUSTEXT_LEN = 50             # bytes of text in one STATUSTEXT
STATUSTEXT_CHUNK_TIMEOUT = 1.0  # [s] an unfinished chunked text waits
STATUSTEXT_MAX_OPEN = 16        # chunked texts assembled at once
STATUSTEXT_KEEP = 64            # recent texts kept to explain refusals
# STATUSTEXTs (WARNING or more severe) received this close [s] before or
# after a refusing COMMAND_ACK explain it (ArduPilot sends its text just
# before the ACK, PX4 often just after).
DENIAL_TEXT_WINDOW = 0.5
DENIAL_TEXTS = 3                # at most this many texts in one reason
# COMMAND_LONG: a command without an ACK after ACK_TIMEOUT is sent again
# with `confirmation` + 1, at most COMMAND_RETRANSMISSIONS times (MAVSDK's
# defaults). After an IN_PROGRESS ACK nothing is sent again; the final ACK
# is awaited for IN_PROGRESS_TIMEOUT after the newest IN_PROGRESS, and at
# most IN_PROGRESS_LIMIT after the first.
ACK_TIMEOUT = 0.5
COMMAND_RETRANSMISSIONS = 3
IN_PROGRESS_TIMEOUT = 10.0
IN_PROGRESS_LIMIT = 60.0

# What a refused command was, for its reason.
COMMAND_WHAT = {
    mavlink.MAV_CMD_DO_SET_MODE: "mode change",
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: "arming",
    mavlink.MAV_CMD_NAV_TAKEOFF: "take-off",
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: "message interval request"}

log = logging.getLogger(__name__)


def _enum_name(enum: str, value: int, prefix: str) -> str:
    entry = mavlink.enums.get(enum, {}).get(int(value))
    if entry is None:
        return str(int(value))
    return entry.name[len(prefix):] if entry.name.startswith(prefix) \
        else entry.name


def result_name(result: int) -> str:
    """"TEMPORARILY_REJECTED" for MAV_RESULT 1, etc."""
    return _enum_name("MAV_RESULT", result, "MAV_RESULT_")


def severity_name(severity: int) -> str:
    """"CRITICAL" for MAV_SEVERITY 2, etc."""
    return _enum_name("MAV_SEVERITY", severity, "MAV_SEVERITY_")


def command_name(command: int) -> str:
    """"COMPONENT_ARM_DISARM" for MAV_CMD 400, etc."""
    return _enum_name("MAV_CMD", command, "MAV_CMD_")


def display_text(text: str) -> str:
    """A STATUSTEXT for people: PX4's trailing tab (its "also sent as an
    event" mark) and other surrounding white space stripped, inner tabs
    as spaces."""
    return text.strip().replace("\t", " ")


def logging_level(severity: int) -> int:
    """The ``logging`` level of a MAV_SEVERITY (EMERGENCY..CRITICAL:
    CRITICAL, ERROR, WARNING, NOTICE/INFO: INFO, DEBUG)."""
    severity = int(severity)
    if severity <= mavlink.MAV_SEVERITY_CRITICAL:
        return logging.CRITICAL
    if severity == mavlink.MAV_SEVERITY_ERROR:
        return logging.ERROR
    if severity == mavlink.MAV_SEVERITY_WARNING:
        return logging.WARNING
    if severity <= mavlink.MAV_SEVERITY_INFO:
        return logging.INFO
    return logging.DEBUG


@dataclass(frozen=True)
class StatusText:
    """One (reassembled) STATUSTEXT: ``text`` as sent (PX4's trailing tab
    kept), the arrival time of its first chunk, whether chunks were
    missing."""

    time: float
    severity: int
    text: str
    complete: bool = True

    @property
    def display(self) -> str:
        return display_text(self.text) + ("" if self.complete
                                          else " (incomplete)")


class StatusTextAssembler:
    """Reassembles chunked STATUSTEXTs (MAVLink 2 ``id``/``chunk_seq``):
    ``id`` 0 is a text of its own; otherwise the chunks of one ``id`` are
    joined in ``chunk_seq`` order, the last being the one whose text is
    shorter than 50 bytes (has a NUL). A text whose chunks stop coming
    for STATUSTEXT_CHUNK_TIMEOUT is given out as it is: missing chunks as
    "…" and ``complete`` false, but complete when none is missing (a
    sender that sends no empty chunk after a text of a multiple of 50
    bytes)."""

    def __init__(self, timeout: float = STATUSTEXT_CHUNK_TIMEOUT):
        self.timeout = timeout
        self._open = collections.OrderedDict()   # id → dict

    def add(self, severity: int, raw: bytes, text_id: int, chunk_seq: int,
            now: float) -> list:
        """The texts this chunk completes ([] or [StatusText])."""
        raw = bytes(raw)
        last = b"\0" in raw or len(raw) < STATUSTEXT_LEN
        raw = raw.split(b"\0", 1)[0]
        if not text_id:
            return [StatusText(now, int(severity), _decode(raw))]
        entry = self._open.get(text_id)
        if entry is None:
            entry = dict(time=now, severity=int(severity), chunks={},
                         last=None, updated=now)
            self._open[text_id] = entry
        entry["chunks"][int(chunk_seq)] = raw
        entry["updated"] = now
        if last:
            entry["last"] = int(chunk_seq)
        out = []
        n = entry["last"]
        if n is not None and all(k in entry["chunks"] for k in range(n + 1)):
            del self._open[text_id]
            out.append(self._text(entry, complete=True))
        while len(self._open) > STATUSTEXT_MAX_OPEN:
            _, oldest = self._open.popitem(last=False)
            out.append(self._text(oldest, complete=True))
        return out

    def flush(self, now: float) -> list:
        """The texts whose chunks stopped coming."""
        out = []
        for text_id in [k for k, e in self._open.items()
                        if now - e["updated"] > self.timeout]:
            out.append(self._text(self._open.pop(text_id), complete=True))
        return out

    @staticmethod
    def _text(entry: dict, complete: bool) -> StatusText:
        """The text of an entry; incomplete when ``complete`` is false or
        a chunk up to the last known one is missing."""
        chunks = entry["chunks"]
        end = entry["last"] if entry["last"] is not None else max(chunks)
        parts = [chunks.get(k) for k in range(end + 1)]
        complete = complete and all(p is not None for p in parts)
        text = "".join(_decode(p) if p is not None else "…"
                       for p in _merge(parts))
        return StatusText(entry["time"], entry["severity"], text, complete)


def _merge(parts: list) -> list:
    """Adjacent byte chunks joined (so that a UTF-8 character split across
    chunks decodes), None (missing) kept apart."""
    out = []
    for p in parts:
        if p is not None and out and out[-1] is not None:
            out[-1] = out[-1] + p
        else:
            out.append(p)
    return out


def _decode(raw: bytes) -> str:
    return raw.decode("utf-8", errors="replace")


def denial_reason(command: int, result: int, texts) -> str:
    """"arming refused: Arming denied: Resolve system health failures
    first (TEMPORARILY_REJECTED)": what was refused, the autopilot's words
    (``texts``, display form, at most DENIAL_TEXTS distinct ones) and the
    ACK's result."""
    what = COMMAND_WHAT.get(int(command), command_name(command))
    words = []
    for text in texts:
        if text and text not in words:
            words.append(text)
    words = words[-DENIAL_TEXTS:]
    if not words:
        return f"{what} refused ({result_name(result)}, no STATUSTEXT)"
    return f"{what} refused: {'; '.join(words)} ({result_name(result)})"


def explaining_texts(texts, ack_time: float,
                     window: float = DENIAL_TEXT_WINDOW) -> list:
    """The display texts of the STATUSTEXTs (WARNING or more severe)
    received within ``window`` of a refusing ACK, in arrival order."""
    return [t.display for t in texts
            if abs(t.time - ack_time) <= window
            and t.severity <= mavlink.MAV_SEVERITY_WARNING]


@dataclass
class PendingCommand:
    """A COMMAND_LONG sent and not finally acknowledged."""

    command: int
    params: tuple
    confirmation: int
    first_sent: float
    last_sent: float
    in_progress_since: float = None
    last_progress_time: float = None
    progress: int = None            # 0-100 (255: unknown), of IN_PROGRESS


class CommandTracker:
    """The command protocol's bookkeeping: which COMMAND_LONGs await their
    ACK, when to send one again (``confirmation`` 0, 1, 2, … up to
    COMMAND_RETRANSMISSIONS), IN_PROGRESS (no retransmission; the final
    ACK awaited with IN_PROGRESS_TIMEOUT/IN_PROGRESS_LIMIT). An ACK
    settles the oldest pending command of its id."""

    def __init__(self, *, ack_timeout: float = ACK_TIMEOUT,
                 retransmissions: int = COMMAND_RETRANSMISSIONS,
                 in_progress_timeout: float = IN_PROGRESS_TIMEOUT,
                 in_progress_limit: float = IN_PROGRESS_LIMIT):
        self.ack_timeout = ack_timeout
        self.retransmissions = retransmissions
        self.in_progress_timeout = in_progress_timeout
        self.in_progress_limit = in_progress_limit
        self._pending = []

    def sent(self, command: int, params, now: float) -> PendingCommand:
        """A new command (confirmation 0) just sent."""
        entry = PendingCommand(int(command), tuple(params), 0, now, now)
        self._pending.append(entry)
        return entry

    def ack(self, command: int, result: int, progress: int, now: float):
        """(entry or None, final): the pending command this ACK settles
        (None: none of its id was pending) and whether it is final (not
        IN_PROGRESS)."""
        entry = next((e for e in self._pending if e.command == int(command)),
                     None)
        if int(result) == mavlink.MAV_RESULT_IN_PROGRESS:
            if entry is not None:
                if entry.in_progress_since is None:
                    entry.in_progress_since = now
                entry.last_progress_time = now
                entry.progress = int(progress)
            return entry, False
        if entry is not None:
            self._pending.remove(entry)
        return entry, True

    def due(self, now: float) -> tuple:
        """(retransmissions, expired): the commands to send again now
        (their confirmation already incremented) and the ones given up,
        as (entry, why)."""
        again, expired = [], []
        for e in list(self._pending):
            if e.in_progress_since is not None:
                deadline = min(e.last_progress_time + self.in_progress_timeout,
                               e.in_progress_since + self.in_progress_limit)
                if now >= deadline:
                    self._pending.remove(e)
                    expired.append((e, f"no final COMMAND_ACK "
                                    f"{now - e.in_progress_since:.1f} s "
                                    f"after IN_PROGRESS"
                                    + _progress_text(e.progress)))
            elif now - e.last_sent >= self.ack_timeout:
                if e.confirmation < self.retransmissions:
                    e.confirmation += 1
                    e.last_sent = now
                    again.append(e)
                else:
                    self._pending.remove(e)
                    expired.append((e, f"no COMMAND_ACK after "
                                    f"{e.confirmation + 1} transmissions"))
        return again, expired

    def cancel(self, commands) -> list:
        """Stops awaiting (and sending again) these command ids."""
        commands = set(commands)
        gone = [e for e in self._pending if e.command in commands]
        self._pending = [e for e in self._pending
                         if e.command not in commands]
        return gone

    def pending(self) -> frozenset:
        return frozenset(e.command for e in self._pending)

    def entries(self) -> list:
        return list(self._pending)


def _progress_text(progress) -> str:
    if progress is None or progress > 100:
        return ""
    return f" (progress {progress} %)"


@dataclass(frozen=True)
class LinkObservation:
    """What the state machine sees at one tick (times: the link's clock)."""

    now: float
    heartbeat_time: float = None
    attitude_time: float = None
    armed: bool = False
    in_mode: bool = False
    custom_mode: int = 0
    # Measured ATTITUDE / LOCAL_POSITION_NED rates are at least half the
    # asked ones.
    streams_ok: bool = False
    # Result of the last MAV_CMD_NAV_TAKEOFF acknowledgement (None: none).
    takeoff_result: int = None
    # Height climbed since the take-off request [m] (ArduPilot).
    climbed: float = 0.0
    # MAV_CMD ids of the commands awaiting their final COMMAND_ACK (or
    # the STATUSTEXT that explains a refusal): not requested again
    # meanwhile (the link sends them again itself, confirmation + 1).
    pending: frozenset = frozenset()
    # The newest refusal reason per MAV_CMD id ("arming refused: …").
    refusals: dict = field(default_factory=dict)


@dataclass(frozen=True)
class LinkState:
    """The link's phase and bookkeeping (see the module docstring)."""

    phase: int = CONNECTING
    phase_time: float = 0.0
    established: bool = False
    reason: str = ""
    last_mode_request: float = -math.inf
    last_arm_request: float = -math.inf
    last_takeoff_request: float = -math.inf
    takeoff_accepted_time: float = None
    last_interval_request: float = -math.inf
    interval_requests: int = 0
    # Seen in the requested mode / armed while engaging (losing either
    # afterwards is the pilot's doing: disengage, never re-request).
    mode_seen: bool = False
    armed_seen: bool = False

    @property
    def streaming(self) -> bool:
        """Whether set-points go out in this state: not while connecting,
        nor from the moment an ArduPilot take-off is requested (not only
        once accepted: ArduCopter abandons a take-off for any set-point,
        even one sent before the ACK) until the hand-over."""
        return (self.phase != CONNECTING
                and self.takeoff_accepted_time is None
                and not (self.phase == ENGAGING
                         and self.last_takeoff_request > -math.inf))


def _to(state: LinkState, phase: int, now: float, reason: str) -> LinkState:
    return replace(state, phase=phase, phase_time=now, reason=reason,
                   takeoff_accepted_time=None)


def link_step(state: LinkState, obs: LinkObservation, config: MavlinkConfig,
              *, takeoff_altitude: float = 1.0) -> tuple:
    """One tick of the link's state machine: (new state, actions), the
    actions among REQUEST_INTERVALS, SET_MODE, ARM, TAKEOFF."""
    now = obs.now
    actions = []
    s = state
    if s.phase == FAILED:
        return s, actions
    reason = health_reason(now, obs.heartbeat_time, obs.attitude_time, config)
    if s.established and reason:
        return _to(s, FAILED, now, reason), actions
    if (obs.heartbeat_time is not None and not obs.streams_ok
            and ACTION_COMMAND[REQUEST_INTERVALS] not in obs.pending
            and s.interval_requests < MAX_INTERVAL_REQUESTS
            and now - s.last_interval_request >= INTERVAL_RETRY):
        actions.append(REQUEST_INTERVALS)
        s = replace(s, last_interval_request=now,
                    interval_requests=s.interval_requests + 1)
    if s.phase == CONNECTING:
        if not reason:
            s = replace(_to(s, PREFLIGHT, now, "autopilot heartbeat and "
                            "attitude received"), established=True)
        return s, actions
    if s.phase == PREFLIGHT:
        if not config.engage:
            if obs.armed and obs.in_mode:
                s = _to(s, ENGAGED, now, "the pilot armed and selected the "
                        "mode")
        elif now - s.phase_time >= config.preflight_stream:
            s = _to(s, ENGAGING, now, f"set-points streamed for "
                    f"{now - s.phase_time:.1f} s")
        else:
            return s, actions
    if s.phase == ENGAGING:
        return _engage(s, obs, config, takeoff_altitude, actions)
    if s.phase == ENGAGED:
        if not obs.in_mode:
            main, sub = decode_mode(config.autopilot, obs.custom_mode)
            s = _to(s, DISENGAGED, now, f"the mode was taken away (custom "
                    f"mode {obs.custom_mode:#x}: main {main}, sub {sub})")
        elif not obs.armed:
            s = _to(s, DISENGAGED, now, "disarmed")
    return s, actions


def _engage(s: LinkState, obs: LinkObservation, config: MavlinkConfig,
            takeoff_altitude: float, actions: list) -> tuple:
    now = obs.now
    if s.mode_seen and not obs.in_mode:
        main, sub = decode_mode(config.autopilot, obs.custom_mode)
        return _to(s, DISENGAGED, now, "the mode was taken away while "
                   f"engaging (custom mode {obs.custom_mode:#x}: main {main}, "
                   f"sub {sub})"), actions
    if s.armed_seen and not obs.armed:
        return _to(s, DISENGAGED, now, "disarmed while engaging"), actions
    s = replace(s, mode_seen=s.mode_seen or obs.in_mode,
                armed_seen=s.armed_seen or obs.armed)
    # The engage timeout covers the mode and arming requests; an accepted
    # ArduPilot take-off has its own (ARDUPILOT_TAKEOFF_TIMEOUT, below).
    if now - s.phase_time > ENGAGE_TIMEOUT and s.takeoff_accepted_time is None:
        action = (SET_MODE if not obs.in_mode else ARM if not obs.armed
                  else TAKEOFF)
        what = {SET_MODE: "the mode", ARM: "arming",
                TAKEOFF: "the take-off"}[action]
        refusal = obs.refusals.get(ACTION_COMMAND[action])
        return _to(s, FAILED, now, f"engage timed out after "
                   f"{ENGAGE_TIMEOUT:g} s waiting for {what}"
                   + (f" (last: {refusal})" if refusal else "")), actions
    if not obs.in_mode:
        if (now - s.last_mode_request >= COMMAND_RETRY
                and ACTION_COMMAND[SET_MODE] not in obs.pending):
            actions.append(SET_MODE)
            s = replace(s, last_mode_request=now)
        return s, actions
    if not obs.armed:
        if (now - s.last_arm_request >= COMMAND_RETRY
                and ACTION_COMMAND[ARM] not in obs.pending):
            actions.append(ARM)
            s = replace(s, last_arm_request=now)
        return s, actions
    if config.autopilot == "px4":
        return _to(s, ENGAGED, now, "offboard and armed"), actions
    # ArduPilot: GUIDED and armed; take off, then hand over.
    if s.takeoff_accepted_time is None:
        if obs.takeoff_result in (mavlink.MAV_RESULT_ACCEPTED,
                                  mavlink.MAV_RESULT_IN_PROGRESS):
            return replace(s, takeoff_accepted_time=now), actions
        if obs.takeoff_result is not None:
            # Refused (already flying, typically): fly on our set-points.
            refusal = (obs.refusals.get(ACTION_COMMAND[TAKEOFF])
                       or f"take-off refused ("
                       f"{result_name(obs.takeoff_result)})")
            return _to(s, ENGAGED, now, f"GUIDED and armed ({refusal}); "
                       "flying on our set-points"), actions
        if (now - s.last_takeoff_request >= COMMAND_RETRY
                and ACTION_COMMAND[TAKEOFF] not in obs.pending):
            actions.append(TAKEOFF)
            s = replace(s, last_takeoff_request=now)
        return s, actions
    if (obs.climbed >= ARDUPILOT_TAKEOFF_FRACTION * takeoff_altitude
            or now - s.takeoff_accepted_time > ARDUPILOT_TAKEOFF_TIMEOUT):
        return _to(s, ENGAGED, now, f"GUIDED, armed, climbed "
                   f"{obs.climbed:.2f} m"), actions
    return s, actions


# ----------------------------------------------------------------------------
# The threaded link.

@dataclass
class LinkSnapshot:
    """The link's newest data in the project's frames (ages in s, ``inf``
    before the first message; NaN values before the first message, and
    ``p_WB``/``v_WB`` NaN when odometry is older than POSITION_TIMEOUT)."""

    phase: int = CONNECTING
    healthy: bool = False
    engaged: bool = False
    armed: bool = False
    in_mode: bool = False
    custom_mode: int = 0
    attitude_W: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    angular_velocity_B: np.ndarray = field(
        default_factory=lambda: np.full(3, np.nan))
    p_WB: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    v_WB: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    heartbeat_age: float = math.inf
    attitude_age: float = math.inf
    position_age: float = math.inf
    attitude_rate: float = 0.0      # measured [Hz]
    position_rate: float = 0.0
    setpoint_rate: float = 0.0
    received: int = 0               # messages used
    rejected: int = 0               # bad datagrams/frames, other senders
    setpoints_sent: int = 0
    # Every valid message parsed (any sender) and every message sent (what
    # the telemetry log records).
    messages_received: int = 0
    messages_sent: int = 0
    # The autopilot's clock: time_boot_ms [ms] of its newest message that
    # has one, of the newest ATTITUDE and LOCAL_POSITION_NED (NaN before
    # the first), and the wall-clock time [s since the epoch] when the
    # newest one arrived.
    time_boot_ms: float = math.nan
    attitude_time_boot_ms: float = math.nan
    position_time_boot_ms: float = math.nan
    time_boot_received: float = math.nan
    # The epoch time of the autopilot's boot, estimated as the smallest
    # (arrival − time_boot_ms) since the last reboot (the link latency
    # only adds) [s]; NaN before the first message.
    boot_unix_time: float = math.nan
    zero_reason: str = ""           # why the last set-point was zero
    reason: str = ""                # of the last phase change
    statustexts: int = 0            # STATUSTEXTs received (reassembled)
    # The newest refused command, in the autopilot's words ("arming
    # refused: Arming denied: … (TEMPORARILY_REJECTED)"); "" if none.
    refusal: str = ""
    retransmissions: int = 0        # COMMAND_LONGs sent again
    # MAVLink 2 signing: on or off, and its counters
    # (uam_drake.hardware.mavlink_signing.COUNTS: signed, bad_signature,
    # replayed, stale, streams_full, unsigned_rejected, unsigned_accepted;
    # all 0 when off).
    signing: bool = False
    signing_counts: dict = field(default_factory=dict)

    @property
    def signing_rejected(self) -> int:
        """Incoming messages dropped by the signature check."""
        c = self.signing_counts
        return sum(c.get(k, 0) for k in ("bad_signature", "replayed",
                                          "stale", "streams_full",
                                          "unsigned_rejected"))

    @property
    def phase_name(self) -> str:
        return LINK_PHASE_NAMES[self.phase]


class _Rate:
    """Messages per second over the last RATE_WINDOW."""

    def __init__(self):
        self._times = collections.deque(maxlen=2000)

    def add(self, t: float):
        self._times.append(t)

    def rate(self, now: float) -> float:
        while self._times and self._times[0] < now - RATE_WINDOW:
            self._times.popleft()
        return len(self._times) / RATE_WINDOW


class AutopilotLink:
    """The threaded MAVLink link (see the module docstring).

    ``start()`` opens the connection and starts a receive and a send
    thread; ``command(c)`` hands over the station's base command
    (ν_x, ν_y, ν_z, ω_z in B); ``latest()`` returns a thread-safe
    :class:`LinkSnapshot`; ``stop()`` sends zero, stops the threads and
    closes the connection. ``events`` lists (clock time [s], text) of
    phase changes, every STATUSTEXT (``STATUSTEXT CRITICAL: …``), refused
    commands in the autopilot's words (``arming refused: …``), commands
    given up or in progress, stream warnings and autopilot reboots;
    ``statustexts`` every :class:`StatusText` received. With
    :meth:`set_telemetry_log` every message sent and received goes to a
    :class:`~uam_drake.hardware.mavlink_transport.TelemetryLog` too.

    Args:
        config: the scenario's ``hardware.mavlink``.
        takeoff_altitude: ArduPilot's NAV_TAKEOFF altitude [m] (the
            mission's ``takeoff_altitude``).
        transport: an open transport (tests); default from
            ``config.connection``.
        clock: the link's clock (phases, ages, events).
        wall_clock: the epoch clock of the autopilot-clock estimate.
    """

    def __init__(self, config: MavlinkConfig, *, takeoff_altitude: float = 1.0,
                 transport=None, clock=time.monotonic, wall_clock=time.time):
        self.config = config
        self._wall_clock = wall_clock
        self._tlog = None
        self._messages_sent = 0
        self._messages_received = 0
        self._time_boot = None          # (time_boot_ms, arrival epoch)
        self._attitude_boot = math.nan
        self._position_boot = math.nan
        self._boot_unix = math.nan
        self._takeoff_altitude = float(takeoff_altitude)
        self._transport = transport
        self._clock = clock
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._wake = threading.Event()      # a new command: send it now
        self._threads = []
        self._next_heartbeat = None     # the send loop's heartbeat due
        self._start_time = clock()
        self._send_lock = threading.Lock()
        self._encoder = mavlink.MAVLink(None, config.source_system,
                                        config.source_component)
        # Signing (the key file is read here: a bad one raises
        # ScenarioError before anything is opened).
        self._signing = None
        if config.signing.key_file:
            self._signing = Signing(
                LoadSigningKey(config.signing.key_file),
                config.signing.link_id,
                accept_unsigned=config.signing.accept_unsigned,
                unsigned_ids=LINK_UNSIGNED_IDS, wall_clock=wall_clock)
            self._signing.attach(self._encoder)
        self._stream_parser = None
        self._state = LinkState(phase_time=self._start_time)
        self._command = None
        self._command_time = None
        self._heartbeat = None          # (time, base_mode, custom_mode)
        self._attitude = None           # (time, rpy_NED, rates_FRD)
        self._position = None           # (time, p_NED, v_NED)
        self._takeoff_result = None
        self._takeoff_z = None          # NED z at the take-off request
        self._tracker = CommandTracker()
        self._retransmissions = 0
        self._assembler = StatusTextAssembler()
        # Every STATUSTEXT (StatusText), and the recent ones that explain
        # a refusal.
        self.statustexts = []
        self._recent_texts = collections.deque(maxlen=STATUSTEXT_KEEP)
        self._denials = []              # (ack time, command, result)
        self._refusals = {}             # MAV_CMD → reason
        self._refusal = ""
        self._attitude_rate = _Rate()
        self._position_rate = _Rate()
        self._setpoint_rate = _Rate()
        self._received = 0
        self._rejected = 0
        self._sent = 0
        self._zero_reason = "not engaged"
        self.events = []
        self.errors = []                # exceptions in the threads

    # --- lifecycle -----------------------------------------------------

    def start(self):
        """Opens the connection (if not given) and starts the threads."""
        if self._threads:
            return
        if self._transport is None:
            self._transport = OpenTransport(self.config.connection,
                                            self.config.baudrate)
        self._start_time = self._clock()
        with self._lock:
            self._state = LinkState(phase_time=self._start_time)
        self._stop.clear()
        self._threads = [
            threading.Thread(target=self._guarded, args=(self._receive_loop,),
                             name="mavlink-rx", daemon=True),
            threading.Thread(target=self._guarded, args=(self._send_loop,),
                             name="mavlink-tx", daemon=True)]
        for t in self._threads:
            t.start()

    def stop(self, timeout: float = 2.0):
        """Zero set-point, threads joined, connection closed."""
        with self._lock:
            self._command = None
        self._stop.set()
        self._wake.set()
        for t in self._threads:
            t.join(timeout)
        if self._transport is not None:
            if self._state.streaming:
                self._send_setpoint(ZERO_SETPOINT)
            self._transport.close()
        self._threads = []

    @property
    def transport(self):
        return self._transport

    def set_telemetry_log(self, tlog):
        """Records every message sent and received from now on in ``tlog``
        (``record(data, sent=...)``; None: stop recording). The caller
        closes it after :meth:`stop` (whose last zero set-point is
        recorded too)."""
        self._tlog = tlog

    def _guarded(self, loop):
        try:
            loop()
        except Exception as e:  # keep the reason; the link goes unhealthy
            self.errors.append(repr(e))
            with self._lock:
                self._state = _to(self._state, FAILED, self._clock(),
                                  f"link thread crashed: {e!r}")
            self._event(f"link thread crashed: {e!r}")

    def _event(self, text: str):
        self.events.append((self._clock(), text))

    # --- the controller's side ----------------------------------------

    def command(self, command_B):
        """The newest base command (4: ν_x, ν_y, ν_z [m/s] in B, ω_z)."""
        c = np.array(command_B, dtype=float).reshape(4)
        with self._lock:
            self._command = c
            self._command_time = self._clock()
        self._wake.set()

    def latest(self) -> LinkSnapshot:
        now = self._clock()
        with self._lock:
            s = self._state
            heartbeat, attitude, position = (self._heartbeat, self._attitude,
                                             self._position)
            snap = LinkSnapshot(
                phase=s.phase, reason=s.reason, received=self._received,
                rejected=self._rejected, setpoints_sent=self._sent,
                messages_received=self._messages_received,
                messages_sent=self._messages_sent,
                attitude_time_boot_ms=self._attitude_boot,
                position_time_boot_ms=self._position_boot,
                boot_unix_time=self._boot_unix,
                zero_reason=self._zero_reason,
                statustexts=len(self.statustexts), refusal=self._refusal,
                retransmissions=self._retransmissions,
                signing=self._signing is not None,
                signing_counts=(self._signing.snapshot()
                                if self._signing is not None else {}),
                attitude_rate=self._attitude_rate.rate(now),
                position_rate=self._position_rate.rate(now),
                setpoint_rate=self._setpoint_rate.rate(now))
            if self._time_boot is not None:
                snap.time_boot_ms, snap.time_boot_received = self._time_boot
        X_WL = self.config.local_frame.ToRigidTransform()
        if heartbeat is not None:
            t, base_mode, custom_mode = heartbeat
            snap.heartbeat_age = now - t
            snap.armed = is_armed(base_mode)
            snap.in_mode = in_control_mode(self.config.autopilot, base_mode,
                                           custom_mode)
            snap.custom_mode = int(custom_mode)
        if attitude is not None:
            t, rpy_NED, rates_FRD = attitude
            snap.attitude_age = now - t
            snap.attitude_W = frames.ned_to_world_attitude(rpy_NED, X_WL)
            snap.angular_velocity_B = frames.frd_to_flu(rates_FRD)
        if position is not None:
            t, p_NED, v_NED = position
            snap.position_age = now - t
            if snap.position_age <= POSITION_TIMEOUT:
                snap.p_WB = frames.ned_to_world_position(p_NED, X_WL)
                snap.v_WB = frames.ned_to_world_velocity(v_NED, X_WL)
        reason = health_reason(now, None if heartbeat is None else
                               heartbeat[0], None if attitude is None else
                               attitude[0], self.config)
        snap.healthy = bool(s.established and s.phase != FAILED
                            and not reason)
        snap.engaged = s.phase == ENGAGED
        return snap

    # --- receiving -------------------------------------------------------

    def _parse(self, data: bytes, datagram: bool) -> tuple:
        """(valid messages, count of bad frames) of one datagram (parsed
        with a parser of its own) or stream chunk; never raises."""
        parser = None if datagram else self._stream_parser
        if parser is None:
            parser = mavlink.MAVLink(None)
            parser.robust_parsing = True
            if not datagram:
                self._stream_parser = parser
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:
            self._stream_parser = None
            return [], 1
        good = [m for m in messages if m.get_type() != "BAD_DATA"
                and not m.get_type().startswith("UNKNOWN")]
        return good, len(messages) - len(good)

    def _receive_loop(self):
        transport = self._transport
        while not self._stop.is_set():
            for data, sender in transport.receive(0.05):
                self._receive(data, sender)

    def _receive(self, data: bytes, sender):
        """One datagram (or stream chunk) from ``sender``. Counts as
        rejected: a datagram that gives no message of the autopilot (unless
        the signature check dropped it: counted there), and (streams) each
        bad frame or foreign message. On a signed link every message is
        checked first (:meth:`Signing.check`); a dropped one is never
        used."""
        transport = self._transport
        if not transport.accepts(sender):
            with self._lock:
                self._rejected += 1
            return
        messages, bad = self._parse(data, transport.datagrams)
        self._record_received(messages)
        used = dropped = 0
        signing = self._signing
        for m in messages:
            try:
                why = "" if signing is None else CheckMessage(signing, m)
                if why:
                    dropped += 1
                    self._signing_drop(why, m)
                    continue
                if (m.get_srcSystem() != self.config.target_system
                        or m.get_srcComponent()
                        != self.config.target_component):
                    bad += 1
                    continue
                transport.pin(sender)
                self._handle(m, self._clock())
                self._note_boot_time(m)
                used += 1
            except Exception:   # a malformed field
                bad += 1
        if transport.datagrams:
            bad = 0 if used or dropped else 1
        if bad:
            with self._lock:
                self._rejected += bad

    def _signing_drop(self, why: str, m):
        """An event on the first drop of each kind (the rest are only
        counted)."""
        if self._signing.counts.get(why) == 1:
            self._event(f"signing: dropped {m.get_type()} from "
                        f"{m.get_srcSystem()}/{m.get_srcComponent()} "
                        f"({why}); further drops are counted in "
                        f"hardware.status")

    def _record_received(self, messages):
        """Counts (and records in the telemetry log) every valid message
        received, whoever sent it."""
        if not messages:
            return
        tlog = self._tlog
        if tlog is not None:
            for m in messages:
                tlog.record(bytes(m.get_msgbuf()), sent=False)
        with self._lock:
            self._messages_received += len(messages)

    def _note_boot_time(self, m):
        """The autopilot's clock from a message of the autopilot's that
        has ``time_boot_ms``."""
        boot = getattr(m, "time_boot_ms", None)
        if boot is None:
            return
        boot = int(boot)
        arrival = self._wall_clock()
        kind = m.get_type()
        rebooted = None
        with self._lock:
            if (self._time_boot is not None
                    and boot < self._time_boot[0] - REBOOT_BACKSTEP_MS):
                rebooted = int(self._time_boot[0])
                self._boot_unix = math.nan
            self._time_boot = (float(boot), arrival)
            offset = arrival - 1e-3 * boot
            if not offset >= self._boot_unix:     # NaN too
                self._boot_unix = offset
            if kind == "ATTITUDE":
                self._attitude_boot = float(boot)
            elif kind == "LOCAL_POSITION_NED":
                self._position_boot = float(boot)
        if rebooted is not None:
            self._event(f"autopilot time_boot_ms went back from {rebooted} "
                        f"to {boot} ms (rebooted?)")

    def _handle(self, m, now: float):
        kind = m.get_type()
        with self._lock:
            if kind == "HEARTBEAT":
                self._heartbeat = (now, int(m.base_mode), int(m.custom_mode))
            elif kind == "ATTITUDE":
                rpy = (float(m.roll), float(m.pitch), float(m.yaw))
                rates = (float(m.rollspeed), float(m.pitchspeed),
                         float(m.yawspeed))
                if not all(map(math.isfinite, rpy + rates)):
                    self._rejected += 1
                    return
                self._attitude = (now, rpy, rates)
                self._attitude_rate.add(now)
            elif kind == "LOCAL_POSITION_NED":
                p = (float(m.x), float(m.y), float(m.z))
                v = (float(m.vx), float(m.vy), float(m.vz))
                if not all(map(math.isfinite, p + v)):
                    self._rejected += 1
                    return
                self._position = (now, p, v)
                self._position_rate.add(now)
            elif kind == "COMMAND_ACK":
                # Only the acks addressed to us (0: the sender left the
                # MAVLink 2 target fields out).
                if (getattr(m, "target_system", 0) not in
                        (0, self.config.source_system)
                        or getattr(m, "target_component", 0) not in
                        (0, self.config.source_component)):
                    return
                self._on_ack(int(m.command), int(m.result),
                             int(getattr(m, "progress", 0) or 0), now)
            elif kind == "STATUSTEXT":
                raw = getattr(m, "_text_raw", None)
                if raw is None:
                    raw = str(m.text).encode("utf-8")
                for text in self._assembler.add(
                        int(m.severity), raw, int(getattr(m, "id", 0) or 0),
                        int(getattr(m, "chunk_seq", 0) or 0), now):
                    self._on_statustext(text)
            else:
                return
            self._received += 1

    def _on_statustext(self, text: StatusText):
        """Logs a (reassembled) STATUSTEXT: module logger, events, the
        list (under the lock)."""
        self.statustexts.append(text)
        self._recent_texts.append(text)
        name = severity_name(text.severity)
        log.log(logging_level(text.severity), "autopilot STATUSTEXT %s: %s",
                name, text.display)
        self._event(f"STATUSTEXT {name}: {text.display}")

    def _on_ack(self, command: int, result: int, progress: int, now: float):
        """A COMMAND_ACK for us (under the lock): settles the pending
        command; a refusal is explained once the STATUSTEXTs around it
        are in (:meth:`_service`)."""
        entry, final = self._tracker.ack(command, result, progress, now)
        if not final:
            if entry is not None and entry.in_progress_since == now:
                self._event(f"{command_name(command)} in progress"
                            + _progress_text(progress))
            if command == mavlink.MAV_CMD_NAV_TAKEOFF:
                self._takeoff_result = result
            return
        if entry is not None and entry.in_progress_since is not None:
            self._event(f"{command_name(command)} finished after "
                        f"{now - entry.in_progress_since:.1f} s in "
                        f"progress: {result_name(result)}")
        if result == mavlink.MAV_RESULT_ACCEPTED:
            if command == mavlink.MAV_CMD_NAV_TAKEOFF:
                self._takeoff_result = result
            return
        self._denials.append((now, command, result))

    def _service(self, now: float) -> list:
        """The send loop's bookkeeping at ``now``: unfinished chunked
        STATUSTEXTs timed out, refusals explained (DENIAL_TEXT_WINDOW
        after their ACK), commands without an ACK to send again (returned:
        PendingCommand, confirmation already incremented), given up ones
        reported; engage commands forgotten outside ``engaging``."""
        with self._lock:
            for text in self._assembler.flush(now):
                self._on_statustext(text)
            done = [d for d in self._denials
                    if now - d[0] >= DENIAL_TEXT_WINDOW]
            for d in done:
                self._denials.remove(d)
                ack_time, command, result = d
                reason = denial_reason(command, result, explaining_texts(
                    self._recent_texts, ack_time))
                self._refusals[command] = reason
                self._refusal = reason
                if command == mavlink.MAV_CMD_NAV_TAKEOFF:
                    self._takeoff_result = result
                log.warning("autopilot: %s", reason)
                self._event(reason)
            if self._state.phase not in (CONNECTING, PREFLIGHT, ENGAGING):
                self._tracker.cancel(ENGAGE_COMMANDS)
            again, expired = self._tracker.due(now)
            self._retransmissions += len(again)
            for entry, why in expired:
                what = COMMAND_WHAT.get(entry.command,
                                        command_name(entry.command))
                text = f"{what} ({command_name(entry.command)}): {why}"
                log.warning("autopilot link: %s", text)
                self._event(text)
        return again

    # --- sending ---------------------------------------------------------

    def _send(self, message) -> bool:
        # pack() does not advance the sequence number (pymavlink's send()
        # does); both threads send, so pack and advance under one lock.
        with self._send_lock:
            try:
                if self._signing is not None:
                    self._signing.stamp(self._encoder)
                data = message.pack(self._encoder)
            except Exception as e:
                self.errors.append(repr(e))
                return False
            self._encoder.seq = (self._encoder.seq + 1) % 256
        data = bytes(data)
        if not self._transport.send(data):
            return False
        tlog = self._tlog
        if tlog is not None:
            tlog.record(data, sent=True)
        with self._lock:
            self._messages_sent += 1
        return True

    def _time_boot_ms(self) -> int:
        return int(1e3 * (self._clock() - self._start_time)) & 0xFFFFFFFF

    def _send_heartbeat(self):
        self._send(self._encoder.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
            0, 0, mavlink.MAV_STATE_ACTIVE))

    def _send_command(self, command: int, *params):
        """A new COMMAND_LONG (confirmation 0), awaited by the tracker."""
        p = tuple(params) + (0.0,) * (7 - len(params))
        with self._lock:
            self._tracker.sent(command, p, self._clock())
        self._transmit(command, p, 0)

    def _transmit(self, command: int, params: tuple, confirmation: int):
        self._send(self._encoder.command_long_encode(
            self.config.target_system, self.config.target_component,
            command, confirmation, *params))

    def _send_setpoint(self, sp: tuple):
        frame, mask, vx, vy, vz, yaw_rate = sp
        if self._send(self._encoder.set_position_target_local_ned_encode(
                self._time_boot_ms(), self.config.target_system,
                self.config.target_component, frame, mask, 0.0, 0.0, 0.0,
                vx, vy, vz, 0.0, 0.0, 0.0, 0.0, yaw_rate)):
            self._sent += 1
            self._setpoint_rate.add(self._clock())

    def _observation(self, now: float) -> LinkObservation:
        config = self.config
        heartbeat, attitude, position = (self._heartbeat, self._attitude,
                                         self._position)
        armed = in_mode = False
        custom_mode = 0
        if heartbeat is not None:
            armed = is_armed(heartbeat[1])
            in_mode = in_control_mode(config.autopilot, heartbeat[1],
                                      heartbeat[2])
            custom_mode = heartbeat[2]
        streams_ok = (
            self._attitude_rate.rate(now) >= 0.5 * config.attitude_rate and
            self._position_rate.rate(now) >= 0.5 * config.position_rate)
        climbed = 0.0
        if self._takeoff_z is not None and position is not None:
            climbed = self._takeoff_z - position[1][2]
        return LinkObservation(
            now=now,
            heartbeat_time=None if heartbeat is None else heartbeat[0],
            attitude_time=None if attitude is None else attitude[0],
            armed=armed, in_mode=in_mode, custom_mode=custom_mode,
            streams_ok=streams_ok, takeoff_result=self._takeoff_result,
            climbed=climbed,
            pending=self._tracker.pending() | frozenset(
                command for _, command, _ in self._denials),
            refusals=dict(self._refusals))

    def _act(self, action: str):
        config = self.config
        if action == REQUEST_INTERVALS:
            for message_id, rate in (
                    (mavlink.MAVLINK_MSG_ID_ATTITUDE, config.attitude_rate),
                    (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                     config.position_rate)):
                self._send_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                   float(message_id), 1e6 / rate)
        elif action == SET_MODE:
            self._send_command(mavlink.MAV_CMD_DO_SET_MODE,
                               *set_mode_params(config.autopilot))
        elif action == ARM:
            self._send_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        elif action == TAKEOFF:
            with self._lock:
                self._takeoff_result = None
                if self._position is not None:
                    self._takeoff_z = self._position[1][2]
            self._send_command(mavlink.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 0.0,
                               math.nan, math.nan, math.nan,
                               self._takeoff_altitude)

    def _tick(self, now: float) -> tuple:
        """One tick of the send loop at ``now`` (the link's clock): the
        state machine stepped, its actions taken, unanswered commands sent
        again, the heartbeat when due, the set-point (or zero) when
        streaming. Returns (the chosen set-point, why zero: "" for the
        command). Driven by :meth:`_send_loop`, or by a test with its own
        clock."""
        with self._lock:
            old = self._state
            state, actions = link_step(
                old, self._observation(now), self.config,
                takeoff_altitude=self._takeoff_altitude)
            self._state = state
            rpy = None if self._attitude is None else self._attitude[1]
            sp, why = choose_setpoint(
                state.phase, self._command, self._command_time, rpy, now,
                self.config.setpoint_watchdog)
            self._zero_reason = why
        if state.phase != old.phase:
            self._event(f"{LINK_PHASE_NAMES[old.phase]} → "
                        f"{LINK_PHASE_NAMES[state.phase]}: "
                        f"{state.reason}")
        if (state.interval_requests == MAX_INTERVAL_REQUESTS
                and old.interval_requests < MAX_INTERVAL_REQUESTS):
            with self._lock:
                rates = (self._attitude_rate.rate(now),
                         self._position_rate.rate(now))
            self._event(
                f"ATTITUDE at {rates[0]:.0f} Hz and "
                f"LOCAL_POSITION_NED at "
                f"{rates[1]:.0f} Hz after "
                f"{MAX_INTERVAL_REQUESTS} requests (asked: "
                f"{self.config.attitude_rate:g}, "
                f"{self.config.position_rate:g} Hz)")
        for action in actions:
            self._act(action)
        for entry in self._service(now):
            self._transmit(entry.command, entry.params,
                           entry.confirmation)
        if self._next_heartbeat is None or now >= self._next_heartbeat:
            self._send_heartbeat()
            self._next_heartbeat = (
                now if self._next_heartbeat is None else self._next_heartbeat)
            self._next_heartbeat = max(self._next_heartbeat
                                       + HEARTBEAT_PERIOD,
                                       now + 0.5 * HEARTBEAT_PERIOD)
        if state.streaming and self._transport.peer is not None:
            self._send_setpoint(sp)
        return sp, why

    def _next_tick(self, now: float, next_tick: float, commanded: bool,
                   why: str) -> float:
        """When the tick after the one at ``now`` is due (the link's clock):
        a period after the previous one, or, right after a new command,
        COMMAND_HOLDOFF periods after it; earlier when the command's
        watchdog expires before (zero on time)."""
        period = 1.0 / self.config.setpoint_rate
        if commanded:
            # The command stream paces the set-points; the periodic
            # stream is the fallback (held off past the next command's
            # jitter, so one command goes out once).
            next_tick = now + COMMAND_HOLDOFF * period
        else:
            next_tick += period
        if not why:
            # A tick right when the watchdog expires (zero on time).
            with self._lock:
                expiry = (self._command_time
                          + self.config.setpoint_watchdog + 1e-3)
            if now < expiry < next_tick:
                next_tick = expiry
        return next_tick

    def _send_loop(self):
        period = 1.0 / self.config.setpoint_rate
        next_tick = self._clock()
        self._next_heartbeat = None
        commanded = False
        while not self._stop.is_set():
            now = self._clock()
            _, why = self._tick(now)
            next_tick = self._next_tick(now, next_tick, commanded, why)
            commanded = False
            delay = next_tick - self._clock()
            if delay < -period:
                next_tick = self._clock()   # overrun: no burst
                delay = 0.0
            # Sleep until the next tick or a new command (sent at once).
            if self._wake.wait(max(0.0, delay)):
                self._wake.clear()
                commanded = True
                self._stop.wait(max(0.0, now + MIN_SETPOINT_SPACING * period
                                    - self._clock()))
