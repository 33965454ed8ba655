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
  position; disarms on touchdown. The land detector is ArduCopter's
  (``Copter::update_land_detector``, :mod:`uam_drake.sitl.land_detector`):
  the station's collective thrust at its floor with a descent demanded,
  the vehicle still (vertical speed under 1 m/s, filtered acceleration
  under 1 m/s², tilt under 30°), for 1 s; never the height. Armed on the ground with the throttle at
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

The parts: the tables (:mod:`.ardupilot_tables`), the mode and arming
machine (:mod:`.ardupilot_modes`), the flight laws (:mod:`.ardupilot_laws`);
this module assembles :class:`ArduCopterCommander` and re-exports their
names and the PX4 constants it shares.
"""

import math
import threading

import numpy as np

from uam_drake.hardware.frames import heading_ned_to_body_command  # noqa: F401
from uam_drake.sitl.ardupilot_laws import (  # noqa: F401
    ArduCopterFlightLaws, _PositionController, sqrt_controller)
from uam_drake.sitl.ardupilot_modes import ArduCopterModeMachine
from uam_drake.sitl.land_detector import ArduCopterLandDetector
from uam_drake.sitl.ardupilot_tables import *  # noqa: F401,F403 (re-exported)
from uam_drake.sitl.ardupilot_tables import _INT_RANGES  # noqa: F401
from uam_drake.sitl.ardupilot_tables import (
    FLIGHT_SW_VERSION, GUIDED, HOME, LAND, MAVLINK_MSG_ID_SET_MODE,
    MAV_AUTOPILOT_ARDUPILOTMEGA, MODES, PARAM_DEFS, POSITION_CONTROLLED, RTL,
    STABILIZE, SUB_TAKEOFF, SUB_VELACCEL, mode_name, param_cast)
from uam_drake.sitl.commander import (  # noqa: F401
    NO_ACK, ParameterStore, StatusTextQueue, VehicleState)
# The shared pieces of the PX4 personality: the state, the station's
# ground commands, the MAVLink constants and the small helpers.
from uam_drake.sitl.px4_tables import (  # noqa: F401 (re-exported)
    DISARMED_COMMAND, GROUND_COMMAND, FORCE_ARM_MAGIC,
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
    MAV_TYPE_QUADROTOR)
from uam_drake.sitl.px4_laws import _clip_norm, _rz, _wrap  # noqa: F401


class ArduCopterCommander(ArduCopterModeMachine, ArduCopterFlightLaws,
                          ParameterStore, StatusTextQueue):
    """The ArduCopter flight logic (see the module docstring). Thread-safe
    like :class:`uam_drake.sitl.px4.Px4Commander`.

    Attributes: ``armed``, ``mode`` (mode number), ``landed``
    (``ap.land_complete``), ``submode`` (GUIDED's), ``failsafe_radio``,
    ``params`` (dict name → value; types in :data:`PARAM_DEFS`),
    ``state``, ``desired`` ((v NED, yaw rate) of the last update),
    ``home`` (NED position of home, set at arming).
    """

    # The Commander interface (uam_drake/sitl/commander.py).
    autopilot = "ardupilot"
    PARAMETERS = PARAM_DEFS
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
        self._detector = ArduCopterLandDetector()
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
    def _param_receive(self, name, wire_value: float, param_type: int):
        """GCS_MAVLINK::handle_param_set: a NaN/inf value is ignored without
        a reply (None); the type sent is not checked; the value is cast to
        the parameter's type (:func:`param_cast`). (An unknown name gets no
        reply either; there is no _HASH_CHECK: a PX4 feature.)"""
        return param_cast(PARAM_DEFS[name][0], wire_value)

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
