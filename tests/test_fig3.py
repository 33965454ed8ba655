"""The paper's Fig. 3 (uam_drake/analysis/fig3.py): an obstacle appearing
0.2 m to the left of the vehicle in the middle of its servo, and the
head-on pole."""

import numpy as np

from uam_drake.analysis.fig3 import (
    BlockedShares, Fig3Base, Fig3Mission, Fig3Path, HeadOnObstacle,
    MiddleOfPath, PaperObstacle)
from uam_drake.control.task_priority import UnpackDiagnostics
from uam_drake.mission.diagram import RunMission


def test_paper_case_blocks_body_y_and_converges():
    base = Fig3Base()
    path = Fig3Path(base)
    baseline = RunMission(Fig3Mission(base, path))
    t_mid, p_mid, yaw = MiddleOfPath(baseline, path)
    scenario = Fig3Mission(base, path)
    # Centre 6 cm below B (at B's height it sits under the left rotor).
    scenario.station.obstacles = [PaperObstacle(t_mid, p_mid, yaw, -0.06)]
    result = RunMission(scenario)
    summary = result.summary()
    # Absent before its time, then inside the inflation radius.
    before = result.time < t_mid - 1e-9
    assert np.all(result.obstacle_distance[before] >= 4.99)
    after = result.obstacle_distance < 4.99
    assert 0.19 < result.obstacle_distance[after].min() < 0.25
    # The servo completes despite it, and nothing touched it.
    assert summary["supervisor_success"], summary
    assert summary["final_position_error"] < 0.05
    assert not any("obstacle" in e["a"] + e["b"]
                   for e in summary["collision_events"])
    # The activation blocks one DoF (the direction H d_o), which when the
    # task is first fully active is body y: u_y² ≥ 0.9.
    activation = np.array([UnpackDiagnostics(d)["safety_activation"]
                           for d in result.diagnostics])
    full = np.flatnonzero(activation >= 0.999)
    assert full.size and result.time[full[0]] >= t_mid
    shares = BlockedShares(result, scenario.controller.safety.axis_threshold,
                           "direction")
    first = shares[full[0]]
    assert first[1] >= 0.9 and first[0] <= 0.1 and first[2] <= 0.1
    nullity = {lv["nullity"] for d in result.diagnostics[full]
               for lv in UnpackDiagnostics(d)["levels"] if lv["task"] == "I"}
    assert nullity == {9}


def test_head_on_case_converges_outside_the_inflation_radius():
    base = Fig3Base()
    path = Fig3Path(base)
    scenario = Fig3Mission(base, path)
    scenario.station.obstacles = [HeadOnObstacle(path)]
    summary = RunMission(scenario).summary()
    assert summary["success"], summary
    assert summary["min_obstacle_distance"] >= 0.5
    assert summary["collisions"] == 0
    assert summary["max_joint_limit_violation"] < 0.02
