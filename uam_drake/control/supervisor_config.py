"""Configuration of the mission supervisor (uam_drake.control.supervisor)
and of the success thresholds it and the mission's summary judge a servo
by. Every field carries its unit and meaning in the comment beside it; the
``Validate*`` functions raise ScenarioError naming the key. The period is
not here: the supervisor runs at the camera period. Imports only the
bottom of the package."""

import math
from dataclasses import dataclass, field

from uam_drake.errors import Require


@dataclass
class SuccessCriteria:
    """When a servo counts as converged (the paper: 5 cm and 0.026 rad)."""

    # Camera position error to the desired pose [m].
    position_tolerance: float = 0.05
    # Camera orientation error (angle of R_CdC) [rad].
    orientation_tolerance: float = 0.026


@dataclass
class FlightVolumeConfig:
    """Where the mission may send the vehicle. Every point it is sent to
    (the take-off point, the waypoints, the landing's return over the
    start, the servo's goal: the desired camera pose and the base pose the
    arm reaches it from at its initial configuration) is checked before
    flight against the ground, this box, the target rig and the static
    obstacles (r_I: controller.safety.inflation_radius), and refused with
    a ScenarioError naming the key (uam_drake.flight_bounds)."""

    # Lower and upper corners [x, y, z] of the box in W every such point
    # of B and of the camera (the start included) must lie in [m]; both
    # empty: the box around the rig (the next two fields).
    lower: list[float] = field(default_factory=list)
    upper: list[float] = field(default_factory=list)
    # That box: the rig's origin ± this along x and y [m] ...
    half_width: float = 5.0
    # ... from the ground up to this height [m].
    ceiling: float = 3.0
    # Lowest height of B above the ground (z = 0) at those points [m] (the
    # feet hang 0.21 m under B; a landed start is exempt).
    min_height: float = 0.4
    # Least distance of B at those points from the rig's surface [m] (the
    # rotor discs reach 0.34 m from B, the feet 0.30 m).
    rig_clearance: float = 0.35
    # Least distance of the camera's goal from the ground, the rig's
    # surface and the static obstacles' [m].
    camera_clearance: float = 0.1


@dataclass
class MissionConfig:
    """The mission supervisor (uam_drake.control.supervisor): take-off →
    approach along waypoints until the target is in view → servo until the
    camera-pose error is under the success thresholds → land. It runs at the camera period
    (1/``station.camera_rate``)."""

    # Take-off altitude of B above the start [m].
    takeoff_altitude: float = 1.0
    # Approach waypoints p_WB [m], flown in order after take-off; the
    # servo may start as soon as the target is in view.
    waypoints: list[list[float]] = field(default_factory=list)
    # Heading at the waypoints [deg]; empty: keep the start heading.
    waypoint_yaw_deg: list[float] = field(default_factory=list)
    # Where the mission may send the vehicle (checked before flight).
    flight_volume: FlightVolumeConfig = field(
        default_factory=FlightVolumeConfig)
    # Largest speed of the take-off, approach and hold phases [m/s].
    cruise_speed: float = 0.4
    # Position gain of those phases [1/s].
    position_gain: float = 0.8
    # Heading gain [1/s].
    yaw_gain: float = 1.0
    # A waypoint is reached within this distance [m].
    waypoint_tolerance: float = 0.1
    # Consecutive valid frames that make the target "in view".
    in_view_frames: int = 3
    # Consecutive frames under the success thresholds that end the servo.
    converged_frames: int = 10
    # The servo ends when the *estimated* error is under this fraction of
    # the success thresholds (a margin for the estimate's own error).
    convergence_margin: float = 0.8
    # Marker lost during the servo: hold, and abort (land) after this [s].
    lost_timeout: float = 5.0
    # The servo gives up (lands, unsuccessful) after this long [s].
    servo_timeout: float = 120.0
    # Landing descent speed [m/s].
    landing_speed: float = 0.3
    # Precision hold after convergence [s]: the servo keeps running this
    # long (after settling, below) before the landing; 0 lands at
    # convergence. The time to target stays the convergence time.
    hold_duration: float = 5.0
    # The hold starts once the estimated error has been under this fraction
    # of the success thresholds for `converged_frames` frames (settling)...
    hold_settle_fraction: float = 0.1
    # ...or after this long in the precision-hold phase [s].
    hold_settle_timeout: float = 15.0
    # The landing's first stage: the arm returns to its take-off (stowed)
    # pose at q̇ = stow_gain (q_stow − q_a) [1/s], at most stow_speed
    # [rad/s] per joint; stowed within stow_tolerance [rad] on every joint,
    # or given up after stow_timeout [s].
    stow_gain: float = 2.0
    stow_speed: float = 0.5
    stow_tolerance: float = 0.02
    stow_timeout: float = 5.0
    # Then the vehicle flies back over the take-off point (clear ground)
    # and descends once within landing_tolerance [m] of it horizontally.
    landing_tolerance: float = 0.05
    # ... or, if the safety task keeps it from getting there, descends
    # where it is after return_timeout [s] of the return.
    return_timeout: float = 20.0
    # The odometry counts as lost once its reading has not changed for this
    # long [s] in flight (a moving or hovering vehicle's reading always
    # changes, noise or none): the supervisor then hovers, and once the
    # reading has not changed for lost_timeout it lands where it is
    # (docs/faults.md).
    odometry_timeout: float = 0.25
    # An attitude reading further than this from the gyro's prediction
    # since the last accepted one is an outlier, replaced by the
    # prediction [rad] (uam_drake.control.attitude_gate).
    attitude_tolerance: float = 0.05
    # ... unless this many consecutive readings disagree: the reading is
    # then taken again (the prediction would drift) [frames].
    attitude_resync_frames: int = 10
    # Time constant of the gate's estimate of the gyro's constant bias,
    # removed from the body rate the controller flies on [s] (inf: none).
    gyro_bias_time_constant: float = 5.0


def ValidateSuccessCriteria(s: SuccessCriteria, p: str = "success"):
    Require(s.position_tolerance > 0, f"{p}.position_tolerance",
            "must be positive")
    Require(s.orientation_tolerance > 0, f"{p}.orientation_tolerance",
            "must be positive")


def ValidateMissionConfig(m: MissionConfig, p: str = "mission"):
    Require(m.takeoff_altitude > 0, f"{p}.takeoff_altitude",
            "must be positive")
    for i, w in enumerate(m.waypoints):
        Require(len(w) == 3, f"{p}.waypoints[{i}]",
                f"needs 3 entries [m], got {len(w)}")
    Require(len(m.waypoint_yaw_deg) in (0, len(m.waypoints)),
            f"{p}.waypoint_yaw_deg",
            "needs one heading per waypoint, or none")
    for name in ("cruise_speed", "position_gain", "yaw_gain",
                 "waypoint_tolerance", "lost_timeout", "servo_timeout",
                 "landing_speed", "stow_gain", "stow_speed", "stow_tolerance",
                 "stow_timeout", "landing_tolerance", "return_timeout",
                 "odometry_timeout", "attitude_tolerance",
                 "gyro_bias_time_constant"):
        Require(getattr(m, name) > 0, f"{p}.{name}", "must be positive")
    Require(m.in_view_frames >= 1, f"{p}.in_view_frames", "must be ≥ 1")
    Require(m.attitude_resync_frames >= 1, f"{p}.attitude_resync_frames",
            "must be ≥ 1")
    Require(0 < m.convergence_margin <= 1, f"{p}.convergence_margin",
            "must be in (0, 1]")
    Require(m.converged_frames >= 1, f"{p}.converged_frames",
            "must be ≥ 1")
    Require(0 <= m.hold_duration < math.inf, f"{p}.hold_duration",
            f"must be finite and ≥ 0 (0: no hold), got {m.hold_duration}")
    Require(0 < m.hold_settle_fraction <= 1, f"{p}.hold_settle_fraction",
            "must be in (0, 1]")
    ValidateFlightVolumeConfig(m.flight_volume, f"{p}.flight_volume")
    Require(0 <= m.hold_settle_timeout < math.inf,
            f"{p}.hold_settle_timeout",
            f"must be finite and ≥ 0 (0: no settling), got "
            f"{m.hold_settle_timeout}")


def ValidateFlightVolumeConfig(v: FlightVolumeConfig,
                               p: str = "mission.flight_volume"):
    """Ranges of the flight volume; the points the mission is sent to are
    checked against it by the scenario (uam_drake.flight_bounds)."""
    Require(len(v.lower) == len(v.upper), f"{p}.upper",
            "give both corners (lower and upper) or neither")
    if v.lower:
        Require(len(v.lower) == 3, f"{p}.lower",
                f"needs 3 entries [m], got {len(v.lower)}")
        Require(len(v.upper) == 3, f"{p}.upper",
                f"needs 3 entries [m], got {len(v.upper)}")
        Require(all(a < b for a, b in zip(v.lower, v.upper)), f"{p}.upper",
                f"must exceed lower on every axis, got lower {v.lower}, "
                f"upper {v.upper}")
    Require(0 < v.half_width < math.inf, f"{p}.half_width",
            f"must be finite and positive [m], got {v.half_width}")
    Require(0 < v.ceiling < math.inf, f"{p}.ceiling",
            f"must be finite and positive [m], got {v.ceiling}")
    Require(0 <= v.min_height < v.ceiling, f"{p}.min_height",
            f"must be in [0, ceiling = {v.ceiling}) m, got {v.min_height}")
    for name in ("rig_clearance", "camera_clearance"):
        value = getattr(v, name)
        Require(0 <= value < math.inf, f"{p}.{name}",
                f"must be finite and ≥ 0 m, got {value}")
