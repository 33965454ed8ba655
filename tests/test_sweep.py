"""The mission sweep: seeded random missions, crash recording, the table,
and the Dask path on a local cluster (127.0.0.1 only)."""

import json

import numpy as np
import pytest

from uam_drake.analysis import sweep
from uam_drake.cli import main
from uam_drake.scenario import LoadScenario, WithFeatureSource


def base():
    return WithFeatureSource(LoadScenario(), "ground_truth")


def test_random_missions_are_seeded_and_vary():
    a = sweep.RandomMission(base(), 3)
    b = sweep.RandomMission(base(), 3)
    c = sweep.RandomMission(base(), 4)
    assert a.servo.desired_camera_pose == b.servo.desired_camera_pose
    assert a.station.initial_base_position == b.station.initial_base_position
    assert a.servo.desired_camera_pose != c.servo.desired_camera_pose


def test_random_obstacle_stands_beside_the_route_clear_of_the_stops():
    for seed in range(20):
        s = sweep.RandomMission(base(), seed, obstacle=True)
        (pole,) = s.station.obstacles
        p = np.array(pole.pose.translation[:2])
        a = np.array(s.station.initial_base_position[:2])
        b = np.array(s.mission.waypoints[0][:2])
        # Distance to the route segment a→b.
        t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        route = np.linalg.norm(p - (a + t * (b - a)))
        assert 0.45 - 1e-9 <= route <= 0.75 + 1e-9
        assert np.linalg.norm(p - a) >= 0.65 - 1e-9
        assert np.linalg.norm(p - b) >= 0.65 - 1e-9
    assert not sweep.RandomMission(base(), 0).station.obstacles


def test_sweep_with_obstacles_keeps_the_inflation_radius_and_the_limits():
    """Three random missions with a pole beside the approach: the safety
    task (controller and supervisor) keeps B outside r_I = 0.5 m, and no
    joint leaves its limits."""
    rows = sweep.RunSweep(base(), [sweep.SweepCase(seed, obstacle=True)
                                   for seed in range(3)], jobs=2,
                          progress=False)
    assert [r["status"] for r in rows] == ["ok"] * 3
    for r in rows:
        assert r["min_obstacle_distance"] >= 0.5
        assert r["max_joint_limit_violation"] == 0.0


def test_crashed_run_is_recorded_not_dropped(monkeypatch):
    def explode(*args, **kwargs):
        raise RuntimeError("boom")
    monkeypatch.setattr("uam_drake.mission.diagram.RunMission", explode)
    rows = sweep.RunSweep(base(), [sweep.SweepCase(0)], jobs=1,
                          progress=False)
    assert len(rows) == 1 and rows[0]["status"].startswith("crashed")
    summary = sweep.Summarize(rows)
    assert summary["default"]["crashed"] == 1
    assert summary["default"]["success_rate"] == 0.0


def test_summary_statistics_hand_computed():
    rows = [dict(variant="v", seed=i, status="ok", success=s,
                 time_to_target=t, final_position_error=0.01,
                 final_orientation_error=0.01, min_obstacle_distance=1.0,
                 max_joint_limit_violation=0.0, mission_time=20.0,
                 collisions=c)
            for i, (s, t, c) in enumerate([(True, 10.0, 0), (True, 20.0, 0),
                                           (False, float("nan"), 3)])]
    summary = sweep.Summarize(rows)["v"]
    assert summary["success_rate"] == pytest.approx(2 / 3)
    assert summary["runs_with_collisions"] == 1
    assert summary["collisions"]["mean"] == pytest.approx(1.0)
    assert summary["time_to_target"]["mean"] == pytest.approx(15.0)
    assert summary["time_to_target"]["std"] == pytest.approx(5.0)


def test_sweep_cli_writes_the_table(tmp_path):
    code = main(["sweep", "--runs", "2", "--jobs", "2", "--out",
                 str(tmp_path), "--tasks", "S+G+L"])
    assert code == 0
    rows = (tmp_path / "results.csv").read_text().splitlines()
    assert len(rows) == 3  # header + 2 runs
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["S+G+L"]["runs"] == 2
    assert summary["S+G+L"]["success_rate"] == 1.0
    assert "S+G+L" in (tmp_path / "table.md").read_text()


def test_dask_local_cluster_runs_the_same_missions():
    distributed = pytest.importorskip("distributed")
    # A scheduler and one worker process on 127.0.0.1, free ports.
    cluster = distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True,
        host="127.0.0.1", scheduler_port=0, dashboard_address=None)
    try:
        rows = sweep.RunSweep(base(), [sweep.SweepCase(5)],
                              dask_address=cluster.scheduler_address,
                              progress=False)
    finally:
        cluster.close()
    local = sweep.RunCase(base(), sweep.SweepCase(5))
    assert rows[0]["status"] == "ok" and rows[0]["success"]
    assert rows[0]["time_to_target"] == pytest.approx(local["time_to_target"])


def test_pole_near_segment_stays_on_the_path_clear_of_its_ends():
    rng = np.random.default_rng(1)
    a, b = np.array([0.2, 0.1]), np.array([1.4, 0.1])
    laterals = []
    for _ in range(300):
        p = sweep.pole_near_segment(rng, a, b, 0.3, 0.53)
        along, lateral = p[0] - a[0], p[1] - a[1]
        assert 0.1 * 1.2 - 1e-9 <= along <= 0.9 * 1.2 + 1e-9
        assert abs(lateral) <= 0.3 + 1e-12
        assert np.linalg.norm(p - a) >= 0.53 and np.linalg.norm(p - b) >= 0.53
        laterals.append(lateral)
    laterals = np.array(laterals)
    assert np.min(np.abs(laterals)) < 0.02        # head-on happens
    assert (laterals > 0).any() and (laterals < 0).any()   # both sides
    # Different clearances at the two ends.
    p = sweep.pole_near_segment(rng, a, b, 0.3, 0.53, 0.75)
    assert np.linalg.norm(p - b) >= 0.75
    # 0.8 m: no point within 0.3 m of the line is 0.53 m from both ends.
    with pytest.raises(sweep.NoRoomForPole):
        sweep.pole_near_segment(rng, a, a + [0.8, 0.0], 0.3, 0.53)


def test_servo_obstacle_goes_on_the_servo_path(monkeypatch):
    """The pole of obstacle="servo" on the servo path of the pole-free
    run (here a fixed one instead of a flight)."""
    a, b = np.array([0.0, 0.2]), np.array([1.2, 0.0])
    flown = []

    def fake_segment(scenario):
        flown.append(list(scenario.station.obstacles))
        return a.copy(), b.copy()
    monkeypatch.setattr(sweep, "servo_segment", fake_segment)
    s = sweep.RandomMission(base(), 11, obstacle="servo")
    assert flown == [[]]                        # flown without the pole
    (pole,) = s.station.obstacles
    p = np.array(pole.pose.translation[:2])
    u = (b - a) / np.linalg.norm(b - a)
    lateral = abs(u[0] * (p - a)[1] - u[1] * (p - a)[0])
    assert lateral <= sweep.SERVO_POLE_OFFSET + 1e-12
    clear = (base().controller.safety.inflation_radius
             + sweep.SERVO_POLE_CLEARANCE + sweep.POLE_RADIUS)
    assert np.linalg.norm(p - a) >= clear and np.linalg.norm(p - b) >= clear
    # The mission itself is RandomMission's without a pole.
    plain = sweep.RandomMission(base(), 11)
    assert s.servo.desired_camera_pose == plain.servo.desired_camera_pose
    assert (s.station.initial_base_position
            == plain.station.initial_base_position)
    with pytest.raises(ValueError, match="obstacle must be one of"):
        sweep.RandomMission(base(), 11, obstacle="diagonal")


def test_skipped_and_replaced_seeds_are_not_runs():
    rows = [dict(variant="v", seed=0, status="ok", success=True,
                 time_to_target=10.0, final_position_error=0.01,
                 final_orientation_error=0.01, min_obstacle_distance=0.6,
                 max_joint_limit_violation=0.0, mission_time=20.0,
                 collisions=0),
            dict(variant="v", seed=1, status="ok", success=False,
                 time_to_target=float("nan"), final_position_error=0.2,
                 final_orientation_error=0.01, min_obstacle_distance=0.55,
                 max_joint_limit_violation=0.0, mission_time=30.0,
                 collisions=0),
            dict(variant="v", seed=2, status="skipped: servo path 0.8 m",
                 success=False),
            dict(variant="v", seed=3, status="replaced: servo path 0.7 m",
                 replaced_by=1)]
    summary = sweep.Summarize(rows)["v"]
    assert summary["runs"] == 2 and summary["skipped"] == 1
    assert summary["replaced"] == 1 and summary["replacements"] == [[3, 1]]
    assert summary["crashed"] == 0
    assert summary["success_rate"] == pytest.approx(0.5)
    assert summary["min_obstacle_distance"]["min"] == pytest.approx(0.55)


def test_a_sweep_stops_where_its_metric_is_complete():
    """--stop target ends each mission at convergence (the paper's stop
    rule), hold at the landing after the precision hold, landed flies it
    all: the same seed converges the same way in each, only shorter."""
    from uam_drake.control.mission import LAND, PRECISION
    assert sweep.StopPhase("target") == PRECISION
    assert sweep.StopPhase("hold") == LAND
    assert sweep.StopPhase("landed") is None
    with pytest.raises(ValueError, match="unknown stop"):
        sweep.StopPhase("touchdown")
    base = WithFeatureSource(LoadScenario("default.yaml"), "ground_truth")
    rows = {stop: sweep.RunCase(base, sweep.SweepCase(0, stop=stop))
            for stop in sweep.STOPS}
    for stop, row in rows.items():
        assert row["status"] == "ok" and row["stop"] == stop, row
        assert row["success"], row
    assert rows["target"]["time_to_target"] == \
        rows["landed"]["time_to_target"]
    assert (rows["target"]["mission_time"] < rows["hold"]["mission_time"]
            < rows["landed"]["mission_time"])
    # The hold's metrics need the hold: none when stopped at the target.
    assert np.isnan(rows["target"]["hold_rms_position_error"])
    assert rows["hold"]["hold_rms_position_error"] == \
        rows["landed"]["hold_rms_position_error"]


def test_stop_success_at_the_target_is_the_true_error_there():
    from uam_drake.control.supervisor_config import SuccessCriteria
    criteria = SuccessCriteria(position_tolerance=0.05,
                               orientation_tolerance=0.026)
    summary = dict(success=False, supervisor_success=True, aborted=False,
                   final_position_error=0.03, final_orientation_error=0.01,
                   collisions=0)
    assert sweep.StopSuccess(summary, "target", criteria)
    assert not sweep.StopSuccess(summary, "landed", criteria)
    assert not sweep.StopSuccess(dict(summary, final_position_error=0.06),
                                 "target", criteria)
    assert not sweep.StopSuccess(dict(summary, collisions=1), "target",
                                 criteria)
    assert not sweep.StopSuccess(dict(summary, aborted=True), "target",
                                 criteria)


def test_goals_are_drawn_where_the_detector_sees_the_rig(monkeypatch):
    """Every drawn goal shows the detector at least two whole markers (a
    pose, one face at least) on a render of the rig from it; a seed whose
    first goal showed one marker only (154046) is drawn again, its start
    and waypoint unchanged."""
    from uam_drake.sensors.rig_camera import RigRenderer
    from uam_drake.vision.config import CameraIntrinsics
    from uam_drake.vision.marker_detector import detect_features
    camera = base().camera
    renderer = RigRenderer(CameraIntrinsics(
        focal_length=camera.focal_length, width=camera.width,
        height=camera.height))

    def markers_seen(scenario):
        X_TC = scenario.servo.desired_camera_pose.ToRigidTransform()
        return detect_features(renderer.Render(X_TC)).ids

    for seed in range(154040, 154060):
        assert len(markers_seen(sweep.RandomMission(base(), seed))) >= 2
    drawn = sweep.RandomMission(base(), 154046)
    monkeypatch.setattr(sweep, "GoalIsSeen", lambda *args: True)
    first = sweep.RandomMission(base(), 154046)
    assert len(markers_seen(first)) < 2
    assert first.servo.desired_camera_pose != drawn.servo.desired_camera_pose
    assert first.mission.waypoints == drawn.mission.waypoints
    assert (first.station.initial_base_position
            == drawn.station.initial_base_position)
