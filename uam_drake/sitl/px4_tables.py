"""PX4's tables: the custom main/sub modes and nav states with their
names and HEARTBEAT encodings, the parameters (name → type, default), the
failsafe actions, the per-mode requirements and the constants of the
rules (:mod:`uam_drake.sitl.px4`). Pure data and pure functions."""

import struct

import numpy as np

from uam_drake.sitl.commander import NO_ACK  # noqa: F401 (re-exported)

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


# PX4 SITL's default home (Zurich): the local origin's AMSL altitude is
# what NAV_TAKEOFF's param 7 is compared with.
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
# The version reported in AUTOPILOT_VERSION: v1.16.0 release (0xMMmmppTT,
# type 255 = FIRMWARE_VERSION_TYPE_OFFICIAL; src/lib/version/version.c).
FIRMWARE_VERSION = (1, 16, 0, 255)

# Automatic-mode laws (simplifications).
HOLD_POSITION_GAIN = 1.0    # [1/s]
HOLD_YAW_GAIN = 1.0         # [1/s]
HOLD_BRAKE_ACCEL = 3.0      # braking of a hold entered moving [m/s²]
MAX_YAW_RATE = 1.0          # [rad/s]
RTL_SPEED = 1.0             # [m/s]
RTL_ARRIVED = 0.3           # [m]
TAKEOFF_ARRIVED = 0.1       # [m]
HEARTBEAT_TIMEOUT = 2.5     # TelemetryStatus HEARTBEAT_TIMEOUT_US [s]

# The station commands (ν_B, ω_z) of the two ground states: descents the
# station's velocity loop meets with its least thrust (the rotors idle;
# any z gain over 2.5/s does so with the integral at its bound), the armed
# one (PX4's "no thrust" of a vehicle not taken off or in ground contact,
# ArduCopter's ground idle) told apart from the disarmed one.
DISARMED_COMMAND = np.array([0.0, 0.0, -5.0, 0.0])
GROUND_COMMAND = np.array([0.0, 0.0, -4.0, 0.0])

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
    "LNDMC_ROT_MAX": (FLOAT, 20.0),     # land detector roll/pitch [deg/s]
    "MPC_THR_MIN": (FLOAT, 0.12),       # minimum collective thrust [0-1]
    "MPC_THR_HOVER": (FLOAT, 0.5),      # hover thrust [0-1]
    "MPC_USE_HTE": (INT, 1),            # use the hover thrust estimate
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
