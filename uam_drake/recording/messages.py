"""Foxglove well-known messages from plain arrays, and the JSON field names
of the log's columns.

Frames: Drake's quaternions are (w, x, y, z), Foxglove's (x, y, z, w); a
FrameTransform from parent P to child C carries X_PC (the child's origin
and axes in the parent: foxglove/_foxglove_py/messages.pyi, FrameTransform).
The camera frame of a CameraCalibration is the optical frame (z forward,
x right, y down), as the project's camera frame C is.
"""

import re

import numpy as np

_UNITS = {"-": "", "0/1": "flag", "0..1": "fraction"}


def FieldName(column: str) -> str:
    """A log column name (``"v_WB_B.x [m/s]"``, :mod:`uam_drake.log_columns`)
    as a JSON field name with its unit at the end (``v_WB_B_x_m_per_s``):
    the quantity before its first comma, parenthesized code lists left
    out (they go to the field's description), the unit in brackets with
    "/" read "per", "[-]" none, "[0/1]" ``flag``; letters, digits and
    underscores only (Foxglove's message paths and PlotJuggler take them
    unquoted)."""
    match = re.match(r"^(.*?)\s*\[([^\]]*)\]\s*$", column)
    quantity, unit = (match.group(1), match.group(2)) if match else (
        column, "")
    quantity = re.sub(r"\([^)]*\)", " ", quantity).split(",")[0]
    unit = _UNITS.get(unit.strip(), unit).replace("/", " per ")
    name = "_".join(part for part in (
        re.sub(r"[^A-Za-z0-9]+", "_", quantity).strip("_"),
        re.sub(r"[^A-Za-z0-9]+", "_", unit).strip("_")) if part)
    return name or "value"


def FieldNames(columns) -> list[str]:
    """:func:`FieldName` of each column, made unique (``_2``, ``_3`` … on
    repeats)."""
    out, seen = [], {}
    for column in columns:
        name = FieldName(str(column))
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name}_{seen[name]}")
    return out


class Series:
    """One log array as a JSON channel: each row (flattened) becomes an
    object of named numbers; ``outer`` (names of axis 1) and ``inner``
    (names of axis 2) make an array of rows of shape (outer, inner) an
    object of objects."""

    def __init__(self, name: str, columns, inner=None):
        self.name = name
        self.columns = [str(c) for c in columns]
        self.inner = None if inner is None else [str(c) for c in inner]
        self.fields = FieldNames(self.columns)
        self.inner_fields = (None if inner is None
                             else FieldNames(self.inner))
        self.size = len(self.columns) * (1 if inner is None
                                         else len(self.inner))

    def schema_fields(self) -> dict:
        if self.inner is None:
            return dict(zip(self.fields, self.columns))
        return {f: dict(zip(self.inner_fields, self.inner))
                for f in self.fields}

    def Message(self, row) -> dict:
        """One row as the object its JSON text holds (None for NaN)."""
        import json
        return json.loads(self.Messages(np.reshape(row, (1, -1)))[0])

    def Messages(self, rows) -> list:
        """The JSON text (bytes) of each row of ``rows`` (n, …), made in
        bulk: one ``tolist`` and one ``orjson.dumps`` a row, which writes
        a float's shortest round-trip digits and NaN and infinities as
        null (strict JSON, as Foxglove parses it)."""
        import orjson
        rows = np.asarray(rows, dtype=float)
        rows = rows.reshape(len(rows), -1)
        if rows.shape[1] != self.size:
            raise ValueError(f"series {self.name}: a row of {rows.shape[1]} "
                             f"values for {self.size} fields")
        dumps, fields = orjson.dumps, self.fields
        if self.inner is None:
            return [dumps(dict(zip(fields, row))) for row in rows.tolist()]
        inner, n = self.inner_fields, len(self.inner_fields)
        spans = [(f, i * n, (i + 1) * n) for i, f in enumerate(fields)]
        return [dumps({f: dict(zip(inner, row[a:b])) for f, a, b in spans})
                for row in rows.tolist()]


def Timestamp(t: float):
    from foxglove.messages import Timestamp as FoxgloveTimestamp
    ns = int(round(float(t) * 1e9))
    return FoxgloveTimestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def Vector3(p):
    from foxglove.messages import Vector3 as V
    return V(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def Quaternion(q_wxyz):
    """Foxglove's (x, y, z, w) of Drake's (w, x, y, z)."""
    from foxglove.messages import Quaternion as Q
    w, x, y, z = (float(v) for v in q_wxyz)
    return Q(x=x, y=y, z=z, w=w)


def Pose(X):
    """A foxglove Pose of a RigidTransform."""
    from foxglove.messages import Pose as P
    return P(position=Vector3(X.translation()),
             orientation=Quaternion(X.rotation().ToQuaternion().wxyz()))


def FrameTransform(t: float, parent: str, child: str, X_PC):
    from foxglove.messages import FrameTransform as F
    return F(timestamp=Timestamp(t), parent_frame_id=parent,
             child_frame_id=child, translation=Vector3(X_PC.translation()),
             rotation=Quaternion(X_PC.rotation().ToQuaternion().wxyz()))


def FrameTransforms(t: float, transforms) -> object:
    """``transforms``: [(parent, child, X_PC)]."""
    from foxglove.messages import FrameTransforms as F
    return F(transforms=[FrameTransform(t, p, c, X) for p, c, X
                         in transforms])


def QuaternionXyzw(X) -> list:
    """The rotation of the RigidTransform ``X`` as Foxglove's (x, y, z,
    w)."""
    w, x, y, z = X.rotation().ToQuaternion().wxyz().tolist()
    return [x, y, z, w]


def FrameTransformsBlock(t, frames, p, q_xyzw) -> list:
    """One FrameTransforms a time of ``t`` (n,): the transforms from
    parent to child of ``frames`` [(parent, child)] (J of them) with the
    child's origin ``p`` (n, J, 3) [m] and axes ``q_xyzw`` (n, J, 4) in
    the parent."""
    from foxglove.messages import FrameTransform as F
    from foxglove.messages import FrameTransforms as Fs
    from foxglove.messages import Quaternion as Q
    from foxglove.messages import Vector3 as V
    out = []
    for ti, pi, qi in zip(np.asarray(t, float).tolist(),
                          np.asarray(p, float).tolist(),
                          np.asarray(q_xyzw, float).tolist()):
        stamp = Timestamp(ti)
        out.append(Fs(transforms=[
            F(timestamp=stamp, parent_frame_id=a, child_frame_id=b,
              translation=V(x=x, y=y, z=z),
              rotation=Q(x=qx, y=qy, z=qz, w=qw))
            for (a, b), (x, y, z), (qx, qy, qz, qw) in zip(frames, pi, qi)]))
    return out


def CameraCalibration(t: float, frame: str, width: int, height: int,
                      intrinsics):
    """The pinhole and OpenCV distortion (k1, k2, p1, p2, k3: ROS's
    "plumb_bob") of ``intrinsics`` = [α, u0, v0, k1, k2, p1, p2, k3] (the
    estimator's ``intrinsics``, square pixels); None when α is not a
    positive number."""
    from foxglove.messages import CameraCalibration as C
    a, u0, v0, *distortion = (float(v) for v in intrinsics)
    if not (np.isfinite([a, u0, v0]).all() and a > 0.0):
        return None
    distortion = [d if np.isfinite(d) else 0.0 for d in distortion]
    return C(timestamp=Timestamp(t), frame_id=frame, width=int(width),
             height=int(height), distortion_model="plumb_bob",
             D=distortion, K=[a, 0.0, u0, 0.0, a, v0, 0.0, 0.0, 1.0],
             R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
             P=[a, 0.0, u0, 0.0, 0.0, a, v0, 0.0, 0.0, 0.0, 1.0, 0.0])


def Color(r, g, b, a=1.0):
    from foxglove.messages import Color as C
    return C(r=float(r), g=float(g), b=float(b), a=float(a))


DETECTED = (0.1, 0.9, 0.2)       # detected corners: green
CONTROL = (1.0, 0.55, 0.0)       # control points, where they are: orange
DESIRED = (0.2, 0.6, 1.0)        # control points' desired image: blue


def PointsAnnotation(t: float, uv, color, *, kind="points",
                     thickness: float = 6.0, stamp=None):
    """A PointsAnnotation of the finite rows of ``uv`` (k, 2) [px];
    None when none is. ``stamp``: ``Timestamp(t)`` when already made."""
    from foxglove.messages import (
        Point2, PointsAnnotation as P, PointsAnnotationType)
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    uv = uv[np.isfinite(uv).all(axis=1)]
    if not len(uv):
        return None
    kind = dict(points=PointsAnnotationType.Points,
                loop=PointsAnnotationType.LineLoop)[kind]
    color = Color(*color)
    return P(timestamp=Timestamp(t) if stamp is None else stamp, type=kind,
             points=[Point2(x=u, y=v) for u, v in uv.tolist()],
             outline_color=color, fill_color=color,
             thickness=float(thickness))


def ImageAnnotations(t: float, detected_uv, control_uv=None,
                     desired_uv=None):
    """The detected feature points (green dots), the control points as
    seen (orange quadrilateral) and their desired image (blue
    quadrilateral), at ``t``."""
    from foxglove.messages import ImageAnnotations as A
    stamp = Timestamp(t)
    points = [PointsAnnotation(t, detected_uv, DETECTED, stamp=stamp),
              PointsAnnotation(t, control_uv, CONTROL, kind="loop",
                               thickness=2.0, stamp=stamp)
              if control_uv is not None else None,
              PointsAnnotation(t, desired_uv, DESIRED, kind="loop",
                               thickness=2.0, stamp=stamp)
              if desired_uv is not None else None]
    return A(timestamp=stamp, points=[p for p in points if p is not None])


def CompressedJpeg(t: float, frame: str, rgba: np.ndarray,
                   quality: int = 90):
    """A CompressedImage of the (H, W, 4) RGBA ``rgba`` as JPEG."""
    import cv2
    from foxglove.messages import CompressedImage
    bgr = cv2.cvtColor(np.ascontiguousarray(rgba), cv2.COLOR_RGBA2BGR)
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY,
                                          int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return CompressedImage(timestamp=Timestamp(t), frame_id=frame,
                           data=data.tobytes(), format="jpeg")
