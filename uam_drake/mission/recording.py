"""``run.mcap`` of a simulated mission (:class:`MissionRecording`), written
as it flies (:class:`~uam_drake.recording.run.RunRecording`).

Channels (log time = simulated time; docs/recordings.md §1):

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
import orjson
from pydrake.math import RigidTransform

from uam_drake.recording import messages as M
from uam_drake.recording.kinematics import UamKinematics
from uam_drake.recording.run import (
    TARGET, WORLD, Block, Deletion, RunRecording, SceneUpdate, ShapeEntity,
    TargetEntity)
from uam_drake.scenario import Scenario

#: The log.npz arrays that are not per-sample series.
NOT_SERIES = ("time", "desired_control_point_pixels")
WIND_COLUMNS = [f"wind.{a} [m/s]" for a in "xyz"]
CAMERA_FRAME = "camera_link"
PHASE_TOPIC = "/mission/phase"


def MissionSeries(scenario: Scenario) -> dict:
    """{log name: Series} of a mission's recording: the per-sample arrays
    of its log.npz and the wind."""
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


class MissionRecording(RunRecording):
    """The recording of one mission to ``path`` (see the module
    docstring); hand it to :func:`~uam_drake.mission.diagram.RunMission`
    as ``recording``, then :meth:`Close` it."""

    def __init__(self, scenario: Scenario, path, *, kind="simulate",
                 **options):
        from uam_drake.mission.outputs import ControlPointPixelsOf
        self.scenario = scenario
        super().__init__(
            path, MissionSeries(scenario), width=scenario.camera.width,
            height=scenario.camera.height, camera_frame=CAMERA_FRAME,
            kind=kind, metadata=dict(
                seed=scenario.seed,
                feature_source=scenario.vision.feature_source), **options)
        self.phase = self.recorder.JsonChannel(PHASE_TOPIC, dict(
            title="uam_drake.mission.phase", type="object", properties=dict(
                phase=dict(type="integer", description="phase code"),
                name=dict(type="string", description="phase name"))))
        from uam_drake.mission.outputs import TargetPoints
        from uam_drake.vision.upnp import prepare_target
        self._c_T = prepare_target(TargetPoints(scenario)).control_points_T
        self._desired = ControlPointPixelsOf(np.zeros((0, 7)), scenario,
                                             self._c_T)[1]
        self._scheduled = [i for i, o in enumerate(scenario.station.obstacles)
                           if o.scheduled()]

    def Start(self, built):
        """The plant context the transforms are computed in (used on the
        writer thread only), and the scene at t = 0."""
        parts = built.station.parts
        self._parts = parts
        self._kinematics = UamKinematics(parts.plant, parts.uam)
        self.SubmitScene(0.0, SceneEntities(self.scenario, 0.0))

    def Advance(self, built, context):
        """Queues the log samples logged since the last call."""
        new = self.NewRows(built, context)
        if new is not None:
            self.SubmitSamples(*new)

    def MakeBlock(self, t, logs) -> Block:
        """The block of the raw log samples ``logs`` (writer thread)."""
        from uam_drake.mission.diagram import MissionRows
        from uam_drake.mission.outputs import ControlPointPixelsOf
        rows = MissionRows(logs, self.scenario, self._parts)
        rows["control_point_pixels"] = ControlPointPixelsOf(
            rows["camera_pose"], self.scenario, self._c_T)[0]
        X_WT = self.scenario.station.target_pose.ToRigidTransform()
        frames, p, q = self._kinematics.Transforms(rows["state"])
        n = len(t)
        frames = frames + [(WORLD, TARGET)]
        p = np.concatenate([p, np.broadcast_to(
            X_WT.translation(), (n, 1, 3))], axis=1)
        q = np.concatenate([q, np.broadcast_to(
            M.QuaternionXyzw(X_WT), (n, 1, 4))], axis=1)
        phases = [orjson.dumps(dict(phase=phase, name=PhaseName(phase)))
                  for phase in rows["phase"].tolist()]
        extra = [(self.phase, phases)]
        if self._scheduled:
            extra.append((self.scene, [SceneUpdate(ObstacleEntities(
                self.scenario, ti, scheduled_only=True))
                for ti in np.asarray(t).tolist()]))
        return Block(t=t, rows=rows, features=rows["features"],
                     visibility=rows["visibility"],
                     intrinsics=rows["intrinsics"],
                     control_uv=rows["control_point_pixels"],
                     desired_uv=self._desired, frames=frames, p=p, q=q,
                     extra=extra)


def PhaseName(phase: int) -> str:
    from uam_drake.control.supervisor import PHASE_NAMES
    return PHASE_NAMES[phase] if 0 <= phase < len(PHASE_NAMES) else "?"


def ObstacleEntities(scenario: Scenario, t: float, *,
                     scheduled_only: bool = False) -> list:
    """The obstacles at ``t``: an entity per present one, a deletion per
    scheduled one that is absent."""
    from uam_drake.plant.obstacle_schedule import (
        obstacle_active, scheduled_translation)
    out = []
    for i, obstacle in enumerate(scenario.station.obstacles):
        X = obstacle.pose.ToRigidTransform()
        if not obstacle.scheduled():
            if not scheduled_only:
                out.append(ShapeEntity(f"obstacle_{i}", obstacle.shape,
                                       obstacle.size, X, t))
        elif obstacle_active(obstacle, t):
            X = RigidTransform(X.rotation(),
                               scheduled_translation(obstacle, t))
            out.append(ShapeEntity(f"obstacle_{i}", obstacle.shape,
                                   obstacle.size, X, t))
        else:
            out.append(Deletion(t, f"obstacle_{i}"))
    return out


def SceneEntities(scenario: Scenario, t: float = 0.0, p_T=None) -> list:
    """The target (its points ``p_T``, default the mission's feature
    points), the obstacles and (with the safety task) the inflation
    sphere about B (frame-locked to base_link)."""
    if p_T is None:
        from uam_drake.mission.outputs import TargetPoints
        p_T = TargetPoints(scenario)
    vision = scenario.vision
    entities = [TargetEntity(
        p_T, t,
        markers=(scenario.target.kind == "rig"
                 and vision.feature_source != "planar_marker"))]
    entities += ObstacleEntities(scenario, t)
    if "I" in scenario.controller.tasks:
        r = scenario.controller.safety.inflation_radius
        entities.append(ShapeEntity(
            "inflation_sphere", "sphere", [r], RigidTransform(), t,
            frame="base_link", color=(1.0, 0.3, 0.2, 0.15),
            frame_locked=True))
    return entities
