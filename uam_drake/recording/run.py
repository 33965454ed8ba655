"""The channels every run's ``run.mcap`` shares (:class:`RunRecording`):
the camera's image, calibration and annotations, the transforms, the
scene and one JSON channel per log array. The applications
(:mod:`uam_drake.mission.recording`, :mod:`uam_drake.free_camera.
recording`) say what goes into them."""

import numpy as np

from uam_drake.recording import messages as M
from uam_drake.recording.recorder import (
    JsonSchema, JsonText, McapRecorder, NanoSeconds)

WORLD = "world"
TARGET = "target"
IMAGE = "/camera/image"
CALIBRATION = "/camera/calibration"
ANNOTATIONS = "/camera/annotations"
TF = "/tf"
SCENE = "/scene"
LOG_PREFIX = "/log/"


class RunRecording:
    """A run's ``run.mcap`` at ``path``.

    Args:
        series: {log name: :class:`~uam_drake.recording.messages.Series`},
            each a JSON channel ``/log/NAME``.
        width, height: the camera image's size [px].
        camera_frame: the camera's optical frame (CameraCalibration's and
            CompressedImage's frame_id).
        kind: the MCAP metadata's run kind (e.g. "simulate").
        metadata: more {key: value} for the "run" metadata record.
        when_full, flush_period: of the McapRecorder.
    """

    def __init__(self, path, series: dict, *, width: int, height: int,
                 camera_frame: str, kind: str, metadata: dict = None,
                 when_full: str = "wait", flush_period: float = None):
        from foxglove.channels import (
            CameraCalibrationChannel, CompressedImageChannel,
            FrameTransformsChannel, ImageAnnotationsChannel,
            SceneUpdateChannel)
        options = {} if flush_period is None else dict(
            flush_period=flush_period)
        self.recorder = rec = McapRecorder(
            path, when_full=when_full,
            metadata=dict(run=dict(kind=kind, **(metadata or {}))),
            **options)
        self.series = series
        self.size = (int(width), int(height))
        self.camera_frame = camera_frame
        self.image = rec.Channel(IMAGE, CompressedImageChannel)
        self.calibration = rec.Channel(CALIBRATION, CameraCalibrationChannel)
        self.annotations = rec.Channel(ANNOTATIONS, ImageAnnotationsChannel)
        self.tf = rec.Channel(TF, FrameTransformsChannel)
        self.scene = rec.Channel(SCENE, SceneUpdateChannel)
        self.json = {name: rec.JsonChannel(LOG_PREFIX + name, JsonSchema(
            f"uam_drake.log.{name}", s.schema_fields()))
            for name, s in series.items()}
        self._frames = []            # frame times [s], in order
        self._rows = 0               # log samples handed over

    # --- the run's side (simulator thread) ---------------------------------

    def OnFrame(self, t: float, rgba: np.ndarray):
        """The FrameTap's sink: queues the frame's JPEG."""
        self._frames.append(t)
        channel, frame = self.image, self.camera_frame
        self.recorder.Submit(lambda: channel.log(
            M.CompressedJpeg(t, frame, rgba), log_time=NanoSeconds(t)),
            droppable=True)

    def NewRows(self, built, context):
        """(times, {name: rows}) of the raw log samples of ``built.log``
        not handed over yet (None when there are none)."""
        time, logs = built.log.Read(context)
        new = slice(self._rows, len(time))
        if new.start >= new.stop:
            return None
        self._rows = new.stop
        return time[new].copy(), {k: v[new] for k, v in logs.items()}

    def SubmitScene(self, t: float, entities):
        channel = self.scene
        self.recorder.Submit(lambda: channel.log(
            SceneUpdate(entities), log_time=NanoSeconds(t)))

    def SubmitRows(self, t, rows: dict, camera_rows: dict, transforms,
                   extra=None):
        """Queues the samples at times ``t`` (n,): ``rows`` {log name: (n,
        …)} for the JSON channels; ``camera_rows`` with ``features`` (n,
        2N), ``visibility`` (n, N), ``intrinsics`` (n, 8), and optionally
        ``control_uv`` (n, 4, 2) and ``desired_uv`` (4, 2);
        ``transforms(i)`` → [(parent, child, X_PC)] of sample i (called on
        the writer thread); ``extra(i, t_i)`` more logging per sample."""
        frames = np.asarray(self._frames)
        self.recorder.Submit(lambda: self._Write(
            t, rows, camera_rows, transforms, extra, frames))

    def Close(self) -> dict:
        self.recorder.Close()
        return self.recorder.stats()

    # --- the writer thread ---------------------------------------------

    def _Write(self, t, rows, camera_rows, transforms, extra, frames):
        width, height = self.size
        desired = camera_rows.get("desired_uv")
        control = camera_rows.get("control_uv")
        for i, ti in enumerate(t):
            ns = NanoSeconds(ti)
            for name, series in self.series.items():
                self.json[name].log(JsonText(series.Message(rows[name][i])),
                                    log_time=ns)
            self.tf.log(M.FrameTransforms(ti, transforms(i)), log_time=ns)
            # Sample i's features came from the newest frame before it:
            # Drake's Simulator publishes (the log) at the end of the step
            # that reaches t, and handles the discrete updates of t (the
            # detector's, the tap's) at the start of the next one.
            k = np.searchsorted(frames, ti, side="left") - 1
            tf = float(frames[k]) if k >= 0 else float(ti)
            uv = camera_rows["features"][i].reshape(-1, 2)
            seen = camera_rows["visibility"][i] > 0.5
            self.annotations.log(M.ImageAnnotations(
                tf, uv[seen], None if control is None else control[i],
                desired), log_time=NanoSeconds(tf))
            calibration = M.CameraCalibration(
                tf, self.camera_frame, width, height,
                camera_rows["intrinsics"][i])
            if calibration is not None:
                self.calibration.log(calibration, log_time=NanoSeconds(tf))
            if extra is not None:
                extra(i, ti)


class Deletion:
    """A scene entity's removal (in the entities of :func:`SceneUpdate`)."""

    def __init__(self, t, entity_id):
        from foxglove.messages import SceneEntityDeletion
        self.message = SceneEntityDeletion(timestamp=M.Timestamp(t),
                                           id=entity_id)


def SceneUpdate(entities):
    """A SceneUpdate of SceneEntity messages and :class:`Deletion` s."""
    from foxglove.messages import SceneUpdate as S
    return S(entities=[e for e in entities if e is not None
                       and not isinstance(e, Deletion)],
             deletions=[e.message for e in entities
                        if isinstance(e, Deletion)])


def TargetEntity(p_T, t: float = 0.0, frame: str = TARGET,
                 markers: bool = False):
    """The target's points as small spheres in ``frame``; with
    ``markers`` (the rig's corners, four per marker in order) each
    marker's outline too."""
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
    if markers:
        for m in range(len(p_T) // 4):
            lines.append(LinePrimitive(
                type=LinePrimitiveLineType.LineLoop, thickness=0.004,
                points=[Point3(x=float(x), y=float(y), z=float(z))
                        for x, y, z in p_T[4 * m:4 * m + 4]],
                color=M.Color(0.05, 0.05, 0.05)))
    return SceneEntity(timestamp=M.Timestamp(t), frame_id=frame,
                       id="target", spheres=spheres, lines=lines)


def ShapeEntity(entity_id: str, shape: str, size, X, t: float,
                frame: str = WORLD, color=(0.6, 0.6, 0.65, 0.8),
                frame_locked: bool = False):
    """A box ([x, y, z] sizes), sphere ([radius]) or cylinder ([radius,
    length], axis z) at the RigidTransform ``X`` in ``frame``."""
    from foxglove.messages import (
        CubePrimitive, CylinderPrimitive, SceneEntity, SpherePrimitive)
    color = M.Color(*color)
    pose = M.Pose(X)
    size = [float(s) for s in size]
    kwargs = {}
    if shape == "box":
        kwargs["cubes"] = [CubePrimitive(pose=pose, size=M.Vector3(size),
                                         color=color)]
    elif shape == "sphere":
        kwargs["spheres"] = [SpherePrimitive(
            pose=pose, size=M.Vector3([2 * size[0]] * 3), color=color)]
    elif shape == "cylinder":
        kwargs["cylinders"] = [CylinderPrimitive(
            pose=pose, size=M.Vector3([2 * size[0], 2 * size[0], size[1]]),
            bottom_scale=1.0, top_scale=1.0, color=color)]
    else:
        raise ValueError(f"unknown shape {shape!r}")
    return SceneEntity(timestamp=M.Timestamp(t), frame_id=frame,
                       id=entity_id, frame_locked=frame_locked, **kwargs)
