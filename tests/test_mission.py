"""The mission supervisor's phase logic and commands, hand-checked."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from uam_drake.control import mission as m
from uam_drake.scenario import MissionConfig, SuccessCriteria

CONFIG = MissionConfig(takeoff_altitude=1.0, waypoints=[[1.0, 0.0, 1.2]],
                       in_view_frames=3, converged_frames=2,
                       lost_timeout=0.2, servo_timeout=10.0, period=0.05)
CRITERIA = SuccessCriteria()
START = m.MissionState(start_z=0.21)


def step(state, p=(0, 0, 0.21), rpy=(0, 0, 0), ok=False, error=None,
         controller_ok=True, t=0.0):
    return m.mission_step(state, t=t, p_WB=np.array(p), rpy=np.array(rpy),
                          servo_ok=ok, camera_error=error,
                          controller_ok=controller_ok, config=CONFIG,
                          criteria=CRITERIA)


def test_takeoff_then_approach_then_servo():
    s = step(START, p=(0, 0, 0.8))
    assert s.phase == m.TAKEOFF
    s = step(s, p=(0, 0, 1.2))
    assert s.phase == m.APPROACH and s.waypoint == 0
    s = step(s, p=(0.95, 0, 1.2))            # reaches the waypoint
    assert s.waypoint == 1
    for i in range(2):
        s = step(s, p=(1, 0, 1.2), ok=True)
        assert s.phase == m.APPROACH
    s = step(s, p=(1, 0, 1.2), ok=True)       # third valid frame
    assert s.phase == m.SERVO


def servo_state():
    return m.MissionState(phase=m.SERVO, start_z=0.21)


def test_marker_lost_holds_resumes_and_aborts_after_timeout():
    s = step(servo_state(), p=(1, 2, 1.5), rpy=(0, 0, 0.3), ok=False)
    assert s.phase == m.HOLD and (s.hold_x, s.hold_y, s.hold_z) == (1, 2, 1.5)
    assert s.hold_yaw == 0.3
    s = step(s, ok=True)
    assert s.phase == m.SERVO                 # resumed
    s = step(s, ok=False)
    for _ in range(4):                         # 0.2 s = 4 periods
        s = step(s, ok=False)
    assert s.phase == m.HOLD
    s = step(s, ok=False)
    assert s.phase == m.LAND and s.aborted == 1 and s.success == 0


def test_controller_fault_holds():
    s = step(servo_state(), ok=True, controller_ok=False)
    assert s.phase == m.HOLD


def test_convergence_lands_with_success_and_time():
    good = (0.01, 0.01)
    s = step(servo_state(), ok=True, error=good, t=10.0)
    assert s.phase == m.SERVO and s.converged == 1
    s = step(s, ok=True, error=(0.06, 0.0), t=10.05)   # out again: reset
    assert s.converged == 0
    s = step(s, ok=True, error=good, t=10.1)
    s = step(s, ok=True, error=good, t=10.15)
    assert s.phase == m.LAND and s.success == 1
    assert s.time_to_target == pytest.approx(10.15)
    s = step(s, p=(0, 0, 0.22))
    assert s.phase == m.LANDED


def test_touchdown_on_something_higher_ends_the_landing():
    s = m.MissionState(phase=m.LAND, start_z=0.21, last_z=0.6)
    for _ in range(19):                     # 0.95 s at rest at 0.6 m
        s = step(s, p=(0, 0, 0.6))
        assert s.phase == m.LAND
    s = step(s, p=(0, 0, 0.6))
    assert s.phase == m.LANDED


def test_servo_timeout_lands_unsuccessful():
    s = m.MissionState(phase=m.SERVO, servo_time=9.98)
    s = step(s, ok=True, error=(1.0, 1.0))
    assert s.phase == m.LAND and s.aborted == 1


def test_state_vector_roundtrip():
    s = m.MissionState(phase=m.HOLD, waypoint=2, lost_time=0.3, success=1)
    assert m.MissionState.from_vector(s.to_vector()) == s


def test_hold_command_hand_computed():
    config = MissionConfig(position_gain=1.0, cruise_speed=10.0,
                           yaw_gain=2.0)
    # Heading 90°: a target 0.5 m along +x_W is 0.5 m along −y_B.
    command = m.hold_command([0, 0, 1], [0, 0, math.pi / 2], [0.5, 0, 1],
                             math.pi / 2 + 0.1, config)
    np.testing.assert_allclose(command, [0, -0.5, 0, 0.2], atol=1e-12)
    slow = m.hold_command([0, 0, 1], [0, 0, 0], [3, 4, 1], 0.0,
                          MissionConfig(position_gain=1.0, cruise_speed=1.0))
    np.testing.assert_allclose(np.linalg.norm(slow[:3]), 1.0)


def test_estimated_camera_error_matches_the_true_pose_error(rng):
    c_T = rng.uniform(-0.1, 0.1, (4, 3))
    X_TCd = RigidTransform(RollPitchYaw(3.0, 0.1, 0.2), [0.1, 0.0, 0.6])
    X_CdC = RigidTransform(RollPitchYaw(0.01, -0.02, 0.015), [0.03, -0.02, 0.04])
    X_TC = X_TCd.multiply(X_CdC)
    c_C = X_TC.inverse().multiply(c_T.T).T
    c_Cd = X_TCd.inverse().multiply(c_T.T).T
    position, angle = m.estimated_camera_error(c_C, c_Cd)
    assert position == pytest.approx(np.linalg.norm(
        X_CdC.inverse().translation()), rel=1e-9)
    assert angle == pytest.approx(
        X_CdC.rotation().ToAngleAxis().angle(), rel=1e-9)
