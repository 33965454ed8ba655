"""The ArduCopter personality of the SITL (uam_drake.sitl.ardupilot): each
rule of docs/sitl_ardupilot.md on the commander's own clock, over an ideal
kinematic plant (the station's closed velocity loop, the ground at z = 0)."""

import math

import numpy as np
import pytest
from pymavlink import mavutil

from uam_drake.hardware import frames
from uam_drake.sitl import ardupilot as ap
from uam_drake.sitl.ardupilot import ArduCopterCommander, VehicleState
from uam_drake.sitl.land_detector import AP_ACCEL_CUTOFF, AP_TRIGGER

from test_sitl import kinematic_thrust, thrust_fields

CUSTOM = ap.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
VEL_YAWRATE = 1479        # vx, vy, vz and yaw rate (what deploy sends)
POS_ONLY = 0b110111111000  # x, y, z
VEL_YAW = 2503             # vx, vy, vz and yaw
ARM = 400
TAKEOFF = 22


class Plant:
    """Integrates the commander's desired NED velocity and yaw rate at
    ``dt`` on the commander's clock (ground at z = 0: stopped on it)."""

    def __init__(self, commander, dt=0.01, p=(0.0, 0.0, 0.0), yaw=0.0):
        self.c = commander
        self.dt = dt
        self.t = 0.0
        self.p = np.array(p, float)
        self.v = np.zeros(3)
        self.yaw = float(yaw)
        self.update()

    def state(self):
        # Resting on the ground (not climbing): the velocity loop's floor
        # thrust, else hover (the land detector reads the thrust).
        resting = self.p[2] >= 0.0 and self.v[2] >= 0.0
        return VehicleState(self.t, self.p.copy(), self.v.copy(),
                            np.array([0.0, 0.0, self.yaw]), np.zeros(3),
                            **thrust_fields(kinematic_thrust(resting)))

    def update(self):
        return self.c.update(self.state(), self.t)

    def run(self, seconds, each=None):
        end = self.t + seconds - 1e-9
        while self.t < end:
            if each is not None:
                each(self)
            desired, rate = self.c.desired
            flying = self.c.armed and not self.c._ground_idle
            self.v = desired.copy() if flying else np.zeros(3)
            self.t += self.dt
            self.p = self.p + self.v * self.dt
            if self.p[2] >= 0.0:
                self.p[2] = 0.0
                self.v[2] = min(self.v[2], 0.0)
            self.yaw = ap._wrap(self.yaw + (rate if flying else 0.0)
                                * self.dt)
            self.update()
        return self

    def setpoint(self, v=(0.0, 0.0, 0.0), frame=ap.MAV_FRAME_BODY_NED,
                 mask=VEL_YAWRATE, p=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0):
        return self.c.setpoint(self.t, frame, mask, p, v, (0.0, 0.0, 0.0),
                               yaw, yaw_rate)


def texts(c):
    return [text for _, text in c.pop_messages()]


def airborne(height=2.0, yaw=0.0, **params):
    """A commander in GUIDED, armed, taken off to ``height`` and holding
    at heading ``yaw``, over its plant."""
    c = ArduCopterCommander(params)
    plant = Plant(c, yaw=yaw)
    assert c.set_mode(plant.t, CUSTOM, ap.GUIDED) == ap.MAV_RESULT_ACCEPTED
    assert c.arm(plant.t, True) == ap.MAV_RESULT_ACCEPTED
    assert c.handle_command(plant.t, TAKEOFF, [0] * 6 + [height]) == 0
    plant.run(ap.ARMING_DELAY + height / 2.5 + 6.0)
    assert not c.landed and plant.p[2] == pytest.approx(-height, abs=0.05)
    c.pop_messages()
    return c, plant


# ----------------------------------------------------------------------------
# HEARTBEAT and modes.

def test_heartbeat_fields():
    c = ArduCopterCommander()
    plant = Plant(c)
    assert c.mav_autopilot == 3                   # ARDUPILOTMEGA
    assert (c.custom_mode, c.mode_name) == (0, "STABILIZE")   # INITIAL_MODE
    assert c.base_mode == 0x51                    # STABILIZE, disarmed
    assert c.system_status == ap.MAV_STATE_STANDBY
    c.set_mode(plant.t, CUSTOM, ap.GUIDED)
    assert (c.custom_mode, c.base_mode) == (4, 0x59)   # + GUIDED_ENABLED
    c.arm(plant.t, True)
    assert c.base_mode == 0xD9                    # + SAFETY_ARMED
    assert c.system_status == ap.MAV_STATE_STANDBY   # landed
    c.handle_command(plant.t, TAKEOFF, [0] * 6 + [1.0])
    plant.run(3.0)
    assert c.system_status == ap.MAV_STATE_ACTIVE
    # The mode numbers are pymavlink's ArduCopter mapping.
    mapping = mavutil.mode_mapping_acm
    for number in (ap.STABILIZE, ap.ALT_HOLD, ap.GUIDED, ap.LOITER, ap.RTL,
                   ap.LAND, ap.BRAKE):
        assert mapping[number] == ap.mode_name(number)
    assert (ap.GUIDED, ap.LOITER, ap.RTL, ap.LAND, ap.BRAKE) == (
        4, 5, 6, 9, 17)


def test_mode_change_results():
    c = ArduCopterCommander()
    Plant(c)
    # No custom-mode flag: DENIED; GUIDED disarmed: ACCEPTED.
    assert c.set_mode(0.0, 0, ap.GUIDED) == ap.MAV_RESULT_DENIED
    assert c.set_mode(0.0, CUSTOM, ap.GUIDED) == ap.MAV_RESULT_ACCEPTED
    assert c.mode_name == "GUIDED"
    # The same mode again: ACCEPTED.
    assert c.set_mode(0.0, CUSTOM, ap.GUIDED) == ap.MAV_RESULT_ACCEPTED
    # A mode this SITL does not fly: FAILED, "No such mode".
    c.pop_messages()
    assert c.set_mode(0.0, CUSTOM, ap.AUTO) == ap.MAV_RESULT_FAILED
    assert c.pop_messages() == [(ap.MAV_SEVERITY_WARNING, "No such mode 3")]
    assert c.mode_name == "GUIDED"
    # DO_SET_MODE: param1 base mode, param2 the mode number.
    assert c.handle_command(0.0, 176, [1, ap.LAND, 0, 0, 0, 0, 0]) == 0
    assert c.mode_name == "LAND"
    # NAV_LAND / NAV_RETURN_TO_LAUNCH / NAV_LOITER_UNLIM change the mode.
    assert c.handle_command(0.0, 17, [0] * 7) == 0 and c.mode == ap.LOITER
    assert c.handle_command(0.0, 20, [0] * 7) == 0 and c.mode == ap.RTL
    assert c.handle_command(0.0, 21, [0] * 7) == 0 and c.mode == ap.LAND
    assert c.handle_command(0.0, 31010, [0] * 7) is None  # unsupported


# ----------------------------------------------------------------------------
# Arming.

def test_arming_refusals_and_force():
    c = ArduCopterCommander()
    Plant(c)
    for mode in (ap.LAND, ap.RTL, ap.BRAKE):
        c.set_mode(0.0, CUSTOM, mode)
        c.pop_messages()
        assert c.handle_command(0.0, ARM, [1] + [0] * 6) == (
            ap.MAV_RESULT_FAILED)
        assert c.pop_messages() == [(
            ap.MAV_SEVERITY_CRITICAL,
            f"Arm: {ap.mode_name(mode)} mode not armable")]
        assert not c.armed
    # Forced arming (2989 or 21196) skips the checks.
    assert c.handle_command(0.0, ARM, [1, 2989, 0, 0, 0, 0, 0]) == 0
    assert c.armed and "Arming motors" in texts(c)
    assert c.handle_command(0.0, ARM, [0] + [0] * 6) == 0   # landed
    assert not c.armed and "Disarming motors" in texts(c)
    assert c.handle_command(0.0, ARM, [1, 21196, 0, 0, 0, 0, 0]) == 0
    assert c.armed
    # Already armed: ACCEPTED; param1 neither 0 nor 1: UNSUPPORTED.
    assert c.handle_command(0.0, ARM, [1] + [0] * 6) == 0
    assert c.handle_command(0.0, ARM, [2] + [0] * 6) == (
        ap.MAV_RESULT_UNSUPPORTED)
    # GUIDED, STABILIZE, LOITER, ALT_HOLD are armable.
    for mode in (ap.GUIDED, ap.STABILIZE, ap.LOITER, ap.ALT_HOLD):
        c2 = ArduCopterCommander()
        c2.set_mode(0.0, CUSTOM, mode)
        assert c2.arm(0.0, True) == ap.MAV_RESULT_ACCEPTED


def test_arming_without_rc():
    # SIM_RC_FAIL 1: no receiver. With FS_THR_ENABLE on: "RC not found".
    c = ArduCopterCommander({"SIM_RC_FAIL": 1})
    plant = Plant(c)
    c.set_mode(0.0, CUSTOM, ap.GUIDED)
    assert c.arm(0.0, True) == ap.MAV_RESULT_FAILED
    assert c.pop_messages() == [(ap.MAV_SEVERITY_CRITICAL,
                                 "Arm: RC not found")]
    plant.run(1.0)
    assert not c.failsafe_radio     # never seen, disarmed: no failsafe
    # FS_THR_ENABLE 0 or ARMING_CHECK 0: it arms.
    assert c.set_param("FS_THR_ENABLE", 0)
    assert c.arm(plant.t, True) == ap.MAV_RESULT_ACCEPTED
    c2 = ArduCopterCommander({"SIM_RC_FAIL": 1, "ARMING_CHECK": 0})
    assert c2.arm(0.0, True) == ap.MAV_RESULT_ACCEPTED


def test_disarm_in_the_air_refused_unless_forced():
    c, plant = airborne(1.5)
    assert c.handle_command(plant.t, ARM, [0] + [0] * 6) == (
        ap.MAV_RESULT_FAILED)
    assert c.armed
    assert c.handle_command(plant.t, ARM, [0, 2989, 0, 0, 0, 0, 0]) == (
        ap.MAV_RESULT_FAILED)          # 2989 forces arming only
    assert c.handle_command(plant.t, ARM, [0, 21196, 0, 0, 0, 0, 0]) == 0
    assert not c.armed


# ----------------------------------------------------------------------------
# GUIDED take-off.

def test_takeoff_rules():
    c = ArduCopterCommander()
    plant = Plant(c)
    args = [0] * 6 + [8.0]
    assert c.handle_command(0.0, TAKEOFF, args) == ap.MAV_RESULT_FAILED
    c.set_mode(0.0, CUSTOM, ap.LOITER)
    c.arm(0.0, True)
    # Armed, but LOITER (no GUIDED take-off here): FAILED.
    assert c.handle_command(0.0, TAKEOFF, args) == ap.MAV_RESULT_FAILED
    c.set_mode(0.0, CUSTOM, ap.GUIDED)
    # Not above the current altitude: FAILED; COMMAND_INT in another frame
    # than GLOBAL_RELATIVE_ALT: DENIED.
    assert c.handle_command(0.0, TAKEOFF, [0] * 6 + [0.0]) == (
        ap.MAV_RESULT_FAILED)
    assert c.handle_command(0.0, TAKEOFF, args, frame=1) == (
        ap.MAV_RESULT_DENIED)
    assert c.handle_command(0.0, TAKEOFF, args, frame=3) == (
        ap.MAV_RESULT_ACCEPTED)
    assert c.landed_state == ap.MAV_LANDED_STATE_ON_GROUND
    # The arming delay: the motors do not spin for 2 s after arming.
    plant.run(ap.ARMING_DELAY - 0.05)
    assert plant.p[2] == 0.0 and c.landed
    plant.run(0.6)
    assert not c.landed
    assert c.landed_state == ap.MAV_LANDED_STATE_TAKEOFF
    climb = []
    plant.run(9.0, each=lambda p: climb.append(-p.v[2]))
    # (accelerating at WPNAV_ACCEL_Z to WPNAV_SPEED_UP)
    # (the P correction to the position target on top: a few cm/s)
    assert max(climb) == pytest.approx(2.5, abs=0.05)
    assert plant.p[2] == pytest.approx(-8.0, abs=0.02)
    assert c.landed_state == ap.MAV_LANDED_STATE_IN_AIR   # complete
    assert c.submode == ap.SUB_TAKEOFF                    # and holding
    plant.run(2.0)
    assert plant.p[2] == pytest.approx(-8.0, abs=0.02)
    # Flying: no take-off again.
    assert c.handle_command(plant.t, TAKEOFF, [0] * 6 + [10.0]) == (
        ap.MAV_RESULT_FAILED)


def test_setpoint_during_takeoff_abandons_climb():
    c = ArduCopterCommander()
    plant = Plant(c)
    c.set_mode(0.0, CUSTOM, ap.GUIDED)
    c.arm(0.0, True)
    c.handle_command(0.0, TAKEOFF, [0] * 6 + [5.0])
    plant.run(ap.ARMING_DELAY + 1.0)
    assert -plant.p[2] > 0.5 and c.submode == ap.SUB_TAKEOFF
    assert plant.setpoint((0.0, 0.0, 0.0))          # hover, please
    assert c.submode == ap.SUB_VELACCEL
    z = plant.p[2]
    plant.run(2.0, each=lambda p: p.setpoint((0.0, 0.0, 0.0)))
    # It braked (at WPNAV_ACCEL_Z) and stopped well short of 5 m.
    assert abs(plant.v[2]) < 0.05
    assert -plant.p[2] < 2.0 and plant.p[2] < z


def test_velocity_up_on_the_ground_does_not_take_off():
    c = ArduCopterCommander()
    plant = Plant(c)
    c.set_mode(0.0, CUSTOM, ap.GUIDED)
    c.arm(0.0, True)
    plant.run(3.0, each=lambda p: p.setpoint((0.0, 0.0, -1.0)))
    assert c.landed and plant.p[2] == 0.0
    np.testing.assert_array_equal(plant.update(), ap.GROUND_COMMAND)


# ----------------------------------------------------------------------------
# SET_POSITION_TARGET_LOCAL_NED.

def test_setpoints_ignored_outside_guided():
    c, plant = airborne()
    c.set_mode(plant.t, CUSTOM, ap.BRAKE)
    assert not plant.setpoint((1.0, 0.0, 0.0))
    plant.run(1.0)
    assert np.linalg.norm(plant.v) < 1e-3


def test_setpoint_frames():
    c, plant = airborne(yaw=math.radians(90.0))    # facing east
    # BODY_NED: x, y rotated by the yaw only (forward = east), z as is.
    assert plant.setpoint((1.0, 0.0, -0.5), ap.MAV_FRAME_BODY_NED)
    np.testing.assert_allclose(c._target_v, [0.0, 1.0, -0.5], atol=1e-12)
    assert plant.setpoint((1.0, 0.0, 0.0), ap.MAV_FRAME_BODY_OFFSET_NED)
    np.testing.assert_allclose(c._target_v, [0.0, 1.0, 0.0], atol=1e-12)
    # LOCAL_NED and LOCAL_OFFSET_NED velocities are not rotated.
    for frame in (ap.MAV_FRAME_LOCAL_NED, ap.MAV_FRAME_LOCAL_OFFSET_NED):
        assert plant.setpoint((1.0, 0.0, 0.0), frame)
        np.testing.assert_allclose(c._target_v, [1.0, 0.0, 0.0])
    # Positions: LOCAL_NED absolute, LOCAL_OFFSET_NED added to the current
    # position, the body frames rotated and added.
    here = plant.p.copy()
    assert plant.setpoint(p=(1.0, 2.0, -3.0), mask=POS_ONLY,
                          frame=ap.MAV_FRAME_LOCAL_NED)
    assert c.submode == ap.SUB_POS
    np.testing.assert_allclose(c._target_p, [1.0, 2.0, -3.0])
    assert plant.setpoint(p=(1.0, 2.0, -0.5), mask=POS_ONLY,
                          frame=ap.MAV_FRAME_LOCAL_OFFSET_NED)
    np.testing.assert_allclose(c._target_p, here + [1.0, 2.0, -0.5])
    for frame in (ap.MAV_FRAME_BODY_NED, ap.MAV_FRAME_BODY_OFFSET_NED):
        assert plant.setpoint(p=(1.0, 0.0, -0.5), mask=POS_ONLY, frame=frame)
        np.testing.assert_allclose(c._target_p, here + [0.0, 1.0, -0.5],
                                   atol=1e-12)
    # The position set-point is flown to and held.
    plant.run(6.0)
    np.testing.assert_allclose(plant.p, here + [0.0, 1.0, -0.5], atol=0.03)
    # Yaw is relative to the heading in the body frames, absolute else.
    plant.setpoint(frame=ap.MAV_FRAME_BODY_NED, mask=VEL_YAW,
                   yaw=math.radians(30.0))
    assert c._yaw_target == pytest.approx(math.radians(120.0), abs=1e-3)
    plant.setpoint(frame=ap.MAV_FRAME_LOCAL_NED, mask=VEL_YAW,
                   yaw=math.radians(30.0))
    assert c._yaw_target == pytest.approx(math.radians(30.0))
    plant.run(4.0)
    assert plant.yaw == pytest.approx(math.radians(30.0), abs=0.02)


def test_body_frame_velocity_flown():
    """A body-frame velocity and yaw rate as deploy sends them: the
    station command is the frames module's inverse of the set-point, and
    the vehicle flies it along its heading."""
    c, plant = airborne(yaw=math.radians(90.0))
    plant.run(2.0, each=lambda p: p.setpoint((1.0, 0.0, -0.2),
                                             yaw_rate=0.0))
    np.testing.assert_allclose(plant.v, [0.0, 1.0, -0.2], atol=5e-3)
    rpy = np.array([0.05, -0.1, math.radians(90.0)])
    state = VehicleState(plant.t, plant.p, plant.v, rpy, np.zeros(3))
    command = c.update(state, plant.t)
    v_H = ap._rz(rpy[2]).T @ c.desired[0]
    np.testing.assert_allclose(frames.body_command_to_heading_ned(
        command, rpy), [*v_H, c.desired[1]], atol=1e-9)


def test_invalid_setpoints_stop_and_hold():
    cases = [
        dict(frame=12),                                # BODY_FRD
        dict(frame=20),                                # LOCAL_FRD
        dict(v=(math.nan, 0.0, 0.0)),                  # insane velocity
        dict(v=(1001.0, 0.0, 0.0)),
        dict(mask=0b110111111111),                     # nothing set
        dict(mask=0b110000111000),                     # position + accel
        dict(mask=0b111000111111),                     # force set + accel
    ]
    for case in cases:
        c, plant = airborne()
        plant.run(1.5, each=lambda p: p.setpoint((1.0, 0.0, 0.0)))
        assert plant.v[0] == pytest.approx(1.0, abs=0.02)
        args = dict(v=(1.0, 0.0, 0.0))
        args.update(case)
        assert not plant.setpoint(**args), case
        assert c.mode_name == "GUIDED"
        np.testing.assert_array_equal(c._target_v, np.zeros(3))
        plant.run(1.0)
        x_stop = plant.p[0]
        plant.run(1.5)
        assert np.linalg.norm(plant.v) < 0.02, case
        assert plant.p[0] == pytest.approx(x_stop, abs=0.05), case


def test_type_mask_groups():
    c, plant = airborne()
    # One bit of the velocity group set ignores the whole group: with the
    # position used, it is a position set-point.
    assert plant.setpoint(v=(5.0, 0.0, 0.0), p=(0.0, 0.0, -2.0),
                          frame=ap.MAV_FRAME_LOCAL_NED,
                          mask=0b110111000000 | ap.IGNORE_VX)
    assert c.submode == ap.SUB_POS
    # Position and velocity: PosVelAccel; acceleration only: Accel.
    assert plant.setpoint(v=(0.5, 0.0, 0.0), p=(0.0, 0.0, -2.0),
                          frame=ap.MAV_FRAME_LOCAL_NED, mask=0b110111000000)
    assert c.submode == ap.SUB_POSVELACCEL
    assert c.setpoint(plant.t, ap.MAV_FRAME_LOCAL_NED, 0b110000111111,
                      (0, 0, 0), (0, 0, 0), (0.5, 0.0, 0.0))
    assert c.submode == ap.SUB_ACCEL
    plant.run(1.0)
    assert plant.v[0] == pytest.approx(0.5, abs=0.1)   # accelerating


# ----------------------------------------------------------------------------
# GUID_TIMEOUT.

def test_guid_timeout_stops_and_holds():
    c, plant = airborne()
    plant.run(2.0, each=lambda p: p.setpoint((1.0, 0.0, 0.0),
                                             yaw_rate=0.3))
    last = plant.t
    plant.run(2.9)                                     # < GUID_TIMEOUT
    # (the velocity stays the NED one of the last set-point, the heading
    # turns on at the last yaw rate)
    assert np.linalg.norm(plant.v[:2]) == pytest.approx(1.0, abs=0.02)
    assert plant.c.desired[1] == pytest.approx(0.3)
    plant.run(0.2)                                     # > 3 s
    assert plant.t - last > 3.0
    np.testing.assert_array_equal(c._target_v, np.zeros(3))
    assert c._yaw_mode == "hold"                       # the yaw rate stops
    plant.run(1.5)
    stop = plant.p.copy()
    plant.run(3.0)
    np.testing.assert_allclose(plant.p, stop, atol=0.03)   # holds
    assert np.linalg.norm(plant.v) < 0.01
    assert abs(c.desired[1]) < 0.01
    # Braked at about WPNAV_ACCEL (2.5 m/s²): ~0.2 m past the timeout point,
    # no mode change, no message.
    assert c.mode_name == "GUIDED" and c.pop_messages() == []
    # GUID_TIMEOUT is a parameter.
    c2, plant2 = airborne(GUID_TIMEOUT=1.0)
    plant2.run(1.0, each=lambda p: p.setpoint((1.0, 0.0, 0.0)))
    plant2.run(1.2)
    assert np.linalg.norm(c2._target_v) == 0.0


# ----------------------------------------------------------------------------
# LAND, the land detector, the automatic disarms.

def test_land_descends_and_disarms_on_touchdown():
    c, plant = airborne(20.0)
    assert c.handle_command(plant.t, 21, [0] * 7) == 0
    assert c.landed_state == ap.MAV_LANDED_STATE_LANDING
    speeds = []
    plant.run(4.0, each=lambda p: speeds.append(p.v[2]))
    assert max(speeds) == pytest.approx(1.5, abs=0.01)   # WPNAV_SPEED_DN
    touchdown = []

    def watch(p):
        if p.p[2] == 0.0 and not touchdown:
            touchdown.append(p.t)
        if -p.p[2] < 5.0:
            speeds.append(p.v[2])
    speeds.clear()
    plant.run(30.0, each=watch)
    assert max(speeds) == pytest.approx(0.5, abs=0.01)   # LAND_SPEED
    assert not c.armed and c.mode_name == "LAND"
    assert "Disarming motors" in texts(c)
    assert c.system_status == ap.MAV_STATE_STANDBY
    # disarmed 1 s (the land detector) after touching down
    assert c._last_update is not None and touchdown


def test_land_detector_timing():
    c, plant = airborne(1.0)
    c.handle_command(plant.t, 21, [0] * 7)
    state = {}

    def watch(p):
        if p.p[2] == 0.0 and "ground" not in state:
            state["ground"] = p.t
        if not c.armed and "disarmed" not in state:
            state["disarmed"] = p.t
    plant.run(8.0, each=watch)
    # The kinematic touchdown stops 0.5 m/s in one 10 ms step: 50 m/s² for
    # a step through the 1 Hz filter (alpha = 0.01 / (0.01 + 1/2π) =
    # 0.0592) is 2.96 m/s², under LAND_DETECTOR_ACCEL_MAX (1 m/s²) after
    # ln(1/2.96) / ln(1 − 0.0592) = 17.8 → 18 steps; then
    # LAND_DETECTOR_TRIGGER_SEC (1 s).
    alpha = 0.01 / (0.01 + 1.0 / (2.0 * math.pi * AP_ACCEL_CUTOFF))
    settle = 0.01 * math.ceil(math.log(1.0 / (50.0 * alpha))
                              / math.log(1.0 - alpha))
    assert settle == pytest.approx(0.18)
    assert state["disarmed"] - state["ground"] == pytest.approx(
        settle + AP_TRIGGER, abs=0.025)


def test_disarm_delay_on_the_ground():
    c = ArduCopterCommander()
    plant = Plant(c)
    c.set_mode(0.0, CUSTOM, ap.GUIDED)
    c.arm(0.0, True)
    plant.run(9.9)
    assert c.armed
    plant.run(0.2)
    assert not c.armed                  # DISARM_DELAY = 10 s
    c2 = ArduCopterCommander({"DISARM_DELAY": 0})
    plant2 = Plant(c2)
    c2.arm(0.0, True)
    plant2.run(20.0)
    assert c2.armed
    # Throttle at mid-stick (SIM_RC_FAIL 2): no auto-disarm either.
    c3 = ArduCopterCommander({"SIM_RC_FAIL": 2})
    plant3 = Plant(c3)
    c3.arm(0.0, True)
    plant3.run(12.0)
    assert c3.armed


def test_loiter_and_alt_hold_with_the_sitl_receiver():
    # Throttle at 1000 µs: LOITER descends at PILOT_SPEED_UP (2.5 m/s).
    c, plant = airborne(8.0)
    plant.setpoint((1.0, 0.0, 0.0))
    plant.run(1.0)
    c.set_mode(plant.t, CUSTOM, ap.LOITER)
    speeds = []
    plant.run(6.0, each=lambda p: speeds.append(p.v[2]))
    assert max(speeds) == pytest.approx(2.5, abs=0.01)
    assert c.landed and c.armed
    plant.run(10.1)
    assert not c.armed                 # DISARM_DELAY on the ground
    # Sticks neutral (SIM_RC_FAIL 2): LOITER and ALT_HOLD hold altitude.
    for mode in (ap.LOITER, ap.ALT_HOLD):
        c2, plant2 = airborne(3.0, SIM_RC_FAIL=2)
        c2.set_mode(plant2.t, CUSTOM, mode)
        plant2.run(3.0)
        assert plant2.p[2] == pytest.approx(-3.0, abs=0.05)


def test_brake_and_rtl():
    c, plant = airborne(2.0, RTL_ALT=400, RTL_LOIT_TIME=1000)
    plant.run(3.0, each=lambda p: p.setpoint((2.0, 0.0, 0.0),
                                             frame=ap.MAV_FRAME_LOCAL_NED))
    c.set_mode(plant.t, CUSTOM, ap.BRAKE)
    x0 = plant.p[0]
    plant.run(2.0)
    # 2 m/s at 7.5 m/s²: stops within ~0.3 m, and holds.
    assert plant.p[0] - x0 < 0.6 and abs(plant.v[0]) < 0.01
    assert c.base_mode & ap.MAV_MODE_FLAG_GUIDED_ENABLED
    # RTL: climbs to RTL_ALT (4 m), flies home, loiters 1 s, lands and
    # disarms.
    c.set_mode(plant.t, CUSTOM, ap.RTL)
    heights = []
    plant.run(5.0, each=lambda p: heights.append(-p.p[2]))
    assert max(heights) == pytest.approx(4.0, abs=0.1)
    plant.run(60.0)
    assert not c.armed and c.mode_name == "RTL"
    np.testing.assert_allclose(plant.p, [0.0, 0.0, 0.0], atol=0.3)


def test_radio_failsafe():
    # The receiver lost in GUIDED (SIM_RC_FAIL 1): after 0.5 s, RTL, the
    # status CRITICAL.
    c, plant = airborne(2.0)
    c.set_param("SIM_RC_FAIL", 1)
    plant.run(0.45)
    assert c.mode_name == "GUIDED" and not c.failsafe_radio
    plant.run(0.1)
    assert c.mode_name == "RTL" and c.failsafe_radio
    assert c.system_status == ap.MAV_STATE_CRITICAL
    assert (ap.MAV_SEVERITY_WARNING, "Radio Failsafe") in c.pop_messages()
    assert c.arm(plant.t, False) == ap.MAV_RESULT_FAILED
    c.set_param("SIM_RC_FAIL", 0)
    plant.run(0.1)
    assert not c.failsafe_radio
    assert "Radio Failsafe Cleared" in texts(c)
    # FS_OPTIONS bit 2: GUIDED continues.
    c2, plant2 = airborne(2.0, FS_OPTIONS=4)
    c2.set_param("SIM_RC_FAIL", 1)
    plant2.run(1.0)
    assert c2.mode_name == "GUIDED" and c2.failsafe_radio
    assert "Radio Failsafe - Continuing Guided Mode" in texts(c2)
    # Landed and armed: disarm.
    c3 = ArduCopterCommander()
    plant3 = Plant(c3)
    c3.set_mode(0.0, CUSTOM, ap.GUIDED)
    c3.arm(0.0, True)
    c3.set_param("SIM_RC_FAIL", 1)
    plant3.run(1.0)
    assert not c3.armed
    assert "Radio Failsafe - Disarming" in texts(c3)
    # Lost once seen: arming refused while it lasts.
    c3.pop_messages()
    assert c3.arm(plant3.t, True) == ap.MAV_RESULT_FAILED
    assert c3.pop_messages() == [(ap.MAV_SEVERITY_CRITICAL,
                                  "Arm: Radio failsafe on")]


# ----------------------------------------------------------------------------
# Parameters.

def test_parameter_types_and_values():
    c = ArduCopterCommander()
    assert c.param_type("DISARM_DELAY") == ap.PARAM_INT8
    assert c.param_type("LAND_SPEED") == ap.PARAM_INT16
    assert c.param_type("GUID_OPTIONS") == ap.PARAM_INT32
    assert c.param_type("GUID_TIMEOUT") == ap.PARAM_REAL32
    assert c.params["GUID_TIMEOUT"] == 3.0 and c.params["DISARM_DELAY"] == 10
    # Integers: truncated after +0.01 towards the sign, clamped to range.
    assert c.set_param("DISARM_DELAY", 2.7) and c.params["DISARM_DELAY"] == 2
    assert c.set_param("DISARM_DELAY", 2.995)
    assert c.params["DISARM_DELAY"] == 3
    assert c.set_param("DISARM_DELAY", 300) and (
        c.params["DISARM_DELAY"] == 127)
    assert c.set_param("GUID_TIMEOUT", 0.1)
    assert c.params["GUID_TIMEOUT"] == pytest.approx(0.1) and (
        c.params["GUID_TIMEOUT"] == float(np.float32(0.1)))
    # Unknown names and non-finite values: not set (no reply is due).
    assert not c.set_param("COM_OF_LOSS_T", 1.0)
    assert not c.set_param("GUID_TIMEOUT", math.nan)
    assert c.params["GUID_TIMEOUT"] == float(np.float32(0.1))
    with pytest.raises(KeyError):
        ArduCopterCommander({"NO_SUCH_PARAM": 1})


def test_sqrt_controller():
    # P inside the linear distance, square root beyond, no overshoot.
    assert ap.sqrt_controller(0.5, 1.0, 1.0) == pytest.approx(0.5)
    assert ap.sqrt_controller(4.0, 1.0, 1.0) == pytest.approx(
        math.sqrt(2.0 * 1.0 * 3.5))
    assert ap.sqrt_controller(-4.0, 1.0, 1.0) == pytest.approx(
        -math.sqrt(7.0))
    assert ap.sqrt_controller(0.01, 1.0, 1.0, dt=0.005) == pytest.approx(
        0.01)


# ----------------------------------------------------------------------------
# Over loopback: MavlinkVehicle with the ArduCopter commander, a pymavlink
# client, a kinematic plant in real time.

import threading  # noqa: E402
import time  # noqa: E402

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from test_sitl import Client as SitlClient, free_udp_port  # noqa: E402
from uam_drake.sitl.vehicle import MavlinkVehicle  # noqa: E402


class RealTimePlant:
    """The Plant's integration on the monotonic clock at ~200 Hz."""

    def __init__(self, commander):
        self.c = commander
        self.p = np.zeros(3)
        self.yaw = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        v, rate = np.zeros(3), 0.0
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            dt_s, last = now - last, now
            self.p = self.p + v * dt_s
            self.yaw = ap._wrap(self.yaw + rate * dt_s)
            if self.p[2] >= 0.0:
                self.p[2] = 0.0
                v[2] = min(v[2], 0.0)
            resting = self.p[2] >= 0.0 and v[2] >= 0.0
            self.c.update(VehicleState(now, self.p.copy(), v.copy(),
                                       np.array([0.0, 0.0, self.yaw]),
                                       np.zeros(3), **thrust_fields(
                                           kinematic_thrust(resting))), now)
            desired, rate = self.c.desired
            flying = self.c.armed and not self.c._ground_idle
            v = desired.copy() if flying else np.zeros(3)
            rate = rate if flying else 0.0
            time.sleep(0.005)

    def stop(self):
        self._stop.set()
        self._thread.join(2.0)


class Client(SitlClient):
    """A ground station (system 255) listening where the vehicle sends,
    with ArduPilot's dialect and this file's longer waits."""

    def __init__(self, port):
        super().__init__(port, dialect="ardupilotmega")

    def recv(self, kind, timeout=3.0, condition=lambda m: True):
        return super().recv(kind, timeout, condition)

    def command(self, command, *params, timeout=3.0, target=(1, 1)):
        return super().command(command, *params, timeout=timeout,
                               target=target)

    def setpoint(self, vx=0.0, vy=0.0, vz=0.0, yaw_rate=0.0,
                 frame=mavlink.MAV_FRAME_BODY_NED, mask=VEL_YAWRATE):
        self.link.mav.set_position_target_local_ned_send(
            0, 1, 1, frame, mask, 0, 0, 0, vx, vy, vz, 0, 0, 0, 0, yaw_rate)

    def request(self, message_id, hz):
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                            message_id, 1e6 / hz)


@pytest.fixture
def sitl():
    port = free_udp_port()
    commander = ArduCopterCommander()
    endpoint = MavlinkVehicle(commander, f"udpout:127.0.0.1:{port}")
    plant = RealTimePlant(commander)
    endpoint.start()
    client = Client(port)
    yield endpoint, client, plant
    client.close()
    plant.stop()
    endpoint.stop()


def test_loopback_heartbeat_and_default_streams(sitl):
    endpoint, client, _ = sitl
    hb = client.recv("HEARTBEAT")
    assert hb is not None
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_QUADROTOR,
                                       mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert (hb.base_mode, hb.custom_mode) == (0x51, 0)
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    assert mavutil.mode_string_v10(hb) == "STABILIZE"
    # Copter's stream rates default to 0: only HEARTBEAT until asked.
    client.drain()
    seen = set()
    end = time.monotonic() + 2.5
    while time.monotonic() < end:
        m = client.link.recv_match(blocking=True, timeout=0.1)
        if m is not None:
            seen.add(m.get_type())
    assert seen == {"HEARTBEAT"}
    assert client.request(mavlink.MAVLINK_MSG_ID_ATTITUDE, 20) == 0
    assert client.recv("ATTITUDE") is not None
    # AUTOPILOT_VERSION on request: 4.5.7, Copter's capabilities.
    assert client.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                          mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    version = client.link.messages["AUTOPILOT_VERSION"]
    assert version.flight_sw_version >> 8 == (4 << 16 | 5 << 8 | 7)
    assert version.capabilities & (
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP


def test_loopback_message_interval_results(sitl):
    """ArduPilot's answers (GCS_Common.cpp): an id without an ap_message
    FAILS SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL (after a
    MESSAGE_INTERVAL with interval 0) and REQUEST_MESSAGE; HEARTBEAT's
    interval can be set; param 1 is truncated to an id."""
    endpoint, client, _ = sitl
    SET = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    GET = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL
    HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
    ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE               # 30
    NO_STREAM = mavlink.MAVLINK_MSG_ID_VFR_HUD                # not sent here
    assert client.recv("HEARTBEAT") is not None
    assert client.command(SET, NO_STREAM, 1e5) == mavlink.MAV_RESULT_FAILED
    assert client.command(GET, NO_STREAM) == mavlink.MAV_RESULT_FAILED
    reply = client.link.messages["MESSAGE_INTERVAL"]
    assert (reply.message_id, reply.interval_us) == (NO_STREAM, 0)
    assert client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, NO_STREAM) == \
        mavlink.MAV_RESULT_FAILED
    assert client.command(GET, 99999) == mavlink.MAV_RESULT_FAILED
    assert client.command(SET, HEARTBEAT, 5e5) == 0
    assert endpoint.message_interval(HEARTBEAT, "offboard") == \
        pytest.approx(0.5)
    # (uint32_t) 30.9 is ATTITUDE.
    assert client.command(SET, ATTITUDE + 0.9, 1e5) == 0
    assert endpoint.message_interval(ATTITUDE, "offboard") == \
        pytest.approx(0.1)


def test_loopback_refusals_ack_codes_and_statustext(sitl):
    endpoint, client, _ = sitl
    assert client.recv("HEARTBEAT") is not None
    LAND = (1, ap.LAND)
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, *LAND) == 0
    assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == (
        mavlink.MAV_RESULT_FAILED)
    text = client.recv("STATUSTEXT")
    assert (text.severity, text.text) == (mavlink.MAV_SEVERITY_CRITICAL,
                                          "Arm: LAND mode not armable")
    # No such mode: FAILED + WARNING; no custom flag: DENIED.
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, ap.AUTO) == (
        mavlink.MAV_RESULT_FAILED)
    text = client.recv("STATUSTEXT")
    assert (text.severity, text.text) == (mavlink.MAV_SEVERITY_WARNING,
                                          "No such mode 3")
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 0, ap.GUIDED) == (
        mavlink.MAV_RESULT_DENIED)
    # NAV_TAKEOFF disarmed: FAILED; unknown command: UNSUPPORTED.
    assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                          2.0) == mavlink.MAV_RESULT_FAILED
    assert client.command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1) == (
        mavlink.MAV_RESULT_UNSUPPORTED)
    # The SET_MODE message is acknowledged as "command" 11.
    client.link.mav.set_mode_send(1, 1, ap.GUIDED)
    ack = client.recv("COMMAND_ACK", 3.0, lambda m: m.command == 11)
    assert ack is not None and ack.result == 0
    assert client.recv("HEARTBEAT", 3.0,
                       lambda m: m.custom_mode == ap.GUIDED) is not None
    # A command for another system gets no answer at all.
    assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1,
                          target=(7, 1), timeout=1.5) is None
    assert not endpoint.commander.armed


def test_loopback_parameter_protocol(sitl):
    endpoint, client, _ = sitl
    assert client.recv("HEARTBEAT") is not None
    mav = client.link.mav
    # Read by name: index -1 (65535 in the uint16 field), numeric float
    # value, the parameter's type.
    mav.param_request_read_send(1, 1, b"DISARM_DELAY", -1)
    value = client.recv("PARAM_VALUE", 3.0,
                        lambda m: m.param_id == "DISARM_DELAY")
    assert (value.param_value, value.param_type, value.param_index) == (
        10.0, mavlink.MAV_PARAM_TYPE_INT8, 65535)
    assert value.param_count == len(ap.PARAM_DEFS)
    # Read by index: that index.
    names = sorted(ap.PARAM_DEFS)
    i = names.index("GUID_TIMEOUT")
    mav.param_request_read_send(1, 1, b"", i)
    value = client.recv("PARAM_VALUE", 3.0,
                        lambda m: m.param_id == "GUID_TIMEOUT")
    assert (value.param_value, value.param_type, value.param_index) == (
        3.0, mavlink.MAV_PARAM_TYPE_REAL32, i)
    # Set: cast to the type (INT8 2.7 → 2), echoed with index -1.
    mav.param_set_send(1, 1, b"DISARM_DELAY", 2.7,
                       mavlink.MAV_PARAM_TYPE_REAL32)
    value = client.recv("PARAM_VALUE", 3.0,
                        lambda m: m.param_id == "DISARM_DELAY")
    assert (value.param_value, value.param_index) == (2.0, 65535)
    assert endpoint.commander.params["DISARM_DELAY"] == 2
    # An unknown name: no reply to a read or a set.
    client.drain()
    mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
    mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 1.0,
                       mavlink.MAV_PARAM_TYPE_REAL32)
    assert client.recv("PARAM_VALUE", 1.5) is None
    assert client.recv("PARAM_ERROR", 0.1) is None
    # The list: every parameter once, indices 0..N-1.
    mav.param_request_list_send(1, 1)
    got = {}
    end = time.monotonic() + 5.0
    while len(got) < len(names) and time.monotonic() < end:
        m = client.recv("PARAM_VALUE", 1.0)
        if m is not None:
            got[m.param_id] = m.param_index
    assert got == {name: k for k, name in enumerate(names)}
    assert got and endpoint.commander.params["SYSID_THISMAV"] == 1


def test_loopback_common_client_sequence(sitl):
    """What a common ArduPilot client does: GUIDED, arm, NAV_TAKEOFF,
    body-frame velocity, LAND; the vehicle disarms on touchdown."""
    endpoint, client, plant = sitl
    c = endpoint.commander
    assert client.recv("HEARTBEAT") is not None
    assert client.request(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20) == 0
    assert client.request(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5) == 0
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, ap.GUIDED) == 0
    hb = client.recv("HEARTBEAT", 3.0, lambda m: m.custom_mode == ap.GUIDED)
    assert hb is not None and hb.base_mode == 0x59
    assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert client.recv("STATUSTEXT", 3.0,
                       lambda m: m.text == "Arming motors") is not None
    hb = client.recv("HEARTBEAT", 3.0, lambda m: m.base_mode & 128)
    assert hb is not None and hb.base_mode == 0xD9
    assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                          1.5) == 0
    assert client.recv("EXTENDED_SYS_STATE", 6.0, lambda m: m.landed_state
                       == mavlink.MAV_LANDED_STATE_TAKEOFF) is not None
    up = client.recv("EXTENDED_SYS_STATE", 15.0, lambda m: m.landed_state
                     == mavlink.MAV_LANDED_STATE_IN_AIR)
    assert up is not None
    client.drain()
    assert client.recv("LOCAL_POSITION_NED").z == pytest.approx(-1.5,
                                                                abs=0.1)
    assert client.recv("HEARTBEAT").system_status == (
        mavlink.MAV_STATE_ACTIVE)
    # Body-frame velocity (deploy's BODY_NED, mask 1479) facing east.
    plant.yaw = math.radians(90.0)
    c._yaw_mode, c._yaw_target = "hold", plant.yaw
    client.drain()
    start = client.recv("LOCAL_POSITION_NED")
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        client.setpoint(vx=0.5)
        time.sleep(0.05)
    client.drain()
    moved = client.recv("LOCAL_POSITION_NED")
    assert moved.y - start.y > 0.6                     # east, forward
    assert abs(moved.x - start.x) < 0.1
    assert moved.vy == pytest.approx(0.5, abs=0.05)
    assert moved.z == pytest.approx(-1.5, abs=0.1)
    # LAND: descends at LAND_SPEED, touches down, disarms.
    assert client.command(mavlink.MAV_CMD_NAV_LAND) == 0
    hb = client.recv("HEARTBEAT", 3.0, lambda m: m.custom_mode == ap.LAND)
    assert hb is not None
    assert client.recv("EXTENDED_SYS_STATE", 3.0, lambda m: m.landed_state
                       == mavlink.MAV_LANDED_STATE_LANDING) is not None
    down = client.recv("HEARTBEAT", 15.0, lambda m: not m.base_mode & 128)
    assert down is not None and down.custom_mode == ap.LAND
    assert down.system_status == mavlink.MAV_STATE_STANDBY
    client.drain()
    assert client.recv("LOCAL_POSITION_NED").z == pytest.approx(0.0,
                                                                abs=0.01)
    assert client.recv("EXTENDED_SYS_STATE").landed_state == (
        mavlink.MAV_LANDED_STATE_ON_GROUND)


def test_loopback_guid_timeout_stop(sitl):
    """Set-points stop: GUID_TIMEOUT (3 s, on the SITL's clock:
    LOCAL_POSITION_NED's time_boot_ms) later the vehicle brakes and holds,
    still in GUIDED."""
    endpoint, client, plant = sitl
    c = endpoint.commander
    assert client.recv("HEARTBEAT") is not None
    assert client.request(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20) == 0
    assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, ap.GUIDED) == 0
    assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                          1.0) == 0
    assert wait(lambda: not c.landed and c._takeoff_complete, 15.0)
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        client.setpoint(vx=1.0, frame=mavlink.MAV_FRAME_LOCAL_NED)
        time.sleep(0.05)
    time.sleep(0.2)
    # (the time of the last set-point the vehicle took, on its clock)
    last_ms = (c._update_time - endpoint._t0) * 1e3
    samples = []
    end = time.monotonic() + 6.0
    while time.monotonic() < end:
        m = client.recv("LOCAL_POSITION_NED", 1.0)
        if m is not None:
            samples.append(((m.time_boot_ms - last_ms) * 1e-3, m.vx, m.x))
    assert samples, "no LOCAL_POSITION_NED"
    before = [vx for t, vx, _ in samples if 0.5 < t < 2.9]
    after = [(t, vx, x) for t, vx, x in samples if t > 3.0]
    assert before and min(before) > 0.95          # still flying it
    assert after and after[-1][0] > 5.0
    # Braking begins right after 3 s: within 0.3 s of it the speed drops.
    assert min(vx for t, vx, _ in after if t < 3.6) < 0.8
    settled = [(vx, x) for t, vx, x in after if t > 4.5]
    assert max(abs(vx) for vx, _ in settled) < 0.05
    xs = [x for _, x in settled]
    assert max(xs) - min(xs) < 0.05               # holding
    assert c.mode_name == "GUIDED" and c.armed


def wait(predicate, timeout, period=0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(period)
    return bool(predicate())
