"""Scheduled obstacles (uam_drake.plant.obstacle_schedule): appear and
disappear times, a piecewise-linear pose schedule, what the obstacle
sensor reports and what is physically there."""

import numpy as np
import pytest

from uam_drake.analysis.station_response import StationSimulator
from uam_drake.geometry import Pose
from uam_drake.plant.config import ObstacleConfig, ObstacleKeyframe
from uam_drake.plant.obstacle_schedule import (
    desired_state, obstacle_active, scheduled_translation)
from uam_drake.plant.station import MakeUamStation
from uam_drake.scenario import LoadScenario, ScenarioError


def _path_obstacle():
    return ObstacleConfig(shape="sphere", size=[0.1], path=[
        ObstacleKeyframe(1.0, [0.0, 0.0, 1.0]),
        ObstacleKeyframe(3.0, [2.0, 0.0, 1.0]),
        ObstacleKeyframe(4.0, [2.0, 1.0, 1.0])])


@pytest.mark.parametrize("t, p, v", [
    (0.0, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]),    # held before the first
    (2.0, [1.0, 0.0, 1.0], [1.0, 0.0, 0.0]),    # half of 2 m in 2 s
    (3.5, [2.0, 0.5, 1.0], [0.0, 1.0, 0.0]),    # half of 1 m in 1 s
    (5.0, [2.0, 1.0, 1.0], [0.0, 0.0, 0.0]),    # held after the last
])
def test_pose_schedule_interpolation_hand_computed(t, p, v):
    position, velocity = scheduled_translation(_path_obstacle(), t)
    np.testing.assert_allclose(position, p)
    np.testing.assert_allclose(velocity, v)


def test_appear_disappear_interval_and_parking():
    obstacle = ObstacleConfig(shape="sphere", size=[0.1], pose=Pose(
        translation=[0.5, 1.0, 1.2]), appear_time=1.0, disappear_time=2.0)
    assert obstacle.scheduled() and ObstacleConfig().scheduled() is False
    assert not obstacle_active(obstacle, 0.999)
    assert obstacle_active(obstacle, 1.0) and obstacle_active(obstacle, 1.99)
    assert not obstacle_active(obstacle, 2.0)
    np.testing.assert_allclose(desired_state(obstacle, 1.5),
                               [0.5, 1.0, 1.2, 0, 0, 0])
    # Parked under its place, its top 0.1 m under the ground: z = -0.2.
    np.testing.assert_allclose(desired_state(obstacle, 0.5),
                               [0.5, 1.0, -0.2, 0, 0, 0])
    never = ObstacleConfig(appear_time=1.0)
    assert never.interval() == (1.0, float("inf"))


def _station(obstacles_yaml, position=(0.0, 0.0, 1.0)):
    text = f"""
station:
  start: hovering
  render_camera: false
  initial_base_position: {list(position)}
  obstacles:
{obstacles_yaml}
"""
    station = MakeUamStation(LoadScenario(text=text))
    simulator, context = StationSimulator(station)
    simulator.Initialize()
    return station, simulator, context


def test_obstacle_is_absent_before_its_time_and_present_after():
    station, simulator, context = _station(
        "    - {shape: sphere, size: [0.1], pose: {translation: [0, 1, 1]},"
        " appear_time: 1.0, disappear_time: 2.0}")
    port = station.GetOutputPort("obstacle_vectors")
    plant = station.parts.plant
    (_, instance, _), = station.parts.scheduled_obstacles
    seen = {}
    for t in (0.9, 1.1, 1.9, 2.1):
        simulator.AdvanceTo(t)
        seen[t] = (port.Eval(context).copy(), plant.GetPositions(
            plant.GetMyContextFromRoot(context), instance).copy())
    # Before: "none" (5 m along x_B), the body parked under the ground.
    np.testing.assert_allclose(seen[0.9][0], [5.0, 0.0, 0.0])
    np.testing.assert_allclose(seen[0.9][1], [0.0, 1.0, -0.2], atol=1e-3)
    # After: the sphere's nearest point 0.9 m along +y_B (B level, yaw 0).
    for t in (1.1, 1.9):
        np.testing.assert_allclose(seen[t][0], [0.0, 0.9, 0.0], atol=3e-3)
        np.testing.assert_allclose(seen[t][1], [0.0, 1.0, 1.0], atol=3e-3)
    # Gone again.
    np.testing.assert_allclose(seen[2.1][0], [5.0, 0.0, 0.0])
    assert seen[2.1][1][2] < 0.0


def test_moving_obstacle_follows_its_path_and_strikes_the_uam():
    # A pole sweeping along y through the hovering UAM at 0.5 m/s.
    station, simulator, context = _station(
        "    - {shape: cylinder, size: [0.03, 1.0], path: ["
        "{time: 0.0, translation: [0.0, -1.0, 1.0]}, "
        "{time: 4.0, translation: [0.0, 1.0, 1.0]}]}")
    plant = station.parts.plant
    (_, instance, _), = station.parts.scheduled_obstacles
    monitor = station.contact_monitor
    simulator.AdvanceTo(1.0)
    q = plant.GetPositions(plant.GetMyContextFromRoot(context), instance)
    # On the path: (0, -1 + 0.5 t, 1), within one plant step (1 mm).
    np.testing.assert_allclose(q, [0.0, -0.5, 1.0], atol=2e-3)
    assert monitor.Events(monitor.GetMyContextFromRoot(context)) == []
    simulator.AdvanceTo(3.0)
    events = monitor.Events(monitor.GetMyContextFromRoot(context))
    assert events and all("obstacle_0" in a + b for _, a, b, _ in events)


@pytest.mark.parametrize("entry, key", [
    ("{appear_time: -1.0}", "station.obstacles[0].appear_time"),
    ("{appear_time: 2.0, disappear_time: 1.0}",
     "station.obstacles[0].disappear_time"),
    ("{path: [{time: 1.0, translation: [0, 0, 1]}, "
     "{time: 1.0, translation: [1, 0, 1]}]}",
     r"station.obstacles[0].path[1].time"),
    ("{path: [{time: 0.0, translation: [0, 1]}]}",
     "station.obstacles[0].path[0].translation"),
    ("{path: [{time: -0.5, translation: [0, 0, 1]}]}",
     "station.obstacles[0].path[0].time"),
])
def test_bad_schedules_fail_at_load_naming_the_key(entry, key):
    pattern = key.replace(".", r"\.").replace("[", r"\[").replace("]", r"\]")
    with pytest.raises(ScenarioError, match=pattern):
        LoadScenario(text=f"station: {{obstacles: [{entry}]}}")


def test_static_obstacles_stay_welded_to_the_world():
    station = MakeUamStation(LoadScenario(text=(
        "station: {render_camera: false, obstacles: "
        "[{shape: sphere, size: [0.1], pose: {translation: [0, 1, 1]}}]}")))
    assert station.parts.scheduled_obstacles == []
    assert station.parts.plant.num_model_instances() == 4  # world, default,
    # uam, rig
