"""Mixed campaigns: every run of ``uam-drake sweep --campaign`` draws all
that the single-disturbance sweeps draw one at a time, plus faults.

Per seed (each draw from a seeded stream, so a run is reproducible):

- the lens (:func:`uam_drake.analysis.sweep.RandomLens`);
- the start, the approach waypoint and the desired camera pose
  (:func:`uam_drake.analysis.sweep.RandomMission`), and an obstacle:
  none, a pole beside the approach or one on or near the servo path
  (uniform over the three; a seed without room for a servo pole is
  replaced by a further draw, as in any sweep);
- the wind: a mean horizontal speed uniform in [0, CAMPAIGN_WIND_MAX], a
  direction uniform over the circle, and Dryden gusts on it with
  probability CAMPAIGN_GUST_PROBABILITY (when the mean is at least the
  0.5 m/s the Dryden filters need);
- the sensor errors: the station's measurement model on, its attitude and
  gyro noise and biases the model's defaults scaled by a factor uniform
  in CAMPAIGN_SENSOR_SCALE, the odometry noise in CAMPAIGN_ODOMETRY_NOISE
  and its latency in CAMPAIGN_ODOMETRY_LATENCY, the pixel noise in
  CAMPAIGN_PIXEL_STD;
- one or two different faults of the ``faults`` section (FAULT_NAMES,
  uam_drake.sensors.config), each starting at a time uniform in
  CAMPAIGN_FAULT_START with its own drawn duration and parameters
  (FAULT_RANGES).

The row records every draw (:data:`CAMPAIGN_COLUMNS`) and, for a run that
failed, why: ``failure_reasons`` the codes of the mission's own
:func:`uam_drake.mission.outputs.FailureCauses` ("inside_r_I" added for a
run whose B came within r_I of an obstacle, "unknown" for a failure no
cause explains), ``failure_detail`` their sentences. A crashed run's
status says why. :func:`uam_drake.analysis.sweep.FailureTable` groups a sweep's failures
by reason for ``table.md``.
"""

import copy
from dataclasses import dataclass, field

import numpy as np

from uam_drake.analysis.sweep import (
    OBSTACLE_KINDS, ApplyPatch, RandomLens, RandomMission, SweepCase)
from uam_drake.sensors.config import FAULT_NAMES, StationSensorConfig

# Seed of the campaign's own stream (the mission's, wind's and lens's
# streams keep theirs).
_CAMPAIGN_STREAM = 0xCA3B
# Largest mean horizontal wind [m/s].
CAMPAIGN_WIND_MAX = 3.0
# Probability of Dryden gusts on a mean wind of at least 0.5 m/s.
CAMPAIGN_GUST_PROBABILITY = 0.5
# Factor range on the attitude and gyro noise and bias of
# StationSensorConfig's defaults.
CAMPAIGN_SENSOR_SCALE = (0.5, 2.0)
# Odometry noise [m] (above 0.5 mm the touchdown test seldom passes,
# realistic.yaml) and latency [s].
CAMPAIGN_ODOMETRY_NOISE = (1e-4, 5e-4)
CAMPAIGN_ODOMETRY_LATENCY = (0.0, 0.02)
# Pixel noise standard deviation [px].
CAMPAIGN_PIXEL_STD = (0.2, 1.0)
# When a fault starts [s] of simulated time (take-off to the landing of a
# typical mission).
CAMPAIGN_FAULT_START = (2.0, 30.0)
# Per fault: duration range [s] and the parameters' ranges. An odometry
# gap stays under mission.lost_timeout (5 s), beyond which the mission
# lands by design.
FAULT_RANGES = dict(
    frame_drops=dict(duration=(2.0, 8.0), rate=(0.1, 0.5)),
    frame_freeze=dict(duration=(0.3, 2.0)),
    hidden_markers=dict(duration=(1.0, 4.0), count=(1, 4)),
    false_detection=dict(duration=(0.5, 3.0), shift=(5.0, 60.0),
                         phantom=(30.0, 100.0)),
    odometry_gap=dict(duration=(0.2, 2.0)),
    attitude_spikes=dict(duration=(2.0, 8.0), rate=(0.05, 0.3),
                         magnitude=(0.1, 0.5)),
)
# Slots for the faults in a row.
MAX_FAULTS = 2
_SENSOR_SCALED = ("attitude_noise_std", "attitude_bias_std",
                  "gyro_noise_std", "gyro_bias_std")

#: The draws' columns of results.csv (besides the sweep's own, the lens's
#: included).
CAMPAIGN_COLUMNS = (
    "start_x", "start_y", "start_yaw_deg",
    "waypoint_x", "waypoint_y", "waypoint_z", "waypoint_yaw_deg",
    "desired_x", "desired_y", "desired_z", "desired_roll_deg",
    "desired_pitch_deg", "desired_yaw_deg",
    "obstacle", "obstacle_x", "obstacle_y",
    "wind_vx", "wind_vy", "gusts",
    "pixel_std", *_SENSOR_SCALED, "odometry_noise_std", "odometry_latency",
    *[f"fault_{k}{suffix}" for k in range(1, MAX_FAULTS + 1)
      for suffix in ("", "_start", "_duration", "_parameters")],
    "failure_reasons", "failure_detail", "inside_r_I",
    "nonfinite_commands")


@dataclass
class CampaignDraws:
    """What a campaign run draws besides RandomMission's geometry and
    RandomLens's lens."""

    obstacle: str
    wind_speed: float
    wind_direction: float        # [rad]
    gusts: bool
    pixel_std: float
    sensors: dict                # StationSensorConfig field -> value
    faults: list = field(default_factory=list)   # [(name, {field: value})]


def _uniform(rng, bounds):
    return float(rng.uniform(*bounds))


def _fault(rng, name: str, marker_ids) -> dict:
    ranges = FAULT_RANGES[name]
    values = dict(start=_uniform(rng, CAMPAIGN_FAULT_START),
                  duration=_uniform(rng, ranges["duration"]))
    if name in ("frame_drops", "attitude_spikes"):
        values["rate"] = _uniform(rng, ranges["rate"])
    if name == "attitude_spikes":
        values["magnitude"] = _uniform(rng, ranges["magnitude"])
    if name == "hidden_markers":
        count = int(rng.integers(ranges["count"][0], ranges["count"][1] + 1))
        values["ids"] = sorted(int(i) for i in rng.choice(
            marker_ids, size=count, replace=False))
    if name == "false_detection":
        values["marker_id"] = int(rng.choice(marker_ids))
        values["kind"] = str(rng.choice(["shift", "phantom"]))
        values["pixels"] = _uniform(rng, ranges[values["kind"]])
    return values


def CampaignDraw(seed: int) -> CampaignDraws:
    """The campaign's draws of ``seed`` (its own stream: a pure function of
    the seed)."""
    from uam_drake.vision.target import RigMarkerIds
    rng = np.random.default_rng([int(seed), _CAMPAIGN_STREAM])
    obstacle = str(rng.choice(OBSTACLE_KINDS))
    speed = _uniform(rng, (0.0, CAMPAIGN_WIND_MAX))
    direction = _uniform(rng, (0.0, 2.0 * np.pi))
    gusts = bool(rng.uniform() < CAMPAIGN_GUST_PROBABILITY) and speed >= 0.5
    pixel_std = _uniform(rng, CAMPAIGN_PIXEL_STD)
    defaults = StationSensorConfig()
    sensors = {name: float(getattr(defaults, name)
                           * rng.uniform(*CAMPAIGN_SENSOR_SCALE))
               for name in _SENSOR_SCALED}
    sensors["odometry_noise_std"] = _uniform(rng, CAMPAIGN_ODOMETRY_NOISE)
    sensors["odometry_latency"] = _uniform(rng, CAMPAIGN_ODOMETRY_LATENCY)
    count = int(rng.integers(1, MAX_FAULTS + 1))
    names = [str(n) for n in rng.choice(FAULT_NAMES, size=count,
                                        replace=False)]
    faults = [(name, _fault(rng, name, RigMarkerIds())) for name in names]
    return CampaignDraws(obstacle, speed, direction, gusts, pixel_std,
                         sensors, faults)


def ApplyCampaignDraws(scenario, draws: CampaignDraws):
    """The wind, sensor errors and faults of ``draws`` set on ``scenario``
    (in place; returned)."""
    wind = scenario.station.wind
    wind.mean_velocity = [draws.wind_speed * float(np.cos(draws.wind_direction)),
                          draws.wind_speed * float(np.sin(draws.wind_direction)),
                          0.0]
    wind.turbulence = "dryden" if draws.gusts else "none"
    scenario.noise.pixel_std = draws.pixel_std
    sensors = scenario.station.sensors
    sensors.enabled = True
    for name, value in draws.sensors.items():
        setattr(sensors, name, value)
    for name, values in draws.faults:
        fault = getattr(scenario.faults, name)
        for key, value in values.items():
            setattr(fault, key, copy.deepcopy(value))
    return scenario


def DrawCampaign(base, case) -> "Scenario":  # noqa: F821
    """The mission a campaign ``case`` flies: RandomLens, RandomMission
    with the drawn obstacle (its pole-free flight, for a servo pole, with
    that lens but before the wind, sensor errors and faults), the
    campaign's draws, then the variant's patch."""
    draws = CampaignDraw(case.seed)
    scenario = RandomLens(copy.deepcopy(base), case.seed)
    scenario = RandomMission(scenario, case.seed, obstacle=draws.obstacle)
    return ApplyPatch(ApplyCampaignDraws(scenario, draws), case.patch)


def _parameters(values: dict) -> str:
    parts = []
    for key, value in values.items():
        if key in ("start", "duration"):
            continue
        if isinstance(value, float):
            value = f"{value:.4g}"
        elif isinstance(value, list):
            value = "+".join(map(str, value))
        parts.append(f"{key}={value}")
    return " ".join(parts)


def DrawColumns(scenario, draws: CampaignDraws, n_base_obstacles: int
                ) -> dict:
    """The row's record of every draw of the run (CAMPAIGN_COLUMNS but the
    outcome's)."""
    st, mission = scenario.station, scenario.mission
    desired = scenario.servo.desired_camera_pose
    row = dict(start_x=st.initial_base_position[0],
               start_y=st.initial_base_position[1],
               start_yaw_deg=st.initial_yaw_deg,
               waypoint_x=mission.waypoints[0][0],
               waypoint_y=mission.waypoints[0][1],
               waypoint_z=mission.waypoints[0][2],
               waypoint_yaw_deg=mission.waypoint_yaw_deg[0],
               desired_x=desired.translation[0],
               desired_y=desired.translation[1],
               desired_z=desired.translation[2],
               desired_roll_deg=desired.rpy_deg[0],
               desired_pitch_deg=desired.rpy_deg[1],
               desired_yaw_deg=desired.rpy_deg[2],
               obstacle=draws.obstacle,
               wind_vx=st.wind.mean_velocity[0],
               wind_vy=st.wind.mean_velocity[1],
               gusts=draws.gusts, pixel_std=draws.pixel_std,
               **draws.sensors)
    poles = st.obstacles[n_base_obstacles:]
    row.update(obstacle_x=poles[0].pose.translation[0] if poles else None,
               obstacle_y=poles[0].pose.translation[1] if poles else None)
    for k in range(MAX_FAULTS):
        slot = f"fault_{k + 1}"
        if k < len(draws.faults):
            name, values = draws.faults[k]
            row.update({slot: name, f"{slot}_start": values["start"],
                        f"{slot}_duration": values["duration"],
                        f"{slot}_parameters": _parameters(values)})
        else:
            row.update({slot: None, f"{slot}_start": None,
                        f"{slot}_duration": None, f"{slot}_parameters": None})
    return row


# Causes that say nothing of a run stopped at convergence (--stop
# target): the hold it was not meant to fly.
_AFTER_TARGET = ("time_limit_hold", "error_in_hold", "error_while_settling")


def OutcomeColumns(result, scenario, summary, success: bool,
                   stop: str = "landed") -> dict:
    """Why the run failed (empty strings for a success): the mission's own
    causes (FailureCauses), "inside_r_I" when B came within r_I of an
    obstacle, "unknown" when nothing explains the failure; and the count
    of camera frames whose command was not finite."""
    from uam_drake.mission.outputs import FailureCauses
    r_I = scenario.controller.safety.inflation_radius
    inside = bool(summary["min_obstacle_distance"] < r_I)
    commands = np.hstack([np.asarray(result.base_command, float),
                          np.asarray(result.arm_command, float)])
    nonfinite = int(np.sum(~np.isfinite(commands).all(axis=1)))
    causes = []
    if not success:
        # (success is the stop's rule, StopSuccess: the summary's own
        # may differ for a run stopped at the target.)
        causes = [c for c in FailureCauses(result, scenario,
                                           dict(summary, success=False))
                  if not (stop == "target" and c[0] in _AFTER_TARGET)]
    if inside:
        causes.append(("inside_r_I", f"B came {summary['min_obstacle_distance']:.3f}"
                       f" m from an obstacle, inside r_I = {r_I:g} m"))
    if not success and not causes:
        causes.append(("unknown", "no cause found"))
    return dict(failure_reasons="; ".join(c for c, _ in causes),
                failure_detail=" | ".join(s for _, s in causes),
                inside_r_I=inside, nonfinite_commands=nonfinite)


@dataclass
class CampaignCase(SweepCase):
    """A run of a mixed campaign (see the module docstring); the sweep
    runs it as any SweepCase."""

    obstacle: str = "drawn"
    lens: str = "random"
    campaign: bool = True

    def Draw(self, base):
        return DrawCampaign(base, self)

    def DrawColumns(self, base, scenario) -> dict:
        return DrawColumns(scenario, CampaignDraw(self.seed),
                           len(base.station.obstacles))

    def OutcomeColumns(self, result, scenario, summary, success) -> dict:
        return OutcomeColumns(result, scenario, summary, success, self.stop)

    def Columns(self) -> tuple:
        return CAMPAIGN_COLUMNS
