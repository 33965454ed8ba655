"""``run.mcap`` of a simulated mission (:class:`MissionRecording`), written
as it flies through :class:`~uam_drake.recording.recorder.McapRecorder`.

Channels (log time = simulated time; README "Look at a run"):

- ``/camera/image`` CompressedImage (JPEG) of every frame the feature
  source reads, with a rendered source only;
- ``/camera/calibration`` CameraCalibration of the estimator's intrinsics
  (α̂, principal point, distortion) and ``/camera/annotations``
  ImageAnnotations (the detected features, the UPnP control points c_j as
  the true camera sees them and their desired image), one per log sample,
  stamped with the frame the sample's features came from;
- ``/tf`` FrameTransforms: world → the UAM's bodies along its joints
  (base_link → arm links → camera_link, the optical frame C) and world →
  target;
- ``/scene`` SceneUpdate: the target's points (each marker's outline for
  the rig), the obstacles (scheduled ones appear, move and go), the
  safety task's inflation sphere about B;
- ``/mission/phase`` the phase's code and name;
- ``/log/NAME`` one JSON channel per per-sample array of ``log.npz`` (and
  ``wind_velocity``), its columns as fields named with their units
  (:func:`~uam_drake.recording.messages.FieldName`), one message per log
  sample.
"""

import numpy as np

from uam_drake.recording import messages as M
from uam_drake.recording.recorder import (
    JsonSchema, McapRecorder, NanoSeconds)
from uam_drake.scenario import Scenario

#: The log.npz arrays that are not per-sample series.
NOT_SERIES = ("time", "desired_control_point_pixels")
WIND_COLUMNS = [f"wind.{a} [m/s]" for a in "xyz"]
WORLD = "world"
TARGET = "target"
CAMERA_FRAME = "camera_link"


def _series(scenario: Scenario) -> dict:
    """{log name: Series} of a mission's recording."""
    from uam_drake import log_columns as C
    from uam_drake.mission.outputs import MissionLogColumns
    columns, _ = MissionLogColumns(scenario)
    series = {}
    for name, names in columns.items():
        if name in NOT_SERIES:
            continue
        inner = dict(task_velocities=C.ACTUATOR_VELOCITIES,
                     control_point_pixels=C.PIXEL_UV).get(name)
        series[name] = M.Series(name, names, inner)
    series["wind_velocity"] = M.Series("wind_velocity", WIND_COLUMNS)
    return series


class MissionRecording:
    """The recording of one mission to ``path`` (see the module
    docstring); hand it to :func:`~uam_drake.mission.diagram.RunMission`
    as ``recording``, then :meth:`Close` it."""

    def __init__(self, scenario: Scenario, path, *, flush_period=None,
                 when_full: str = "wait"):
        from foxglove.channels import (
            CameraCalibrationChannel, CompressedImageChannel,
            FrameTransformsChannel, ImageAnnotationsChannel,
            SceneUpdateChannel)

        from uam_drake.mission.outputs import ControlPointPixelsOf
        self.scenario = scenario
        options = {} if flush_period is None else dict(
            flush_period=flush_period)
        self.recorder = rec = McapRecorder(
            path, when_full=when_full, metadata=dict(run=dict(
                kind="simulate", seed=scenario.seed,
                feature_source=scenario.vision.feature_source)), **options)
        self.series = _series(scenario)
        self.image = rec.Channel("/camera/image", CompressedImageChannel)
        self.calibration = rec.Channel("/camera/calibration",
                                       CameraCalibrationChannel)
        self.annotations = rec.Channel("/camera/annotations",
                                       ImageAnnotationsChannel)
        self.tf = rec.Channel("/tf", FrameTransformsChannel)
        self.scene = rec.Channel("/scene", SceneUpdateChannel)
        self.phase = rec.JsonChannel("/mission/phase", dict(
            title="uam_drake.mission.phase", type="object", properties=dict(
                phase=dict(type="integer", description="phase code"),
                name=dict(type="string", description="phase name"))))
        self.json = {name: rec.JsonChannel(f"/log/{name}", JsonSchema(
            f"uam_drake.log.{name}", s.schema_fields()))
            for name, s in self.series.items()}
        self._desired = ControlPointPixelsOf(np.zeros((0, 7)), scenario)[1]
        self._frames = []            # frame times [s], in order
        self._rows = 0               # log samples recorded
        self._plant = None

    # --- the run's side (simulator thread) ---------------------------------

    def OnFrame(self, t: float, rgba: np.ndarray):
        """The FrameTap's sink: queues the frame's JPEG."""
        self._frames.append(t)
        channel = self.image
        self.recorder.Submit(lambda: channel.log(
            M.CompressedJpeg(t, CAMERA_FRAME, rgba),
            log_time=NanoSeconds(t)), droppable=True)

    def Start(self, built):
        """The plant context the transforms are computed in, and the
        static scene."""
        parts = built.station.parts
        self._plant = parts.plant
        self._uam = parts.uam
        self._plant_context = parts.plant.CreateDefaultContext()
        scenario = self.scenario
        entities = SceneEntities(scenario, t=0.0)
        self.recorder.Submit(lambda: self.scene.log(
            M_SceneUpdate(entities), log_time=0))

    def Advance(self, built, context):
        """Queues the log samples logged since the last call."""
        from uam_drake.mission.diagram import MissionRows
        from uam_drake.mission.outputs import ControlPointPixelsOf
        time, logs = built.log.Read(context)
        new = slice(self._rows, len(time))
        if new.start >= new.stop:
            return
        self._rows = new.stop
        rows = MissionRows({k: v[new] for k, v in logs.items()},
                           self.scenario, built.station.parts)
        rows["control_point_pixels"] = ControlPointPixelsOf(
            rows["camera_pose"], self.scenario)[0]
        t = time[new].copy()
        frames = np.asarray(self._frames)
        self.recorder.Submit(lambda: self._Write(t, rows, frames))

    def Close(self):
        self.recorder.Close()
        return self.recorder.stats()

    # --- the writer thread ---------------------------------------------

    def _Write(self, t, rows, frames):
        scenario = self.scenario
        camera = scenario.camera
        X_WT = scenario.station.target_pose.ToRigidTransform()
        scheduled = [o for o in scenario.station.obstacles if o.scheduled()]
        for i, ti in enumerate(t):
            ns = NanoSeconds(ti)
            for name, series in self.series.items():
                self.json[name].log(M_Json(series.Message(rows[name][i])),
                                    log_time=ns)
            phase = int(rows["phase"][i])
            self.phase.log(M_Json(dict(phase=phase,
                                       name=_PhaseName(phase))),
                           log_time=ns)
            self.tf.log(M.FrameTransforms(
                ti, self._Transforms(rows["state"][i]) + [
                    (WORLD, TARGET, X_WT)]), log_time=ns)
            # The features of sample i came from the newest frame up to it.
            k = np.searchsorted(frames, ti, side="right") - 1
            tf = float(frames[k]) if k >= 0 else float(ti)
            uv = rows["features"][i].reshape(-1, 2)
            seen = rows["visibility"][i] > 0.5
            self.annotations.log(M.ImageAnnotations(
                tf, uv[seen], rows["control_point_pixels"][i],
                self._desired), log_time=NanoSeconds(tf))
            calibration = M.CameraCalibration(
                tf, CAMERA_FRAME, camera.width, camera.height,
                rows["intrinsics"][i])
            if calibration is not None:
                self.calibration.log(calibration, log_time=NanoSeconds(tf))
            if scheduled:
                self.scene.log(M_SceneUpdate(
                    ObstacleEntities(scenario, ti, scheduled_only=True)),
                    log_time=ns)

    def _Transforms(self, state) -> list:
        """[(parent, child, X_PC)] of every joint of the UAM at ``state``
        (the UAM instance's positions first)."""
        plant, context = self._plant, self._plant_context
        plant.SetPositions(context, self._uam,
                           np.asarray(state)[:plant.num_positions(self._uam)])
        out = []
        for index in plant.GetJointIndices(self._uam):
            joint = plant.get_joint(index)
            parent, child = joint.parent_body(), joint.child_body()
            X_PC = plant.CalcRelativeTransform(
                context, parent.body_frame(), child.body_frame())
            out.append((WORLD if parent.index() == plant.world_body().index()
                        else parent.name(), child.name(), X_PC))
        return out


def _PhaseName(phase: int) -> str:
    from uam_drake.control.supervisor import PHASE_NAMES
    return PHASE_NAMES[phase] if 0 <= phase < len(PHASE_NAMES) else "?"


def M_Json(message: dict) -> bytes:
    from uam_drake.recording.recorder import JsonText
    return JsonText(message)


def M_SceneUpdate(entities):
    from foxglove.messages import SceneUpdate
    return SceneUpdate(entities=[e for e in entities if e is not None
                                 and not isinstance(e, _Deletion)],
                       deletions=[e.message for e in entities
                                  if isinstance(e, _Deletion)])


class _Deletion:
    def __init__(self, t, entity_id):
        from foxglove.messages import SceneEntityDeletion
        self.message = SceneEntityDeletion(timestamp=M.Timestamp(t),
                                           id=entity_id)


def TargetEntity(p_T, t: float = 0.0, frame: str = TARGET):
    """The target's points as small spheres in ``frame``, and each
    marker's outline when they are a rig's corners (four per marker)."""
    from foxglove.messages import (
        LinePrimitive, LinePrimitiveLineType, Point3, SceneEntity,
        SpherePrimitive)
    from pydrake.math import RigidTransform
    p_T = np.asarray(p_T, dtype=float).reshape(-1, 3)
    spheres = [SpherePrimitive(pose=M.Pose(RigidTransform(p)),
                               size=M.Vector3([0.012] * 3),
                               color=M.Color(0.9, 0.2, 0.1))
               for p in p_T]
    lines = []
    if len(p_T) % 4 == 0:
        from uam_drake import log_columns as C
        names = C.TargetPointNames(p_T)
        if names and names[0].startswith("m") and ".tl" in names[0]:
            for m in range(len(p_T) // 4):
                lines.append(LinePrimitive(
                    type=LinePrimitiveLineType.LineLoop, thickness=0.004,
                    points=[Point3(x=float(x), y=float(y), z=float(z))
                            for x, y, z in p_T[4 * m:4 * m + 4]],
                    color=M.Color(0.05, 0.05, 0.05)))
    return SceneEntity(timestamp=M.Timestamp(t), frame_id=frame,
                       id="target", spheres=spheres, lines=lines)


def _ObstacleEntity(obstacle, index: int, t: float, p_W=None):
    from foxglove.messages import (
        CubePrimitive, CylinderPrimitive, SceneEntity, SpherePrimitive)
    from pydrake.math import RigidTransform
    X = obstacle.pose.ToRigidTransform()
    if p_W is not None:
        X = RigidTransform(X.rotation(), p_W)
    color = M.Color(0.6, 0.6, 0.65, 0.8)
    pose = M.Pose(X)
    size = list(obstacle.size)
    kwargs = {}
    if obstacle.shape == "box":
        kwargs["cubes"] = [CubePrimitive(pose=pose, size=M.Vector3(size),
                                         color=color)]
    elif obstacle.shape == "sphere":
        kwargs["spheres"] = [SpherePrimitive(
            pose=pose, size=M.Vector3([2 * size[0]] * 3), color=color)]
    else:
        kwargs["cylinders"] = [CylinderPrimitive(
            pose=pose, size=M.Vector3([2 * size[0], 2 * size[0], size[1]]),
            bottom_scale=1.0, top_scale=1.0, color=color)]
    return SceneEntity(timestamp=M.Timestamp(t), frame_id=WORLD,
                       id=f"obstacle_{index}", **kwargs)


def ObstacleEntities(scenario: Scenario, t: float, *,
                     scheduled_only: bool = False) -> list:
    """The obstacles at ``t``: an entity per present one, a deletion per
    scheduled one that is absent."""
    from uam_drake.plant.obstacle_schedule import (
        obstacle_active, scheduled_translation)
    out = []
    for i, obstacle in enumerate(scenario.station.obstacles):
        if not obstacle.scheduled():
            if not scheduled_only:
                out.append(_ObstacleEntity(obstacle, i, t))
        elif obstacle_active(obstacle, t):
            out.append(_ObstacleEntity(
                obstacle, i, t, scheduled_translation(obstacle, t)))
        else:
            out.append(_Deletion(t, f"obstacle_{i}"))
    return out


def SceneEntities(scenario: Scenario, t: float = 0.0) -> list:
    """The target, the obstacles and (with the safety task) the inflation
    sphere about B (frame-locked to base_link)."""
    from foxglove.messages import SceneEntity, SpherePrimitive
    from pydrake.math import RigidTransform

    from uam_drake.mission.outputs import TargetPoints
    entities = [TargetEntity(TargetPoints(scenario), t)]
    entities += ObstacleEntities(scenario, t)
    if "I" in scenario.controller.tasks:
        r = scenario.controller.safety.inflation_radius
        entities.append(SceneEntity(
            timestamp=M.Timestamp(t), frame_id="base_link",
            id="inflation_sphere", frame_locked=True,
            spheres=[SpherePrimitive(pose=M.Pose(RigidTransform()),
                                     size=M.Vector3([2 * r] * 3),
                                     color=M.Color(1.0, 0.3, 0.2, 0.15))]))
    return entities
