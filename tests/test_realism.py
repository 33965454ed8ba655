"""The realistic-flight models: the motor lag and limits, the rotor and
airframe aerodynamics, the Dryden wind, and that the defaults stay ideal."""

import math

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem

from uam_drake.errors import ScenarioError
from uam_drake.plant.aerodynamics import (
    aerodynamic_wrench, ground_effect_ratio, lag_step, motor_speed_step,
    motor_step, quadratic_drag, speed_command)
from uam_drake.plant.attitude_loop import AttitudeLoop
from uam_drake.plant.attitude_loop_math import mixer_matrix
from uam_drake.plant.config import AttitudeLoopConfig, DragConfig, RotorConfig
from uam_drake.plant.rotors import Aerodynamics
from uam_drake.plant.station import MakeUamStation
from uam_drake.scenario import LoadScenario

K_F = 9.9865e-6
P_BR = [(0.21, 0, 0.05), (0, 0.21, 0.05), (-0.21, 0, 0.05), (0, -0.21, 0.05)]
SPIN = [1.0, -1.0, 1.0, -1.0]


def _attitude_loop(rotors, thrust_state=None, speeds=None):
    """The station's AttitudeLoop with ``rotors``, its input fixed at a
    level hover at rest with a zero command (so its thrust command stays
    m g / 4 each), the motors starting at ``speeds``."""
    mass = 1.24
    mixer = mixer_matrix(np.array(P_BR), np.array(SPIN), 0.016)
    loop = AttitudeLoop(AttitudeLoopConfig(), mass=mass,
                        inertia=np.diag([0.01, 0.01, 0.02]), mixer=mixer,
                        num_arm_joints=6, rotors=rotors)
    context = loop.CreateDefaultContext()
    x = np.zeros(25)
    x[0], x[6] = 1.0, 1.0
    loop.get_uam_state_input_port().FixValue(context, x)
    loop.get_base_velocity_command_input_port().FixValue(context,
                                                         np.zeros(4))
    if speeds is not None:
        loop.SetRotorSpeeds(context, speeds)
    return loop, context, mass * 9.81 / 4.0


@pytest.mark.parametrize("w0, tau_name", [(300.0, "time_constant_up"),
                                          (800.0, "time_constant_down")])
def test_motor_step_response_is_the_first_order_response(w0, tau_name):
    rotors = RotorConfig(dynamics=True)
    loop, context, hover = _attitude_loop(rotors, speeds=np.full(4, w0))
    dt, tau = 0.002, getattr(rotors, tau_name)
    wc = math.sqrt(hover / K_F)
    simulator = Simulator(loop, context)
    speeds = loop.GetOutputPort("rotor_speeds")
    thrusts = loop.GetOutputPort("rotor_thrusts")
    for k in range(0, 60, 7):
        # Mid-period: the speed held since the update at t_k, the lag's
        # response at t_k to the command held from t = −dt on.
        simulator.AdvanceTo((k + 0.5) * dt)
        expected = wc + (w0 - wc) * math.exp(-(k + 1) * dt / tau)
        np.testing.assert_allclose(speeds.Eval(context), expected,
                                   rtol=1e-9)
        np.testing.assert_allclose(thrusts.Eval(context),
                                   K_F * expected ** 2, rtol=1e-9)


def test_rotor_speed_and_thrust_are_limited():
    assert speed_command([20.0, -1.0, float("nan"), 3.0], K_F, 838.0) == \
        pytest.approx([838.0, 0.0, 0.0, math.sqrt(3.0 / K_F)])
    assert K_F * 838.0 ** 2 == pytest.approx(7.01, abs=0.01)
    # A loop asked for more than the motors give: the speeds stop at the
    # limit.
    rotors = RotorConfig(dynamics=True, max_rotor_speed=400.0)
    loop, context, hover = _attitude_loop(rotors)
    Simulator(loop, context).AdvanceTo(0.5)
    np.testing.assert_allclose(loop.GetOutputPort("rotor_speeds").Eval(
        context), 400.0, rtol=1e-6)


def test_motor_step_is_the_lag_under_the_speed_command():
    """The attitude loop's one-pass motor update gives the very floats of
    speed_command → lag_step → k_f ω², out-of-range commands included."""
    commands = [3.0, -1.0, float("nan"), 20.0, 0.0]
    speeds = [500.0, 300.0, 200.0, 800.0, 0.0]
    decays = (math.exp(-0.002 / 0.0125), math.exp(-0.002 / 0.025))
    w, f = motor_step(commands, speeds, K_F, 838.0, *decays)
    expected = lag_step(speeds, speed_command(commands, K_F, 838.0), *decays)
    assert w == expected
    assert f == [K_F * wi * wi for wi in expected]
    assert w[3] > speeds[3] and w[1] < speeds[1]


def test_motor_speed_step_picks_the_time_constant_by_direction():
    up, down = motor_speed_step([100.0, 500.0], [500.0, 100.0], 0.01,
                                0.0125, 0.025)
    assert up == pytest.approx(500.0 - 400.0 * math.exp(-0.8))
    assert down == pytest.approx(100.0 + 400.0 * math.exp(-0.4))
    assert speed_command([K_F * 400.0 ** 2], K_F, 838.0) == \
        pytest.approx([400.0])


def _independent_wrench(R, p, w, v, speeds, wind, lam, cda, rho,
                        radius=None):
    """The air's wrench from Drake's rotation and numpy's cross products."""
    z = R[:, 2]
    force, moment = np.zeros(3), np.zeros(3)
    for p_BR, omega in zip(P_BR, speeds):
        r = R @ np.array(p_BR)
        u = v + np.cross(w, r) - wind
        f = -lam * omega * (u - (u @ z) * z)
        if radius is not None:
            f += (ground_effect_ratio(p[2] + r[2], radius) - 1.0) \
                * K_F * omega ** 2 * z
        force += f
        moment += np.cross(r, f)
    u_B = R.T @ (v - wind)
    force += R @ (-0.5 * rho * np.array(cda) * np.linalg.norm(u_B) * u_B)
    return np.concatenate((moment, force))


def test_aerodynamic_wrench_against_an_independent_computation():
    rng = np.random.default_rng(3)
    R_WB = RollPitchYaw(0.2, -0.3, 1.1).ToRotationMatrix()
    p, w, v = np.array([0.3, -0.1, 0.2]), rng.normal(size=3), \
        rng.normal(size=3)
    x = np.zeros(25)
    x[0:4] = R_WB.ToQuaternion().wxyz()
    x[4:7] = p
    x[13:16], x[16:19] = w, v
    speeds = [500.0, 520.0, 480.0, 610.0]
    wind = np.array([3.0, 1.0, -0.2])
    cda = [0.02, 0.03, 0.05]
    for radius in (None, 0.127):
        wrench = aerodynamic_wrench(
            x.tolist(), speeds, P_BR, wind.tolist(), motor_constant=K_F,
            drag_coefficient=8e-5, radius=radius or 0.127,
            ground_effect=radius is not None, base_drag_area=cda,
            air_density=1.2)
        np.testing.assert_allclose(wrench, _independent_wrench(
            R_WB.matrix(), p, w, v, speeds, wind, 8e-5, cda, 1.2, radius),
            atol=1e-12)


def test_ground_effect_is_cheeseman_bennett_and_fades():
    R = 0.127
    assert ground_effect_ratio(R, R) == pytest.approx(1 / (1 - 1 / 16))
    assert ground_effect_ratio(0.0, R) == pytest.approx(4 / 3)
    assert ground_effect_ratio(2 * R, R) < 1.016
    assert quadratic_drag([[2.0, 0, 0]], 0.1, 1.2)[0] == \
        pytest.approx([-0.24, 0, 0])


def test_aerodynamics_system_reads_the_state_layout():
    """The system's wrench is the independent one of the state it reads
    (velocities after the 13 positions, arm joints in between)."""
    config = RotorConfig(rotor_drag_coefficient=8e-5)
    drag = DragConfig(base_drag_area=[0.02, 0.03, 0.05], air_density=1.2)
    system = Aerodynamics(config, drag, num_arm_joints=6,
                          rotor_positions_B=P_BR, link_indices=[],
                          period=0.01)
    context = system.CreateDefaultContext()
    R_WB = RollPitchYaw(0.1, 0.2, -0.4).ToRotationMatrix()
    x = np.arange(25, dtype=float) * 0.1
    x[0:4] = R_WB.ToQuaternion().wxyz()
    wind = np.array([2.0, -1.0, 0.5])
    thrusts = np.array([2.0, 3.0, 4.0, 5.0])
    system.GetInputPort("uam_state").FixValue(context, x)
    system.GetInputPort("wind_velocity").FixValue(context, wind)
    system.GetInputPort("rotor_thrusts").FixValue(context, thrusts)
    Simulator(system, context).AdvanceTo(0.005)
    expected = _independent_wrench(R_WB.matrix(), x[4:7], x[13:16],
                                   x[16:19], np.sqrt(thrusts / K_F), wind,
                                   8e-5, drag.base_drag_area, 1.2)
    out = system.GetOutputPort("generalized_forces").Eval(context)
    np.testing.assert_allclose(out[:6], expected, atol=1e-12)
    np.testing.assert_array_equal(out[6:], np.zeros(6))


def test_aerodynamics_system_drags_each_arm_link_in_the_wind():
    """The links' forces are quadratic_drag of each listed body origin's
    velocity relative to the air, to the bit, applied at that origin."""
    drag = DragConfig(arm_link_drag_area=0.002, air_density=1.2)
    links = [2, 5]
    system = Aerodynamics(RotorConfig(), drag, num_arm_joints=6,
                          rotor_positions_B=P_BR, link_indices=links,
                          period=0.01)
    context = system.CreateDefaultContext()
    x = np.zeros(25)
    x[0] = 1.0
    wind = np.array([2.0, -1.0, 0.5])
    rng = np.random.default_rng(3)
    velocities = [SpatialVelocity(rng.normal(size=3), rng.normal(size=3))
                  for _ in range(8)]
    system.GetInputPort("uam_state").FixValue(context, x)
    system.GetInputPort("wind_velocity").FixValue(context, wind)
    system.GetInputPort("rotor_thrusts").FixValue(context, np.full(4, 3.0))
    system.GetInputPort("body_spatial_velocities").FixValue(context,
                                                            velocities)
    Simulator(system, context).AdvanceTo(0.005)
    forces = system.GetOutputPort("spatial_forces").Eval(context)
    v = np.array([velocities[i].translational() for i in links]) - wind
    expected = quadratic_drag(v, 0.002, 1.2)
    assert [int(f.body_index) for f in forces] == links
    np.testing.assert_array_equal(
        [f.F_Bq_W.translational() for f in forces], expected)
    np.testing.assert_array_equal(
        [f.F_Bq_W.rotational() for f in forces], np.zeros((2, 3)))
    np.testing.assert_array_equal([f.p_BoBq_B for f in forces],
                                  np.zeros((2, 3)))
    # By hand for the first link: −½ ρ C_dA |v| v.
    np.testing.assert_allclose(
        forces[0].F_Bq_W.translational(),
        -0.5 * 1.2 * 0.002 * np.linalg.norm(v[0]) * v[0], rtol=1e-14)


def test_station_leans_into_the_wind_against_the_body_drag():
    """Hovering in a steady wind with body drag only: the velocity loop
    holds the vehicle still by tilting the thrust against the drag,
    m g tan θ = ½ ρ C_dA |w|²."""
    scenario = LoadScenario(text=(
        "station: {start: hovering, render_camera: false, "
        "drag: {base_drag_area: [0.1, 0.1, 0.1]}, "
        "wind: {mean_velocity: [4.0, 0.0, 0.0]}}"))
    station = MakeUamStation(scenario)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    station.GetInputPort("base_velocity_command").FixValue(context,
                                                           np.zeros(4))
    station.GetInputPort("arm_velocity_command").FixValue(context,
                                                          np.zeros(6))
    simulator.AdvanceTo(12.0)
    x = station.GetOutputPort("ground_truth.uam_state").Eval(context)
    rpy = RollPitchYaw(Quaternion(x[0:4] / np.linalg.norm(x[0:4]))).vector()
    drag = 0.5 * 1.225 * 0.1 * 16.0
    weight = station.half.mass * 9.81
    assert np.linalg.norm(x[16:19]) < 0.01
    # The air pushes along +x: the thrust leans back (pitch < 0).
    assert rpy[1] == pytest.approx(-math.atan(drag / weight), rel=0.05)
    assert abs(rpy[0]) < 0.01


def test_defaults_are_the_ideal_station():
    station = MakeUamStation(LoadScenario(text="station: {render_camera: "
                                          "false}"))
    names = {s.get_name() for s in station.GetSystems()}
    assert "aerodynamics" not in names
    assert "measurement_model" not in names
    assert not station.half.attitude.HasOutputPort("rotor_speeds")
    context = station.CreateDefaultContext()
    np.testing.assert_array_equal(station.GetOutputPort(
        "ground_truth.wind_velocity").Eval(context), np.zeros(3))


@pytest.mark.parametrize("text, key", [
    ("station: {rotors: {time_constant_up: 0}}",
     "station.rotors.time_constant_up"),
    ("station: {rotors: {rotor_drag_coefficient: -1}}",
     "station.rotors.rotor_drag_coefficient"),
    ("station: {drag: {base_drag_area: [0.1, 0.1]}}",
     "station.drag.base_drag_area"),
    ("station: {drag: {arm_link_drag_area: -0.1}}",
     "station.drag.arm_link_drag_area"),
    ("station: {wind: {turbulence: gusty}}", "station.wind.turbulence"),
    ("station: {wind: {turbulence: dryden}}", "station.wind.mean_velocity"),
    ("station: {wind: {mean_velocity: [1, 2]}}",
     "station.wind.mean_velocity"),
    ("station: {wind: {period: 0}}", "station.wind.period"),
    ("station: {sensors: {imu_rate: 0}}", "station.sensors.imu_rate"),
    ("station: {sensors: {odometry_noise_std: -1}}",
     "station.sensors.odometry_noise_std"),
    ("station: {sensors: {odometry_latency: 2}}",
     "station.sensors.odometry_latency"),
    ("station: {camera_latency: -0.01}", "station.camera_latency"),
])
def test_bad_realism_values_fail_at_load(text, key):
    pattern = key.replace(".", r"\.")
    with pytest.raises(ScenarioError, match=pattern):
        LoadScenario(text=text)


def _band_spectra(y, dt, segment, edges):
    """Per non-overlapping Hann-windowed segment, the mean one-sided PSD
    [per rad/s] in each frequency band: (segments, bands, components)."""
    window = np.hanning(segment)
    omega = 2 * np.pi * np.fft.rfftfreq(segment, dt)
    bands = [(omega >= lo) & (omega < hi) for lo, hi in zip(edges[:-1],
                                                            edges[1:])]
    out = []
    for s in range(0, len(y) - segment + 1, segment):
        X = np.fft.rfft(y[s:s + segment] * window[:, None], axis=0)
        P = np.abs(X) ** 2 * 2 * dt / (window ** 2).sum() / (2 * np.pi)
        out.append([P[b].mean(axis=0) for b in bands])
    return np.array(out), omega, bands


def test_dryden_spectrum_matches_the_analytic_psd():
    from uam_drake.plant.dryden import (
        dryden_filters, dryden_parameters, dryden_psd)
    dt, speed, w20 = 0.01, 3.0, 3.0
    filters = dryden_filters(3.048, w20, speed, dt)
    y = filters.sample(2 ** 18, np.random.default_rng(11))
    sigmas, lengths = dryden_parameters(3.048, w20)
    edges = np.geomspace(0.5, 30.0, 9)
    spectra, omega, bands = _band_spectra(y, dt, 4096, edges)
    mean = spectra.mean(axis=0)
    # The sampling error of each band's mean over independent segments.
    error = spectra.std(axis=0, ddof=1) / math.sqrt(len(spectra))
    for axis in range(3):
        psd = dryden_psd(omega, sigmas[axis], lengths[axis], speed,
                         axis == 0)
        for k, band in enumerate(bands):
            analytic = psd[band].mean()
            assert abs(mean[k, axis] - analytic) < 4.0 * error[k, axis] \
                + 0.02 * analytic, (axis, edges[k])
    # And the variances are the MIL-F-8785C intensities.
    np.testing.assert_allclose(y.std(axis=0), sigmas, rtol=0.1)
    np.testing.assert_allclose(np.sqrt(np.diag(filters.C @ filters.P
                                               @ filters.C.T)), sigmas,
                               rtol=1e-9)


def test_dryden_wind_system_is_seeded_and_follows_its_filters():
    from uam_drake.plant.config import WindConfig
    from uam_drake.plant.wind import DrydenWind, wind_axes

    config = WindConfig(mean_velocity=[3.0, 4.0, 0.0], turbulence="dryden")
    runs = []
    for seed in (5, 5, 6):
        wind = DrydenWind(config, seed)
        context = wind.CreateDefaultContext()
        simulator = Simulator(wind, context)
        samples = []
        for k in range(1, 40):
            simulator.AdvanceTo(k * config.period - 1e-6)
            samples.append(wind.GetOutputPort("wind_velocity").Eval(
                context).copy())
        runs.append(np.array(samples))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0] - runs[2]).max() > 1e-3
    # The turbulence lies in the axes of the mean wind, around it.
    R = wind_axes(config.mean_velocity)
    np.testing.assert_allclose(R[:, 0], [0.6, 0.8, 0.0])
    assert np.abs(runs[0] - [3.0, 4.0, 0.0]).max() < 5.0


def test_linearization_includes_the_motor_states():
    from uam_drake.analysis.linearization import (
        FindServoEquilibrium, LinearizeLoop, MakeServoClosedLoop,
        StateNames)
    scenario = LoadScenario(text="station: {rotors: {dynamics: true}}")
    loop = MakeServoClosedLoop(scenario)
    motors = loop.slices["motors"]
    assert StateNames(loop)[motors] == [f"ω_r{i}" for i in range(4)]
    equilibrium = FindServoEquilibrium(loop)
    assert equilibrium.residual < 1e-8
    A = LinearizeLoop(loop, equilibrium.x).A()
    r = scenario.station.rotors
    tau = 0.5 * (r.time_constant_up + r.time_constant_down)
    np.testing.assert_allclose(np.diag(A[motors, motors]), -1.0 / tau,
                               rtol=1e-9)
    # The motors' speeds are at hover: k_f ω² carries the weight.
    thrust = r.motor_constant * equilibrium.x[motors] ** 2
    assert thrust.sum() == pytest.approx(loop.mass * 9.81, rel=1e-6)
    assert np.linalg.eigvals(A).real.max() < 1e-6


# ----------------------------------------------------------------------------
# Sensors and latency.

def test_image_delivery_stamps_the_exposure_and_delays_by_the_latency():
    from pydrake.common.value import AbstractValue
    from pydrake.systems.sensors import ImageRgba8U
    from uam_drake.sensors.camera import ImageDelivery

    period, latency = 0.05, 0.03
    delivery = ImageDelivery(4, 3, period, latency)
    context = delivery.CreateDefaultContext()
    frames = []
    for value in (10, 20, 30):
        image = ImageRgba8U(4, 3)
        image.mutable_data[:] = value
        frames.append(image)
    port = delivery.GetInputPort("exposed_image")
    port.FixValue(context, AbstractValue.Make(frames[0]))
    simulator = Simulator(delivery, context)
    stamp = delivery.GetOutputPort("exposure_time")
    image = delivery.GetOutputPort("rgb_image")
    simulator.AdvanceTo(0.5 * latency)
    assert stamp.Eval(context)[0] == -latency
    assert image.Eval(context).data.max() == 0
    for k in range(3):
        # The camera's hold shows frame k from its exposure at k·period.
        port.FixValue(context, AbstractValue.Make(frames[k]))
        simulator.AdvanceTo(k * period + latency + 1e-6)
        assert stamp.Eval(context)[0] == pytest.approx(k * period,
                                                       abs=1e-12)
        assert image.Eval(context).data.min() == 10 * (k + 1)
    with pytest.raises(ValueError, match="latency"):
        ImageDelivery(4, 3, period, period)


def test_station_delivers_the_exposed_image_latency_later():
    """The rendered image of a station with camera latency L at t_k + L is
    the one the same station without latency shows at t_k."""
    images = {}
    for latency in (0.0, 0.03):
        station = MakeUamStation(LoadScenario(text=(
            "station: {start: hovering, camera_rate: 20.0, "
            f"camera_latency: {latency}}}")))
        simulator = Simulator(station)
        context = simulator.get_mutable_context()
        station.GetInputPort("base_velocity_command").FixValue(
            context, [0.3, 0.0, 0.0, 0.3])
        station.GetInputPort("arm_velocity_command").FixValue(
            context, np.full(6, 0.2))
        simulator.AdvanceTo(0.10 + latency + 0.001)
        images[latency] = station.GetOutputPort("camera.rgb_image").Eval(
            context).data.copy()
        if latency > 0:
            assert station.GetOutputPort(
                "ground_truth.camera_exposure_time").Eval(
                    context)[0] == pytest.approx(0.10)
    assert np.array_equal(images[0.0], images[0.03])


class _RampState(LeafSystem):
    """A UAM state whose p_WB x grows at 1 m/s and whose roll is 0.1 rad."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorOutputPort("x", 25, self._calc)

    def _calc(self, context, output):
        x = np.zeros(25)
        x[0:4] = RollPitchYaw(0.1, 0.0, 0.0).ToQuaternion().wxyz()
        x[4] = context.get_time()
        x[13:16] = [0.0, 0.0, 0.5]
        output.SetFromVector(x)


def _measured(config, times, seed=0):
    from pydrake.systems.framework import DiagramBuilder
    from uam_drake.sensors.measurement_model import MeasurementModel

    builder = DiagramBuilder()
    ramp = builder.AddSystem(_RampState())
    model = builder.AddSystem(MeasurementModel(
        config, num_arm_joints=6, seed=seed, initial_position=[-1, 0, 0]))
    builder.Connect(ramp.get_output_port(), model.GetInputPort("uam_state"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    sub = model.GetMyContextFromRoot(context)
    out = []
    for t in times:
        simulator.AdvanceTo(t)
        out.append([model.GetOutputPort(name).Eval(sub).copy() for name in
                    ("base_position", "base_attitude",
                     "base_angular_velocity")])
    return out


@pytest.mark.parametrize("latency", [0.005, 0.01, 0.023])
def test_odometry_is_sampled_and_delivered_its_latency_later(latency):
    from uam_drake.sensors.config import StationSensorConfig
    config = StationSensorConfig(
        enabled=True, odometry_rate=100.0, odometry_latency=latency,
        odometry_noise_std=0.0, attitude_noise_std=0.0,
        attitude_bias_std=0.0, gyro_noise_std=0.0, gyro_bias_std=0.0)
    # Times away from the events (Drake updates at an event's time only
    # when it steps past it).
    def near_event(t):
        return min(abs(u / 0.01 - round(u / 0.01)) for u in (t, t - latency))

    times = [t for t in np.arange(0.0004, 0.2, 0.0031)
             if near_event(t) > 1e-4]
    for t, (p, rpy, gyro) in zip(times, _measured(config, times)):
        # The newest sample k T with k T + latency ≤ t; x = k T.
        k = math.floor((t - latency) / 0.01 + 1e-9)
        expected = k * 0.01 if k >= 0 else -1.0
        assert p[0] == pytest.approx(expected, abs=1e-12), t
        np.testing.assert_allclose(rpy, [0.1, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(
            gyro, RollPitchYaw(0.1, 0, 0).ToRotationMatrix().matrix().T
            @ [0, 0, 0.5], atol=1e-12)


def test_sensor_noise_and_bias_are_seeded_with_their_sizes():
    from uam_drake.sensors.config import StationSensorConfig
    config = StationSensorConfig(enabled=True, odometry_latency=0.0,
                                 attitude_bias_std=0.0, gyro_bias_std=0.0)
    times = np.arange(0.0001, 4.0, 0.01)
    runs = [_measured(config, times, seed) for seed in (1, 1, 2)]
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(*runs[:2]))
    p = np.array([r[0][0] for r in runs[0]])
    rpy = np.array([r[1] for r in runs[0]])
    position_noise = p - np.floor(times / 0.01 + 1e-9) * 0.01
    assert position_noise.std() == pytest.approx(0.001, rel=0.15)
    assert rpy[:, 0].std() == pytest.approx(0.002, rel=0.15)
    # The bias: constant over a run, different between seeds.
    biased = StationSensorConfig(enabled=True, attitude_noise_std=0.0)
    a = np.array([r[1] for r in _measured(biased, times[:50], 1)])
    b = np.array([r[1] for r in _measured(biased, times[:50], 2)])
    assert np.ptp(a, axis=0).max() < 1e-12
    assert np.abs(a[0] - b[0]).max() > 1e-4


def test_predicted_control_points_follow_the_camera_motion():
    from uam_drake.control.latency import predict_control_points
    from pydrake.math import RigidTransform
    c = np.array([[0.1, 0.0, 0.6], [-0.1, 0.05, 0.7], [0.0, -0.1, 0.65],
                  [0.05, 0.05, 0.5]])
    twist = np.array([0.1, -0.05, 0.2, 0.3, -0.2, 0.1])

    def errors(age):
        # The camera moved by the twist over age (to first order in the
        # rotation's parametrization); world points seen from it.
        X = RigidTransform(RollPitchYaw(*(twist[3:] * age)),
                           twist[:3] * age)
        exact = X.inverse().multiply(c.T).T
        return (np.abs(predict_control_points(c, twist, age) - exact).max(),
                np.abs(c - exact).max())

    (e1, moved), (e2, _) = errors(0.03), errors(0.015)
    # A first-order prediction: its error is of second order in the age.
    assert e1 < 0.05 * moved
    assert 0.2 < e2 / e1 < 0.3


def test_camera_latency_must_fit_in_the_camera_period():
    from uam_drake.mission.diagram import MakeMissionDiagram
    scenario = LoadScenario(text="station: {camera_latency: 0.048}")
    with pytest.raises(ScenarioError, match="station.camera_latency"):
        MakeMissionDiagram(scenario)


# ----------------------------------------------------------------------------
# Scenarios.

def test_sweep_draws_the_wind_direction_and_with_a_flag_its_speed():
    from uam_drake.analysis.sweep import RandomMission, RandomWind
    base = LoadScenario("realistic.yaml")
    speed = math.hypot(*base.station.wind.mean_velocity[:2])
    winds = [RandomWind(RandomMission(base, s), s).station.wind
             for s in range(20)]
    for wind in winds:
        assert math.hypot(*wind.mean_velocity[:2]) == pytest.approx(speed)
    angles = [math.atan2(w.mean_velocity[1], w.mean_velocity[0])
              for w in winds]
    assert np.ptp(angles) > 4.0
    # Seeded, and the mission's own draws are those without the wind draw.
    again = RandomWind(RandomMission(base, 3), 3)
    assert again.station.wind.mean_velocity == winds[3].mean_velocity
    assert again.mission.waypoints == RandomMission(base, 3).mission.waypoints
    fast = [math.hypot(*RandomWind(RandomMission(base, s), s, speed=True)
                       .station.wind.mean_velocity[:2]) for s in range(20)]
    assert 0.5 * speed <= min(fast) < max(fast) <= 1.5 * speed
    assert np.ptp(fast) > 0.5 * speed
    calm = RandomWind(LoadScenario(), 3)
    assert calm.station.wind.mean_velocity == [0.0, 0.0, 0.0]


def test_realistic_mission_converges():
    from uam_drake.mission.diagram import RunMission
    from uam_drake.scenario import WithFeatureSource
    scenario = WithFeatureSource(LoadScenario("realistic.yaml"),
                                 "ground_truth")
    assert math.hypot(*scenario.station.wind.mean_velocity[:2]) >= 3.0
    result = RunMission(scenario, duration=40.0)
    summary = result.summary()
    assert summary["success"], summary
    assert summary["final_position_error"] < 0.05
    assert summary["controller_faults"] == 0
    # Through the precision hold in the gusts (issue target: RMS ≤ 2 cm).
    assert summary["hold_rms_position_error"] < 0.02
    assert summary["wind_speed_mean"] > 2.0
