"""Task-priority math (uam_drake.control.hierarchy) on random Jacobians,
against literal formulas (Eqs. 16–18, 23–27, 34) and numpy's pinv."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from uam_drake.control.hierarchy import (
    Damping, activated_pinv, augmented_jacobian, damped_pinv,
    damping_factors, hierarchical_velocity, nullspace_projector, pinv,
    right_pinv, solve_hierarchy, weighted_pinv, weighted_sum_task,
    weighted_sum_velocity)

N_DOF = 10
seeds = st.integers(min_value=0, max_value=2**32 - 1)
examples = settings(max_examples=40, deadline=None)


def random_stack(rng, sizes, n=N_DOF):
    jacobians = [rng.normal(size=(r, n)) for r in sizes]
    rates = [rng.normal(size=r) for r in sizes]
    return jacobians, rates


def literal_projector(jacobians):
    """Eq. 26 with Eq. 27, numpy's pinv."""
    J = np.vstack(jacobians)
    return np.eye(J.shape[1]) - np.linalg.pinv(J) @ J


def paper_stack(rng, safety_axes=None):
    """The structure of Eq. 30: J_I H (zero row when inactive), J_S 6×10,
    J_G and J_L with zero base columns."""
    J_I = np.zeros((1, N_DOF))
    J_I[0, :3] = rng.normal(size=3)
    h = np.zeros(N_DOF)
    if safety_axes is not None:
        h[list(safety_axes)] = 1.0
    J_S = rng.normal(size=(6, N_DOF))
    J_G = np.zeros((1, N_DOF))
    J_G[0, 4:] = rng.normal(size=6)
    J_L = np.zeros((1, N_DOF))
    J_L[0, 4:] = rng.normal(size=6)
    return [J_I * h, J_S, J_G, J_L], [rng.normal(size=1), rng.normal(size=6),
                                      rng.normal(size=1), rng.normal(size=1)]


# ----------------------------------------------------------------------------
# Inverses.

@examples
@given(seeds, st.integers(1, 10), st.integers(1, 10))
def test_pinv_matches_numpy_any_rank(seed, rows, rank):
    rng = np.random.default_rng(seed)
    rank = min(rank, rows)
    J = rng.normal(size=(rows, rank)) @ rng.normal(size=(rank, N_DOF))
    np.testing.assert_allclose(pinv(J), np.linalg.pinv(J, rcond=1e-10),
                               atol=1e-9)


def test_right_pinv_is_eq16_and_rejects_rank_deficiency(rng):
    J = rng.normal(size=(6, N_DOF))
    expected = J.T @ np.linalg.inv(J @ J.T)
    np.testing.assert_allclose(right_pinv(J), expected, atol=1e-12)
    np.testing.assert_allclose(J @ right_pinv(J), np.eye(6), atol=1e-12)
    deficient = np.vstack([J[:5], J[0] + J[1]])
    with pytest.raises(ValueError, match="full-row-rank"):
        right_pinv(deficient)


@examples
@given(seeds)
def test_weighted_pinv_eq17_equals_eq18_and_minimizes_weighted_norm(seed):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(6, N_DOF))
    w = rng.uniform(0.01, 1.0, N_DOF)
    W_inv = np.diag(1.0 / w)
    eq18 = W_inv @ J.T @ np.linalg.inv(J @ W_inv @ J.T)
    J_sharp = weighted_pinv(J, w)
    np.testing.assert_allclose(J_sharp, eq18, atol=1e-9)
    np.testing.assert_allclose(weighted_pinv(J, np.diag(w)), eq18, atol=1e-9)
    xi = rng.normal(size=6)
    q = J_sharp @ xi
    np.testing.assert_allclose(J @ q, xi, atol=1e-10)
    # Any other solution q + z (z in null(J)) has a larger weighted norm.
    N = literal_projector([J])
    for _ in range(5):
        z = N @ rng.normal(size=N_DOF)
        assert (q + z) @ (w * (q + z)) >= q @ (w * q) - 1e-12


def test_weighted_pinv_rejects_non_positive_weight(rng):
    J = rng.normal(size=(6, N_DOF))
    with pytest.raises(ValueError, match="positive definite"):
        weighted_pinv(J, np.r_[np.ones(9), 0.0])
    with pytest.raises(ValueError, match="weight must be"):
        weighted_pinv(J, np.ones(3))


@examples
@given(seeds, st.lists(st.booleans(), min_size=3, max_size=3))
def test_activated_pinv_is_eq34_with_binary_h(seed, axes):
    rng = np.random.default_rng(seed)
    J = np.zeros((1, N_DOF))
    J[0, :3] = rng.normal(size=3)
    h = np.zeros(N_DOF)
    h[:3] = np.array(axes, dtype=float)
    H = np.diag(h)
    expected = H @ J.T @ np.linalg.pinv(J @ H @ J.T)
    np.testing.assert_allclose(activated_pinv(J, h), expected, atol=1e-12)
    if not any(axes):
        assert not activated_pinv(J, h).any()
        np.testing.assert_array_equal(
            nullspace_projector(J * h), np.eye(N_DOF))


def test_damped_pinv_is_exact_above_threshold_and_bounded_below(rng):
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(N_DOF, N_DOF)))
    damping = Damping(threshold=1e-2, max_damping=1e-2)

    def with_smallest(s_min):
        s = np.array([3.0, 2.0, 1.0, 0.5, 0.1, s_min])
        return U @ np.diag(s) @ V[:6]

    J = with_smallest(0.05)          # every σ ≥ ε: Moore–Penrose exactly
    np.testing.assert_allclose(damped_pinv(J, damping), np.linalg.pinv(J),
                               atol=1e-12)
    norms_damped, norms_plain = [], []
    for s_min in np.geomspace(1e-2, 1e-12, 30):
        J = with_smallest(s_min)
        norms_damped.append(np.linalg.norm(damped_pinv(J, damping), 2))
        norms_plain.append(np.linalg.norm(np.linalg.pinv(J, rcond=1e-15), 2))
    assert max(norms_damped) <= 1.0 / damping.threshold + 1e-9
    assert norms_plain[-1] > 1e11          # Moore–Penrose blows up
    # The damping rises smoothly: the inverse factor is continuous and C¹
    # at the threshold (finite-difference slopes from both sides agree).
    eps, h = damping.threshold, 1e-7
    f = lambda s: damping_factors(np.array([s]), damping)[0]  # noqa: E731
    assert abs(f(eps - h) - f(eps + h)) <= 2 * h / eps ** 2 * 1.01
    slope_below = (f(eps) - f(eps - h)) / h
    slope_above = (f(eps + h) - f(eps)) / h
    assert slope_below == pytest.approx(slope_above, rel=1e-3)
    assert slope_above == pytest.approx(-1.0 / eps ** 2, rel=1e-3)


@examples
@given(seeds, st.integers(1, 9))
def test_nullspace_projector_properties(seed, rows):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(rows, N_DOF))
    N = nullspace_projector(J)
    np.testing.assert_allclose(N, N.T, atol=1e-12)
    np.testing.assert_allclose(N @ N, N, atol=1e-12)
    np.testing.assert_allclose(J @ N, 0.0, atol=1e-12)
    assert round(np.trace(N)) == N_DOF - rows


# ----------------------------------------------------------------------------
# The hierarchy (Eq. 24).

@examples
@given(seeds, st.lists(st.integers(1, 4), min_size=1, max_size=4))
def test_incremental_projectors_equal_eq26(seed, sizes):
    rng = np.random.default_rng(seed)
    jacobians, rates = random_stack(rng, sizes)
    for k in range(1, len(sizes) + 1):
        result = solve_hierarchy(jacobians[:k], rates[:k])
        np.testing.assert_allclose(
            result.projector, literal_projector(jacobians[:k]), atol=1e-10)
        rank = np.linalg.matrix_rank(np.vstack(jacobians[:k]))
        assert result.levels[-1].nullity == N_DOF - rank


@examples
@given(seeds, st.integers(1, 10),
       st.lists(st.integers(1, 4), min_size=0, max_size=3))
def test_top_task_met_exactly_when_feasible(seed, top_rows, lower_sizes):
    rng = np.random.default_rng(seed)
    jacobians, rates = random_stack(rng, [top_rows] + lower_sizes)
    q = hierarchical_velocity(jacobians, rates)
    np.testing.assert_allclose(jacobians[0] @ q, rates[0], atol=1e-9)
    # Also with the motion-distribution weight on the top task.
    w = rng.uniform(0.05, 1.0, N_DOF)
    q = hierarchical_velocity(jacobians, rates, weight=w)
    np.testing.assert_allclose(jacobians[0] @ q, rates[0], atol=1e-9)


@examples
@given(seeds, st.lists(st.integers(1, 6), min_size=1, max_size=4),
       st.booleans())
def test_adding_a_lower_task_never_changes_higher_tasks(seed, sizes,
                                                        deficient):
    rng = np.random.default_rng(seed)
    jacobians, rates = random_stack(rng, sizes + [rng.integers(1, 4)])
    if deficient and len(sizes) > 1:
        # A higher task that repeats rows of another (rank-deficient
        # augmented Jacobian, conflicting rates).
        jacobians[1][0] = jacobians[0][0]
    weights = [rng.uniform(0.1, 1.0, N_DOF)] + [None] * len(sizes)
    for k in range(1, len(jacobians)):
        before = solve_hierarchy(jacobians[:k], rates[:k], weights[:k])
        after = solve_hierarchy(jacobians[:k + 1], rates[:k + 1],
                                weights[:k + 1])
        for J in jacobians[:k]:
            np.testing.assert_allclose(J @ after.velocity,
                                       J @ before.velocity, atol=1e-8)


@examples
@given(seeds, st.lists(st.integers(1, 3), min_size=2, max_size=4))
def test_orthogonal_tasks_are_all_met(seed, sizes):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(N_DOF, N_DOF)))
    scales = rng.uniform(0.5, 3.0, N_DOF)
    rows = (Q.T * scales[:, None])          # mutually orthogonal rows
    jacobians, start = [], 0
    for r in sizes:
        r = min(r, N_DOF - start)
        if r == 0:
            break
        jacobians.append(rows[start:start + r])
        start += r
    rates = [rng.normal(size=J.shape[0]) for J in jacobians]
    q = hierarchical_velocity(jacobians, rates)
    for J, rate in zip(jacobians, rates):
        np.testing.assert_allclose(J @ q, rate, atol=1e-10)


def test_nullspace_dimensions_of_the_papers_stack(rng):
    # Sec. VI: dim N_I = 10, N_I|S = 4, N_I|S|G = 3 with safety inactive;
    # docs/equations.md §7.1: 9, 3, 2 with one clamped axis (and with two).
    for axes, expected in ((None, [10, 4, 3, 2]), ((1,), [9, 3, 2, 1]),
                           ((0, 2), [9, 3, 2, 1])):
        jacobians, rates = paper_stack(rng, axes)
        result = solve_hierarchy(jacobians, rates,
                                 [None, rng.uniform(0.1, 1, N_DOF), None,
                                  None])
        assert [lv.nullity for lv in result.levels] == expected
        assert [lv.rank for lv in result.levels] == [
            0 if axes is None else 1, 6, 1, 1]
        # Singular values of the projected Jacobian J_S N_I.
        N_I = literal_projector(jacobians[:1])
        np.testing.assert_allclose(
            result.levels[1].singular_values,
            np.linalg.svd(jacobians[1] @ N_I, compute_uv=False), atol=1e-10)


def test_inactive_safety_leaves_the_hierarchy_unchanged(rng):
    jacobians, rates = paper_stack(rng, None)
    w = rng.uniform(0.1, 1.0, N_DOF)
    with_inactive = hierarchical_velocity(jacobians, rates,
                                          level_weights=[None, w, None, None])
    without = hierarchical_velocity(jacobians[1:], rates[1:], weight=w)
    np.testing.assert_allclose(with_inactive, without, atol=1e-13)


def test_eq30_literal(rng):
    """The whole of Eq. 30 against its formula written out with numpy."""
    jacobians, rates = paper_stack(rng, (0, 1))
    J_IH, J_S, J_G, J_L = jacobians
    w = rng.uniform(0.1, 1.0, N_DOF)
    W_inv = np.diag(1.0 / w)
    J_S_sharp = W_inv @ J_S.T @ np.linalg.inv(J_S @ W_inv @ J_S.T)
    N_I = np.eye(N_DOF) - np.linalg.pinv(J_IH) @ J_IH
    expected = (np.linalg.pinv(J_IH) @ rates[0]
                + N_I @ J_S_sharp @ rates[1]
                + literal_projector([J_IH, J_S]) @ np.linalg.pinv(J_G)
                @ rates[2]
                + literal_projector([J_IH, J_S, J_G]) @ np.linalg.pinv(J_L)
                @ rates[3])
    q = hierarchical_velocity(jacobians, rates,
                              level_weights=[None, w, None, None])
    np.testing.assert_allclose(q, expected, atol=1e-10)


# ----------------------------------------------------------------------------
# Compensation of the uncontrolled ϖ (Eqs. 23–25).

def test_additive_compensation_equals_folding_into_the_rates(rng):
    jacobians, rates = random_stack(rng, [6, 1, 1])
    bars = [rng.normal(size=(6, 2)), None, rng.normal(size=(1, 2))]
    varpi = rng.normal(size=2)
    result = solve_hierarchy(jacobians, rates, bar_jacobians=bars,
                             varpi=varpi, compensation="additive")
    folded = [r - (b @ varpi if b is not None else 0.0)
              for r, b in zip(rates, bars)]
    np.testing.assert_allclose(result.velocity,
                               hierarchical_velocity(jacobians, folded),
                               atol=1e-12)
    # The top task including its uncontrolled part is met (Eq. 14).
    np.testing.assert_allclose(
        jacobians[0] @ result.velocity + bars[0] @ varpi, rates[0],
        atol=1e-10)


def test_recursive_compensation_is_eq25(rng):
    """Eq. 25 differs from Eq. 23 by −N_0 J_1⁺ J_1 J_0⁺ J̄_0
    (docs/equations.md §5, correction 3)."""
    (J0, J1), rates = random_stack(rng, [3, 2])
    Jb0, Jb1 = rng.normal(size=(3, 2)), rng.normal(size=(2, 2))
    kwargs = dict(bar_jacobians=[Jb0, Jb1], varpi=np.ones(2))
    additive = solve_hierarchy([J0, J1], rates, compensation="additive",
                               **kwargs).compensation
    recursive = solve_hierarchy([J0, J1], rates, compensation="recursive",
                                **kwargs).compensation
    J0p, J1p = np.linalg.pinv(J0), np.linalg.pinv(J1)
    N0 = np.eye(N_DOF) - J0p @ J0
    np.testing.assert_allclose(additive, J0p @ Jb0 + N0 @ J1p @ Jb1,
                               atol=1e-12)
    np.testing.assert_allclose(recursive - additive,
                               -N0 @ J1p @ J1 @ J0p @ Jb0, atol=1e-12)


def test_compensations_agree_on_the_servo_task_with_inactive_safety(rng):
    """docs/equations.md §7.1: both forms give J_S q̇ + J̄_S ϖ = −Λσ_S
    exactly when the safety task is inactive (J̄_I = J̄_G = J̄_L = 0)."""
    jacobians, rates = paper_stack(rng, None)
    bars = [None, rng.normal(size=(6, 2)), None, None]
    varpi = rng.normal(size=2)
    w = [None, rng.uniform(0.1, 1, N_DOF), None, None]
    for mode in ("additive", "recursive"):
        q = solve_hierarchy(jacobians, rates, w, bar_jacobians=bars,
                            varpi=varpi, compensation=mode).velocity
        np.testing.assert_allclose(jacobians[1] @ q + bars[1] @ varpi,
                                   rates[1], atol=1e-10)


# ----------------------------------------------------------------------------
# Weighted-sum baseline (ref. [28]).

def test_weighted_sum_is_one_secondary_task(rng):
    jacobians, rates = paper_stack(rng, None)
    J_S, J_G, J_L = jacobians[1:]
    r_S, r_G, r_L = rates[1:]
    q = weighted_sum_velocity([J_S], [r_S], [J_G, J_L], [r_G, r_L],
                              [2.0, 0.5])
    J_sum = 2.0 * J_G + 0.5 * J_L
    rate_sum = 2.0 * r_G + 0.5 * r_L
    expected = (np.linalg.pinv(J_S) @ r_S + literal_projector([J_S])
                @ np.linalg.pinv(J_sum) @ rate_sum)
    np.testing.assert_allclose(q, expected, atol=1e-10)
    np.testing.assert_allclose(J_S @ q, r_S, atol=1e-10)
    # It differs from the hierarchy when the subtasks conflict: the
    # hierarchy meets J_G's rate better than the sum does, whatever that
    # costs L.
    hier = hierarchical_velocity([J_S, J_G, J_L], [r_S, r_G, r_L])
    assert not np.allclose(hier, q)
    J_sum2, rate_sum2 = weighted_sum_task([J_G, J_L], [r_G, r_L], [2.0, 0.5])
    np.testing.assert_allclose(J_sum2, J_sum)
    np.testing.assert_allclose(rate_sum2, rate_sum)


def test_weighted_sum_with_one_subtask_is_the_hierarchy(rng):
    jacobians, rates = paper_stack(rng, None)
    J_S, J_G = jacobians[1:3]
    q = weighted_sum_velocity([J_S], [rates[1]], [J_G], [rates[2]], [3.0])
    np.testing.assert_allclose(
        q, hierarchical_velocity([J_S, J_G], [rates[1], rates[2]]),
        atol=1e-12)


# ----------------------------------------------------------------------------
# Bad input.

def test_bad_input_raises_clear_errors(rng):
    J = rng.normal(size=(6, N_DOF))
    with pytest.raises(ValueError, match="non-finite"):
        solve_hierarchy([J], [np.r_[np.nan, np.zeros(5)]])
    bad = J.copy()
    bad[2, 3] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        solve_hierarchy([bad], [np.zeros(6)])
    with pytest.raises(ValueError, match="do not match"):
        solve_hierarchy([J], [np.zeros(5)])
    with pytest.raises(ValueError, match="at least one"):
        solve_hierarchy([], [])
    with pytest.raises(ValueError, match="compensation"):
        solve_hierarchy([J], [np.zeros(6)], compensation="magic")
    with pytest.raises(ValueError, match="one entry per level"):
        solve_hierarchy([J], [np.zeros(6)], weights=[None, None])


def test_damped_hierarchy_is_bounded_near_a_singular_task(rng):
    """A scalar gradient task whose Jacobian vanishes while its error does
    not (e.g. the CoG task when the arm cannot move the CoG): Moore–Penrose
    grows as 1/‖J‖, the damped inverse stays bounded."""
    J_S = rng.normal(size=(6, N_DOF))
    direction = rng.normal(size=N_DOF)
    damping = Damping(threshold=1e-3, max_damping=1e-3)
    peak_damped, peak_plain = 0.0, 0.0
    for scale in np.geomspace(1e-1, 1e-14, 40):
        jacobians = [J_S, scale * direction[None, :]]
        rates = [np.zeros(6), np.array([-0.01])]
        damped = solve_hierarchy(jacobians, rates, damping=damping).velocity
        plain = solve_hierarchy(jacobians, rates).velocity
        assert np.isfinite(damped).all()
        peak_damped = max(peak_damped, np.linalg.norm(damped))
        peak_plain = max(peak_plain, np.linalg.norm(plain))
    assert peak_damped <= 0.01 / damping.threshold * 1.01
    assert peak_plain > 1e9


def test_augmented_jacobian_stacks_rows(rng):
    a, b = rng.normal(size=(1, N_DOF)), rng.normal(size=(6, N_DOF))
    np.testing.assert_array_equal(augmented_jacobian([a, b]),
                                  np.vstack([a, b]))


def test_level_term_realizes_a_lower_task_only_in_the_projected_form(rng):
    """docs/equations.md §6 (Eq. 24 under an active safety task): the servo
    level's term N_I J_S^# ξ (what solve_hierarchy computes, as printed)
    gives J_S q̇ = ξ only if J_S N_I J_S^# = I, i.e. for tasks orthogonal to
    the clamp; the projected form N_I (J_S N_I)⁺ ξ realizes ξ whenever
    J_S N_I has full row rank."""
    jacobians, rates = paper_stack(rng, (1,))
    J_IH, J_S = jacobians[:2]
    xi = rates[1]
    w = rng.uniform(0.1, 1.0, N_DOF)
    result = solve_hierarchy(jacobians[:2], rates[:2], [None, w])
    N_I = literal_projector([J_IH])
    term = result.levels[1].contribution
    np.testing.assert_allclose(term, N_I @ weighted_pinv(J_S, w) @ xi,
                               atol=1e-12)
    assert np.linalg.norm(J_S @ term - xi) > 1e-3 * np.linalg.norm(xi)
    projected = N_I @ np.linalg.pinv(J_S @ N_I) @ xi
    np.testing.assert_allclose(J_S @ projected, xi, atol=1e-10)
    # With the clamp orthogonal to J_S (J_S J_Iᵀ = 0) the printed term is
    # exact.
    J_S_orth = J_S @ N_I
    term = N_I @ weighted_pinv(J_S_orth, w) @ xi
    np.testing.assert_allclose(J_S_orth @ term, xi, atol=1e-10)


@given(seeds)
@examples
def test_shared_level_inverse_gives_the_same_hierarchy(seed):
    """Passing a level's J^# from level_inverse (``inverses``) changes
    nothing, bit for bit, whatever sits above it; the inverse is the
    weighted damped one of Eq. 18."""
    from uam_drake.control.hierarchy import level_inverse
    rng = np.random.default_rng(seed)
    jacobians, rates = random_stack(rng, [1, 6, 1, 1])
    weight = rng.uniform(0.1, 1.0, N_DOF)
    weights = [None, weight, None, None]
    damping = Damping(threshold=0.5, max_damping=0.1)
    J_S = jacobians[1]
    inverse = level_inverse(J_S, weight, damping)
    # Eq. 18 with the damped Gram matrix, literally.
    W_inv = np.diag(1.0 / weight)
    s2, U = np.linalg.eigh(J_S @ W_inv @ J_S.T)
    ratio2 = np.minimum(s2 / damping.threshold ** 2, 1.0)
    lam2 = damping.max_damping ** 2 * (1.0 - ratio2) ** 2
    literal = W_inv @ J_S.T @ U @ np.diag(1.0 / (s2 + lam2)) @ U.T
    assert np.allclose(inverse, literal, atol=1e-10)
    for top in (jacobians[0], np.zeros((1, N_DOF))):
        stack = [top] + jacobians[1:]
        for compensation in ("additive", "recursive"):
            kwargs = dict(damping=damping, compensation=compensation,
                          bar_jacobians=[None, rng.normal(size=(6, 2)),
                                         None, None],
                          varpi=rng.normal(size=2), check=False)
            plain = solve_hierarchy(stack, rates, weights, **kwargs)
            shared = solve_hierarchy(stack, rates, weights,
                                     inverses=[None, inverse, None, None],
                                     **kwargs)
            assert np.array_equal(plain.velocity, shared.velocity)
            assert np.array_equal(plain.projector, shared.projector)
            for a, b in zip(plain.levels, shared.levels):
                assert np.array_equal(a.contribution, b.contribution)
                assert np.array_equal(a.singular_values, b.singular_values)
    with pytest.raises(ValueError, match="inverses"):
        solve_hierarchy(jacobians, rates, weights, inverses=[None])
