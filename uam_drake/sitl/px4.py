"""The PX4 personality: a commander with PX4's rules, rule by rule from PX4's
source (``src/modules/commander``, ``src/modules/land_detector``,
``src/modules/mavlink``; the table with file, function and test of each
rule is docs/sitl_px4.md), and the velocity laws of the automatic modes in
the autopilot's own frames (local NED, body FRD). Pure logic with an
explicit clock, so it is tested without a network or a simulator;
:mod:`uam_drake.sitl.vehicle` puts it behind MAVLink and in front of the
simulated station (its commander interface is documented there).

Structure as PX4's commander: a *user intention* (the mode asked for:
``UserModeIntention``) and the *nav state* flown, which differs from it
only while a failsafe action is selected (``Failsafe::checkModeFallback``:
offboard loss → ``COM_OBL_RC_ACT``, whose manual-mode actions become
``NAV_RCL_ACT``'s since there is no RC). Health and arming checks per mode:
:meth:`Px4Commander.can_run` and :meth:`Px4Commander.can_arm` from the
mode requirements (``mode_requirements.cpp``), the estimate validity in
:class:`VehicleState`, the offboard signal (``offboardCheck.cpp``: the
last set-point younger than ``COM_OF_LOSS_T``; no minimum streaming
time), the missing RC (manual modes cannot arm) and the GCS link
(``NAV_DLL_ACT`` > 0 without a GCS heartbeat).

Departures (the station is a velocity-controlled vehicle; there is no RC,
no mission, no attitude interface): ALTCTL, STABILIZED, MANUAL and ACRO
fly as with centred sticks (altitude hold, no horizontal velocity);
POSCTL and Hold hold position; FOLLOW_TARGET, PRECLAND and ORBIT never
run; acceleration set-points count as offboard signal but are not flown;
the land detector's "low thrust" is "resting on the ground" (see
:meth:`Px4Commander._land_detector`). While disarmed the rotors idle: the
station is commanded a 1 m/s descent, which the velocity loop meets with
its minimum thrust; armed on the ground, anything but a climb is replaced
by a gentle 0.3 m/s push-down.

Frames: the station's command is ``base_velocity_command`` = (ν_x, ν_y,
ν_z) in B (FLU) and ω_z; a desired NED velocity and yaw rate are turned
into it through the heading frame with
:func:`uam_drake.hardware.frames.heading_ned_to_body_command`, the one
conversion of the project.
"""

import math
import struct
import threading
import zlib
from dataclasses import dataclass, field

import numpy as np

from uam_drake.hardware.frames import heading_ned_to_body_command

# Custom main modes and sub-modes (px4_custom_mode.h).
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO = 1, 2, 3, 4
MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED, MAIN_RATTITUDE = 5, 6, 7, 8
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION = 1, 2, 3, 4
SUB_RTL, SUB_LAND = 5, 6
SUB_FOLLOW_TARGET, SUB_PRECLAND, SUB_VTOL_TAKEOFF = 8, 9, 10
SUB_EXTERNAL1, SUB_EXTERNAL8 = 11, 18
SUB_POSCTL_ORBIT, SUB_POSCTL_SLOW = 1, 2

# vehicle_status nav_state (msg/versioned/VehicleStatus.msg).
NAV_MANUAL, NAV_ALTCTL, NAV_POSCTL, NAV_AUTO_MISSION = 0, 1, 2, 3
NAV_AUTO_LOITER, NAV_AUTO_RTL, NAV_POSITION_SLOW = 4, 5, 6
NAV_ACRO, NAV_DESCEND, NAV_TERMINATION, NAV_OFFBOARD = 10, 12, 13, 14
NAV_STAB, NAV_AUTO_TAKEOFF, NAV_AUTO_LAND = 15, 17, 18
NAV_AUTO_FOLLOW_TARGET, NAV_AUTO_PRECLAND, NAV_ORBIT = 19, 20, 21
NAV_AUTO_VTOL_TAKEOFF, NAV_EXTERNAL1 = 22, 23

# mode_util::nav_state_names (the names in "Switching to %s …").
NAV_STATE_NAMES = {
    0: "Manual", 1: "Altitude", 2: "Position", 3: "Mission", 4: "Hold",
    5: "Return", 6: "Position Slow", 10: "Acro", 12: "Descend",
    13: "Termination", 14: "Offboard", 15: "Stabilized", 17: "Takeoff",
    18: "Land", 19: "Follow Target", 20: "Precision Landing", 21: "Orbit",
    22: "VTOL Takeoff",
    **{23 + k: f"External {k + 1}" for k in range(8)}}

# get_px4_custom_mode(nav_state): (main, sub).
NAV_TO_CUSTOM = {
    NAV_MANUAL: (MAIN_MANUAL, 0), NAV_ALTCTL: (MAIN_ALTCTL, 0),
    NAV_POSCTL: (MAIN_POSCTL, 0),
    NAV_POSITION_SLOW: (MAIN_POSCTL, SUB_POSCTL_SLOW),
    NAV_AUTO_MISSION: (MAIN_AUTO, SUB_MISSION),
    NAV_AUTO_LOITER: (MAIN_AUTO, SUB_LOITER),
    NAV_AUTO_RTL: (MAIN_AUTO, SUB_RTL), NAV_ACRO: (MAIN_ACRO, 0),
    NAV_DESCEND: (MAIN_AUTO, SUB_LAND), NAV_TERMINATION: (MAIN_MANUAL, 0),
    NAV_OFFBOARD: (MAIN_OFFBOARD, 0), NAV_STAB: (MAIN_STABILIZED, 0),
    NAV_AUTO_TAKEOFF: (MAIN_AUTO, SUB_TAKEOFF),
    NAV_AUTO_LAND: (MAIN_AUTO, SUB_LAND),
    NAV_AUTO_FOLLOW_TARGET: (MAIN_AUTO, SUB_FOLLOW_TARGET),
    NAV_AUTO_PRECLAND: (MAIN_AUTO, SUB_PRECLAND),
    NAV_ORBIT: (MAIN_POSCTL, SUB_POSCTL_ORBIT),
    NAV_AUTO_VTOL_TAKEOFF: (MAIN_AUTO, SUB_VTOL_TAKEOFF),
    **{NAV_EXTERNAL1 + k: (MAIN_AUTO, SUB_EXTERNAL1 + k) for k in range(8)}}

MAIN_NAMES = {MAIN_MANUAL: "MANUAL", MAIN_ALTCTL: "ALTCTL",
              MAIN_POSCTL: "POSCTL", MAIN_AUTO: "AUTO", MAIN_ACRO: "ACRO",
              MAIN_OFFBOARD: "OFFBOARD", MAIN_STABILIZED: "STABILIZED",
              MAIN_RATTITUDE: "RATTITUDE"}
SUB_NAMES = {SUB_READY: "READY", SUB_TAKEOFF: "TAKEOFF",
             SUB_LOITER: "LOITER", SUB_MISSION: "MISSION", SUB_RTL: "RTL",
             SUB_LAND: "LAND", SUB_FOLLOW_TARGET: "FOLLOW_TARGET",
             SUB_PRECLAND: "PRECLAND", SUB_VTOL_TAKEOFF: "VTOL_TAKEOFF"}

# MAVLink constants used here (common.xml), so this module does not need
# pymavlink.
MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4 = 2, 12
MAV_TYPE_GCS = 6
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
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
MAV_STATE_FLIGHT_TERMINATION = 8
MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED = 1, 7
MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED = 8, 9
MAV_SEVERITY_CRITICAL, MAV_SEVERITY_WARNING, MAV_SEVERITY_INFO = 2, 4, 6
MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32 = 6, 9
MAV_COMP_ID_MISSIONPLANNER = 190
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
MAV_CMD_REQUEST_PROTOCOL_VERSION = 519

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (1: ignore the field).
IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET, IGNORE_YAW, IGNORE_YAW_RATE = 512, 1024, 2048
FORCE_ARM_MAGIC = 21196

# MAV_SYS_STATUS_SENSOR bits (SYS_STATUS.hpp reports these components).
SENSOR_GYRO, SENSOR_ACCEL, SENSOR_MAG, SENSOR_BARO = 0x1, 0x2, 0x4, 0x8
SENSOR_GPS, SENSOR_ATTITUDE, SENSOR_XY_POSITION = 0x20, 0x800, 0x4000
SENSOR_MOTORS, SENSOR_AHRS, SENSOR_BATTERY = 0x8000, 0x200000, 0x2000000
SYS_STATUS_PREARM_CHECK = 0x10000000
# MAV_PROTOCOL_CAPABILITY of PX4: MISSION_FLOAT, PARAM_FLOAT, MISSION_INT,
# COMMAND_INT, FTP, SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED,
# SET_ACTUATOR_TARGET, MAVLINK2, MISSION_FENCE, MISSION_RALLY ...
MAV_PROTOCOL_CAPABILITY_FTP = 0x20
PX4_FIRMWARE_CAPABILITIES = (0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x40 | 0x80
                             | 0x400 | 0x2000 | 0x4000 | 0x8000)
# ... less FTP: this vehicle has no MAVLink FTP server, and a client that
# sees the bit (MAVProxy, QGroundControl) asks for the parameters over FTP
# first and waits for its time-out before PARAM_REQUEST_LIST.
PX4_CAPABILITIES = PX4_FIRMWARE_CAPABILITIES & ~MAV_PROTOCOL_CAPABILITY_FTP

# A result meaning "send no COMMAND_ACK" (vehicle.py's interface).
NO_ACK = object()

# PX4 SITL's default home (Zurich): the local origin's AMSL altitude is
# what NAV_TAKEOFF's param 7 is compared with.
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
# The version reported in AUTOPILOT_VERSION: v1.16.0 release (0xMMmmppTT,
# type 255 = FIRMWARE_VERSION_TYPE_OFFICIAL; src/lib/version/version.c).
FIRMWARE_VERSION = (1, 16, 0, 255)

# Land detector proxies and automatic-mode laws (simplifications).
LAND_DETECT_HEIGHT = 0.05   # "low thrust": within this of the ground [m]
HOLD_POSITION_GAIN = 1.0    # [1/s]
HOLD_YAW_GAIN = 1.0         # [1/s]
HOLD_BRAKE_ACCEL = 3.0      # braking of a hold entered moving [m/s²]
MAX_YAW_RATE = 1.0          # [rad/s]
RTL_SPEED = 1.0             # [m/s]
RTL_ARRIVED = 0.3           # [m]
TAKEOFF_ARRIVED = 0.1       # [m]
HEARTBEAT_TIMEOUT = 2.5     # TelemetryStatus HEARTBEAT_TIMEOUT_US [s]
LAND_PHASE_TIME = 2.0       # LAND_DETECTOR_LAND_PHASE_TIME_US [s]

# The station commands (ν_B, ω_z) of the two ground states (see the module
# docstring).
DISARMED_COMMAND = np.array([0.0, 0.0, -1.0, 0.0])
GROUND_COMMAND = np.array([0.0, 0.0, -0.3, 0.0])

INT, FLOAT = MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32
# Every parameter a rule here reads: name → (type, PX4 default). Sources:
# commander_params.yaml, navigator/mission_params.yaml,
# land_detector_params_mc.*, mc_pos_control / mc_att_control params,
# mavlink_params.yaml (see docs/sitl_px4.md).
PARAM_DEFINITIONS = {
    "COM_OF_LOSS_T": (FLOAT, 1.0),      # offboard-loss timeout [s]
    "COM_OBL_RC_ACT": (INT, 0),         # offboard-loss action (0 Position)
    "NAV_RCL_ACT": (INT, 2),            # manual-control-loss action (2 Return)
    "COM_DISARM_LAND": (FLOAT, 2.0),    # auto-disarm after landing [s]
    "COM_DISARM_PRFLT": (FLOAT, 10.0),  # auto-disarm without take-off [s]
    "COM_TAKEOFF_ACT": (INT, 0),        # after take-off: 0 Hold
    "NAV_DLL_ACT": (INT, 0),            # GCS-loss action (0: disabled)
    "MIS_TAKEOFF_ALT": (FLOAT, 2.5),    # default take-off altitude [m]
    "MPC_TKO_SPEED": (FLOAT, 1.5),      # take-off climb speed [m/s]
    "MPC_LAND_SPEED": (FLOAT, 0.7),     # landing descent speed [m/s]
    "MPC_XY_VEL_MAX": (FLOAT, 12.0),    # horizontal speed limit [m/s]
    "MPC_Z_VEL_MAX_UP": (FLOAT, 3.0),   # climb speed limit [m/s]
    "MPC_Z_VEL_MAX_DN": (FLOAT, 1.5),   # descent speed limit [m/s]
    "MC_YAWRATE_MAX": (FLOAT, 200.0),   # yaw-rate limit [deg/s]
    "LNDMC_TRIG_TIME": (FLOAT, 1.0),    # land detector trigger time [s]
    "LNDMC_Z_VEL_MAX": (FLOAT, 0.25),   # land detector vertical speed [m/s]
    "LNDMC_XY_VEL_MAX": (FLOAT, 1.5),   # land detector horizontal [m/s]
    "MAV_TYPE": (INT, MAV_TYPE_QUADROTOR),  # HEARTBEAT.type
    "MAV_FWDEXTSP": (INT, 1),           # accept external set-points
}
# Back-compatible name: the defaults as numbers.
DEFAULT_PARAMS = {name: value for name, (_, value) in
                  PARAM_DEFINITIONS.items()}

# The failsafe actions of COM_OBL_RC_ACT (failsafe.cpp ::
# fromOffboardLossActParam).
OBL_POSCTL, OBL_ALTCTL, OBL_STAB, OBL_RTL, OBL_LAND, OBL_HOLD = 0, 1, 2, 3, 4, 5
OBL_TERMINATE, OBL_DISARM = 6, 7
OBL_NAV = {OBL_POSCTL: NAV_POSCTL, OBL_ALTCTL: NAV_ALTCTL,
           OBL_STAB: NAV_STAB, OBL_RTL: NAV_AUTO_RTL,
           OBL_LAND: NAV_AUTO_LAND, OBL_HOLD: NAV_AUTO_LOITER,
           OBL_TERMINATE: NAV_TERMINATION}
# The offboard-loss actions that are manual-mode fallbacks
# (failsafe.cpp :: manualControlFallbackAction).
OBL_MANUAL_FALLBACKS = (OBL_POSCTL, OBL_ALTCTL, OBL_STAB)
# NAV_RCL_ACT's actions (failsafe.cpp :: fromNavDllOrRclActParam): 1 Hold,
# 2 Return, 3 Land, 5 Terminate, 6 Disarm; 0, 7 (Hold as a plain mode
# change, which Commander makes only on an RC loss in a manual mode) and
# anything else: no failsafe action.
RCL_NAV = {1: NAV_AUTO_LOITER, 2: NAV_AUTO_RTL, 3: NAV_AUTO_LAND,
           5: NAV_TERMINATION}
RCL_DISARM = 6

# Mode requirements (ModeUtil/mode_requirements.cpp, multicopter). Every
# mode also needs angular velocity and attitude (always valid here).
REQ_MANUAL, REQ_LPOS, REQ_LPOS_RELAXED = "manual", "lpos", "lpos_relaxed"
REQ_GPOS, REQ_ALT, REQ_OFFBOARD = "gpos", "alt", "offboard"
REQ_MISSION, REQ_HOME, REQ_PREVENT_ARMING = "mission", "home", "prevent"
REQ_OTHER = "other"
MODE_REQUIREMENTS = {
    NAV_MANUAL: {REQ_MANUAL},
    NAV_STAB: {REQ_MANUAL},
    NAV_ACRO: {REQ_MANUAL},
    NAV_ALTCTL: {REQ_MANUAL, REQ_ALT},
    NAV_POSCTL: {REQ_MANUAL, REQ_ALT, REQ_LPOS_RELAXED},
    NAV_POSITION_SLOW: {REQ_MANUAL, REQ_ALT, REQ_LPOS_RELAXED},
    NAV_AUTO_MISSION: {REQ_LPOS, REQ_GPOS, REQ_ALT, REQ_MISSION},
    NAV_AUTO_LOITER: {REQ_LPOS, REQ_GPOS, REQ_ALT},
    NAV_AUTO_RTL: {REQ_LPOS, REQ_GPOS, REQ_ALT, REQ_HOME,
                   REQ_PREVENT_ARMING},
    NAV_AUTO_TAKEOFF: {REQ_LPOS, REQ_ALT},
    NAV_AUTO_LAND: {REQ_LPOS_RELAXED, REQ_ALT, REQ_PREVENT_ARMING},
    NAV_DESCEND: {REQ_ALT, REQ_PREVENT_ARMING},
    NAV_TERMINATION: {REQ_PREVENT_ARMING},
    NAV_OFFBOARD: {REQ_OFFBOARD},
    # Not emulated: never run, never arm (see the module docstring).
    NAV_AUTO_FOLLOW_TARGET: {REQ_OTHER, REQ_PREVENT_ARMING},
    NAV_AUTO_PRECLAND: {REQ_OTHER, REQ_PREVENT_ARMING},
    NAV_ORBIT: {REQ_OTHER, REQ_PREVENT_ARMING},
    NAV_AUTO_VTOL_TAKEOFF: {REQ_OTHER},
    **{NAV_EXTERNAL1 + k: {REQ_OTHER} for k in range(8)},
}
TAKEOFF_MODES = (NAV_AUTO_TAKEOFF, NAV_AUTO_VTOL_TAKEOFF)
HOLD_MODES = (NAV_POSCTL, NAV_POSITION_SLOW, NAV_AUTO_LOITER,
              NAV_AUTO_MISSION)
ALTITUDE_HOLD_MODES = (NAV_ALTCTL, NAV_STAB, NAV_MANUAL, NAV_ACRO)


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


def nav_state_base_mode(nav_state: int, armed: bool) -> int:
    """HEARTBEAT.base_mode as HEARTBEAT.hpp fills it from the control-mode
    flags of the nav state (ModeUtil/control_mode.cpp): manual input for
    the manual modes, stabilize with attitude control, auto|guided|
    stabilize in the auto modes, SAFETY_ARMED when armed."""
    flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if nav_state in (NAV_MANUAL, NAV_ALTCTL, NAV_POSCTL, NAV_POSITION_SLOW,
                     NAV_STAB, NAV_ACRO, NAV_ORBIT):
        flags |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if nav_state in (NAV_ALTCTL, NAV_POSCTL, NAV_POSITION_SLOW, NAV_STAB,
                     NAV_OFFBOARD, NAV_ORBIT, NAV_DESCEND):
        flags |= MAV_MODE_FLAG_STABILIZE_ENABLED
    if NAV_TO_CUSTOM.get(nav_state, (0, 0))[0] == MAIN_AUTO and \
            nav_state != NAV_DESCEND:
        flags |= (MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
                  | MAV_MODE_FLAG_STABILIZE_ENABLED)
    if armed:
        flags |= MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def px4_base_mode(main: int, armed: bool) -> int:
    """HEARTBEAT.base_mode of a main mode (its first nav state)."""
    nav = {MAIN_MANUAL: NAV_MANUAL, MAIN_ALTCTL: NAV_ALTCTL,
           MAIN_POSCTL: NAV_POSCTL, MAIN_AUTO: NAV_AUTO_LOITER,
           MAIN_ACRO: NAV_ACRO, MAIN_OFFBOARD: NAV_OFFBOARD,
           MAIN_STABILIZED: NAV_STAB}.get(int(main), NAV_MANUAL)
    return nav_state_base_mode(nav, armed)


def int_to_wire(value: int) -> float:
    """The PARAM_VALUE float field of an INT32 (PX4: memcpy)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def wire_to_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", float(value)))[0]


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _rz(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def _finite(values) -> np.ndarray:
    return np.array([float(v) for v in values], dtype=float)


@dataclass
class VehicleState:
    """The autopilot's estimate: local NED position [m] and velocity
    [m/s], ATTITUDE roll, pitch, yaw [rad] (NED) and body rates [rad/s]
    (FRD), sampled at ``time`` (the commander's clock) [s], and the
    validity flags of the estimator (estimatorCheck.cpp's
    local_position/velocity/global_position/local_altitude valid)."""

    time: float = 0.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    attitude: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rates: np.ndarray = field(default_factory=lambda: np.zeros(3))
    local_position_valid: bool = True
    local_velocity_valid: bool = True
    global_position_valid: bool = True
    altitude_valid: bool = True


@dataclass
class _Setpoint:
    """An accepted SET_POSITION_TARGET_LOCAL_NED, as offboard_control_mode
    (which of position, velocity, acceleration) and trajectory_setpoint."""
    time: float
    position: np.ndarray            # NED [m], NaN where not set
    velocity: np.ndarray            # NED [m/s], NaN where not set
    acceleration: np.ndarray        # NED [m/s²], NaN where not set
    yaw: float                      # NED heading [rad] or NaN
    yaw_rate: float                 # [rad/s] or NaN

    @property
    def has_position(self):
        return bool(np.isfinite(self.position).any())

    @property
    def has_velocity(self):
        return bool(np.isfinite(self.velocity).any())

    @property
    def has_acceleration(self):
        return bool(np.isfinite(self.acceleration).any())


class StatusTextQueue:
    """The STATUSTEXTs a commander queues for its MAVLink endpoint (the
    newest 32 are kept); the commander owns ``_lock`` and ``_messages``."""

    def pop_messages(self) -> list:
        """(severity, text) STATUSTEXTs queued since the last call."""
        with self._lock:
            messages, self._messages = self._messages, []
        return messages

    def _say(self, severity, text):
        self._messages.append((severity, text))
        del self._messages[:-32]


class Px4Commander(StatusTextQueue):
    """PX4's commander rules (see the module docstring and
    docs/sitl_px4.md). Thread-safe: the MAVLink thread calls
    :meth:`handle_command`, :meth:`handle_set_mode`, :meth:`handle_setpoint`
    and the parameter methods; the simulation thread :meth:`update`.

    Attributes (read under no lock, for status): ``armed``, ``nav_state``
    (flown), ``user_intention`` (asked for), ``landed``, ``maybe_landed``,
    ``failsafe`` (a failsafe action is selected), ``params`` (name →
    value, read live by the rules), ``state`` (the last VehicleState),
    ``desired`` (the last desired NED velocity and yaw rate,
    ``(v[3], yaw_rate)``), ``system_id``, ``component_id``.
    """

    autopilot = "px4"
    mav_autopilot = MAV_AUTOPILOT_PX4
    udp_peer_policy = "first"
    statustext_needs_heartbeat = True
    heartbeat_timeout = HEARTBEAT_TIMEOUT
    statustext_max_age = 5.0
    acks_on_all_links = True
    param_error_on_unknown = True
    # MAVLink 2 signing (with a key; MavlinkSignControl in PX4's
    # src/modules/mavlink/mavlink_sign_control.cpp): accepted unsigned are
    # RADIO_STATUS, ADSB_VEHICLE and COLLISION (`unsigned_messages`), and
    # nothing else (PROTO_SIGN_ALWAYS: the SITL's links are not USB); the
    # signing streams are shared by every link; each link signs with its
    # instance number as link id (the GCS link is instance 0, the offboard
    # one 1, in px4-rc.mavlink's order).
    signing_unsigned_ids = frozenset({109, 246, 247})
    signing_link_ids = {"gcs": 0, "offboard": 1}
    # Message-interval commands (src/modules/mavlink/mavlink_receiver.cpp):
    # param 1 is rounded (roundf); set_message_interval returns PX4_ERROR,
    # i.e. FAILED, for HEARTBEAT and for an id without a stream;
    # get_message_interval of such an id answers interval 0 and ACCEPTED;
    # handle_request_message_command DENIES it.
    message_id_rounding = "nearest"
    fixed_interval_ids = frozenset({0})         # HEARTBEAT
    unknown_message_results = {"set": MAV_RESULT_FAILED,
                               "get": MAV_RESULT_ACCEPTED,
                               "request": MAV_RESULT_DENIED}

    def __init__(self, params: dict = None, now: float = 0.0):
        self.params = dict(DEFAULT_PARAMS)
        if params:
            for name, value in params.items():
                if name not in PARAM_DEFINITIONS:
                    raise KeyError(f"unknown PX4 parameter {name}")
                self._store(name, value)
        self.system_id, self.component_id = 1, 1
        self._lock = threading.RLock()
        self.armed = False
        self.user_intention = NAV_AUTO_LOITER
        self._after_disarm = NAV_AUTO_LOITER
        self.nav_state = NAV_AUTO_LOITER
        self.failsafe = False
        self._terminated = False
        self.landed = True
        self.maybe_landed = True
        self._ground_contact = True
        self._stage_since = [None, None, None]
        self._last_landed = now
        self.state = VehicleState(time=now)
        self.desired = (np.zeros(3), 0.0)
        self._messages = []
        self._setpoint = None
        self._hold = None               # (position NED, yaw) of a hold
        self._hold_nav = None
        self._takeoff_target = None     # NED position
        self._armed_time = None
        self._landed_time = None
        self._took_off = False
        self._gcs_heartbeat = None
        self._last_reject_print = -math.inf

    # -- parameters -----------------------------------------------------------
    def _store(self, name, value):
        kind = PARAM_DEFINITIONS[name][0]
        if kind == INT:
            self.params[name] = int(value)
        else:
            self.params[name] = float(np.float32(value))

    def param_ids(self) -> list:
        """The parameters, in PX4's order (sorted by name)."""
        return sorted(PARAM_DEFINITIONS)

    def param_get(self, name):
        if name not in PARAM_DEFINITIONS:
            return None
        kind = PARAM_DEFINITIONS[name][0]
        value = self.params[name]
        if kind == INT:
            return int_to_wire(value), MAV_PARAM_TYPE_INT32
        return float(value), MAV_PARAM_TYPE_REAL32

    def param_set(self, name, wire_value: float, param_type: int) -> str:
        """mavlink_parameters.cpp PARAM_SET: unknown → "unknown"; the
        type must match the parameter's (INT32 / REAL32), else "rejected"
        (PX4: PX4_ERR only); INT32 byte-copied from the float field."""
        if name not in PARAM_DEFINITIONS:
            return "unknown"
        kind = PARAM_DEFINITIONS[name][0]
        if int(param_type) != kind:
            return "rejected"
        with self._lock:
            if kind == INT:
                self.params[name] = wire_to_int(wire_value)
            else:
                self.params[name] = float(np.float32(wire_value))
        return "set"

    def param_hash(self) -> int:
        """_HASH_CHECK: a CRC-32 over each parameter's name and value bytes
        (PX4's param_hash_check feeds the same bytes to crc32part)."""
        crc = 0
        for name in self.param_ids():
            wire, _ = self.param_get(name)
            crc = zlib.crc32(name.encode(), crc)
            crc = zlib.crc32(struct.pack("<f", wire), crc)
        return crc & 0xFFFFFFFF

    def param_target_ok(self, target_system, target_component) -> bool:
        """PARAM_* need our system id exactly (0 is not accepted) and our
        component or MAV_COMP_ID_ALL."""
        return (int(target_system) == self.system_id
                and int(target_component) in (0, self.component_id))

    # -- status ---------------------------------------------------------------
    @property
    def mav_type(self) -> int:
        return int(self.params["MAV_TYPE"])

    @property
    def main(self) -> int:
        return NAV_TO_CUSTOM[self.nav_state][0]

    @property
    def sub(self) -> int:
        return NAV_TO_CUSTOM[self.nav_state][1]

    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(*NAV_TO_CUSTOM[self.nav_state])

    @property
    def base_mode(self) -> int:
        return nav_state_base_mode(self.nav_state, self.armed)

    @property
    def mode_name(self) -> str:
        return px4_mode_name(*NAV_TO_CUSTOM[self.nav_state])

    @property
    def system_status(self) -> int:
        if self.nav_state == NAV_TERMINATION:
            return MAV_STATE_FLIGHT_TERMINATION
        if self.armed:
            return MAV_STATE_CRITICAL if self.failsafe else MAV_STATE_ACTIVE
        return MAV_STATE_STANDBY

    @property
    def landed_state(self) -> int:
        if self.landed:
            return MAV_LANDED_STATE_ON_GROUND
        if self.nav_state == NAV_AUTO_TAKEOFF:
            return MAV_LANDED_STATE_TAKEOFF
        if self.nav_state == NAV_AUTO_LAND:
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    def default_streams(self, link: str) -> dict:
        return {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0,
                "EXTENDED_SYS_STATE": 0.5, "ATTITUDE": 1.0 / 50.0,
                "ATTITUDE_QUATERNION": None,
                "LOCAL_POSITION_NED": 1.0 / 30.0,
                "GLOBAL_POSITION_INT": 0.2, "HOME_POSITION": None}

    def sys_status(self) -> dict:
        """SYS_STATUS.hpp: the SITL's sensors present, enabled and healthy
        (the local position estimate as XY position control), with
        MAV_SYS_STATUS_PREARM_CHECK healthy iff the current nav state can
        arm; the SITL battery (16.2 V, 100 %)."""
        sensors = (SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_BARO
                   | SENSOR_GPS | SENSOR_ATTITUDE | SENSOR_XY_POSITION
                   | SENSOR_MOTORS | SENSOR_AHRS | SENSOR_BATTERY
                   | SYS_STATUS_PREARM_CHECK)
        health = sensors
        if not self.can_arm(self.nav_state, self.state.time):
            health &= ~SYS_STATUS_PREARM_CHECK
        if not self.state.local_position_valid:
            health &= ~SENSOR_XY_POSITION
        if not self.state.global_position_valid:
            health &= ~SENSOR_GPS
        return dict(onboard_control_sensors_present=sensors,
                    onboard_control_sensors_enabled=sensors,
                    onboard_control_sensors_health=health,
                    load=100, voltage_battery=16200, current_battery=100,
                    battery_remaining=100, drop_rate_comm=0, errors_comm=0,
                    errors_count1=0, errors_count2=0, errors_count3=0,
                    errors_count4=0)

    def autopilot_version(self) -> dict:
        """Mavlink::send_autopilot_capabilities (POSIX SITL: board version
        1, vendor and product 0, uid + system id - 1)."""
        major, minor, patch, kind = FIRMWARE_VERSION
        version = major << 24 | minor << 16 | patch << 8 | kind
        return dict(capabilities=PX4_CAPABILITIES,
                    flight_sw_version=version,
                    middleware_sw_version=version, os_sw_version=0,
                    board_version=1, flight_custom_version=[0] * 8,
                    middleware_custom_version=[0] * 8,
                    os_custom_version=[0] * 8, vendor_id=0, product_id=0,
                    uid=0x5D11 + self.system_id - 1)

    # -- health and arming checks ---------------------------------------------
    def offboard_available(self, now: float) -> bool:
        """offboardCheck.cpp: the newest offboard_control_mode has one of
        position / velocity / acceleration and is younger than
        COM_OF_LOSS_T; position needs a valid local position, velocity and
        acceleration a valid local velocity. No minimum streaming time."""
        sp = self._setpoint
        if sp is None:
            return False
        available = ((sp.has_position or sp.has_velocity
                      or sp.has_acceleration)
                     and now < sp.time + self.params["COM_OF_LOSS_T"])
        s = self.state
        if sp.has_position and not s.local_position_valid:
            return False
        if sp.has_velocity and not s.local_velocity_valid:
            return False
        if sp.has_acceleration and not s.local_velocity_valid:
            return False
        return available

    def _requirement_met(self, requirement, now) -> bool:
        s = self.state
        return {
            REQ_LPOS: s.local_position_valid,
            REQ_LPOS_RELAXED: s.local_position_valid,
            REQ_GPOS: s.global_position_valid,
            REQ_ALT: s.altitude_valid,
            REQ_OFFBOARD: requirement != REQ_OFFBOARD
            or self.offboard_available(now),
            REQ_MISSION: False,          # no mission can be uploaded
            REQ_HOME: s.global_position_valid,
            REQ_OTHER: False,
        }.get(requirement, True)

    def can_run(self, nav_state: int, now: float) -> bool:
        """HealthAndArmingChecks::canRun: every mode requirement met (the
        manual-control one is handled separately, for arming)."""
        requirements = MODE_REQUIREMENTS.get(nav_state)
        if requirements is None:
            return False
        return all(self._requirement_met(r, now) for r in requirements)

    def can_arm(self, nav_state: int, now: float) -> bool:
        """HealthAndArmingChecks::canArm: can run, the mode does not
        prevent arming, no manual control needed (there is no RC), and a
        GCS connection when NAV_DLL_ACT > 0 (rcAndDataLinkCheck.cpp)."""
        requirements = MODE_REQUIREMENTS.get(nav_state, {REQ_OTHER})
        if REQ_PREVENT_ARMING in requirements or REQ_MANUAL in requirements:
            return False
        if self.params["NAV_DLL_ACT"] > 0 and not self.gcs_connected(now):
            return False
        return self.can_run(nav_state, now)

    def gcs_connected(self, now: float) -> bool:
        t = self._gcs_heartbeat
        return t is not None and now - t <= HEARTBEAT_TIMEOUT

    def note_heartbeat(self, now: float, mav_type: int, source):
        if int(mav_type) == MAV_TYPE_GCS:
            self._gcs_heartbeat = now

    # -- the user intention ---------------------------------------------------
    def _change(self, nav_state: int, now: float,
                takeoff_altitude: float = math.nan) -> bool:
        """UserModeIntention::change: always allowed while disarmed; armed,
        the mode must be able to run; never out of TERMINATION."""
        allow = (not self.armed) or self.can_run(nav_state, now)
        if not allow and nav_state == NAV_POSCTL:
            allow = self.can_run(NAV_ALTCTL, now)
        if self.nav_state == NAV_TERMINATION:
            allow = False
        if allow:
            self.user_intention = nav_state
            requirements = MODE_REQUIREMENTS.get(nav_state, set())
            if ((REQ_PREVENT_ARMING not in requirements
                 and nav_state not in TAKEOFF_MODES)
                    or nav_state == NAV_TERMINATION):
                self._after_disarm = nav_state
            if nav_state == NAV_AUTO_TAKEOFF:
                self._set_takeoff_target(takeoff_altitude)
            self._evaluate(now)
        return allow

    def _print_reject(self, nav_state: int, now: float):
        """Commander::printRejectMode (at most once a second)."""
        if now - self._last_reject_print > 1.0:
            self._last_reject_print = now
            self._say(MAV_SEVERITY_CRITICAL,
                      f"Switching to {NAV_STATE_NAMES.get(nav_state, '')} "
                      "is currently not available\t")

    def set_mode(self, now: float, base_mode: int, main: int, sub: int = 0,
                 source=(255, 0)) -> int:
        """MAV_CMD_DO_SET_MODE (Commander::handle_command); a MAV_RESULT."""
        with self._lock:
            base_mode, main, sub = int(base_mode) & 0xFF, int(main) & 0xFF, \
                int(sub) & 0xFF
            desired = None
            if base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                if main == MAIN_MANUAL:
                    desired = NAV_MANUAL
                elif main == MAIN_ALTCTL:
                    desired = NAV_ALTCTL
                elif main == MAIN_POSCTL:
                    desired = (NAV_POSITION_SLOW if sub == SUB_POSCTL_SLOW
                               else NAV_POSCTL)
                elif main == MAIN_AUTO:
                    if sub == 0:
                        desired = NAV_AUTO_MISSION
                    else:
                        desired = {
                            SUB_LOITER: NAV_AUTO_LOITER,
                            SUB_MISSION: NAV_AUTO_MISSION,
                            SUB_RTL: NAV_AUTO_RTL,
                            SUB_TAKEOFF: NAV_AUTO_TAKEOFF,
                            SUB_LAND: NAV_AUTO_LAND,
                            SUB_FOLLOW_TARGET: NAV_AUTO_FOLLOW_TARGET,
                            SUB_PRECLAND: NAV_AUTO_PRECLAND,
                            **{SUB_EXTERNAL1 + k: NAV_EXTERNAL1 + k
                               for k in range(8)}}.get(sub)
                        if desired is None:
                            self._say(MAV_SEVERITY_CRITICAL,
                                      "Unsupported auto mode\t")
                            return MAV_RESULT_TEMPORARILY_REJECTED
                elif main == MAIN_ACRO:
                    desired = NAV_ACRO
                elif main == MAIN_STABILIZED:
                    desired = NAV_STAB
                elif main == MAIN_OFFBOARD:
                    desired = NAV_OFFBOARD
            elif base_mode & MAV_MODE_FLAG_AUTO_ENABLED:
                desired = NAV_AUTO_MISSION
            elif base_mode & MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
                if base_mode & MAV_MODE_FLAG_GUIDED_ENABLED:
                    desired = NAV_POSCTL
                elif base_mode & MAV_MODE_FLAG_STABILIZE_ENABLED:
                    desired = NAV_STAB
                else:
                    desired = NAV_MANUAL
            if desired is None:
                return MAV_RESULT_ACCEPTED      # nothing to change
            if self._change(desired, now):
                return MAV_RESULT_ACCEPTED
            if int(source[1]) == MAV_COMP_ID_MISSIONPLANNER:
                self._print_reject(desired, now)
            return MAV_RESULT_TEMPORARILY_REJECTED

    def handle_set_mode(self, now, base_mode, custom_mode, source) -> int:
        """The SET_MODE message: mavlink_receiver.cpp turns it into
        DO_SET_MODE(base_mode, main, sub)."""
        main, sub = decode_px4_custom_mode(custom_mode)
        return self.set_mode(now, base_mode, main, sub, source)

    def _set_takeoff_target(self, altitude_amsl: float):
        """navigator: NAV_TAKEOFF's param 7 is AMSL; NaN → current altitude
        + MIS_TAKEOFF_ALT (Takeoff::set_takeoff_position)."""
        p = self.state.position
        current_amsl = HOME_ALT_M - float(p[2])
        if not math.isfinite(altitude_amsl):
            altitude_amsl = current_amsl + self.params["MIS_TAKEOFF_ALT"]
            self._say(MAV_SEVERITY_INFO, "Using default takeoff altitude: "
                      f"{self.params['MIS_TAKEOFF_ALT']:.1f} m\t")
        elif altitude_amsl < current_amsl:
            self._say(MAV_SEVERITY_CRITICAL,
                      "Already higher than takeoff altitude\t")
            altitude_amsl = current_amsl
        self._takeoff_target = np.array([float(p[0]), float(p[1]),
                                         HOME_ALT_M - altitude_amsl])

    # -- arming ---------------------------------------------------------------
    def arm(self, now: float, arm: bool, force: bool = False) -> int:
        """Commander::arm / disarm for a MAVLink command (the preflight
        checks always run for external commands; the magic number forces a
        disarm only)."""
        with self._lock:
            if arm:
                if self.armed:
                    return MAV_RESULT_ACCEPTED
                if not self.can_arm(self.nav_state, now):
                    self._say(MAV_SEVERITY_CRITICAL, "Arming denied: Resolve "
                              "system health failures first\t")
                    return MAV_RESULT_TEMPORARILY_REJECTED
                self.armed = True
                self._armed_time = now
                self._took_off = False
                self._say(MAV_SEVERITY_INFO, "Armed by external command\t")
                self._evaluate(now)
                return MAV_RESULT_ACCEPTED
            if not self.armed:
                return MAV_RESULT_ACCEPTED
            if not force and not (self.landed or self.maybe_landed):
                self._say(MAV_SEVERITY_CRITICAL,
                          "Disarming denied: not landed\t")
                return MAV_RESULT_TEMPORARILY_REJECTED
            self._disarm(now, "external command")
            return MAV_RESULT_ACCEPTED

    def _disarm(self, now, reason):
        self.armed = False
        self._armed_time = None
        self._took_off = False
        self.user_intention = self._after_disarm
        self._say(MAV_SEVERITY_INFO, f"Disarmed by {reason}\t")
        self._evaluate(now)

    # -- commands -------------------------------------------------------------
    def command_target_ok(self, command, target_system, target_component
                          ) -> bool:
        """mavlink_receiver.cpp evaluate_target_ok: our system id exactly
        (0 only for REQUEST_AUTOPILOT_CAPABILITIES / PROTOCOL_VERSION,
        which take any component), our component or 0."""
        if int(command) in (MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                            MAV_CMD_REQUEST_PROTOCOL_VERSION):
            return int(target_system) in (0, self.system_id)
        return (int(target_system) == self.system_id
                and int(target_component) in (0, self.component_id))

    def handle_command(self, now: float, command: int, params,
                       source=(255, 0)):
        """Commander::handle_command for arm/disarm 400, set mode 176,
        take-off 22, land 21, RTL 20, flight termination 185; a MAV_RESULT,
        :data:`NO_ACK`, or None for a command not handled here."""
        p = [float(v) for v in params]
        if command == 400:  # MAV_CMD_COMPONENT_ARM_DISARM
            action = round(p[0]) if math.isfinite(p[0]) else None
            if action not in (0, 1):
                with self._lock:
                    self._say(MAV_SEVERITY_CRITICAL,
                              f"Unsupported ARM_DISARM param: {p[0]:.3f}\t")
                return NO_ACK
            forced = math.isfinite(p[1]) and round(p[1]) == FORCE_ARM_MAGIC
            return self.arm(now, action == 1, force=forced)
        if command == 176:  # MAV_CMD_DO_SET_MODE
            if not all(math.isfinite(v) for v in p[:3]):
                p[:3] = [0.0 if not math.isfinite(v) else v for v in p[:3]]
            return self.set_mode(now, int(p[0]), int(p[1]), int(p[2]),
                                 source)
        with self._lock:
            if command == 22:  # MAV_CMD_NAV_TAKEOFF
                if self._change(NAV_AUTO_TAKEOFF, now, p[6]):
                    return MAV_RESULT_ACCEPTED
                self._print_reject(NAV_AUTO_TAKEOFF, now)
                return MAV_RESULT_TEMPORARILY_REJECTED
            if command == 21:  # MAV_CMD_NAV_LAND
                if self._change(NAV_AUTO_LAND, now):
                    self._say(MAV_SEVERITY_INFO,
                              "Landing at current position\t")
                    return MAV_RESULT_ACCEPTED
                self._print_reject(NAV_AUTO_LAND, now)
                return MAV_RESULT_TEMPORARILY_REJECTED
            if command == 20:  # MAV_CMD_NAV_RETURN_TO_LAUNCH
                if self._change(NAV_AUTO_RTL, now):
                    self._say(MAV_SEVERITY_INFO, "Returning to launch\t")
                    return MAV_RESULT_ACCEPTED
                self._print_reject(NAV_AUTO_RTL, now)
                return MAV_RESULT_TEMPORARILY_REJECTED
            if command == 185:  # MAV_CMD_DO_FLIGHTTERMINATION
                if p[0] > 0.5 and self.armed and self._change(
                        NAV_TERMINATION, now):
                    return MAV_RESULT_ACCEPTED
                if p[0] > 0.5 and self.armed:
                    return MAV_RESULT_TEMPORARILY_REJECTED
                return MAV_RESULT_DENIED
        return None

    # -- set-points -----------------------------------------------------------
    def handle_setpoint(self, now: float, m) -> bool:
        """mavlink_receiver.cpp handle_message_set_position_target_local_ned
        with a pymavlink SET_POSITION_TARGET_LOCAL_NED ``m``; True when it
        published an offboard_control_mode (the offboard signal)."""
        if not self.params["MAV_FWDEXTSP"]:
            return False
        if int(m.target_system) not in (0, self.system_id) or int(
                m.target_component) not in (0, self.component_id):
            return False
        return self.setpoint(now, int(m.coordinate_frame), int(m.type_mask),
                             (m.x, m.y, m.z), (m.vx, m.vy, m.vz),
                             (m.afx, m.afy, m.afz), m.yaw, m.yaw_rate)

    def setpoint(self, now, frame, type_mask, position, velocity,
                 acceleration=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0
                 ) -> bool:
        """The set-point rules (frames LOCAL_NED 1 and BODY_NED 8 only;
        per-field ignore bits; BODY_NED: position ignored, velocity and
        acceleration all-or-nothing, rotated by the heading)."""
        mask = int(type_mask)
        with self._lock:
            if frame == MAV_FRAME_LOCAL_NED:
                p = np.where([mask & b for b in (IGNORE_X, IGNORE_Y,
                                                 IGNORE_Z)],
                             np.nan, _finite(position))
                v = np.where([mask & b for b in (IGNORE_VX, IGNORE_VY,
                                                 IGNORE_VZ)],
                             np.nan, _finite(velocity))
                a = np.where([mask & b for b in (IGNORE_AX, IGNORE_AY,
                                                 IGNORE_AZ)],
                             np.nan, _finite(acceleration))
            elif frame == MAV_FRAME_BODY_NED:
                R = _rz(float(self.state.attitude[2]))
                p = np.full(3, np.nan)
                if mask & (IGNORE_VX | IGNORE_VY | IGNORE_VZ):
                    v = np.full(3, np.nan)
                else:
                    v = R @ _finite(velocity)
                if mask & (IGNORE_AX | IGNORE_AY | IGNORE_AZ):
                    a = np.full(3, np.nan)
                else:
                    a = R @ _finite(acceleration)
            else:
                self._say(MAV_SEVERITY_CRITICAL, "SET_POSITION_TARGET_LOCAL_"
                          f"NED coordinate frame {int(frame)} unsupported")
                return False
            sp = _Setpoint(
                now, p, v, a,
                math.nan if mask & IGNORE_YAW else float(yaw),
                math.nan if mask & IGNORE_YAW_RATE else float(yaw_rate))
            if sp.has_acceleration and mask & FORCE_SET:
                self._say(MAV_SEVERITY_CRITICAL,
                          "SET_POSITION_TARGET_LOCAL_NED force not supported")
                return False
            if not (sp.has_position or sp.has_velocity
                    or sp.has_acceleration):
                self._say(MAV_SEVERITY_CRITICAL,
                          "SET_POSITION_TARGET_LOCAL_NED invalid")
                return False
            self._setpoint = sp
            # Commander::offboardControlCheck: re-evaluated at once.
            self._evaluate(now)
        return True

    # -- failsafe -------------------------------------------------------------
    def _evaluate(self, now: float):
        """Failsafe::checkModeFallback and modeFromAction: the nav state
        flown for the user intention."""
        intention = self.user_intention
        nav = intention
        action = None
        if self._terminated or intention == NAV_TERMINATION:
            nav = NAV_TERMINATION          # "Terminate never clears"
        elif self.armed and intention == NAV_OFFBOARD and \
                not self.offboard_available(now):
            obl = int(self.params["COM_OBL_RC_ACT"])
            if obl not in OBL_NAV and obl != OBL_DISARM:
                obl = OBL_POSCTL
            action, disarm = OBL_NAV.get(obl), obl == OBL_DISARM
            if obl in OBL_MANUAL_FALLBACKS:
                # A manual-mode fallback with the manual control lost (this
                # vehicle has no RC): NAV_RCL_ACT's action instead
                # (checkModeFallback, manualControlLossFallbackAction;
                # PX4 1.17 on).
                rcl = int(self.params["NAV_RCL_ACT"])
                action, disarm = RCL_NAV.get(rcl), rcl == RCL_DISARM
            if disarm:
                self._say(MAV_SEVERITY_CRITICAL, "Failsafe activated\t")
                self._disarm(now, "failsafe")
                return
            if action is not None:
                nav = action
                if not self.can_run(nav, now):
                    nav = NAV_AUTO_LAND if self.can_run(NAV_AUTO_LAND, now) \
                        else NAV_DESCEND
        failsafe = action is not None
        if failsafe and not self.failsafe:
            self._say(MAV_SEVERITY_CRITICAL, "Failsafe activated\t")
        self.failsafe = failsafe
        if nav == NAV_TERMINATION:
            self._terminated = True
        self._enter(nav, now)

    def _enter(self, nav: int, now: float):
        if nav == self.nav_state:
            return
        previous, self.nav_state = self.nav_state, nav
        if nav in HOLD_MODES + ALTITUDE_HOLD_MODES + (
                NAV_AUTO_LAND, NAV_AUTO_RTL, NAV_DESCEND):
            if not (previous == NAV_AUTO_TAKEOFF and nav == NAV_AUTO_LOITER
                    and self._takeoff_target is not None):
                # Brake, and hold where the braking ends (PX4's hold).
                v = self.state.velocity
                stop = v * (np.linalg.norm(v) / (2.0 * HOLD_BRAKE_ACCEL))
                self._hold = (self.state.position + stop,
                              float(self.state.attitude[2]))
        if nav != NAV_AUTO_TAKEOFF and previous == NAV_AUTO_TAKEOFF:
            self._takeoff_target = None

    # -- the control step -----------------------------------------------------
    def update(self, state: VehicleState, now: float) -> np.ndarray:
        """Advances the logic to ``now`` with the newest estimate and
        returns the station's ``base_velocity_command`` (ν_B FLU, ω_z)."""
        with self._lock:
            self.state = state
            self._land_detector(state, now)
            self._auto_disarm(now)
            self._automatic_transitions(state, now)
            self._evaluate(now)
            if not self.armed or self.nav_state == NAV_TERMINATION:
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

    def _land_detector(self, s: VehicleState, now: float):
        """MulticopterLandDetector: ground contact → maybe landed → landed,
        each stage's condition held for LNDMC_TRIG_TIME / 3 after the one
        before (hysteresis on the way in, out at once). Conditions: no
        vertical movement (|vz| ≤ min(0.5·0.9·MPC_LAND_SPEED,
        LNDMC_Z_VEL_MAX)); within LAND_DETECTOR_LAND_PHASE_TIME (2 s) of
        being landed LNDMC_Z_VEL_MAX × 2.5, "so that motor spool-up and
        other effects do not trigger false negatives"), no horizontal
        movement (≤ LNDMC_XY_VEL_MAX), and "low thrust", here: within
        LAND_DETECT_HEIGHT of the ground. Disarmed: landed."""
        was_landed = self.landed
        if not self.armed:
            self._ground_contact = self.maybe_landed = self.landed = True
            # (every stage held: arming does not restart the hysteresis)
            self._stage_since = [-math.inf] * 3
            self._last_landed = now
            return
        vz_max = min(0.5 * 0.9 * self.params["MPC_LAND_SPEED"],
                     self.params["LNDMC_Z_VEL_MAX"])
        if now - self._last_landed < LAND_PHASE_TIME:
            vz_max = 2.5 * self.params["LNDMC_Z_VEL_MAX"]
        height = -float(s.position[2])
        condition = (abs(float(s.velocity[2])) <= vz_max
                     and float(np.linalg.norm(s.velocity[:2]))
                     <= self.params["LNDMC_XY_VEL_MAX"]
                     and height < LAND_DETECT_HEIGHT)
        trig = self.params["LNDMC_TRIG_TIME"] / 3.0
        stages = []
        previous = True
        for k in range(3):
            held = condition and previous
            if not held:
                self._stage_since[k] = None
                state = False
            else:
                if self._stage_since[k] is None:
                    self._stage_since[k] = now
                state = now - self._stage_since[k] >= trig - 1e-9
            stages.append(state)
            previous = state
        self._ground_contact, self.maybe_landed, self.landed = stages
        if self.landed:
            self._last_landed = now
        if was_landed and not self.landed:
            self._took_off = True
            self._say(MAV_SEVERITY_INFO, "Takeoff detected\t")
        elif not was_landed and self.landed:
            self._landed_time = now
            self._say(MAV_SEVERITY_INFO, "Landing detected\t")

    def _auto_disarm(self, now: float):
        """Commander::handleAutoDisarm."""
        if not self.armed:
            return
        if self.landed and self._took_off:
            delay = self.params["COM_DISARM_LAND"]
            if delay > 0 and self._landed_time is not None and \
                    now - self._landed_time >= delay:
                self._disarm(now, "landing")
        elif not self._took_off and self._armed_time is not None:
            delay = self.params["COM_DISARM_PRFLT"]
            if delay > 0 and now - self._armed_time >= delay:
                self._disarm(now, "auto preflight disarming")

    def _automatic_transitions(self, s: VehicleState, now: float):
        if (self.nav_state == NAV_AUTO_TAKEOFF and self.armed
                and self._takeoff_target is not None
                and abs(self._takeoff_target[2] - s.position[2])
                < TAKEOFF_ARRIVED):
            # Commander::checkForMissionUpdate, COM_TAKEOFF_ACT 0: Hold.
            self._hold = (self._takeoff_target.copy(), float(s.attitude[2]))
            self.user_intention = NAV_AUTO_LOITER
            self._after_disarm = NAV_AUTO_LOITER
            self._enter(NAV_AUTO_LOITER, now)
        if self.nav_state == NAV_AUTO_RTL and self.user_intention == \
                NAV_AUTO_RTL and np.linalg.norm(s.position[:2]) < RTL_ARRIVED:
            self.user_intention = NAV_AUTO_LAND
            self._enter(NAV_AUTO_LAND, now)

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
        nav = self.nav_state
        if nav == NAV_OFFBOARD and self._setpoint is not None:
            sp = self._setpoint
            v = np.nan_to_num(sp.velocity, nan=0.0)
            if sp.has_position:
                correction, _ = self._hold_law(s, sp.position, None)
                v = v + correction
            yaw_rate = 0.0 if math.isnan(sp.yaw_rate) else sp.yaw_rate
            if not math.isnan(sp.yaw):
                yaw_rate += self._hold_law(s, s.position, sp.yaw)[1]
            return v.astype(float), float(yaw_rate)
        if nav == NAV_AUTO_TAKEOFF and self._takeoff_target is not None:
            v, yaw_rate = self._hold_law(s, self._takeoff_target, hold_yaw)
            speed = self.params["MPC_TKO_SPEED"]
            v[2] = min(max(v[2], -speed), speed)
            return v, yaw_rate
        if nav in (NAV_AUTO_LAND, NAV_DESCEND):
            v, yaw_rate = self._hold_law(s, hold_p, hold_yaw)
            if nav == NAV_DESCEND:
                v[:2] = 0.0
            v[2] = self.params["MPC_LAND_SPEED"]
            return v, yaw_rate
        if nav == NAV_AUTO_RTL:
            v, yaw_rate = self._hold_law(
                s, [0.0, 0.0, min(float(s.position[2]), hold_p[2])],
                hold_yaw)
            v[:2] = _clip_norm(v[:2], RTL_SPEED)
            return v, yaw_rate
        if nav in ALTITUDE_HOLD_MODES:
            v, yaw_rate = self._hold_law(s, hold_p, None)
            v[:2] = 0.0
            return v, 0.0
        return self._hold_law(s, hold_p, hold_yaw)
