"""The free-camera diagram of a scenario (the paper's Sec. V-A): the
kinematic :class:`~uam_drake.plant.kinematic_camera.FreeCamera` servoed by
UIBVS or classical IBVS.

Diagram (all discrete, at the camera period 1/``free_camera.camera_rate``)::

    FreeCamera ──camera_pose──▶ feature source ──features──▶ estimator
        ▲                                                        │
        └───────────────────── camera_twist ◀────────────────────┘

The world frame W is the target frame T here.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from uam_drake.assembly.feature_sources import (
    AddFrameTap, AddFreeCameraFeatureSource)
from uam_drake.control.estimator import MakeServoEstimator
from uam_drake.plant.kinematic_camera import FreeCamera
from uam_drake.scenario import Scenario, ValidateScenario
from uam_drake.sensors.config import NoiseConfig
from uam_drake.sensors.ground_truth import GroundTruthFeatures
from uam_drake.signal_log import SignalLog
from uam_drake.vision.camera_knowledge import ControllerCamera
from uam_drake.vision.image_jacobian import project
from uam_drake.vision.marker_detector import ConnectLensToDetector
from uam_drake.vision.upnp import prepare_target


def taught_features(scenario: Scenario, p_T: np.ndarray) -> np.ndarray:
    """s* for teach-by-showing: the image the real (noise-free, undisturbed)
    camera sees at the desired pose — of the four control points for UIBVS,
    of the N points for classical IBVS."""
    X_CdT = scenario.servo.desired_camera_pose.ToRigidTransform().inverse()
    points = (prepare_target(p_T).control_points_T
              if scenario.servo.method == "uibvs" else p_T)
    return project(X_CdT.multiply(points.T).T, scenario.camera.focal_length,
                   scenario.camera.principal_point).reshape(-1)


@dataclass
class FreeCameraDiagram:
    """The built diagram and the handles a caller needs."""

    diagram: object
    camera: FreeCamera
    features: object
    estimator: object
    log: SignalLog
    p_T: np.ndarray


def MakeFreeCameraDiagram(scenario: Scenario, *,
                          frame_sink=None) -> FreeCameraDiagram:
    """Builds the free-camera diagram of ``scenario`` with loggers on the
    camera pose, the twist, α̂, the true α, the image error and the status.

    The features come from ``vision.feature_source``: ground truth, or a
    rendered camera on the ArUco rig into the detector (or the paper's
    planar-marker mode). With a rendered source, a noise-free
    GroundTruthFeatures of the same points is logged too (``features`` and
    ``features_true``), so detection errors can be measured in the loop.
    With ``frame_sink`` and a rendered source, a FrameTap hands it every
    frame the detector reads."""
    # A scenario changed in Python, too; the free camera flies no UAM, so
    # the mission's flight bounds do not apply.
    ValidateScenario(scenario, flight=False)
    servo = scenario.servo
    period = scenario.FreeCameraPeriod()
    builder = DiagramBuilder()
    X_WC0 = scenario.free_camera.initial_pose.ToRigidTransform()
    camera = builder.AddSystem(FreeCamera(X_WC0, period))
    source = AddFreeCameraFeatureSource(builder, scenario)
    if frame_sink is not None:
        AddFrameTap(builder, source, frame_sink)
    p_T = source.p_T
    features = source.system
    desired = (taught_features(scenario, p_T)
               if servo.desired_features == "teach" else None)
    estimator = builder.AddSystem(MakeServoEstimator(
        p_T, ControllerCamera(scenario.camera, servo.intrinsics), servo,
        desired, period=period))
    builder.Connect(camera.GetOutputPort("camera_pose"),
                    source.camera_pose_input)
    for name in ("features", "features_valid", "visibility"):
        builder.Connect(features.GetOutputPort(name),
                        estimator.GetInputPort(name))
    ConnectLensToDetector(builder, estimator, features)
    truth = features
    if scenario.vision.feature_source != "ground_truth":
        truth = builder.AddSystem(GroundTruthFeatures(
            p_T, scenario.camera, NoiseConfig(pixel_std=0.0),
            period=period, seed=scenario.seed))
        truth.set_name("features_true")
        builder.Connect(camera.GetOutputPort("camera_pose"),
                        truth.GetInputPort("camera_pose"))
    if servo.method == "classical":
        builder.Connect(truth.GetOutputPort("depths"),
                        estimator.get_depths_input_port())
    builder.Connect(estimator.GetOutputPort("camera_twist"),
                    camera.get_camera_twist_input_port())
    ports = [("pose", camera.GetOutputPort("pose_vector")),
             ("twist", estimator.GetOutputPort("camera_twist")),
             ("focal_length", estimator.GetOutputPort("focal_length")),
             ("status", estimator.GetOutputPort("status")),
             ("intrinsics", estimator.GetOutputPort("intrinsics")),
             ("intrinsics_std", estimator.GetOutputPort("intrinsics_std")),
             ("image_error", estimator.GetOutputPort("image_error")),
             ("focal_length_true", truth.GetOutputPort("focal_length_true")),
             ("features", features.GetOutputPort("features")),
             ("visibility", features.GetOutputPort("visibility")),
             ("features_true", truth.GetOutputPort("features")),
             ("visibility_true", truth.GetOutputPort("visibility"))]
    if source.zoom is not None:
        ports.append(("zoom", source.zoom.GetOutputPort("zoom_factor")))
    log = SignalLog(builder, dict(ports), period)
    diagram = builder.Build()
    diagram.set_name("free_camera")
    return FreeCameraDiagram(diagram, camera, features, estimator, log,
                             p_T)
