"""The PX4 personality: a commander with PX4's rules, rule by rule from PX4's
source (``src/modules/commander``, ``src/modules/land_detector``,
``src/modules/mavlink``; the table with file, function and test of each
rule is docs/sitl_px4.md), and the velocity laws of the automatic modes in
the autopilot's own frames (local NED, body FRD). Pure logic with an
explicit clock, so it is tested without a network or a simulator;
:mod:`uam_drake.sitl.vehicle` puts it behind MAVLink and in front of the
simulated station (the interface: :class:`uam_drake.sitl.commander.Commander`).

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
run; acceleration set-points count as offboard signal but are not flown.
The land detector is PX4's (:mod:`uam_drake.sitl.land_detector`), on the
station's delivered thrust, its velocity and body rates. While disarmed
the rotors idle: the station is commanded a descent its velocity loop
meets with its least thrust; armed, landed or in ground contact after a
take-off, anything but a climb is replaced by the armed idle (PX4's
mc_pos_control: no thrust before the take-off and in ground contact).

Frames: the station's command is ``base_velocity_command`` = (ν_x, ν_y,
ν_z) in B (FLU) and ω_z; a desired NED velocity and yaw rate are turned
into it through the heading frame with
:func:`uam_drake.hardware.frames.heading_ned_to_body_command`, the one
conversion of the project.

The parts: the tables (:mod:`.px4_tables`), the mode and arming machine
(:mod:`.px4_modes`), the flight laws (:mod:`.px4_laws`); this module
assembles :class:`Px4Commander` and re-exports their names.
"""

import math
import struct
import threading
import zlib

import numpy as np

# The parts, re-exported: this module is the personality's public face.
from uam_drake.sitl.commander import (  # noqa: F401
    NO_ACK, ParameterStore, StatusTextQueue, VehicleState)
from uam_drake.sitl.land_detector import Px4LandDetector
from uam_drake.sitl.px4_laws import (  # noqa: F401
    Px4FlightLaws, _clip_norm, _finite, _rz, _Setpoint, _wrap)
from uam_drake.sitl.px4_modes import Px4ModeMachine
from uam_drake.sitl.px4_tables import *  # noqa: F401,F403
from uam_drake.sitl.px4_tables import (
    DEFAULT_PARAMS, FIRMWARE_VERSION, HEARTBEAT_TIMEOUT, INT,
    MAV_AUTOPILOT_PX4, MAV_LANDED_STATE_IN_AIR, MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_TAKEOFF, MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED, MAV_RESULT_FAILED, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL,
    MAV_STATE_FLIGHT_TERMINATION, MAV_STATE_STANDBY, NAV_AUTO_LAND,
    NAV_AUTO_LOITER, NAV_AUTO_TAKEOFF, NAV_TERMINATION, NAV_TO_CUSTOM,
    PARAM_DEFINITIONS, PX4_CAPABILITIES, SENSOR_ACCEL, SENSOR_AHRS,
    SENSOR_ATTITUDE, SENSOR_BARO, SENSOR_BATTERY, SENSOR_GPS, SENSOR_GYRO,
    SENSOR_MAG, SENSOR_MOTORS, SENSOR_XY_POSITION, SYS_STATUS_PREARM_CHECK,
    int_to_wire, nav_state_base_mode, px4_custom_mode, px4_mode_name,
    wire_to_int)


class Px4Commander(Px4ModeMachine, Px4FlightLaws, ParameterStore,
                   StatusTextQueue):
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
    PARAMETERS = PARAM_DEFINITIONS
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
        self._detector = Px4LandDetector()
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

    def _param_wire(self, name) -> float:
        """The PARAM_VALUE float field: an INT32 byte-copied into it."""
        value = self.params[name]
        if PARAM_DEFINITIONS[name][0] == INT:
            return int_to_wire(value)
        return float(value)

    def _param_receive(self, name, wire_value: float, param_type: int):
        """mavlink_parameters.cpp PARAM_SET: the type must match the
        parameter's (INT32 / REAL32), else rejected (None; PX4: PX4_ERR
        only); INT32 byte-copied from the float field."""
        kind = PARAM_DEFINITIONS[name][0]
        if param_type != kind:
            return None
        if kind == INT:
            return wire_to_int(wire_value)
        return float(np.float32(wire_value))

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
