"""A PX4-like commander: flight modes, arming, the offboard rules, and the
velocity laws of the automatic modes, in the autopilot's own frames (local
NED, body FRD). Pure logic with an explicit clock, so it is tested without a
network or a simulator; :mod:`uam_drake.sitl.vehicle` puts it behind
MAVLink and in front of the simulated station.

PX4 behaviour reproduced (PX4 v1.14 user guide, "Flight modes" and
"Offboard mode"):

- Custom mode: ``custom_mode = main << 16 | sub << 24`` with the main modes
  MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7
  and the AUTO sub-modes READY 1, TAKEOFF 2, LOITER 3, MISSION 4, RTL 5,
  LAND 6; HEARTBEAT ``base_mode`` has CUSTOM_MODE_ENABLED, the mode's flags
  (as pymavlink's ``px4_map``) and SAFETY_ARMED when armed.
- Offboard: switching to OFFBOARD is denied unless set-points have been
  streaming for more than ``OFFBOARD_STREAM_MIN`` (1 s, no gap over
  ``COM_OF_LOSS_T``); in OFFBOARD, no set-point for ``COM_OF_LOSS_T`` (1 s)
  is the offboard-loss failsafe: AUTO.LOITER (hold position).
- Take-off (AUTO.TAKEOFF, ``MAV_CMD_NAV_TAKEOFF``) climbs at
  ``MPC_TKO_SPEED`` to the take-off altitude (param 7, else
  ``MIS_TAKEOFF_ALT``) and then holds (AUTO.LOITER); land (AUTO.LAND)
  descends at ``MPC_LAND_SPEED``; RTL flies home at the current altitude,
  then lands. After a landing the vehicle disarms after
  ``COM_DISARM_LAND``; armed on the ground without taking off, after
  ``COM_DISARM_PRFLT``. Disarming in the air is denied unless forced
  (param 2 = 21196).
- The land detector: landed while within ``LAND_DETECT_HEIGHT`` of the
  ground (the local origin's height, where the vehicle started) and slower
  than ``LAND_DETECT_SPEED`` for ``LAND_DETECT_TIME``, or, in AUTO.LAND,
  no longer descending for a second (landed on something higher).

Departures (there is no RC and no attitude interface on the station):
MANUAL, STABILIZED, ACRO and RATTITUDE are denied (they need sticks);
POSCTL and ALTCTL behave as with centred sticks (hold position); AUTO
without a sub-mode, AUTO.MISSION and AUTO.READY are denied (no mission).
The vehicle boots landed, disarmed, in AUTO.LOITER. While disarmed the
rotors idle: the station is commanded a 1 m/s descent, which the velocity
loop meets with its minimum thrust (the vehicle stays pressed on its feet);
armed on the ground, anything but a climb is replaced by a gentle 0.3 m/s
push-down (PX4 keeps idle thrust until a take-off is commanded).
Horizontal velocity and yaw set-points are applied in the air only.

Frames: the station's command is ``base_velocity_command`` = (ν_x, ν_y,
ν_z) in B (FLU) and ω_z; a desired NED velocity and yaw rate are turned
into it through the heading frame with
:func:`uam_drake.hardware.frames.heading_ned_to_body_command`, the one
conversion of the project.
"""

import math
import threading
from dataclasses import dataclass, field

import numpy as np

from uam_drake.hardware.frames import heading_ned_to_body_command

# Custom main modes and AUTO sub-modes (px4_custom_mode.h).
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO = 1, 2, 3, 4
MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED, MAIN_RATTITUDE = 5, 6, 7, 8
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION = 1, 2, 3, 4
SUB_RTL, SUB_LAND = 5, 6

MAIN_NAMES = {MAIN_MANUAL: "MANUAL", MAIN_ALTCTL: "ALTCTL",
              MAIN_POSCTL: "POSCTL", MAIN_AUTO: "AUTO", MAIN_ACRO: "ACRO",
              MAIN_OFFBOARD: "OFFBOARD", MAIN_STABILIZED: "STABILIZED",
              MAIN_RATTITUDE: "RATTITUDE"}
SUB_NAMES = {SUB_READY: "READY", SUB_TAKEOFF: "TAKEOFF",
             SUB_LOITER: "LOITER", SUB_MISSION: "MISSION", SUB_RTL: "RTL",
             SUB_LAND: "LAND"}

# MAVLink constants used here (common.xml), so this module does not need
# pymavlink.
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED = 0, 1
MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 2, 3, 4
MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR = 1, 2
MAV_LANDED_STATE_TAKEOFF, MAV_LANDED_STATE_LANDING = 3, 4
MAV_STATE_STANDBY, MAV_STATE_ACTIVE = 3, 4
MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED = 1, 7
MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED = 8, 9
MAV_SEVERITY_CRITICAL, MAV_SEVERITY_WARNING, MAV_SEVERITY_INFO = 2, 4, 6

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (1: ignore the field).
IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
FORCE_ARM_MAGIC = 21196

# Offboard entry: set-points must have been streaming this long [s].
OFFBOARD_STREAM_MIN = 1.0
# Land detector.
LAND_DETECT_HEIGHT = 0.05   # within this of the ground [m]
LAND_DETECT_SPEED = 0.15    # slower than this [m/s]
LAND_DETECT_TIME = 0.3      # for this long [s]
TAKEOFF_DETECT_HEIGHT = 0.10  # in the air above this [m]
LAND_STALL_TIME = 1.0       # AUTO.LAND not descending this long [s]
# Hold and automatic-mode laws.
HOLD_POSITION_GAIN = 1.0    # [1/s]
HOLD_YAW_GAIN = 1.0         # [1/s]
HOLD_BRAKE_ACCEL = 3.0      # braking of a hold entered moving [m/s²]
MAX_YAW_RATE = 1.0          # [rad/s]
RTL_SPEED = 1.0             # [m/s]
RTL_ARRIVED = 0.3           # [m]
TAKEOFF_ARRIVED = 0.1       # [m]

# The station commands (ν_B, ω_z) of the two ground states (see the module
# docstring).
DISARMED_COMMAND = np.array([0.0, 0.0, -1.0, 0.0])
GROUND_COMMAND = np.array([0.0, 0.0, -0.3, 0.0])

# Parameters, PX4 names and defaults (a PX4 SITL's values; float32).
DEFAULT_PARAMS = {
    "COM_OF_LOSS_T": 1.0,      # offboard-loss timeout [s]
    "COM_DISARM_LAND": 2.0,    # auto-disarm after landing [s]
    "COM_DISARM_PRFLT": 10.0,  # auto-disarm armed on the ground [s]
    "MIS_TAKEOFF_ALT": 2.5,    # default take-off altitude [m]
    "MPC_TKO_SPEED": 1.5,      # take-off climb speed [m/s]
    "MPC_LAND_SPEED": 0.7,     # landing descent speed [m/s]
    "MPC_XY_VEL_MAX": 12.0,    # horizontal speed limit [m/s]
    "MPC_Z_VEL_MAX_UP": 3.0,   # climb speed limit [m/s]
    "MPC_Z_VEL_MAX_DN": 1.5,   # descent speed limit [m/s]
    "MC_YAWRATE_MAX": 200.0,   # yaw-rate limit [deg/s]
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 main mode and sub-mode."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def decode_px4_custom_mode(custom_mode: int) -> tuple:
    """(main, sub) of a PX4 HEARTBEAT.custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def px4_mode_name(main: int, sub: int = 0) -> str:
    """``"OFFBOARD"``, ``"AUTO.LOITER"``, …"""
    name = MAIN_NAMES.get(main, f"MAIN{main}")
    if main == MAIN_AUTO:
        return f"{name}.{SUB_NAMES.get(sub, f'SUB{sub}')}"
    return name


def px4_base_mode(main: int, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 fills it (pymavlink's px4_map)."""
    flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if main in (MAIN_AUTO, MAIN_OFFBOARD):
        flags |= (MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
                  | MAV_MODE_FLAG_STABILIZE_ENABLED)
    elif main in (MAIN_ACRO, MAIN_RATTITUDE):
        flags |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    else:
        flags |= (MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                  | MAV_MODE_FLAG_STABILIZE_ENABLED)
    if armed:
        flags |= MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _rz(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


@dataclass
class VehicleState:
    """The autopilot's estimate: local NED position [m] and velocity
    [m/s], ATTITUDE roll, pitch, yaw [rad] (NED) and body rates [rad/s]
    (FRD), sampled at ``time`` (the commander's clock) [s]."""

    time: float = 0.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    attitude: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rates: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class _Setpoint:
    time: float
    velocity: np.ndarray            # NED [m/s], NaN where ignored
    position: np.ndarray = None     # NED [m] (NaN where ignored) or None
    yaw: float = None               # NED heading [rad] or None
    yaw_rate: float = None          # NED yaw rate [rad/s] or None


class Px4Commander:
    """The flight-mode logic (see the module docstring). Thread-safe: the
    MAVLink thread calls :meth:`handle_command`, :meth:`set_mode` and
    :meth:`handle_setpoint`; the simulation thread :meth:`update`.

    Attributes (read under no lock, for status): ``armed``, ``main``,
    ``sub``, ``landed``, ``failsafe`` (the current hold is the
    offboard-loss failsafe), ``params`` (dict), ``state`` (the last
    VehicleState), ``desired`` (the last desired NED velocity and yaw
    rate, ``(v[3], yaw_rate)``).
    """

    def __init__(self, params: dict = None, now: float = 0.0):
        self.params = dict(DEFAULT_PARAMS)
        if params:
            self.params.update(params)
        self._lock = threading.RLock()
        self.armed = False
        self.main, self.sub = MAIN_AUTO, SUB_LOITER
        self.landed = True
        self.state = VehicleState(time=now)
        self.desired = (np.zeros(3), 0.0)
        self._messages = []
        self._setpoint = None
        self._stream_start = None
        self._hold = None               # (position NED, yaw) of hold
        self._takeoff_target = None     # NED position
        self._armed_time = None
        self._landed_since = None       # in-air → landed time
        self._low_since = None
        self._stall_since = None
        self._took_off = False
        self.failsafe = False

    # -- status ---------------------------------------------------------------
    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(self.main, self.sub)

    @property
    def base_mode(self) -> int:
        return px4_base_mode(self.main, self.armed)

    @property
    def mode_name(self) -> str:
        return px4_mode_name(self.main, self.sub)

    @property
    def system_status(self) -> int:
        return MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY

    @property
    def landed_state(self) -> int:
        if self.landed:
            return MAV_LANDED_STATE_ON_GROUND
        if self.main == MAIN_AUTO and self.sub == SUB_TAKEOFF:
            return MAV_LANDED_STATE_TAKEOFF
        if self.main == MAIN_AUTO and self.sub == SUB_LAND:
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    def pop_messages(self) -> list:
        """(severity, text) STATUSTEXTs queued since the last call."""
        with self._lock:
            messages, self._messages = self._messages, []
        return messages

    def _say(self, severity, text):
        self._messages.append((severity, text))
        del self._messages[:-32]

    def _enter(self, main, sub=0, reason=""):
        if (main, sub) == (self.main, self.sub):
            return
        self.main, self.sub = main, sub
        self.failsafe = False
        if main in (MAIN_POSCTL, MAIN_ALTCTL) or (
                main == MAIN_AUTO and sub in (SUB_LOITER, SUB_LAND,
                                              SUB_RTL)):
            # Brake, and hold where the braking ends (PX4's hold).
            v = self.state.velocity
            stop = v * (np.linalg.norm(v) / (2.0 * HOLD_BRAKE_ACCEL))
            self._hold = (self.state.position + stop,
                          float(self.state.attitude[2]))
        self._say(MAV_SEVERITY_INFO,
                  f"{px4_mode_name(main, sub)}{reason}")

    # -- set-points -----------------------------------------------------------
    def offboard_signal(self, now: float) -> bool:
        """Whether the set-point stream allows OFFBOARD: streaming without
        a gap over COM_OF_LOSS_T for more than OFFBOARD_STREAM_MIN."""
        sp = self._setpoint
        return (sp is not None and self._stream_start is not None
                and now - sp.time <= self.params["COM_OF_LOSS_T"]
                and sp.time - self._stream_start > OFFBOARD_STREAM_MIN)

    def handle_setpoint(self, now: float, coordinate_frame: int,
                        type_mask: int, position, velocity, yaw: float,
                        yaw_rate: float) -> bool:
        """A SET_POSITION_TARGET_LOCAL_NED addressed to us; returns whether
        it was used (frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED and
        BODY_OFFSET_NED; acceleration and force fields are ignored)."""
        if coordinate_frame not in (MAV_FRAME_LOCAL_NED,
                                    MAV_FRAME_LOCAL_OFFSET_NED,
                                    MAV_FRAME_BODY_NED,
                                    MAV_FRAME_BODY_OFFSET_NED):
            return False
        values = [float(v) for v in (*position, *velocity, yaw, yaw_rate)]
        if not all(math.isfinite(v) for v in values):
            return False
        p = np.array(values[0:3])
        v = np.array(values[3:6])
        with self._lock:
            heading = float(self.state.attitude[2])
            body = coordinate_frame in (MAV_FRAME_BODY_NED,
                                        MAV_FRAME_BODY_OFFSET_NED)
            R = _rz(heading) if body else np.eye(3)
            v_mask = [type_mask & b for b in (IGNORE_VX, IGNORE_VY,
                                              IGNORE_VZ)]
            v = np.where(v_mask, np.nan, R @ np.nan_to_num(v))
            p_mask = [type_mask & b for b in (IGNORE_X, IGNORE_Y, IGNORE_Z)]
            if all(p_mask):
                p_target = None
            else:
                if coordinate_frame != MAV_FRAME_LOCAL_NED:
                    p = self.state.position + R @ p
                p_target = np.where(p_mask, np.nan, p)
            yaw_target = None
            if not type_mask & IGNORE_YAW:
                yaw_target = _wrap(values[6] + (heading if body else 0.0))
            rate = None if type_mask & IGNORE_YAW_RATE else values[7]
            previous = self._setpoint
            if (previous is None or self._stream_start is None
                    or now - previous.time > self.params["COM_OF_LOSS_T"]):
                self._stream_start = now
            self._setpoint = _Setpoint(now, v, p_target, yaw_target, rate)
        return True

    # -- commands -------------------------------------------------------------
    def set_mode(self, now: float, base_mode: int, main: int, sub: int = 0
                 ) -> int:
        """MAV_CMD_DO_SET_MODE / SET_MODE; returns a MAV_RESULT."""
        with self._lock:
            if not int(base_mode) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._say(MAV_SEVERITY_WARNING,
                          "mode change without custom mode denied")
                return MAV_RESULT_DENIED
            main, sub = int(main), int(sub)
            if main == MAIN_OFFBOARD:
                if not self.offboard_signal(now):
                    self._say(MAV_SEVERITY_CRITICAL,
                              "Switching to Offboard is currently not "
                              "possible: no offboard signal")
                    return MAV_RESULT_DENIED
                self._enter(MAIN_OFFBOARD)
                return MAV_RESULT_ACCEPTED
            if main in (MAIN_POSCTL, MAIN_ALTCTL):
                self._enter(main)
                return MAV_RESULT_ACCEPTED
            if main == MAIN_AUTO:
                if sub == SUB_LOITER:
                    self._enter(MAIN_AUTO, SUB_LOITER)
                    return MAV_RESULT_ACCEPTED
                if sub == SUB_LAND:
                    self._enter(MAIN_AUTO, SUB_LAND)
                    return MAV_RESULT_ACCEPTED
                if sub == SUB_RTL:
                    self._enter(MAIN_AUTO, SUB_RTL)
                    return MAV_RESULT_ACCEPTED
                if sub == SUB_TAKEOFF:
                    return self._takeoff(now, float("nan"))
            self._say(MAV_SEVERITY_CRITICAL,
                      f"Switching to {px4_mode_name(main, sub)} is not "
                      "possible (no RC, no mission)")
            return MAV_RESULT_DENIED

    def _takeoff(self, now, altitude) -> int:
        if not self.armed:
            self._say(MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return MAV_RESULT_DENIED
        if not math.isfinite(altitude) or altitude <= 0.0:
            altitude = self.params["MIS_TAKEOFF_ALT"]
        p = self.state.position
        self._takeoff_target = np.array([p[0], p[1], -altitude])
        self._enter(MAIN_AUTO, SUB_TAKEOFF)
        return MAV_RESULT_ACCEPTED

    def arm(self, now: float, arm: bool, force: bool = False) -> int:
        with self._lock:
            if arm:
                if self.armed:
                    return MAV_RESULT_ACCEPTED
                if self.main == MAIN_AUTO and self.sub in (SUB_LAND,
                                                            SUB_RTL):
                    self._say(MAV_SEVERITY_CRITICAL,
                              "Arming denied: not in an armable mode")
                    return MAV_RESULT_DENIED
                self.armed = True
                self._armed_time = now
                self._took_off = not self.landed
                self._say(MAV_SEVERITY_INFO, "Armed by external command")
                return MAV_RESULT_ACCEPTED
            if not self.armed:
                return MAV_RESULT_ACCEPTED
            if not self.landed and not force:
                self._say(MAV_SEVERITY_CRITICAL,
                          "Disarming denied: not landed")
                return MAV_RESULT_DENIED
            self._disarm("Disarmed by external command")
            return MAV_RESULT_ACCEPTED

    def _disarm(self, text):
        self.armed = False
        self._armed_time = None
        self._landed_since = None
        self._say(MAV_SEVERITY_INFO, text)

    def handle_command(self, now: float, command: int, params) -> int:
        """The flight COMMAND_LONGs (arm/disarm 400, set mode 176, take-off
        22, land 21, RTL 20, loiter 17); returns a MAV_RESULT, or None for
        a command this class does not handle."""
        p = [float(v) for v in params]
        if command == 400:  # MAV_CMD_COMPONENT_ARM_DISARM
            if p[0] not in (0.0, 1.0):
                return MAV_RESULT_DENIED
            return self.arm(now, p[0] == 1.0,
                            force=int(p[1]) == FORCE_ARM_MAGIC
                            if math.isfinite(p[1]) else False)
        if command == 176:  # MAV_CMD_DO_SET_MODE
            if not all(math.isfinite(v) for v in p[:3]):
                return MAV_RESULT_DENIED
            return self.set_mode(now, int(p[0]), int(p[1]), int(p[2]))
        with self._lock:
            if command == 22:  # MAV_CMD_NAV_TAKEOFF
                return self._takeoff(now, p[6])
            if command == 21:  # MAV_CMD_NAV_LAND
                self._enter(MAIN_AUTO, SUB_LAND)
                return MAV_RESULT_ACCEPTED
            if command == 20:  # MAV_CMD_NAV_RETURN_TO_LAUNCH
                self._enter(MAIN_AUTO, SUB_RTL)
                return MAV_RESULT_ACCEPTED
            if command == 17:  # MAV_CMD_NAV_LOITER_UNLIM
                self._enter(MAIN_AUTO, SUB_LOITER)
                return MAV_RESULT_ACCEPTED
        return None

    # -- the control step -----------------------------------------------------
    def update(self, state: VehicleState, now: float) -> np.ndarray:
        """Advances the logic to ``now`` with the newest estimate and
        returns the station's ``base_velocity_command`` (ν_B FLU, ω_z)."""
        with self._lock:
            self.state = state
            self._detect_landing(state, now)
            self._automatic_transitions(state, now)
            if not self.armed:
                self.desired = (np.zeros(3), 0.0)
                return DISARMED_COMMAND.copy()
            v, yaw_rate = self._law(state, now)
            v[:2] = _clip_norm(v[:2], self.params["MPC_XY_VEL_MAX"])
            v[2] = min(max(v[2], -self.params["MPC_Z_VEL_MAX_UP"]),
                       self.params["MPC_Z_VEL_MAX_DN"])
            limit = math.radians(self.params["MC_YAWRATE_MAX"])
            yaw_rate = min(max(yaw_rate, -limit), limit)
            self.desired = (v, yaw_rate)
            if self.landed and v[2] > -0.1:
                return GROUND_COMMAND.copy()
            heading = float(state.attitude[2])
            v_H = _rz(heading).T @ v
            return heading_ned_to_body_command(v_H, yaw_rate, state.attitude)

    def _detect_landing(self, s: VehicleState, now: float):
        height = -float(s.position[2])
        speed = float(np.linalg.norm(s.velocity))
        if self.landed:
            if height > TAKEOFF_DETECT_HEIGHT:
                self.landed = False
                self._took_off = True
                self._low_since = self._stall_since = None
            return
        low = height < LAND_DETECT_HEIGHT and speed < LAND_DETECT_SPEED
        self._low_since = (self._low_since or now) if low else None
        stalled = (self.main == MAIN_AUTO and self.sub == SUB_LAND
                   and abs(float(s.velocity[2])) < 0.05)
        self._stall_since = (self._stall_since or now) if stalled else None
        if ((self._low_since is not None
             and now - self._low_since >= LAND_DETECT_TIME)
                or (self._stall_since is not None
                    and now - self._stall_since >= LAND_STALL_TIME)):
            self.landed = True
            self._landed_since = now
            self._say(MAV_SEVERITY_INFO, "Landing detected")

    def _automatic_transitions(self, s: VehicleState, now: float):
        if self.armed and self.landed:
            if (self._landed_since is not None and now - self._landed_since
                    >= self.params["COM_DISARM_LAND"]):
                self._disarm("Disarmed by landing")
            elif (not self._took_off and self._armed_time is not None
                  and now - self._armed_time
                  >= self.params["COM_DISARM_PRFLT"]):
                self._disarm("Disarmed by auto preflight disarming")
        if self.main == MAIN_OFFBOARD:
            sp = self._setpoint
            if sp is None or now - sp.time > self.params["COM_OF_LOSS_T"]:
                self._enter(MAIN_AUTO, SUB_LOITER,
                            " (failsafe: offboard signal lost)")
                self.failsafe = True
                self._say(MAV_SEVERITY_CRITICAL,
                          "Failsafe activated: no offboard, holding")
        if (self.main == MAIN_AUTO and self.sub == SUB_TAKEOFF
                and self._takeoff_target is not None
                and abs(self._takeoff_target[2] - s.position[2])
                < TAKEOFF_ARRIVED):
            self._enter(MAIN_AUTO, SUB_LOITER, " (takeoff complete)")
            self._hold = (self._takeoff_target.copy(),
                          float(s.attitude[2]))
        if self.main == MAIN_AUTO and self.sub == SUB_RTL and (
                np.linalg.norm(s.position[:2]) < RTL_ARRIVED):
            self._enter(MAIN_AUTO, SUB_LAND, " (home reached)")

    def _hold_law(self, s: VehicleState, target, yaw) -> tuple:
        v = HOLD_POSITION_GAIN * (np.asarray(target, float) - s.position)
        v = np.where(np.isfinite(v), v, 0.0)
        yaw_rate = 0.0 if yaw is None else min(max(
            HOLD_YAW_GAIN * _wrap(yaw - float(s.attitude[2])),
            -MAX_YAW_RATE), MAX_YAW_RATE)
        return v, yaw_rate

    def _law(self, s: VehicleState, now: float) -> tuple:
        if self._hold is None:
            self._hold = (s.position.copy(), float(s.attitude[2]))
        hold_p, hold_yaw = self._hold
        if self.main == MAIN_OFFBOARD and self._setpoint is not None:
            sp = self._setpoint
            v = np.nan_to_num(sp.velocity, nan=0.0)
            if sp.position is not None:
                correction, _ = self._hold_law(s, sp.position, None)
                v = v + correction
            yaw_rate = sp.yaw_rate or 0.0
            if sp.yaw is not None:
                yaw_rate += self._hold_law(s, s.position, sp.yaw)[1]
            return v.astype(float), float(yaw_rate)
        if self.main == MAIN_AUTO and self.sub == SUB_TAKEOFF:
            target = self._takeoff_target
            v, yaw_rate = self._hold_law(s, target, hold_yaw)
            speed = self.params["MPC_TKO_SPEED"]
            v[2] = min(max(v[2], -speed), speed)
            return v, yaw_rate
        if self.main == MAIN_AUTO and self.sub == SUB_LAND:
            v, yaw_rate = self._hold_law(s, hold_p, hold_yaw)
            v[2] = self.params["MPC_LAND_SPEED"]
            return v, yaw_rate
        if self.main == MAIN_AUTO and self.sub == SUB_RTL:
            v, yaw_rate = self._hold_law(
                s, [0.0, 0.0, min(float(s.position[2]), hold_p[2])],
                hold_yaw)
            v[:2] = _clip_norm(v[:2], RTL_SPEED)
            return v, yaw_rate
        return self._hold_law(s, hold_p, hold_yaw)
