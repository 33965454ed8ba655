"""Monte Carlo over missions: seeded random initial conditions and desired
poses (and, for a windy base scenario, the wind's direction and optionally
its speed; with ``lens="random"`` the true camera's principal point and
distortion), run on a local process pool or on a Dask distributed cluster.

A run that fails or crashes is recorded as such (``status``), never
dropped.

**N runs are N missions flown.** A seed whose drawn obstacle has no room
(``obstacle="servo"``: a servo path too short for the pole,
:class:`NoRoomForPole`) hosts no mission: it is recorded in
``replaced.csv`` (status ``replaced: <why>``, ``replaced_by`` the seed that
took its place), reported on stderr, counted in the summary's
``replaced``, never as a run, and replaced by a further draw. The draws
continue past the variant's seeds in order (for the CLI: FIRST_SEED +
RUNS, FIRST_SEED + RUNS + 1, …), one per seed without room, so the
seeds flown are the first RUNS seeds from FIRST_SEED that host a
mission, whatever order the runs finish in. The pairing is deterministic
too: the seeds without room, in increasing order, are replaced by the
further draws in increasing order (a further draw without room is itself
replaced by a later one; the flown row's ``replaces`` names the seed whose
place it took). Whether a seed has room depends on the base scenario and
the seed only (the pole-free flight that finds the servo path is flown on
the base scenario with the seed's draws and drawn lens, before the
variant's patch), so every variant of a sweep flies the same seeds and
replaces a seed the same way. At most 10 further draws per run of a
variant (``max_draws``); beyond that a seed without room stays
``skipped`` (reported, not a run).

**Resumable.** With a ``folder``, :func:`RunSweep` journals the sweep
there as it goes (:mod:`uam_drake.analysis.sweep_store`: ``sweep.json``,
then ``results.csv`` and ``replaced.csv`` appended and flushed row by row
as each run finishes), and ``resume=True`` continues a killed sweep from
that journal: the finished runs are kept, a torn last line is dropped,
only what is missing is run (the runs in flight at the kill are run
again), on the process pool or on Dask alike; a sweep.json of other
arguments or another scenario is refused. :func:`WriteSweep` then writes
the CSVs whole, sorted by variant and seed, with summary.json and
table.md, so the result is an uninterrupted sweep's.
"""

import copy
import dataclasses
import logging
import multiprocessing
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from tqdm import tqdm

from uam_drake.errors import ScenarioError
from uam_drake.geometry import Pose
from uam_drake.logfile import JsonText
from uam_drake.scenario import Scenario, ValidateScenario

_log = logging.getLogger(__name__)

# Summary fields aggregated in the table.
METRICS = ("time_to_target", "final_position_error",
           "final_orientation_error", "min_obstacle_distance",
           "max_joint_limit_violation", "mission_time", "collisions",
           "hold_rms_position_error", "hold_rms_orientation_error",
           "hold_max_position_error", "wind_speed_mean")
# ... and, when the sweep draws the lens, the intrinsics' errors.
LENS_METRICS = ("principal_point_error", "k1_error",
                "focal_length_error_fraction")


@dataclass
class SweepCase:
    """One run: a seed and a variant (a patch of the scenario)."""

    seed: int
    variant: str = "default"
    patch: dict = field(default_factory=dict)
    # RandomMission's pole: "none", "approach" (beside the approach
    # route) or "servo" (on or near B's servo path).
    obstacle: str = "none"
    # Draw the mean wind's speed too (RandomWind), not only its direction.
    wind_speed: bool = False
    # The true lens: "scenario" (the base scenario's camera) or "random"
    # (RandomLens: a principal point and distortion drawn per seed).
    lens: str = "scenario"
    # Where each mission stops (STOPS): "landed" (the whole mission),
    # "hold" (at the landing, after the precision hold) or "target" (at
    # convergence: the paper's stop rule).
    stop: str = "landed"

    # What a kind of case draws and records (uam_drake.analysis.campaign's
    # CampaignCase draws more).
    def Draw(self, base: Scenario) -> Scenario:
        """The scenario this case flies (DrawScenario)."""
        return DrawScenario(base, self)

    def DrawColumns(self, base: Scenario, scenario: Scenario) -> dict:
        """Row entries that record the case's draws (none here)."""
        return {}

    def OutcomeColumns(self, result, scenario, summary, success) -> dict:
        """Row entries from the flown mission (none here)."""
        return {}

    def Columns(self) -> tuple:
        """The columns of DrawColumns and OutcomeColumns."""
        return ()


def ApplyPatch(scenario: Scenario, patch: dict) -> Scenario:
    """A copy of ``scenario`` with nested attributes set from
    {"section": {"key": value}} (dicts of dicts descend). A key the
    configuration does not have is a ScenarioError naming it (a typo would
    otherwise add a stray attribute and run the unpatched mission); the
    values are checked by :func:`CheckCases` or when the mission is built."""
    scenario = copy.deepcopy(scenario)

    def apply(node, values, path):
        for key, value in values.items():
            name = f"{path}.{key}" if path else str(key)
            if not (dataclasses.is_dataclass(node) and key in {
                    f.name for f in dataclasses.fields(node)}):
                raise ScenarioError(f"'{name}': no such key in the scenario")
            if isinstance(value, dict):
                apply(getattr(node, key), value, name)
            else:
                setattr(node, key, value)
    apply(scenario, patch, "")
    return scenario


def CheckCases(base: Scenario, cases) -> None:
    """Raises ScenarioError, naming the variant and the key, when a case's
    patch names a key the scenario does not have or a value it refuses, so
    a bad variant stops the sweep before any mission runs."""
    checked = set()
    for case in cases:
        key = (case.variant, repr(case.patch))
        if key in checked:
            continue
        checked.add(key)
        try:
            ValidateScenario(ApplyPatch(base, case.patch))
        except ScenarioError as e:
            raise ScenarioError(f"variant '{case.variant}': {e}") from None


def _camera_in_body(scenario: Scenario) -> RigidTransform:
    """X_BC with the arm at its initial configuration (cached per model)."""
    from uam_drake.assembly.station import MakeUamStation
    probe = copy.deepcopy(scenario)
    probe.station.render_camera = False
    station = MakeUamStation(probe)
    plant = station.parts.plant
    context = plant.CreateDefaultContext()
    return plant.CalcRelativeTransform(
        context, plant.GetFrameByName("base_link", station.parts.uam),
        plant.GetFrameByName("camera_link", station.parts.uam))


_X_BC_CACHE = {}


OBSTACLE_KINDS = ("none", "approach", "servo")
# The sweep's pole: a vertical cylinder [m].
POLE_RADIUS = 0.03
POLE_HEIGHT = 3.0
# "servo": the largest lateral offset of the pole's axis from B's servo
# line [m].
SERVO_POLE_OFFSET = 0.3
# ... and its surface at least r_I + this [m] from B at the servo's start
# and end (never inside r_I there, with room for the safety task's
# engagement margin near a goal; controller.safety.goal_band_margin).
SERVO_POLE_CLEARANCE = 0.05


class NoRoomForPole(ValueError):
    """The servo path is too short for a pole on or near it that keeps r_I
    from both of its ends."""


def _obstacle_kind(obstacle) -> str:
    """``obstacle`` as one of OBSTACLE_KINDS (True = "approach", False =
    "none", the booleans of the earlier API)."""
    if obstacle is True:
        return "approach"
    if obstacle is False or obstacle is None:
        return "none"
    if obstacle not in OBSTACLE_KINDS:
        raise ValueError(f"obstacle must be one of {OBSTACLE_KINDS}, got "
                         f"{obstacle!r}")
    return obstacle


def _pole(p_xy):
    from uam_drake.plant.config import ObstacleConfig
    return ObstacleConfig(shape="cylinder", size=[POLE_RADIUS, POLE_HEIGHT],
                          pose=Pose(translation=[float(p_xy[0]),
                                                 float(p_xy[1]),
                                                 0.5 * POLE_HEIGHT]))


def RandomMission(base: Scenario, seed: int, obstacle="none"
                  ) -> Scenario:
    """A seeded random mission around ``base``: the start moved by up to
    ±0.3 m and ±15° of heading, the approach waypoint by ±0.15 m, and a
    desired camera pose 0.5–0.7 m from the rig along the optical axis of a
    level hover with the arm at mid-range, shifted by up to ±0.05 m and
    yawed by up to ±10° about the vertical through the aim point; a goal
    from which the estimator could not see the target (:func:`GoalIsSeen`:
    fewer than two of the rig's markers whole in the image and turned
    toward the camera) is drawn again from a stream of its own.

    ``obstacle`` (OBSTACLE_KINDS; True means "approach"):

    - "approach": a vertical pole (3 cm radius) stands beside the route
      from the start to the waypoint, 0.45–0.75 m from it (inside the
      safety task's engagement band r_I + m for the default 0.5 + 0.15 m,
      so the approach is deflected), and at least r_I + m from the start,
      the waypoint and the goal's base position.
    - "servo": the mission is flown once without the pole to find B's
      servo path (B where the servo starts and where it ends), and the
      pole goes on or near that straight line (:func:`pole_near_segment`:
      its axis 0–0.3 m beside it, head-on included), its surface at least
      r_I + 0.05 m from B at the servo's start and end and r_I from the
      start, the waypoint and the goal's base position. A path too short
      for that (under about 0.9 m: the servo started late) raises NoRoomForPole
      (the sweep records the seed as skipped). Drawing it costs one
      mission run."""
    kind = _obstacle_kind(obstacle)
    scenario = copy.deepcopy(base)
    scenario.seed = int(seed)
    rng = np.random.default_rng([int(seed), 0x5EEF])
    key = (base.station.uam_model, tuple(base.station.initial_arm_position_deg))
    if key not in _X_BC_CACHE:
        _X_BC_CACHE[key] = _camera_in_body(base)
    X_BC = _X_BC_CACHE[key]
    X_WT = base.station.target_pose.ToRigidTransform()
    aim = X_WT.multiply([0.0, 0.0, 0.15])
    axis_B = X_BC.rotation().matrix()[:, 2]
    yaw0 = -np.arctan2(axis_B[1], axis_B[0])

    def looking(distance, yaw_offset, shift):
        R = RollPitchYaw(0.0, 0.0, yaw0 + yaw_offset).ToRotationMatrix()
        p_WC = aim + shift - distance * (R.matrix() @ axis_B)
        X_WB = RigidTransform(R, p_WC - R.matrix() @ X_BC.translation())
        return X_WB, X_WB.multiply(X_BC)

    def goal(r):
        return looking(r.uniform(0.5, 0.7), np.deg2rad(r.uniform(-10, 10)),
                       r.uniform(-0.05, 0.05, 3))

    X_WB_goal, X_WCd = goal(rng)
    # A goal no estimator can see from is drawn again, from a stream of
    # its own (the other draws keep theirs).
    redraw = np.random.default_rng([int(seed), _GOAL_STREAM])
    for _ in range(GOAL_TRIES):
        if GoalIsSeen(base, X_WT.inverse().multiply(X_WCd)):
            break
        X_WB_goal, X_WCd = goal(redraw)
    else:
        raise ScenarioError(f"servo.desired_camera_pose: no goal of "
                            f"{GOAL_TRIES} draws (seed {seed}) sees the "
                            f"target")
    X_TCd = X_WT.inverse().multiply(X_WCd)
    scenario.servo.desired_camera_pose = Pose(
        translation=list(map(float, X_TCd.translation())),
        rpy_deg=list(map(float, np.rad2deg(
            RollPitchYaw(X_TCd.rotation()).vector()))))
    X_WB_view, _ = looking(1.0, np.deg2rad(rng.uniform(-10, 10)),
                           np.zeros(3))
    waypoint = X_WB_view.translation() + rng.uniform(-0.15, 0.15, 3)
    scenario.mission.waypoints = [list(map(float, waypoint))]
    scenario.mission.waypoint_yaw_deg = [float(np.rad2deg(RollPitchYaw(
        X_WB_view.rotation()).yaw_angle()))]
    start = np.asarray(base.station.initial_base_position, dtype=float)
    start[:2] += rng.uniform(-0.3, 0.3, 2)
    scenario.station.initial_base_position = list(map(float, start))
    scenario.station.initial_yaw_deg = float(
        base.station.initial_yaw_deg + rng.uniform(-15, 15))
    safety = base.controller.safety
    if kind == "approach":
        clear = safety.inflation_radius + safety.engage_margin
        p_obstacle = _obstacle_beside(
            rng, start[:2], waypoint[:2], [start[:2], waypoint[:2],
                                           X_WB_goal.translation()[:2]],
            clear)
        scenario.station.obstacles = list(base.station.obstacles) + [
            _pole(p_obstacle)]
    elif kind == "servo":
        a, b = servo_segment(scenario)
        # The places the mission is sent stay outside r_I
        # (uam_drake.flight_bounds refuses them otherwise).
        p_obstacle = pole_near_segment(
            rng, a, b, SERVO_POLE_OFFSET,
            safety.inflation_radius + SERVO_POLE_CLEARANCE + POLE_RADIUS,
            keep_clear=[(q, safety.inflation_radius + POLE_RADIUS)
                        for q in (start[:2], waypoint[:2],
                                  X_WB_goal.translation()[:2])])
        scenario.station.obstacles = list(base.station.obstacles) + [
            _pole(p_obstacle)]
    return scenario


# Seed of the stream that draws a goal again (GoalIsSeen).
_GOAL_STREAM = 0x60A1
# Goals tried before RandomMission gives up.
GOAL_TRIES = 100
# A marker counts as seen from a goal when its four corners lie at least
# this far inside the image [px] (the detector drops markers within 2 px
# of the border, marker_detector.BORDER_MARGIN) ...
GOAL_VIEW_MARGIN = 3.0
# ... and its face is turned less than this from the camera [deg]: on
# renders of the rig from 200 sweep goals the detector found every marker
# turned up to 82° and missed a fifth of those at 82–85°.
GOAL_VIEW_MAX_ANGLE = 80.0


def GoalView(scenario: Scenario, X_TC: RigidTransform) -> np.ndarray:
    """(N,) bool: the target points (TargetPoints order) a camera at X_TC
    would see whole, through the scenario's true camera: in front, inside
    the image by GOAL_VIEW_MARGIN; for the rig, by whole markers whose face
    is turned less than GOAL_VIEW_MAX_ANGLE from the ray to them (the
    cube is convex: a face turned toward the camera is not hidden by the
    others)."""
    from uam_drake.mission.outputs import TargetPoints
    from uam_drake.vision import lens
    from uam_drake.vision.target import RigMarkers
    camera = scenario.camera
    p_C = X_TC.inverse().multiply(TargetPoints(scenario).T).T
    seen = p_C[:, 2] > 0.0
    uv = lens.project(np.where(seen[:, None], p_C, 1.0),
                      camera.focal_length, camera.principal_point,
                      camera.distortion)
    m = GOAL_VIEW_MARGIN
    seen &= ((uv >= m) & (uv <= np.array([camera.width - 1 - m,
                                          camera.height - 1 - m]))).all(1)
    if (scenario.target.kind == "rig"
            and scenario.vision.feature_source != "planar_marker"):
        R_CT = X_TC.rotation().inverse().matrix()
        for k, marker in enumerate(RigMarkers()):
            corners = slice(4 * k, 4 * k + 4)
            ray = p_C[corners].mean(axis=0)
            cosine = -(R_CT @ marker.normal_T) @ ray / np.linalg.norm(ray)
            facing = cosine > np.cos(np.deg2rad(GOAL_VIEW_MAX_ANGLE))
            seen[corners] = seen[corners].all() and facing
    return seen


def GoalIsSeen(scenario: Scenario, X_TC: RigidTransform) -> bool:
    """Whether the servo's estimator can see the target from a camera at
    X_TC: the points GoalView finds support a pose (at least 6, not
    collinear; one face of the rig is enough,
    uam_drake.vision.upnp.supports_pose)."""
    from uam_drake.mission.outputs import TargetPoints
    from uam_drake.vision.upnp import supports_pose
    return supports_pose(TargetPoints(scenario), GoalView(scenario, X_TC))


# Seed of the wind draws' own stream (the mission draws keep theirs).
_WIND_STREAM = 0x3117D


def RandomWind(scenario: Scenario, seed: int, speed: bool = False
               ) -> Scenario:
    """The scenario with its mean wind's horizontal part turned to a
    seeded random direction (uniform over the circle; the vertical part
    kept) and, with ``speed``, its horizontal speed scaled by a factor
    uniform in [0.5, 1.5]. Calm air stays calm. Draws from its own
    stream, so the mission's other draws do not change. Changes
    ``scenario`` in place and returns it."""
    wind = scenario.station.wind
    horizontal = float(np.hypot(*wind.mean_velocity[:2]))
    if horizontal == 0.0:
        return scenario
    rng = np.random.default_rng([int(seed), _WIND_STREAM])
    direction = rng.uniform(0.0, 2.0 * np.pi)
    factor = rng.uniform(0.5, 1.5) if speed else 1.0
    wind.mean_velocity = [float(factor * horizontal * np.cos(direction)),
                          float(factor * horizontal * np.sin(direction)),
                          float(wind.mean_velocity[2])]
    return scenario


LENS_KINDS = ("scenario", "random")
# Seed of the lens draws' own stream (the mission and wind draws keep
# theirs).
_LENS_STREAM = 0x1E45
# RandomLens's ranges, uniform each. The principal point's offset from the
# image centre [px] and k1 are issue 27's; k2, p1 and p2 span what
# published calibrations of real small cameras give with k3 = 0 (OpenCV's
# five-coefficient model):
#   EuRoC MAV cam0 (MT9V034, 752 x 480): k1 −0.2834, k2 0.0740,
#     p1 1.9e-4, p2 1.8e-5 (the dataset's sensor.yaml);
#   Extended CMU Seasons c0 (1024 x 768): k1 −0.3994, k2 0.1889,
#     p1 1.5e-4, p2 5.7e-4 (the dataset's intrinsics.txt);
#   a Point Grey camera at 800 x 600 (a ROS camera_calibration file):
#     k1 −0.3068, k2 0.0825, p1 2.9e-3, p2 −1.6e-4.
# Barrel lenses (k1 < 0) pair with k2 > 0 up to about 0.19 there; k2 down
# to −0.1 leaves room for the mild pincushion end of k1 (calibrations
# that need k2 ≈ −0.8 also fit a large k3, which this draw keeps at 0).
# Tangential terms stay within ±0.003 (the largest above).
LENS_PRINCIPAL_POINT_OFFSET = 30.0
LENS_K1 = (-0.4, 0.2)
LENS_K2 = (-0.1, 0.2)
LENS_TANGENTIAL = 0.003
# Draws tried before RandomLens gives up on a lens that does not fold.
LENS_TRIES = 1000


def RandomLens(scenario: Scenario, seed: int) -> Scenario:
    """The scenario with its true camera's principal point and distortion
    drawn from the seed's own stream (so the mission's and the wind's
    draws do not change): (u0, v0) the image centre plus an offset
    uniform in ±LENS_PRINCIPAL_POINT_OFFSET px on each axis, k1 uniform in
    LENS_K1, k2 in LENS_K2, p1 and p2 in ±LENS_TANGENTIAL, k3 = 0; a draw
    whose radial map folds back inside the image
    (uam_drake.vision.lens.folds_inside_image) is drawn again from the
    same stream. The focal length and the image size are the scenario's.
    Changes ``scenario`` in place and returns it."""
    from uam_drake.vision.lens import folds_inside_image
    camera = scenario.camera
    rng = np.random.default_rng([int(seed), _LENS_STREAM])
    centre = np.asarray(camera.ImageCentre(), dtype=float)
    for _ in range(LENS_TRIES):
        pp = centre + rng.uniform(-LENS_PRINCIPAL_POINT_OFFSET,
                                  LENS_PRINCIPAL_POINT_OFFSET, 2)
        k1 = rng.uniform(*LENS_K1)
        k2 = rng.uniform(*LENS_K2)
        p1, p2 = rng.uniform(-LENS_TANGENTIAL, LENS_TANGENTIAL, 2)
        distortion = [float(k1), float(k2), float(p1), float(p2), 0.0]
        if not folds_inside_image(camera.width, camera.height,
                                  camera.focal_length, pp, distortion):
            camera.principal_point = [float(pp[0]), float(pp[1])]
            camera.distortion = distortion
            return scenario
    raise ScenarioError(f"camera: no lens of {LENS_TRIES} draws (seed "
                        f"{seed}) stays unfolded inside the image")


def DrawScenario(base: Scenario, case: "SweepCase") -> Scenario:
    """The mission ``case`` flies: the lens (``case.lens``), then
    RandomMission (its pole-free flight, for an obstacle "servo", with
    that lens), RandomWind, then the variant's patch."""
    kind = getattr(case, "lens", "scenario")
    if kind not in LENS_KINDS:
        raise ValueError(f"lens must be one of {LENS_KINDS}, got {kind!r}")
    if kind == "random":
        base = RandomLens(copy.deepcopy(base), case.seed)
    return ApplyPatch(RandomWind(RandomMission(
        base, case.seed, obstacle=case.obstacle), case.seed,
        speed=case.wind_speed), case.patch)


# servo_segment's results per scenario (its repr): the pole-free mission
# of a seed is the same for every variant of a sweep.
_SEGMENT_CACHE = {}


def servo_segment(scenario: Scenario):
    """B's horizontal position (2,) where the servo starts and where it
    ends, from one run of ``scenario`` (raises RuntimeError if it never
    servos). Remembered per scenario in this process."""
    key = repr(scenario)
    if key not in _SEGMENT_CACHE:
        _SEGMENT_CACHE[key] = _run_servo_segment(scenario)
    a, b = _SEGMENT_CACHE[key]
    return a.copy(), b.copy()


def _run_servo_segment(scenario: Scenario):
    from uam_drake.control.supervisor import HOLD, LAND, SERVO
    from uam_drake.mission.diagram import RunMission
    scenario = copy.deepcopy(scenario)
    scenario.mission.hold_duration = 0.0   # what follows does not matter
    result = RunMission(scenario, stop_phase=LAND)   # nor does the landing
    servo = np.flatnonzero((result.phase == SERVO)
                           | (result.phase == HOLD))
    if servo.size == 0:
        raise RuntimeError("the mission without the pole never servos")
    p = result.state[:, 4:6]          # p_WB (x, y) of the plant state
    return p[servo[0]].copy(), p[servo[-1]].copy()


def pole_near_segment(rng, a, b, max_offset, clear_a, clear_b=None,
                      tries=1000, keep_clear=()):
    """A point whose distance from the line a→b is 0–``max_offset``
    (uniform, either side, 0 = head-on), at 10–90 % of the segment, and at
    least ``clear_a`` from a and ``clear_b`` (default ``clear_a``) from b
    and c from each point q of ``keep_clear`` [(q, c)] (rejection
    sampling). Raises NoRoomForPole when the segment is too short for any
    such point."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    clear_b = clear_a if clear_b is None else clear_b
    length = np.linalg.norm(b - a)
    if not length > 0.0:
        raise NoRoomForPole("the servo path has no length")
    p, found = _draw_beside(rng, a, b, (0.1, 0.9), (0.0, max_offset),
                            [(a, clear_a), (b, clear_b)]
                            + [(np.asarray(q, float)[:2], c)
                               for q, c in keep_clear], tries)
    if found:
        return p
    raise NoRoomForPole(f"servo path {length:.2f} m: no pole within "
                        f"{max_offset:.2f} m of it, {clear_a:.2f} m from "
                        f"its start and {clear_b:.2f} m from its end"
                        + (" and clear of the start, the waypoint and the "
                           "goal" if keep_clear else ""))


def _obstacle_beside(rng, a, b, keep_clear, clear, tries=1000):
    """A point 0.45–0.75 m beside the segment a→b (at 20–80 % of it), at
    least ``clear`` from every point of ``keep_clear`` (rejection
    sampling; the last draw if none qualifies)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return _draw_beside(rng, a, b, (0.2, 0.8), (0.45, 0.75),
                        [(np.asarray(q, float)[:2], clear)
                         for q in keep_clear], tries)[0]


def _draw_beside(rng, a, b, along, offset, keep_clear, tries):
    """Rejection sampling of a point beside the segment a→b (2-D): at a
    fraction of it uniform in ``along``, an offset uniform in ``offset`` to
    either side, at least c from each point q of ``keep_clear`` [(q, c)].
    Returns (point, True), or (the last draw, False) after ``tries``."""
    direction = (b - a) / max(np.linalg.norm(b - a), 1e-9)
    left = np.array([-direction[1], direction[0]])
    for _ in range(tries):
        p = (a + rng.uniform(*along) * (b - a)
             + rng.choice([-1.0, 1.0]) * rng.uniform(*offset) * left)
        if all(np.linalg.norm(p - q) >= c for q, c in keep_clear):
            return p, True
    return p, False


# Status of a seed without room for its pole, as RunCase gives it;
# RunSweep turns it into "replaced: …" or "skipped: …".
NO_ROOM = "no room"
TRUE_LENS_COLUMNS = ("true_u0", "true_v0", "true_k1", "true_k2", "true_p1",
                     "true_p2", "true_k3")
ESTIMATED_LENS_COLUMNS = ("est_u0", "est_v0", "est_k1", "est_k2", "est_p1",
                          "est_p2", "est_k3")


def ResultColumns(lens: bool = False) -> list[str]:
    """The columns of results.csv (sorted), with the lens's when the
    sweep draws it."""
    columns = {"seed", "variant", "status", "success", "aborted",
               *METRICS, "focal_length_estimate", "wind_speed",
               "wind_direction_deg", "wall_seconds", "replaces", "stop"}
    if lens:
        columns |= {*TRUE_LENS_COLUMNS, *ESTIMATED_LENS_COLUMNS,
                    "focal_length_true", *LENS_METRICS}
    return sorted(columns)


def _finite_list(value, size):
    """``value`` as ``size`` floats, or None (absent or malformed)."""
    try:
        values = [float(v) for v in value]
    except (TypeError, ValueError):
        return None
    return values if len(values) == size else None


def LensColumns(scenario: Scenario, summary: dict | None) -> dict:
    """The true lens of ``scenario`` and, from a mission ``summary``, the
    estimated one (``principal_point_estimate``, ``distortion_estimate``:
    None where the summary lacks them) and their errors: the principal
    point's distance [px], k1's (estimate − true) and the focal length's
    as a fraction of the true one ((estimate − true)/true)."""
    camera = scenario.camera
    true = [*map(float, camera.principal_point),
            *map(float, camera.distortion)]
    row = dict(zip(TRUE_LENS_COLUMNS, true))
    summary = summary or {}
    pp = _finite_list(summary.get("principal_point_estimate"), 2)
    distortion = _finite_list(summary.get("distortion_estimate"), 5)
    estimated = (pp or [None] * 2) + (distortion or [None] * 5)
    row.update(zip(ESTIMATED_LENS_COLUMNS, estimated))
    alpha_true = float(summary.get("focal_length_true", camera.focal_length))
    row["focal_length_true"] = alpha_true
    # α̂ when the lens estimate was taken (the end of the precision hold),
    # else the servo's.
    alpha = summary.get("intrinsics_focal_length",
                        summary.get("focal_length_estimate"))
    row["focal_length_error_fraction"] = (
        (float(alpha) - alpha_true) / alpha_true if alpha is not None
        else None)
    row["principal_point_error"] = (
        float(np.hypot(pp[0] - true[0], pp[1] - true[1])) if pp else None)
    row["k1_error"] = distortion[0] - true[2] if distortion else None
    return row


# Where a sweep's missions stop: the supervisor's phase RunMission stops
# in (None: landed).
STOPS = ("target", "hold", "landed")


def StopPhase(stop: str):
    """The phase ``RunMission(stop_phase=)`` stops in for ``stop``."""
    from uam_drake.control.supervisor import LAND, PRECISION
    if stop not in STOPS:
        raise ValueError(f"unknown stop '{stop}': one of {', '.join(STOPS)}")
    return {"target": PRECISION, "hold": LAND, "landed": None}[stop]


def StopSuccess(summary: dict, stop: str, criteria) -> bool:
    """Success of a mission stopped at ``stop``: for "target", converged
    with the true error under the thresholds (``criteria``, the
    scenario's ``success``) there and nothing touched (the hold and the
    landing not flown); otherwise the summary's own (which for "hold"
    leaves the landing out)."""
    if stop != "target":
        return bool(summary["success"])
    return bool(summary["supervisor_success"] and not summary["aborted"]
                and summary["final_position_error"]
                < criteria.position_tolerance
                and summary["final_orientation_error"]
                < criteria.orientation_tolerance
                and summary["collisions"] == 0)


def RunCase(base: Scenario, case: SweepCase) -> dict:
    """Runs one mission; returns its summary row (never raises). A seed
    whose pole has no room gives status "no room: <why>" (not a run)."""
    from uam_drake.mission.diagram import RunMission
    row = dict(seed=case.seed, variant=case.variant)
    start = time.perf_counter()
    lens = getattr(case, "lens", "scenario") == "random"
    try:
        scenario = case.Draw(base)
        row.update(case.DrawColumns(base, scenario))
        wind = scenario.station.wind.mean_velocity
        if any(v != 0.0 for v in wind):
            row.update(wind_speed=float(np.hypot(*wind[:2])),
                       wind_direction_deg=float(np.rad2deg(np.arctan2(
                           wind[1], wind[0]))))
        if lens:
            row.update(LensColumns(scenario, None))
        stop = getattr(case, "stop", "landed")
        result = RunMission(scenario, stop_phase=StopPhase(stop))
        summary = result.summary()
        row.update(status="ok", **{k: summary[k] for k in (
            "success", "aborted", *METRICS, "focal_length_estimate")})
        row.update(success=StopSuccess(summary, stop, scenario.success),
                   stop=stop)
        row["collisions"] = int(row["collisions"])
        if lens:
            row.update(LensColumns(scenario, summary))
        row.update(case.OutcomeColumns(result, scenario, summary,
                                       row["success"]))
    except NoRoomForPole as e:   # recorded, not a run of the controller
        row = dict(seed=case.seed, variant=case.variant,
                   status=f"{NO_ROOM}: {e}", success=False)
    except Exception as e:  # recorded, never dropped
        row.update(status=f"crashed: {type(e).__name__}: {e}",
                   success=False)
    row["wall_seconds"] = time.perf_counter() - start
    return row


# Further draws per case of a variant before a seed without room for its
# pole is left skipped.
MAX_DRAWS_PER_RUN = 10


class _Plan:
    """The seeds each variant flies: its cases' seeds, then one further
    draw per seed without room (the next seed above all of the
    variant's, in order), at most ``max_draws`` further draws a
    variant."""

    def __init__(self, cases, max_draws=None):
        self.cases = {}          # variant -> its cases, in order
        for case in cases:
            self.cases.setdefault(case.variant, []).append(case)
        self.max_draws = {
            v: (MAX_DRAWS_PER_RUN * len(c) if max_draws is None
                else int(max_draws)) for v, c in self.cases.items()}
        self.extra = {v: [] for v in self.cases}    # further draws, in order
        self._next = {v: max(c.seed for c in cs) + 1
                      for v, cs in self.cases.items()}

    def Draw(self, variant):
        """The next further case of ``variant`` (None when its draws are
        used up)."""
        if len(self.extra[variant]) >= self.max_draws[variant]:
            return None
        used = {c.seed for c in self.cases[variant]}
        seed = self._next[variant]
        while seed in used:
            seed += 1
        self._next[variant] = seed + 1
        case = dataclasses.replace(self.cases[variant][0], seed=seed)
        self.extra[variant].append(case)
        return case

    def All(self):
        return [c for v in self.cases for c in self.cases[v] + self.extra[v]]

    def Label(self, rows):
        """``rows`` with the seeds without room labelled: each, in seed
        order, is replaced by the further draws in seed order ("replaced:
        …", ``replaced_by``; the flown row's ``replaces``), or, past the
        draw budget, "skipped: …". Sorted by variant then seed."""
        out = []
        for row in rows:
            row = dict(row)
            if _is_no_room(row):
                row["status"] = f"{NO_ROOM}: {_reason(row)}"
                row["replaced_by"] = None
            else:
                row["replaces"] = None
            out.append(row)
        out.sort(key=lambda r: (r["variant"], r["seed"]))
        for variant in self.cases:
            mine = {r["seed"]: r for r in out if r["variant"] == variant}
            open_slots = deque(sorted(
                c.seed for c in self.cases[variant]
                if c.seed in mine and _is_no_room(mine[c.seed])))
            for case in sorted(self.extra[variant], key=lambda c: c.seed):
                row = mine.get(case.seed)
                if row is None or not open_slots:
                    continue
                slot = open_slots.popleft()
                mine[slot]["replaced_by"] = case.seed
                mine[slot]["status"] = f"replaced: {_reason(mine[slot])}"
                if _is_no_room(row):
                    open_slots.append(case.seed)
                else:
                    row["replaces"] = slot
            for slot in open_slots:
                mine[slot]["status"] = f"skipped: {_reason(mine[slot])}"
        return out


def _is_no_room(row) -> bool:
    return str(row["status"]).startswith((f"{NO_ROOM}:", "replaced:",
                                          "skipped:"))


def _reason(row) -> str:
    return str(row["status"]).split(": ", 1)[-1]


def _run_local(base, cases, jobs):
    """Yields (case, row) as the cases finish; ``cases`` is a deque that
    may grow while this runs (further draws)."""
    if jobs <= 1:
        while cases:
            case = cases.popleft()
            yield case, RunCase(base, case)
        return
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    pool = ProcessPoolExecutor(
        jobs, mp_context=multiprocessing.get_context("spawn"))
    try:
        running = {}
        while cases or running:
            while cases:
                case = cases.popleft()
                running[pool.submit(RunCase, base, case)] = case
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=lambda f: (running[f].variant,
                                                      running[f].seed)):
                yield running.pop(future), future.result()
    finally:   # stopped early: the runs not started are not waited for
        pool.shutdown(wait=True, cancel_futures=True)


def _run_dask(base, cases, address):
    from distributed import Client, as_completed
    with Client(address) as client:
        futures = {}
        queue = as_completed()
        while cases:
            case = cases.popleft()
            future = client.submit(RunCase, base, case, pure=False)
            futures[future] = case
            queue.add(future)
        for future in queue:
            yield futures.pop(future), future.result()
            while cases:
                case = cases.popleft()
                new = client.submit(RunCase, base, case, pure=False)
                futures[new] = case
                queue.add(new)


def RunSweep(base: Scenario, cases, *, jobs: int = 2, dask_address=None,
             progress: bool = True, folder=None, resume: bool = False,
             arguments: dict | None = None, max_draws=None) -> list[dict]:
    """Runs every case on a local process pool (``jobs``) or, with
    ``dask_address``, on that Dask distributed scheduler. The variants are
    checked first (:func:`CheckCases`: ScenarioError before any run).

    A case whose seed has no room for its pole is not a run: a further
    seed is drawn in its place (see the module docstring; at most
    ``max_draws`` per variant, default 10 per case). Returns every run's
    row and every replaced seed's, sorted by variant then seed.

    ``folder``: journal the sweep there (sweep.json, results.csv and
    replaced.csv appended as runs finish; ``arguments``, the command's,
    go into sweep.json); ``resume``: continue the sweep journalled there
    (SweepFolderError, before any run, if it is another sweep). The rows
    returned are then read back from the journal, so an interrupted and
    resumed sweep returns what an uninterrupted one does."""
    from uam_drake.analysis.sweep_store import Digest, SweepJournal
    cases = list(cases)
    CheckCases(base, cases)
    plan = _Plan(cases, max_draws)
    lens = any(getattr(c, "lens", "scenario") == "random" for c in cases)
    journal, rows = None, []
    if folder is not None:
        columns = sorted(set(ResultColumns(lens)).union(
            *(c.Columns() for c in cases)))
        journal = SweepJournal(folder, columns,
                               Digest(base, cases, plan.max_draws),
                               arguments)
        rows = journal.Open(resume=resume)
        if journal.dropped:
            _log.info("sweep: %s: a torn last line (a row cut short by the "
                      "kill) dropped; that run is run again", folder)
        # The further draws the journalled sweep made: one per seed
        # without room (in the order they were made; the same seeds).
        for row in rows:
            if _is_no_room(row):
                plan.Draw(row["variant"])
        if rows:
            _log.info("sweep: resuming %s: %d rows already there", folder,
                      len(rows))
    done = {(r["variant"], r["seed"]) for r in rows}
    pending = deque(c for c in plan.All()
                    if (c.variant, c.seed) not in done)
    bar = tqdm(total=len(pending), disable=not progress, desc="sweep",
               unit="mission")
    finished = (_run_dask(base, pending, dask_address)
                if dask_address is not None
                else _run_local(base, pending, jobs))
    try:
        for case, row in finished:
            bar.update(1)
            if _is_no_room(row):
                if journal is not None:
                    journal.WriteReplaced(row)
                new = plan.Draw(case.variant)
                if new is not None:
                    pending.append(new)
                    bar.total += 1
                    bar.refresh()
                _log.info("sweep: variant %s, seed %d: %s: not a run; %s",
                          case.variant, case.seed, _reason(row),
                          f"replaced by a further draw (seed {new.seed} "
                          "drawn)" if new is not None else
                          "no further draw (the variant's "
                          f"{plan.max_draws[case.variant]} are used up)")
            elif journal is not None:
                journal.WriteRun(row)
            rows.append(row)
    finally:
        bar.close()
        if journal is not None:
            journal.Close()
    if journal is not None:   # what a resumed sweep would read back
        from uam_drake.analysis.sweep_store import ReadJournal
        rows = (ReadJournal(journal.runs.path)[0]
                + ReadJournal(journal.replaced.path)[0])
    return plan.Label(rows)


def is_replaced(row) -> bool:
    """Whether a sweep row is a seed without room for its pole that a
    further draw replaced (not a run)."""
    return str(row["status"]).startswith("replaced")


def is_skipped(row) -> bool:
    """Whether a sweep row is a seed without a mission drawn (no room for
    the pole) that no further draw replaced: not a run."""
    return str(row["status"]).startswith(("skipped", NO_ROOM))


def is_run(row) -> bool:
    """Whether a sweep row is a mission flown (ok or crashed)."""
    return not (is_replaced(row) or is_skipped(row))


def Summarize(rows) -> dict:
    """Per variant: runs (missions flown), where they stopped (``stop``),
    replaced seeds (no room for the
    pole; not runs) with their replacements ([seed, replaced_by]),
    skipped seeds (no room and no further draw left; not runs), crashes,
    success rate over the runs, the runs with a collision and mean ± std
    (min, max) of every metric (over the successful runs for
    time_to_target, all ok runs otherwise); with a drawn lens
    (``true_k1`` in the rows) the LENS_METRICS too."""
    out = {}
    lens = any("true_k1" in r for r in rows)
    metrics = METRICS + (LENS_METRICS if lens else ())
    for variant in dict.fromkeys(r["variant"] for r in rows):
        drawn = [r for r in rows if r["variant"] == variant]
        mine = [r for r in drawn if is_run(r)]
        replaced = [r for r in drawn if is_replaced(r)]
        ok = [r for r in mine if r["status"] == "ok"]
        good = [r for r in ok if r["success"]]
        stops = sorted({r.get("stop") for r in mine if r.get("stop")})
        entry = dict(runs=len(mine), stop=stops[0] if len(stops) == 1
                     else stops or None, replaced=len(replaced),
                     replacements=[[r["seed"], r.get("replaced_by")]
                                   for r in replaced],
                     skipped=sum(1 for r in drawn if is_skipped(r)),
                     crashed=len(mine) - len(ok),
                     success_rate=len(good) / len(mine) if mine else 0.0,
                     runs_with_collisions=sum(
                         1 for r in ok if (r.get("collisions") or 0) > 0))
        if any("failure_reasons" in r for r in mine):
            entry.update(
                failures_by_reason={k: len(v) for k, v in
                                    FailureGroups(rows, variant).items()},
                runs_inside_r_I=sum(1 for r in ok if r.get("inside_r_I")),
                runs_with_nonfinite_commands=sum(
                    1 for r in ok if (r.get("nonfinite_commands") or 0) > 0))
        for metric in metrics:
            pool = good if metric == "time_to_target" else ok
            values = [r[metric] for r in pool
                      if r.get(metric) is not None and np.isfinite(r[metric])]
            entry[metric] = dict(
                mean=float(np.mean(values)) if values else None,
                std=float(np.std(values)) if values else None,
                max=float(np.max(values)) if values else None,
                min=float(np.min(values)) if values else None)
        out[variant] = entry
    return out


def FailureGroups(rows, variant) -> dict:
    """{reason: [seed, ...]} of the failed runs of ``variant`` (a run with
    several reasons under each, ``failure_reasons`` split at "; "; a crash
    under "crashed", a failure without a recorded reason under
    "unknown"), most frequent first."""
    groups = {}
    for r in rows:
        if r["variant"] != variant or not is_run(r):
            continue
        if r["status"] != "ok":
            reasons = ["crashed"]
        elif r.get("success"):
            continue
        else:
            reasons = str(r.get("failure_reasons") or "unknown").split("; ")
        for reason in reasons:
            groups.setdefault(reason, []).append(r["seed"])
    return dict(sorted(((k, sorted(v)) for k, v in groups.items()),
                       key=lambda kv: (-len(kv[1]), kv[0])))


def FailureTable(rows) -> list[str]:
    """Markdown lines: per variant, the failed runs grouped by reason
    (a run with several reasons counted under each; crashes under
    "crashed"), with their seeds."""
    lines = ["| variant | reason | runs | seeds |", "|---|---|---|---|"]
    for variant in dict.fromkeys(r["variant"] for r in rows):
        groups = FailureGroups(rows, variant)
        if not groups:
            lines.append(f"| {variant} | (no failures) | 0 | |")
        for reason, seeds in groups.items():
            lines.append(f"| {variant} | {reason} | {len(seeds)} | "
                         f"{' '.join(map(str, seeds))} |")
    return lines


def WriteSweep(rows, folder) -> dict:
    """results.csv (every run, sorted by variant then seed), replaced.csv
    (the seeds without room for their pole, when there are any),
    summary.json and table.md. Each file is written whole (a temporary
    file renamed over the old one)."""
    from uam_drake.analysis.sweep_store import (
        REPLACED_COLUMNS, REPLACED_CSV, RESULTS_CSV, WriteTable)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rows = sorted(rows, key=lambda r: (r["variant"], r["seed"]))
    runs = [r for r in rows if is_run(r)]
    others = [{k: r.get(k) for k in REPLACED_COLUMNS}
              for r in rows if not is_run(r)]
    WriteTable(folder / RESULTS_CSV, sorted({k for r in runs for k in r}),
               runs)
    if others:
        WriteTable(folder / REPLACED_CSV, REPLACED_COLUMNS, others)
    elif (folder / REPLACED_CSV).exists():
        (folder / REPLACED_CSV).unlink()
    summary = Summarize(rows)
    (folder / "summary.json").write_text(JsonText(summary))

    def fmt(stat, scale=1.0, digits=1):
        if stat["mean"] is None:
            return "—"
        return (f"{scale * stat['mean']:.{digits}f} ± "
                f"{scale * stat['std']:.{digits}f}")
    lens = any(LENS_METRICS[0] in s for s in summary.values())
    lens_head = (" principal point err. [px] | k1 err. | "
                 "focal length err. [%] |" if lens else "")
    lines = ["| variant | runs | replaced seeds | crashed | success | "
             "time to target [s] | "
             "final pos. err. [mm] | final orient. err. [mrad] | "
             "hold RMS pos. err. [mm] | hold RMS orient. err. [mrad] | "
             "min obstacle dist. [m] | max joint-limit violation [rad] | "
             "runs with collisions |" + lens_head,
             "|---" * (13 + (3 if lens else 0)) + "|"]
    for variant, s in summary.items():
        replaced = (f"{s['replaced']}" + (f" (+{s['skipped']} skipped)"
                                          if s['skipped'] else ""))
        head = (f"| {variant} | {s['runs']} | {replaced} | {s['crashed']} | "
                f"{s['success_rate']:.1%} | ")
        if s['min_obstacle_distance']['min'] is not None:
            line = (
                head + f"{fmt(s['time_to_target'])} | "
                f"{fmt(s['final_position_error'], 1000)} | "
                f"{fmt(s['final_orientation_error'], 1000)} | "
                f"{fmt(s['hold_rms_position_error'], 1000)} | "
                f"{fmt(s['hold_rms_orientation_error'], 1000, 2)} | "
                f"{s['min_obstacle_distance']['min']:.2f} | "
                f"{s['max_joint_limit_violation']['max']:.3f} | "
                f"{s['runs_with_collisions']} |")
        else:
            line = head + "— | — | — | — | — | — | — | — |"
        if lens:
            line += (f" {fmt(s['principal_point_error'], 1.0, 2)} | "
                     f"{fmt(s['k1_error'], 1.0, 4)} | "
                     f"{fmt(s['focal_length_error_fraction'], 100, 2)} |")
        lines.append(line)
    if any("failure_reasons" in r for r in rows):
        lines += ["", "Failures by reason (a run with several reasons "
                  "counts under each):", ""] + FailureTable(rows)
        lines += ["", "| variant | runs inside r_I | runs with non-finite "
                  "commands | least obstacle distance [m] |",
                  "|---|---|---|---|"]
        for variant, s in summary.items():
            least = s["min_obstacle_distance"]["min"]
            lines.append(f"| {variant} | {s['runs_inside_r_I']} | "
                         f"{s['runs_with_nonfinite_commands']} | "
                         + ("—" if least is None else f"{least:.3f}")
                         + " |")
    (folder / "table.md").write_text("\n".join(lines) + "\n")
    return summary
