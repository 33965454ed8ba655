"""``run.mcap`` of a free-camera run (:class:`FreeCameraRecording`): the
channels of :class:`~uam_drake.recording.run.RunRecording`
(docs/recordings.md §1); the world frame is the target frame T here, so
``/tf`` holds world → camera (X_TC) and world → target (identity), and
``/log/NAME`` the per-sample arrays of the run's log.npz."""

from uam_drake.recording import messages as M
from uam_drake.recording.run import (
    TARGET, WORLD, Block, RunRecording, TargetEntity)
from uam_drake.scenario import Scenario

CAMERA_FRAME = "camera"
NOT_SERIES = ("time", "desired_control_point_pixels")


def FreeCameraSeries() -> dict:
    """{log name: Series}: the per-sample arrays of the free-camera
    log.npz."""
    from uam_drake import log_columns as C
    from uam_drake.free_camera.outputs import RunLogColumns
    columns, _ = RunLogColumns()
    return {name: M.Series(name, names, C.PIXEL_UV
                           if name == "control_point_pixels" else None)
            for name, names in columns.items() if name not in NOT_SERIES}


class FreeCameraRecording(RunRecording):
    """The recording of one free-camera run to ``path``; hand it to
    :func:`~uam_drake.free_camera.diagram.RunFreeCamera` as
    ``recording``, then :meth:`Close` it."""

    def __init__(self, scenario: Scenario, path, **options):
        self.scenario = scenario
        super().__init__(
            path, FreeCameraSeries(), width=scenario.camera.width,
            height=scenario.camera.height, camera_frame=CAMERA_FRAME,
            kind="free-camera", metadata=dict(
                seed=scenario.seed, method=scenario.servo.method,
                feature_source=scenario.vision.feature_source), **options)

    def Start(self, built):
        self.p_T = built.p_T
        X_TCd = self.scenario.servo.desired_camera_pose.ToRigidTransform()
        from uam_drake.vision.image_jacobian import project
        from uam_drake.vision.upnp import prepare_target
        c_T = prepare_target(built.p_T).control_points_T
        camera = self.scenario.camera
        self._desired = project(X_TCd.inverse().multiply(c_T.T).T,
                                camera.focal_length, camera.principal_point)
        self.SubmitScene(0.0, [TargetEntity(
            built.p_T, 0.0, markers=(self.scenario.target.kind == "rig"
                                     and self.scenario.vision.feature_source
                                     == "rendered"))])

    def Advance(self, built, context):
        """Queues the log samples logged since the last call."""
        new = self.NewRows(built, context)
        if new is not None:
            self.SubmitSamples(*new)

    def MakeBlock(self, t, logs) -> Block:
        """The block of the raw log samples ``logs`` (writer thread)."""
        import numpy as np

        from uam_drake.free_camera.diagram import FreeCameraRows
        from uam_drake.geometry import vector_to_pose
        rows = FreeCameraRows(logs, self.scenario, self.p_T)
        n = len(t)
        poses = [vector_to_pose(x) for x in rows["pose"]]
        p = np.zeros((n, 2, 3))
        q = np.zeros((n, 2, 4))
        q[:, 1, 3] = 1.0                      # world → target: identity
        for i, X in enumerate(poses):
            p[i, 0] = X.translation()
            q[i, 0] = M.QuaternionXyzw(X)
        return Block(t=t, rows=rows, features=logs["features"],
                     visibility=logs["visibility"],
                     intrinsics=logs["intrinsics"],
                     control_uv=rows["control_point_pixels"],
                     desired_uv=self._desired,
                     frames=[(WORLD, CAMERA_FRAME), (WORLD, TARGET)], p=p,
                     q=q)
