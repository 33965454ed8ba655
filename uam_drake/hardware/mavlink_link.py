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
- a reboot of the autopilot (its ``time_boot_ms`` back by more than
  :data:`REBOOT_BACKSTEP_MS` on :data:`REBOOT_CONFIRM` consecutive
  messages) once the link is up disengages it (``disengaged``, above):
  whatever the autopilot now does, it is not the flight we engaged.
- ``failed``: ``ATTITUDE`` older than ``attitude_timeout`` (the link is
  dead), or the autopilot heartbeat older than its limit (the autopilot
  stopped saying it runs), after the link was up. The limit is
  ``heartbeat_timeout`` on a link that loses nothing and grows with the
  fraction of the autopilot's messages lost, counted from their sequence
  numbers (:class:`~uam_drake.hardware.mavlink_loss.SequenceLoss`), so
  that a lossy radio alone does not trip it
  (:func:`~uam_drake.hardware.mavlink_modes.heartbeat_limit`).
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

Duplicates (a message byte for byte equal to one of the last
:data:`DUPLICATE_WINDOW` received) are dropped first: never used, never in
the telemetry log, counted (:attr:`LinkSnapshot.duplicates`).

Only messages from ``target_system``/``target_component`` are used; UDP
replies go to the address of the last such message
(:mod:`uam_drake.hardware.mavlink_transport`). A datagram is parsed on its
own; whatever the codec raises on garbage is caught and counted. NED/FRD
are converted to the project's frames by :mod:`uam_drake.hardware.frames`
when a snapshot is taken (:meth:`AutopilotLink.latest`).
"""


import collections
import math
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware import frames
from uam_drake.hardware.config import MavlinkConfig
from uam_drake.hardware.mavlink_signing import LoadSigningKey, Signing
from uam_drake.hardware.mavlink_transport import OpenTransport
# The pure parts, re-exported: this module is the link's public face.
from uam_drake.hardware.mavlink_commands import (  # noqa: F401
    ACK_TIMEOUT, COMMAND_RETRANSMISSIONS, COMMAND_WHAT, DENIAL_TEXT_WINDOW,
    DENIAL_TEXTS, IN_PROGRESS_LIMIT, IN_PROGRESS_TIMEOUT,
    STATUSTEXT_CHUNK_TIMEOUT, STATUSTEXT_KEEP, STATUSTEXT_LEN,
    STATUSTEXT_MAX_OPEN, CommandTracker, PendingCommand, StatusText,
    StatusTextAssembler, command_name, denial_reason, display_text,
    explaining_texts, logging_level, result_name, severity_name)
from uam_drake.hardware.mavlink_link_state import (  # noqa: F401
    ACTION_COMMAND, ARDUPILOT_TAKEOFF_FRACTION, ARDUPILOT_TAKEOFF_TIMEOUT, ARM,
    COMMAND_RETRY, ENGAGE_COMMANDS, ENGAGE_TIMEOUT, INTERVAL_RETRY,
    MAX_INTERVAL_REQUESTS, REQUEST_INTERVALS, SET_MODE, TAKEOFF,
    LinkObservation, LinkSnapshot, LinkState, _to, link_step)
from uam_drake.hardware.mavlink_modes import (  # noqa: F401
    ARDUPILOT_MODE_GUIDED, CONNECTING, DISENGAGED, ENGAGED, ENGAGING, FAILED,
    FRAME, LINK_PHASE_NAMES, PREFLIGHT, PX4_MAIN_MODE_OFFBOARD,
    TYPE_MASK_VELOCITY_YAW_RATE, ZERO_SETPOINT, choose_setpoint, decode_mode,
    health_reason, heartbeat_limit, in_control_mode, is_armed,
    set_mode_params, setpoint)
from uam_drake.hardware.mavlink_loss import (  # noqa: F401
    LOSS_WINDOW, SequenceLoss)
from uam_drake.hardware.mavlink_receive import (  # noqa: F401
    DUPLICATE_WINDOW, REBOOT_BACKSTEP_MS, REBOOT_CONFIRM, LinkReceiver, log)
from uam_drake.hardware.mavlink_clock import WallSeconds

HEARTBEAT_PERIOD = 1.0      # [s]
POSITION_TIMEOUT = 0.5      # [s] odometry older than this is "lost" (NaN)
RATE_WINDOW = 1.0           # [s] of the measured message rates
# Commands faster than this fraction of the set-point period are merged.
MIN_SETPOINT_SPACING = 0.25
# After a command's set-point the periodic one waits this many periods.
COMMAND_HOLDOFF = 1.5
# Incoming messages accepted unsigned on a signed link: the ones both
# autopilots accept (RADIO_STATUS, from the telemetry radio; PX4's
# mavlink_sign_control.cpp and ArduPilot's GCS_Signing.cpp).
LINK_UNSIGNED_IDS = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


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


class AutopilotLink(LinkReceiver):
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
        clock: the link's clock (phases, ages, events, every timeout and
            rate); one with a ``speedup`` (:mod:`mavlink_clock`) runs the
            link that many times faster: its threads wait ``delay /
            speedup`` of wall time.
        wall_clock: the epoch clock of the autopilot-clock estimate and
            of the signing timestamps (real time at any speed-up).
        setpoints: False: a listening link (deploy's speed-up probe) that
            never sends a set-point, not even the last zero.
    """

    def __init__(self, config: MavlinkConfig, *, takeoff_altitude: float = 1.0,
                 transport=None, clock=time.monotonic, wall_clock=time.time,
                 setpoints: bool = True):
        self.config = config
        self._setpoints = bool(setpoints)
        self._wall_clock = wall_clock
        self._tlog = None
        self._messages_sent = 0
        self._messages_received = 0
        self._time_boot = None          # (time_boot_ms, arrival epoch)
        self._attitude_boot = math.nan
        self._position_boot = math.nan
        self._boot_unix = math.nan
        # (back?, count) of consecutive time_boot_ms far from the newest.
        self._clock_jumps = (None, 0)
        self._previous_boot_ms = None   # newest time_boot_ms before a reboot
        self._reboots = 0               # autopilot reboots seen
        self._reboot_text = ""
        self._recent_frames = collections.deque(maxlen=DUPLICATE_WINDOW)
        self._duplicates = 0            # duplicate messages dropped
        # The autopilot's messages lost on the way (sequence numbers).
        self._sequence_loss = SequenceLoss()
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
        # PARAM_VALUEs received by name (:meth:`request_parameter`).
        self.parameters = {}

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
            loss = self._sequence_loss.loss(now)
            snap = LinkSnapshot(
                message_loss=loss, messages_lost=self._sequence_loss.lost,
                message_loss_total=self._sequence_loss.total_loss,
                heartbeat_limit=heartbeat_limit(self.config, loss),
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
                duplicates=self._duplicates, reboots=self._reboots,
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
                               attitude[0], self.config, loss)
        snap.healthy = bool(s.established and s.phase != FAILED
                            and not reason)
        snap.engaged = s.phase == ENGAGED
        return snap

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

    def request_parameter(self, name: str) -> bool:
        """PARAM_REQUEST_READ ``name`` (by name) to the autopilot; its
        PARAM_VALUE lands in ``parameters[name]``. False when it could not
        be sent (no peer yet)."""
        return self._send(self._encoder.param_request_read_encode(
            self.config.target_system, self.config.target_component,
            name.encode()[:16], -1))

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
        if not self._setpoints:
            return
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
            refusals=dict(self._refusals), reboots=self._reboots,
            reboot=self._reboot_text,
            message_loss=self._sequence_loss.loss(now))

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
            if self._wake.wait(WallSeconds(self._clock, max(0.0, delay))):
                self._wake.clear()
                commanded = True
                self._stop.wait(WallSeconds(self._clock, max(
                    0.0, now + MIN_SETPOINT_SPACING * period
                    - self._clock())))
