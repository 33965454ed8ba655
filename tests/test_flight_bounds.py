"""Bad scenarios are refused before flight: every point the mission is
sent to, checked against the ground, the flight volume, the rig and the
static obstacles (uam_drake.flight_bounds); and random one-value
mutations of default.yaml refused in one line naming the key."""

import math

import numpy as np
import pytest
import yaml
from pydrake.geometry import Box, Cylinder, Sphere
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from uam_drake.analysis.sweep import RandomMission
from uam_drake.errors import ScenarioError
from uam_drake.flight_bounds import (
    FlightBox, GoalPoses, MissionPoints, RigBox, ShapeSignedDistance)
from uam_drake.geometry import Pose
from uam_drake.plant.config import ObstacleConfig
from uam_drake.scenario import (
    LoadScenario, ScenarioData, ScenarioDirectory, ValidateScenario)

DEFAULT_TEXT = (ScenarioDirectory() / "default.yaml").read_text()


def _with(text: str, path: str, value) -> str:
    """``text`` (a scenario) with the key ``path`` (dots; list indices as
    integers) set to ``value``; sections the text leaves out are taken
    from the defaults."""
    data = yaml.safe_load(text)
    full = ScenarioData(LoadScenario())
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]
    node, defaults = data, full
    for key in keys[:-1]:
        if isinstance(node, dict) and key not in node:
            node[key] = yaml.safe_load(yaml.safe_dump(defaults[key]))
        node, defaults = node[key], defaults[key]
    node[keys[-1]] = value
    return yaml.safe_dump(data)


def _refused(text: str) -> str:
    with pytest.raises(ScenarioError) as info:
        LoadScenario(text=text)
    message = str(info.value)
    assert "\n" not in message
    return message


# ----------------------------------------------------------------------------
# The distances against Drake's SceneGraph.

def test_signed_distances_match_scene_graph():
    shapes = [("box", [0.3, 0.5, 0.2], Box(0.3, 0.5, 0.2)),
              ("sphere", [0.25], Sphere(0.25)),
              ("cylinder", [0.1, 0.8], Cylinder(0.1, 0.8))]
    rng = np.random.default_rng(7)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    poses = []
    for i, (_, _, shape) in enumerate(shapes):
        X = RigidTransform(RollPitchYaw(*rng.uniform(-1, 1, 3)),
                           rng.uniform(-1, 1, 3))
        poses.append(X)
        plant.RegisterCollisionGeometry(plant.world_body(), X, shape,
                                        f"g{i}", _friction())
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    ids = {inspector.GetName(g): g for g in inspector.GetAllGeometryIds()}
    checked = 0
    for i, (kind, size, _) in enumerate(shapes):
        (mine,) = [g for name, g in ids.items() if name.endswith(f"g{i}")]
        for spread in (0.6, 0.15):          # outside and inside
            for p in poses[i].translation() + rng.uniform(
                    -spread, spread, (30, 3)):
                ours = ShapeSignedDistance(p, kind, size, poses[i])
                (theirs,) = [d.distance for d in
                             query.ComputeSignedDistanceToPoint(p, 10.0)
                             if d.id_G == mine]
                assert ours == pytest.approx(theirs, abs=1e-9)
                checked += ours < 0
    assert checked > 20            # points inside too


def _friction():
    from pydrake.multibody.plant import CoulombFriction
    return CoulombFriction(0.5, 0.5)


def test_rig_box_is_the_cube_the_rig_points_lie_on():
    from uam_drake.vision.target import RigPoints
    X_WT = LoadScenario().station.target_pose.ToRigidTransform()
    X_WR, size = RigBox(X_WT)
    corners = X_WT.multiply(RigPoints().T).T
    distances = [ShapeSignedDistance(p, "box", size, X_WR) for p in corners]
    assert max(abs(d) for d in distances) < 2e-3   # markers on the faces


def test_the_goal_base_pose_is_the_hover_the_default_pose_was_made_from():
    # default.yaml's desired pose: reached from a level hover with the
    # arm at mid-range, 0.6 m from the rig's centre along the optical axis
    # (the plant's own BasePoseLookingAt).
    from uam_drake.assembly.station import MakeUamStation
    from uam_drake.plant.uam_plant import BasePoseLookingAt
    scenario = LoadScenario()
    scenario.station.render_camera = False
    parts = MakeUamStation(scenario).parts
    expected = BasePoseLookingAt(
        parts, parts.X_WT.multiply([0.0, 0.0, 0.15]), 0.6)
    _, X_WB = GoalPoses(scenario)
    np.testing.assert_allclose(X_WB.translation(), expected.translation(),
                               atol=2e-3)


# ----------------------------------------------------------------------------
# Each point, each check.

@pytest.mark.parametrize("z", [-0.5, -1e9])
def test_the_issues_waypoint_under_the_ground_is_refused(z):
    message = _refused(_with(DEFAULT_TEXT, "mission.waypoints",
                             [[0.91, -0.051, z]]))
    assert message.startswith("'mission.waypoints[0]'")
    assert "min_height" in message


def test_shipped_scenarios_and_random_missions_pass():
    from uam_drake.scenario import ShippedScenarios
    for path in ShippedScenarios():
        LoadScenario(path)
    base = LoadScenario()
    base.vision.feature_source = "ground_truth"
    for seed in range(300):
        for obstacle in ("none", "approach"):
            ValidateScenario(RandomMission(base, seed, obstacle=obstacle))


def test_each_mission_point_is_checked_against_the_ground():
    base = LoadScenario()
    min_height = base.mission.flight_volume.min_height
    # B at min_height passes, a millimetre under it does not.
    ok = _with(DEFAULT_TEXT, "mission.waypoints",
               [[0.91, -0.051, min_height + 1e-3]])
    LoadScenario(text=ok)
    low = _with(DEFAULT_TEXT, "mission.waypoints",
                [[0.91, -0.051, min_height - 1e-3]])
    assert "'mission.waypoints[0]'" in _refused(low)
    # The take-off point: from the landed start's 0.21 m.
    text = _with(DEFAULT_TEXT, "mission.takeoff_altitude",
                 min_height - 0.21 - 1e-3)
    assert _refused(text).startswith("'mission.takeoff_altitude'")
    # A hovering start under min_height; a landed one is exempt.
    hover = _with(_with(DEFAULT_TEXT, "station.start", "hovering"),
                  "station.initial_base_position", [0.0, 0.0, 0.2])
    assert _refused(hover).startswith("'station.initial_base_position'")


def test_the_flight_volume_bounds_every_point():
    base = LoadScenario()
    lower, upper = FlightBox(base)
    rig = np.asarray(base.station.target_pose.translation[:2])
    np.testing.assert_allclose(lower, [*(rig - 5.0), 0.0])
    np.testing.assert_allclose(upper, [*(rig + 5.0), 3.0])
    for key, value in [("mission.takeoff_altitude", 1e9),
                       ("mission.waypoints", [[0.91, 1e12, 1.0]]),
                       ("station.initial_base_position", [-1e12, 0.0, 0.0]),
                       ("station.target_pose.translation", [1e12, 0.0, 0.0])]:
        message = _refused(_with(DEFAULT_TEXT, key, value))
        assert "mission.flight_volume" in message, message
        assert message.startswith(f"'{key.split('.translation')[0]}") or (
            # a rig moved away leaves the start outside its box
            message.startswith("'station.initial_base_position'"))
    # A box given by hand: the default waypoint (y = −0.051) outside it.
    text = _with(_with(DEFAULT_TEXT, "mission.flight_volume.lower",
                       [-1.0, 0.0, 0.0]),
                 "mission.flight_volume.upper", [3.0, 1.0, 3.0])
    assert _refused(text).startswith("'mission.waypoints[0]'")
    assert "'mission.flight_volume.upper'" in _refused(
        _with(DEFAULT_TEXT, "mission.flight_volume.lower", [0.0, 0.0, 0.0]))


def test_points_near_the_rig_are_refused():
    # The camera's goal inside the rig; B's goal too near it.
    inside = _with(DEFAULT_TEXT, "servo.desired_camera_pose",
                   {"translation": [0.0, 0.0, 0.15],
                    "rpy_deg": [180.0, 0.0, 0.0]})
    message = _refused(inside)
    assert message.startswith("'servo.desired_camera_pose'")
    assert "inside the target rig" in message
    # A waypoint 0.2 m over the cube's top (B's discs reach 0.34 m).
    above = _with(DEFAULT_TEXT, "mission.waypoints", [[1.6, 0.0, 0.5]])
    assert "rig_clearance" in _refused(above)


def _pole_at(x, y, **kw):
    return ObstacleConfig(shape="cylinder", size=[0.05, 3.0],
                          pose=Pose(translation=[x, y, 1.5]), **kw)


def test_points_inside_an_obstacles_inflation_radius_are_refused():
    scenario = LoadScenario()
    r_I = scenario.controller.safety.inflation_radius
    tolerance = scenario.mission.waypoint_tolerance
    x, y, z = scenario.mission.waypoints[0]
    # The waypoint counts as reached within its tolerance: a ball over it
    # whose surface is r_I − tolerance away leaves it reachable, a little
    # nearer does not.
    for gap, refused in [(r_I - tolerance + 1e-3, False),
                         (r_I - tolerance - 1e-3, True)]:
        scenario.station.obstacles = [ObstacleConfig(
            shape="sphere", size=[0.1],
            pose=Pose(translation=[x, y, z + gap + 0.1]))]
        if refused:
            with pytest.raises(ScenarioError,
                               match=r"^'mission.waypoints\[0\]'.*obstacles"
                                     r"\[0\].*inflation_radius"):
                ValidateScenario(scenario)
        else:
            ValidateScenario(scenario)
    # The goal's base pose: r_I itself.
    _, X_WB = GoalPoses(scenario)
    gx, gy, _ = X_WB.translation()
    scenario.station.obstacles = [_pole_at(gx, gy - 0.05 - r_I + 1e-3)]
    with pytest.raises(ScenarioError, match="^'servo.desired_camera_pose'"):
        ValidateScenario(scenario)
    # A scheduled obstacle is the safety task's in flight: not checked.
    scenario.station.obstacles = [_pole_at(x, y, appear_time=30.0)]
    ValidateScenario(scenario)


def test_mission_points_are_the_ones_the_supervisor_flies_to():
    from uam_drake.control.supervisor import (
        APPROACH, TAKEOFF, MissionState, phase_target)
    from uam_drake.model import LANDED_HEIGHT
    scenario = LoadScenario()
    points = {p.what: p.p_W for p in MissionPoints(scenario)}
    state = MissionState(phase=TAKEOFF, start_x=0.0, start_y=0.0,
                         start_z=LANDED_HEIGHT)
    np.testing.assert_allclose(
        points["the take-off point"],
        phase_target(state, None, scenario.mission))
    state = MissionState(phase=APPROACH, start_z=LANDED_HEIGHT)
    np.testing.assert_allclose(points["waypoint 0"],
                               phase_target(state, None, scenario.mission))


# ----------------------------------------------------------------------------
# Random one-value mutations of default.yaml.

def _leaves(node, path=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaves(value, path + (key,))
    elif isinstance(node, list) and node and not isinstance(node[0], dict):
        yield path
        for i, value in enumerate(node):
            yield from _leaves(value, path + (i,))
    else:
        yield path


MUTATIONS = ["not a number", math.nan, math.inf, -math.inf, 1e12, -1e12,
             None, [], ""]


def test_random_one_value_mutations_are_refused_naming_the_key():
    """300 mutations (a leaf of the whole default scenario, a bad value):
    refused in one line naming the key (the mutated key's section at
    least: a moved rig is refused as the start it leaves outside the
    flight volume, or as the goal it takes below the flight volume's
    floor), never another exception; one of the accepted ones,
    flown on ground truth for 15 s, keep safe (finite commands, no
    contact, B off the ground and outside r_I)."""
    from uam_drake.mission.diagram import RunMission
    from uam_drake.model import LANDED_HEIGHT
    from uam_drake.scenario import WithFeatureSource
    leaves = list(_leaves(ScenarioData(LoadScenario())))
    rng = np.random.default_rng(30)
    refused, accepted = 0, []
    for _ in range(300):
        path = leaves[rng.integers(len(leaves))]
        value = MUTATIONS[rng.integers(len(MUTATIONS))]
        key = ".".join(str(p) for p in path)
        try:
            scenario = LoadScenario(text=_with(DEFAULT_TEXT, key, value))
        except ScenarioError as e:
            message = str(e)
            assert "\n" not in message, (key, value, message)
            section = str(path[0])
            assert message.startswith(f"'{section}") or (
                message.startswith(("'station.initial_base_position'",
                                    "'servo.desired_camera_pose'"))
                and key.startswith("station.target_pose")) or (
                message.startswith("line ")), (key, value, message)
            refused += 1
            continue
        accepted.append((key, value, scenario))
    assert refused > 200 and accepted
    for k in rng.choice(len(accepted), size=1):
        key, value, scenario = accepted[k]
        scenario = WithFeatureSource(scenario, "ground_truth")
        result = RunMission(scenario, duration=15.0)
        commands = np.hstack([result.base_command, result.arm_command])
        assert np.isfinite(commands).all(), key
        assert result.summary()["collisions"] == 0, key
        assert result.state[:, 6].min() > LANDED_HEIGHT - 0.02, key
        assert result.obstacle_distance.min() >= (
            scenario.controller.safety.inflation_radius), key
