"""Hand-computed checks of the station's math: the attitude loop step, the
mixer, the bounded arm integrator and the obstacle vectors."""

import math

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix

from uam_drake.plant.arm_servo import ArmServo, bounded_velocity_step
from uam_drake.plant.attitude_loop_math import (
    AttitudeLoopGains, attitude_step, mixer_matrix, quaternion_to_rotation,
    roll_pitch_yaw)
from uam_drake.contract import nearest_obstacle_vectors
from uam_drake.plant.config import ArmServoConfig

ROTORS = [(0.21, 0, 0.05), (0, 0.21, 0.05), (-0.21, 0, 0.05),
          (0, -0.21, 0.05)]
SPIN = [1, -1, 1, -1]
GAINS = AttitudeLoopGains(
    velocity_kp=(2.0, 2.0, 3.0), velocity_ki=(0.5, 0.5, 1.0),
    attitude_kp=1.5, attitude_kd=0.2, attitude_ki=1.0, yaw_rate_kp=0.15,
    max_tilt=math.radians(25), min_thrust=1.0, max_rotor_thrust=7.0,
    integral_limit=1.0)
INERTIA = [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.02]]


def _state(rpy=(0, 0, 0), w_W=(0, 0, 0), v_W=(0, 0, 0), m=6):
    q = RollPitchYaw(*rpy).ToQuaternion().wxyz()
    return [*q, 0, 0, 1, *([0] * m), *w_W, *v_W, *([0] * m)]


def _step(x, command, integrals=(0, 0, 0, 0, 0)):
    mixer = mixer_matrix(np.array(ROTORS), SPIN, 0.016)
    return attitude_step(x, 13, command, list(integrals), 1.24, INERTIA,
                         np.linalg.inv(mixer).tolist(), GAINS, 0.001)


def test_rotations_match_drake():
    rpy = RollPitchYaw(0.3, -0.2, 1.1)
    R = quaternion_to_rotation(rpy.ToQuaternion().wxyz())
    np.testing.assert_allclose(R, rpy.ToRotationMatrix().matrix(),
                               atol=1e-12)
    np.testing.assert_allclose(roll_pitch_yaw(R), [0.3, -0.2, 1.1],
                               atol=1e-12)


def test_mixer_hand_computed():
    A = mixer_matrix(np.array(ROTORS), SPIN, 0.016)
    np.testing.assert_allclose(A, [[1, 1, 1, 1], [0, 0.21, 0, -0.21],
                                   [-0.21, 0, 0.21, 0],
                                   [0.016, -0.016, 0.016, -0.016]])


def test_hover_equilibrium_gives_equal_rotor_thrusts():
    f, integrals = _step(_state(), [0, 0, 0, 0])
    np.testing.assert_allclose(f, [1.24 * 9.81 / 4] * 4, rtol=1e-12)
    np.testing.assert_allclose(integrals, 0.0, atol=1e-15)


def test_forward_command_pitches_nose_down_via_rear_rotor():
    # ν_x > 0 in B: the loop asks for +x force, i.e. a positive pitch (nose
    # down, Drake's RPY about +y): more thrust at the back (rotor_2).
    f, _ = _step(_state(), [1.0, 0, 0, 0])
    assert f[2] > f[0]
    assert f[1] == pytest.approx(f[3])


def test_yaw_rate_command_uses_drag_moments():
    f, _ = _step(_state(), [0, 0, 0, 1.0])
    # +τ_z needs more of the CW rotors (0, 2), whose drag pushes +z.
    assert f[0] == pytest.approx(f[2]) and f[1] == pytest.approx(f[3])
    assert f[0] > f[1]
    tau_z = 0.016 * (f[0] - f[1] + f[2] - f[3])
    assert tau_z == pytest.approx(0.15 * 1.0, rel=1e-9)


def test_roll_error_torque_hand_computed():
    # Rolled by 0.1 rad with a vertical thrust wish: τ_x = −K_R sin(0.1)
    # (geometric error of a pure roll is sin θ about x).
    x = _state(rpy=(0.1, 0, 0))
    f, _ = _step(x, [0, 0, 0, 0])
    tau_x = 0.21 * (f[1] - f[3])
    # The desired attitude is level only up to the velocity loop, which is
    # idle (v = 0): e_R = (sin 0.1, 0, 0).
    assert tau_x == pytest.approx(-1.5 * math.sin(0.1), rel=1e-6)


def test_tilt_saturation_and_nan_command():
    f, _ = _step(_state(), [100.0, 0, 0, 0])
    assert all(0.0 <= fi <= 7.0 for fi in f)
    f_nan, _ = _step(_state(), [float("nan")] * 4)
    f_zero, _ = _step(_state(), [0, 0, 0, 0])
    assert f_nan == f_zero


def test_bounded_integrator_hand_computed():
    lower, upper = [-1.0] * 2, [1.0] * 2
    q, v = bounded_velocity_step([0.0, 0.0], [0.0, 0.0], [5.0, 0.05], lower,
                                 upper, max_velocity=1.0,
                                 max_acceleration=2.0, dt=0.01)
    # Joint 0: acceleration-limited to 2·0.01; joint 1: reaches 0.05.
    np.testing.assert_allclose(v, [0.02, 0.02])
    np.testing.assert_allclose(q, [0.0002, 0.0002])
    # Braking: at 0.1 rad/s with a·dt = 0.02 rad/s the stop takes
    # 0.02·0.01·(5+4+3+2+1) = 0.003 rad; 0.0035 rad before the limit the
    # servo keeps 0.1, 0.0025 before it it brakes by a·dt.
    q, v = bounded_velocity_step([0.9965], [0.1], [1.0], [-1.0], [1.0], 1.0,
                                 2.0, 0.01)
    assert v[0] == pytest.approx(0.1)
    q, v = bounded_velocity_step([0.9975], [0.1], [1.0], [-1.0], [1.0], 1.0,
                                 2.0, 0.01)
    assert v[0] == pytest.approx(0.08)
    q, v = bounded_velocity_step([0.0], [0.0], [float("inf")], [-1], [1], 1,
                                 2, 0.01)
    assert v == [0.0] and q == [0.0]


def test_arm_servo_respects_bounds_under_saturating_commands():
    config = ArmServoConfig(max_velocity=1.0, max_acceleration=4.0)
    lower, upper = np.full(6, -0.5), np.full(6, 0.5)
    servo = ArmServo(config, lower=lower, upper=upper, initial=np.zeros(6),
                     period=0.001)
    context = servo.CreateDefaultContext()
    servo.get_arm_velocity_command_input_port().FixValue(
        context, [50, -50, 50, -50, 3, -3])
    values = servo.AllocateDiscreteVariables()
    previous = np.zeros(6)
    for _ in range(2000):
        servo.CalcForcedDiscreteVariableUpdate(context, values)
        context.SetDiscreteState(values)
        x = servo.GetOutputPort("desired_state").Eval(context)
        q, v = x[:6], x[6:]
        assert np.all(q >= lower) and np.all(q <= upper)
        assert np.all(np.abs(v) <= 1.0 + 1e-12)
        assert np.all(np.abs(v - previous) <= 4.0 * 0.001 + 1e-12)
        previous = v
    np.testing.assert_allclose(np.abs(q), 0.5)


def test_nearest_obstacle_vectors_hand_computed():
    R_WB = RotationMatrix.MakeZRotation(np.pi / 2).matrix()
    p_WB = np.array([1.0, 0.0, 1.0])
    points = [np.array([1.0, 2.0, 1.0]), np.array([1.0, 0.5, 1.0])]
    out = nearest_obstacle_vectors(p_WB, R_WB, points, 3, 5.0).reshape(3, 3)
    # Nearest first; W's +y is B's +x after a 90° yaw.
    np.testing.assert_allclose(out[0], [0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(out[1], [2.0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(out[2], [5.0, 0, 0])
