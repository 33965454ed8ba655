"""Eq. 8 against central finite differences of the projection under camera
motion, and the projection against hand values."""

import numpy as np
import pytest

from uam_drake.geometry import exp_se3
from uam_drake.vision.image_jacobian import image_jacobian, project

PP = np.array([319.5, 239.5])


def test_project_hand_values():
    p_C = np.array([[0.1, -0.2, 2.0], [0.0, 0.0, 1.0]])
    uv = project(p_C, 800.0, PP)
    np.testing.assert_allclose(uv, [[319.5 + 40.0, 239.5 - 80.0], PP])


@pytest.mark.parametrize("trial", range(20))
def test_jacobian_matches_finite_differences(trial):
    rng = np.random.default_rng(trial)
    k = 4
    p_C = np.column_stack((rng.uniform(-0.3, 0.3, (k, 2)),
                           rng.uniform(0.4, 2.0, k)))
    alpha = rng.uniform(300.0, 1500.0)
    J = image_jacobian(p_C, alpha)
    assert J.shape == (2 * k, 6)
    h = 1e-6
    J_fd = np.zeros_like(J)
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        # A static point seen from a camera moved by Exp(±h e_i): its
        # coordinates in the new camera frame are X_{C'C} p_C.
        plus = exp_se3(e).inverse().multiply(p_C.T).T
        minus = exp_se3(-e).inverse().multiply(p_C.T).T
        J_fd[:, i] = (project(plus, alpha, PP)
                      - project(minus, alpha, PP)).reshape(-1) / (2 * h)
    np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-6 * np.abs(J).max())


def test_jacobian_equals_paper_eq8_in_upnp_parameters(rng):
    """Eq. 8 written with (v, α, β) as printed equals the function's matrix
    for c = β [v_x, v_y, α v_z]."""
    alpha, beta = 700.0, 0.37
    v = rng.normal(size=(4, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.5
    c = beta * np.column_stack((v[:, 0], v[:, 1], alpha * v[:, 2]))
    J = image_jacobian(c, alpha)
    for j in range(4):
        vx, vy, vz = v[j]
        expected = np.array([
            [-1 / (beta * vz), 0, vx / (alpha * beta * vz**2),
             vx * vy / (alpha * vz**2), -(vx**2 + alpha**2 * vz**2) / (alpha * vz**2),
             vy / vz],
            [0, -1 / (beta * vz), vy / (alpha * beta * vz**2),
             (vy**2 + alpha**2 * vz**2) / (alpha * vz**2),
             -vx * vy / (alpha * vz**2), -vx / vz]])
        np.testing.assert_allclose(J[2 * j:2 * j + 2], expected, rtol=1e-12)


@pytest.mark.parametrize("bad", [
    np.array([[0.1, 0.1, -1.0]]),
    np.array([[0.1, 0.1, 0.0]]),
    np.array([[np.nan, 0.1, 1.0]]),
    np.zeros((3, 2)),
])
def test_bad_points_raise(bad):
    with pytest.raises(ValueError):
        image_jacobian(bad, 800.0)
    with pytest.raises(ValueError):
        project(bad, 800.0, PP)


def test_bad_focal_raises():
    with pytest.raises(ValueError, match="focal_length"):
        image_jacobian(np.array([[0.0, 0.0, 1.0]]), -1.0)


def test_printed_eq7b_has_the_wrong_rotation_signs(rng):
    """docs/equations.md §2: the printed numerator of Eq. 7b,
    −t_y − αβ v_z ω_x + β v_x ω_z, has both rotational signs wrong; with
    −t_y + αβ v_z ω_x − β v_x ω_z it equals the v row of Eq. 8 (and 7a
    the u row)."""
    alpha, beta = 650.0, 0.42
    for _ in range(10):
        vx, vy, vz = rng.normal(size=3)
        vz = abs(vz) + 0.5
        c = beta * np.array([[vx, vy, alpha * vz]])
        tx, ty, tz, wx, wy, wz = twist = rng.normal(size=6)
        u_dot, v_dot = image_jacobian(c, alpha) @ twist
        along_z = -tz - beta * vy * wx + beta * vx * wy
        eq7a = ((-tx - alpha * beta * vz * wy + beta * vy * wz) / (beta * vz)
                - vx * along_z / (alpha * beta * vz**2))
        eq7b_fixed = ((-ty + alpha * beta * vz * wx - beta * vx * wz)
                      / (beta * vz) - vy * along_z / (alpha * beta * vz**2))
        eq7b_printed = ((-ty - alpha * beta * vz * wx + beta * vx * wz)
                        / (beta * vz) - vy * along_z / (alpha * beta * vz**2))
        assert eq7a == pytest.approx(u_dot, rel=1e-10)
        assert eq7b_fixed == pytest.approx(v_dot, rel=1e-10)
        assert abs(eq7b_printed - v_dot) > 1e-3 * abs(v_dot)
