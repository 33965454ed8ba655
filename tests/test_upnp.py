"""Uncalibrated PnP: exact recovery, bad input, refinement, filter."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import random_scene
from uam_drake.vision.config import FocalFilterConfig
from uam_drake.vision.image_jacobian import project
from uam_drake.vision.upnp import (
    FocalFilterState, fit_rigid_transform, focal_filter_init, focal_filter_update, prepare_target,
    refine_upnp, solve_upnp, subset_target)

PP = np.array([319.5, 239.5])


@pytest.mark.parametrize("trial", range(10))
@pytest.mark.parametrize("n", [6, 10, 50])
def test_noise_free_recovery(trial, n):
    rng = np.random.default_rng(100 * n + trial)
    p_T, X_CT, p_C = random_scene(rng, n=n)
    alpha = rng.uniform(400.0, 1200.0)
    uv = project(p_C, alpha, PP)
    solution = solve_upnp(p_T, uv, PP)
    assert abs(solution.focal_length / alpha - 1.0) < 1e-8
    scale = np.abs(p_C).max()
    np.testing.assert_allclose(solution.points_C, p_C, atol=1e-8 * scale)
    np.testing.assert_allclose(
        solution.control_points_C,
        X_CT.multiply(solution.control_points_T.T).T, atol=1e-8 * scale)
    assert solution.control_points_T.shape == (4, 3)
    np.testing.assert_allclose(solution.barycentric.sum(axis=1), 1.0)
    np.testing.assert_allclose(solution.barycentric @ solution.control_points_T,
                               p_T, atol=1e-12)
    assert solution.reprojection_rms < 1e-6


def test_uv_flat_and_prepared_target_agree(rng):
    p_T, _, p_C = random_scene(rng)
    uv = project(p_C, 800.0, PP)
    a = solve_upnp(p_T, uv, PP)
    b = solve_upnp(prepare_target(p_T), uv.reshape(-1), PP)
    assert a.focal_length == pytest.approx(b.focal_length, rel=1e-12)


def _scene(rng):
    p_T, _, p_C = random_scene(rng)
    return p_T, project(p_C, 800.0, PP)


@pytest.mark.parametrize("mutate, message", [
    (lambda p, uv: (p[:5], uv[:5]), "too few points"),
    (lambda p, uv: (np.column_stack((p[:, :2], np.zeros(len(p)))), uv),
     "planar"),
    (lambda p, uv: (np.outer(np.linspace(-1, 1, len(p)), [1.0, 2.0, 3.0]), uv),
     "collinear"),
    (lambda p, uv: (p, uv[:-1]), "mismatched"),
    (lambda p, uv: (p[:, :2], uv), "shape"),
    (lambda p, uv: (np.where(np.arange(len(p))[:, None] == 3, np.nan, p), uv),
     "NaN or inf"),
    (lambda p, uv: (p, np.where(np.arange(len(uv))[:, None] == 2, np.inf, uv)),
     "NaN or inf"),
])
def test_bad_input_raises(rng, mutate, message):
    p_T, uv = _scene(rng)
    p_T, uv = mutate(p_T, uv)
    with pytest.raises(ValueError, match=message):
        solve_upnp(p_T, uv, PP)


def test_points_behind_camera_raise(rng):
    p_T, X_CT, p_C = random_scene(rng)
    # Mirror the points through the camera centre: a consistent image of a
    # target behind the camera cannot be a valid in-front solution.
    p_C_behind = p_C.copy()
    p_C_behind[:8, 2] *= -1.0
    uv = 800.0 * p_C_behind[:, :2] / p_C_behind[:, 2:3] + PP
    with pytest.raises(ValueError):
        solve_upnp(p_T, uv, PP)


def test_bad_principal_point_raises(rng):
    p_T, uv = _scene(rng)
    with pytest.raises(ValueError, match="principal_point"):
        solve_upnp(p_T, uv, [1.0])
    with pytest.raises(ValueError, match="NaN or inf"):
        solve_upnp(p_T, uv, [np.nan, 2.0])


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1),
       n=st.integers(6, 30),
       noise=st.floats(0.0, 50.0),
       corrupt=st.integers(0, 6))
def test_property_finite_and_in_front_or_raises(seed, n, noise, corrupt):
    """Whatever the noise (even gross outliers), UPnP returns finite values
    with every point in front of the camera, or raises ValueError."""
    rng = np.random.default_rng(seed)
    p_T, _, p_C = random_scene(rng, n=n, distance=rng.uniform(0.3, 5.0))
    uv = project(p_C, rng.uniform(200, 2000), PP)
    uv = uv + rng.normal(0.0, noise, uv.shape)
    uv[:corrupt] = rng.uniform(-2000, 2000, (min(corrupt, n), 2))
    try:
        solution = solve_upnp(p_T, uv, PP)
    except ValueError:
        return
    assert np.isfinite(solution.focal_length) and solution.focal_length > 0
    assert np.all(np.isfinite(solution.points_C))
    assert np.all(np.isfinite(solution.control_points_C))
    assert np.all(solution.points_C[:, 2] > 0)


def test_refinement_reduces_focal_error(rng):
    errors_raw, errors_refined = [], []
    for trial in range(60):
        p_T, _, p_C = random_scene(rng)
        uv = project(p_C, 800.0, PP) + rng.normal(0.0, 1.0, (len(p_T), 2))
        raw = solve_upnp(p_T, uv, PP)
        refined = refine_upnp(p_T, uv, PP, raw)
        errors_raw.append(abs(raw.focal_length / 800.0 - 1))
        errors_refined.append(abs(refined.focal_length / 800.0 - 1))
        # The raw points are not a rigid image of the target; the refined
        # ones are, and they reproject better than the rigid fit it starts
        # from.
        R, t = fit_rigid_transform(p_T, raw.points_C)
        start = p_T @ R.T + t
        start_rms = np.sqrt(np.mean(np.sum(
            (project(start, raw.focal_length, PP) - uv) ** 2, axis=1)))
        assert refined.reprojection_rms <= start_rms + 1e-9
        assert np.isfinite(refined.focal_variance)
    assert np.median(errors_refined) < np.median(errors_raw)


def test_refinement_is_exact_without_noise(rng):
    p_T, X_CT, p_C = random_scene(rng)
    uv = project(p_C, 650.0, PP)
    refined = refine_upnp(p_T, uv, PP)
    assert refined.focal_length == pytest.approx(650.0, rel=1e-9)
    np.testing.assert_allclose(refined.points_C, p_C, atol=1e-9)


def test_subset_keeps_control_points_and_rejects_planar(rng):
    p_T, _, p_C = random_scene(rng)
    target = prepare_target(p_T)
    mask = np.ones(len(p_T), bool)
    mask[:5] = False
    sub = subset_target(target, mask)
    np.testing.assert_array_equal(sub.control_points_T,
                                  target.control_points_T)
    uv = project(p_C, 800.0, PP)
    solution = solve_upnp(sub, uv[mask], PP)
    assert solution.focal_length == pytest.approx(800.0, rel=1e-8)
    with pytest.raises(ValueError, match="too few"):
        subset_target(target, np.arange(len(p_T)) < 5)
    planar = p_T.copy()
    planar[:10, 2] = 0.0
    with pytest.raises(ValueError, match="planar"):
        subset_target(prepare_target(planar), np.arange(len(p_T)) < 10)


def test_filter_converges_rejects_outlier_and_follows_step():
    config = FocalFilterConfig(process_std_fraction=0.002, adapt_rate=0.2,
                               measurement_std_fraction=0.02, gate_sigma=4.0,
                               reset_after=3)
    state = focal_filter_init(960.0, config)
    rng = np.random.default_rng(3)
    for _ in range(100):
        state = focal_filter_update(state, 800.0 * (1 + 0.02 * rng.normal()),
                                    dt=0.1, config=config)
    # 100 measurements of 2 % std: the mean of ~100 gives ≈ 0.2 %.
    assert abs(state.estimate / 800.0 - 1) < 0.01
    before = state.estimate
    state = focal_filter_update(state, 2000.0, dt=0.1, config=config)
    assert state.estimate == before and state.rejections == 1
    for _ in range(3):  # a genuine step (zoom ×1.5)
        state = focal_filter_update(state, 1200.0, dt=0.1, config=config)
    assert state.estimate == pytest.approx(1200.0, rel=1e-3)
    # A non-finite measurement only predicts.
    after = focal_filter_update(state, np.nan, dt=0.1, config=config)
    assert after.estimate == state.estimate and after.variance > state.variance


def test_filter_adapts_to_a_truly_varying_focal_length():
    """10 % white focal noise: the adapted filter tracks the measurements
    instead of smoothing them (its gain goes to ≈ 1)."""
    config = FocalFilterConfig()
    state = focal_filter_init(800.0, config)
    rng = np.random.default_rng(4)
    errors = []
    for k in range(200):
        alpha = 800.0 * (1 + 0.1 * rng.normal())
        state = focal_filter_update(state, alpha, (0.005 * alpha) ** 2,
                                    dt=0.1, config=config)
        if k > 50:
            errors.append(abs(state.estimate / alpha - 1))
    assert np.median(errors) < 0.02


def test_filter_hand_computed_update():
    config = FocalFilterConfig(process_std_fraction=0.0, adapt_rate=0.5,
                               adapt_margin=1.0)
    state = FocalFilterState(estimate=1000.0, variance=100.0)
    new = focal_filter_update(state, 1010.0, 100.0, dt=1.0, config=config)
    assert new.estimate == pytest.approx(1005.0)
    assert new.variance == pytest.approx(50.0)
    # ν² − P − R = 100 − 100 − 100 < 0: nothing to adapt.
    assert new.process_variance == 0.0
    new = focal_filter_update(state, 1030.0, 100.0, dt=1.0, config=config)
    # ν² = 900 is inside the 4σ gate (16·200): adapted = 0.5·(900 − 200).
    assert new.process_variance == pytest.approx(350.0)
    # With the margin 2, twice P + R is left to noise: 0.5·(900 − 400).
    config.adapt_margin = 2.0
    new = focal_filter_update(state, 1030.0, 100.0, dt=1.0, config=config)
    assert new.process_variance == pytest.approx(250.0)
    # ν² = 300 is within 2 (P + R): noise, nothing to adapt.
    new = focal_filter_update(state, 1000.0 + 300.0 ** 0.5, 100.0, dt=1.0,
                              config=config)
    assert new.process_variance == 0.0


def test_a_steady_focal_length_is_not_read_as_varying():
    """Constant α measured with 5 px noise at 20 Hz: the adaptation leaves
    the filter smoothing (its error near the non-adaptive filter's), and
    it still follows a zoom of 20 % over 5 s."""
    def rms_error(config, zoom):
        rng = np.random.default_rng(11)
        state = focal_filter_init(960.0, config)
        errors = []
        for k in range(800):
            t = 0.05 * k
            alpha = 800.0 * (1.0 + (0.2 * min(max((t - 15.0) / 5.0, 0.0),
                                                1.0) if zoom else 0.0))
            state = focal_filter_update(state, alpha + 5.0 * rng.normal(),
                                        25.0, dt=0.05, config=config)
            if t > 10.0:
                errors.append(state.estimate - alpha)
        return float(np.sqrt(np.mean(np.square(errors))))
    fixed = rms_error(FocalFilterConfig(adapt_rate=0.0), zoom=False)
    adaptive = rms_error(FocalFilterConfig(), zoom=False)
    assert adaptive < 2.0 * fixed
    # The same filter with the margin of 1 jitters at 2.5 times the fixed.
    assert rms_error(FocalFilterConfig(adapt_margin=1.0, adapt_rate=0.2),
                     zoom=False) > 2.2 * fixed
    # Through the zoom the adaptive filter stays within 0.5 % RMS, the
    # fixed one does not.
    assert rms_error(FocalFilterConfig(), zoom=True) < 4.0
    assert rms_error(FocalFilterConfig(adapt_rate=0.0), zoom=True) > 4.0


@pytest.mark.parametrize("n, noise", [(6, 0.0), (6, 1.0), (20, 0.0),
                                      (20, 2.0), (50, 1.0)])
def test_null_vector_matches_svd(rng, n, noise):
    """The fast eigen path (or its SVD fallback) gives the SVD's null
    vector up to sign."""
    from uam_drake.vision.upnp import _null_vector, build_m
    p_T, _, p_C = random_scene(rng, n=n)
    uv = project(p_C, 800.0, PP) + rng.normal(0.0, noise, (n, 2))
    target = prepare_target(p_T)
    M = build_m(target.barycentric, uv, PP)
    v, singular_values = _null_vector(M)
    _, s, Vt = np.linalg.svd(M)
    assert min(np.linalg.norm(v - Vt[-1]), np.linalg.norm(v + Vt[-1])) < 1e-8
    np.testing.assert_allclose(singular_values, s, atol=1e-7 * s[0])


def test_build_m_entries_are_eq2(rng):
    """M from its cached fixed part (m_fixed_part) has, entry by entry, the
    rows of Eq. 2: [a_ij, 0, a_ij (u0 − u_i)] and [0, a_ij, a_ij (v0 − v_i)]
    per control point j."""
    from uam_drake.vision.upnp import build_m
    p_T, _, p_C = random_scene(rng, n=9)
    target = prepare_target(p_T)
    uv = project(p_C, 700.0, PP)
    M = build_m(target.barycentric, uv, PP)
    expected = np.zeros((18, 12))
    for i, a in enumerate(target.barycentric):
        for j in range(4):
            expected[2 * i, 3 * j] = a[j]
            expected[2 * i, 3 * j + 2] = a[j] * (PP[0] - uv[i, 0])
            expected[2 * i + 1, 3 * j + 1] = a[j]
            expected[2 * i + 1, 3 * j + 2] = a[j] * (PP[1] - uv[i, 1])
    np.testing.assert_array_equal(M, expected)
    assert not target.m_fixed.flags.writeable


def test_sign_of_det3_matches_numpy(rng):
    """The cofactor sign used by fit_rigid_transform agrees with
    np.sign(np.linalg.det) on rotations, reflections and general matrices,
    and a reflected fit still returns a rotation."""
    from pydrake.math import RotationMatrix
    from uam_drake.vision.upnp import _sign_of_det3
    for _ in range(50):
        Q = RotationMatrix.MakeFromOneVector(rng.normal(size=3), 2).matrix()
        for m in (Q, Q @ np.diag([1.0, 1.0, -1.0]), rng.normal(size=(3, 3))):
            assert _sign_of_det3(m) == np.sign(np.linalg.det(m))
    assert np.isnan(_sign_of_det3(np.full((3, 3), np.nan)))
    p_A = rng.normal(size=(10, 3))
    R, t = fit_rigid_transform(p_A, p_A * [1.0, 1.0, -1.0])  # a mirror
    assert np.linalg.det(R) == pytest.approx(1.0)
