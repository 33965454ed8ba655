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
