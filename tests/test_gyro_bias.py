"""The attitude gate's gyro bias estimate (uam_drake.control.attitude_gate,
docs/faults.md §2.4): the filter against its closed form on a still
vehicle, spikes and the reading's own offset kept out of it, and a mission
whose gyro carries a bias that, uncorrected, holds the servo short of the
goal (the controller's J̄_S ϖ cancels a rotation that never happens)."""

import numpy as np
import pytest
import yaml
from pydrake.systems.framework import BasicVector

from uam_drake.control.attitude_gate import AttitudeGate, gyro_bias_step
from uam_drake.control.supervisor import LANDED, SERVO
from uam_drake.mission.diagram import RunMission
from uam_drake.scenario import LoadScenario, ScenarioDirectory, ScenarioError
from uam_drake.sensors.config import StationSensorConfig
from uam_drake.sensors.measurement_model import MeasurementModel

PERIOD = 0.05


def _step(gate, context, t, reading, gyro):
    context.SetTime(t)
    gate.GetInputPort("base_attitude").FixValue(context, reading)
    gate.GetInputPort("base_angular_velocity").FixValue(context, gyro)
    values = context.get_discrete_state().Clone()
    gate.CalcForcedDiscreteVariableUpdate(context, values)
    context.SetDiscreteState(values)


def test_a_still_vehicle_teaches_the_gate_its_gyro_bias():
    tau = 2.0
    gate = AttitudeGate(tolerance=0.05, resync_frames=10, period=PERIOD,
                        bias_time_constant=tau)
    context = gate.CreateDefaultContext()
    # A tilted, still vehicle: the reading is off by a constant (its own
    # bias), the gyro reads its bias only.
    attitude = np.array([0.08, -0.12, 2.0]) + np.array([0.01, -0.02, 0.03])
    b = np.array([0.006, -0.004, 0.002])
    g = PERIOD / tau
    for k in range(60):
        _step(gate, context, k * PERIOD, attitude, b)
    # The first update has nothing to compare with; every later one closes
    # dt/τ of the gap: b (1 − (1 − dt/τ)^(k − 1)).
    estimate = gate.GetOutputPort("gyro_bias").Eval(context)
    np.testing.assert_allclose(estimate, b * (1 - (1 - g) ** 59), rtol=1e-9)
    np.testing.assert_allclose(
        gate.GetOutputPort("base_angular_velocity").Eval(context),
        b - estimate, rtol=1e-9)
    # A spike is rejected and teaches nothing; the reading comes back and
    # the filter goes on where it was.
    _step(gate, context, 60 * PERIOD, attitude + [0.3, 0.0, 0.0], b)
    np.testing.assert_array_equal(
        gate.GetOutputPort("gyro_bias").Eval(context), estimate)
    for k in range(61, 400):
        _step(gate, context, k * PERIOD, attitude, b)
    np.testing.assert_allclose(gate.GetOutputPort("gyro_bias").Eval(context),
                               b, atol=1e-6)


def test_the_bias_step_is_the_gap_between_the_gyro_and_the_attitude_rate():
    # Level, yawing at 0.2 rad/s: roll-pitch-yaw rates are the body rates.
    # The gyro (less the estimate) said 0.25 rad/s over 0.1 s; the attitude
    # turned 0.02 rad: the estimate grows by dt/τ of the 0.05 rad/s excess.
    bias = gyro_bias_step([0.0, 0.0, 0.01], reading=[0.0, 0.0, 1.02],
                          predicted=[0.0, 0.0, 1.025], dt=0.1,
                          time_constant=2.0)
    np.testing.assert_allclose(bias, [0.0, 0.0, 0.01 + 0.05 * 0.05],
                               atol=1e-12)
    # No time, no step; an infinite time constant learns nothing.
    assert gyro_bias_step([1.0, 2.0, 3.0], [0, 0, 1], [0, 0, 0], 0.0,
                          1.0).tolist() == [1.0, 2.0, 3.0]
    assert gyro_bias_step([0.0, 0.0, 0.0], [0, 0, 1], [0, 0, 0], 0.05,
                          np.inf).tolist() == [0.0, 0.0, 0.0]


def _station_gyro_bias(scenario) -> np.ndarray:
    """The bias the station's measurement model adds to the gyro: its
    reading of a vehicle at rest without noise."""
    config = StationSensorConfig(**{
        **vars(scenario.station.sensors), "gyro_noise_std": 0.0})
    model = MeasurementModel(config, num_arm_joints=6, seed=scenario.seed,
                             initial_position=[0.0, 0.0, 0.0])
    context = model.CreateDefaultContext()
    state = np.zeros(25)
    state[0] = 1.0
    model.GetInputPort("uam_state").FixValue(context, BasicVector(state))
    return model.GetOutputPort("base_angular_velocity").Eval(context)


@pytest.mark.xdist_group("gyro bias mission")
def test_a_biased_gyro_does_not_hold_the_servo_short_of_its_goal():
    data = yaml.safe_load((ScenarioDirectory() / "default.yaml").read_text())
    data["vision"]["feature_source"] = "ground_truth"
    data["station"]["render_camera"] = False
    data["mission"].update(hold_duration=0.0, servo_timeout=40.0)
    # Seed 0 draws a bias of (5.2, 8.9, 0.2) mrad/s at this scale: with
    # the servo's gain of 0.3 /s its roll-pitch part, uncorrected, balances
    # an orientation error of about 30 mrad, over the 26 mrad tolerance.
    data["station"]["sensors"] = dict(enabled=True, gyro_bias_std=0.008)
    s = LoadScenario(text=yaml.safe_dump(data))
    b = _station_gyro_bias(s)
    assert np.linalg.norm(b[:2]) > 0.009
    result = RunMission(s)
    summary = result.summary()
    assert summary["success"] and not summary["aborted"], summary
    assert summary["final_orientation_error"] < 0.026
    assert summary["time_to_target"] < 20.0
    assert result.phase[-1] == LANDED
    # The estimate, by the servo, is the station's bias to about the noise
    # the filter lets through (the gyro's and the attitude's, on 5 s).
    servo = np.flatnonzero(result.phase == SERVO)
    np.testing.assert_allclose(result.gyro_bias[servo[-1]], b, atol=1.5e-3)


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_a_bad_bias_time_constant_is_refused_naming_its_key(value):
    data = yaml.safe_load((ScenarioDirectory() / "default.yaml").read_text())
    data["mission"]["gyro_bias_time_constant"] = value
    with pytest.raises(ScenarioError, match="mission.gyro_bias_time_constant"):
        LoadScenario(text=yaml.safe_dump(data))
