"""FreeCamera and GroundTruthFeatures with fixed inputs, and the closed
free-camera loop."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from uam_drake.free_camera.diagram import FreeCamera, RunFreeCamera
from uam_drake.geometry import pose_to_vector, vector_to_pose
from uam_drake.geometry import pose_error
from uam_drake.scenario import LoadScenario
from uam_drake.sensors.config import NoiseConfig
from uam_drake.vision.config import CameraIntrinsics
from uam_drake.sensors.ground_truth import GroundTruthFeatures


def _forced(system, context):
    values = system.AllocateDiscreteVariables()
    system.CalcForcedDiscreteVariableUpdate(context, values)
    context.SetDiscreteState(values)


def test_free_camera_integrates_twist_hand_computed():
    X0 = RigidTransform(RollPitchYaw(0.0, 0.0, np.pi / 2), [1.0, 2.0, 3.0])
    camera = FreeCamera(X0, period=0.5)
    context = camera.CreateDefaultContext()
    # Pure translation along C's x for 0.5 s at 0.2 m/s: C's x is W's y.
    camera.get_camera_twist_input_port().FixValue(
        context, [0.2, 0, 0, 0, 0, 0])
    _forced(camera, context)
    X = camera.GetOutputPort("camera_pose").Eval(context)
    np.testing.assert_allclose(X.translation(), [1.0, 2.1, 3.0], atol=1e-12)
    # Pure rotation about C's z at 1 rad/s for 0.5 s.
    camera.get_camera_twist_input_port().FixValue(
        context, [0, 0, 0, 0, 0, 1.0])
    _forced(camera, context)
    X = camera.GetOutputPort("camera_pose").Eval(context)
    np.testing.assert_allclose(
        X.rotation().matrix(),
        RotationMatrix.MakeZRotation(np.pi / 2 + 0.5).matrix(), atol=1e-12)
    # A NaN twist does not move it.
    camera.get_camera_twist_input_port().FixValue(context, [np.nan] * 6)
    _forced(camera, context)
    np.testing.assert_allclose(
        camera.GetOutputPort("camera_pose").Eval(context).translation(),
        [1.0, 2.1, 3.0], atol=1e-12)


def test_pose_vector_roundtrip():
    X = RigidTransform(RollPitchYaw(0.3, -0.2, 1.0), [0.1, 0.2, 0.3])
    assert pose_error(vector_to_pose(pose_to_vector(X)), X)[1] < 1e-12


def _features_system(noise=None, points=None):
    p_T = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0],
                    [0.0, 0.0, 0.1], [0.1, 0.1, 0.0], [0.1, 0.0, 0.1],
                    [0.0, 0.0, -2.0]]) if points is None else points
    intrinsics = CameraIntrinsics(width=640, height=480, focal_length=500.0,
                                  principal_point=[320.0, 240.0])
    system = GroundTruthFeatures(p_T, intrinsics, noise or NoiseConfig(
        pixel_std=0.0), period=0.1, seed=1)
    return system, p_T


def test_ground_truth_projection_and_visibility_hand_computed():
    system, p_T = _features_system()
    context = system.CreateDefaultContext()
    # Camera 1 m above T looking down -z_T (C's z = -z_T).
    X_WC = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, 1.0])
    system.get_camera_pose_input_port().FixValue(context, X_WC)
    _forced(system, context)
    uv = system.GetOutputPort("features").Eval(context).reshape(-1, 2)
    visible = system.GetOutputPort("visibility").Eval(context)
    # Point (0.1, 0, 0): C-frame (0.1, 0, 1) → u = 320 + 50.
    np.testing.assert_allclose(uv[1], [370.0, 240.0], atol=1e-9)
    # (0, 0.1, 0): C-frame y = -0.1 → v = 240 - 50.
    np.testing.assert_allclose(uv[2], [320.0, 190.0], atol=1e-9)
    # (0, 0, 0.1): depth 0.9, on the axis.
    np.testing.assert_allclose(uv[3], [320.0, 240.0], atol=1e-9)
    # (0, 0, -2): depth 3 — visible; all six others are too.
    np.testing.assert_array_equal(visible, np.ones(7))
    assert system.GetOutputPort("features_valid").Eval(context)[0] == 1.0
    np.testing.assert_allclose(system.GetOutputPort("depths").Eval(context),
                               1.0 - p_T[:, 2])
    # Camera below the points looking down: everything behind it.
    system.get_camera_pose_input_port().FixValue(
        context, RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, -5.0]))
    _forced(system, context)
    assert system.GetOutputPort("visibility").Eval(context).sum() == 0
    assert system.GetOutputPort("features_valid").Eval(context)[0] == 0.0
    assert np.all(system.GetOutputPort("features").Eval(context) == 0.0)


def test_ground_truth_focal_step_and_noise_is_seeded():
    noise = NoiseConfig(pixel_std=1.0, focal_step_time=0.0,
                        focal_step_factor=1.5)
    system, _ = _features_system(noise)
    context = system.CreateDefaultContext()
    system.get_camera_pose_input_port().FixValue(
        context, RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, 1.0]))
    _forced(system, context)
    assert system.GetOutputPort("focal_length_true").Eval(context)[0] == 750.0
    first = system.GetOutputPort("features").Eval(context).copy()
    _forced(system, context)
    np.testing.assert_array_equal(
        system.GetOutputPort("features").Eval(context), first)


def test_uibvs_converges_with_20_percent_focal_error():
    """The default scenario: 20 % focal initialization error, 0.5 px noise."""
    scenario = LoadScenario("free_camera.yaml")
    assert scenario.servo.assumed_focal_length == pytest.approx(
        1.2 * scenario.camera.focal_length)
    result = RunFreeCamera(scenario)
    assert result.success
    assert result.final_position_error < 0.01
    assert result.final_orientation_error < 0.01
    assert abs(result.focal_length[-1] / 800.0 - 1) < 0.02
    assert np.all(np.isfinite(result.twist))


@pytest.mark.parametrize("refine, focal_filter", [(False, False),
                                                  (True, True)])
def test_raw_and_filtered_uibvs_converge(refine, focal_filter):
    scenario = LoadScenario(text=f"""
noise: {{pixel_std: 1.0}}
servo: {{refine: {str(refine).lower()}, focal_filter: {str(focal_filter).lower()}, intrinsics: {"estimate" if refine else "centre"}}}
""")
    result = RunFreeCamera(scenario)
    assert result.success


def test_classical_with_wrong_focal_settles_at_scaled_distance():
    """docs/equations.md §3: with s* from a wrong α0 the camera settles at
    roughly distance × α/α0 — classical IBVS misses the 5 cm criterion."""
    scenario = LoadScenario(text="""
noise: {pixel_std: 0.0}
servo: {method: classical, assumed_focal_length: 960.0, classical_depth: ground_truth}
""")
    result = RunFreeCamera(scenario)
    assert not result.success
    desired = scenario.servo.desired_camera_pose.translation[2]
    assert result.final_position_error == pytest.approx(
        desired * (1 - 800.0 / 960.0), rel=0.25)


def test_classical_teach_by_showing_converges():
    scenario = LoadScenario(text="""
noise: {pixel_std: 0.0}
servo: {method: classical, assumed_focal_length: 960.0,
        desired_features: teach}
""")
    assert RunFreeCamera(scenario).success


def test_observe_points_usable_subsets_match_the_test_in_c():
    """observe_points with UsableSubsets (the test of the target points,
    cached per visibility mask) gives what the test on the points in C
    gives, including a coplanar visible subset."""
    from uam_drake.sensors.ground_truth import UsableSubsets, observe_points
    rng = np.random.default_rng(3)
    intrinsics = CameraIntrinsics(focal_length=500.0, width=640, height=480)
    # Six coplanar points (z = 0) plus two off the plane.
    p_T = np.vstack((np.column_stack((rng.uniform(-0.1, 0.1, (6, 2)),
                                      np.zeros(6))),
                     [[0.05, 0.0, 0.1], [-0.05, 0.02, -0.1]]))
    usable = UsableSubsets(p_T)
    outcomes = set()
    for k in range(40):
        X_CT = RigidTransform(RollPitchYaw(rng.uniform(-0.3, 0.3, 3)),
                              [rng.uniform(-0.2, 0.2), 0.0, 0.6])
        p_C = X_CT.multiply(p_T.T).T
        if k % 3 == 0:
            # The two off-plane points and one of the plane behind the
            # camera: five coplanar points left, too few.
            p_C[5:, 2] = -1.0
        a = observe_points(p_C, 500.0, intrinsics, 0.5,
                           np.random.default_rng(k))
        b = observe_points(p_C, 500.0, intrinsics, 0.5,
                           np.random.default_rng(k), usable=usable)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        assert a[2] == b[2]
        outcomes.add(a[2])
    assert outcomes == {True, False}
