"""The three feature sources of the scenario (``vision.feature_source``),
assembled from the simulated sensors of :mod:`uam_drake.sensors` and the
perception of :mod:`uam_drake.vision`, all with the same outputs ``features``, ``visibility``, ``features_valid``:

- "ground_truth": GroundTruthFeatures (true projection + noise);
- "rendered": the VTK camera image (optionally zoomed) into MarkerDetector;
- "planar_marker": the image into the paper's PlanarMarkerFeatures.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform

from uam_drake.recording.frames import FrameTap
from uam_drake.scenario import Scenario
from uam_drake.sensors.ground_truth import GroundTruthFeatures
from uam_drake.sensors.rig_camera import AddRigCamera
from uam_drake.sensors.zoom_lens import ZoomLens
from uam_drake.vision.camera_knowledge import ControllerCamera
from uam_drake.vision.marker_detector import MarkerDetector
from uam_drake.vision.planar_marker import PlanarMarkerFeatures


@dataclass
class FeatureSource:
    """A feature source in a diagram.

    Attributes:
        system: the system with the ``features``, ``visibility`` and
            ``features_valid`` outputs.
        p_T: (N, 3) the 3-D points the features belong to, in T.
        camera_pose_input: the input port that takes X_WC (the free
            camera's pose), or None when the source reads an image port.
        zoom: the ZoomLens, or None.
        image_port: the image output the source reads (after the zoom),
            or None for the ground-truth source.
        period: [s] the source's update period.
        offset: [s] its update's offset within the period.
    """

    system: object
    p_T: np.ndarray
    camera_pose_input: object = None
    zoom: object = None
    image_port: object = None
    period: float = None
    offset: float = 0.0


def AddImageFeatureSource(builder, scenario: Scenario, image_port, *,
                          period: float,
                          offset: float = 0.0) -> FeatureSource:
    """Detector ("rendered") or planar-marker features on ``image_port``
    (ImageRgba8U), behind a ZoomLens when ``vision.zoom`` asks for one,
    periodic at ``period`` [s] (the camera period); ``offset`` [s] shifts
    the detector's periodic update (so it reads the frame the camera took
    at the same tick)."""
    vision = scenario.vision
    camera = scenario.camera
    zoom = None
    if vision.zoom.profile != "none":
        zoom = builder.AddSystem(ZoomLens(vision.zoom, camera.principal_point,
                                          camera.width, camera.height))
        builder.Connect(image_port, zoom.GetInputPort("rgb_image"))
        image_port = zoom.GetOutputPort("rgb_image")
    if vision.feature_source == "rendered":
        system = builder.AddSystem(MarkerDetector(
            width=camera.width, height=camera.height, period=period,
            corner_refinement=vision.corner_refinement, offset=offset))
        p_T = scenario.target.Points(scenario.seed)
    elif vision.feature_source == "planar_marker":
        # The paper's mode synthesizes its 3-D points through the pinhole
        # the controller assumes, so its features carry no lens of their
        # own: the controller's knowledge, not the true camera.
        knowledge = ControllerCamera(camera, scenario.servo.intrinsics)
        system = builder.AddSystem(PlanarMarkerFeatures(
            marker_id=vision.planar_marker_id,
            focal_guess=(knowledge.focal_length
                         or scenario.servo.assumed_focal_length),
            principal_point=knowledge.principal_point, width=camera.width,
            height=camera.height, period=period, offset=offset))
        p_T = system.p_T
    else:
        raise ValueError("AddImageFeatureSource needs the 'rendered' or "
                         "'planar_marker' feature source")
    builder.Connect(image_port, system.GetInputPort("rgb_image"))
    return FeatureSource(system=system, p_T=p_T, zoom=zoom,
                         image_port=image_port, period=period, offset=offset)


def AddFreeCameraFeatureSource(builder, scenario: Scenario,
                               X_WT: RigidTransform = None) -> FeatureSource:
    """The scenario's feature source for a free-flying camera: ground truth,
    or a rendered camera looking at the rig (at X_WT) into the detector, at
    the free camera's period."""
    period = scenario.FreeCameraPeriod()
    if scenario.vision.feature_source == "ground_truth":
        p_T = scenario.target.Points(scenario.seed)
        system = builder.AddSystem(GroundTruthFeatures(
            p_T, scenario.camera, scenario.noise,
            period=period, seed=scenario.seed, X_WT=X_WT))
        return FeatureSource(system=system, p_T=p_T,
                             camera_pose_input=system.GetInputPort(
                                 "camera_pose"), period=period)
    frame, image = AddRigCamera(builder, scenario.camera,
                                rate=scenario.free_camera.camera_rate,
                                X_WT=X_WT,
                                renderer=scenario.free_camera.renderer)
    source = AddImageFeatureSource(builder, scenario, image, period=period)
    source.camera_pose_input = frame.GetInputPort("camera_pose")
    return source


def AddFrameTap(builder, source, sink):
    """A FrameTap on the image feature ``source`` (a FeatureSource: its
    image port, at its period and offset, so it reads the frames it
    reads); nothing for None (the ground-truth source has no image).
    Returns the tap or None."""
    if source is None or source.image_port is None:
        return None
    image = source.image_port.Allocate().get_value()
    tap = builder.AddSystem(FrameTap(sink, width=image.width(),
                                     height=image.height(),
                                     period=source.period,
                                     offset=source.offset))
    builder.Connect(source.image_port, tap.GetInputPort("rgb_image"))
    return tap
