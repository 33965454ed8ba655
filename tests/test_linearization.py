"""The servo closed loop with the plant in it (uam_drake.analysis.
linearization): Drake's Linearize against finite differences of the
closed-loop dynamics, the pieces against the station's and controller's own
code, the Hurwitz verdict for good and bad gains, the Lyapunov equation and
the SDP certificate."""

import math

import numpy as np
import pytest

from uam_drake.analysis.linearization import (
    COMMAND_SIZE, EstimateRegionOfAttraction, FindServoEquilibrium,
    FiniteDifferenceA, LinearizeLoop, LyapunovFunction, MakeRestStateMap,
    MakeServoClosedLoop, SampledLoop, SdpLyapunovCertificate, SplitKernel,
    attitude_loop_gains, continuous_attitude_loop)
from uam_drake.scenario import LoadScenario


@pytest.fixture(scope="module")
def scenario():
    return LoadScenario()


@pytest.fixture(scope="module")
def setup(scenario):
    loop = MakeServoClosedLoop(scenario)
    eq = FindServoEquilibrium(loop)
    A = LinearizeLoop(loop, eq.x).A()
    return loop, eq, A, SplitKernel(A)


def test_equilibrium_is_the_servo_goal_at_rest(setup):
    loop, eq, _, _ = setup
    assert eq.residual < 1e-9
    assert eq.camera_error[0] < 1e-12 and eq.camera_error[1] < 1e-12
    # The arm is (nearly) at mid-range, the base level and at rest.
    assert eq.arm_offset < 1e-3
    x = eq.x[loop.slices["plant"]]
    lay = loop.layout
    np.testing.assert_allclose(x[lay.rpy][:2], 0.0, atol=1e-15)
    np.testing.assert_allclose(x[lay.w_WB.start:], 0.0, atol=1e-15)


def test_linearize_matches_finite_differences(setup):
    loop, eq, A, _ = setup
    A_fd = FiniteDifferenceA(loop, eq.x)
    scale = np.max(np.abs(A))
    assert scale > 100.0        # the arm PD: a non-trivial matrix
    np.testing.assert_allclose(A, A_fd, rtol=0, atol=1e-7 * scale)
    # Every block the loop couples is there: the servo law feeds the base
    # (attitude loop rows) and the arm references.
    s = loop.slices
    assert np.abs(A[s["arm_reference"], s["plant"]]).max() > 1e-3
    assert np.abs(A[s["integrals"], s["plant"]]).max() > 1e-3


def test_plant_half_linearization_A_and_B(scenario, setup):
    """The plant half alone (the command as input): A and B from
    Linearize against central differences in the state and the input, and
    A_p + B_p K = A of the closed loop."""
    loop, eq, A, _ = setup
    half = MakeServoClosedLoop(scenario, closed=False)
    lin = LinearizeLoop(half, eq.x)
    A_p, B_p = lin.A(), lin.B()
    assert B_p.shape == (eq.x.size, COMMAND_SIZE)
    context = half.diagram.CreateDefaultContext()
    port = half.diagram.get_input_port(0)

    def f(x, u):
        context.SetContinuousState(x)
        port.FixValue(context, u)
        return half.diagram.EvalTimeDerivatives(context).CopyToVector()

    h = 1e-6
    u0 = np.zeros(COMMAND_SIZE)
    B_fd = np.column_stack([(f(eq.x, u0 + h * e) - f(eq.x, u0 - h * e))
                            / (2 * h) for e in np.eye(COMMAND_SIZE)])
    np.testing.assert_allclose(B_p, B_fd, rtol=0,
                               atol=1e-7 * np.abs(B_p).max())
    np.testing.assert_allclose(A_p, FiniteDifferenceA(half, eq.x), rtol=0,
                               atol=1e-7 * np.abs(A_p).max())
    K = np.zeros((COMMAND_SIZE, eq.x.size))
    plant = loop.slices["plant"]
    K[:, plant] = loop.law.command_jacobian(eq.x[plant])
    np.testing.assert_allclose(A_p + B_p @ K, A, rtol=0,
                               atol=1e-9 * np.abs(A).max())


def test_continuous_attitude_loop_matches_the_station_loop(scenario):
    """Thrusts equal attitude_step's; the integral rates are its
    increments over dt (zero while a rotor saturates)."""
    from pydrake.math import RollPitchYaw
    from uam_drake.plant.attitude_loop_math import (
        attitude_step, mixer_matrix)
    gains = attitude_loop_gains(scenario.station.attitude_loop)
    mixer = mixer_matrix(np.array([[0.21, 0, 0], [0, 0.21, 0],
                                   [-0.21, 0, 0], [0, -0.21, 0]]),
                         [1, -1, 1, -1], 0.016)
    inverse = np.linalg.inv(mixer).tolist()
    inertia = np.diag([0.012, 0.011, 0.021]).tolist()
    rng = np.random.default_rng(3)
    saturated = 0
    for k in range(60):
        big = k % 3 == 0
        rpy = rng.normal(scale=0.3 if big else 0.05, size=3)
        R = RollPitchYaw(rpy).ToRotationMatrix()
        w = rng.normal(scale=2.0 if big else 0.2, size=3)
        v = rng.normal(scale=2.0 if big else 0.2, size=3)
        command = rng.normal(scale=2.0 if big else 0.2, size=4)
        integrals = rng.uniform(-0.3, 0.3, size=5)
        x = np.zeros(25)
        x[:4] = R.ToQuaternion().wxyz()
        x[13:16], x[16:19] = w, v
        dt = 1e-3
        f_ref, new = attitude_step(x.tolist(), 13, command.tolist(),
                                   integrals.tolist(), 1.24, inertia,
                                   inverse, gains, dt)
        f, rates = continuous_attitude_loop(
            R.matrix(), w, v, command, integrals, 1.24, inertia, inverse,
            gains)
        np.testing.assert_allclose(f, f_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            rates, (np.array(new) - integrals) / dt, rtol=1e-9, atol=1e-9)
        saturated += all(r == 0.0 for r in rates)
    assert saturated > 0        # the anti-windup branch was exercised


def test_default_gains_hurwitz_on_the_transversal_dynamics(setup):
    loop, eq, A, td = setup
    # The 4-D self-motion of the servo task (10 − 6 DoF): zero
    # eigenvalues along which the camera does not move.
    assert td.kernel_dimension == 4
    plant = loop.slices["plant"]
    h = 1e-7
    C = np.column_stack([
        (loop.law.camera_error((eq.x + h * e)[plant])
         - loop.law.camera_error((eq.x - h * e)[plant])) / (2 * h)
        for e in np.eye(eq.x.size)])
    assert np.linalg.norm(C @ td.V0) < 1e-7 * np.linalg.norm(C)
    transversal = np.linalg.eigvals(td.A_r)
    assert np.max(transversal.real) < -0.1
    # The transversal spectrum is A's without its zeros.
    full = np.linalg.eigvals(A)
    nonzero = full[np.abs(full) > 1e-8]
    np.testing.assert_allclose(np.sort_complex(nonzero),
                               np.sort_complex(transversal), rtol=1e-6,
                               atol=1e-8)


def test_negative_servo_gain_is_not_hurwitz(scenario, setup):
    _, eq, _, _ = setup
    bad = MakeServoClosedLoop(scenario, servo_gain=-0.3)
    # The goal is still an equilibrium (zero error, zero twist).
    A = LinearizeLoop(bad, eq.x).A()
    td = SplitKernel(A)
    assert td.kernel_dimension == 4
    assert np.max(np.linalg.eigvals(td.A_r).real) > 0.1
    P, residual = LyapunovFunction(td.A_r)
    assert residual < 1e-8
    assert np.linalg.eigvalsh(P)[0] < 0.0     # no Lyapunov function


def test_lyapunov_equation(setup):
    _, _, _, td = setup
    Q = np.diag(np.linspace(1.0, 3.0, td.A_r.shape[0]))
    P, residual = LyapunovFunction(td.A_r, Q)
    np.testing.assert_allclose(td.A_r.T @ P + P @ td.A_r, -Q, rtol=0,
                               atol=1e-8 * np.abs(P).max())
    assert residual < 1e-8
    assert np.linalg.eigvalsh(P)[0] > 0.0


def test_sdp_certificate_satisfies_its_lmis(setup):
    _, _, _, td = setup
    cert = SdpLyapunovCertificate(td.A_r)
    alpha_max = -np.max(np.linalg.eigvals(td.A_r).real)
    assert cert.alpha == pytest.approx(0.9 * alpha_max)
    P = cert.P
    assert np.allclose(P, P.T)
    eig = np.linalg.eigvalsh(P)
    assert eig[0] > 1.0 - 1e-6
    assert eig[-1] <= cert.condition_bound * (1 + 1e-6)
    L = td.A_r.T @ P + P @ td.A_r + 2.0 * cert.alpha * P
    assert np.linalg.eigvalsh(0.5 * (L + L.T))[-1] < 0.0
    assert cert.holds


def test_region_of_attraction_is_a_decreasing_sublevel_set(scenario,
                                                           setup):
    """A few rays: ρ > 0, the camera radii positive, and V̇ < 0 at
    points inside (and V̇ ≥ 0 or the target out of view is what bounds
    it)."""
    loop, eq, _, td = setup
    P, _ = LyapunovFunction(td.A_r)
    rest = MakeRestStateMap(scenario, eq.configuration)
    assert np.linalg.norm(rest.E @ np.linalg.pinv(rest.E) - np.eye(6)) \
        < 1e-9
    roa = EstimateRegionOfAttraction(loop, eq.x, td, P, rest, rays=2,
                                     grid=18, bisections=4)
    assert 0.0 < roa.rho <= roa.rho_dynamics
    assert roa.position_radius > 0.0 and roa.orientation_radius > 0.0
    assert roa.self_motion_leak < 1e-6
    rng = np.random.default_rng(1)
    context = loop.diagram.CreateDefaultContext()
    for _ in range(5):
        e = rng.normal(size=6)
        dx = rest.state_offset(e)
        b = td.Vs.T @ dx
        dx *= 0.5 * math.sqrt(roa.rho / float(b @ P @ b))
        f = loop.derivatives(eq.x + dx, context)
        assert float((td.Vs.T @ dx) @ P @ (td.Vs.T @ f)) < 0.0


def test_sampled_loop_matches_the_hand_formula():
    """ẋ = u, u = −k x sampled every T, applied τ later: x_{k+1} =
    (1 − k(T − τ)) x_k + τ u_{k−1}."""
    k, T, tau = 2.0, 0.05, 0.004
    M = SampledLoop(np.zeros((1, 1)), np.ones((1, 1)), np.array([[-k]]),
                    T, tau)
    np.testing.assert_allclose(M, [[1 - k * (T - tau), tau], [-k, 0.0]],
                               atol=1e-12)
