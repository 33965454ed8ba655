"""The channels every run's ``run.mcap`` shares (:class:`RunRecording`):
the camera's image, calibration and annotations, the transforms, the
scene and one JSON channel per log array. The applications
(:mod:`uam_drake.mission.recording`, :mod:`uam_drake.free_camera.
recording`, :mod:`uam_drake.deploy.recording`) say what goes into them
(:meth:`RunRecording.MakeBlock`).

The run's thread only hands raw samples over (a copy of the new rows of
a simulation's log, or one real-time sample a period, queued in blocks of
``batch_period``); everything else, from the rows the channels show to
their JSON text and protobuf messages, is made on the recorder's writer
thread, a block at a time: the JSON rows of a series in bulk
(:meth:`~uam_drake.recording.messages.Series.Messages`), the transforms
of a block's samples as arrays first.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from uam_drake.recording import messages as M
from uam_drake.recording.recorder import (
    JsonSchema, McapRecorder, NanoSeconds)

WORLD = "world"
TARGET = "target"
IMAGE = "/camera/image"
CALIBRATION = "/camera/calibration"
ANNOTATIONS = "/camera/annotations"
TF = "/tf"
SCENE = "/scene"
LOG_PREFIX = "/log/"
BATCH_PERIOD = 0.2     # [s of the run] of real-time samples a block holds
# Samples the writer logs before it lets the run's thread take the GIL
# (sleep(0)): a block never holds the run up for long.
YIELD_EVERY = 8


@dataclass
class Block:
    """A block of samples as the channels show them (made by
    :meth:`RunRecording.MakeBlock` on the writer thread).

    Attributes:
        t: (n,) sample times [s].
        rows: {series name: (n, …)} for the JSON channels.
        features: (n, 2N) image points [px]; visibility (n, N) 0/1;
            intrinsics (n, 8) the estimate [α, u0, v0, k1, k2, p1, p2,
            k3] (None: no camera channels).
        control_uv: (n, 4, 2) the control points as seen [px] or None;
            desired_uv: (4, 2) their desired image [px] or None.
        frames: [(parent, child)] of the transforms; p (n, J, 3) [m] and
            q (n, J, 4) (x, y, z, w) of each child in its parent.
        extra: [(channel, [message or None a sample])] logged with them.
    """

    t: np.ndarray
    rows: dict
    features: np.ndarray = None
    visibility: np.ndarray = None
    intrinsics: np.ndarray = None
    control_uv: np.ndarray = None
    desired_uv: np.ndarray = None
    frames: list = field(default_factory=list)
    p: np.ndarray = None
    q: np.ndarray = None
    extra: list = field(default_factory=list)


def StackSamples(samples) -> tuple:
    """(t (n,), {name: (n, …)}) of [(t, {name: array})]."""
    t = np.array([s[0] for s in samples], dtype=float)
    names = samples[0][1].keys()
    return t, {name: np.stack([np.asarray(s[1][name], dtype=float)
                               for s in samples]) for name in names}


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
        batch_period: [s of the run] of samples :meth:`AddSample` gathers
            into one block.
        live: (host, port) of a Foxglove WebSocket server serving the
            same channels as they are logged (:class:`LiveServer`); None:
            none. ``path`` None: the live server only.
    """

    def __init__(self, path, series: dict, *, width: int, height: int,
                 camera_frame: str, kind: str, metadata: dict = None,
                 when_full: str = "wait", flush_period: float = None,
                 batch_period: float = BATCH_PERIOD, live=None):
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
        self.batch_period = float(batch_period)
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
        self._pending = []           # real-time samples not queued yet
        self.live = None if live is None else LiveServer(
            rec.context, *live, name=f"uam-drake {kind}")

    @property
    def context(self):
        """The Foxglove SDK context the channels log to (a live server
        started on it serves them too)."""
        return self.recorder.context

    # --- the run's side -----------------------------------------------

    def OnFrame(self, t: float, rgba: np.ndarray):
        """The FrameTap's sink: queues the frame's JPEG (droppable)."""
        self._frames.append(t)
        channel, frame = self.image, self.camera_frame
        self.recorder.Submit(lambda: channel.log(
            M.CompressedJpeg(t, frame, rgba), log_time=NanoSeconds(t)),
            droppable=True)

    def NewRows(self, built, context):
        """(times, {name: rows}) of the raw log samples of ``built.log``
        not handed over yet, copied (the log's arrays are views of a
        buffer the simulation grows); None when there are none."""
        time, logs = built.log.Read(context)
        new = slice(self._rows, len(time))
        if new.start >= new.stop:
            return None
        self._rows = new.stop
        return (np.array(time[new]),
                {k: np.array(v[new]) for k, v in logs.items()})

    def SubmitSamples(self, t, raw: dict):
        """Queues the samples at times ``t`` (n,) of the raw arrays
        ``raw`` ({name: (n, …)}, owned by the recording from now on):
        :meth:`MakeBlock` and the logging run on the writer thread."""
        frames = len(self._frames)
        self.recorder.Submit(lambda: self._Write(self.MakeBlock(t, raw),
                                                 frames))

    def AddSample(self, t: float, values: dict):
        """One sample of a real-time run ({name: array}, copied by the
        caller or not reused): gathered, and queued as one block once
        ``batch_period`` of ``t`` has passed since the block's first."""
        self._pending.append((float(t), values))
        if float(t) - self._pending[0][0] >= self.batch_period:
            self.SubmitPending()

    def SubmitPending(self):
        """Queues the samples :meth:`AddSample` gathered."""
        pending, self._pending = self._pending, []
        if pending:
            frames = len(self._frames)
            self.recorder.Submit(lambda: self._Write(
                self.MakeBlock(*StackSamples(pending)), frames))

    def MakeBlock(self, t, raw: dict) -> Block:
        """The :class:`Block` of the raw samples (writer thread)."""
        raise NotImplementedError

    def SubmitScene(self, t: float, entities):
        channel = self.scene
        self.recorder.Submit(lambda: channel.log(
            SceneUpdate(entities), log_time=NanoSeconds(t)))

    def Close(self) -> dict:
        self.SubmitPending()
        self.recorder.Close()
        if self.live is not None:
            self.live.Stop()
        return self.recorder.stats()

    # --- the writer thread ---------------------------------------------

    def _Write(self, block: Block, frames: int):
        """Logs ``block``, sample by sample (every channel's message of a
        sample before the next sample's: the file in time order);
        ``frames``: the frames tapped when it was queued."""
        t = np.asarray(block.t, dtype=float)
        n = len(t)
        if n == 0:
            return
        ns = np.round(t * 1e9).astype(np.int64).tolist()
        json = [(self.json[name].base, series.Messages(block.rows[name]))
                for name, series in self.series.items()]
        tfs = (M.FrameTransformsBlock(t, block.frames, block.p, block.q)
               if block.frames else None)
        camera = block.features is not None
        if camera:
            # Sample i's features came from the newest frame before it:
            # Drake's Simulator publishes (the log) at the end of the step
            # that reaches t, and handles the discrete updates of t (the
            # detector's, the tap's) at the start of the next one.
            shot = np.asarray(self._frames[:frames], dtype=float)
            k = np.searchsorted(shot, t, side="left") - 1
            stamps = (np.where(k >= 0, shot[np.maximum(k, 0)], t)
                      if len(shot) else t).tolist()
            uv = np.asarray(block.features, float).reshape(n, -1, 2)
            seen = np.asarray(block.visibility) > 0.5
            intrinsics = np.asarray(block.intrinsics, float).tolist()
            width, height = self.size
        for i in range(n):
            for base, messages in json:
                base.log(messages[i], ns[i])
            if tfs is not None:
                self.tf.log(tfs[i], log_time=ns[i])
            if camera:
                ts = stamps[i]
                self.annotations.log(M.ImageAnnotations(
                    ts, uv[i][seen[i]], None if block.control_uv is None
                    else block.control_uv[i], block.desired_uv),
                    log_time=NanoSeconds(ts))
                calibration = M.CameraCalibration(
                    ts, self.camera_frame, width, height, intrinsics[i])
                if calibration is not None:
                    self.calibration.log(calibration,
                                         log_time=NanoSeconds(ts))
            for channel, messages in block.extra:
                if messages[i] is not None:
                    channel.log(messages[i], log_time=ns[i])
            if i % YIELD_EVERY == YIELD_EVERY - 1:
                time.sleep(0)


LOOPBACK = "127.0.0.1"
# Outgoing messages a live client may have waiting at most: the server
# drops a slow client's oldest data rather than queueing more. A
# simulation hands over a second of samples at once (about 560 messages
# at 20 Hz), so this holds about 4 of them.
LIVE_BACKLOG = 2048


class LiveServer:
    """The Foxglove SDK's WebSocket server (``foxglove.start_server``) on
    the recording's context: every message the writer thread logs goes to
    the connected clients as well, never from the run's thread. A client
    too slow for the stream loses its oldest messages (the server's
    ``message_backlog_size``, :data:`LIVE_BACKLOG`), so nothing queues
    up behind it. The server speaks the subprotocol "foxglove.sdk.v1"
    (the SDK's rust/foxglove/src/websocket/handshake.rs, SUBPROTOCOL).

    ``host``: the address to listen on (loopback unless asked otherwise);
    ``port``: 0 for a free one (:attr:`port` says which)."""

    def __init__(self, context, host: str = LOOPBACK, port: int = 8765, *,
                 name: str = "uam-drake"):
        import logging

        import foxglove
        self.server = foxglove.start_server(
            name=name, host=host, port=int(port), context=context,
            message_backlog_size=LIVE_BACKLOG)
        self.host = host
        self.port = int(self.server.port)
        logging.getLogger(__name__).info(
            "foxglove: serving the run live at ws://%s:%d (Foxglove: Open "
            "connection, Foxglove WebSocket)", host, self.port)

    def Stop(self):
        self.server.stop()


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
