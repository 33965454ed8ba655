"""run.mcap of simulate and free-camera, read back with the mcap library
(uam_drake.recording.read: mcap's streaming reader and mcap-protobuf's
decoder), checked against the log.npz the same run wrote, against the
station's own camera pose and against OpenCV's detection on the decoded
frame; a SIGKILLed run's file; the ROS 2 bag read back with rosbags."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from uam_drake.cli import main
from uam_drake.logfile import LoadLog
from uam_drake.recording.messages import FieldName, FieldNames, Series
from uam_drake.recording.read import DecodeJpeg, ReadMcap
from uam_drake.recording.recorder import McapRecorder

REPO = Path(__file__).resolve().parents[1]
WELL_KNOWN = {"/camera/image": "foxglove.CompressedImage",
              "/camera/calibration": "foxglove.CameraCalibration",
              "/camera/annotations": "foxglove.ImageAnnotations",
              "/tf": "foxglove.FrameTransforms",
              "/scene": "foxglove.SceneUpdate"}


@pytest.mark.parametrize("column, field", [
    ("v_WB_B.x [m/s]", "v_WB_B_x_m_per_s"),
    ("alpha_hat, focal length estimate [px]", "alpha_hat_px"),
    ("phase (0 idle, 1 takeoff)", "phase"),
    ("success [0/1]", "success_flag"),
    ("k1_hat [-]", "k1_hat"),
    ("safety_activation [0..1]", "safety_activation_fraction"),
    ("level_1.task (1 I, 2 S)", "level_1_task"),
    ("c_1", "c_1")])
def test_field_names_carry_the_unit(column, field):
    assert FieldName(column) == field


def test_field_names_are_unique_and_series_nest():
    assert FieldNames(["a [m]", "a [m]", "b"]) == ["a_m", "a_m_2", "b"]
    series = Series("cp", ["c_1", "c_2"], inner=["u [px]", "v [px]"])
    assert series.Message([1, 2, 3, np.nan]) == {
        "c_1": {"u_px": 1.0, "v_px": 2.0}, "c_2": {"u_px": 3.0,
                                                  "v_px": None}}
    with pytest.raises(ValueError, match="3 values for 4"):
        series.Message([1, 2, 3])


def test_the_recorder_flushes_on_its_clock_and_drops_only_droppable_work(
        tmp_path):
    """With an injected clock: nothing is readable before a flush period
    has passed, everything after (the file still open, no footer); under
    "drop" a full queue drops frames, never rows."""
    now = [0.0]
    path = tmp_path / "r.mcap"
    rec = McapRecorder(path, flush_period=1.0, clock=lambda: now[0],
                       when_full="drop", max_pending=2)
    channel = rec.JsonChannel("/x", {"type": "object"})
    gate = threading.Event()
    rec.Submit(gate.wait)                       # holds the writer thread
    accepted = [rec.Submit(lambda: None, droppable=True) for _ in range(4)]
    assert accepted == [True, True, False, False] and rec.dropped == 2
    for i in range(5):
        rec.Submit(lambda i=i: channel.log(b'{"i": %d}' % i,
                                           log_time=i * 10))
    gate.set()
    deadline = time.monotonic() + 10
    while rec.stats()["pending"] and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.3)
    early = ReadMcap(path)
    assert early.messages.get("/x", []) == [] and not early.complete
    now[0] = 1.5                                # a flush period later
    deadline = time.monotonic() + 10
    while rec.stats()["flushes"] == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    late = ReadMcap(path)
    assert not late.complete
    assert [m["i"] for _, m in late.messages["/x"]] == list(range(5))
    rec.Close()
    done = ReadMcap(path)
    assert done.complete and len(done.messages["/x"]) == 5


def _ground_truth_scenario(tmp_path) -> Path:
    data = yaml.safe_load((REPO / "uam_drake/scenarios/default.yaml")
                          .read_text())
    data.setdefault("vision", {})["feature_source"] = "ground_truth"
    data.setdefault("station", {})["render_camera"] = False
    path = tmp_path / "gt.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _check_times(contents):
    for topic, messages in contents.messages.items():
        times = np.array([t for t, _ in messages], dtype=np.int64)
        assert np.all(np.diff(times) >= 0), topic


def _values(message) -> list:
    out = []
    for value in message.values():
        out += _values(value) if isinstance(value, dict) else [
            np.nan if value is None else value]
    return out


@pytest.fixture(scope="module")
def mission_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mcap_mission")
    out = tmp / "run"
    code = main(["simulate", str(_ground_truth_scenario(tmp)), "--out",
                 str(out), "--duration", "4", "--no-replay",
                 "--no-progress"])
    assert code in (0, 1)
    return out, ReadMcap(out / "run.mcap"), LoadLog(out / "log.npz")[0]


def test_a_mission_recording_holds_every_log_array(mission_run):
    """Every per-sample log.npz array is a /log channel with one message
    per sample and the same values; the camera topics are there with the
    Foxglove schemas, one annotation and calibration per sample; no
    images without a rendered camera."""
    out, contents, log = mission_run
    assert contents.complete
    n = len(log["time"])
    for topic, schema in WELL_KNOWN.items():
        if topic == "/camera/image":
            # (the SDK writes a channel with its first message)
            assert topic not in contents.channels
            continue
        assert contents.channels[topic]["schema"] == schema
        assert contents.channels[topic]["message_encoding"] == "protobuf"
    for name, array in log.items():
        if name in ("time", "desired_control_point_pixels"):
            continue
        messages = contents.messages[f"/log/{name}"]
        assert contents.channels[f"/log/{name}"]["schema_encoding"] == (
            "jsonschema")
        assert len(messages) == n, name
        times = np.array([t for t, _ in messages]) / 1e9
        np.testing.assert_allclose(times, log["time"], atol=1e-9)
        values = np.array([_values(m) for _, m in messages], dtype=float)
        np.testing.assert_allclose(values, array.reshape(n, -1),
                                   rtol=1e-12, atol=1e-12, equal_nan=True,
                                   err_msg=name)
    for topic in ("/tf", "/camera/annotations", "/camera/calibration",
                  "/mission/phase", "/log/wind_velocity"):
        assert len(contents.messages[topic]) == n, topic
    _check_times(contents)
    from uam_drake.control.supervisor import PHASE_NAMES
    phases = contents.messages["/mission/phase"]
    assert [m["name"] for _, m in phases] == [
        PHASE_NAMES[p] for p in log["phase"]]
    assert [m["phase"] for _, m in phases] == log["phase"].tolist()
    K = contents.messages["/camera/calibration"][-1][1].K
    alpha = log["intrinsics"][-1]
    np.testing.assert_allclose([K[0], K[2], K[4], K[5]],
                               [alpha[0], alpha[1], alpha[0], alpha[2]])


def _chain(transforms, child, frame="world"):
    """X_frame,child from a FrameTransforms message by following the
    parents."""
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RigidTransform
    by_child = {tf.child_frame_id: tf for tf in transforms}
    X = RigidTransform()
    while child != frame:
        tf = by_child[child]
        q = tf.rotation
        X = RigidTransform(Quaternion(q.w, q.x, q.y, q.z),
                           [tf.translation.x, tf.translation.y,
                            tf.translation.z]).multiply(X)
        child = tf.parent_frame_id
    return X


def test_the_transforms_put_the_camera_where_the_station_logged_it(
        mission_run):
    """world → base_link → arm links → camera_link composed from /tf
    (forward kinematics of the logged state) against the station's own
    camera pose output (log.npz camera_pose), and world → target against
    the scenario's target pose."""
    from uam_drake.geometry import vector_to_pose
    _, contents, log = mission_run
    for k in (0, len(log["time"]) // 2, len(log["time"]) - 1):
        transforms = contents.messages["/tf"][k][1].transforms
        X_WC = _chain(transforms, "camera_link")
        X_WC_logged = vector_to_pose(log["camera_pose"][k])
        np.testing.assert_allclose(X_WC.GetAsMatrix4(),
                                   X_WC_logged.GetAsMatrix4(), atol=1e-9)
    X_WT = _chain(transforms, "target")
    np.testing.assert_allclose(X_WT.translation(), [1.6, 0.0, 0.0],
                               atol=1e-12)


@pytest.fixture(scope="module")
def rendered_free_camera(tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap_free_camera") / "run"
    code = main(["free-camera", "free_camera_rendered.yaml", "--out",
                 str(out), "--duration", "2", "--no-replay"])
    assert code in (0, 1)
    return out, ReadMcap(out / "run.mcap"), LoadLog(out / "log.npz")[0]


def test_a_rendered_frame_decodes_to_what_the_detector_saw(
        rendered_free_camera):
    """One JPEG per camera frame; a frame decoded and run through the
    detector again gives the corners the annotations of the same stamp
    carry (within JPEG noise): the right frame at the right time."""
    from uam_drake.vision.marker_detector import detect_features
    out, contents, log = rendered_free_camera
    for topic, schema in WELL_KNOWN.items():
        assert contents.channels[topic]["schema"] == schema
    images = contents.messages["/camera/image"]
    period = 0.1             # free_camera.camera_rate 10 Hz
    assert len(images) == round(2.0 / period)
    stamps = np.array([t for t, _ in images]) / 1e9
    np.testing.assert_allclose(stamps, np.arange(len(images)) * period,
                               atol=1e-9)
    annotations = {t: m for t, m in contents.messages["/camera/annotations"]}
    checked = 0
    for t, image in images[5:8]:
        assert image.format == "jpeg" and image.frame_id == "camera"
        rgb = DecodeJpeg(image.data)
        assert rgb.shape == (480, 640, 3)
        rgba = np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
        detection = detect_features(rgba)
        annotation = annotations[t]
        points = np.array([[p.x, p.y] for p in annotation.points[0].points])
        again = detection.uv[detection.visible]
        assert len(points) == len(again) >= 8
        error = np.linalg.norm(points - again, axis=1)
        # JPEG's blocks move a corner of a steeply seen face by up to a
        # pixel; the wrong frame (one camera period off) moves them all.
        assert np.median(error) < 0.1, error
        assert np.percentile(error, 90) < 0.5, error
        checked += 1
    assert checked == 3
    _check_times(contents)
    for name in ("position_error", "pose", "twist"):
        assert len(contents.messages[f"/log/{name}"]) == len(log["time"])


def test_a_killed_run_leaves_a_readable_recording(tmp_path):
    """simulate SIGKILLed mid-flight: the file has no footer, its
    complete chunks read, every /log channel a gapless run of samples
    from t = 0 at the mission period."""
    scenario = _ground_truth_scenario(tmp_path)
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    process = subprocess.Popen(
        [sys.executable, "-m", "uam_drake.cli", "simulate", str(scenario),
         "--out", str(out), "--duration", "60", "--no-replay",
         "--no-progress"], env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            path = out / "run.mcap"
            if path.is_file() and path.stat().st_size > 40_000:
                break
            time.sleep(0.1)
        time.sleep(1.0)
        assert process.poll() is None, "the run ended before the kill"
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    contents = ReadMcap(out / "run.mcap")
    assert not contents.complete
    assert not (out / "log.npz").exists()
    counts = {len(contents.messages[f"/log/{name}"])
              for name in ("phase", "state", "position_error")}
    assert len(counts) == 1 and counts.pop() > 20
    times = np.array([t for t, _ in contents.messages["/log/state"]]) / 1e9
    np.testing.assert_allclose(times, np.arange(len(times)) * 0.05,
                               atol=1e-9)


def test_the_ros2_bag_reads_back_with_rosbags(rendered_free_camera,
                                              tmp_path):
    """export --ros2: rosbags' reader opens the bag (metadata.yaml, MCAP
    storage); its typestore decodes every connection; the images are the
    recording's JPEG bytes, the camera info its calibration, the TF its
    transforms, the counts its counts."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    run, contents, _ = rendered_free_camera
    bag = tmp_path / "bag"
    assert main(["export", "--ros2", str(run), "--out", str(bag)]) == 0
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())
    info = metadata["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap"
    store = get_typestore(Stores.ROS2_JAZZY)
    got = {}
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/camera/image/compressed"] == (
            "sensor_msgs/msg/CompressedImage")
        assert types["/camera/camera_info"] == "sensor_msgs/msg/CameraInfo"
        assert types["/tf"] == "tf2_msgs/msg/TFMessage"
        assert types["/camera/pose"] == "geometry_msgs/msg/PoseStamped"
        for connection, ns, raw in reader.messages():
            got.setdefault(connection.topic, []).append(
                (ns, store.deserialize_cdr(raw, connection.msgtype)))
    assert info["message_count"] == sum(len(v) for v in got.values())
    images = contents.messages["/camera/image"]
    assert len(got["/camera/image/compressed"]) == len(images)
    (ns, image), (t, source) = got["/camera/image/compressed"][3], images[3]
    assert ns == t and image.format == "jpeg"
    assert bytes(image.data) == source.data
    assert image.header.stamp.sec * 10**9 + image.header.stamp.nanosec == t
    info_msg = got["/camera/camera_info"][-1][1]
    calibration = contents.messages["/camera/calibration"][-1][1]
    np.testing.assert_allclose(info_msg.k, calibration.K)
    np.testing.assert_allclose(info_msg.d, calibration.D)
    assert (info_msg.width, info_msg.height) == (640, 480)
    tf = got["/tf"][7][1].transforms[0]
    source_tf = contents.messages["/tf"][7][1].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("world", "camera")
    np.testing.assert_allclose(
        [tf.transform.translation.x, tf.transform.rotation.w],
        [source_tf.translation.x, source_tf.rotation.w])
    pose = got["/camera/pose"][7][1].pose
    np.testing.assert_allclose(pose.position.x, source_tf.translation.x)
    series = got["/log/position_error"]
    assert len(series) == len(contents.messages["/log/position_error"])
    assert series[4][1].data[0] == pytest.approx(
        contents.messages["/log/position_error"][4][1][
            "true_camera_position_error_p_TC_p_TCd_m"])


def test_export_refuses_a_folder_without_a_recording(tmp_path, capsys):
    assert main(["export", "--ros2", str(tmp_path), "--out",
                 str(tmp_path / "bag")]) == 2
    assert "no run.mcap" in capsys.readouterr().err
