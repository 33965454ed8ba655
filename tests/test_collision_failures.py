"""Collisions are failures: whole missions that strike something."""

from uam_drake.analysis.fig3 import (
    Fig3Base, Fig3Mission, Fig3Path, MiddleOfPath, PaperObstacle)
from uam_drake.mission.diagram import RunMission
from uam_drake.scenario import LoadScenario, WithFeatureSource


def test_flying_through_the_rig_counts_a_collision_and_fails():
    scenario = WithFeatureSource(LoadScenario(), "ground_truth")
    # Take off beside the rig and approach through it, low (the servo
    # never starts: the route must be flown to its end).
    scenario.station.initial_base_position = [1.0, 0.0, 0.0]
    scenario.mission.takeoff_altitude = 0.1
    scenario.mission.in_view_frames = 100000
    scenario.mission.lost_timeout = 0.5
    scenario.mission.waypoints = [[2.2, 0.0, 0.35]]
    scenario.mission.waypoint_yaw_deg = [0.0]
    # Both points lie outside the rig, under the default lowest height of
    # B (the route between them is what strikes the rig).
    scenario.mission.flight_volume.min_height = 0.3
    summary = RunMission(scenario, duration=15.0).summary()
    assert summary["collisions"] >= 1
    assert any("target_rig" in e["a"] + e["b"]
               for e in summary["collision_events"])
    assert not summary["success"]


def test_a_converged_servo_that_struck_an_obstacle_fails():
    # The paper's Fig. 3 obstacle at B's height: under the left rotor disc,
    # which strikes it as the vehicle descends; the servo still converges.
    base = Fig3Base()
    path = Fig3Path(base)
    t_mid, p_mid, yaw = MiddleOfPath(RunMission(Fig3Mission(base, path)),
                                     path)
    scenario = Fig3Mission(base, path)
    scenario.station.obstacles = [PaperObstacle(t_mid, p_mid, yaw, 0.0)]
    summary = RunMission(scenario).summary()
    assert summary["supervisor_success"]
    assert summary["final_position_error"] < 0.05
    assert any("obstacle_0" in e["a"] + e["b"] and e["time"] >= t_mid
               for e in summary["collision_events"])
    assert not summary["success"]
