"""The planar view (uam_drake.vision.planar_pose): the pose and α from one
face of the rig against synthetic truth and against OpenCV's own
single-view calibration, the face-on case that carries α, the estimator
on a planar subset, and a mission that only ever sees one face."""

import math

import cv2
import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix

from uam_drake.control.config import ServoConfig
from uam_drake.control.estimator import STATUS_OK, UibvsEstimator
from uam_drake.vision.camera_knowledge import ControllerCamera
from uam_drake.vision.config import (
    CameraIntrinsics, FocalFilterConfig, LensFilterConfig)
from uam_drake.vision.planar_pose import (
    MIN_TILT, fit_planar, focal_from_homography, plane_homography,
    solve_planar)
from uam_drake.vision.self_calibration import prior_std
from uam_drake.vision.target import RigMarkers, RigPoints
from uam_drake.vision.upnp import (
    FocalFilterState, focal_filter_update, prepare_target, solve_upnp,
    subset_target)

PP = np.array([319.5, 239.5])
ALPHA = 800.0
FULL = prepare_target(RigPoints())
MARKERS = {m.id: m for m in RigMarkers()}


def _mask(*marker_ids):
    visible = np.zeros(len(FULL.p_T), dtype=bool)
    for marker_id in marker_ids:
        visible[4 * marker_id:4 * marker_id + 4] = True
    return visible


def _view(marker_ids, tilt_deg, *, distance=0.6, azimuth_deg=30.0,
          roll_deg=20.0):
    """X_CT of a camera looking at the centre of the markers' face along a
    line tilted by ``tilt_deg`` from the face's normal (the rig's own
    normal, RigMarkers), so the angle between the normal and the optical
    axis is the tilt."""
    normal = MARKERS[marker_ids[0]].normal_T
    centre = FULL.p_T[_mask(*marker_ids)].mean(axis=0)
    side = np.cross(normal, [0.3, 0.5, 0.8])
    side /= np.linalg.norm(side)
    axis = RotationMatrix(AngleAxis(math.radians(azimuth_deg),
                                    normal)).matrix() @ side
    z_C = -(RotationMatrix(AngleAxis(math.radians(tilt_deg),
                                     axis)).matrix() @ normal)
    x_C = np.cross(z_C, normal if tilt_deg > 0 else side)
    x_C /= np.linalg.norm(x_C)
    x_C = RotationMatrix(AngleAxis(math.radians(roll_deg),
                                   z_C)).matrix() @ x_C
    R_TC = np.column_stack([x_C, np.cross(z_C, x_C), z_C])
    X_TC = RigidTransform(RotationMatrix(R_TC), centre - distance * z_C)
    return X_TC.inverse()


def _pixels(X_CT, visible, alpha=ALPHA):
    p_C = X_CT.multiply(FULL.p_T[visible].T).T
    return alpha * p_C[:, :2] / p_C[:, 2:3] + PP, p_C


FACES = {"front_left": (0, 1, 2), "front_right": (3, 4, 5),
         "top": (6, 7, 8), "top_two": (6, 8)}


@pytest.mark.parametrize("face", FACES)
def test_a_tilted_face_gives_the_pose_and_alpha_noise_free(face):
    ids = FACES[face]
    visible = _mask(*ids)
    target = subset_target(FULL, visible, planar=True)
    assert target.planar
    X_CT = _view(ids, 35.0)
    uv, p_C = _pixels(X_CT, visible)
    # The homography's α: single precision (OpenCV's fit), so 1e-4.
    measured = focal_from_homography(plane_homography(target, uv, PP))
    assert measured == pytest.approx(ALPHA, rel=1e-4)
    # Refined from a carried α̂ 12 % off: the truth.
    fit = fit_planar(target, uv, PP, 700.0)
    assert fit.focal_observable
    assert fit.focal_length == pytest.approx(ALPHA, rel=1e-6)
    assert fit.plane_tilt == pytest.approx(math.radians(35.0), abs=1e-6)
    np.testing.assert_allclose(fit.points_C, p_C, atol=1e-6)
    # The full rig's control points, where the servo reads them.
    np.testing.assert_allclose(
        fit.control_points_C,
        X_CT.multiply(FULL.control_points_T.T).T, atol=1e-6)


def test_the_homography_alpha_does_not_depend_on_the_plane_axes():
    visible = _mask(3, 4, 5)
    target = subset_target(FULL, visible, planar=True)
    uv, _ = _pixels(_view((3, 4, 5), 40.0), visible)
    H = plane_homography(target, uv, PP)
    alphas = []
    for angle in np.linspace(0.0, math.pi, 7):
        c, s = math.cos(angle), math.sin(angle)
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        scale = np.diag([1.0, 1.0, 1.0 / 0.3])   # and the plane's unit
        alphas.append(focal_from_homography(H @ turn @ scale))
    np.testing.assert_allclose(alphas, alphas[0], rtol=1e-9)


def test_noisy_alpha_is_opencvs_single_view_calibration_and_within_bounds():
    """With corner noise, the fitted α is the maximum-likelihood α that
    cv2.calibrateCamera finds for the same view (one plane, square pixels,
    principal point fixed, no distortion), and over many frames its error
    stays within the variance the fit reports."""
    ids = (0, 1, 2)
    visible = _mask(*ids)
    target = subset_target(FULL, visible, planar=True)
    X_CT = _view(ids, 40.0)
    uv0, _ = _pixels(X_CT, visible)
    # The face's points in its own plane (z = 0) for OpenCV, from the
    # markers' face frame.
    marker = MARKERS[ids[0]]
    p_F = (FULL.p_T[visible] - marker.p_TM) @ marker.R_TM
    assert np.abs(p_F[:, 2]).max() < 1e-12
    rng = np.random.default_rng(5)
    flags = (cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT
             | cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_ZERO_TANGENT_DIST
             | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    errors, sigmas = [], []
    for k in range(40):
        uv = uv0 + rng.normal(0.0, 0.3, uv0.shape)
        fit = fit_planar(target, uv, PP, 760.0)
        assert fit.focal_observable
        errors.append(fit.focal_length - ALPHA)
        sigmas.append(math.sqrt(fit.focal_variance))
        if k < 3:
            K = np.array([[760.0, 0.0, PP[0]], [0.0, 760.0, PP[1]],
                          [0.0, 0.0, 1.0]])
            _, K, *_ = cv2.calibrateCamera(
                [p_F.astype(np.float32)], [uv.astype(np.float32)],
                (640, 480), K, np.zeros(5), flags=flags, criteria=criteria)
            # calibrateCamera reads the pixels in single precision.
            assert fit.focal_length == pytest.approx(K[0, 0], rel=1e-5)
    errors, sigmas = np.array(errors), np.array(sigmas)
    assert np.all(np.abs(errors) < 4.0 * sigmas)
    assert abs(errors.mean()) < 3.0 * errors.std() / math.sqrt(len(errors))
    assert errors.std() < np.median(sigmas) < 2.5 * errors.std()


def test_a_face_seen_face_on_carries_alpha():
    ids = (3, 4, 5)
    visible = _mask(*ids)
    target = subset_target(FULL, visible, planar=True)
    for tilt in (0.0, 0.5 * math.degrees(MIN_TILT)):
        X_CT = _view(ids, tilt)
        uv, p_C = _pixels(X_CT, visible)
        # The true α carried: the true pose.
        fit = fit_planar(target, uv, PP, ALPHA)
        assert not fit.focal_observable and fit.focal_length == ALPHA
        assert fit.focal_variance == math.inf
        assert fit.plane_tilt < MIN_TILT
        np.testing.assert_allclose(fit.points_C, p_C, atol=1e-6)
        # A wrong α carried stays as it is, with a pose that explains the
        # image with it: nothing jumps, nothing is NaN.
        fit = fit_planar(target, uv, PP, 700.0)
        assert fit.focal_length == 700.0
        assert np.isfinite(fit.points_C).all()
        projected = 700.0 * fit.points_C[:, :2] / fit.points_C[:, 2:3] + PP
        assert np.abs(projected - uv).max() < (1e-6 if tilt == 0.0 else 0.5)
    # The filter given no measurement only predicts.
    config = FocalFilterConfig()
    state = FocalFilterState(812.0, 9.0)
    after = focal_filter_update(state, 805.0, math.inf, dt=0.05,
                                config=config)
    assert after.estimate == 812.0
    assert after.variance == pytest.approx(
        9.0 + (config.process_std_fraction * 812.0) ** 2 * 0.05)


def test_uncalibrated_pnp_refuses_a_planar_subset():
    visible = _mask(6, 7, 8)
    uv, _ = _pixels(_view((6, 7, 8), 30.0), visible)
    with pytest.raises(ValueError, match="planar"):
        subset_target(FULL, visible)
    with pytest.raises(ValueError, match="planar"):
        solve_upnp(subset_target(FULL, visible, planar=True), uv, PP)
    with pytest.raises(ValueError, match="too few"):
        solve_planar(subset_target(FULL, _mask(6), planar=True),
                     uv[:4][:3], PP, ALPHA)


def _estimator(camera, **config):
    servo = ServoConfig(assumed_focal_length=960.0)
    for key, value in config.items():
        setattr(servo, key, value)
    return UibvsEstimator(FULL.p_T, camera, servo, period=0.05)


def _run(system, frames, visibility):
    """Steps ``system`` once per frame of pixels (N, 2) in one context;
    the outputs after each step."""
    context = system.CreateDefaultContext()
    system.get_visibility_input_port().FixValue(context, visibility)
    system.get_features_valid_input_port().FixValue(context, [1.0])
    values = system.AllocateDiscreteVariables()
    outputs = []
    for uv in frames:
        system.get_features_input_port().FixValue(context, uv.reshape(-1))
        system.CalcForcedDiscreteVariableUpdate(context, values)
        context.SetDiscreteState(values)
        outputs.append({name: system.GetOutputPort(name).Eval(context).copy()
                        for name in ("status", "control_points_C",
                                     "focal_length", "intrinsics",
                                     "intrinsics_std", "camera_twist")})
    return outputs


def _full_frame(X_CT, visible, alpha=ALPHA):
    uv = np.zeros((len(FULL.p_T), 2))
    uv[visible] = _pixels(X_CT, visible, alpha)[0]
    return uv


def test_the_estimator_servos_on_one_face():
    """One face in view: STATUS_OK, the full rig's control points where
    they are, α measured."""
    ids = (3, 4, 5)
    visible = _mask(*ids)
    X_CT = _view(ids, 45.0)
    out = _run(_estimator(PP, focal_filter=False),
               [_full_frame(X_CT, visible)], visible.astype(float))[-1]
    assert out["status"][0] == STATUS_OK
    np.testing.assert_allclose(
        out["control_points_C"],
        X_CT.multiply(FULL.control_points_T.T).T.reshape(-1), atol=1e-6)
    assert out["focal_length"][0] == pytest.approx(ALPHA, rel=1e-6)
    assert np.isfinite(out["camera_twist"]).all()
    assert np.abs(out["camera_twist"]).max() > 0.0


def test_one_face_holds_the_lens_the_estimator_estimates():
    """servo.intrinsics "estimate" with one face in view: the lens stays
    at the filter's mean (here the image centre and no distortion, while
    the true principal point is 8 px off it), its standard deviations at
    the prior's; the pose and α come through that lens."""
    ids = (3, 4, 5)
    visible = _mask(*ids)
    X_CT = _view(ids, 45.0)
    true_pp = PP + [8.0, -5.0]
    uv = np.zeros((len(FULL.p_T), 2))
    p_C = X_CT.multiply(FULL.p_T[visible].T).T
    uv[visible] = ALPHA * p_C[:, :2] / p_C[:, 2:3] + true_pp
    system = _estimator(ControllerCamera(
        CameraIntrinsics(focal_length=ALPHA,
                         principal_point=true_pp.tolist()), "estimate"),
        focal_filter=False)
    out = _run(system, [uv], visible.astype(float))[-1]
    assert out["status"][0] == STATUS_OK
    np.testing.assert_array_equal(out["intrinsics"][1:], np.concatenate(
        [PP, np.zeros(5)]))
    np.testing.assert_array_equal(out["intrinsics_std"][1:],
                                  prior_std(LensFilterConfig()))
    # Through the held lens: what the pinhole path makes of the pixels
    # with the centre as principal point (another fit, the same optimum).
    pinhole = _run(_estimator(PP, focal_filter=False), [uv],
                   visible.astype(float))[-1]
    assert out["focal_length"][0] == pytest.approx(
        pinhole["focal_length"][0], rel=1e-7)
    np.testing.assert_allclose(out["control_points_C"],
                               pinhole["control_points_C"], atol=1e-7)
    assert out["focal_length"][0] == pytest.approx(ALPHA, rel=0.03)


def test_the_estimator_carries_alpha_through_a_face_on_view():
    ids = (0, 1, 2)
    visible = _mask(*ids)
    system = _estimator(PP, focal_filter=True)
    rng = np.random.default_rng(2)
    frames = [_full_frame(_view(ids, 0.0, distance=0.6 + 0.01 * k),
                          visible) + rng.normal(0.0, 0.2, (36, 2))
              for k in range(4)]
    out = _run(system, frames, visible.astype(float))
    for step in out:
        assert step["status"][0] == STATUS_OK
        for value in step.values():
            assert np.isfinite(value).all()
        # No measurement: α̂ is the initial 960, not a jump to the true 800.
        assert step["focal_length"][0] == 960.0
    std = [step["intrinsics_std"][0] for step in out]
    assert np.all(np.diff(std) > 0.0)        # only predicted: it grows


def test_a_mission_that_sees_one_face_only_flies_to_the_goal():
    """Ground-truth features with the front-left and top markers hidden
    from the start: the servo sees the front-right face alone, yet
    converges, and α̂ goes from the assumed 960 px to the true 800."""
    from uam_drake.analysis.sweep import DrawScenario, StopPhase, SweepCase
    from uam_drake.mission.diagram import RunMission
    from uam_drake.scenario import LoadScenario
    scenario = DrawScenario(LoadScenario("default.yaml"),
                            SweepCase(seed=154014))
    hidden = scenario.faults.hidden_markers
    hidden.start, hidden.duration, hidden.ids = 0.0, 1e3, [0, 1, 2, 6, 7, 8]
    result = RunMission(scenario, stop_phase=StopPhase("target"))
    summary = result.summary()
    seen = result.visibility > 0.5
    assert not seen[:, :12].any() and not seen[:, 24:].any()
    assert seen[:, 12:24].any()
    assert summary["supervisor_success"] and not summary["aborted"]
    assert summary["collisions"] == 0
    criteria = scenario.success
    assert summary["final_position_error"] < criteria.position_tolerance
    assert summary["final_orientation_error"] < \
        criteria.orientation_tolerance
    assert summary["focal_length_estimate"] == pytest.approx(ALPHA,
                                                             rel=0.01)
