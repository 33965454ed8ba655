"""``run.mcap`` of a free-camera run (:class:`FreeCameraRecording`): the
channels of :class:`~uam_drake.recording.run.RunRecording` (README "Look
at a run"); the world frame is the target frame T here, so ``/tf`` holds
world → camera (X_TC) and world → target (identity), and ``/log/NAME``
the per-sample arrays of the run's log.npz."""

from pydrake.math import RigidTransform

from uam_drake.recording import messages as M
from uam_drake.recording.run import (
    TARGET, WORLD, RunRecording, TargetEntity)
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
        from uam_drake.free_camera.diagram import FreeCameraRows
        from uam_drake.geometry import vector_to_pose
        new = self.NewRows(built, context)
        if new is None:
            return
        t, logs = new
        rows = FreeCameraRows(logs, self.scenario, self.p_T)
        camera_rows = dict(features=logs["features"],
                           visibility=logs["visibility"],
                           intrinsics=logs["intrinsics"],
                           control_uv=rows["control_point_pixels"],
                           desired_uv=self._desired)

        def transforms(i):
            return [(WORLD, CAMERA_FRAME, vector_to_pose(rows["pose"][i])),
                    (WORLD, TARGET, RigidTransform())]

        self.SubmitRows(t, rows, camera_rows, transforms)
