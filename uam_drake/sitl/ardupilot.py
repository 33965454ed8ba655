"""An ArduCopter-like commander: flight modes, arming, GUIDED and its
set-points, take-off, LAND and the automatic disarms, in the autopilot's own
frames (local NED, body FRD). Pure logic with an explicit clock, the
ArduPilot personality of the SITL next to :mod:`uam_drake.sitl.px4` (same
public interface: :meth:`update`, :meth:`handle_setpoint`,
:meth:`set_mode`, :meth:`handle_command`, :meth:`arm`, ``params``,
:meth:`pop_messages`, ``custom_mode``, ``base_mode``, ``system_status``,
``landed_state``, ``mode_name``, ``armed``, ``landed``, ``state``,
``desired``).

The rules follow ArduCopter's source (4.5/4.6 parameter names; file and
function of each rule in ``docs/sitl_ardupilot.md``):

- HEARTBEAT: ``MAV_AUTOPILOT_ARDUPILOTMEGA``, ``custom_mode`` = the mode
  number (STABILIZE 0, ALT_HOLD 2, GUIDED 4, LOITER 5, RTL 6, LAND 9,
  BRAKE 17), ``base_mode`` = 0x51 (+0x08 while the mode runs the
  horizontal position controller, +0x80 armed), ``system_status``
  CRITICAL in a failsafe, STANDBY when landed (always when disarmed),
  else ACTIVE (``GCS_MAVLINK_Copter::base_mode``,
  ``vehicle_system_status``).
- Mode changes (``Copter::set_mode`` through ``_set_mode_common``):
  without the custom-mode flag DENIED; an unknown mode "No such mode %u",
  FAILED; the same mode ACCEPTED. GUIDED can be entered disarmed.
- Arming (``handle_command_component_arm_disarm``, ``AP_Arming::arm``):
  refusals are ``MAV_RESULT_FAILED`` with a CRITICAL STATUSTEXT
  "Arm: <reason>" ("<MODE> mode not armable", "RC not found", "Radio
  failsafe on"); param2 = 2989 or 21196 skips the checks; disarming in the
  air is refused unless param2 = 21196; "Arming motors" / "Disarming
  motors" (INFO).
- GUIDED take-off (``handle_MAV_CMD_NAV_TAKEOFF``,
  ``Mode::do_user_takeoff_U_m``, ``ModeGuided::do_user_takeoff_start``):
  param 7 metres above home; FAILED unless armed, landed, in GUIDED and
  the altitude above the current one. The climb starts after the 2 s
  arming delay, at up to WPNAV_SPEED_UP, and holds the altitude when
  complete; any accepted set-point abandons it.
- SET_POSITION_TARGET_LOCAL_NED (``handle_message_set_position_target_
  local_ned``): ignored outside GUIDED; frames LOCAL_NED, LOCAL_OFFSET_NED,
  BODY_NED and BODY_OFFSET_NED (body frames: x, y rotated by the yaw
  only; positions of the offset and body frames added to the current
  position; LOCAL_OFFSET_NED velocity not rotated; yaw relative in the body
  frames), a type_mask group ignored if any of its bits is set; the
  combinations position+velocity, velocity, acceleration, position; any
  other frame or combination, a force set-point or an insane velocity
  (NaN, > 1000 m/s) stops the vehicle and holds (``ModeGuided::init``).
- GUID_TIMEOUT (``ModeGuided::velaccel_control_run`` & co.): no set-point
  for GUID_TIMEOUT s (3 s) in the velocity/acceleration sub-modes zeroes
  the velocity and acceleration targets (the vehicle brakes and holds) and
  a yaw rate stops; no mode change, no message.
- LAND (``ModeLand``, ``Mode::land_run_vertical_control``): descends at up
  to WPNAV_SPEED_DN above LAND_ALT_LOW, LAND_SPEED below, holding the
  position; disarms on touchdown. The land detector
  (``Copter::update_land_detector``): the motors at their lower limit, the
  descent under 1 m/s, for 1 s. Armed on the ground with the throttle at
  zero (any mode), DISARM_DELAY s later: disarm (``auto_disarm_check``).
- RC: there is no RC link to this SITL, so it does what ArduPilot's SITL
  does — the simulated receiver (``SIM_RC_FAIL`` 0) sends sticks centred,
  throttle 1000 µs (``AP_RCProtocol_UDP`` defaults): RC present, no radio
  failsafe, throttle at zero (LOITER and ALT_HOLD descend at the pilot's
  full descent rate, as in ArduPilot SITL). ``SIM_RC_FAIL`` 1 (no pulses)
  is a lost receiver: arming "RC not found" (FS_THR_ENABLE ≠ 0), and
  armed, after 0.5 s the radio failsafe (FS_THR_ENABLE's action; landed:
  disarm); 2 (all channels neutral) puts the throttle at mid-stick.

Simplifications (named in the docs table): modes other than the seven
above are reported as not built in ("No such mode"); STABILIZE and
ALT_HOLD (no attitude interface on the station) command zero horizontal
velocity, zero throttle in STABILIZE is a 3 m/s descent; the position
controller is a first-order one (P 1/s on the position target integrated
from an acceleration-limited velocity, no jerk limit); the default yaw
(no yaw, no yaw rate) holds the heading; user take-off in LOITER/ALT_HOLD
is refused; the GCS failsafe (FS_GCS_ENABLE default 0) is not modelled;
the motors spool down at once.

Frames: as :mod:`uam_drake.sitl.px4`, the station's command is
``base_velocity_command`` = (ν_x, ν_y, ν_z) in B (FLU) and ω_z, made from
the desired NED velocity and yaw rate with
:func:`uam_drake.hardware.frames.heading_ned_to_body_command`.
"""

import math
import threading

import numpy as np

from uam_drake.hardware.frames import heading_ned_to_body_command
# The shared pieces of the PX4 personality: the state, the station's
# ground commands, the MAVLink constants and the small helpers.
from uam_drake.sitl.px4 import (  # noqa: F401 (re-exported constants)
    StatusTextQueue, DISARMED_COMMAND, GROUND_COMMAND, FORCE_ARM_MAGIC,
    IGNORE_VX, IGNORE_VY, IGNORE_VZ, IGNORE_X, IGNORE_Y, IGNORE_Z,
    IGNORE_YAW, IGNORE_YAW_RATE,
    MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED, MAV_FRAME_LOCAL_NED,
    MAV_FRAME_LOCAL_OFFSET_NED,
    MAV_LANDED_STATE_IN_AIR, MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_TAKEOFF,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_MANUAL_INPUT_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_MODE_FLAG_STABILIZE_ENABLED, MAV_PROTOCOL_CAPABILITY_FTP,
    MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING,
    MAV_STATE_ACTIVE, MAV_STATE_CRITICAL, MAV_STATE_STANDBY,
    MAV_TYPE_QUADROTOR, NO_ACK, VehicleState, _clip_norm, _rz, _wrap)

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
LAND_DETECTOR_TRIGGER = 1.0   # LAND_DETECTOR_TRIGGER_SEC [s]
LAND_DETECTOR_VEL_Z_MAX = 1.0  # [m/s]
FS_RADIO_TIMEOUT = 0.5        # FS_RADIO_TIMEOUT_MS [s]
BRAKE_MODE_DECEL = 7.5        # BRAKE_MODE_DECEL_RATE 750 cm/s² [m/s²]
YAW_SLEW = math.radians(60.0)  # ATC_SLEW_YAW 6000 cd/s [rad/s]
POS_P = 1.0                   # PSC_POSXY_P, PSC_POSZ_P [1/s]
YAW_P = 1.0                   # heading correction gain [1/s]
POS_ERROR_MAX = 2.0           # position-error limit of the simplified
#                               controller [m]
STABILIZE_ZERO_THROTTLE_DESCENT = 3.0  # [m/s] (see the module docstring)
# "Motors at their lower limit": commanded down faster than this [m/s]
# while descending slower than LOWER_LIMIT_FRACTION of it.
LOWER_LIMIT_DEMAND = 0.1
LOWER_LIMIT_FRACTION = 0.25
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


def sqrt_controller(error: float, p: float, second_order_limit: float,
                    dt: float = 0.0) -> float:
    """ArduPilot's ``sqrt_controller``: P near the target, the square root
    of the distance farther out (a deceleration-limited approach); with
    ``dt`` the correction does not overshoot in one step."""
    if second_order_limit <= 0.0:
        correction = error * p
    elif p <= 0.0:
        correction = math.copysign(
            math.sqrt(2.0 * second_order_limit * abs(error)), error)
    else:
        linear = second_order_limit / (p * p)
        if error > linear:
            correction = math.sqrt(2.0 * second_order_limit
                                   * (error - 0.5 * linear))
        elif error < -linear:
            correction = -math.sqrt(2.0 * second_order_limit
                                    * (-error - 0.5 * linear))
        else:
            correction = error * p
    if dt > 0.0:
        limit = abs(error) / dt
        correction = min(max(correction, -limit), limit)
    return correction


class _PositionController:
    """The simplified AC_PosControl: a velocity demand shaped with the
    acceleration limits (NE together, D apart), a position target that
    integrates it, and a P correction to that target (error limited to
    POS_ERROR_MAX, the target dragged along)."""

    def __init__(self):
        self.p_target = np.zeros(3)
        self.v_desired = np.zeros(3)

    def reset(self, s: VehicleState, keep_velocity: bool = True):
        self.p_target = np.array(s.position, float)
        self.v_desired = (np.array(s.velocity, float) if keep_velocity
                          else np.zeros(3))

    def step(self, s: VehicleState, dt: float, v_in, accel_ne: float,
             accel_d: float, correct_ne: bool = True) -> np.ndarray:
        v_in = np.asarray(v_in, float)
        dv = v_in - self.v_desired
        dv[:2] = _clip_norm(dv[:2], accel_ne * dt)
        dv[2] = min(max(dv[2], -accel_d * dt), accel_d * dt)
        self.v_desired = self.v_desired + dv
        self.p_target = self.p_target + self.v_desired * dt
        error = self.p_target - s.position
        if not correct_ne:
            error[:2] = 0.0
            self.p_target[:2] = s.position[:2]
        if np.linalg.norm(error) > POS_ERROR_MAX:
            error = _clip_norm(error, POS_ERROR_MAX)
            self.p_target = s.position + error
        return self.v_desired + POS_P * error


class ArduCopterCommander(StatusTextQueue):
    """The ArduCopter flight logic (see the module docstring). Thread-safe
    like :class:`uam_drake.sitl.px4.Px4Commander`.

    Attributes: ``armed``, ``mode`` (mode number), ``landed``
    (``ap.land_complete``), ``submode`` (GUIDED's), ``failsafe_radio``,
    ``params`` (dict name → value; types in :data:`PARAM_DEFS`),
    ``state``, ``desired`` ((v NED, yaw rate) of the last update),
    ``home`` (NED position of home, set at arming).
    """

    # The MavlinkVehicle interface (uam_drake/sitl/vehicle.py).
    autopilot = "ardupilot"
    mav_autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
    mav_type = MAV_TYPE_QUADROTOR      # GCS_Copter::frame_type (quad)
    # AP_HAL_SITL's UDP server serial port answers the first sender.
    udp_peer_policy = "first"
    statustext_needs_heartbeat = False  # STATUSTEXT on every channel
    acks_on_all_links = False           # the ACK goes to the asking link
    # MAVLink 2 signing (with a key; ArduPilot's
    # libraries/GCS_MAVLink/GCS_Signing.cpp): accept_unsigned_callback lets
    # RADIO_STATUS (109) and RADIO (166, ardupilotmega) through unsigned
    # on every channel but channel 0 (USB, taken as secure; our links stand
    # for telemetry ports, channels 1 and 2); one set of signing streams
    # for all channels; link id = the channel number.
    signing_unsigned_ids = frozenset({109, 166})
    signing_link_ids = {"offboard": 1, "gcs": 2}
    # Message-interval commands (libraries/GCS_MAVLink/GCS_Common.cpp):
    # param 1 is cast to uint32_t (truncated); an id without an ap_message
    # FAILS in set_message_interval, handle_command_get_message_interval
    # (after a MESSAGE_INTERVAL with interval 0) and
    # handle_command_request_message. HEARTBEAT's interval can be set.
    message_id_rounding = "truncate"
    unknown_message_results = {"set": MAV_RESULT_FAILED,
                               "get": MAV_RESULT_FAILED,
                               "request": MAV_RESULT_FAILED}
    param_error_on_unknown = False      # an unknown name: no reply
    # PARAM_VALUE replying to a read by name, and PARAM_SET's echo, carry
    # param_index -1 (GCS_Param: req.param_index; send_parameter_value),
    # which the uint16 field holds as 65535.
    param_index_by_name = 65535
    # SET_MODE is acknowledged as "command" 11, the message id
    # (GCS_MAVLINK::handle_set_mode).
    set_mode_ack_command = MAVLINK_MSG_ID_SET_MODE
    home_location = HOME

    def __init__(self, params: dict = None, now: float = 0.0):
        self.params = {name: float(default)
                       for name, (_, default) in PARAM_DEFS.items()}
        for name, value in (params or {}).items():
            if name not in PARAM_DEFS:
                raise KeyError(f"unknown ArduCopter parameter {name!r}")
            stored = param_cast(PARAM_DEFS[name][0], value)
            if stored is None:
                raise ValueError(f"{name}: not a finite value ({value!r})")
            self.params[name] = stored
        self._lock = threading.RLock()
        self._system_id, self.component_id = 1, 1
        self.armed = False
        self.landed = True
        self.state = VehicleState(time=now)
        self.desired = (np.zeros(3), 0.0)
        self.home = np.zeros(3)
        self.failsafe_radio = False
        self._messages = []
        self._last_update = None
        self._pos = _PositionController()
        self._armed_time = None
        self._lower_limit_since = None
        self._disarm_timer = None
        self._rc_seen = self.params["SIM_RC_FAIL"] != 1
        self._rc_lost_since = None
        self._command_down = 0.0      # last commanded NED vz [m/s]
        self._ground_idle = True
        # GUIDED targets (NED).
        self.submode = SUB_VELACCEL
        self._target_p = None
        self._target_v = np.zeros(3)
        self._target_a = np.zeros(3)
        self._update_time = -math.inf
        self._takeoff_alt = None      # target NED z of the take-off
        self._takeoff_complete = False
        # Yaw (AutoYaw): "hold", "angle", "rate", "angle_rate".
        self._yaw_mode, self._yaw_target, self._yaw_rate = "hold", 0.0, 0.0
        # RTL.
        self._rtl_phase, self._rtl_since, self._rtl_alt = None, None, 0.0
        initial = int(self.params["INITIAL_MODE"])
        self.mode = initial if initial in MODES else STABILIZE
        self._enter(self.mode, now, announce=False)

    # -- status ---------------------------------------------------------------
    @property
    def custom_mode(self) -> int:
        return int(self.mode)

    @property
    def base_mode(self) -> int:
        flags = (MAV_MODE_FLAG_STABILIZE_ENABLED
                 | MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                 | MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.mode in POSITION_CONTROLLED:
            flags |= MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            flags |= MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    @property
    def mode_name(self) -> str:
        return mode_name(self.mode)

    @property
    def system_status(self) -> int:
        if self.failsafe_radio:
            return MAV_STATE_CRITICAL
        if self.landed:
            return MAV_STATE_STANDBY
        return MAV_STATE_ACTIVE

    @property
    def landed_state(self) -> int:
        if self.landed:
            return MAV_LANDED_STATE_ON_GROUND
        if self.mode == LAND or (self.mode == RTL
                                 and self._rtl_phase == "land"):
            return MAV_LANDED_STATE_LANDING
        if (self.mode == GUIDED and self.submode == SUB_TAKEOFF
                and not self._takeoff_complete):
            return MAV_LANDED_STATE_TAKEOFF
        return MAV_LANDED_STATE_IN_AIR

    @property
    def system_id(self) -> int:
        """Our MAVLink system id (set by MavlinkVehicle; SYSID_THISMAV
        reports it, and setting SYSID_THISMAV takes effect at a reboot, as
        in ArduPilot: never in this SITL)."""
        return self._system_id

    @system_id.setter
    def system_id(self, value: int):
        self._system_id = int(value)
        self.params["SYSID_THISMAV"] = float(self._system_id)

    def default_streams(self, link: str) -> dict:
        """Copter's SRn_* / MAVn_* rates default to 0 Hz: HEARTBEAT (1 Hz,
        always scheduled) only, until a client asks
        (GCS_MAVLINK::initialise_message_intervals_from_streamrates)."""
        return {"HEARTBEAT": 1.0}

    def sys_status(self) -> dict:
        """GCS_MAVLINK::send_sys_status with the SITL's sensors present,
        enabled and healthy; the RC receiver's bit follows SIM_RC_FAIL;
        PREARM_CHECK healthy when armed or the arming checks would pass."""
        sensors = (0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x8000 | 0x200000
                   | 0x2000000 | 0x10000000)   # gyro … battery, prearm
        rc = 0x10000
        health = sensors | (rc if self.rc_present else 0)
        with self._lock:
            messages = list(self._messages)
            ok = self.armed or self._arming_checks() is None
            self._messages = messages      # (a probe: no STATUSTEXT)
        if not ok:
            health &= ~0x10000000
        return dict(onboard_control_sensors_present=sensors | rc,
                    onboard_control_sensors_enabled=sensors | rc,
                    onboard_control_sensors_health=health,
                    load=100, voltage_battery=12600, current_battery=0,
                    battery_remaining=100, drop_rate_comm=0, errors_comm=0,
                    errors_count1=0, errors_count2=0, errors_count3=0,
                    errors_count4=0)

    def autopilot_version(self) -> dict:
        """GCS_MAVLINK::send_autopilot_version: Copter's capabilities
        (MISSION_FLOAT, MISSION_INT, COMMAND_INT, SET_POSITION_TARGET_
        LOCAL_NED and _GLOBAL_INT, FLIGHT_TERMINATION, SET_ATTITUDE_TARGET)
        with the common ones (PARAM_FLOAT, COMPASS_CALIBRATION, MAVLINK2,
        MISSION_RALLY, MISSION_FENCE, FTP), less FTP: this vehicle has no
        MAVLink FTP server (px4.PX4_CAPABILITIES says why)."""
        capabilities = (0x1 | 0x4 | 0x8 | 0x80 | 0x100 | 0x800 | 0x40
                        | 0x2 | 0x1000 | 0x2000 | 0x8000 | 0x4000 | 0x20
                        ) & ~MAV_PROTOCOL_CAPABILITY_FTP
        return dict(capabilities=capabilities,
                    flight_sw_version=FLIGHT_SW_VERSION,
                    middleware_sw_version=0, os_sw_version=0,
                    board_version=0, flight_custom_version=[0] * 8,
                    middleware_custom_version=[0] * 8,
                    os_custom_version=[0] * 8, vendor_id=0, product_id=0,
                    uid=0)

    def note_heartbeat(self, now: float, mav_type: int, source):
        """(The GCS failsafe, FS_GCS_ENABLE default 0, is not modelled.)"""

    def _ours(self, target_system, target_component) -> bool:
        return (int(target_system) in (0, self.system_id)
                and int(target_component) in (0, self.component_id))

    def command_target_ok(self, command, target_system, target_component):
        """MAVLink routing (MAVLink_routing::check_and_forward): a command
        for another system or component is not processed here and gets no
        COMMAND_ACK (:data:`NO_ACK`)."""
        return True if self._ours(target_system, target_component) \
            else NO_ACK

    def param_target_ok(self, target_system, target_component) -> bool:
        return self._ours(target_system, target_component)

    # -- parameters -----------------------------------------------------------
    def param_ids(self) -> list:
        return sorted(PARAM_DEFS)

    def param_get(self, name):
        """(the value as a float — ArduPilot sends numbers, not bytes —,
        MAV_PARAM_TYPE) or None."""
        if name not in PARAM_DEFS:
            return None
        return float(self.params[name]), PARAM_DEFS[name][0]

    def param_set(self, name, wire_value: float, param_type: int) -> str:
        """GCS_MAVLINK::handle_param_set: an unknown name or a NaN/inf
        value is ignored without a reply; the type sent is not checked;
        the value is cast to the parameter's type (:func:`param_cast`)."""
        if name not in PARAM_DEFS:
            return "unknown"
        return "set" if self.set_param(name, wire_value) else "rejected"

    def param_hash(self):
        return None            # (no _HASH_CHECK: a PX4 feature)

    @staticmethod
    def param_type(name: str) -> int:
        """The MAV_PARAM_TYPE of a parameter (KeyError if unknown)."""
        return PARAM_DEFS[name][0]

    def set_param(self, name: str, value: float) -> bool:
        """PARAM_SET: stores ``value`` cast to the parameter's type; False
        (and no reply is due) for an unknown name or a NaN/inf value."""
        if name not in PARAM_DEFS:
            return False
        stored = param_cast(PARAM_DEFS[name][0], value)
        if stored is None:
            return False
        with self._lock:
            self.params[name] = stored
        return True

    # -- RC (the SITL's simulated receiver) -----------------------------------
    @property
    def rc_present(self) -> bool:
        return int(self.params["SIM_RC_FAIL"]) != 1

    @property
    def throttle_zero(self) -> bool:
        """``ap.throttle_zero``: the throttle stick at the bottom (the SITL
        receiver's 1000 µs, or no receiver)."""
        return int(self.params["SIM_RC_FAIL"]) != 2

    def _pilot_climb_rate(self) -> float:
        """``get_pilot_desired_climb_rate`` with the sticks of the SITL
        receiver [m/s up]: full descent at zero throttle, 0 at mid."""
        if not self.throttle_zero:
            return 0.0
        down = self.params["PILOT_SPEED_DN"] or self.params["PILOT_SPEED_UP"]
        return -abs(down) * 0.01

    # -- mode changes ---------------------------------------------------------
    def _enter(self, mode: int, now: float, announce: bool = True):
        s = self.state
        self.mode = int(mode)
        self._pos.reset(s)
        self._yaw_mode, self._yaw_target = "hold", float(s.attitude[2])
        if mode == GUIDED:
            self._guided_stop()
            self._takeoff_alt = None
        elif mode == RTL:
            climb = self.params["RTL_CLIMB_MIN"] * 0.01
            height = self.home[2] - float(s.position[2])
            self._rtl_alt = max(height + climb,
                                self.params["RTL_ALT"] * 0.01)
            self._rtl_phase = "land" if self.landed else "climb"
            self._rtl_since = now

    def _change_mode(self, now: float, mode: int) -> bool:
        """``Copter::set_mode``: True when in ``mode`` afterwards."""
        mode = int(mode)
        if mode == self.mode:
            return True
        if mode not in MODES:
            self._say(MAV_SEVERITY_WARNING, f"No such mode {mode}")
            return False
        # (armed, the checks: "requires position", "need alt estimate" and
        # "throttle too high" cannot fail here: the SITL always has a
        # position and an altitude, and its throttle is never above the
        # take-off level on the ground.)
        self._enter(mode, now)
        return True

    def handle_set_mode(self, now, base_mode, custom_mode, source=None
                        ) -> int:
        """The SET_MODE message (``GCS_MAVLINK::handle_set_mode``)."""
        return self.set_mode(now, int(base_mode), int(custom_mode))

    def set_mode(self, now: float, base_mode: int, main: int, sub: int = 0
                 ) -> int:
        """SET_MODE / MAV_CMD_DO_SET_MODE (``_set_mode_common``): ``main``
        is the custom mode (the mode number); returns a MAV_RESULT."""
        with self._lock:
            if not int(base_mode) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return MAV_RESULT_DENIED
            return (MAV_RESULT_ACCEPTED if self._change_mode(now, main)
                    else MAV_RESULT_FAILED)

    @staticmethod
    def decode_mode(custom_mode: int) -> tuple:
        """(main, sub) of a SET_MODE ``custom_mode`` for :meth:`set_mode`."""
        return int(custom_mode), 0

    # -- arming ---------------------------------------------------------------
    def _arm_failed(self, reason: str) -> int:
        self._say(MAV_SEVERITY_CRITICAL, f"Arm: {reason}")
        return MAV_RESULT_FAILED

    def arm(self, now: float, arm: bool, force: bool = False,
            checks: bool = None) -> int:
        """Arms (``checks`` False: the forced arming, mandatory checks
        only) or disarms (``force``: even in the air)."""
        if checks is None:
            checks = not force
        with self._lock:
            if arm:
                if self.armed:
                    return MAV_RESULT_ACCEPTED
                if checks:
                    result = self._arming_checks()
                    if result is not None:
                        return result
                self.armed = True
                self._armed_time = now
                self.home = np.array(self.state.position, float)
                self._disarm_timer = None
                self._pos.reset(self.state)
                self._say(MAV_SEVERITY_INFO, "Arming motors")
                return MAV_RESULT_ACCEPTED
            if not self.armed:
                return MAV_RESULT_ACCEPTED
            if not self.landed and not force:
                return MAV_RESULT_FAILED
            self._disarm()
            return MAV_RESULT_ACCEPTED

    def _arming_checks(self):
        """AP_Arming::pre_arm_checks and arm_checks as far as they can
        fail in this SITL; None when they pass."""
        check = int(self.params["ARMING_CHECK"])
        rc_checks = bool(check & 1 or check & 64)
        if rc_checks and int(self.params["FS_THR_ENABLE"]) != 0:
            if not self._rc_seen:
                return self._arm_failed("RC not found")
            if self.failsafe_radio:
                return self._arm_failed("Radio failsafe on")
        if self.mode not in ARMABLE:
            return self._arm_failed(f"{self.mode_name} mode not armable")
        return None

    def _disarm(self):
        self.armed = False
        self.landed = True
        self._armed_time = None
        self._disarm_timer = None
        self._say(MAV_SEVERITY_INFO, "Disarming motors")

    # -- commands -------------------------------------------------------------
    def handle_command(self, now: float, command: int, params,
                       source=(255, 0), frame: int = None) -> int:
        """The flight COMMAND_LONG/COMMAND_INTs (arm/disarm 400, set mode
        176, take-off 22/84, land 21/85, RTL 20, loiter 17); returns a
        MAV_RESULT, or None for a command this class does not handle.
        ``frame``: COMMAND_INT's (None for COMMAND_LONG)."""
        p = [float(v) for v in params]
        if command == 400:  # MAV_CMD_COMPONENT_ARM_DISARM
            magic = p[1] if math.isfinite(p[1]) else 0.0
            if p[0] == 1.0:
                return self.arm(now, True, checks=magic not in (
                    FORCE_ARM_ONLY_MAGIC, FORCE_ARM_MAGIC))
            if p[0] == 0.0:
                return self.arm(now, False, force=magic == FORCE_ARM_MAGIC)
            return MAV_RESULT_UNSUPPORTED
        if command == 176:  # MAV_CMD_DO_SET_MODE
            if not all(math.isfinite(v) for v in p[:2]):
                return MAV_RESULT_DENIED
            return self.set_mode(now, int(p[0]), int(p[1]))
        with self._lock:
            if command in (22, 84):  # MAV_CMD_NAV_(VTOL_)TAKEOFF
                if frame is not None and frame != (
                        MAV_FRAME_GLOBAL_RELATIVE_ALT):
                    return MAV_RESULT_DENIED
                return self._takeoff(now, p[6])
            mode = {21: LAND, 85: LAND, 20: RTL, 17: LOITER}.get(command)
            if mode is not None:
                return (MAV_RESULT_ACCEPTED if self._change_mode(now, mode)
                        else MAV_RESULT_FAILED)
        return None

    def _takeoff(self, now: float, altitude: float) -> int:
        """``Mode::do_user_takeoff_U_m`` in GUIDED
        (``ModeGuided::do_user_takeoff_start``)."""
        s = self.state
        height = self.home[2] - float(s.position[2])
        if (not self.armed or not self.landed or self.mode != GUIDED
                or not math.isfinite(altitude) or altitude <= height):
            return MAV_RESULT_FAILED
        self.submode = SUB_TAKEOFF
        self._takeoff_alt = float(self.home[2] - altitude)
        self._takeoff_complete = False
        self._yaw_mode, self._yaw_target = "hold", float(s.attitude[2])
        self._pos.reset(s, keep_velocity=False)
        return MAV_RESULT_ACCEPTED

    # -- set-points -----------------------------------------------------------
    def _guided_stop(self):
        """``ModeGuided::init`` (velaccel_control_start with zero targets):
        brake and hold."""
        self.submode = SUB_VELACCEL
        self._target_p = None
        self._target_v = np.zeros(3)
        self._target_a = np.zeros(3)
        self._yaw_mode = "hold"
        self._yaw_target = float(self.state.attitude[2])

    def handle_setpoint(self, now: float, m) -> bool:
        """A pymavlink SET_POSITION_TARGET_LOCAL_NED ``m``: for another
        system or component it is not ours (routing); else
        :meth:`setpoint`."""
        if not self._ours(m.target_system, m.target_component):
            return False
        return self.setpoint(now, int(m.coordinate_frame), int(m.type_mask),
                             (m.x, m.y, m.z), (m.vx, m.vy, m.vz),
                             (m.afx, m.afy, m.afz), m.yaw, m.yaw_rate)

    def setpoint(self, now: float, coordinate_frame: int, type_mask: int,
                 position, velocity, acceleration=(0.0, 0.0, 0.0),
                 yaw: float = 0.0, yaw_rate: float = 0.0) -> bool:
        """The set-point rules (GCS_MAVLINK_Copter::handle_message_set_
        position_target_local_ned); returns whether it set a GUIDED target
        (False: ignored outside GUIDED, or it stopped the vehicle)."""
        with self._lock:
            if self.mode != GUIDED:
                return False
            if coordinate_frame not in (MAV_FRAME_LOCAL_NED,
                                        MAV_FRAME_LOCAL_OFFSET_NED,
                                        MAV_FRAME_BODY_NED,
                                        MAV_FRAME_BODY_OFFSET_NED):
                self._guided_stop()
                return False
            mask = int(type_mask)
            pos_ignore = bool(mask & (IGNORE_X | IGNORE_Y | IGNORE_Z))
            vel_ignore = bool(mask & (IGNORE_VX | IGNORE_VY | IGNORE_VZ))
            acc_ignore = bool(mask & (IGNORE_AX | IGNORE_AY | IGNORE_AZ))
            yaw_ignore = bool(mask & IGNORE_YAW)
            rate_ignore = bool(mask & IGNORE_YAW_RATE)
            if mask & FORCE_SET and not acc_ignore:
                self._guided_stop()
                return False
            s = self.state
            heading = float(s.attitude[2])
            body = coordinate_frame in (MAV_FRAME_BODY_NED,
                                        MAV_FRAME_BODY_OFFSET_NED)
            R = _rz(heading) if body else np.eye(3)  # yaw only, z as is
            p = v = a = None
            if not pos_ignore:
                p = R @ np.array([float(x) for x in position])
                if coordinate_frame != MAV_FRAME_LOCAL_NED:
                    p = p + s.position
                if not np.all(np.isfinite(p)):
                    # (ArduPilot does not check positions; a NaN target
                    # would be undefined: stop instead.)
                    self._guided_stop()
                    return False
            if not vel_ignore:
                v = np.array([float(x) for x in velocity])
                if not (np.all(np.isfinite(v)) and np.all(np.abs(v)
                                                          <= 1000.0)):
                    self._guided_stop()
                    return False
                v = R @ v
            if not acc_ignore:
                a = R @ np.nan_to_num(np.array(
                    [float(x) for x in acceleration]))
            if not pos_ignore and not vel_ignore:
                submode = SUB_POSVELACCEL
            elif pos_ignore and not vel_ignore:
                submode = SUB_VELACCEL
            elif pos_ignore and vel_ignore and not acc_ignore:
                submode = SUB_ACCEL
            elif not pos_ignore and vel_ignore and acc_ignore:
                submode = SUB_POS
            else:
                self._guided_stop()
                return False
            if submode != self.submode or submode == SUB_POS:
                self._pos.reset(s)
            self.submode = submode
            self._target_p = p
            self._target_v = np.zeros(3) if v is None else v
            self._target_a = np.zeros(3) if a is None else a
            if submode == SUB_POSVELACCEL:
                self._pos.p_target = p.copy()
            self._update_time = now
            self._set_yaw(s, None if yaw_ignore else float(yaw),
                          None if rate_ignore else float(yaw_rate), body)
        return True

    def _set_yaw(self, s, yaw, rate, relative):
        """``ModeGuided::set_yaw_state``."""
        heading = float(s.attitude[2])
        if rate is not None and not math.isfinite(rate):
            rate = None
        if yaw is not None and math.isfinite(yaw):
            if relative:
                self._yaw_mode, self._yaw_rate = "angle", 0.0
                self._yaw_target = _wrap(heading + yaw)
            elif rate is not None:
                self._yaw_mode, self._yaw_target = "angle_rate", _wrap(yaw)
                self._yaw_rate = rate
            else:
                self._yaw_mode, self._yaw_target = "angle", _wrap(yaw)
        elif rate is not None:
            self._yaw_mode, self._yaw_rate = "rate", rate
        else:
            # (the default yaw, WP_YAW_BEHAVIOR, simplified: hold)
            if self._yaw_mode != "hold":
                self._yaw_mode, self._yaw_target = "hold", heading

    # -- the control step -----------------------------------------------------
    def update(self, state: VehicleState, now: float) -> np.ndarray:
        """Advances the logic to ``now`` with the newest estimate and
        returns the station's ``base_velocity_command`` (ν_B FLU, ω_z)."""
        with self._lock:
            dt = 0.0 if self._last_update is None else max(
                now - self._last_update, 0.0)
            self._last_update = now
            self.state = state
            self._radio(now)
            if not self.armed:
                self.landed = True
                self.desired = (np.zeros(3), 0.0)
                self._command_down = 0.0
                self._pos.reset(state)
                return DISARMED_COMMAND.copy()
            v, yaw_rate, ground = self._law(state, now, dt)
            self._ground_idle = ground
            if ground:
                self._pos.reset(state, keep_velocity=False)
                if self._yaw_mode == "hold":
                    self._yaw_target = float(state.attitude[2])
                self.desired = (np.zeros(3), 0.0)
                self._command_down = 0.0
            else:
                self.desired = (v, yaw_rate)
                self._command_down = float(v[2])
            self._land_detector(state, now)
            self._auto_disarm(now)
            if ground or not self.armed:
                return (GROUND_COMMAND if self.armed
                        else DISARMED_COMMAND).copy()
            heading = float(state.attitude[2])
            v_H = _rz(heading).T @ v
            return heading_ned_to_body_command(v_H, yaw_rate, state.attitude)

    def _radio(self, now: float):
        """The radio failsafe (``Copter::read_radio``,
        ``failsafe_radio_on_event``) with the SITL's receiver."""
        if self.rc_present:
            self._rc_seen = True
            self._rc_lost_since = None
            if self.failsafe_radio:
                self.failsafe_radio = False
                self._say(MAV_SEVERITY_WARNING, "Radio Failsafe Cleared")
            return
        if self._rc_lost_since is None:
            self._rc_lost_since = now
        action = int(self.params["FS_THR_ENABLE"])
        if (self.failsafe_radio or action == 0
                or now - self._rc_lost_since < FS_RADIO_TIMEOUT
                or not (self.armed or self._rc_seen)):
            return
        self.failsafe_radio = True
        if not self.armed:
            return
        if self.landed:
            self._say(MAV_SEVERITY_WARNING, "Radio Failsafe - Disarming")
            self._disarm()
            return
        if self.mode == GUIDED and int(self.params["FS_OPTIONS"]) & 4:
            self._say(MAV_SEVERITY_WARNING,
                      "Radio Failsafe - Continuing Guided Mode")
            return
        if self.mode == LAND:
            self._say(MAV_SEVERITY_WARNING,
                      "Radio Failsafe - Continuing Landing")
            return
        self._say(MAV_SEVERITY_WARNING, "Radio Failsafe")
        # FS_THR_ENABLE: 1 RTL, 2 continue in AUTO (→ RTL here), 3 LAND,
        # 4 SmartRTL→RTL, 5 SmartRTL→LAND, 6 DO_LAND_START→RTL, 7 BRAKE→LAND.
        self._change_mode(now, LAND if action in (3, 5, 7) else RTL)

    def _land_detector(self, s: VehicleState, now: float):
        """``Copter::update_land_detector``: landed after the motors have
        been at their lower limit (commanded down, not following) with the
        descent under LAND_DETECTOR_VEL_Z_MAX for 1 s. Cleared by a
        take-off."""
        if self.landed:
            self._lower_limit_since = None
            return
        demand = self._command_down
        vz = float(s.velocity[2])
        lower = (demand > LOWER_LIMIT_DEMAND
                 and vz < LOWER_LIMIT_FRACTION * demand
                 and abs(vz) < LAND_DETECTOR_VEL_Z_MAX)
        if not lower:
            self._lower_limit_since = None
            return
        if self._lower_limit_since is None:
            self._lower_limit_since = now
        if now - self._lower_limit_since >= LAND_DETECTOR_TRIGGER:
            self.landed = True
            self._lower_limit_since = None
            self._pos.reset(s, keep_velocity=False)

    def _auto_disarm(self, now: float):
        """LAND (``ModeLand::gps_run``) and RTL's landing
        (``ModeRTL::land_run``) disarm when landed at ground idle; else
        ``Copter::auto_disarm_check``: armed, landed, at ground idle and
        with the throttle at zero for DISARM_DELAY s."""
        if (self.armed and self.landed and self._ground_idle
                and (self.mode == LAND or (self.mode == RTL
                                           and self._rtl_phase == "land"))):
            self._disarm()
            return
        delay = self.params["DISARM_DELAY"]
        if (not self.armed or delay <= 0 or not self.landed
                or not self._ground_idle or not self.throttle_zero):
            self._disarm_timer = None
            return
        if self._disarm_timer is None:
            self._disarm_timer = now
        elif now - self._disarm_timer >= delay:
            self._disarm()

    def _yaw_law(self, s: VehicleState, dt: float) -> float:
        heading = float(s.attitude[2])
        if self._yaw_mode == "rate":
            return self._yaw_rate
        if self._yaw_mode == "angle_rate":
            self._yaw_target = _wrap(self._yaw_target + self._yaw_rate * dt)
            feedforward = self._yaw_rate
        else:
            feedforward = 0.0
        correction = min(max(YAW_P * _wrap(self._yaw_target - heading),
                             -YAW_SLEW), YAW_SLEW)
        return feedforward + correction

    def _accels(self, ne: float = None) -> tuple:
        return ((self.params["WPNAV_ACCEL"] * 0.01 if ne is None else ne),
                self.params["WPNAV_ACCEL_Z"] * 0.01)

    def _law(self, s: VehicleState, now: float, dt: float) -> tuple:
        """(desired NED velocity, yaw rate, ground handling) of the mode."""
        accel_ne, accel_d = self._accels()
        mode = self.mode
        if mode == GUIDED:
            return self._guided_law(s, now, dt, accel_ne, accel_d)
        if self.landed:
            # Mode::make_safe_ground_handling: the pilot's zero throttle
            # never lifts off; LAND, RTL and BRAKE stay on the ground.
            return np.zeros(3), 0.0, True
        yaw_rate = self._yaw_law(s, dt)
        if mode in (LOITER, ALT_HOLD):
            v_in = np.array([0.0, 0.0, -self._pilot_climb_rate()])
            v = self._pos.step(s, dt, v_in, accel_ne, accel_d,
                               correct_ne=mode == LOITER)
            return v, yaw_rate, False
        if mode == STABILIZE:
            down = (STABILIZE_ZERO_THROTTLE_DESCENT if self.throttle_zero
                    else 0.0)
            return np.array([0.0, 0.0, down]), yaw_rate, False
        if mode == BRAKE:
            v = self._pos.step(s, dt, np.zeros(3), BRAKE_MODE_DECEL, accel_d)
            return v, yaw_rate, False
        if mode == LAND:
            return self._land_law(s, dt, accel_ne, accel_d), yaw_rate, False
        if mode == RTL:
            return self._rtl_law(s, now, dt, accel_ne, accel_d), yaw_rate, \
                False
        return np.zeros(3), 0.0, True

    def _land_descent(self, s: VehicleState, dt: float) -> float:
        """``Mode::land_run_vertical_control``: the descent rate [m/s, NED
        positive down]."""
        land_speed = abs(self.params["LAND_SPEED"]) * 0.01
        high = self.params["LAND_SPEED_HIGH"] * 0.01
        max_descent = high if high > 0 else (
            self.params["WPNAV_SPEED_DN"] * 0.01)
        max_descent = max(max_descent, land_speed)
        low = max(self.params["LAND_ALT_LOW"], 100.0) * 0.01
        height = self.home[2] - float(s.position[2])
        climb = sqrt_controller(low - height, POS_P,
                                self.params["WPNAV_ACCEL_Z"] * 0.01, dt)
        climb = min(max(climb, -max_descent), -land_speed)
        return -climb

    def _land_law(self, s, dt, accel_ne, accel_d) -> np.ndarray:
        v_in = np.array([0.0, 0.0, self._land_descent(s, dt)])
        return self._pos.step(s, dt, v_in, accel_ne, accel_d)

    def _rtl_law(self, s, now, dt, accel_ne, accel_d) -> np.ndarray:
        """``ModeRTL``: climb to RTL_ALT (or higher by RTL_CLIMB_MIN), fly
        home at RTL_SPEED, loiter RTL_LOIT_TIME, land (RTL_ALT_FINAL 0)."""
        speed = (self.params["RTL_SPEED"] or self.params["WPNAV_SPEED"]) \
            * 0.01
        target_z = self.home[2] - self._rtl_alt
        pt = self._pos.p_target
        phase = self._rtl_phase
        if phase == "climb":
            climb = sqrt_controller(pt[2] - target_z, POS_P, accel_d, dt)
            climb = min(max(climb, 0.0), self.params["WPNAV_SPEED_UP"] * 0.01)
            v_in = np.array([0.0, 0.0, -climb])
            if float(s.position[2]) < target_z + 0.1:
                self._rtl_phase = "return"
        elif phase == "return":
            error = self.home[:2] - pt[:2]
            distance = float(np.linalg.norm(error))
            approach = min(sqrt_controller(distance, POS_P, accel_ne, dt),
                           speed)
            v_xy = error / distance * approach if distance > 1e-9 else \
                np.zeros(2)
            v_z = min(max(target_z - pt[2], -1.0), 1.0) * POS_P
            v_in = np.array([v_xy[0], v_xy[1], v_z])
            if np.linalg.norm(self.home[:2] - s.position[:2]) < 0.2:
                self._rtl_phase, self._rtl_since = "loiter", now
        elif phase == "loiter":
            v_in = np.zeros(3)
            if now - self._rtl_since >= self.params["RTL_LOIT_TIME"] * 1e-3:
                self._rtl_phase = "land"
        else:
            v_in = np.array([0.0, 0.0, self._land_descent(s, dt)])
        return self._pos.step(s, dt, v_in, accel_ne, accel_d)

    def _guided_law(self, s, now, dt, accel_ne, accel_d) -> tuple:
        submode = self.submode
        if submode == SUB_TAKEOFF:
            if self.landed and (self._armed_time is None
                                or now - self._armed_time < ARMING_DELAY):
                # ap.in_arming_delay: the motors do not spin yet.
                return np.zeros(3), 0.0, True
            up = self.params["WPNAV_SPEED_UP"] * 0.01
            pt = self._pos.p_target
            climb = min(max(sqrt_controller(pt[2] - self._takeoff_alt,
                                            POS_P, accel_d, dt), -up), up)
            v = self._pos.step(s, dt, np.array([0.0, 0.0, -climb]),
                               accel_ne, accel_d)
            if self.landed and (float(s.velocity[2]) < -0.1 * up
                                or self.home[2] - float(s.position[2])
                                > 0.1):
                self.landed = False   # _AutoTakeoff::run: lifted off
            stop = 0.5 * (0.1 * up) ** 2 / max(accel_d, 1e-6)
            if (not self._takeoff_complete
                    and self._pos.p_target[2] <= self._takeoff_alt + stop
                    and -self._pos.v_desired[2] < 0.1 * up):
                self._takeoff_complete = True
            return v, self._yaw_law(s, dt), False
        if self.landed:
            # ModeGuided::*_control_run: is_disarmed_or_landed → ground
            # handling (a velocity up never lifts off in GUIDED).
            return np.zeros(3), 0.0, True
        timeout = max(self.params["GUID_TIMEOUT"], 0.1)
        if (submode in (SUB_VELACCEL, SUB_POSVELACCEL, SUB_ACCEL)
                and now - self._update_time > timeout):
            # GUID_TIMEOUT: zero velocity and acceleration, yaw rate → hold.
            self._target_v = np.zeros(3)
            self._target_a = np.zeros(3)
            if self._yaw_mode in ("rate", "angle_rate"):
                self._yaw_mode = "hold"
                self._yaw_target = float(s.attitude[2])
        yaw_rate = self._yaw_law(s, dt)
        if submode == SUB_POS:
            error = self._target_p - self._pos.p_target
            speed = self.params["WPNAV_SPEED"] * 0.01
            distance = float(np.linalg.norm(error[:2]))
            approach = min(sqrt_controller(distance, POS_P, accel_ne, dt),
                           speed)
            v_xy = error[:2] / distance * approach if distance > 1e-9 else \
                np.zeros(2)
            v_z = sqrt_controller(error[2], POS_P, accel_d, dt)
            v_z = min(max(v_z, -self.params["WPNAV_SPEED_UP"] * 0.01),
                      self.params["WPNAV_SPEED_DN"] * 0.01)
            v_in = np.array([v_xy[0], v_xy[1], v_z])
        else:
            self._target_v = self._target_v + self._target_a * dt
            v_in = self._target_v
        v = self._pos.step(s, dt, v_in, accel_ne, accel_d)
        return v, yaw_rate, False
