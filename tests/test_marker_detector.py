"""Marker detection on rendered pixels: accuracy against the true projection
over random poses, ids, bad images, the zoom lens, the planar-marker mode,
and the rendered free-camera loop."""

import cv2
import numpy as np
import pytest
from pydrake.systems.sensors import ImageRgba8U

from uam_drake.free_camera.diagram import RunFreeCamera
from uam_drake.scenario import LoadScenario
from uam_drake.vision.config import ZoomConfig
from uam_drake.vision.config import CameraIntrinsics
from uam_drake.vision.image_jacobian import project
from uam_drake.vision.marker_detector import (
    MarkerDetector, detect_features, make_detector, supports_pose, to_gray)
from uam_drake.vision.planar_marker import (
    planar_marker_features, virtual_points_T)
from uam_drake.sensors.rig_camera import RigRenderer
from uam_drake.vision.target import (
    CameraLookingAt, RandomRigView, RigMarkerIds, RigPoints)
from uam_drake.vision.upnp import solve_upnp
from uam_drake.sensors.zoom_lens import ZoomLens, zoom_factor, zoom_image

INTRINSICS = CameraIntrinsics()
P_T = RigPoints()


# The views of the rig the tests render (uam_drake.vision.target).
look_at = CameraLookingAt
random_pose = RandomRigView


@pytest.fixture(scope="module")
def renderer():
    return RigRenderer(INTRINSICS)


def truth(X_TC, intrinsics=INTRINSICS, factor=1.0):
    uv = project(X_TC.inverse().multiply(P_T.T).T, intrinsics.focal_length,
                 intrinsics.principal_point)
    pp = np.asarray(intrinsics.principal_point)
    return pp + factor * (uv - pp)


def rgba(rgb) -> ImageRgba8U:
    image = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    image.mutable_data[:, :, :3] = rgb
    image.mutable_data[:, :, 3] = 255
    return image


def test_accuracy_over_random_poses(renderer):
    rng = np.random.default_rng(20261213)
    detector = make_detector()
    errors, seen, valid = [], [], []
    for _ in range(50):
        X_TC = random_pose(rng)
        detection = detect_features(renderer.Render(X_TC), detector=detector)
        error = np.linalg.norm(detection.uv - truth(X_TC), axis=1)
        # No wrong id: every detected marker's corners are where that
        # marker's corners project.
        for i, marker_id in enumerate(RigMarkerIds()):
            if marker_id in detection.ids:
                assert np.median(error[4 * i:4 * i + 4]) < 3.0
        errors.extend(error[detection.visible])
        seen.append(len(detection.ids))
        valid.append(detection.valid)
        if not detection.valid:
            # Fewer than six corners: one marker or none.
            assert len(detection.ids) <= 1
    assert np.median(errors) <= 0.3
    assert np.mean(seen) >= 5 and np.mean(valid) >= 0.8


def test_supports_pose_needs_six_corners_not_on_a_line():
    # Rig ids 0-2 on the front-left face, 3-5 front-right, 6-8 on top.
    def mask(*marker_ids):
        visible = np.zeros(len(P_T), dtype=bool)
        for marker_id in marker_ids:
            visible[4 * marker_id:4 * marker_id + 4] = True
        return visible
    assert not supports_pose(P_T, mask())
    assert not supports_pose(P_T, mask(6))          # one marker: 4 corners
    assert supports_pose(P_T, mask(0, 1, 2))        # one face: a plane
    assert supports_pose(P_T, mask(6, 7))
    assert supports_pose(P_T, mask(0, 3))           # two faces
    five = mask(0, 3)
    five[[1, 2, 13]] = False                        # 5 corners on 2 faces
    assert not supports_pose(P_T, five)
    five[13] = True                                 # 6: enough again
    assert supports_pose(P_T, five)
    # Points on a line give no pose, however many.
    line = np.outer(np.linspace(0.0, 1.0, len(P_T)), [0.1, 0.2, 0.3])
    assert not supports_pose(line, np.ones(len(P_T), dtype=bool))


def test_edge_refinement_beats_opencv_subpix(renderer):
    rng = np.random.default_rng(7)
    edges, subpix = [], []
    for _ in range(10):
        X_TC = random_pose(rng)
        image = renderer.Render(X_TC)
        for out, method in ((edges, "edges"), (subpix, "subpix")):
            d = detect_features(image, detector=make_detector(method),
                                refine=method == "edges")
            out.extend(np.linalg.norm(d.uv - truth(X_TC), axis=1)[d.visible])
    assert np.median(edges) < 0.6 * np.median(subpix)


def test_no_detections_without_the_rig(renderer):
    rng = np.random.default_rng(3)
    images = [renderer.Render(look_at(np.array([0.0, 3.0, 1.0]),
                                      aim=(0.0, 5.0, 0.0)))]  # ground only
    images.append(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8))
    board = (np.indices((480, 640)).sum(axis=0) // 40 % 2 * 255)
    images.append(np.repeat(board[:, :, None], 3, axis=2).astype(np.uint8))
    for image in images:
        detection = detect_features(image)
        assert detection.ids == () and not detection.valid


@pytest.mark.parametrize("spoil", ["blank", "black", "saturated", "noise",
                                   "blur", "occlusion", "out_of_view"])
def test_bad_images_shrink_the_mask_never_a_wrong_id(renderer, spoil):
    X_TC = look_at(np.array([0.7, 0.1, 0.7]))
    image = renderer.Render(X_TC)
    rng = np.random.default_rng(5)
    if spoil == "blank":
        image = np.full_like(image, 128)
    elif spoil == "black":
        image = np.zeros_like(image)
    elif spoil == "saturated":
        image = np.full_like(image, 255)
    elif spoil == "noise":
        image = np.clip(image + rng.normal(0, 90, image.shape), 0,
                        255).astype(np.uint8)
    elif spoil == "blur":
        kernel = np.zeros((25, 25))
        kernel[12, :] = 1.0 / 25
        image = cv2.filter2D(image, -1, kernel)
    elif spoil == "occlusion":
        image = image.copy()
        image[:, :320] = 90
    elif spoil == "out_of_view":
        X_TC = look_at(np.array([0.7, 0.1, 0.7]), aim=(0.0, 0.35, 0.15))
        image = renderer.Render(X_TC)
    full = detect_features(renderer.Render(look_at(
        np.array([0.7, 0.1, 0.7]))))
    detection = detect_features(image)
    assert detection.visible.sum() <= full.visible.sum()
    error = np.linalg.norm(detection.uv - truth(X_TC), axis=1)
    # Right ids (an id mix-up would be off by a marker, > 20 px); markers
    # cut a few pixels by an occluder keep corners within a few pixels.
    assert np.all(error[detection.visible] < 5.0)
    if spoil in ("blank", "black", "saturated"):
        assert not detection.valid and detection.ids == ()
    if spoil in ("occlusion", "out_of_view"):
        assert 0 < detection.visible.sum() < full.visible.sum()


def test_bad_image_types_are_clear_errors():
    with pytest.raises(ValueError, match="uint8"):
        to_gray(np.zeros((480, 640, 3)))
    with pytest.raises(ValueError, match="shape"):
        to_gray(np.zeros((480, 640, 2), dtype=np.uint8))
    with pytest.raises(ValueError, match="ImageRgba8U or a numpy array"):
        to_gray([[0]])
    detector = MarkerDetector(width=640, height=480, period=0.05)
    context = detector.CreateDefaultContext()
    detector.get_rgb_image_input_port().FixValue(context,
                                                 ImageRgba8U(320, 240))
    values = detector.AllocateDiscreteVariables()
    with pytest.raises(ValueError, match="640×480"):
        detector.CalcForcedDiscreteVariableUpdate(context, values)


def test_marker_detector_system_matches_the_function(renderer):
    X_TC = look_at(np.array([0.7, -0.1, 0.6]))
    image = renderer.Render(X_TC)
    detector = MarkerDetector(width=640, height=480, period=0.05)
    context = detector.CreateDefaultContext()
    detector.get_rgb_image_input_port().FixValue(context, rgba(image))
    values = detector.AllocateDiscreteVariables()
    detector.CalcForcedDiscreteVariableUpdate(context, values)
    context.SetDiscreteState(values)
    expected = detect_features(image)
    np.testing.assert_allclose(
        detector.GetOutputPort("features").Eval(context),
        expected.uv.reshape(-1), atol=1e-9)
    np.testing.assert_array_equal(
        detector.GetOutputPort("visibility").Eval(context) > 0.5,
        expected.visible)
    assert detector.GetOutputPort("features_valid").Eval(context)[0] == 1.0


def test_zoom_factor_profiles_hand_computed():
    step = ZoomConfig(profile="step", start_time=2.0, factor=1.5)
    assert zoom_factor(step, 1.9) == 1.0 and zoom_factor(step, 2.0) == 1.5
    ramp = ZoomConfig(profile="ramp", start_time=2.0, factor=1.5,
                      duration=4.0)
    assert zoom_factor(ramp, 4.0) == pytest.approx(1.25)
    assert zoom_factor(ramp, 10.0) == pytest.approx(1.5)
    sine = ZoomConfig(profile="sine", start_time=0.0, factor=1.1, period=4.0)
    assert zoom_factor(sine, 1.0) == pytest.approx(1.1)
    assert zoom_factor(sine, 3.0) == pytest.approx(0.9)
    assert zoom_factor(ZoomConfig(), 100.0) == 1.0


def test_zoom_image_moves_pixels_about_the_principal_point():
    image = np.zeros((480, 640, 3), dtype=np.uint8)
    image[240 - 1:240 + 2, 400 - 1:400 + 2] = 255  # a dot at (400, 240)
    zoomed = zoom_image(image, 1.5, (320.0, 240.0)).astype(float)[:, :, 0]
    v, u = np.indices(zoomed.shape)
    centroid = np.array([(u * zoomed).sum(), (v * zoomed).sum()]) \
        / zoomed.sum()
    np.testing.assert_allclose(centroid, [320 + 1.5 * 80, 240], atol=0.05)


def test_zoom_lens_changes_the_upnp_focal_estimate_by_its_factor(renderer):
    X_TC = look_at(np.array([0.75, 0.1, 0.7]))
    image = renderer.Render(X_TC)
    base = detect_features(image)
    alpha = solve_upnp(P_T[base.visible], base.uv[base.visible],
                       INTRINSICS.principal_point).focal_length
    for factor in (0.8, 1.25):
        lens = ZoomLens(ZoomConfig(profile="step", start_time=0.0,
                                   factor=factor),
                        INTRINSICS.principal_point, 640, 480)
        context = lens.CreateDefaultContext()
        lens.GetInputPort("rgb_image").FixValue(context, rgba(image))
        zoomed = lens.GetOutputPort("rgb_image").Eval(context)
        d = detect_features(zoomed)
        alpha_zoomed = solve_upnp(P_T[d.visible], d.uv[d.visible],
                                  INTRINSICS.principal_point).focal_length
        assert alpha_zoomed / alpha == pytest.approx(factor, rel=0.02)


def test_planar_marker_mode_returns_the_focal_guess(renderer):
    """The paper's mode projects its virtual features with the intrinsic
    guess, so UPnP on them recovers the guess, not the true focal length
    (see uam_drake/vision/planar_marker.py)."""
    image = renderer.Render(look_at(np.array([0.6, 0.0, 0.8])))
    for guess in (700.0, 960.0):
        uv, valid = planar_marker_features(image, 7, guess,
                                           INTRINSICS.principal_point)
        assert valid
        alpha = solve_upnp(virtual_points_T(7), uv,
                           INTRINSICS.principal_point).focal_length
        assert alpha == pytest.approx(guess, rel=1e-6)


def test_rendered_free_camera_loop_converges_with_a_focal_error():
    scenario = LoadScenario("free_camera_rendered.yaml")
    scenario.free_camera.duration = 25.0
    result = RunFreeCamera(scenario)
    assert scenario.servo.assumed_focal_length == 960.0
    assert result.success
    assert abs(result.focal_length[-1] / 800.0 - 1.0) < 0.01
    assert np.nanmedian(result.detection_error) < 0.3
