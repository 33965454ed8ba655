"""Monte Carlo over missions: seeded random initial conditions and desired
poses (and, for a windy base scenario, the wind's direction and optionally
its speed), run on a local process pool or on a Dask distributed cluster.

A run that fails or crashes is recorded as such (``status``), never
dropped.
"""

import copy
import csv
import dataclasses
import multiprocessing
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from tqdm import tqdm

from uam_drake.errors import ScenarioError
from uam_drake.geometry import Pose
from uam_drake.logfile import JsonText
from uam_drake.scenario import Scenario, ValidateScenario

# Summary fields aggregated in the table.
METRICS = ("time_to_target", "final_position_error",
           "final_orientation_error", "min_obstacle_distance",
           "max_joint_limit_violation", "mission_time", "collisions",
           "hold_rms_position_error", "hold_rms_orientation_error",
           "hold_max_position_error", "wind_speed_mean")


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
    from uam_drake.plant.station import MakeUamStation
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
    yawed by up to ±10° about the vertical through the aim point.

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
      r_I + 0.05 m from B at the servo's start and end. A path too short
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

    X_WB_goal, X_WCd = looking(rng.uniform(0.5, 0.7),
                               np.deg2rad(rng.uniform(-10, 10)),
                               rng.uniform(-0.05, 0.05, 3))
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
        p_obstacle = pole_near_segment(
            rng, a, b, SERVO_POLE_OFFSET,
            safety.inflation_radius + SERVO_POLE_CLEARANCE + POLE_RADIUS)
        scenario.station.obstacles = list(base.station.obstacles) + [
            _pole(p_obstacle)]
    return scenario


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
    from uam_drake.control.mission import HOLD, LAND, SERVO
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
                      tries=1000):
    """A point whose distance from the line a→b is 0–``max_offset``
    (uniform, either side, 0 = head-on), at 10–90 % of the segment, and at
    least ``clear_a`` from a and ``clear_b`` (default ``clear_a``) from b
    (rejection sampling). Raises ValueError when the segment is too short
    for any such point."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    clear_b = clear_a if clear_b is None else clear_b
    length = np.linalg.norm(b - a)
    if not length > 0.0:
        raise NoRoomForPole("the servo path has no length")
    p, found = _draw_beside(rng, a, b, (0.1, 0.9), (0.0, max_offset),
                            [(a, clear_a), (b, clear_b)], tries)
    if found:
        return p
    raise NoRoomForPole(f"servo path {length:.2f} m: no pole within "
                        f"{max_offset:.2f} m of it, {clear_a:.2f} m from "
                        f"its start and {clear_b:.2f} m from its end")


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


def RunCase(base: Scenario, case: SweepCase) -> dict:
    """Runs one mission; returns its summary row (never raises)."""
    from uam_drake.mission.diagram import RunMission
    row = dict(seed=case.seed, variant=case.variant)
    start = time.perf_counter()
    try:
        scenario = ApplyPatch(RandomWind(RandomMission(
            base, case.seed, obstacle=case.obstacle), case.seed,
            speed=case.wind_speed), case.patch)
        wind = scenario.station.wind.mean_velocity
        if any(v != 0.0 for v in wind):
            row.update(wind_speed=float(np.hypot(*wind[:2])),
                       wind_direction_deg=float(np.rad2deg(np.arctan2(
                           wind[1], wind[0]))))
        summary = RunMission(scenario).summary()
        row.update(status="ok", **{k: summary[k] for k in (
            "success", "aborted", *METRICS, "focal_length_estimate")})
        row["collisions"] = int(row["collisions"])
    except NoRoomForPole as e:   # recorded, not a run of the controller
        row.update(status=f"skipped: {e}", success=False)
    except Exception as e:  # recorded, never dropped
        row.update(status=f"crashed: {type(e).__name__}: {e}",
                   success=False)
    row["wall_seconds"] = time.perf_counter() - start
    return row


def _run_case_tuple(args):
    return RunCase(*args)


def RunSweep(base: Scenario, cases, *, jobs: int = 2, dask_address=None,
             progress: bool = True) -> list[dict]:
    """Runs every case on a local process pool (``jobs``) or, with
    ``dask_address``, on that Dask distributed scheduler. The variants are
    checked first (:func:`CheckCases`: ScenarioError before any run)."""
    cases = list(cases)
    CheckCases(base, cases)
    rows = []
    bar = tqdm(total=len(cases), disable=not progress, desc="sweep",
               unit="mission")
    if dask_address is not None:
        from distributed import Client, as_completed
        with Client(dask_address) as client:
            futures = [client.submit(RunCase, base, case, pure=False)
                       for case in cases]
            for future in as_completed(futures):
                rows.append(future.result())
                bar.update(1)
    elif jobs > 1:
        with multiprocessing.get_context("spawn").Pool(jobs) as pool:
            for row in pool.imap_unordered(
                    _run_case_tuple, [(base, case) for case in cases]):
                rows.append(row)
                bar.update(1)
    else:
        for case in cases:
            rows.append(RunCase(base, case))
            bar.update(1)
    bar.close()
    rows.sort(key=lambda r: (r["variant"], r["seed"]))
    return rows


def is_skipped(row) -> bool:
    """Whether a sweep row is a seed without a mission drawn (no room for
    the pole), not a run."""
    return str(row["status"]).startswith("skipped")


def Summarize(rows) -> dict:
    """Per variant: runs, skipped seeds (no mission drawn: a servo path
    without room for the pole; not runs), crashes, success rate over the
    runs, the runs with a collision and mean ± std of every metric (over
    the successful runs for time_to_target, all ok runs otherwise)."""
    out = {}
    for variant in dict.fromkeys(r["variant"] for r in rows):
        drawn = [r for r in rows if r["variant"] == variant]
        mine = [r for r in drawn if not is_skipped(r)]
        ok = [r for r in mine if r["status"] == "ok"]
        good = [r for r in ok if r["success"]]
        entry = dict(runs=len(mine), skipped=len(drawn) - len(mine),
                     crashed=len(mine) - len(ok),
                     success_rate=len(good) / len(mine) if mine else 0.0,
                     runs_with_collisions=sum(
                         1 for r in ok if r.get("collisions", 0) > 0))
        for metric in METRICS:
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


def WriteSweep(rows, folder) -> dict:
    """results.csv (every run), summary.json and table.md."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    keys = sorted({k for r in rows for k in r})
    with open(folder / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    summary = Summarize(rows)
    (folder / "summary.json").write_text(JsonText(summary))

    def fmt(stat, scale=1.0, digits=1):
        if stat["mean"] is None:
            return "—"
        return (f"{scale * stat['mean']:.{digits}f} ± "
                f"{scale * stat['std']:.{digits}f}")
    lines = ["| variant | runs (skipped) | crashed | success | "
             "time to target [s] | "
             "final pos. err. [mm] | final orient. err. [mrad] | "
             "hold RMS pos. err. [mm] | hold RMS orient. err. [mrad] | "
             "min obstacle dist. [m] | max joint-limit violation [rad] | "
             "runs with collisions |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for variant, s in summary.items():
        runs = (f"{s['runs']} ({s['skipped']})" if s['skipped']
                else f"{s['runs']}")
        lines.append(
            f"| {variant} | {runs} | {s['crashed']} | "
            f"{s['success_rate']:.1%} | {fmt(s['time_to_target'])} | "
            f"{fmt(s['final_position_error'], 1000)} | "
            f"{fmt(s['final_orientation_error'], 1000)} | "
            f"{fmt(s['hold_rms_position_error'], 1000)} | "
            f"{fmt(s['hold_rms_orientation_error'], 1000, 2)} | "
            f"{s['min_obstacle_distance']['min']:.2f} | "
            f"{s['max_joint_limit_violation']['max']:.3f} | "
            f"{s['runs_with_collisions']} |"
            if s['min_obstacle_distance']['min'] is not None else
            f"| {variant} | {runs} | {s['crashed']} | "
            f"{s['success_rate']:.1%} | — | — | — | — | — | — | — | — |")
    (folder / "table.md").write_text("\n".join(lines) + "\n")
    return summary
