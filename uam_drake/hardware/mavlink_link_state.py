"""The link's state machine, pure: :class:`LinkState` (phase and
bookkeeping), :class:`LinkObservation` (what one tick sees),
:func:`link_step` (one tick: new state and the commands to send) and
:class:`LinkSnapshot` (what the link reports). The phases are described in
:mod:`uam_drake.hardware.mavlink_link`."""

import math
from dataclasses import dataclass, field, replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware.config import MavlinkConfig
from uam_drake.hardware.mavlink_commands import result_name
from uam_drake.hardware.mavlink_modes import (
    CONNECTING, DISENGAGED, ENGAGED, ENGAGING, FAILED, LINK_PHASE_NAMES,
    PREFLIGHT, decode_mode, health_reason)

COMMAND_RETRY = 1.0         # [s] between repeats of a mode/arm command
ENGAGE_TIMEOUT = 15.0       # [s] of `engaging` before the link fails
INTERVAL_RETRY = 2.0        # [s] between SET_MESSAGE_INTERVAL requests
MAX_INTERVAL_REQUESTS = 5
ARDUPILOT_TAKEOFF_FRACTION = 0.8
ARDUPILOT_TAKEOFF_TIMEOUT = 20.0  # [s] after the take-off was accepted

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
    # Autopilot reboots seen so far (its time_boot_ms went back) and the
    # newest one in words.
    reboots: int = 0
    reboot: str = ""
    # Fraction of the autopilot's messages lost over the last LOSS_WINDOW
    # (uam_drake.hardware.mavlink_loss): stretches the heartbeat limit.
    message_loss: float = 0.0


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
    # Reboots already acted on (LinkObservation.reboots).
    reboots_seen: int = 0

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
    reason = health_reason(now, obs.heartbeat_time, obs.attitude_time, config,
                           obs.message_loss)
    if s.established and reason:
        return _to(s, FAILED, now, reason), actions
    if obs.reboots > s.reboots_seen:
        s = replace(s, reboots_seen=obs.reboots)
        if s.established and s.phase != DISENGAGED:
            # The autopilot we engaged is gone (disarmed, modes reset,
            # estimator restarted): never re-engage what booted.
            return _to(s, DISENGAGED, now, obs.reboot
                       or "autopilot rebooted"), actions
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
    # The heartbeat age the link fails beyond, at the measured loss [s]
    # (uam_drake.hardware.mavlink_modes.heartbeat_limit).
    heartbeat_limit: float = math.nan
    attitude_age: float = math.inf
    position_age: float = math.inf
    attitude_rate: float = 0.0      # measured [Hz]
    position_rate: float = 0.0
    setpoint_rate: float = 0.0
    # The autopilot's messages lost on the way, from their sequence
    # numbers: the fraction over the last LOSS_WINDOW, and the count and
    # fraction since the start.
    message_loss: float = 0.0
    messages_lost: int = 0
    message_loss_total: float = 0.0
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
    duplicates: int = 0             # duplicate messages dropped
    reboots: int = 0                # autopilot reboots seen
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
