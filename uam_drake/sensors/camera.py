"""The on-arm camera: an RgbdSensor on ``camera_link`` with the render
engine ``station.renderer`` names (uam_drake.sensors.renderer),
sampled at the camera rate, with the scenario's true intrinsics: the
pinhole renders with the true principal point and, behind a distorting
lens, a larger pinhole canvas warped through the distortion once per frame
(uam_drake.sensors.lens_distortion).

The camera renders a *perception mirror*: a second SceneGraph holding copies
of the plant's perception geometry, whose frame poses are read from the
plant only when the camera renders. A render engine in the plant's own
SceneGraph would be updated with every body pose at every plant step (2 ms by default)
(SceneGraph's full pose update), which halved the station's real-time
factor; the mirror updates 20 times a second.
"""

from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,
    FramePoseVector, GeometryFrame, RenderCameraCore, Role, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import CameraInfo, ImageRgba8U, RgbdSensor

from uam_drake.leaf_system import LeafSystem
from uam_drake.sensors.lens_distortion import (
    LensCanvas, LensDistortion, RenderCanvas)
from uam_drake.sensors.renderer import MakeRenderEngine
from uam_drake.vision.config import CameraIntrinsics

RENDERER = "uam_drake_camera"


def MakeCameraInfo(intrinsics: CameraIntrinsics,
                   canvas: RenderCanvas = None) -> CameraInfo:
    """CameraInfo for the true intrinsics, or for the pinhole ``canvas``
    rendered for them (its size and principal point, its scale × α). Drake's
    VTK and GL renderers draw a point at (u − ½, v − ½) of the pinhole
    pixel CameraInfo documents (tests/test_models.py pins this for VTK,
    tests/test_renderer.py compares GL with it), so the centre
    passed here is the principal point plus ½ pixel: the rendered image
    then follows u = α x/z + u0 with pixel centres at integers, as OpenCV
    assumes."""
    focal = intrinsics.focal_length
    if canvas is None:
        width, height = intrinsics.width, intrinsics.height
        u0, v0 = intrinsics.principal_point
    else:
        width, height = canvas.width, canvas.height
        u0, v0 = canvas.principal_point
        focal = canvas.scale * focal
    return CameraInfo(width=width, height=height,
                      focal_x=focal, focal_y=focal,
                      center_x=u0 + 0.5, center_y=v0 + 0.5)


class PerceptionMirror(LeafSystem):
    """Source of the mirror SceneGraph: copies every perception geometry of
    the plant's SceneGraph at construction and forwards the plant's frame
    poses.

    Input ``plant_poses`` (FramePoseVector of the plant's frames); output
    ``geometry_pose`` (FramePoseVector of the mirror's frames)."""

    def __init__(self, scene_graph, mirror: SceneGraph):
        super().__init__()
        self.set_name("perception_mirror")
        inspector = scene_graph.model_inspector()
        self._inspector = inspector
        self._mirror = mirror
        self._source = mirror.RegisterSource("perception_mirror")
        self._frames = {}  # plant frame id → mirror frame id
        world = inspector.world_frame_id()
        for geometry in inspector.GetAllGeometryIds(Role.kPerception):
            frame = inspector.GetFrameId(geometry)
            instance = inspector.CloneGeometryInstance(geometry)
            if frame == world:
                mirror.RegisterAnchoredGeometry(self._source, instance)
                continue
            if frame not in self._frames:
                self._frames[frame] = mirror.RegisterFrame(
                    self._source, GeometryFrame(inspector.GetName(frame)))
            mirror.RegisterGeometry(self._source, self._frames[frame],
                                    instance)
        self._poses = self.DeclareAbstractInputPort(
            "plant_poses", AbstractValue.Make(FramePoseVector()))
        self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()),
            self._calc)

    def source_id(self):
        return self._source

    def mirror_frame(self, plant_frame_id):
        """The mirror's frame for a plant frame (registered on first use,
        for frames without perception geometry such as the camera's)."""
        if plant_frame_id not in self._frames:
            self._frames[plant_frame_id] = self._mirror.RegisterFrame(
                self._source, GeometryFrame(
                    self._inspector.GetName(plant_frame_id)))
        return self._frames[plant_frame_id]

    def _calc(self, context, output):
        poses = self._poses.Eval(context)
        out = output.get_mutable_value()
        out.clear()
        for plant_frame, mirror_frame in self._frames.items():
            out.set_value(mirror_frame, poses.value(plant_frame))


class ImageDelivery(LeafSystem):
    """The camera's exposure-to-delivery latency.

    .. pydrake_system::

        name: ImageDelivery
        input_ports:
        - exposed_image
        output_ports:
        - rgb_image
        - exposure_time

    ``exposed_image``: the frame exposed at t_k = k·``period`` (the
    camera's hold). At t_k + ``latency`` the system delivers it:
    ``rgb_image`` holds it and ``exposure_time`` (1) its stamp t_k [s]
    until the next delivery (before the first, a blank image stamped
    −``latency``). ``latency`` must be in (0, ``period``)."""

    def __init__(self, width: int, height: int, period: float,
                 latency: float):
        super().__init__()
        if not 0.0 < latency < period:
            raise ValueError(f"the camera latency must be in (0, {period})"
                             f" s, got {latency}")
        self.set_name("camera_delivery")
        self._latency = float(latency)
        model = AbstractValue.Make(ImageRgba8U(width, height))
        self._exposed = self.DeclareAbstractInputPort("exposed_image", model)
        self._image = self.DeclareAbstractState(model)
        self._stamp = self.DeclareDiscreteState(BasicVector([-latency]))
        self.DeclareStateOutputPort("rgb_image", self._image)
        self.DeclareStateOutputPort("exposure_time", self._stamp)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, latency,
                                                    self._deliver)

    def _deliver(self, context, state):
        state.get_mutable_abstract_state(self._image).set_value(
            self._exposed.Eval(context))
        state.get_mutable_discrete_state(self._stamp).SetAtIndex(
            0, context.get_time() - self._latency)


def AddUamCamera(builder, scene_graph, plant, uam,
                 intrinsics: CameraIntrinsics, rate: float,
                 latency: float = 0.0, renderer: str = "vtk",
                 renderer_key: str = "station.renderer"):
    """Adds the perception mirror with its ``renderer`` ("vtk", "gl" or
    "auto": :func:`uam_drake.sensors.renderer.MakeRenderEngine`, whose
    errors name ``renderer_key``), the camera on
    ``camera_link`` and a zero-order hold at ``rate`` [Hz] on its colour
    image (so only the colour image is rendered, once per frame, at the
    exposure). Behind a distorting lens the camera renders the pinhole
    canvas and a :class:`LensDistortion` after the hold warps each held
    frame once. Returns the system whose output 0 is the camera image
    (ImageRgba8U, width × height): the hold, or the warp; with a
    ``latency`` [s], the :class:`ImageDelivery` after it instead (its
    ``rgb_image`` and ``exposure_time``)."""
    mirror = builder.AddSystem(SceneGraph())
    mirror.set_name("perception_scene_graph")
    mirror.AddRenderer(RENDERER, MakeRenderEngine(renderer, renderer_key))
    source = builder.AddSystem(PerceptionMirror(scene_graph, mirror))
    builder.Connect(plant.get_geometry_pose_output_port(),
                    source.GetInputPort("plant_poses"))
    builder.Connect(source.GetOutputPort("geometry_pose"),
                    mirror.get_source_pose_port(source.source_id()))
    canvas = LensCanvas(intrinsics)
    core = RenderCameraCore(RENDERER, MakeCameraInfo(intrinsics, canvas),
                            ClippingRange(0.01, 20.0), RigidTransform())
    camera_body = plant.GetBodyByName("camera_link", uam)
    parent = source.mirror_frame(
        plant.GetBodyFrameIdOrThrow(camera_body.index()))
    sensor = builder.AddSystem(RgbdSensor(
        parent_id=parent, X_PB=RigidTransform(),
        color_camera=ColorRenderCamera(core, False),
        depth_camera=DepthRenderCamera(core, DepthRange(0.02, 19.0))))
    sensor.set_name("camera_sensor")
    builder.Connect(mirror.get_query_output_port(),
                    sensor.query_object_input_port())
    hold = builder.AddSystem(ZeroOrderHold(
        1.0 / rate, AbstractValue.Make(
            ImageRgba8U(canvas.width, canvas.height))))
    hold.set_name("camera")
    builder.Connect(sensor.color_image_output_port(), hold.get_input_port())
    camera = hold
    if canvas.distorted:
        camera = builder.AddSystem(LensDistortion(intrinsics, canvas))
        camera.set_name("camera_lens")
        builder.Connect(hold.get_output_port(), camera.get_input_port(0))
    if latency > 0.0:
        delivery = builder.AddSystem(ImageDelivery(
            intrinsics.width, intrinsics.height, 1.0 / rate, latency))
        builder.Connect(camera.get_output_port(0),
                        delivery.GetInputPort("exposed_image"))
        return delivery
    return camera
