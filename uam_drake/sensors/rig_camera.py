"""A free-flying rendered camera looking at the target rig: a SceneGraph
with the rig (and optionally a ground), a camera frame whose pose comes from
an input port, and an RgbdSensor on it rendered by RenderEngineVtk or
RenderEngineGl (uam_drake.sensors.renderer).

Used by the rendered free-camera experiment and by the detector's tests and
benchmark. The world frame W is the rig frame T (the rig sits at the
origin) unless ``X_WT`` says otherwise.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box, ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,
    FramePoseVector, GeometryFrame, RenderCameraCore)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import ImageRgba8U, RgbdSensor

from uam_drake.leaf_system import LeafSystem
from uam_drake.model import ConfigureParser
from uam_drake.sensors.camera import MakeCameraInfo
from uam_drake.sensors.lens_distortion import (
    LENS_SUPERSAMPLING, LensCanvas, LensDistortion)
from uam_drake.sensors.renderer import MakeRenderEngine
from uam_drake.vision.config import CameraIntrinsics

RENDERER = "rig_camera"
RIG_URL = "package://uam_drake/target_rig.sdf"


class CameraFrameSource(LeafSystem):
    """A SceneGraph source with one dynamic frame (the camera) whose pose is
    the ``camera_pose`` input (RigidTransform X_WC)."""

    def __init__(self, scene_graph):
        super().__init__()
        self.set_name("camera_frame_source")
        self._source = scene_graph.RegisterSource("free_camera")
        self._frame = scene_graph.RegisterFrame(self._source,
                                                GeometryFrame("camera"))
        self._pose = self.DeclareAbstractInputPort(
            "camera_pose", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()),
            self._calc)

    def source_id(self):
        return self._source

    def frame_id(self):
        return self._frame

    def _calc(self, context, output):
        poses = output.get_mutable_value()
        poses.clear()
        poses.set_value(self._frame, self._pose.Eval(context))


def AddRigCamera(builder, intrinsics: CameraIntrinsics, *, rate: float = None,
                 X_WT: RigidTransform = None, ground: bool = True,
                 renderer: str = "vtk",
                 renderer_key: str = "free_camera.renderer",
                 supersampling: int = LENS_SUPERSAMPLING):
    """Adds the rig, a ground plane (grey, below the rig), a pose-driven
    camera frame and an RgbdSensor with the true ``intrinsics`` (behind a
    distorting lens: the pinhole canvas, rendered ``supersampling`` times
    finer, and a :class:`LensDistortion`),
    rendered by ``renderer`` ("vtk", "gl" or "auto":
    :func:`uam_drake.sensors.renderer.MakeRenderEngine`, whose errors name
    ``renderer_key``).

    Returns (frame source, image port): connect an X_WC to the source's
    ``camera_pose`` input; the image port is the colour image (width ×
    height, through the lens), held at ``rate`` [Hz] by a zero-order hold
    when ``rate`` is given (rendered on demand otherwise; the warp runs
    after the hold, once per held frame)."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.set_name("rig_plant")
    (rig,) = ConfigureParser(Parser(plant)).AddModels(url=RIG_URL)
    body = plant.get_body(plant.GetBodyIndices(rig)[0])
    plant.WeldFrames(plant.world_frame(), body.body_frame(),
                     X_WT if X_WT is not None else RigidTransform())
    if ground:
        shape = Box(6.0, 6.0, 0.02)
        X = RigidTransform([0.0, 0.0, -0.0105])
        plant.RegisterVisualGeometry(plant.world_body(), X, shape, "ground",
                                     np.array([0.5, 0.52, 0.5, 1.0]))
    plant.Finalize()
    scene_graph.AddRenderer(RENDERER,
                            MakeRenderEngine(renderer, renderer_key))
    source = builder.AddSystem(CameraFrameSource(scene_graph))
    builder.Connect(source.GetOutputPort("geometry_pose"),
                    scene_graph.get_source_pose_port(source.source_id()))
    canvas = LensCanvas(intrinsics, supersampling)
    core = RenderCameraCore(RENDERER, MakeCameraInfo(intrinsics, canvas),
                            ClippingRange(0.01, 20.0), RigidTransform())
    sensor = builder.AddSystem(RgbdSensor(
        parent_id=source.frame_id(), X_PB=RigidTransform(),
        color_camera=ColorRenderCamera(core, False),
        depth_camera=DepthRenderCamera(core, DepthRange(0.02, 19.0))))
    sensor.set_name("rig_camera_sensor")
    builder.Connect(scene_graph.get_query_output_port(),
                    sensor.query_object_input_port())
    image = sensor.color_image_output_port()
    if rate is not None:
        hold = builder.AddSystem(ZeroOrderHold(
            1.0 / rate, AbstractValue.Make(
                ImageRgba8U(canvas.width, canvas.height))))
        hold.set_name("camera")
        builder.Connect(image, hold.get_input_port())
        image = hold.get_output_port()
    if canvas.distorted:
        warp = builder.AddSystem(LensDistortion(intrinsics, canvas))
        warp.set_name("rig_camera_lens")
        builder.Connect(image, warp.get_input_port(0))
        image = warp.get_output_port(0)
    return source, image


class RigRenderer:
    """Renders the rig from given camera poses (for tests and benchmarks).

    ``Render(X_TC)`` returns an (H, W, 3) uint8 RGB image, rendered by
    ``renderer`` ("vtk", "gl" or "auto", as :func:`AddRigCamera`)."""

    def __init__(self, intrinsics: CameraIntrinsics, ground: bool = True,
                 renderer: str = "vtk",
                 supersampling: int = LENS_SUPERSAMPLING):
        builder = DiagramBuilder()
        source, image = AddRigCamera(builder, intrinsics, ground=ground,
                                     renderer=renderer,
                                     renderer_key="renderer",
                                     supersampling=supersampling)
        builder.ExportInput(source.GetInputPort("camera_pose"), "camera_pose")
        builder.ExportOutput(image, "image")
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._pose = self._diagram.GetInputPort("camera_pose")
        self._image = self._diagram.GetOutputPort("image")

    def Render(self, X_TC: RigidTransform) -> np.ndarray:
        self._pose.FixValue(self._context, X_TC)
        return np.array(self._image.Eval(self._context).data)[:, :, :3]
