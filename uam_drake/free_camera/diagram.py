"""The free-camera experiment of the paper's Sec. V-A: :func:`RunFreeCamera`
simulates the free-camera diagram of a scenario (built by
:mod:`uam_drake.assembly.free_camera_diagram`) and returns its
:class:`FreeCameraResult`.

The world frame W is the target frame T here.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

# The builders and the camera live in the assembly and the plant; their
# names here still work.
from uam_drake.assembly.free_camera_diagram import (  # noqa: F401
    FreeCameraDiagram, MakeFreeCameraDiagram, taught_features)
from uam_drake.control.estimator import STATUS_OK
from uam_drake.geometry import pose_error, vector_to_pose
from uam_drake.plant.kinematic_camera import FreeCamera  # noqa: F401
from uam_drake.scenario import Scenario
from uam_drake.vision.image_jacobian import project
from uam_drake.vision.upnp import prepare_target


@dataclass
class FreeCameraResult:
    """Time series and outcome of one free-camera run.

    Attributes:
        time: (T,) sample times [s].
        position_error: (T,) ‖p_TC − p_TCd‖ [m].
        orientation_error: (T,) angle of R_CdC [rad].
        twist: (T, 6) commanded camera twist.
        focal_length: (T,) α̂ [px] (α0 for classical IBVS).
        focal_length_true: (T,) true α [px].
        status: (T,) estimator status.
        control_point_pixels: (T, 4, 2) true image of the four control
            points (NaN where behind the camera).
        pose: (T, 7) camera pose X_TC as [p, quaternion wxyz].
        desired_pose: X_TCd.
        desired_control_point_pixels: (4, 2) the true image of the control
            points at the desired pose (nominal α).
        p_T: (N, 3) the target points.
        intrinsics: (T, 8) the estimator's α̂, (u0, v0) [px] and
            distortion [k1, k2, p1, p2, k3].
        intrinsics_std: (T, 8) their stated standard deviations.
        detection_error: (T,) median pixel error of the features against
            the true projection, over the points seen (0 for the
            ground-truth source without noise; NaN when none is seen).
        success: final errors under the scenario's thresholds.
        time_to_target: first time after which both errors stay under the
            thresholds [s] (NaN if never).
    """

    time: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    twist: np.ndarray
    focal_length: np.ndarray
    focal_length_true: np.ndarray
    status: np.ndarray
    control_point_pixels: np.ndarray
    pose: np.ndarray
    desired_pose: RigidTransform
    desired_control_point_pixels: np.ndarray
    p_T: np.ndarray
    intrinsics: np.ndarray
    intrinsics_std: np.ndarray
    detection_error: np.ndarray
    success: bool
    time_to_target: float

    @property
    def final_position_error(self) -> float:
        return float(self.position_error[-1])

    @property
    def final_orientation_error(self) -> float:
        return float(self.orientation_error[-1])

    def summary(self) -> dict:
        return dict(
            success=bool(self.success),
            time_to_target=float(self.time_to_target),
            final_position_error=self.final_position_error,
            final_orientation_error=self.final_orientation_error,
            focal_length_estimate=float(self.focal_length[-1]),
            focal_length_true=float(self.focal_length_true[-1]),
            valid_fraction=float(np.mean(self.status == STATUS_OK)),
            detection_error_median=float(np.nanmedian(self.detection_error))
            if np.any(np.isfinite(self.detection_error)) else None)


def RunFreeCamera(scenario: Scenario, *, recording=None) -> FreeCameraResult:
    """Simulates the free-camera diagram for ``free_camera.duration``.
    With ``recording`` (a
    :class:`uam_drake.free_camera.recording.FreeCameraRecording`) the run
    is recorded as it goes: its frames tapped, the new samples handed to
    it after every simulated second; the caller closes it."""
    built = MakeFreeCameraDiagram(
        scenario, frame_sink=None if recording is None else recording.OnFrame)
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    duration = scenario.free_camera.duration
    if recording is None:
        simulator.AdvanceTo(duration)
    else:
        recording.Start(built)
        t = 0.0
        while t < duration - 1e-9:
            t = min(t + 1.0, duration)
            simulator.AdvanceTo(t)
            recording.Advance(built, context)
    time, logs = built.log.Read(context)
    rows = FreeCameraRows(logs, scenario, built.p_T)
    X_TCd = scenario.servo.desired_camera_pose.ToRigidTransform()
    c_T = prepare_target(built.p_T).control_points_T
    errors = np.stack([rows["position_error"], rows["orientation_error"]],
                      axis=1)
    tolerances = scenario.success
    inside = ((errors[:, 0] < tolerances.position_tolerance)
              & (errors[:, 1] < tolerances.orientation_tolerance))
    success = bool(inside[-1])
    time_to_target = float("nan")
    if success:
        outside = np.flatnonzero(~inside)
        first = outside[-1] + 1 if outside.size else 0
        time_to_target = float(time[first])
    return FreeCameraResult(
        time=time, **rows, desired_pose=X_TCd,
        desired_control_point_pixels=project(
            X_TCd.inverse().multiply(c_T.T).T, scenario.camera.focal_length,
            scenario.camera.principal_point),
        p_T=built.p_T, success=success, time_to_target=time_to_target)


def FreeCameraRows(logs: dict, scenario: Scenario, p_T) -> dict:
    """The :class:`FreeCameraResult` time series of the free-camera
    diagram's raw log samples ``logs`` ({port name: (n, size)}, any n ≥ 0):
    the true camera error to the goal, the true α (zoom included), the
    control points' true image, the detection error."""
    n = len(logs["pose"])
    poses = [vector_to_pose(x) for x in logs["pose"]]
    X_TCd = scenario.servo.desired_camera_pose.ToRigidTransform()
    errors = np.array([pose_error(X, X_TCd) for X in poses]).reshape(n, 2)
    c_T = prepare_target(p_T).control_points_T
    alpha_true = logs["focal_length_true"][:, 0]
    zoom = logs["zoom"][:, 0] if "zoom" in logs else np.ones_like(
        alpha_true)
    # An image zoom scales the effective focal length and the true image
    # about the principal point.
    alpha_true = alpha_true * zoom
    pp = np.asarray(scenario.camera.principal_point, dtype=float)
    uv = logs["features"].reshape(n, -1, 2)
    uv_true = pp + zoom[:, None, None] * (
        logs["features_true"].reshape(n, -1, 2) - pp)
    both = ((logs["visibility"] > 0.5)
            & (logs["visibility_true"] > 0.5))
    detection_error = np.full(n, np.nan)
    for i in range(n):
        if both[i].any():
            detection_error[i] = np.median(np.linalg.norm(
                uv[i][both[i]] - uv_true[i][both[i]], axis=1))
    pixels = np.full((n, 4, 2), np.nan)
    for i, X in enumerate(poses):
        c_C = X.inverse().multiply(c_T.T).T
        if np.all(c_C[:, 2] > 0):
            pixels[i] = project(c_C, alpha_true[i],
                                scenario.camera.principal_point)
    return dict(
        position_error=errors[:, 0], orientation_error=errors[:, 1],
        twist=logs["twist"], focal_length=logs["focal_length"][:, 0],
        focal_length_true=alpha_true, status=logs["status"][:, 0],
        control_point_pixels=pixels, pose=logs["pose"],
        intrinsics=logs["intrinsics"], intrinsics_std=logs["intrinsics_std"],
        detection_error=detection_error)
