"""``run.mcap`` of a SITL vehicle (:class:`SitlRecording`): the simulated
truth the deploy side never sees, at the camera rate — ``/tf`` world →
base_link → arm links → camera_link of the true state and world →
target, ``/scene`` (target, obstacles), ``/camera/image`` the frames the
MJPEG stream sends (when the camera renders), and ``/log/state`` (the
true UAM state), ``/log/base_command`` (the autopilot's velocity command
to the plant) and ``/log/arm_command`` (the servos' velocity). Log time =
simulated time."""

import numpy as np

from uam_drake import log_columns as C
from uam_drake.recording import messages as M
from uam_drake.recording.kinematics import UamKinematics
from uam_drake.recording.run import TARGET, WORLD, Block, RunRecording

CAMERA_FRAME = "camera_link"
SERIES = dict(state=C.UAM_STATE, base_command=C.BASE_COMMAND,
              arm_command=C.ARM_COMMAND)


class SitlRecording(RunRecording):
    """The recording of the SITL ``vehicle`` (a started or not yet started
    :class:`~uam_drake.sitl.vehicle.SitlVehicle`) to ``path``: hand
    :meth:`OnStep` to its ``run`` as ``on_step``, then :meth:`Close`."""

    def __init__(self, vehicle, path, **options):
        from uam_drake.mission.recording import SceneEntities
        options.setdefault("when_full", "drop")
        scenario = vehicle.scenario
        super().__init__(
            path, {name: M.Series(name, columns)
                   for name, columns in SERIES.items()},
            width=scenario.camera.width, height=scenario.camera.height,
            camera_frame=CAMERA_FRAME, kind="sitl", metadata=dict(
                autopilot=vehicle.autopilot, speedup=vehicle.speedup),
            **options)
        station = vehicle.station
        parts = station.parts
        self._kinematics = UamKinematics(parts.plant, parts.uam)
        self._root = vehicle.simulator.get_context()
        self._context = station.GetMyContextFromRoot(self._root)
        self._ports = dict(
            state=station.GetOutputPort("ground_truth.uam_state"),
            base_command=station.GetInputPort("base_velocity_command"),
            arm_command=station.GetInputPort("arm_velocity_command"))
        self._image = (station.GetOutputPort("camera.rgb_image")
                       if scenario.station.render_camera else None)
        self._period = 1.0 / scenario.station.camera_rate
        self._next = 0.0
        X_WT = scenario.station.target_pose.ToRigidTransform()
        self._target = (X_WT.translation(), M.QuaternionXyzw(X_WT))
        self.SubmitScene(0.0, SceneEntities(
            scenario, 0.0, scenario.target.Points(scenario.seed)))

    def OnStep(self, vehicle):
        """After each simulator step: one sample (and frame) a camera
        period."""
        t = self._root.get_time()
        if t < self._next - 1e-9:
            return
        self._next = max(self._next + self._period, t)
        self.AddSample(t, {name: np.array(port.Eval(self._context))
                           for name, port in self._ports.items()})
        if self._image is not None:
            self.OnFrame(t, np.array(self._image.Eval(self._context).data))

    def MakeBlock(self, t, rows) -> Block:
        frames, p, q = self._kinematics.Transforms(rows["state"])
        n = len(t)
        p = np.concatenate([p, np.broadcast_to(self._target[0], (n, 1, 3))],
                           axis=1)
        q = np.concatenate([q, np.broadcast_to(self._target[1], (n, 1, 4))],
                           axis=1)
        return Block(t=t, rows=rows, frames=frames + [(WORLD, TARGET)], p=p,
                     q=q)
