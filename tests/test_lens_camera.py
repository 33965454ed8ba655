"""The true camera is a real camera: the ground-truth source and the
rendered camera project through the principal point and OpenCV's
distortion (uam_drake.vision.lens), cv2.projectPoints the reference; the
scenario checks of a distortion; the shipped real-camera scenarios."""

import cv2
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from uam_drake.analysis.station_response import SimulateStation
from uam_drake.errors import ScenarioError
from uam_drake.plant.station import MakeUamStation
from uam_drake.plant.uam_plant import BasePoseLookingAt
from uam_drake.scenario import LoadScenario
from uam_drake.sensors.camera import MakeCameraInfo
from uam_drake.sensors.ground_truth import observe_points
from uam_drake.sensors.lens_distortion import (
    LENS_SUPERSAMPLING, LensCanvas, LensDistortion, RenderCanvas)
from uam_drake.sensors.rig_camera import AddRigCamera, RigRenderer
from uam_drake.vision import lens
from uam_drake.vision.config import CameraIntrinsics
from uam_drake.vision.marker_detector import detect_features, make_detector
from uam_drake.vision.target import RigPoints

from test_marker_detector import look_at, random_pose

# An off-centre principal point and a webcam-like lens with all five terms.
PRINCIPAL_POINT = [331.25, 231.75]
DISTORTION = [-0.28, 0.09, 0.0012, -0.0021, -0.01]


def _reference(p_C, focal_length, principal_point, distortion):
    u0, v0 = principal_point
    K = np.array([[focal_length, 0.0, u0], [0.0, focal_length, v0],
                  [0.0, 0.0, 1.0]])
    uv, _ = cv2.projectPoints(np.asarray(p_C, dtype=np.float64),
                              np.zeros(3), np.zeros(3), K,
                              np.asarray(distortion, dtype=np.float64))
    return uv.reshape(-1, 2)


def _points_in_view(rng, count, half_angle=0.45):
    xy = rng.uniform(-half_angle, half_angle, (count, 2))
    z = rng.uniform(0.3, 3.0, count)
    return np.column_stack((xy * z[:, None], z))


def test_ground_truth_pixels_match_opencv_through_the_lens():
    intrinsics = CameraIntrinsics(principal_point=PRINCIPAL_POINT,
                                  distortion=DISTORTION)
    p_C = _points_in_view(np.random.default_rng(27), 200)
    uv, visible, _ = observe_points(p_C, intrinsics.focal_length,
                                    intrinsics, 0.0,
                                    np.random.default_rng(0))
    reference = _reference(p_C, intrinsics.focal_length, PRINCIPAL_POINT,
                           DISTORTION)
    inside = ((reference >= 0.0)
              & (reference <= (intrinsics.width - 1,
                               intrinsics.height - 1))).all(axis=1)
    # Most points fall inside the image; exactly those are seen.
    assert inside.sum() > 100
    np.testing.assert_array_equal(visible, inside)
    np.testing.assert_allclose(uv[visible], reference[visible], atol=1e-9)
    # The pinhole alone would put them elsewhere by pixels: the lens is
    # really applied.
    pinhole = _reference(p_C, intrinsics.focal_length, PRINCIPAL_POINT,
                         np.zeros(5))
    assert np.abs(pinhole[visible] - uv[visible]).max() > 5.0


def test_ground_truth_without_distortion_is_the_pinhole_bit_for_bit():
    intrinsics = CameraIntrinsics(principal_point=PRINCIPAL_POINT)
    p_C = _points_in_view(np.random.default_rng(3), 50)
    uv, visible, _ = observe_points(p_C, 812.5, intrinsics, 0.4,
                                    np.random.default_rng([0, 7]))
    noise = np.random.default_rng([0, 7]).standard_normal((50, 2)) * 0.4
    expected = 812.5 * p_C[:, :2] / p_C[:, 2:3] + PRINCIPAL_POINT + noise
    assert visible.any()
    np.testing.assert_array_equal(uv[visible], expected[visible])


def test_points_beyond_the_fold_are_not_seen():
    # k1 = −0.4 folds at r = 1/√1.2 ≈ 0.913, beyond the image's corners
    # (a valid lens), but a direction at r = 1.5 maps back to r_d = 0.15,
    # 120 px from the centre: inside the image, where no lens shows it.
    distortion = [-0.4, 0.0, 0.0, 0.0, 0.0]
    intrinsics = CameraIntrinsics(distortion=distortion)
    r_fold = lens.fold_radius(distortion)
    assert r_fold == pytest.approx(1.0 / np.sqrt(1.2))
    p_C = np.array([[1.5, 0.0, 1.0],            # beyond the fold
                    [0.0, -1.45, 1.0],          # beyond the fold
                    [0.43, 0.0, 1.0],           # at the image's right edge
                    [0.3, 0.2, 1.0],
                    [0.1, 0.1, -1.0]])          # behind the camera
    folded = _reference(p_C[:2], intrinsics.focal_length,
                        intrinsics.principal_point, distortion)
    assert ((folded >= 0.0) & (folded <= (639.0, 479.0))).all()
    _, visible, _ = observe_points(p_C, intrinsics.focal_length, intrinsics,
                                   0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(visible, [False, False, True, True, False])


@pytest.mark.parametrize("distortion, message", [
    ([-0.2, 0.05, 0.0, 0.0], "needs 5 entries"),
    ([-0.2, 0.05, 0.0, 0.0, 0.0, 0.0], "needs 5 entries"),
    ([-0.9, 0.0, 0.0, 0.0, 0.0], "folds back inside the image"),
    ([0.0, -1.5, 0.0, 0.0, 0.0], "folds back inside the image"),
])
def test_a_bad_distortion_is_a_scenario_error_naming_the_key(distortion,
                                                              message):
    text = f"camera: {{distortion: {distortion}}}\n"
    with pytest.raises(ScenarioError, match=r"camera\.distortion") as error:
        LoadScenario(text=text)
    assert message in str(error.value)


# ---------------------------------------------------------------------------
# The rendered camera.

DISTORTED = CameraIntrinsics(principal_point=PRINCIPAL_POINT,
                             distortion=DISTORTION)


def _rig_reference(X_TC, intrinsics):
    p_C = X_TC.inverse().multiply(RigPoints().T).T
    return _reference(p_C, intrinsics.focal_length,
                      intrinsics.principal_point, intrinsics.distortion)


def _lens_systems(diagram):
    return [s for s in diagram.GetSystems() if isinstance(s, LensDistortion)]


def test_detector_finds_rig_corners_where_opencv_projects_them_through_the_lens():
    renderer = RigRenderer(DISTORTED)
    assert len(_lens_systems(renderer._diagram)) == 1
    detector = make_detector()
    rng = np.random.default_rng(20261213)
    errors, pinhole_errors = [], []
    for _ in range(25):
        X_TC = random_pose(rng)
        image = renderer.Render(X_TC)
        assert image.shape == (DISTORTED.height, DISTORTED.width, 3)
        detection = detect_features(image, detector=detector)
        seen = detection.visible
        errors.extend(np.linalg.norm(
            detection.uv - _rig_reference(X_TC, DISTORTED), axis=1)[seen])
        pinhole = CameraIntrinsics(principal_point=PRINCIPAL_POINT)
        pinhole_errors.extend(np.linalg.norm(
            detection.uv - _rig_reference(X_TC, pinhole), axis=1)[seen])
    assert len(errors) > 400
    # The median over all detected corners: the same statistic as the
    # pinhole's accuracy test (tests/test_marker_detector.py); single
    # corners of steeply seen faces are off by pixels with or without a
    # lens. The straight-line edge fit of the refinement adds about 0.1 px
    # outward on this barrel lens's curved edges.
    assert np.median(errors) < 0.3
    # The image is the lens's: the pinhole projection misses by pixels
    # (least near the image centre).
    assert np.median(pinhole_errors) > 0.8
    assert np.percentile(pinhole_errors, 90) > 4.0


def test_an_ideal_lens_renders_the_image_itself_and_its_warp_is_the_identity():
    intrinsics = CameraIntrinsics(principal_point=PRINCIPAL_POINT)
    canvas = LensCanvas(intrinsics)
    assert canvas == RenderCanvas(640, 480, tuple(PRINCIPAL_POINT), False)
    assert not _lens_systems(RigRenderer(intrinsics)._diagram)
    image = np.random.default_rng(1).integers(0, 256, (480, 640, 4),
                                              dtype=np.uint8)
    np.testing.assert_array_equal(LensDistortion(intrinsics, canvas)
                                  .Warp(image), image)


def test_the_distorted_canvas_covers_the_image_at_its_scale():
    plain = LensCanvas(DISTORTED, supersampling=1)
    assert plain.distorted and plain.scale == 1
    # A barrel lens shows more than the pinhole of the same size.
    assert plain.width > DISTORTED.width and plain.height > DISTORTED.height
    canvas = LensCanvas(DISTORTED)
    assert canvas.scale == LENS_SUPERSAMPLING == 2
    assert (canvas.width, canvas.height) == (2 * plain.width,
                                             2 * plain.height)
    # Pixel u of the 1× canvas spans the fine pixels 2u and 2u + 1.
    np.testing.assert_allclose(
        canvas.principal_point,
        2.0 * (np.array(plain.principal_point) + 0.5) - 0.5)
    info = MakeCameraInfo(DISTORTED, canvas)
    assert (info.width(), info.height()) == (canvas.width, canvas.height)
    assert info.focal_x() == info.focal_y() == 2.0 * DISTORTED.focal_length
    # Drake's ½-pixel convention (MakeCameraInfo).
    assert info.center_x() == canvas.principal_point[0] + 0.5
    assert info.center_y() == canvas.principal_point[1] + 0.5
    with pytest.raises(ValueError, match="positive integer"):
        LensCanvas(DISTORTED, supersampling=1.5)


def test_the_fine_warp_averages_the_lens_image_over_each_pixel():
    """The maps at scale 2 sample each image pixel at its four quarter
    points: a canvas whose value is its own fine column index comes out
    as the mean of the two fine columns the lens shows in each pixel."""
    canvas = LensCanvas(DISTORTED)
    warp = LensDistortion(DISTORTED, canvas)
    ramp = np.tile(np.arange(canvas.width, dtype=np.float32),
                   (canvas.height, 1))
    image = warp.Warp(ramp)
    assert image.shape == (DISTORTED.height, DISTORTED.width)
    u, v = 100, 80
    corners = np.array([[u - 0.25, v - 0.25], [u + 0.25, v - 0.25],
                        [u - 0.25, v + 0.25], [u + 0.25, v + 0.25]])
    xy = lens.pixels_to_normalized(corners, DISTORTED.focal_length,
                                   PRINCIPAL_POINT, DISTORTION)
    fine_u = 2.0 * DISTORTED.focal_length * xy[:, 0] \
        + canvas.principal_point[0]
    assert image[v, u] == pytest.approx(fine_u.mean(), abs=0.05)


def test_supersampling_takes_the_warp_error_off_the_corners():
    """Warped at the image's resolution, the point-sampled canvas gives the
    corners a larger error than the pinhole render of the same views; the
    finer canvas averaged over each pixel gives them a smaller one (it is
    also free of the pinhole render's aliasing). The refinement is given
    the true lens, so what is left is the image's."""
    poses = [random_pose(np.random.default_rng(7 + k)) for k in range(16)]
    detector = make_detector()
    pinhole = CameraIntrinsics(principal_point=PRINCIPAL_POINT)
    true_lens = (DISTORTED.focal_length, np.array(PRINCIPAL_POINT),
                 np.array(DISTORTION))

    def median_error(camera, supersampling, lens_estimate):
        renderer = RigRenderer(camera, supersampling=supersampling)
        errors = []
        for X_TC in poses:
            detection = detect_features(renderer.Render(X_TC),
                                        detector=detector,
                                        lens=lens_estimate)
            errors.extend((detection.uv - _rig_reference(X_TC, camera))
                          [detection.visible])
        assert len(errors) > 300
        # No shift of the whole image (a fine pixel's centre misplaced
        # moves every corner by a quarter pixel).
        assert np.all(np.abs(np.mean(errors, axis=0)) < 0.05)
        return np.median(np.linalg.norm(errors, axis=1))

    reference = median_error(pinhole, 1, None)
    plain = median_error(DISTORTED, 1, true_lens)
    fine = median_error(DISTORTED, 2, true_lens)
    assert plain > 1.1 * reference
    assert fine < reference
    assert fine < 0.8 * plain


def test_the_warp_runs_once_per_frame_however_often_the_image_is_read():
    builder = DiagramBuilder()
    source, image = AddRigCamera(builder, DISTORTED, rate=20.0)
    builder.ExportInput(source.GetInputPort("camera_pose"), "camera_pose")
    builder.ExportOutput(image, "image")
    diagram = builder.Build()
    (warp,) = _lens_systems(diagram)
    calls = []
    warp_image = warp.Warp
    warp.Warp = lambda canvas: calls.append(1) or warp_image(canvas)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("camera_pose").FixValue(
        context, look_at(np.array([0.7, 0.1, 0.6])))
    port = diagram.GetOutputPort("image")
    for k in range(1, 21):
        simulator.AdvanceTo(0.01 * k)
        for _ in range(3):
            assert port.Eval(context).width() == DISTORTED.width
    # Frames at 0, 0.05, 0.10 and 0.15 s (Drake takes the one at 0.20 s at
    # the start of the next step), 60 reads.
    assert len(calls) == 4


def test_the_station_camera_image_is_the_lens_image():
    camera = (f"camera: {{principal_point: {PRINCIPAL_POINT}, "
              f"distortion: {DISTORTION}}}\n")
    scenario = LoadScenario(text=camera + "station: {start: hovering}")
    probe = MakeUamStation(scenario)
    X_WB = BasePoseLookingAt(probe.parts, probe.parts.X_WT.multiply(
        [0.0, 0.0, 0.15]), 0.8)
    p = X_WB.translation()
    yaw = np.rad2deg(np.arctan2(X_WB.rotation().matrix()[1, 0],
                                X_WB.rotation().matrix()[0, 0]))
    text = camera + (
        f"station: {{start: hovering, initial_yaw_deg: {yaw}, "
        f"initial_base_position: [{p[0]}, {p[1]}, {p[2]}]}}")
    # As tests/test_station.py: the arm settles in the first 0.1 s; the
    # frame of 1.0 s against the pose at 1.02 s (hover).
    _, _, station, context = SimulateStation(text, 1.02, sample=0.17)
    image = station.GetOutputPort("camera.rgb_image").Eval(context)
    assert (image.width(), image.height()) == (640, 480)
    X_WC = station.GetOutputPort("ground_truth.camera_pose").Eval(context)
    detection = detect_features(np.array(image.data)[:, :, :3])
    assert detection.valid
    X_TC = station.parts.X_WT.inverse().multiply(X_WC)
    error = np.linalg.norm(detection.uv - _rig_reference(X_TC, DISTORTED),
                           axis=1)[detection.visible]
    # One view, 36 corners: a looser bound than over 25 views.
    assert np.median(error) < 0.35


# ---------------------------------------------------------------------------
# The shipped real cameras.

REAL_CAMERAS = ["euroc_mav_cam0.yaml", "tum_freiburg1_kinect.yaml",
                "raspberry_pi_camera_v2.yaml"]


@pytest.mark.parametrize("name", REAL_CAMERAS)
def test_a_shipped_real_camera_loads_with_the_default_mission(name):
    scenario = LoadScenario(name)
    default = LoadScenario("default.yaml")
    camera = scenario.camera
    assert any(camera.distortion)
    assert camera.principal_point != camera.ImageCentre()
    # The default's 20 % initial focal-length error.
    assert scenario.servo.assumed_focal_length == pytest.approx(
        1.2 * camera.focal_length, rel=1e-6)
    # The same mission as the default's.
    for section in ("target", "vision", "station", "mission", "controller"):
        assert getattr(scenario, section) == getattr(default, section), \
            section
    assert (scenario.servo.desired_camera_pose
            == default.servo.desired_camera_pose)
    # The lens can be rendered: its canvas covers the image.
    canvas = LensCanvas(camera)
    assert canvas.distorted
    assert canvas.width >= camera.width and canvas.height >= camera.height


def test_the_refinement_straightens_the_sides_through_a_given_lens():
    """A strong barrel lens bends the markers' sides; fitted as straight
    lines they put the corners off the lens's projection. Given the lens
    (the estimator's estimate, here the true one), the refinement fits the
    lines in the pinhole image: the median corner error falls by a
    quarter or more, the 90th percentile too."""
    strong = CameraIntrinsics(principal_point=PRINCIPAL_POINT,
                              distortion=[-0.4, 0.05, 0.0, 0.0, 0.0])
    renderer = RigRenderer(strong)
    detector = make_detector()
    lens_estimate = (strong.focal_length, np.array(PRINCIPAL_POINT),
                     np.array(strong.distortion))
    rng = np.random.default_rng(20261213)
    plain, straightened = [], []
    for _ in range(15):
        X_TC = random_pose(rng)
        image = renderer.Render(X_TC)
        reference = _rig_reference(X_TC, strong)
        a = detect_features(image, detector=detector)
        b = detect_features(image, detector=detector, lens=lens_estimate)
        plain.extend(np.linalg.norm(a.uv - reference, axis=1)[a.visible])
        straightened.extend(np.linalg.norm(b.uv - reference,
                                           axis=1)[b.visible])
    assert len(straightened) > 250
    assert np.median(straightened) < 0.75 * np.median(plain)
    assert np.percentile(straightened, 90) < np.percentile(plain, 90)
    assert np.median(straightened) < 0.22


def test_camera_pixel_error_is_the_distance_between_the_two_cameras_images():
    rng = np.random.default_rng(7)
    uv = rng.uniform([0.0, 0.0], [640.0, 480.0], (50, 2))
    true = (800.0, (320.0, 240.0), DISTORTION)
    assert lens.camera_pixel_error(uv, true, true).max() < 1e-6
    # A principal point 3, 4 px off moves every pixel by 5 px.
    shifted = (800.0, (323.0, 244.0), DISTORTION)
    assert np.allclose(lens.camera_pixel_error(uv, true, shifted), 5.0)
    # Without a lens, α 1 % long moves a pixel 1 % of its distance from the
    # principal point outward.
    pinhole = (800.0, (320.0, 240.0), None)
    longer = (808.0, (320.0, 240.0), None)
    assert np.allclose(lens.camera_pixel_error(uv, pinhole, longer),
                       0.01 * np.linalg.norm(uv - [320.0, 240.0], axis=1))
    # Against the lens itself: the estimate without it misses by the
    # distortion's displacement, cv2.projectPoints' reference.
    p_C = np.column_stack([(uv - [320.0, 240.0]) / 800.0, np.ones(50)])
    distorted = _reference(p_C, 800.0, (320.0, 240.0), DISTORTION)
    expected = np.linalg.norm(distorted - uv, axis=1)
    assert np.allclose(lens.camera_pixel_error(distorted, true, pinhole),
                       expected, atol=1e-6)
