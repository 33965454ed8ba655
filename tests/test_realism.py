"""The realistic-flight models: the motor lag and limits, the rotor and
airframe aerodynamics, the Dryden wind, and that the defaults stay ideal."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from uam_drake.errors import ScenarioError
from uam_drake.plant.aerodynamics import (
    ground_effect_ratio, motor_speed_step, quadratic_drag, rotor_wrench,
    speed_command)
from uam_drake.plant.config import DragConfig, RotorConfig
from uam_drake.plant.rotors import RotorAerodynamics
from uam_drake.plant.station import MakeUamStation
from uam_drake.scenario import LoadScenario

K_F = 9.9865e-6
P_BR = [(0.21, 0, 0.05), (0, 0.21, 0.05), (-0.21, 0, 0.05), (0, -0.21, 0.05)]
SPIN = [1.0, -1.0, 1.0, -1.0]


def _rotor_system(dynamics=True, period=0.002, initial_thrust=3.0):
    config = RotorConfig(dynamics=dynamics)
    system = RotorAerodynamics(
        config, DragConfig(), num_arm_joints=6, rotor_positions_B=P_BR,
        spin=SPIN, moment_ratio=0.016, period=period,
        initial_thrust=initial_thrust)
    context = system.CreateDefaultContext()
    x = np.zeros(25)
    x[0] = 1.0
    x[6] = 1.0
    system.GetInputPort("uam_state").FixValue(context, x)
    system.GetInputPort("wind_velocity").FixValue(context, np.zeros(3))
    return config, system, context


@pytest.mark.parametrize("thrust, tau_name", [(6.0, "time_constant_up"),
                                              (0.5, "time_constant_down")])
def test_motor_step_response_is_the_first_order_response(thrust, tau_name):
    config, system, context = _rotor_system()
    dt, tau = 0.002, getattr(config, tau_name)
    w0 = math.sqrt(3.0 / K_F)
    wc = math.sqrt(thrust / K_F)
    system.GetInputPort("rotor_thrust_commands").FixValue(
        context, np.full(4, thrust))
    simulator = Simulator(system, context)
    speeds = system.GetOutputPort("rotor_speeds")
    for k in range(0, 60, 7):
        # Mid-period: the speed held since the update at t_k, the lag's
        # response at t_k to the command held from t = −dt on.
        simulator.AdvanceTo((k + 0.5) * dt)
        expected = wc + (w0 - wc) * math.exp(-(k + 1) * dt / tau)
        np.testing.assert_allclose(speeds.Eval(context), expected,
                                   rtol=1e-12)
    # The thrust is k_f ω² of the speed.
    np.testing.assert_allclose(
        system.GetOutputPort("rotor_thrusts").Eval(context),
        K_F * speeds.Eval(context) ** 2, rtol=1e-12)


def test_rotor_speed_and_thrust_are_limited():
    config, system, context = _rotor_system(dynamics=False)
    system.GetInputPort("rotor_thrust_commands").FixValue(
        context, [20.0, -1.0, float("nan"), 3.0])
    Simulator(system, context).AdvanceTo(0.001)
    w = system.GetOutputPort("rotor_speeds").Eval(context)
    np.testing.assert_allclose(w, [838.0, 0.0, 0.0, math.sqrt(3.0 / K_F)])
    assert K_F * 838.0 ** 2 == pytest.approx(7.01, abs=0.01)


def test_motor_speed_step_picks_the_time_constant_by_direction():
    up, down = motor_speed_step([100.0, 500.0], [500.0, 100.0], 0.01,
                                0.0125, 0.025)
    assert up == pytest.approx(500.0 - 400.0 * math.exp(-0.8))
    assert down == pytest.approx(100.0 + 400.0 * math.exp(-0.4))
    assert speed_command([K_F * 400.0 ** 2], K_F, 838.0) == \
        pytest.approx([400.0])


def _independent_wrench(R, p, w, v, speeds, wind, lam, cda, rho):
    """The rotor wrench from Drake's rotation and numpy's cross products."""
    z = R[:, 2]
    force, moment = np.zeros(3), np.zeros(3)
    for p_BR, s, omega in zip(P_BR, SPIN, speeds):
        r = R @ np.array(p_BR)
        thrust = K_F * omega ** 2
        u = v + np.cross(w, r) - wind
        f = thrust * z - lam * omega * (u - (u @ z) * z)
        force += f
        moment += np.cross(r, f) + s * 0.016 * thrust * z
    u_B = R.T @ (v - wind)
    force += R @ (-0.5 * rho * np.array(cda) * np.linalg.norm(u_B) * u_B)
    return np.concatenate((moment, force))


def test_rotor_wrench_against_an_independent_computation():
    rng = np.random.default_rng(3)
    R_WB = RollPitchYaw(0.2, -0.3, 1.1).ToRotationMatrix()
    p, w, v = np.array([0.3, -0.1, 1.2]), rng.normal(size=3), \
        rng.normal(size=3)
    x = np.zeros(25)
    x[0:4] = R_WB.ToQuaternion().wxyz()
    x[4:7] = p
    x[13:16], x[16:19] = w, v
    speeds = [500.0, 520.0, 480.0, 610.0]
    wind = np.array([3.0, 1.0, -0.2])
    cda = [0.02, 0.03, 0.05]
    wrench, thrusts = rotor_wrench(
        x.tolist(), speeds, P_BR, SPIN, wind.tolist(), motor_constant=K_F,
        moment_ratio=0.016, drag_coefficient=8e-5, radius=0.127,
        ground_effect=False, base_drag_area=cda, air_density=1.2)
    np.testing.assert_allclose(wrench, _independent_wrench(
        R_WB.matrix(), p, w, v, speeds, wind, 8e-5, cda, 1.2), atol=1e-12)
    np.testing.assert_allclose(thrusts, K_F * np.array(speeds) ** 2)


def test_ground_effect_is_cheeseman_bennett_and_fades():
    R = 0.127
    assert ground_effect_ratio(R, R) == pytest.approx(1 / (1 - 1 / 16))
    assert ground_effect_ratio(0.0, R) == pytest.approx(4 / 3)
    assert ground_effect_ratio(2 * R, R) < 1.016
    assert quadratic_drag([[2.0, 0, 0]], 0.1, 1.2)[0] == \
        pytest.approx([-0.24, 0, 0])


def test_rotor_model_wrench_reaches_the_plant_as_the_base_wrench():
    """The generalized forces [τ_W, f_W] on the floating base act as the
    same spatial force at B's origin would (the Propeller's path)."""
    scenario = LoadScenario(text=(
        "station: {start: hovering, render_camera: false, "
        "rotors: {dynamics: false}, drag: {base_drag_area: [0, 0, 1e-9]}}"))
    station = MakeUamStation(scenario)
    assert station.half.rotors.get_name() == "rotor_aerodynamics"
    ideal = MakeUamStation(LoadScenario(
        text="station: {start: hovering, render_camera: false}"))
    finals = []
    for s in (station, ideal):
        simulator = Simulator(s)
        context = simulator.get_mutable_context()
        s.GetInputPort("base_velocity_command").FixValue(
            context, [0.3, 0, 0, 0.2])
        s.GetInputPort("arm_velocity_command").FixValue(context,
                                                        np.zeros(6))
        simulator.AdvanceTo(2.0)
        finals.append(s.GetOutputPort("ground_truth.uam_state").Eval(
            context).copy())
    # The same flight, the rotor model one plant step behind the ideal.
    np.testing.assert_allclose(finals[0][:7], finals[1][:7], atol=5e-3)
    np.testing.assert_allclose(finals[0][13:19], finals[1][13:19],
                               atol=2e-2)
    assert np.linalg.norm(finals[0][16:19]) > 0.25


def test_defaults_are_the_ideal_station():
    station = MakeUamStation(LoadScenario(text="station: {render_camera: "
                                          "false}"))
    assert station.half.rotors.get_name() == "propellers"
    names = {s.get_name() for s in station.GetSystems()}
    assert not names & {"rotor_aerodynamics", "arm_drag"}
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
])
def test_bad_realism_values_fail_at_load(text, key):
    pattern = key.replace(".", r"\.")
    with pytest.raises(ScenarioError, match=pattern):
        LoadScenario(text=text)


def test_rotor_system_reads_the_state_layout():
    """The system's wrench is the independent one of the state it reads
    (velocities after the 13 positions, arm joints in between)."""
    config = RotorConfig(dynamics=False, rotor_drag_coefficient=8e-5)
    drag = DragConfig(base_drag_area=[0.02, 0.03, 0.05], air_density=1.2)
    system = RotorAerodynamics(
        config, drag, num_arm_joints=6, rotor_positions_B=P_BR, spin=SPIN,
        moment_ratio=0.016, period=0.002, initial_thrust=3.0)
    context = system.CreateDefaultContext()
    R_WB = RollPitchYaw(0.1, 0.2, -0.4).ToRotationMatrix()
    x = np.arange(25, dtype=float) * 0.1
    x[0:4] = R_WB.ToQuaternion().wxyz()
    wind = np.array([2.0, -1.0, 0.5])
    system.GetInputPort("uam_state").FixValue(context, x)
    system.GetInputPort("wind_velocity").FixValue(context, wind)
    system.GetInputPort("rotor_thrust_commands").FixValue(
        context, [2.0, 3.0, 4.0, 5.0])
    Simulator(system, context).AdvanceTo(0.001)
    speeds = np.sqrt(np.array([2.0, 3.0, 4.0, 5.0]) / K_F)
    expected = _independent_wrench(R_WB.matrix(), x[4:7], x[13:16],
                                   x[16:19], speeds, wind, 8e-5,
                                   drag.base_drag_area, 1.2)
    out = system.GetOutputPort("generalized_forces").Eval(context)
    np.testing.assert_allclose(out[:6], expected, atol=1e-12)
    np.testing.assert_array_equal(out[6:], np.zeros(6))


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
