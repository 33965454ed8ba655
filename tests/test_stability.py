"""The closed-loop matrix of the task hierarchy (corrected Eq. 29) on
constructed cases with known answers."""

import numpy as np
import pytest

from uam_drake.analysis.stability import analyze_hierarchy, paper_eq29_matrix


def test_orthogonal_tasks_are_independent_orthogonal_and_hurwitz():
    J0 = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    J1 = np.array([[0, 0, 1.0, 0]])
    bar = [np.array([[0.3], [0.1]])]
    result = analyze_hierarchy([J0, J1], [2.0, 0.5], bar_jacobians=bar)
    assert result.orthogonality == [0.0] and result.independence == [0.0]
    assert result.hurwitz
    np.testing.assert_allclose(sorted(result.eigenvalues.real),
                               [-2.0, -2.0, -0.5])
    # Orthogonal: the printed Eq. 29 is exact.
    np.testing.assert_allclose(result.A, paper_eq29_matrix(J0, J1, 2.0, 0.5),
                               atol=1e-12)
    assert result.nullities == [2, 1]


def test_conflicting_tasks_need_the_corrected_block():
    """J1 shares a direction with J0: J1 J0⁺ ≠ 0 and the (2,2) block is
    −J1 N0 J1⁺ Λ1, not −Λ1 as printed; hand value for this case."""
    J0 = np.array([[1.0, 0.0]])
    J1 = np.array([[1.0, 1.0]])
    result = analyze_hierarchy([J0, J1], [1.0, 1.0])
    assert result.orthogonality[0] == pytest.approx(1.0)
    # N0 = diag(0, 1); J1 N0 J1⁺ = [0 1]·[0.5 0.5]ᵀ = 0.5.
    np.testing.assert_allclose(result.A, [[-1.0, 0.0], [-1.0, -0.5]],
                               atol=1e-12)
    printed = paper_eq29_matrix(J0, J1, 1.0, 1.0)
    assert printed[1, 1] == -1.0 and result.A[1, 1] == pytest.approx(-0.5)
    assert result.hurwitz


def test_unstable_gain_gives_a_positive_eigenvalue():
    J0 = np.eye(3)[:2]
    J1 = np.eye(3)[2:]
    result = analyze_hierarchy([J0, J1], [1.0, -0.3])
    assert not result.hurwitz
    assert result.max_real_eigenvalue == pytest.approx(0.3)


def test_rank_deficient_task_keeps_one_more_null_direction():
    rng = np.random.default_rng(0)
    J0 = rng.normal(size=(2, 5))
    full = analyze_hierarchy([J0, rng.normal(size=(2, 5))], [1.0, 1.0])
    # A second task whose rows are linearly dependent (rank 1 of 2).
    row = rng.normal(size=(1, 5))
    deficient = analyze_hierarchy([J0, np.vstack((row, 2 * row))],
                                  [1.0, 1.0])
    assert full.nullities == [3, 1]
    assert deficient.nullities == [3, 2]
    # The dependent level is not asymptotically stable in all directions:
    # a zero eigenvalue appears.
    assert deficient.max_real_eigenvalue == pytest.approx(0.0, abs=1e-9)
    assert not deficient.hurwitz


def test_uam_stack_nullities_are_the_papers():
    """The S, G, L stack on the controller's own model: 10 − 6 = 4 and 3
    (Sec. VI), and the servo level's block is exactly −Λ_S (top task)."""
    from uam_drake.control.tasks import (
        UamKinematics, cog_task, joint_limit_task, motion_weight, servo_task)
    kin = UamKinematics()
    q_a = 0.5 * (kin.lower + kin.upper) + 0.05
    S = servo_task(kin.camera_jacobian(q_a), np.zeros(6))
    G = cog_task(*kin.arm_cog(q_a), 0.02, -0.01, 1.0)
    L = joint_limit_task(q_a, kin.lower, kin.upper)
    result = analyze_hierarchy([S.jacobian, G.jacobian, L.jacobian],
                               [0.3, 1.0, 1.0],
                               top_weight=motion_weight(0.5))
    assert result.nullities == [4, 3, 2]
    np.testing.assert_allclose(result.A[:6, :6], -0.3 * np.eye(6),
                               atol=1e-9)
    assert result.hurwitz
