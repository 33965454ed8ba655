"""The PX4 personality of the SITL (uam_drake.sitl.px4): one test per rule of
docs/sitl_px4.md. The commander's rules on its own clock (injected time),
and the wire behaviour with pymavlink over 127.0.0.1 free ports, over the
kinematic stand-in of the station from test_sitl.py. Every wait bounded;
the timing margins are wide (a loaded 2-core machine)."""

import math
import os
import socket
import struct
import time
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from test_sitl import (Client, KinematicPlant, free_udp_port,
                       kinematic_thrust, thrust_fields)
from uam_drake.hardware import frames
from uam_drake.sitl import px4
from uam_drake.sitl.cli import AddSitlArguments, SitlLinks
from uam_drake.sitl.px4 import Px4Commander, VehicleState
from uam_drake.sitl.vehicle import MavlinkVehicle

CUSTOM = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
OFFBOARD = (CUSTOM, px4.MAIN_OFFBOARD, 0)
HOLD = (CUSTOM, px4.MAIN_AUTO, px4.SUB_LOITER)
VEL = 3527           # vx, vy, vz only
VEL_YAWRATE = 1479   # vx, vy, vz and yaw rate (what deploy sends)
QGC = (255, 190)     # a ground station (MAV_COMP_ID_MISSIONPLANNER)
API = (255, 191)     # an onboard computer
T1 = px4.MAV_RESULT_TEMPORARILY_REJECTED


def _state(t, z=0.0, vz=0.0, yaw=0.0, thrust=None, **valid):
    """A state at ``t``; the thrust (default) of a kinematic vehicle:
    resting within 2 cm of the ground, the velocity loop's floor, else
    hover (the land detector reads the thrust, not the height)."""
    if thrust is None:
        thrust = kinematic_thrust(z > -0.02 and abs(vz) < 0.05)
    return VehicleState(time=t, position=np.array([0.0, 0.0, z]),
                        velocity=np.array([0.0, 0.0, vz]),
                        attitude=np.array([0.0, 0.0, yaw]), **valid,
                        **thrust_fields(thrust))


def _sp(c, t, v=(0.0, 0.0, 0.0), frame=px4.MAV_FRAME_LOCAL_NED, mask=VEL,
        **kw):
    return c.setpoint(t, frame, mask, (0, 0, 0), v, **kw)


def _texts(c):
    return [text for _, text in c.pop_messages()]


def _airborne_offboard(c, t=0.0, z=-2.0):
    """Armed in OFFBOARD, in the air at ``z``, last set-point at ``t``."""
    c.update(_state(t), t)
    _sp(c, t)
    assert c.set_mode(t, *OFFBOARD) == 0
    assert c.arm(t, True) == 0
    c.update(_state(t, z=z), t)
    assert not c.landed and c.mode_name == "OFFBOARD"
    c.pop_messages()


# ----------------------------------------------------------------------------
# Modes and the offboard rules, on the commander's clock.

def test_rule_custom_mode_and_base_mode():
    assert px4.px4_custom_mode(px4.MAIN_OFFBOARD) == 393216
    assert px4.px4_custom_mode(px4.MAIN_AUTO, px4.SUB_LOITER) == 50593792
    assert px4.decode_px4_custom_mode(100925440) == (4, 6)
    for name, (base, main, sub) in mavutil.px4_map.items():
        assert mavutil.interpret_px4_mode(
            base, px4.px4_custom_mode(main, sub)) == name
    # HEARTBEAT.hpp from the control-mode flags of the nav state.
    nav = px4.nav_state_base_mode
    assert (nav(px4.NAV_OFFBOARD, False), nav(px4.NAV_OFFBOARD, True)) == (
        17, 145)
    assert (nav(px4.NAV_AUTO_LOITER, False), nav(px4.NAV_AUTO_LOITER,
                                                 True)) == (29, 157)
    assert (nav(px4.NAV_POSCTL, False), nav(px4.NAV_POSCTL, True)) == (
        81, 209)
    c = Px4Commander()
    assert (c.nav_state, c.custom_mode, c.base_mode, c.system_status) == (
        px4.NAV_AUTO_LOITER, 50593792, 29, px4.MAV_STATE_STANDBY)


def test_rule_offboard_entry_one_recent_setpoint_suffices():
    c = Px4Commander()
    assert c.arm(0.0, True) == 0                      # in Hold
    assert c.set_mode(0.1, *OFFBOARD) == T1           # armed, no signal
    assert _sp(c, 0.2)
    assert c.set_mode(0.2, *OFFBOARD) == 0            # at once
    assert c.mode_name == "OFFBOARD"
    # The signal is the age of the last set-point against COM_OF_LOSS_T.
    c2 = Px4Commander()
    c2.arm(0.0, True)
    _sp(c2, 0.0)
    assert c2.set_mode(0.99, *OFFBOARD) == 0
    c3 = Px4Commander()
    c3.arm(0.0, True)
    _sp(c3, 0.0)
    assert c3.set_mode(1.0, *OFFBOARD) == T1          # now < t + 1 s: no


def test_rule_disarmed_offboard_accepted_arming_needs_the_signal():
    c = Px4Commander()
    assert c.set_mode(0.0, *OFFBOARD) == 0            # disarmed: always
    assert c.mode_name == "OFFBOARD" and not c.armed
    assert c.arm(0.1, True) == T1
    assert "Arming denied: Resolve system health failures first\t" in \
        _texts(c)
    _sp(c, 0.2)
    assert c.arm(0.2, True) == 0 and c.armed
    assert "Armed by external command\t" in _texts(c)


def test_rule_offboard_loss_returns_by_default_and_comes_back():
    """COM_OBL_RC_ACT 0 (Position mode) with no manual control is
    NAV_RCL_ACT's action, by default 2: Return (failsafe.cpp ::
    checkModeFallback, PX4 1.17 on)."""
    c = Px4Commander()
    _airborne_offboard(c, 0.0)
    c.update(_state(0.99, z=-2.0), 0.99)
    assert c.mode_name == "OFFBOARD" and not c.failsafe
    c.update(_state(1.0, z=-2.0), 1.0)                # COM_OF_LOSS_T = 1 s
    assert (c.mode_name, c.failsafe, c.user_intention) == (
        "AUTO.RTL", True, px4.NAV_OFFBOARD)
    assert c.system_status == px4.MAV_STATE_CRITICAL
    assert _texts(c) == ["Failsafe activated\t"]      # once
    c.update(_state(1.5, z=-2.1), 1.5)
    assert _texts(c) == []
    _sp(c, 2.0, v=(0.0, 0.0, -0.5))                   # set-points resume
    assert (c.mode_name, c.failsafe) == ("OFFBOARD", False)
    c.update(_state(2.01, z=-2.1), 2.01)
    assert c.desired[0][2] == pytest.approx(-0.5)


def test_rule_offboard_loss_position_hold_with_nav_rcl_act_hold():
    """NAV_RCL_ACT 1 (Hold): the offboard loss holds position in Hold
    (AUTO.LOITER), braking from the last set-point, and clears when the
    set-points return."""
    c = Px4Commander({"NAV_RCL_ACT": 1})
    _airborne_offboard(c, 0.0)
    c.update(_state(1.0, z=-2.0), 1.0)
    assert (c.mode_name, c.failsafe) == ("AUTO.LOITER", True)
    c.update(_state(1.5, z=-2.1), 1.5)
    assert c.desired[0][2] == pytest.approx(0.1)      # back to its hold
    _sp(c, 2.0, v=(0.0, 0.0, -0.5))
    assert (c.mode_name, c.failsafe) == ("OFFBOARD", False)


@pytest.mark.parametrize("action, mode", [
    (1, "AUTO.RTL"), (2, "AUTO.RTL"), (3, "AUTO.RTL"), (4, "AUTO.LAND"),
    (5, "AUTO.LOITER"), (6, "MANUAL")])
def test_rule_offboard_loss_action_com_obl_rc_act(action, mode):
    """COM_OBL_RC_ACT's own actions 3-6; its manual-mode ones (1
    Altitude, 2 Stabilized, like 0) become NAV_RCL_ACT's (2: Return)."""
    c = Px4Commander()
    _airborne_offboard(c, 0.0)
    assert c.param_set("COM_OBL_RC_ACT", px4.int_to_wire(action),
                       px4.MAV_PARAM_TYPE_INT32) == "set"   # live
    c.update(_state(1.2, z=-2.0), 1.2)
    assert c.mode_name == mode and c.failsafe
    if action == 6:          # Terminate never clears
        assert c.system_status == px4.MAV_STATE_FLIGHT_TERMINATION
        _sp(c, 1.3)
        assert c.nav_state == px4.NAV_TERMINATION
    else:
        _sp(c, 1.3)
        assert c.mode_name == "OFFBOARD"


@pytest.mark.parametrize("obl", [0, 1, 2])
@pytest.mark.parametrize("rcl, mode, failsafe, armed", [
    (1, "AUTO.LOITER", True, True), (2, "AUTO.RTL", True, True),
    (3, "AUTO.LAND", True, True), (5, "MANUAL", True, True),
    (6, "OFFBOARD", False, False), (7, "OFFBOARD", False, True),
    (0, "OFFBOARD", False, True)])
def test_rule_offboard_loss_manual_fallbacks_take_nav_rcl_act(
        obl, rcl, mode, failsafe, armed):
    """fromNavDllOrRclActParam: 1 Hold, 2 Return, 3 Land, 5 Terminate,
    6 Disarm; 7 (a plain mode change, made only on an RC loss in a manual
    mode) and 0 give no failsafe action at all, so the nav state stays
    OFFBOARD with the signal lost."""
    c = Px4Commander({"COM_OBL_RC_ACT": obl, "NAV_RCL_ACT": rcl})
    _airborne_offboard(c, 0.0)
    c.update(_state(1.2, z=-2.0), 1.2)
    assert (c.armed, c.failsafe) == (armed, failsafe)
    if armed:
        assert c.mode_name == mode


def test_rule_offboard_loss_disarm_action_and_live_timeout():
    c = Px4Commander({"COM_OBL_RC_ACT": 7, "COM_OF_LOSS_T": 0.3})
    _airborne_offboard(c, 0.0)
    c.update(_state(0.29, z=-2.0), 0.29)
    assert c.armed
    c.update(_state(0.31, z=-2.0), 0.31)
    assert not c.armed
    assert _texts(c) == ["Failsafe activated\t", "Disarmed by failsafe\t"]


def test_rule_arming_denied_without_local_position():
    c = Px4Commander()
    c.update(_state(0.0, local_position_valid=False), 0.0)
    assert c.arm(0.0, True) == T1                     # Hold needs it
    assert _texts(c) == ["Arming denied: Resolve system health failures "
                         "first\t"]
    assert not c.sys_status()["onboard_control_sensors_health"] & \
        px4.SYS_STATUS_PREARM_CHECK
    # OFFBOARD with a velocity set-point needs the local velocity only.
    _sp(c, 0.1)
    assert c.set_mode(0.1, *OFFBOARD) == 0
    assert c.arm(0.1, True) == 0
    c2 = Px4Commander()
    c2.update(_state(0.0, local_velocity_valid=False), 0.0)
    _sp(c2, 0.0)
    c2.set_mode(0.0, *OFFBOARD)
    assert c2.arm(0.0, True) == T1
    c3 = Px4Commander()
    c3.update(_state(0.0), 0.0)
    assert c3.sys_status()["onboard_control_sensors_health"] & \
        px4.SYS_STATUS_PREARM_CHECK


@pytest.mark.parametrize("mode", [
    (CUSTOM, px4.MAIN_AUTO, px4.SUB_LAND), (CUSTOM, px4.MAIN_AUTO,
                                            px4.SUB_RTL),
    (CUSTOM, px4.MAIN_POSCTL, 0), (CUSTOM, px4.MAIN_MANUAL, 0),
    (CUSTOM, px4.MAIN_AUTO, px4.SUB_MISSION), (CUSTOM, px4.MAIN_AUTO, 0)])
def test_rule_arming_denied_in_modes_without_pilot_or_mission(mode):
    c = Px4Commander()
    assert c.set_mode(0.0, *mode) == 0                # disarmed: accepted
    assert c.arm(0.0, True) == T1
    assert c.set_mode(0.0, *HOLD) == 0 and c.arm(0.0, True) == 0


def test_rule_gcs_connection_required_when_nav_dll_act_set():
    c = Px4Commander({"NAV_DLL_ACT": 2})
    assert c.arm(0.0, True) == T1
    c.note_heartbeat(1.0, px4.MAV_TYPE_GCS, QGC)
    assert c.arm(1.0, True) == 0
    c2 = Px4Commander({"NAV_DLL_ACT": 2})
    c2.note_heartbeat(0.0, px4.MAV_TYPE_GCS, QGC)
    assert c2.arm(3.0, True) == T1                    # 2.5 s timeout


def test_rule_set_mode_rejection_text_only_for_component_190():
    c = Px4Commander()
    c.arm(0.0, True)
    c.pop_messages()
    assert c.set_mode(0.0, *OFFBOARD, source=API) == T1
    assert _texts(c) == []                            # silent
    assert c.set_mode(0.1, *OFFBOARD, source=QGC) == T1
    assert _texts(c) == ["Switching to Offboard is currently not "
                         "available\t"]
    assert c.set_mode(0.5, *OFFBOARD, source=QGC) == T1
    assert _texts(c) == []                            # at most 1/s
    assert c.set_mode(0.6, CUSTOM, px4.MAIN_AUTO, 7) == T1
    assert _texts(c) == ["Unsupported auto mode\t"]
    assert c.set_mode(0.7, CUSTOM, 42, 0) == 0        # unknown: accepted,
    assert c.mode_name == "AUTO.LOITER"               # nothing changed
    assert c.handle_set_mode(0.8, CUSTOM, px4.px4_custom_mode(
        px4.MAIN_AUTO, px4.SUB_LAND), API) == 0       # SET_MODE message
    assert c.mode_name == "AUTO.LAND"
    # Without the custom-mode flag: the base-mode flags.
    c2 = Px4Commander()
    assert c2.set_mode(0.0, 64 | 8, 0, 0) == 0 and c2.mode_name == "POSCTL"


def test_rule_takeoff_hold_land_auto_disarm():
    c = Px4Commander()
    c.update(_state(0.0), 0.0)
    assert c.arm(0.0, True) == 0
    amsl = px4.HOME_ALT_M + 1.0
    assert c.handle_command(0.1, 22, [0] * 6 + [amsl]) == 0
    assert c.mode_name == "AUTO.TAKEOFF"
    c.update(_state(0.2), 0.2)
    assert c.desired[0][2] == pytest.approx(-1.0)     # P law to 1 m
    c.update(_state(0.5, z=-0.3, vz=-1.0), 0.5)
    assert not c.landed and c.landed_state == px4.MAV_LANDED_STATE_TAKEOFF
    assert "Takeoff detected\t" in _texts(c)
    c.update(_state(1.5, z=-0.95), 1.5)
    assert c.mode_name == "AUTO.LOITER"               # COM_TAKEOFF_ACT 0
    assert c.landed_state == px4.MAV_LANDED_STATE_IN_AIR
    assert c.arm(1.6, False) == T1
    assert _texts(c) == ["Disarming denied: not landed\t"]
    assert c.handle_command(2.0, 21, [0] * 7) == 0
    assert _texts(c) == ["Landing at current position\t"]
    c.update(_state(2.0, z=-0.95), 2.0)
    assert c.desired[0][2] == pytest.approx(0.7)      # MPC_LAND_SPEED
    assert c.landed_state == px4.MAV_LANDED_STATE_LANDING
    for t in (3.0, 3.4, 3.8):                         # 3 × TRIG_TIME / 3
        c.update(_state(t, z=-0.01), t)
        assert not c.landed
    c.update(_state(4.2, z=-0.01), 4.2)
    assert c.landed and "Landing detected\t" in _texts(c)
    c.update(_state(6.19, z=-0.01), 6.19)
    assert c.armed
    c.update(_state(6.2, z=-0.01), 6.2)               # COM_DISARM_LAND 2 s
    assert not c.armed and _texts(c) == ["Disarmed by landing\t"]
    # After a disarm the intention is the last mode that allows arming.
    assert c.mode_name == "AUTO.LOITER"
    # Default altitude: NaN → current + MIS_TAKEOFF_ALT.
    assert c.handle_command(7.0, 22, [0] * 6 + [math.nan]) == 0
    assert _texts(c) == ["Using default takeoff altitude: 2.5 m\t"]
    assert c._takeoff_target[2] == pytest.approx(-2.51)   # z was -0.01
    assert c.handle_command(7.1, 22, [0] * 6 + [0.0]) == 0   # AMSL 0
    assert _texts(c) == ["Already higher than takeoff altitude\t"]


def test_rule_auto_disarm_without_takeoff():
    c = Px4Commander({"COM_DISARM_PRFLT": 3.0})
    c.update(_state(0.0), 0.0)
    c.arm(0.0, True)
    c.update(_state(2.99), 2.99)
    assert c.armed
    c.update(_state(3.0), 3.0)
    assert not c.armed
    assert "Disarmed by auto preflight disarming\t" in _texts(c)


def test_rule_land_detector_stages_and_disarm_when_maybe_landed():
    # Disarmed counts as landed with every stage held: arming on the
    # ground is not a take-off.
    c0 = Px4Commander()
    c0.update(_state(0.0), 0.0)
    c0.arm(0.0, True)
    for t in (0.005, 0.01, 0.5):
        c0.update(_state(t, vz=0.01), t)
        assert c0.landed and c0.landed_state == px4.MAV_LANDED_STATE_ON_GROUND
    assert "Takeoff detected\t" not in _texts(c0)
    c = Px4Commander({"LNDMC_TRIG_TIME": 0.9})
    _airborne_offboard(c, 0.0)
    # A descent commanded (ground contact needs one: the set-point's vz
    # at least 0.9 MPC_LAND_SPEED), the vehicle resting at the velocity
    # loop's floor thrust.
    down = (0.0, 0.0, 0.7)
    _sp(c, 0.2, v=down)
    c.update(_state(0.2, z=-1.0, vz=0.7), 0.2)
    t0 = 0.5
    for k, (ground, maybe, landed) in enumerate(
            [(False, False, False), (True, False, False),
             (True, True, False), (True, True, True)]):
        t = t0 + 0.3 * k
        _sp(c, t, v=down)
        c.update(_state(t, z=-0.01), t)
        assert (c._ground_contact, c.maybe_landed, c.landed) == (
            ground, maybe, landed), k
    # Landed (and 2 s after): vertical movement is over LNDMC_Z_VEL_MAX ×
    # 2.5; moving faster leaves at once.
    floor = kinematic_thrust(True)
    c.update(_state(1.5, z=-0.01, vz=-0.6, thrust=floor), 1.5)
    assert c.landed
    c.update(_state(1.6, z=-0.01, vz=-0.7, thrust=floor), 1.6)
    assert not (c._ground_contact or c.maybe_landed or c.landed)
    assert "Takeoff detected\t" in _texts(c)
    c2 = Px4Commander()
    _airborne_offboard(c2, 0.0)
    for t in (0.05, 0.1, 0.45, 0.8):
        _sp(c2, t, v=down)
        c2.update(_state(t, z=-0.01), t)
    assert c2.maybe_landed and not c2.landed
    assert c2.arm(0.8, False) == 0                    # maybe landed: OK


def test_rule_arm_disarm_params():
    c = Px4Commander()
    assert c.handle_command(0.0, 400, [2, 0, 0, 0, 0, 0, 0]) is px4.NO_ACK
    assert _texts(c) == ["Unsupported ARM_DISARM param: 2.000\t"]
    _airborne_offboard(c, 0.0)
    # The magic number forces a disarm in the air...
    assert c.handle_command(0.1, 400, [0, 21196, 0, 0, 0, 0, 0]) == 0
    assert not c.armed
    # ...but never skips the arming checks of a MAVLink command.
    c2 = Px4Commander()
    c2.set_mode(0.0, CUSTOM, px4.MAIN_AUTO, px4.SUB_LAND)
    assert c2.handle_command(0.0, 400, [1, 21196, 0, 0, 0, 0, 0]) == T1


def test_rule_flight_termination_command():
    c = Px4Commander()
    assert c.handle_command(0.0, 185, [1] + [0] * 6) == px4.MAV_RESULT_DENIED
    _airborne_offboard(c, 0.0)
    assert c.handle_command(0.1, 185, [0] + [0] * 6) == px4.MAV_RESULT_DENIED
    assert c.handle_command(0.1, 185, [1] + [0] * 6) == 0
    assert c.nav_state == px4.NAV_TERMINATION
    assert c.set_mode(0.2, *HOLD) == T1               # never out of it
    assert c.handle_command(0.2, 31000, [0] * 7) is None  # → UNSUPPORTED


def test_rule_setpoint_frames_and_type_masks():
    c = Px4Commander()
    yaw = math.radians(90.0)
    c.update(_state(0.0, z=-1.0, yaw=yaw), 0.0)
    # BODY_NED: rotated by the heading (forward = east at 90°), position
    # ignored.
    assert _sp(c, 0.0, v=(1.0, 0.0, -0.5), frame=px4.MAV_FRAME_BODY_NED,
               mask=VEL_YAWRATE, yaw_rate=0.2)
    sp = c._setpoint
    np.testing.assert_allclose(sp.velocity, [0.0, 1.0, -0.5], atol=1e-12)
    assert not sp.has_position and sp.yaw_rate == pytest.approx(0.2)
    assert math.isnan(sp.yaw)
    # ...any velocity ignore bit drops the whole velocity: invalid.
    assert not c.setpoint(0.0, px4.MAV_FRAME_BODY_NED, VEL | px4.IGNORE_VY,
                          (0, 0, 0), (1, 0, 0))
    assert _texts(c) == ["SET_POSITION_TARGET_LOCAL_NED invalid"]
    # LOCAL_NED: per field.
    assert c.setpoint(0.0, px4.MAV_FRAME_LOCAL_NED, 0b110111111011,
                      (1.0, 2.0, -3.0), (0, 0, 0))    # z only
    assert np.isnan(c._setpoint.position[:2]).all()
    assert c._setpoint.position[2] == -3.0 and not c._setpoint.has_velocity
    # Other frames are not set-points, and say so.
    for frame in (px4.MAV_FRAME_LOCAL_OFFSET_NED,
                  px4.MAV_FRAME_BODY_OFFSET_NED, 12, 20):
        assert not _sp(c, 0.1, frame=frame)
        assert _texts(c) == [f"SET_POSITION_TARGET_LOCAL_NED coordinate "
                             f"frame {frame} unsupported"]
    assert not c.setpoint(0.1, 1, 0b110000111111 | px4.FORCE_SET, (0, 0, 0),
                          (0, 0, 0), (0, 0, 1))
    assert _texts(c) == ["SET_POSITION_TARGET_LOCAL_NED force not supported"]
    # The commanded body command is the frames module's inverse.
    c.arm(0.2, True)
    _sp(c, 0.2, v=(1.0, 0.0, -0.5), frame=px4.MAV_FRAME_BODY_NED,
        mask=VEL_YAWRATE, yaw_rate=0.2)
    c.set_mode(0.2, *OFFBOARD)
    rpy = np.array([0.05, -0.1, yaw])
    command = c.update(VehicleState(0.21, np.array([0, 0, -1.0]),
                                    np.zeros(3), rpy, np.zeros(3)), 0.21)
    np.testing.assert_allclose(frames.body_command_to_heading_ned(
        command, rpy), [1.0, 0.0, -0.5, 0.2], atol=1e-9)
    # MAV_FWDEXTSP = 0: set-points from outside are ignored.
    c.param_set("MAV_FWDEXTSP", px4.int_to_wire(0), px4.MAV_PARAM_TYPE_INT32)
    m = SimpleNamespace(target_system=1, target_component=1,
                        coordinate_frame=1, type_mask=VEL, x=0, y=0, z=0,
                        vx=0, vy=0, vz=0, afx=0, afy=0, afz=0, yaw=0,
                        yaw_rate=0)
    assert not c.handle_setpoint(0.3, m)


def test_rule_parameters_types_and_encoding():
    c = Px4Commander()
    names = c.param_ids()
    assert names == sorted(names) and "COM_OF_LOSS_T" in names
    assert c.param_get("COM_OF_LOSS_T") == (1.0, 9)
    wire, kind = c.param_get("MAV_TYPE")
    assert kind == 6 and struct.pack("<f", wire) == struct.pack("<i", 2)
    assert c.param_set("COM_OBL_RC_ACT", 5.0, 9) == "rejected"   # type
    assert c.params["COM_OBL_RC_ACT"] == 0
    assert c.param_set("NO_SUCH_PARAM", 1.0, 9) == "unknown"
    h = c.param_hash()
    c.param_set("COM_OF_LOSS_T", 0.5, 9)
    assert c.param_hash() != h and c.params["COM_OF_LOSS_T"] == 0.5


# ----------------------------------------------------------------------------
# On the wire.

@pytest.fixture
def px4_vehicle():
    """The commander behind MavlinkVehicle with both links, each udpout to a
    pymavlink client on a free port, over the kinematic plant."""
    port, gcs_port = free_udp_port(), free_udp_port()
    commander = Px4Commander()
    endpoint = MavlinkVehicle(commander, f"udpout:127.0.0.1:{port}",
                              gcs_connection=f"udpout:127.0.0.1:{gcs_port}")
    plant = KinematicPlant(commander)
    endpoint.start()
    api = Client(port, source_component=191)
    gcs = Client(gcs_port, source_component=190)
    # (a udpin client can send once it heard the vehicle)
    assert api.recv("HEARTBEAT", 3.0) and gcs.recv("HEARTBEAT", 3.0)
    yield endpoint, api, gcs
    api.close()
    gcs.close()
    plant.stop()
    endpoint.stop()


def heartbeat(client, mav_type=mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
    """A HEARTBEAT from the client, once it heard the vehicle (a udpin
    client cannot send before it knows where to)."""
    assert client.recv("HEARTBEAT", 3.0) is not None
    client.link.mav.heartbeat_send(mav_type, mavlink.MAV_AUTOPILOT_INVALID,
                                   0, 0, mavlink.MAV_STATE_ACTIVE)


def statustexts(client, seconds):
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        m = client.link.recv_match(type="STATUSTEXT", blocking=True,
                                   timeout=0.05)
        if m is not None:
            out.append(m)
    return out


def joined(chunks) -> list:
    """(severity, text) of STATUSTEXT chunks joined by id (50 characters a
    chunk, the last one shorter or NUL-padded)."""
    texts = {}
    for m in chunks:
        severity, parts = texts.setdefault(m.id, (m.severity, {}))
        parts[m.chunk_seq] = m.text
    return [(severity, "".join(parts[k] for k in sorted(parts)))
            for severity, parts in texts.values()]


def test_wire_heartbeat_sys_status_extended_sys_state(px4_vehicle):
    endpoint, api, gcs = px4_vehicle
    for client in (api, gcs):
        hb = client.recv("HEARTBEAT", 3.0)
        assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode,
                hb.system_status) == (2, 12, 29, 50593792, 3)
    status = api.recv("SYS_STATUS", 3.0)
    assert status.onboard_control_sensors_health & \
        mavlink.MAV_SYS_STATUS_PREARM_CHECK                # Hold can arm
    assert status.voltage_battery == 16200
    assert api.recv("EXTENDED_SYS_STATE", 3.0).landed_state == \
        mavlink.MAV_LANDED_STATE_ON_GROUND
    assert api.command(*(mavlink.MAV_CMD_DO_SET_MODE,) + (1, 4, 6)) == 0
    status = api.recv("SYS_STATUS", 3.0, lambda m: not (
        m.onboard_control_sensors_health
        & mavlink.MAV_SYS_STATUS_PREARM_CHECK))
    assert status is not None                              # LAND: cannot


def test_wire_autopilot_version(px4_vehicle):
    endpoint, api, gcs = px4_vehicle
    assert api.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                       mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    version = api.link.messages["AUTOPILOT_VERSION"]
    assert version.capabilities == px4.PX4_CAPABILITIES
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    # No FTP server, so no FTP bit: a client would wait for FTP first.
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP
    assert px4.PX4_FIRMWARE_CAPABILITIES & mavlink.MAV_PROTOCOL_CAPABILITY_FTP
    assert version.flight_sw_version == 0x011000FF        # v1.16.0 release
    assert version.middleware_sw_version == 0x011000FF
    assert (version.board_version, version.vendor_id) == (1, 0)
    # The legacy request accepts target system 0.
    api.link.mav.command_long_send(
        0, 0, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0,
        0, 0, 0)
    ack = api.recv("COMMAND_ACK", 2.0, lambda m: m.command == 520)
    assert ack is not None and ack.result == 0


def test_wire_message_interval_results(px4_vehicle):
    """PX4's answers (mavlink_receiver.cpp): SET_MESSAGE_INTERVAL FAILS for
    HEARTBEAT and for an id without a stream; GET_MESSAGE_INTERVAL of one
    answers interval 0, ACCEPTED; REQUEST_MESSAGE of one is DENIED;
    param 1 is rounded to the nearest id."""
    endpoint, api, gcs = px4_vehicle
    SET = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    GET = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL
    HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
    ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE               # 30
    NO_STREAM = mavlink.MAVLINK_MSG_ID_VFR_HUD                # not sent here
    assert api.command(SET, HEARTBEAT, 2e6) == mavlink.MAV_RESULT_FAILED
    assert endpoint.message_interval(HEARTBEAT, "offboard") == \
        pytest.approx(1.0)
    assert api.command(SET, NO_STREAM, 1e5) == mavlink.MAV_RESULT_FAILED
    assert api.command(SET, 60000, 1e5) == mavlink.MAV_RESULT_FAILED
    assert api.command(GET, NO_STREAM) == mavlink.MAV_RESULT_ACCEPTED
    reply = api.link.messages["MESSAGE_INTERVAL"]
    assert (reply.message_id, reply.interval_us) == (NO_STREAM, 0)
    assert api.command(mavlink.MAV_CMD_REQUEST_MESSAGE, NO_STREAM) == \
        mavlink.MAV_RESULT_DENIED
    # roundf: 29.6 is ATTITUDE.
    assert api.command(SET, ATTITUDE - 0.4, 1e5) == 0
    assert endpoint.message_interval(ATTITUDE, "offboard") == \
        pytest.approx(0.1)


def test_wire_command_ack_codes_and_targets(px4_vehicle):
    endpoint, api, gcs = px4_vehicle
    heartbeat(api)
    for target in ((0, 1), (1, 42)):                      # FAILED
        api.link.mav.command_long_send(*target, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = api.recv("COMMAND_ACK", 2.0, lambda m: m.command == 400)
        assert ack.result == mavlink.MAV_RESULT_FAILED
    assert not endpoint.commander.armed
    assert api.command(31000) == mavlink.MAV_RESULT_UNSUPPORTED
    assert api.command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1) == \
        mavlink.MAV_RESULT_DENIED                          # disarmed
    # ARM_DISARM with param 1 not 0/1: a STATUSTEXT and no ACK.
    api.drain()
    api.link.mav.command_long_send(1, 1, 400, 0, 2, 0, 0, 0, 0, 0, 0)
    got, end = [], time.monotonic() + 1.5
    while time.monotonic() < end:
        m = api.link.recv_match(type=["COMMAND_ACK", "STATUSTEXT"],
                                blocking=True, timeout=0.05)
        if m is not None:
            got.append(m)
    assert [m for m in got if m.get_type() == "COMMAND_ACK"] == []
    assert joined([m for m in got if m.get_type() == "STATUSTEXT"]) == [
        (2, "Unsupported ARM_DISARM param: 2.000\t")]
    assert api.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 5) == 0  # RTL
    assert api.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 1


def test_wire_statustext_needs_a_heartbeat_keeps_the_tab_and_chunks(
        px4_vehicle):
    endpoint, api, gcs = px4_vehicle
    api.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 6)      # LAND (disarmed)
    assert api.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 1
    assert statustexts(api, 0.5) == []                     # no heartbeat
    heartbeat(api)
    assert api.recv("HEARTBEAT") is not None
    assert api.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 1
    # 52 characters with PX4's trailing tab: two chunks of one id.
    chunks = statustexts(api, 1.0)
    assert [(c.chunk_seq, len(c.text)) for c in chunks] == [(0, 50), (1, 2)]
    assert joined(chunks) == [
        (mavlink.MAV_SEVERITY_CRITICAL,
         "Arming denied: Resolve system health failures first\t")]
    api.setpoint(frame=mavlink.MAV_FRAME_BODY_FRD)
    assert joined(statustexts(api, 1.0)) == [
        (mavlink.MAV_SEVERITY_CRITICAL,
         "SET_POSITION_TARGET_LOCAL_NED coordinate frame 12 unsupported")]


def test_wire_parameter_protocol(px4_vehicle):
    endpoint, api, gcs = px4_vehicle
    c = endpoint.commander
    names = c.param_ids()
    api.link.mav.param_request_list_send(1, 1)
    values = []
    while (m := api.recv("PARAM_VALUE", 1.0)) is not None:
        values.append(m)
    assert values[0].param_id == "_HASH_CHECK"
    assert (values[0].param_type, values[0].param_index) == (
        mavlink.MAV_PARAM_TYPE_UINT32, 65535)
    assert [v.param_id for v in values[1:]] == names
    assert {v.param_count for v in values} == {len(names)}
    types = {v.param_id: v.param_type for v in values[1:]}
    assert types["COM_OF_LOSS_T"] == 9 and types["COM_OBL_RC_ACT"] == 6
    raw = {v.param_id: struct.pack("<f", v.param_value) for v in values[1:]}
    assert struct.unpack("<i", raw["MAV_TYPE"])[0] == 2      # byte copy
    # PARAM_SET of an INT32: its bytes in the float field, type 6.
    wire = struct.unpack("<f", struct.pack("<i", 5))[0]
    api.link.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", wire, 6)
    echo = api.recv("PARAM_VALUE", 2.0,
                    lambda m: m.param_id == "COM_OBL_RC_ACT")
    assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 5
    assert c.params["COM_OBL_RC_ACT"] == 5
    # The wrong type: no reply, unchanged.
    api.link.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", 3.0, 9)
    assert api.recv("PARAM_VALUE", 0.7) is None
    assert c.params["COM_OBL_RC_ACT"] == 5
    # Unknown: PARAM_ERROR; target system 0: nothing.
    api.link.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)
    error = api.recv("PARAM_ERROR", 2.0)
    assert error.error == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert error.param_id == "NO_SUCH_PARAM"
    api.link.mav.param_set_send(0, 1, b"COM_OF_LOSS_T", 0.5, 9)
    assert api.recv("PARAM_VALUE", 0.7) is None
    assert c.params["COM_OF_LOSS_T"] == 1.0
    # READ by name and by index.
    api.link.mav.param_request_read_send(1, 1, b"COM_DISARM_LAND", -1)
    m = api.recv("PARAM_VALUE", 2.0)
    assert (m.param_id, m.param_value) == ("COM_DISARM_LAND", 2.0)
    api.link.mav.param_request_read_send(1, 1, b"", 0)
    assert api.recv("PARAM_VALUE", 2.0).param_id == names[0]


def test_wire_common_client_sequence(px4_vehicle):
    """As a common client library does it: one set-point, arm, offboard at
    once; climb; stop → Return (Position mode with no RC is NAV_RCL_ACT's
    action); resume → offboard; land through the
    command; then take off through the command and land again."""
    endpoint, api, gcs = px4_vehicle
    heartbeat(api)
    assert api.mode(3.0)[:2] == ("LOITER", False)
    api.setpoint(vz=-1.0)
    assert api.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert api.command(mavlink.MAV_CMD_DO_SET_MODE, *OFFBOARD) == 0
    hb = api.stream(1.0, vz=-1.0, collect="HEARTBEAT")
    assert api.link.messages["LOCAL_POSITION_NED"].z < -0.5
    assert mavutil.mode_string_v10(hb) == "OFFBOARD" and hb.base_mode & 128
    stopped = api.last_setpoint
    hb = api.recv("HEARTBEAT", 4.0,
                  lambda m: mavutil.mode_string_v10(m) == "RTL")
    assert hb is not None and hb.base_mode & 128
    assert hb.system_status == mavlink.MAV_STATE_CRITICAL
    took = time.monotonic() - stopped
    # COM_OF_LOSS_T is 1 s on the vehicle's clock (the exact timing is
    # test_rule_offboard_loss_returns_by_default_and_comes_back's, on an injected
    # clock); here only that it comes, not early, on a possibly loaded
    # machine.
    assert 0.9 <= took <= 3.0, (took, os.getloadavg())
    api.stream(0.3, vz=0.0)
    assert api.recv("HEARTBEAT", 3.0, lambda m: mavutil.mode_string_v10(
        m) == "OFFBOARD") is not None
    endpoint.commander.params["COM_DISARM_LAND"] = 0.3
    assert api.command(mavlink.MAV_CMD_NAV_LAND) == 0
    hb = api.recv("HEARTBEAT", 10.0, lambda m: not m.base_mode & 128)
    assert hb is not None
    assert api.recv("LOCAL_POSITION_NED").z == pytest.approx(0.0, abs=0.05)
    # Take-off through the command: arm in Hold, NAV_TAKEOFF to 1 m (AMSL).
    assert api.command(mavlink.MAV_CMD_DO_SET_MODE, *HOLD) == 0
    assert api.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert api.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan,
                       math.nan, math.nan, px4.HOME_ALT_M + 1.0) == 0
    assert api.recv("EXTENDED_SYS_STATE", 3.0, lambda m: m.landed_state ==
                    mavlink.MAV_LANDED_STATE_TAKEOFF) is not None
    assert api.recv("HEARTBEAT", 8.0, lambda m: mavutil.mode_string_v10(
        m) == "LOITER") is not None
    assert api.recv("LOCAL_POSITION_NED").z == pytest.approx(-1.0, abs=0.15)
    assert api.recv("EXTENDED_SYS_STATE").landed_state == \
        mavlink.MAV_LANDED_STATE_IN_AIR
    assert api.command(mavlink.MAV_CMD_NAV_LAND) == 0
    assert api.recv("HEARTBEAT", 10.0, lambda m: not m.base_mode & 128) \
        is not None


def test_wire_two_links_each_answer_their_own_peer(px4_vehicle):
    endpoint, api, gcs = px4_vehicle
    heartbeat(api)
    heartbeat(gcs, mavlink.MAV_TYPE_GCS)
    assert gcs.recv("HEARTBEAT") is not None and api.recv("HEARTBEAT")
    ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
    # A link-level command is answered on its own link only.
    assert gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE,
                       -1) == 0
    assert api.recv("COMMAND_ACK", 0.5, lambda m: m.command == 511) is None
    assert endpoint.message_interval(ATTITUDE, "gcs") is None
    assert endpoint.message_interval(ATTITUDE, "offboard") == \
        pytest.approx(0.02)
    gcs.drain()
    time.sleep(0.3)
    assert gcs.link.recv_match(type="ATTITUDE", blocking=True,
                               timeout=0.3) is None
    assert api.recv("ATTITUDE", 1.0) is not None
    # The commander's ACKs go out on every link (PX4), STATUSTEXTs too, to
    # every link whose peer's heartbeat is fresh: both clients beat again
    # (the checks above take up to about 3 s).
    heartbeat(api)
    heartbeat(gcs, mavlink.MAV_TYPE_GCS)
    gcs.drain()
    api.drain()
    gcs.link.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    for client in (gcs, api):
        got, end = [], time.monotonic() + 1.5
        while time.monotonic() < end:
            m = client.link.recv_match(type=["COMMAND_ACK", "STATUSTEXT"],
                                       blocking=True, timeout=0.05)
            if m is not None:
                got.append(m)
        acks = [(m.command, m.result, m.target_system, m.target_component)
                for m in got if m.get_type() == "COMMAND_ACK"]
        assert acks == [(400, 0, *QGC)]
        assert (6, "Armed by external command\t") in joined(
            [m for m in got if m.get_type() == "STATUSTEXT"])
    # Each link's replies go to the address its first datagram came from.
    links = endpoint.links
    assert links["gcs"].peer == gcs.link.port.getsockname()
    assert links["offboard"].peer == api.link.port.getsockname()


def test_wire_first_peer_is_kept(px4_vehicle):
    """MavlinkReceiver::run: the first datagram's sender is the partner for
    good; a later sender's command is executed, its ACK goes to the
    partner."""
    endpoint, api, gcs = px4_vehicle
    heartbeat(api)
    assert api.recv("HEARTBEAT") is not None
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    other.settimeout(0.2)
    try:
        encoder = mavlink.MAVLink(None, 254, 190)
        other.sendto(encoder.command_long_encode(
            1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            mavlink.MAVLINK_MSG_ID_ATTITUDE, 2e4, 0, 0, 0, 0, 0).pack(
                encoder), endpoint.local_address)
        ack = api.recv("COMMAND_ACK", 2.0, lambda m: m.command == 511)
        assert ack is not None and ack.target_system == 254
        with pytest.raises(socket.timeout):
            other.recv(65535)
        assert endpoint.peer == api.link.port.getsockname()
        assert endpoint.message_interval(
            mavlink.MAVLINK_MSG_ID_ATTITUDE) == pytest.approx(0.02)
    finally:
        other.close()


def test_sitl_links_default_to_px4_sitl_ports():
    import argparse
    parser = argparse.ArgumentParser()
    AddSitlArguments(parser)
    links = SitlLinks(parser.parse_args([]))
    assert links == dict(mavlink="udpout:127.0.0.1:14540",
                         mavlink_bind_port=14580,
                         gcs="udpout:127.0.0.1:14550", gcs_bind_port=18570)
    links = SitlLinks(parser.parse_args(
        ["--offboard-port", "1", "--offboard-local-port", "2",
         "--gcs-port", "3", "--gcs-local-port", "4"]))
    assert links == dict(mavlink="udpout:127.0.0.1:1", mavlink_bind_port=2,
                         gcs="udpout:127.0.0.1:3", gcs_bind_port=4)
    links = SitlLinks(parser.parse_args(["--mavlink",
                                         "udpout:127.0.0.1:9"]))
    assert links == dict(mavlink="udpout:127.0.0.1:9", mavlink_bind_port=0,
                         gcs=None, gcs_bind_port=0)
    assert SitlLinks(parser.parse_args(["--gcs-port", "0"]))["gcs"] is None
