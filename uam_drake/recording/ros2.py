"""A run's ``run.mcap`` as a ROS 2 bag (``uam-drake export --ros2``), written
with the ``rosbags`` library: a rosbag2 folder with MCAP storage
(``metadata.yaml`` and ``BAG.mcap``, rosbags.rosbag2.Writer, bag version 8)
of standard ROS 2 messages (the Jazzy type store) that ``ros2 bag play``
publishes:

| run.mcap | bag topic | type |
|---|---|---|
| /camera/image | /camera/image/compressed | sensor_msgs/msg/CompressedImage |
| /camera/calibration | /camera/camera_info | sensor_msgs/msg/CameraInfo |
| /tf | /tf | tf2_msgs/msg/TFMessage |
| /log/camera_pose (or /log/pose) | /camera/pose | geometry_msgs/msg/PoseStamped |
| /mission/phase | /mission/phase | std_msgs/msg/String (the name) |
| /log/NAME | /log/NAME | std_msgs/msg/Float64MultiArray |

A Float64MultiArray's one dimension is labelled with the field names,
comma separated (ROS has no standard message of named numbers). The
image annotations and the scene (Foxglove schemas without a standard ROS
message) are not exported. Stamps and bag times are the recording's log
times.
"""

from pathlib import Path

import numpy as np

from uam_drake.recording.read import IterMcap, ReadMcap

BAG_VERSION = 8
POSE_SERIES = ("/log/camera_pose", "/log/pose")


class ExportError(Exception):
    """A run folder that cannot be exported (one line)."""


def _store():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _Time(store, ns: int):
    return store.types["builtin_interfaces/msg/Time"](
        sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _Header(store, ns: int, frame: str):
    return store.types["std_msgs/msg/Header"](stamp=_Time(store, ns),
                                              frame_id=frame)


def _Stamp(store, stamp) -> object:
    return store.types["builtin_interfaces/msg/Time"](
        sec=int(stamp.seconds), nanosec=int(stamp.nanos))


def CompressedImage(store, message):
    T = store.types["sensor_msgs/msg/CompressedImage"]
    header = store.types["std_msgs/msg/Header"](
        stamp=_Stamp(store, message.timestamp), frame_id=message.frame_id)
    return T(header=header, format=message.format,
             data=np.frombuffer(message.data, dtype=np.uint8))


def CameraInfo(store, message):
    T = store.types["sensor_msgs/msg/CameraInfo"]
    roi = store.types["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    header = store.types["std_msgs/msg/Header"](
        stamp=_Stamp(store, message.timestamp), frame_id=message.frame_id)
    return T(header=header, height=message.height, width=message.width,
             distortion_model=message.distortion_model,
             d=np.array(message.D, dtype=np.float64),
             k=np.array(message.K, dtype=np.float64),
             r=np.array(message.R, dtype=np.float64),
             p=np.array(message.P, dtype=np.float64),
             binning_x=0, binning_y=0, roi=roi)


def TFMessage(store, message):
    types = store.types
    out = []
    for tf in message.transforms:
        header = types["std_msgs/msg/Header"](
            stamp=_Stamp(store, tf.timestamp), frame_id=tf.parent_frame_id)
        t, q = tf.translation, tf.rotation
        out.append(types["geometry_msgs/msg/TransformStamped"](
            header=header, child_frame_id=tf.child_frame_id,
            transform=types["geometry_msgs/msg/Transform"](
                translation=types["geometry_msgs/msg/Vector3"](
                    x=t.x, y=t.y, z=t.z),
                rotation=types["geometry_msgs/msg/Quaternion"](
                    x=q.x, y=q.y, z=q.z, w=q.w))))
    return types["tf2_msgs/msg/TFMessage"](transforms=out)


def _Flatten(message) -> list:
    """The numbers of a JSON series message in field order (NaN for
    null), nested objects depth first."""
    out = []
    for value in message.values():
        if isinstance(value, dict):
            out += _Flatten(value)
        else:
            out.append(np.nan if value is None else float(value))
    return out


def _FieldLabels(message, prefix="") -> list:
    out = []
    for key, value in message.items():
        if isinstance(value, dict):
            out += _FieldLabels(value, f"{prefix}{key}.")
        else:
            out.append(prefix + key)
    return out


def Float64MultiArray(store, message):
    types = store.types
    data = np.array(_Flatten(message), dtype=np.float64)
    dim = types["std_msgs/msg/MultiArrayDimension"](
        label=",".join(_FieldLabels(message)), size=len(data),
        stride=len(data))
    return types["std_msgs/msg/Float64MultiArray"](
        layout=types["std_msgs/msg/MultiArrayLayout"](dim=[dim],
                                                      data_offset=0),
        data=data)


def PoseStamped(store, ns: int, message, frame: str = "world"):
    """The camera's pose from a Pose series message (p then quaternion
    w, x, y, z, :func:`uam_drake.log_columns.Pose`)."""
    types = store.types
    p = _Flatten(message)
    return types["geometry_msgs/msg/PoseStamped"](
        header=_Header(store, ns, frame),
        pose=types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=p[0], y=p[1],
                                                      z=p[2]),
            orientation=types["geometry_msgs/msg/Quaternion"](
                x=p[4], y=p[5], z=p[6], w=p[3])))


def String(store, message):
    return store.types["std_msgs/msg/String"](data=str(message["name"]))


def _Plan(channels: dict) -> dict:
    """{run.mcap topic: [(bag topic, type, convert(store, ns, msg))]}."""
    plan = {}
    for topic in channels:
        if topic == "/camera/image":
            plan[topic] = [("/camera/image/compressed",
                            "sensor_msgs/msg/CompressedImage",
                            lambda s, ns, m: CompressedImage(s, m))]
        elif topic == "/camera/calibration":
            plan[topic] = [("/camera/camera_info",
                            "sensor_msgs/msg/CameraInfo",
                            lambda s, ns, m: CameraInfo(s, m))]
        elif topic == "/tf":
            plan[topic] = [("/tf", "tf2_msgs/msg/TFMessage",
                            lambda s, ns, m: TFMessage(s, m))]
        elif topic == "/mission/phase":
            plan[topic] = [("/mission/phase", "std_msgs/msg/String",
                            lambda s, ns, m: String(s, m))]
        elif topic.startswith("/log/"):
            plan[topic] = [(topic, "std_msgs/msg/Float64MultiArray",
                            lambda s, ns, m: Float64MultiArray(s, m))]
    pose = next((t for t in POSE_SERIES if t in channels), None)
    if pose is not None:
        plan[pose].append(("/camera/pose", "geometry_msgs/msg/PoseStamped",
                           lambda s, ns, m: PoseStamped(s, ns, m)))
    return plan


def ExportRos2(run_dir, out) -> dict:
    """Writes the bag of ``run_dir``/run.mcap to the folder ``out`` (which
    must not exist); returns {bag, messages, topics: {topic: count}}.
    Raises ExportError for a missing or unreadable recording or an
    existing ``out``."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    run_dir, out = Path(run_dir), Path(out)
    source = run_dir / "run.mcap" if run_dir.is_dir() else run_dir
    if not source.is_file():
        raise ExportError(f"no run.mcap in {run_dir} (written by simulate "
                          "and free-camera unless --no-mcap)")
    if out.exists():
        raise ExportError(f"--out {out} exists; give a new folder")
    try:
        contents = ReadMcap(source, topics=())     # channels only
    except Exception as e:
        raise ExportError(f"{source} is not a readable MCAP file "
                          f"({type(e).__name__}: {e})") from None
    plan = _Plan(contents.channels)
    store = _store()
    counts = {}
    with Writer(out, version=BAG_VERSION,
                storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        for targets in plan.values():
            for bag_topic, msgtype, _ in targets:
                connections[bag_topic] = writer.add_connection(
                    bag_topic, msgtype, typestore=store)
                counts[bag_topic] = 0
        iterator = IterMcap(source, topics=set(plan))
        for topic, _, ns, message in iterator:
            for bag_topic, msgtype, convert in plan[topic]:
                writer.write(connections[bag_topic], ns, store.serialize_cdr(
                    convert(store, ns, message), msgtype))
                counts[bag_topic] += 1
    return dict(bag=str(out), source=str(source),
                complete_source=contents.complete,
                messages=sum(counts.values()), topics=counts)
