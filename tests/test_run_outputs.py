"""What simulate and free-camera write: every log.npz array with its
column names (read with numpy alone), and plots a person can read (the
image trajectories' legend and start/goal marks, the servo band
explained)."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

from uam_drake.mission import outputs as mo  # noqa: E402
from uam_drake.free_camera import outputs as fo  # noqa: E402
from uam_drake.logfile import AXES, COLUMNS, LoadLog  # noqa: E402
from uam_drake.scenario import LoadScenario, ScenarioDirectory  # noqa: E402

GROUND_TRUTH = {"vision": {"feature_source": "ground_truth"},
                "station": {"render_camera": False}}


def check_log(path):
    """Every array has a .columns entry whose length is its axis 1 (1 for
    a 1-D array), and an .axes entry when it has more than two axes;
    np.load needs no pickle. Returns the open npz."""
    log = np.load(path, allow_pickle=False)
    data = [k for k in log.files
            if not k.endswith((COLUMNS, AXES)) and k != "format"]
    assert data
    for name in data:
        array = log[name]
        assert name + COLUMNS in log.files, name
        columns = log[name + COLUMNS]
        assert columns.dtype.kind == "U", name
        width = 1 if array.ndim == 1 else array.shape[1]
        assert len(columns) == width, (name, array.shape, len(columns))
        assert len(set(columns)) == len(columns), name
        if array.ndim > 2:
            assert name + AXES in log.files, name
    for key in log.files:
        if key.endswith((COLUMNS, AXES)):
            assert key.rsplit(".", 1)[0] in data, key
    return log


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    from uam_drake.mission.diagram import RunMission
    data = yaml.safe_load((ScenarioDirectory() / "default.yaml").read_text())
    for key, value in GROUND_TRUTH.items():
        data.setdefault(key, {}).update(value)
    scenario = LoadScenario(text=yaml.safe_dump(data))
    result = RunMission(scenario)
    folder = tmp_path_factory.mktemp("mission")
    mo.WriteMissionOutputs(result, scenario, folder)
    return result, scenario, folder


@pytest.fixture(scope="module")
def free_camera(tmp_path_factory):
    from uam_drake.free_camera.diagram import RunFreeCamera
    scenario = LoadScenario(ScenarioDirectory() / "free_camera.yaml")
    scenario.free_camera.duration = 10.0
    result = RunFreeCamera(scenario)
    folder = tmp_path_factory.mktemp("free_camera")
    fo.WriteRunOutputs(result, scenario, result.p_T, folder, replay=False)
    return result, scenario, folder


def test_mission_log_is_self_describing(mission):
    result, scenario, folder = mission
    log = check_log(folder / "log.npz")
    n = len(result.time)
    for name in ("time", "phase", "camera_pose", "position_error",
                 "orientation_error", "error_estimate", "state",
                 "base_command", "arm_command", "focal_length", "status",
                 "features", "visibility", "obstacle_distance",
                 "joint_limit_violation", "mission_state", "diagnostics",
                 "task_velocities", "fault", "collisions",
                 "control_point_pixels"):
        assert log[name].shape[0] == n, name
    assert log["collisions"][-1] == result.summary()["collisions"]
    assert log["state"].shape == (n, 25)
    assert log["task_velocities"].shape == (n, 5, 10)
    assert log["desired_control_point_pixels"].shape == (4, 2)
    arrays, columns = LoadLog(folder / "log.npz")
    assert columns["base_command"][3] == "w_WB_B.z [rad/s]"
    assert np.array_equal(arrays["phase"], result.phase)


def test_summary_intrinsics_are_the_estimate_at_the_end_of_the_hold(mission):
    """The lens keys report the estimate after the precision hold (its
    last sample), α̂ beside them; focal_length_estimate stays the
    servo's."""
    from uam_drake.control.supervisor import HOLD, PRECISION, SERVO
    result, scenario, folder = mission
    summary = result.summary()
    held = np.flatnonzero(result.phase == PRECISION)
    assert held.size
    last = held[-1]
    assert summary["intrinsics_time"] == result.time[last]
    assert summary["intrinsics_focal_length"] == result.intrinsics[last, 0]
    assert summary["principal_point_estimate"] == list(
        result.intrinsics[last, 1:3])
    assert summary["distortion_estimate"] == list(result.intrinsics[last, 3:])
    servo = np.flatnonzero((result.phase == SERVO) | (result.phase == HOLD))
    assert summary["focal_length_estimate"] == result.focal_length[servo[-1]]


def test_mission_feature_columns_name_the_right_corners(mission):
    """The column 'm<id>.tl.u [px]' holds that corner's image: compare it
    with the corner projected from the logged true camera pose."""
    from uam_drake.geometry import vector_to_pose
    from uam_drake.vision.image_jacobian import project
    from uam_drake.vision.target import RigCornerPoints
    result, scenario, folder = mission
    log = np.load(folder / "log.npz", allow_pickle=False)
    features = list(log["features.columns"])
    visibility = list(log["visibility.columns"])
    X_WT = scenario.station.target_pose.ToRigidTransform()
    checked = 0
    for marker, corners in RigCornerPoints().items():
        for k, corner in zip(("tl", "tr", "br", "bl"), corners):
            seen = log["visibility"][:, visibility.index(
                f"m{marker}.{k} seen [0/1]")] > 0.5
            if not seen.any():
                continue
            i = np.flatnonzero(seen)[len(np.flatnonzero(seen)) // 2]
            p_C = vector_to_pose(log["camera_pose"][i]).inverse().multiply(
                X_WT).multiply(corner)
            uv = project(p_C[None], scenario.camera.focal_length,
                         scenario.camera.principal_point)[0]
            logged = [log["features"][i, features.index(
                f"m{marker}.{k}.{c} [px]")] for c in "uv"]
            # Ground truth with 0.5 px noise; the feature source samples
            # ahead of the logger by at most a camera period.
            assert np.linalg.norm(logged - uv) < 6.0, (marker, k)
            checked += 1
    assert checked >= 8


def test_mission_image_trajectories_show_what_the_estimator_used(mission):
    result, scenario, _ = mission
    fig = mo.ImageTrajectoryFigure(result, scenario)
    control, corners = fig.axes
    labels = [t.get_text() for t in control.get_legend().get_texts()]
    assert labels[:4] == ["c_1", "c_2", "c_3", "c_4"]
    assert any(s.startswith("start") for s in labels)
    assert any(s.startswith("goal") for s in labels)

    def marks(ax, marker):
        return [line for line in ax.get_lines()
                if line.get_marker() == marker
                and line.get_linestyle() == "None"]
    # One track, one start (o) and one goal (x) per control point.
    tracks = [line for line in control.get_lines()
              if line.get_linestyle() == "-"]
    assert len(tracks) == 4
    assert len(marks(control, "o")) == 4 and len(marks(control, "x")) == 4
    # The goal marks are the control points' image at the desired pose.
    _, goal = mo.ControlPointPixels(result, scenario)
    for line, uv in zip(marks(control, "x"), goal):
        assert np.allclose(np.ravel(line.get_xydata()), uv)

    # The features: one colour (and one legend entry) per marker seen.
    labels = [t.get_text() for t in corners.get_legend().get_texts()]
    seen = result.visibility[(result.phase == mo.SERVO)] > 0.5
    names = mo.FeaturePointNames(scenario)
    markers = sorted({names[j].split(".")[0] for j in
                      np.flatnonzero(seen.any(axis=0))},
                     key=lambda m: int(m[1:]))
    assert [s for s in labels if s.startswith("marker")] == [
        f"marker {m[1:]}" for m in markers]
    assert "start" in labels[-2] and "goal" in labels[-1]
    tracks = [line for line in corners.get_lines()
              if line.get_linestyle() == "-"]
    assert len(tracks) == seen.any(axis=0).sum()
    assert len(marks(corners, "o")) == len(tracks)
    colours = {}
    for line in tracks:
        colours.setdefault(matplotlib.colors.to_hex(line.get_color()), 0)
        colours[matplotlib.colors.to_hex(line.get_color())] += 1
    assert len(colours) == len(markers)
    plt.close(fig)


def test_every_mission_figure_with_the_grey_band_says_what_it_is(mission):
    result, scenario, _ = mission
    figures = mo.MissionFigures(result, scenario)
    banded = 0
    for name, fig in figures.items():
        bands = [p for ax in fig.axes for p in ax.patches
                 if p.get_gid() == mo.BAND_GID]
        if not bands:
            continue
        banded += 1
        entries = {t.get_text(): h for ax in fig.axes if ax.get_legend()
                   for t, h in zip(ax.get_legend().get_texts(),
                                   ax.get_legend().legend_handles)}
        assert mo.BAND_LABEL in entries, name
        assert np.allclose(entries[mo.BAND_LABEL].get_facecolor(),
                           bands[0].get_facecolor()), name
    assert banded >= 4          # pose error, commands, tasks, focal length
    for fig in figures.values():
        plt.close(fig)


def test_free_camera_log_is_self_describing(free_camera):
    result, _, folder = free_camera
    log = check_log(folder / "log.npz")
    assert log["control_point_pixels"].shape == (len(result.time), 4, 2)
    assert list(log["pose.columns"])[:3] == ["p_TC.x [m]", "p_TC.y [m]",
                                             "p_TC.z [m]"]
    assert "control point" in str(log["control_point_pixels.axes"])


def test_free_camera_image_trajectories_mark_start_and_goal(free_camera):
    result, scenario, _ = free_camera
    fig, ax = plt.subplots()
    fo.PlotImageTrajectories(ax, result, scenario)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["c_1", "c_2", "c_3", "c_4", "start",
                      "goal (desired pose)"]
    starts = [line for line in ax.get_lines() if line.get_marker() == "o"]
    goals = [line for line in ax.get_lines() if line.get_marker() == "x"]
    assert len(starts) == 4 and len(goals) == 4
    for line, uv in zip(starts, result.control_point_pixels[0]):
        assert np.allclose(np.ravel(line.get_xydata()), uv)
    plt.close(fig)


def _summary(**fields):
    """A successful mission's summary (10 mm / 5 mrad at convergence and
    at most in the hold, no contact) with ``fields`` changed."""
    summary = dict(success=False, supervisor_success=True, aborted=False,
                   servo_start_time=7.0, mission_time=40.0,
                   final_position_error=0.010, final_orientation_error=0.005,
                   hold_max_position_error=0.010,
                   hold_max_orientation_error=0.005, collisions=0,
                   collision_events=[])
    summary.update(fields)
    return summary


@pytest.mark.parametrize("fields, servo_time, expected", [
    (dict(success=True), 10.0, []),
    (dict(supervisor_success=False, aborted=True, servo_start_time=None),
     0.0, ["never came into view", "5 s after the last of 1 waypoint"]),
    (dict(supervisor_success=False, aborted=True), 121.0,
     ["mission.servo_timeout = 120 s"]),
    (dict(supervisor_success=False, aborted=True), 30.0,
     ["out of view", "mission.lost_timeout = 5 s"]),
    (dict(supervisor_success=False, mission_time=12.5), 5.0,
     ["ended at 12.5 s", "before the servo converged"]),
    (dict(final_position_error=0.06), 10.0,
     ["60.0 mm / 5.0 mrad, is not under", "(50 mm / 26 mrad)"]),
    (dict(hold_max_orientation_error=0.03), 10.0,
     ["during the precision hold (max 10.0 mm / 30.0 mrad)"]),
    (dict(collisions=2, collision_events=[dict(
        time=3.25, a="uam::disc", b="rig::top", events=2)]), 10.0,
     ["2 contact event(s)", "3.25 s: uam::disc – rig::top"]),
])
def test_failure_reasons_name_what_failed(fields, servo_time, expected):
    """One sentence per reason, from the supervisor's last state (servo
    time against the timeout) and the summary against the scenario's
    tolerances (default.yaml: 5 cm, 0.026 rad; one waypoint; timeouts
    5 s lost, 120 s servo)."""
    from types import SimpleNamespace

    from uam_drake.control.mission import MissionState
    scenario = LoadScenario()
    assert (scenario.mission.lost_timeout, scenario.mission.servo_timeout,
            len(scenario.mission.waypoints)) == (5.0, 120.0, 1)
    # No precision-hold samples: the settling check has nothing to read.
    result = SimpleNamespace(mission_state=np.array([
        MissionState(servo_time=servo_time).to_vector()]),
        phase=np.array([0]), position_error=np.array([0.0]),
        orientation_error=np.array([0.0]))
    reasons = mo.FailureReasons(result, scenario, _summary(**fields))
    text = " | ".join(reasons)
    assert len(reasons) == (1 if expected else 0), reasons
    for part in expected:
        assert part in text
