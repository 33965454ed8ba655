"""``run.mcap`` of a deploy (:class:`DeployRecording`), written as it
flies: the channels of :class:`~uam_drake.recording.run.RunRecording`
(docs/recordings.md §1) from what the controller half saw and the
station measured:

- ``/camera/image`` the frames the feature source read (JPEG), dropped
  rather than queued when the writer falls behind;
- ``/camera/calibration`` the estimator's intrinsics and
  ``/camera/annotations`` the detected features and the control points'
  desired image, one per period;
- ``/tf`` world → base_link (the odometry: ``base_position``,
  ``base_attitude``) → arm links (``arm_position``) → camera_link, and
  world → target (the scenario's target pose);
- ``/scene`` the target and the configured obstacles;
- ``/mission/phase``, ``/deploy/events`` (the health events' text) and
  ``/log/NAME`` one JSON channel per per-period array of the deploy log
  (:func:`~uam_drake.deploy.deploy.DeployLogColumns`).

Log time = the simulator's time of the deploy loop (the log's ``time``).
"""

import numpy as np
import orjson

from uam_drake.recording import messages as M
from uam_drake.recording.kinematics import UamKinematics
from uam_drake.recording.recorder import NanoSeconds
from uam_drake.recording.run import TARGET, WORLD, Block, RunRecording
from uam_drake.scenario import Scenario

#: The deploy log's arrays that are not one row a period.
NOT_SERIES = ("time", "event_time", "event_text")
CAMERA_FRAME = "camera_link"
PHASE_TOPIC = "/mission/phase"
EVENTS_TOPIC = "/deploy/events"


def DeploySeries(columns: dict) -> dict:
    """{log name: Series} of the deploy log's per-period arrays (of its
    ``columns``, :func:`~uam_drake.deploy.deploy.DeployLogColumns`)."""
    from uam_drake import log_columns as C
    return {name: M.Series(name, names, C.ACTUATOR_VELOCITIES
                           if name == "task_velocities" else None)
            for name, names in columns.items() if name not in NOT_SERIES}


def DesiredControlPixels(scenario: Scenario, p_T) -> np.ndarray:
    """(4, 2) [px] the UPnP control points of ``p_T`` imaged from the
    desired camera pose by the scenario's nominal camera."""
    from uam_drake.vision.image_jacobian import project
    from uam_drake.vision.upnp import prepare_target
    c_T = prepare_target(p_T).control_points_T
    X_CdT = scenario.servo.desired_camera_pose.ToRigidTransform().inverse()
    camera = scenario.camera
    return project(X_CdT.multiply(c_T.T).T, camera.focal_length,
                   camera.principal_point)


class DeployRecording(RunRecording):
    """The recording of one deploy to ``path``: :meth:`AddSample` every
    period with the log row (``columns``: the log's; ``p_T`` the
    controller half's target points), :meth:`OnFrame` as
    the frame tap's sink, :meth:`AddEvent` with each health event, then
    :meth:`Close`. ``options``: of RunRecording (a real-time run drops
    frames)."""

    def __init__(self, scenario: Scenario, path, columns: dict, p_T,
                 **options):
        from uam_drake.mission.recording import SceneEntities
        from uam_drake.model import ARM_JOINTS
        options.setdefault("when_full", "drop")
        self.scenario = scenario
        super().__init__(
            path, DeploySeries(columns), width=scenario.camera.width,
            height=scenario.camera.height, camera_frame=CAMERA_FRAME,
            kind="deploy", metadata=dict(
                feature_source=scenario.vision.feature_source), **options)
        self.phase = self.recorder.JsonChannel(PHASE_TOPIC, dict(
            title="uam_drake.mission.phase", type="object", properties=dict(
                phase=dict(type="integer", description="phase code"),
                name=dict(type="string", description="phase name"))))
        self.events = self.recorder.JsonChannel(EVENTS_TOPIC, dict(
            title="uam_drake.deploy.event", type="object", properties=dict(
                text=dict(type="string", description="health event"))))
        self._kinematics = UamKinematics.FromModel(
            scenario.station.uam_model, ARM_JOINTS)
        self._desired = DesiredControlPixels(scenario, p_T)
        X_WT = scenario.station.target_pose.ToRigidTransform()
        self._target = (X_WT.translation(), M.QuaternionXyzw(X_WT))
        self.SubmitScene(0.0, SceneEntities(scenario, 0.0, p_T))

    def AddEvent(self, t: float, text: str):
        """A health event at ``t`` [s of the loop's simulator]."""
        channel, data = self.events, orjson.dumps(dict(text=str(text)))
        self.recorder.Submit(lambda: channel.log(
            data, log_time=NanoSeconds(max(float(t), 0.0))))

    def MakeBlock(self, t, rows) -> Block:
        from uam_drake.mission.recording import PhaseName
        frames, p, q = self._kinematics.PoseTransforms(
            rows["base_position"], rows["base_attitude"],
            rows["arm_position"])
        n = len(t)
        p = np.concatenate([p, np.broadcast_to(self._target[0], (n, 1, 3))],
                           axis=1)
        q = np.concatenate([q, np.broadcast_to(self._target[1], (n, 1, 4))],
                           axis=1)
        phases = [orjson.dumps(dict(phase=phase, name=PhaseName(phase)))
                  for phase in np.round(rows["phase"]).astype(int).tolist()]
        return Block(t=t, rows=rows, features=rows["features"],
                     visibility=rows["visibility"],
                     intrinsics=rows["intrinsics"],
                     desired_uv=self._desired,
                     frames=frames + [(WORLD, TARGET)], p=p, q=q,
                     extra=[(self.phase, phases)])
