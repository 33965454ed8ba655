"""ArduCopter's tables: the mode numbers and names, the mode groups
(armable, position-controlled), the constants of its rules and the
parameters (name → MAV_PARAM_TYPE, default) with their cast
(:func:`param_cast`). Pure data and pure functions."""

import math

import numpy as np



MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAVLINK_MSG_ID_SET_MODE = 11
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET = 512
FORCE_ARM_ONLY_MAGIC = 2989
# MAV_PARAM_TYPE (common.xml) of ArduPilot's parameter storage types.
PARAM_INT8, PARAM_INT16, PARAM_INT32, PARAM_REAL32 = 2, 4, 6, 9

# Mode::Number (ArduCopter/mode.h).
STABILIZE, ACRO, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, CIRCLE = range(8)
LAND, DRIFT, SPORT, FLIP, AUTOTUNE, POSHOLD, BRAKE = 9, 11, 13, 14, 15, 16, 17
THROW, AVOID_ADSB, GUIDED_NOGPS, SMART_RTL = 18, 19, 20, 21
MODE_NAMES = {STABILIZE: "STABILIZE", ACRO: "ACRO", ALT_HOLD: "ALT_HOLD",
              AUTO: "AUTO", GUIDED: "GUIDED", LOITER: "LOITER", RTL: "RTL",
              CIRCLE: "CIRCLE", LAND: "LAND", DRIFT: "DRIFT",
              SPORT: "SPORT", FLIP: "FLIP", AUTOTUNE: "AUTOTUNE",
              POSHOLD: "POSHOLD", BRAKE: "BRAKE", THROW: "THROW",
              AVOID_ADSB: "AVOID_ADSB", GUIDED_NOGPS: "GUIDED_NOGPS",
              SMART_RTL: "SMARTRTL", 22: "FLOWHOLD", 23: "FOLLOW",
              24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE",
              27: "AUTO_RTL", 28: "TURTLE"}
# The modes this SITL flies (the others: "No such mode", as a build
# without them).
MODES = (STABILIZE, ALT_HOLD, GUIDED, LOITER, RTL, LAND, BRAKE)
# Mode::allows_arming (mode.h): RTL, LAND, BRAKE (and CIRCLE, SMART_RTL)
# are not armable.
ARMABLE = (STABILIZE, ALT_HOLD, GUIDED, LOITER)
# Modes whose run() updates the horizontal position controller (the
# HEARTBEAT's GUIDED_ENABLED flag, pos_control->is_active_NE()).
POSITION_CONTROLLED = (GUIDED, LOITER, RTL, LAND, BRAKE)
MANUAL_THROTTLE = (STABILIZE, ACRO)

# GUIDED sub-modes (ModeGuided::SubMode).
SUB_TAKEOFF, SUB_POS, SUB_POSVELACCEL = "TakeOff", "Pos", "PosVelAccel"
SUB_VELACCEL, SUB_ACCEL = "VelAccel", "Accel"

ARMING_DELAY = 2.0            # ARMING_DELAY_SEC (config.h) [s]
FS_RADIO_TIMEOUT = 0.5        # FS_RADIO_TIMEOUT_MS [s]
BRAKE_MODE_DECEL = 7.5        # BRAKE_MODE_DECEL_RATE 750 cm/s² [m/s²]
YAW_SLEW = math.radians(60.0)  # ATC_SLEW_YAW 6000 cd/s [rad/s]
POS_P = 1.0                   # PSC_POSXY_P, PSC_POSZ_P [1/s]
YAW_P = 1.0                   # heading correction gain [1/s]
POS_ERROR_MAX = 2.0           # position-error limit of the simplified
#                               controller [m]
STABILIZE_ZERO_THROTTLE_DESCENT = 3.0  # [m/s] (see the module docstring)
# ArduPilot SITL's default home (CMAC, Canberra).
HOME = (-35.363262, 149.165237, 584.0)
# 4.5.7 official (FIRMWARE_VERSION_TYPE_OFFICIAL 255).
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255

# Parameters: name → (MAV_PARAM_TYPE, default), ArduCopter 4.5/4.6 names
# and defaults (ArduCopter/Parameters.cpp, config.h, AC_WPNav, SITL).
PARAM_DEFS = {
    "ARMING_CHECK": (PARAM_INT32, 1),      # bitmask, 1 all, 64 RC
    "DISARM_DELAY": (PARAM_INT8, 10),      # [s], 0 off
    "FS_OPTIONS": (PARAM_INT32, 16),       # bit2: continue GUIDED on RC loss
    "FS_THR_ENABLE": (PARAM_INT8, 1),      # radio failsafe action, 1 RTL
    "FS_THR_VALUE": (PARAM_INT16, 975),    # [PWM]
    "GUID_OPTIONS": (PARAM_INT32, 0),
    "GUID_TIMEOUT": (PARAM_REAL32, 3.0),   # [s]
    "INITIAL_MODE": (PARAM_INT8, 0),
    "LAND_ALT_LOW": (PARAM_INT16, 1000),   # [cm]
    "LAND_SPEED": (PARAM_INT16, 50),       # [cm/s]
    "LAND_SPEED_HIGH": (PARAM_INT16, 0),   # [cm/s], 0: WPNAV_SPEED_DN
    "PILOT_SPEED_DN": (PARAM_INT16, 0),    # [cm/s], 0: PILOT_SPEED_UP
    "PILOT_SPEED_UP": (PARAM_INT16, 250),  # [cm/s]
    "RTL_ALT": (PARAM_INT32, 1500),        # [cm]
    "RTL_ALT_FINAL": (PARAM_INT16, 0),     # [cm]
    "RTL_CLIMB_MIN": (PARAM_INT16, 0),     # [cm]
    "RTL_LOIT_TIME": (PARAM_INT32, 5000),  # [ms]
    "RTL_SPEED": (PARAM_INT16, 0),         # [cm/s], 0: WPNAV_SPEED
    "SIM_RC_FAIL": (PARAM_INT8, 0),        # 0 RC ok, 1 no pulses, 2 neutral
    "SYSID_MYGCS": (PARAM_INT16, 255),
    "SYSID_THISMAV": (PARAM_INT16, 1),
    "WPNAV_ACCEL": (PARAM_REAL32, 250.0),  # [cm/s²]
    "WPNAV_ACCEL_Z": (PARAM_REAL32, 100.0),  # [cm/s²]
    "WPNAV_SPEED": (PARAM_REAL32, 1000.0),   # [cm/s]
    "WPNAV_SPEED_DN": (PARAM_REAL32, 150.0),  # [cm/s]
    "WPNAV_SPEED_UP": (PARAM_REAL32, 250.0),  # [cm/s]
}
_INT_RANGES = {PARAM_INT8: (-128, 127), PARAM_INT16: (-32768, 32767),
               PARAM_INT32: (-2 ** 31, 2 ** 31 - 1)}


def param_cast(param_type: int, value: float):
    """The value ArduPilot stores for ``value`` set on a parameter of
    ``param_type`` (``AP_Param::set_float``): NaN and inf are ignored
    (None); integers get 0.01 towards the sign added, are clamped to the
    type's range and truncated; REAL32 is rounded to float32."""
    value = float(value)
    if not math.isfinite(value):
        return None
    if param_type == PARAM_REAL32:
        return float(np.float32(value))
    low, high = _INT_RANGES[param_type]
    value += 0.01 if value >= 0 else -0.01
    return float(int(min(max(value, low), high)))


def mode_name(number: int) -> str:
    return MODE_NAMES.get(int(number), f"Mode({int(number)})")
