"""Closed-loop missions with a pole: head-on on the servo path (the local
minimum of the purely reactive stack: the escape takes the vehicle round),
and the landing beside the rig (stow, return over the take-off point,
descend). Every phase keeps B outside the inflation radius."""

import numpy as np

from uam_drake.analysis import sweep
from uam_drake.control.mission import LAND, LANDED, PHASE_NAMES
from uam_drake.mission.diagram import RunMission
from uam_drake.scenario import LoadScenario, WithFeatureSource


def base():
    return WithFeatureSource(LoadScenario(), "ground_truth")


def check_every_phase_clear(result, radius):
    """B outside r_I in every phase the mission went through (all six)."""
    assert set(np.unique(result.phase)) >= {0, 1, 2, 4, 5}
    for phase in np.unique(result.phase):
        distance = result.obstacle_distance[result.phase == phase].min()
        assert distance >= radius, (PHASE_NAMES[phase], distance)


def test_head_on_pole_on_the_servo_path_is_passed_and_the_servo_converges():
    """A random mission (seed 3, ground truth; its servo path is 1.2 m
    long) with a pole standing exactly on the straight line of B's servo
    path, midway: without the escape the servo stalls there and the rig
    drifts out of view (the issue's local minimum); with it the vehicle
    goes round and converges."""
    scenario = sweep.RandomMission(base(), 3)
    a, b = sweep.servo_segment(scenario)
    assert np.linalg.norm(b - a) > 1.1          # room for the pole
    r_I = scenario.controller.safety.inflation_radius
    # The drawn waypoint lies past the servo's start, near the pole: the
    # approach is sent to where the servo starts instead (the same route
    # there), so no point the mission is sent to is inside r_I.
    scenario.mission.waypoints = [[*map(float, a),
                                   scenario.mission.waypoints[0][2]]]
    scenario.station.obstacles = [sweep._pole(0.5 * (a + b))]
    result = RunMission(scenario)
    summary = result.summary()
    assert summary["success"], summary
    assert summary["collisions"] == 0
    assert summary["max_joint_limit_violation"] == 0.0
    check_every_phase_clear(result, r_I)
    # It did meet the pole: the safety task came within its band.
    assert summary["min_obstacle_distance"] < r_I + 0.15
    # Without the escape (and the approach brake), the same mission fails.
    stalled = sweep.RandomMission(base(), 3)
    stalled.mission.waypoints = scenario.mission.waypoints
    stalled.station.obstacles = list(scenario.station.obstacles)
    stalled.controller.safety.escape_gain = 0.0
    assert not RunMission(stalled).summary()["success"]


def test_landing_beside_the_rig_ends_clear_of_it():
    """The issue's case: RandomMission seed 70153 with the approach pole
    converged 0.34 m in front of the rig and, landing in place with the arm
    out, struck it and slid 0.3 m. Now the arm is stowed, the vehicle flies
    back over its take-off point and lands there: no contact, r_I kept in
    every phase."""
    scenario = sweep.RandomMission(base(), 70153, obstacle="approach")
    result = RunMission(scenario)
    summary = result.summary()
    assert summary["success"] and summary["collisions"] == 0, summary
    assert result.phase[-1] == LANDED
    check_every_phase_clear(result, scenario.controller.safety.inflation_radius)
    p_start = np.asarray(scenario.station.initial_base_position[:2])
    p_end = result.state[-1, 4:6]
    assert np.linalg.norm(p_end - p_start) < 0.06
    rig = np.asarray(scenario.station.target_pose.translation[:2])
    assert np.linalg.norm(p_end - rig) > 1.0
    # The arm was back at its take-off pose before the descent began.
    landing = np.flatnonzero(result.phase == LAND)
    q0 = result.state[0, 7:13]
    assert np.max(np.abs(result.state[landing[-1], 7:13] - q0)) < 0.03
