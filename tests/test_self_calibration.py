"""Self-calibration in the loop (uam_drake.vision.self_calibration and the
estimator's servo.intrinsics): the fit's Jacobian against finite
differences, known intrinsics recovered from noisy synthetic corners
(cv2.projectPoints makes them), weak views that must not diverge, the gate
on a false detection, and what each mode lets the controller know."""

import math

import cv2
import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from uam_drake.vision.camera_knowledge import ControllerCamera
from uam_drake.control.config import ServoConfig
from uam_drake.control.estimator import STATUS_OK, UibvsEstimator
from uam_drake.errors import ScenarioError
from uam_drake.geometry import exp_so3
from uam_drake.scenario import LoadScenario, ValidateScenario
from uam_drake.vision.config import (
    CameraIntrinsics, FocalFilterConfig, LensFilterConfig)
from uam_drake.vision.self_calibration import (
    LENS_NAMES, LensState, _jacobian, _project, estimated_mask,
    lens_filter_init, lens_filter_predict, lens_filter_update,
    pinhole_pixels, prior_std, refine_with_lens)
from uam_drake.vision.target import RigPoints
from uam_drake.vision.upnp import (
    focal_filter_init, focal_filter_update, prepare_target, solve_upnp,
    subset_target)

CENTRE = (319.5, 239.5)
TRUE_PP = np.array([334.5, 229.5])
TRUE_D = np.array([-0.25, 0.05, 0.001, -0.0005, 0.0])
TRUE_F = 800.0


def _cv2_pixels(p_C, focal, pp, distortion):
    """The reference projection: OpenCV's."""
    K = np.array([[focal, 0.0, pp[0]], [0.0, focal, pp[1]], [0, 0, 1.0]])
    uv, _ = cv2.projectPoints(p_C.reshape(-1, 1, 3), np.zeros(3),
                              np.zeros(3), K, np.asarray(distortion, float))
    return uv.reshape(-1, 2)


def _view(rng, distance=0.7, spread=0.15):
    """A camera pose looking at the rig from about ``distance`` [m]."""
    R = exp_so3(np.array([math.pi, 0.0, 0.0]) + rng.normal(0.0, spread, 3))
    t = np.array([0.0, 0.0, distance]) + rng.normal(
        0.0, [0.04, 0.04, 0.1 * distance])
    return R, t


def _run_filter(p_T, frames, rng, noise=0.3, config=None, focal0=960.0,
                camera=None):
    """The self-calibration of ``frames`` views of the camera ``camera``
    (α, principal point, distortion; default the module's TRUE_*);
    returns the last lens state, the focal filter's state and the fits."""
    focal_true, pp_true, distortion_true = camera or (TRUE_F, TRUE_PP,
                                                      TRUE_D)
    config = config or LensFilterConfig()
    focal_config = FocalFilterConfig()
    target = prepare_target(p_T)
    state = lens_filter_init(CENTRE, np.zeros(5), config)
    focal = focal_filter_init(focal0, focal_config)
    fits = []
    for R, t in frames:
        p_C = p_T @ R.T + t
        uv = _cv2_pixels(p_C, focal_true, pp_true, distortion_true) \
            + rng.normal(0.0, noise, (len(p_T), 2))
        prior = lens_filter_predict(state, 0.05, config)
        start = pinhole_pixels(uv, focal.estimate, prior.mean)
        solution = solve_upnp(target, start, prior.mean[:2])
        fit = refine_with_lens(target, uv, solution, prior, config)
        state, _ = lens_filter_update(prior, fit, config)
        focal = focal_filter_update(focal, fit.focal_length,
                                    fit.focal_variance, dt=0.05,
                                    config=focal_config)
        fits.append(fit)
    return state, focal, fits


def test_the_fit_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    p_T = RigPoints()
    R, t = _view(rng)
    uv_T = rng.uniform(0.0, 600.0, (2, len(p_T)))
    lens = np.concatenate([TRUE_PP, [-0.2, 0.07, 0.002, -0.001, 0.03]])
    alpha = 812.0
    columns = np.arange(7)
    residual, intermediates = _project(p_T, uv_T, R, t, alpha, lens)
    J = _jacobian(alpha, columns, intermediates)
    h = 1e-6
    for k in range(14):
        def shifted(sign):
            step = np.zeros(14)
            step[k] = sign * h
            lens_k = lens.copy()
            lens_k += step[7:]
            return _project(p_T, uv_T, exp_so3(step[:3]) @ R, t + step[3:6],
                            alpha + step[6], lens_k)[0]
        numeric = (shifted(1.0) - shifted(-1.0)) / (2.0 * h)
        assert np.allclose(J[:, k], numeric, rtol=1e-5,
                           atol=1e-5 * np.abs(numeric).max() + 1e-6), k


def test_the_fit_projects_as_opencv_does():
    rng = np.random.default_rng(4)
    p_T = RigPoints()
    R, t = _view(rng)
    lens = np.concatenate([TRUE_PP, TRUE_D])
    uv = _cv2_pixels(p_T @ R.T + t, TRUE_F, TRUE_PP, TRUE_D)
    residual, _ = _project(p_T, uv.T, R, t, TRUE_F, lens)
    assert np.abs(residual).max() < 1e-9


def test_a_fit_reports_each_points_residual_as_its_pixels_miss():
    """CalibratedFrame.point_residuals: the distance from each measured
    pixel to the fitted point projected through the fitted camera
    (uam_drake.vision.outliers' own projection the reference)."""
    from uam_drake.vision.outliers import reprojection_residuals
    rng = np.random.default_rng(6)
    p_T = RigPoints()
    R, t = _view(rng)
    uv = _cv2_pixels(p_T @ R.T + t, TRUE_F, TRUE_PP, TRUE_D) \
        + rng.normal(0.0, 0.3, (len(p_T), 2))
    uv[3] += [6.0, -4.0]                 # one corner off by pixels
    config = LensFilterConfig()
    prior = lens_filter_init(CENTRE, [0.0] * 5, config)
    target = prepare_target(p_T)
    frame = refine_with_lens(target, uv, solve_upnp(
        target, pinhole_pixels(uv, 900.0, prior.mean), prior.mean[:2]),
        prior, config)
    expected = reprojection_residuals(frame.points_C, uv, frame.focal_length,
                                      frame.lens[:2], frame.lens[2:])
    np.testing.assert_allclose(frame.point_residuals, expected, atol=1e-9)
    assert np.argmax(frame.point_residuals) == 3


def test_known_intrinsics_are_recovered_from_noisy_corners():
    rng = np.random.default_rng(5)
    p_T = RigPoints()
    frames = [_view(rng) for _ in range(120)]
    state, focal, fits = _run_filter(p_T, frames, rng, noise=0.3)
    assert np.abs(state.principal_point - TRUE_PP).max() < 1.0
    assert abs(state.distortion[0] - TRUE_D[0]) < 0.01
    assert abs(state.distortion[1] - TRUE_D[1]) < 0.03
    assert np.abs(state.distortion[2:4] - TRUE_D[2:4]).max() < 5e-4
    assert abs(state.distortion[4] - TRUE_D[4]) < 0.1
    assert abs(focal.estimate - TRUE_F) / TRUE_F < 0.005
    # The reported uncertainty covers the error (within 4 σ).
    std = np.sqrt(state.covariance.diagonal())
    error = np.abs(state.mean - np.concatenate([TRUE_PP, TRUE_D]))
    assert np.all(error[:6] < 4.0 * std[:6] + 1e-3)
    # The noise estimate follows the corners' 0.3 px.
    assert 0.2 < math.sqrt(state.pixel_variance) < 0.45
    assert all(f.reprojection_rms < 1.0 for f in fits[10:])


def test_a_lens_with_large_higher_terms_is_recovered():
    """A Kinect's published lens (TUM RGB-D 'Freiburg 1 RGB': k2 −0.95,
    k3 1.16, α 516.9 px) from views at about 0.55 m: the prior is wide
    enough for it, and k1 comes out within 0.02."""
    focal, pp = 516.9, np.array([318.6, 255.3])
    distortion = np.array([0.2624, -0.9531, -0.0054, 0.0026, 1.1633])
    rng = np.random.default_rng(11)
    frames = [_view(rng, distance=0.75, spread=0.1) for _ in range(150)]
    state, focal_state, _ = _run_filter(RigPoints(), frames, rng,
                                        noise=0.3, focal0=1.2 * focal,
                                        camera=(focal, pp, distortion))
    assert abs(state.distortion[0] - distortion[0]) < 0.02
    assert np.abs(state.principal_point - pp).max() < 2.0
    assert abs(focal_state.estimate / focal - 1.0) < 0.005


def test_a_far_small_rig_keeps_the_lens_near_its_prior():
    """3 m away the rig covers a tenth of the image: the views hold little
    of the distortion, so the estimate must stay bounded by the prior and
    report that it is not known (its std stays near the prior's)."""
    rng = np.random.default_rng(6)
    p_T = RigPoints()
    frames = [_view(rng, distance=3.0, spread=0.05) for _ in range(60)]
    state, focal, _ = _run_filter(p_T, frames, rng, noise=0.5)
    config = LensFilterConfig()
    prior = prior_std(config)
    std = np.sqrt(state.covariance.diagonal())
    assert np.all(np.isfinite(state.mean)) and np.isfinite(focal.estimate)
    # k2 is unobservable from so small an image: its std stays > 90 % of
    # the prior's, and its estimate within the prior's 3 σ.
    assert std[3] > 0.9 * prior[3]
    assert abs(state.mean[3]) < 3.0 * prior[3]
    # The principal point stays within the prior's 3 σ of the truth.
    assert np.abs(state.principal_point - TRUE_PP).max() < 3.0 * prior[0]
    assert 400.0 < focal.estimate < 1200.0


def test_few_markers_do_not_make_the_estimate_diverge():
    """Eight corners of two markers on different faces (non-coplanar, the
    fewest UPnP needs plus two), noisy: the fit stays finite and bounded."""
    rng = np.random.default_rng(7)
    p_T = RigPoints()
    # Two markers of different faces of the rig: corners 0-3 and the last
    # four.
    keep = np.zeros(len(p_T), dtype=bool)
    keep[:4] = True
    keep[-4:] = True
    target = subset_target(prepare_target(p_T), keep)
    frames = [_view(rng) for _ in range(40)]
    state, focal, _ = _run_filter(target.p_T, frames, rng, noise=0.5)
    prior = prior_std(LensFilterConfig())
    assert np.all(np.isfinite(state.mean))
    assert np.abs(state.principal_point - np.array(CENTRE)).max() \
        < 3.0 * prior[0]
    assert np.abs(state.distortion[:2]).max() < 3.0 * prior[2]
    assert 400.0 < focal.estimate < 1200.0


def test_a_false_detection_is_gated_out():
    rng = np.random.default_rng(8)
    p_T = RigPoints()
    frames = [_view(rng) for _ in range(40)]
    state, focal, _ = _run_filter(p_T, frames, rng, noise=0.3)
    config = LensFilterConfig()
    target = prepare_target(p_T)
    R, t = _view(rng)
    uv = _cv2_pixels(p_T @ R.T + t, TRUE_F, TRUE_PP, TRUE_D)
    uv[:4] += 25.0                      # one marker's corners off by pixels
    prior = lens_filter_predict(state, 0.05, config)
    solution = solve_upnp(target, pinhole_pixels(uv, focal.estimate,
                                                 prior.mean),
                          prior.mean[:2])
    fit = refine_with_lens(target, uv, solution, prior, config)
    kept, taken = lens_filter_update(prior, fit, config)
    assert not taken and kept.rejections == 1
    assert np.array_equal(kept.mean, prior.mean)
    # A clean frame right after is taken.
    uv = _cv2_pixels(p_T @ R.T + t, TRUE_F, TRUE_PP, TRUE_D)
    fit = refine_with_lens(target, uv, solve_upnp(
        target, pinhole_pixels(uv, focal.estimate, kept.mean),
        kept.mean[:2]), kept, config)
    assert lens_filter_update(kept, fit, config)[1]


def test_a_zero_prior_std_holds_a_parameter():
    config = LensFilterConfig(principal_point_std=0.0,
                              distortion_std=[0.3, 0.0, 0.0, 0.0, 0.0])
    assert estimated_mask(config).tolist() == [False, False, True, False,
                                                False, False, False]
    rng = np.random.default_rng(9)
    state, _, _ = _run_filter(RigPoints(), [_view(rng) for _ in range(5)],
                              rng, config=config)
    assert tuple(state.principal_point) == CENTRE
    assert state.distortion[1:].tolist() == [0.0] * 4
    assert state.distortion[0] != 0.0


def test_lens_state_vector_round_trip():
    state = LensState(np.arange(7.0), np.diag(np.arange(1.0, 8.0)), 0.25, 3)
    back = LensState.from_vector(state.to_vector())
    assert np.array_equal(back.mean, state.mean)
    assert np.array_equal(back.covariance, state.covariance)
    assert back.pixel_variance == 0.25 and back.rejections == 3
    assert len(LENS_NAMES) == 7


# -- the estimator system and what each mode knows --------------------------

def _estimator_outputs(camera, intrinsics, uv, p_T, steps=1):
    config = ServoConfig(intrinsics=intrinsics, assumed_focal_length=960.0,
                         desired_camera_pose=ServoConfig().desired_camera_pose)
    system = UibvsEstimator(p_T, camera, config, period=0.05)
    context = system.CreateDefaultContext()
    system.get_features_valid_input_port().FixValue(context, [1.0])
    values = system.AllocateDiscreteVariables()
    # Each frame with its own hundredth of a pixel of noise (the same for
    # every call): a frame repeated bit for bit is a frozen camera, which
    # the estimator holds on.
    rng = np.random.default_rng(0)
    for _ in range(steps):
        system.get_features_input_port().FixValue(
            context, uv.reshape(-1) + rng.normal(0.0, 0.01, uv.size))
        system.CalcForcedDiscreteVariableUpdate(context, values)
        context.SetDiscreteState(values)
    return {name: system.GetOutputPort(name).Eval(context).copy()
            for name in ("camera_twist", "focal_length", "intrinsics",
                         "intrinsics_std", "status", "control_points_C")}


def _rig_view():
    p_T = RigPoints()
    X_CT = RigidTransform(RollPitchYaw(math.pi - 0.1, 0.1, 0.4),
                          [0.02, 0.01, 0.6])
    return p_T, X_CT.multiply(p_T.T).T


def test_centre_is_the_estimator_of_a_fixed_principal_point():
    """"centre" runs the paper's pinhole path with the image centre: the
    same outputs, bit for bit, as the estimator given that point."""
    p_T, p_C = _rig_view()
    camera = CameraIntrinsics(principal_point=[334.5, 229.5],
                              distortion=TRUE_D.tolist())
    uv = _cv2_pixels(p_C, TRUE_F, TRUE_PP, TRUE_D)
    centre = _estimator_outputs(ControllerCamera(camera, "centre"),
                                "centre", uv, p_T, steps=3)
    fixed = _estimator_outputs(CENTRE, "centre", uv, p_T, steps=3)
    for name in ("camera_twist", "focal_length", "control_points_C"):
        assert np.array_equal(centre[name], fixed[name]), name
    assert centre["intrinsics"][1:3].tolist() == list(CENTRE)
    assert not centre["intrinsics"][3:].any()
    assert not centre["intrinsics_std"][1:].any()


def test_only_known_reads_the_true_principal_point_and_distortion():
    camera = CameraIntrinsics(principal_point=[334.5, 229.5],
                              distortion=TRUE_D.tolist(), focal_length=777.0)
    for mode in ("estimate", "centre"):
        knowledge = ControllerCamera(camera, mode)
        assert knowledge.principal_point == CENTRE
        assert knowledge.distortion == (0.0,) * 5
        assert knowledge.focal_length is None
    known = ControllerCamera(camera, "known")
    assert known.principal_point == (334.5, 229.5)
    assert known.distortion == tuple(TRUE_D)
    assert known.focal_length == 777.0


def test_estimate_outputs_the_lens_and_its_uncertainty():
    p_T, p_C = _rig_view()
    camera = CameraIntrinsics(principal_point=[334.5, 229.5],
                              distortion=TRUE_D.tolist())
    uv = _cv2_pixels(p_C, TRUE_F, TRUE_PP, TRUE_D)
    out = _estimator_outputs(ControllerCamera(camera, "estimate"),
                             "estimate", uv, p_T, steps=5)
    assert out["status"][0] == STATUS_OK
    assert np.abs(out["intrinsics"][1:3] - TRUE_PP).max() < 2.0
    assert abs(out["intrinsics"][3] - TRUE_D[0]) < 0.02
    prior = prior_std(LensFilterConfig())
    assert np.all(out["intrinsics_std"][1:8] < prior)
    # The known lens: the truth, held, and α starts at the known α.
    known = _estimator_outputs(ControllerCamera(camera, "known"), "known",
                               uv, p_T)
    assert np.allclose(known["intrinsics"][1:], np.concatenate(
        [TRUE_PP, TRUE_D]))
    assert abs(known["focal_length"][0] - TRUE_F) < 2.0
    assert not known["intrinsics_std"][1:].any()


def test_servo_intrinsics_and_lens_keys_are_checked():
    scenario = LoadScenario("default.yaml")
    scenario.servo.intrinsics = "calibrated"
    with pytest.raises(ScenarioError, match="servo.intrinsics"):
        ValidateScenario(scenario)
    scenario = LoadScenario("default.yaml")
    scenario.servo.lens.distortion_std = [0.1, 0.1]
    with pytest.raises(ScenarioError, match="servo.lens.distortion_std"):
        ValidateScenario(scenario)
    scenario = LoadScenario("default.yaml")
    scenario.servo.lens.principal_point_std = float("nan")
    with pytest.raises(ScenarioError, match="servo.lens.principal_point_std"):
        ValidateScenario(scenario)


def test_centre_flies_the_default_mission_as_the_pinhole_estimator_did(
        monkeypatch):
    """The default ground-truth mission under "centre" is the mission of
    the estimator given only the image centre (the Python API before
    servo.intrinsics): the same summary to the last digit, up to the
    convergence."""
    import yaml

    import uam_drake.assembly.controller_half as controller_half
    from uam_drake.mission.diagram import RunMission
    from uam_drake.scenario import ScenarioDirectory

    data = yaml.safe_load((ScenarioDirectory() / "default.yaml").read_text())
    data["vision"]["feature_source"] = "ground_truth"
    data.setdefault("station", {})["render_camera"] = False
    data["servo"]["intrinsics"] = "centre"
    scenario = LoadScenario(text=yaml.safe_dump(data))

    def run():
        result = RunMission(scenario, duration=16.0)
        summary = result.summary()
        return {key: summary[key] for key in (
            "time_to_target", "final_position_error",
            "final_orientation_error", "focal_length_estimate",
            "servo_start_time")}, result

    centre, result = run()
    assert centre["time_to_target"] > 0.0
    monkeypatch.setattr(controller_half, "ControllerCamera",
                        lambda camera, mode: tuple(camera.ImageCentre()))
    bare, _ = run()
    assert centre == bare
    # And "centre" reported the centre and no lens throughout.
    assert np.all(result.intrinsics[:, 1:3] == CENTRE)
    assert not result.intrinsics[:, 3:].any()


def test_a_still_view_is_not_a_new_keyframe():
    from uam_drake.vision.self_calibration import is_new_view
    rng = np.random.default_rng(12)
    uv = rng.uniform(0, 600, (36, 2))
    seen = np.ones(36, dtype=bool)
    still = uv + rng.normal(0.0, 0.3, uv.shape)     # detector noise only
    assert not is_new_view(still, seen, uv, seen, motion=2.0, min_points=12)
    moved = uv + np.array([2.5, 0.0])
    assert is_new_view(moved, seen, uv, seen, motion=2.0, min_points=12)
    # Too few corners in common: a new view whatever their motion.
    other = seen.copy()
    other[:30] = False
    assert is_new_view(uv, other, uv, seen, motion=2.0, min_points=12)
    # No keyframe yet (nothing seen): the first frame is one.
    assert is_new_view(uv, seen, np.zeros_like(uv), np.zeros(36, bool),
                       motion=2.0, min_points=12)
