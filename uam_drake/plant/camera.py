"""The on-arm camera: an RgbdSensor with RenderEngineVtk on ``camera_link``,
sampled at the camera rate, with the scenario's true intrinsics."""

from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,
    MakeRenderEngineVtk, RenderCameraCore, RenderEngineVtkParams)
from pydrake.math import RigidTransform
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import CameraInfo, ImageRgba8U, RgbdSensor

from uam_drake.scenario import CameraIntrinsics

RENDERER = "uam_drake_vtk"


def MakeCameraInfo(intrinsics: CameraIntrinsics) -> CameraInfo:
    """CameraInfo for the true intrinsics. Drake's VTK renderer draws a
    point at (u − ½, v − ½) of the pinhole pixel CameraInfo documents
    (tests/test_models.py pins this), so the centre passed here is the
    principal point plus ½ pixel: the rendered image then follows
    u = α x/z + u0 with pixel centres at integers, as OpenCV assumes."""
    u0, v0 = intrinsics.principal_point
    return CameraInfo(width=intrinsics.width, height=intrinsics.height,
                      focal_x=intrinsics.focal_length,
                      focal_y=intrinsics.focal_length,
                      center_x=u0 + 0.5, center_y=v0 + 0.5)


def AddUamCamera(builder, scene_graph, plant, uam,
                 intrinsics: CameraIntrinsics, rate: float):
    """Adds the renderer (once), the camera on ``camera_link`` and a
    zero-order hold at ``rate`` [Hz] on its colour image (so only the colour
    image is rendered, once per frame). Returns the hold, whose output is
    the camera image (ImageRgba8U)."""
    if not scene_graph.HasRenderer(RENDERER):
        scene_graph.AddRenderer(RENDERER,
                                MakeRenderEngineVtk(RenderEngineVtkParams()))
    core = RenderCameraCore(RENDERER, MakeCameraInfo(intrinsics),
                            ClippingRange(0.01, 20.0), RigidTransform())
    camera_body = plant.GetBodyByName("camera_link", uam)
    sensor = builder.AddSystem(RgbdSensor(
        parent_id=plant.GetBodyFrameIdOrThrow(camera_body.index()),
        X_PB=RigidTransform(), color_camera=ColorRenderCamera(core, False),
        depth_camera=DepthRenderCamera(core, DepthRange(0.02, 19.0))))
    sensor.set_name("camera_sensor")
    builder.Connect(scene_graph.get_query_output_port(),
                    sensor.query_object_input_port())
    hold = builder.AddSystem(ZeroOrderHold(
        1.0 / rate, AbstractValue.Make(
            ImageRgba8U(intrinsics.width, intrinsics.height))))
    hold.set_name("camera")
    builder.Connect(sensor.color_image_output_port(), hold.get_input_port())
    return hold
