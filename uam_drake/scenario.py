"""Scenario configuration: dataclasses loaded with ``yaml_load_typed``.

Every field carries its unit and meaning in the comment beside it. A
scenario file is YAML whose keys mirror these dataclasses; anything not given
keeps the default written here. Unknown keys, values of the wrong type and
values out of range fail in :func:`LoadScenario` with a message that names the
key (for example ``servo.gain``).

Frames: T target, C camera optical frame (z out of the lens, x right,
y down). Poses are written ``X_TC`` = pose of C in T.
"""

import dataclasses
import typing
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform, RollPitchYaw

from uam_drake.control.controller_config import (
    TaskPriorityConfig, ValidateTaskPriorityConfig)
from uam_drake.errors import ScenarioError

DEFAULT_SCENARIO = "default.yaml"




@dataclass
class Pose:
    """A rigid pose: translation [m] and roll-pitch-yaw [deg] (Drake's
    RollPitchYaw, extrinsic X-Y-Z: R = Rz(yaw) Ry(pitch) Rx(roll))."""

    # Position of the child frame's origin in the parent frame [m].
    translation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Orientation as roll, pitch, yaw [deg].
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def ToRigidTransform(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(np.deg2rad(self.rpy_deg)),
                              np.asarray(self.translation, dtype=float))


@dataclass
class CameraIntrinsics:
    """The true camera. Only the simulated camera reads this; the
    uncalibrated controller never does (it knows only the principal point)."""

    # Image width [px].
    width: int = 640
    # Image height [px].
    height: int = 480
    # True focal length α [px] (a 10 mm lens on 12.5 µm pixels, as in
    # the paper's Sec. V-A).
    focal_length: float = 800.0
    # Principal point (u0, v0) [px], known to the controller.
    principal_point: list[float] = field(
        default_factory=lambda: [319.5, 239.5])


@dataclass
class TargetConfig:
    """The 3-D target points (non-planar; uncalibrated PnP needs ≥ 6)."""

    # "random": `num_points` points uniform in a box of half extents
    # `half_extent` about T's origin, drawn from the scenario seed (the
    # paper's "random set of target features"); "points": use `points`;
    # "rig": the corners of the ArUco target rig (uam_drake.vision.target).
    kind: str = "random"
    # Number of random points (≥ 6).
    num_points: int = 20
    # Half extents of the random-point box along T's x, y, z [m].
    half_extent: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.1])
    # Explicit points in T [m] for kind "points"; one [x, y, z] per point.
    points: list[list[float]] = field(default_factory=list)

    def Points(self, seed: int) -> np.ndarray:
        """Returns the (N, 3) target points in T [m]."""
        if self.kind == "points":
            return np.asarray(self.points, dtype=float).reshape(-1, 3)
        if self.kind == "rig":
            from uam_drake.vision.target import RigPoints
            return RigPoints()
        rng = np.random.default_rng([seed, 0x7A67])
        return rng.uniform(-1.0, 1.0, (self.num_points, 3)) * np.asarray(
            self.half_extent, dtype=float)


@dataclass
class NoiseConfig:
    """Disturbances applied by the simulated feature source."""

    # White noise on every pixel coordinate, standard deviation [px].
    pixel_std: float = 0.5
    # White noise on the true focal length, standard deviation as a fraction
    # of it (the paper's Fig. 2: 1 mm on a 10 mm lens = 0.1).
    focal_std_fraction: float = 0.0
    # Time of a step in the true focal length, as from a zoom [s]; negative
    # for none.
    focal_step_time: float = -1.0
    # Factor on the true focal length from `focal_step_time` on.
    focal_step_factor: float = 1.0


@dataclass
class FocalFilterConfig:
    """The scalar Kalman filter on α with innovation gating (beyond the
    paper); see uam_drake.vision.upnp.FocalLengthFilter."""

    # Initial standard deviation of α̂, as a fraction of the initial value.
    initial_std_fraction: float = 0.5
    # Floor of the random-walk standard deviation of α per √s, as a
    # fraction of α (the adapted value takes over when α truly varies).
    process_std_fraction: float = 0.002
    # Rate of the covariance-matching adaptation of the process noise, in
    # (0, 1]; 0 switches the adaptation off.
    adapt_rate: float = 0.2
    # Measurement standard deviation as a fraction of α, used when the
    # refinement gives no covariance.
    measurement_std_fraction: float = 0.03
    # Innovations beyond this many standard deviations are rejected.
    gate_sigma: float = 4.0
    # After this many consecutive rejections the filter re-initializes on the
    # newest measurement (follows a genuine step such as a zoom).
    reset_after: int = 3


@dataclass
class ServoConfig:
    """The image-based servo law v_c = −Λ J⁺ e (Eq. 9)."""

    # "uibvs": uncalibrated (UPnP + Eq. 8); "classical": classical IBVS
    # with the fixed focal length `assumed_focal_length`.
    method: str = "uibvs"
    # Λ_S = gain · I [1/s] (the paper's Sec. V-A uses 0.125).
    gain: float = 0.125
    # Control (and camera) period [s] (the paper's Sec. V-A uses 0.1).
    period: float = 0.1
    # α0 [px]: classical IBVS's fixed focal length, and UIBVS's initial
    # value of α̂ (s* starts from it; the filter starts from it).
    assumed_focal_length: float = 800.0
    # Desired camera pose X_TCd: pose of the camera in the target frame at
    # the goal.
    desired_camera_pose: Pose = field(default_factory=lambda: Pose(
        translation=[0.0, 0.0, 0.5], rpy_deg=[180.0, 0.0, 0.0]))
    # "reproject": s* is the desired pose projected with the current α̂
    # (α0 for classical IBVS), as in the paper; "teach": s* is the image
    # the real camera sees at the desired pose (teach-by-showing).
    desired_features: str = "reproject"
    # Classical IBVS depth in its interaction matrix: "pnp" (calibrated PnP
    # with α0), "ground_truth" (ground-truth depths), or "desired" (depths at the
    # desired pose, constant).
    classical_depth: str = "pnp"
    # Gauss–Newton refinement of (pose, α) after UPnP (beyond the paper).
    refine: bool = True
    # Kalman filter on α̂ (beyond the paper).
    focal_filter: bool = True
    # Parameters of the focal-length filter.
    filter: FocalFilterConfig = field(default_factory=FocalFilterConfig)
    # Linear speed limit on the commanded camera twist [m/s]; the whole
    # twist is scaled (direction kept) to respect both limits.
    max_linear_speed: float = 1.0
    # Angular speed limit on the commanded camera twist [rad/s].
    max_angular_speed: float = 1.0


@dataclass
class SuccessCriteria:
    """When a servo counts as converged (the paper: 5 cm and 0.026 rad)."""

    # Camera position error to the desired pose [m].
    position_tolerance: float = 0.05
    # Camera orientation error (angle of R_CdC) [rad].
    orientation_tolerance: float = 0.026


@dataclass
class FreeCameraConfig:
    """The free-flying camera experiment (paper Sec. V-A): a 6-DoF
    kinematic camera that integrates the commanded twist."""

    # Initial camera pose X_TC0.
    initial_pose: Pose = field(default_factory=lambda: Pose(
        translation=[0.15, -0.1, 0.85], rpy_deg=[-170.0, 8.0, 35.0]))
    # Simulated duration [s] (the paper's Sec. V-A uses 50).
    duration: float = 50.0


@dataclass
class ZoomConfig:
    """An unaccounted zoom applied to the camera image
    (uam_drake.sensors.zoom_lens)."""

    # "none", "step", "ramp" or "sine".
    profile: str = "none"
    # When the zoom starts [s].
    start_time: float = 10.0
    # Zoom factor: the final one for step and ramp, the peak 1 + (f − 1)
    # of the sine.
    factor: float = 1.2
    # Ramp duration [s].
    duration: float = 5.0
    # Sine period [s].
    period: float = 10.0


@dataclass
class VisionConfig:
    """Where the image features come from."""

    # "ground_truth": true projection of the target points plus noise (the
    # motion-capture stand-in); "rendered": the VTK camera and the ArUco
    # detector on the target rig; "planar_marker": the paper's own mode, one
    # planar marker plus virtual 3-D features (needs an intrinsic guess).
    feature_source: str = "ground_truth"
    # Corner refinement of the detector: "edges" (this project's edge-line
    # fit), or OpenCV's "subpix", "contour", "apriltag", "none".
    corner_refinement: str = "edges"
    # Marker id of the planar-marker mode.
    planar_marker_id: int = 7
    # The zoom lens between camera and detector (rendered sources only).
    zoom: ZoomConfig = field(default_factory=ZoomConfig)
    # A total occlusion of the target (a fault injection): from this time
    # [s] (negative: none) for `occlusion_duration` [s] no feature is seen.
    occlusion_start: float = -1.0
    # Length of the occlusion [s].
    occlusion_duration: float = 0.0


@dataclass
class ObstacleConfig:
    """A static obstacle (collision and visual geometry welded to W)."""

    # "box", "sphere" or "cylinder" (axis along the pose's z).
    shape: str = "cylinder"
    # box: [x, y, z] sizes; sphere: [radius]; cylinder: [radius, length] [m].
    size: list[float] = field(default_factory=lambda: [0.05, 2.0])
    # Pose of the shape's centre in W.
    pose: Pose = field(default_factory=lambda: Pose(
        translation=[1.0, 0.2, 1.0]))


@dataclass
class AttitudeLoopConfig:
    """The quadrotor's cascaded loop: body velocity ν_B and yaw rate → thrust
    and attitude set-points → rotor thrusts (uam_drake.plant.attitude_loop)."""

    # Update period [s] (500 Hz; at 1 kHz the station's responses —
    # hover drift, velocity and yaw-rate steps, arm disturbance — agree to
    # 3 digits, see analysis/results/station_characterization.json, at
    # 1.5× the cost).
    period: float = 0.002
    # Velocity-loop proportional gain per world axis x, y, z [1/s].
    velocity_kp: list[float] = field(default_factory=lambda: [2.5, 2.5, 4.0])
    # Velocity-loop integral gain per world axis [1/s²].
    velocity_ki: list[float] = field(default_factory=lambda: [1.0, 1.0, 2.0])
    # Bound on each component of the velocity-error integral [m].
    integral_limit: float = 1.0
    # Roll/pitch attitude stiffness [N m/rad].
    attitude_kp: float = 1.5
    # Roll/pitch rate damping [N m s/rad].
    attitude_kd: float = 0.2
    # Roll/pitch attitude integral gain [N m/(rad s)] (rejects the arm's
    # CoG torque).
    attitude_ki: float = 1.0
    # Yaw-rate gain [N m s/rad].
    yaw_rate_kp: float = 0.15
    # Largest tilt of the thrust from the vertical [deg].
    max_tilt_deg: float = 25.0
    # Largest thrust of one rotor [N] (RotorS Pelican motor: 7 N).
    max_rotor_thrust: float = 7.0
    # Smallest total thrust the velocity loop asks for [N].
    min_thrust: float = 1.0


@dataclass
class ArmServoConfig:
    """The arm joint servos: the velocity command integrated under bounds,
    tracked by the plant's PD-controlled actuators at the plant step."""

    # Bound on each joint's velocity [rad/s] (the model's limit is 2).
    max_velocity: float = 1.0
    # Bound on each joint's acceleration [rad/s²].
    max_acceleration: float = 4.0
    # Update period of the bounded integrator [s] (the joint PD runs at
    # the plant step; 5 ms keeps the reference smooth at a fifth of the
    # Python cost of 1 kHz).
    period: float = 0.005
    # PD stiffness of every joint actuator [N m/rad].
    kp: float = 20.0
    # PD damping of every joint actuator [N m s/rad].
    kd: float = 0.25


@dataclass
class StationConfig:
    """The simulated UAM station (uam_drake.plant.station.MakeUamStation)."""

    # The UAM model (package://uam_drake/... or a file path).
    uam_model: str = "package://uam_drake/uam.urdf"
    # The target rig model.
    target_model: str = "package://uam_drake/target_rig.sdf"
    # MultibodyPlant discrete step [s] (2 ms: the same responses as 1 ms
    # to 3 digits, 1.5× faster).
    time_step: float = 0.002
    # "landed": on its feet on the ground; "hovering": at
    # `initial_base_position` with hover thrust.
    start: str = "landed"
    # Initial base position p_WB [m] (z is ignored when landed).
    initial_base_position: list[float] = field(
        default_factory=lambda: [0.0, 0.0, 1.0])
    # Initial heading (yaw of B in W) [deg].
    initial_yaw_deg: float = 0.0
    # Initial arm joints q_a [deg]; empty for the mid-range pose.
    initial_arm_position_deg: list[float] = field(default_factory=list)
    # Extra point mass at the camera (a payload or gripper) [kg].
    payload_mass: float = 0.0
    # Pose of the target rig frame T in W.
    target_pose: Pose = field(default_factory=lambda: Pose(
        translation=[1.6, 0.0, 0.0], rpy_deg=[0.0, 0.0, 180.0]))
    # Camera frame rate [Hz] (the intrinsics are `camera`).
    camera_rate: float = 20.0
    # Render the camera (off: `camera.rgb_image` is a blank image; for
    # ground-truth features and fast runs).
    render_camera: bool = True
    # Static obstacles.
    obstacles: list[ObstacleConfig] = field(default_factory=list)
    # Number k of nearest-obstacle vectors on `obstacle_vectors`.
    num_obstacle_vectors: int = 1
    # Obstacle distances beyond this are reported as "none" [m].
    obstacle_range: float = 5.0
    # The attitude loop.
    attitude_loop: AttitudeLoopConfig = field(
        default_factory=AttitudeLoopConfig)
    # The arm servos.
    arm_servo: ArmServoConfig = field(default_factory=ArmServoConfig)
    # Show the simulation in Meshcat.
    meshcat: bool = False


@dataclass
class MissionConfig:
    """The mission supervisor (uam_drake.control.mission): take-off →
    approach along waypoints until the target is in view → servo until the
    camera-pose error is under the success thresholds → land."""

    # Take-off altitude of B above the start [m].
    takeoff_altitude: float = 1.0
    # Approach waypoints p_WB [m], flown in order after take-off; the
    # servo may start as soon as the target is in view.
    waypoints: list[list[float]] = field(default_factory=list)
    # Heading at the waypoints [deg]; empty: keep the start heading.
    waypoint_yaw_deg: list[float] = field(default_factory=list)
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
    # Control period of the supervisor [s] (the camera period).
    period: float = 0.05


@dataclass
class MavlinkConfig:
    """The autopilot link of the hardware station (uam_drake.hardware)."""

    # pymavlink connection string of the companion side, e.g.
    # "udpin:0.0.0.0:14540" (listen), "udpout:10.0.0.2:14557",
    # "tcp:127.0.0.1:5760" or a serial device "/dev/ttyAMA0".
    connection: str = "udpin:127.0.0.1:14540"
    # Serial baud rate (serial connections only).
    baudrate: int = 921600
    # "px4" (offboard, custom main mode 6) or "ardupilot" (GUIDED, mode 4).
    autopilot: str = "px4"
    # Our MAVLink system and component ids (191: onboard computer).
    source_system: int = 1
    source_component: int = 191
    # The autopilot's system and component ids.
    target_system: int = 1
    target_component: int = 1
    # Requested ATTITUDE (at least 50) and LOCAL_POSITION_NED rates [Hz].
    attitude_rate: float = 100.0
    position_rate: float = 50.0
    # Velocity set-point stream rate [Hz] (PX4 needs > 2 Hz).
    setpoint_rate: float = 20.0
    # Zero velocity after this long without a controller update [s] (0.25:
    # the zero reaches the vehicle within 0.3 s of the last update, with
    # the stream period and transport included).
    setpoint_watchdog: float = 0.25
    # Unhealthy when the autopilot heartbeat is older than this [s].
    heartbeat_timeout: float = 3.0
    # Unhealthy when ATTITUDE is older than this [s].
    attitude_timeout: float = 0.25
    # Set-points streamed before arming and switching mode [s] (PX4 needs
    # more than 1 s).
    preflight_stream: float = 1.5
    # Arm and switch to offboard/GUIDED ourselves (false: wait for the
    # pilot to do it, then follow).
    engage: bool = True
    # Pose in W of the autopilot's local frame L, expressed z-up: L's x is
    # north, y west, z up, with its origin at the NED origin.
    local_frame: Pose = field(default_factory=Pose)


@dataclass
class ArmBusConfig:
    """The arm's Dynamixel Protocol 2.0 bus (X-series control table)."""

    # Serial device of the bus (a U2D2, or the SITL's pseudo-terminal).
    device: str = "/dev/ttyUSB0"
    baudrate: int = 1000000
    # Dynamixel ids of joints 1..6.
    ids: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5, 6])
    # +1 or -1 per joint: the servo's positive sense against the model's.
    directions: list[int] = field(default_factory=lambda: [1] * 6)
    # Present-position ticks at joint angle 0.
    zero_ticks: list[int] = field(default_factory=lambda: [2048] * 6)
    # "velocity" (goal velocity, operating mode 1) or "position" (goal
    # position integrated from the command, operating mode 3).
    mode: str = "velocity"


@dataclass
class CameraCaptureConfig:
    """The hardware camera (cv2.VideoCapture)."""

    # A device index ("0"), a stream URL ("http://…/stream.mjpg",
    # "rtsp://…"), a video file, or an image-sequence pattern
    # ("frames/%04d.png") for replay.
    source: str = "0"
    # Replay pace for files [frames/s]; 0 uses the file's own rate.
    fps: float = 0.0
    # Loop a replayed file at its end.
    loop: bool = False


@dataclass
class HardwareConfig:
    """The hardware station (``HardwareStation(scenario)``,
    ``uam-drake deploy``). Intrinsics are never needed; the image size must
    match ``camera.width``/``camera.height``."""

    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    arm_bus: ArmBusConfig = field(default_factory=ArmBusConfig)
    camera: CameraCaptureConfig = field(default_factory=CameraCaptureConfig)
    # Stop the deployment after this long [s]; 0 runs until the mission
    # is landed or interrupted.
    duration: float = 0.0


@dataclass
class Scenario:
    """The whole configuration of one run."""

    # Seed of every random draw in the run (target points, pixel noise,
    # focal noise).
    seed: int = 0
    # The true camera intrinsics.
    camera: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    # The target points.
    target: TargetConfig = field(default_factory=TargetConfig)
    # Disturbances on the features.
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    # The servo law.
    servo: ServoConfig = field(default_factory=ServoConfig)
    # Convergence thresholds.
    success: SuccessCriteria = field(default_factory=SuccessCriteria)
    # The free-camera experiment.
    free_camera: FreeCameraConfig = field(default_factory=FreeCameraConfig)
    # The simulated UAM station.
    station: StationConfig = field(default_factory=StationConfig)
    # The feature source.
    vision: VisionConfig = field(default_factory=VisionConfig)
    # The mission supervisor.
    mission: MissionConfig = field(default_factory=MissionConfig)
    # The task-priority controller.
    controller: TaskPriorityConfig = field(default_factory=TaskPriorityConfig)
    # The hardware station and deployment (unused in simulation).
    hardware: HardwareConfig = field(default_factory=HardwareConfig)


# ----------------------------------------------------------------------------
# Loading and validation.

def _check_types(schema, data, path: str):
    """Walks raw YAML data against the dataclass ``schema``, raising
    ScenarioError naming the first unknown key or mistyped value."""
    hints = typing.get_type_hints(schema)
    if not isinstance(data, dict):
        raise ScenarioError(
            f"{path or 'scenario'}: expected a mapping of "
            f"{schema.__name__} fields, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(schema)}
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in names:
            raise ScenarioError(
                f"unknown key '{where}' (known keys of {schema.__name__}: "
                f"{', '.join(sorted(names))})")
        _check_value(hints[key], value, where)


def _check_value(kind, value, where):
    origin = typing.get_origin(kind)
    if dataclasses.is_dataclass(kind):
        _check_types(kind, value, where)
    elif origin is list:
        if not isinstance(value, list):
            raise ScenarioError(f"'{where}': expected a list, got {value!r}")
        (item,) = typing.get_args(kind)
        for i, v in enumerate(value):
            _check_value(item, v, f"{where}[{i}]")
    elif kind is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"'{where}': expected true or false, "
                                f"got {value!r}")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"'{where}': expected an integer, "
                                f"got {value!r}")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"'{where}': expected a number, got {value!r}")
        if not np.isfinite(value):
            raise ScenarioError(f"'{where}': must be finite, got {value!r}")
    elif kind is str:
        if not isinstance(value, str):
            raise ScenarioError(f"'{where}': expected a string, "
                                f"got {value!r}")


def _require(condition, key, message):
    if not condition:
        raise ScenarioError(f"'{key}': {message}")


def _check_pose(pose: Pose, key: str):
    _require(len(pose.translation) == 3, f"{key}.translation",
             f"needs 3 entries, got {len(pose.translation)}")
    _require(len(pose.rpy_deg) == 3, f"{key}.rpy_deg",
             f"needs 3 entries, got {len(pose.rpy_deg)}")


def ValidateScenario(s: Scenario) -> Scenario:
    """Checks ranges and choices; raises ScenarioError naming the key."""
    c = s.camera
    _require(c.width > 0, "camera.width", f"must be positive, got {c.width}")
    _require(c.height > 0, "camera.height",
             f"must be positive, got {c.height}")
    _require(c.focal_length > 0, "camera.focal_length",
             f"must be positive, got {c.focal_length}")
    _require(len(c.principal_point) == 2, "camera.principal_point",
             "needs 2 entries (u0, v0)")
    t = s.target
    _require(t.kind in ("random", "points", "rig"), "target.kind",
             f"must be 'random', 'points' or 'rig', got '{t.kind}'")
    if t.kind == "random":
        _require(t.num_points >= 6, "target.num_points",
                 f"uncalibrated PnP needs at least 6 points, "
                 f"got {t.num_points}")
        _require(len(t.half_extent) == 3 and min(t.half_extent) > 0,
                 "target.half_extent", "needs 3 positive entries [m]")
    elif t.kind == "points":
        _require(len(t.points) >= 6, "target.points",
                 f"needs at least 6 points, got {len(t.points)}")
        for i, p in enumerate(t.points):
            _require(len(p) == 3, f"target.points[{i}]",
                     f"needs 3 entries, got {len(p)}")
    n = s.noise
    _require(n.pixel_std >= 0, "noise.pixel_std", "must be ≥ 0")
    _require(0 <= n.focal_std_fraction < 0.5, "noise.focal_std_fraction",
             "must be in [0, 0.5)")
    _require(n.focal_step_factor > 0, "noise.focal_step_factor",
             "must be positive")
    v = s.servo
    _require(v.method in ("uibvs", "classical"), "servo.method",
             f"must be 'uibvs' or 'classical', got '{v.method}'")
    _require(v.gain > 0, "servo.gain", f"must be positive, got {v.gain}")
    _require(v.period > 0, "servo.period",
             f"must be positive, got {v.period}")
    _require(v.assumed_focal_length > 0, "servo.assumed_focal_length",
             "must be positive")
    _check_pose(v.desired_camera_pose, "servo.desired_camera_pose")
    _require(v.desired_features in ("reproject", "teach"),
             "servo.desired_features",
             f"must be 'reproject' or 'teach', got '{v.desired_features}'")
    _require(v.classical_depth in ("pnp", "ground_truth", "desired"),
             "servo.classical_depth",
             f"must be 'pnp', 'ground_truth' or 'desired', got "
             f"'{v.classical_depth}'")
    _require(v.max_linear_speed > 0, "servo.max_linear_speed",
             "must be positive")
    _require(v.max_angular_speed > 0, "servo.max_angular_speed",
             "must be positive")
    f = v.filter
    _require(f.initial_std_fraction > 0, "servo.filter.initial_std_fraction",
             "must be positive")
    _require(f.process_std_fraction >= 0,
             "servo.filter.process_std_fraction", "must be ≥ 0")
    _require(f.measurement_std_fraction > 0,
             "servo.filter.measurement_std_fraction", "must be positive")
    _require(0 <= f.adapt_rate <= 1, "servo.filter.adapt_rate",
             "must be in [0, 1]")
    _require(f.gate_sigma > 0, "servo.filter.gate_sigma", "must be positive")
    _require(f.reset_after >= 1, "servo.filter.reset_after", "must be ≥ 1")
    _require(s.success.position_tolerance > 0, "success.position_tolerance",
             "must be positive")
    _require(s.success.orientation_tolerance > 0,
             "success.orientation_tolerance", "must be positive")
    _check_pose(s.free_camera.initial_pose, "free_camera.initial_pose")
    _validate_station(s.station)
    _validate_vision(s)
    _validate_hardware(s.hardware)
    _validate_mission(s.mission)
    ValidateTaskPriorityConfig(s.controller, "controller")
    _require(s.free_camera.duration > 0, "free_camera.duration",
             "must be positive")
    return s


def _check_model(url: str, key: str):
    try:
        from uam_drake.model import ResolveModelUrl
        path = Path(ResolveModelUrl(url)) if url.startswith("package://") \
            else Path(url)
    except Exception as e:  # Drake raises for an unknown package
        raise ScenarioError(f"'{key}': cannot resolve '{url}': {e}") from None
    _require(path.is_file(), key, f"model file '{url}' does not exist")


def _validate_mission(m: MissionConfig):
    _require(m.takeoff_altitude > 0, "mission.takeoff_altitude",
             "must be positive")
    for i, w in enumerate(m.waypoints):
        _require(len(w) == 3, f"mission.waypoints[{i}]",
                 f"needs 3 entries [m], got {len(w)}")
    _require(len(m.waypoint_yaw_deg) in (0, len(m.waypoints)),
             "mission.waypoint_yaw_deg",
             "needs one heading per waypoint, or none")
    for name in ("cruise_speed", "position_gain", "yaw_gain",
                 "waypoint_tolerance", "lost_timeout", "servo_timeout",
                 "landing_speed", "period"):
        _require(getattr(m, name) > 0, f"mission.{name}", "must be positive")
    _require(m.in_view_frames >= 1, "mission.in_view_frames", "must be ≥ 1")
    _require(0 < m.convergence_margin <= 1, "mission.convergence_margin",
             "must be in (0, 1]")
    _require(m.converged_frames >= 1, "mission.converged_frames",
             "must be ≥ 1")


def _validate_vision(s: Scenario):
    v = s.vision
    # Both spellings, as on the command line: "ground-truth" is
    # "ground_truth".
    v.feature_source = v.feature_source.replace("-", "_")
    _require(v.feature_source in ("ground_truth", "rendered",
                                  "planar_marker"), "vision.feature_source",
             "must be 'ground_truth', 'rendered' or 'planar_marker', got "
             f"'{v.feature_source}'")
    _require(v.corner_refinement in ("edges", "subpix", "contour",
                                     "apriltag", "none"),
             "vision.corner_refinement",
             f"unknown refinement '{v.corner_refinement}'")
    if v.feature_source != "ground_truth":
        _require(s.target.kind == "rig", "target.kind",
                 f"the '{v.feature_source}' feature source sees the ArUco "
                 "rig: set target.kind: rig")
    z = v.zoom
    _require(z.profile in ("none", "step", "ramp", "sine"),
             "vision.zoom.profile",
             f"must be none, step, ramp or sine, got '{z.profile}'")
    _require(0.2 < z.factor < 5.0, "vision.zoom.factor",
             f"must be in (0.2, 5), got {z.factor}")
    _require(z.duration > 0, "vision.zoom.duration", "must be positive")
    _require(v.occlusion_duration >= 0, "vision.occlusion_duration",
             "must be ≥ 0")
    _require(z.period > 0, "vision.zoom.period", "must be positive")


def _validate_station(st: StationConfig):
    _check_model(st.uam_model, "station.uam_model")
    _check_model(st.target_model, "station.target_model")
    _require(0 < st.time_step <= 0.01, "station.time_step",
             f"must be in (0, 0.01] s, got {st.time_step}")
    _require(st.start in ("landed", "hovering"), "station.start",
             f"must be 'landed' or 'hovering', got '{st.start}'")
    _require(len(st.initial_base_position) == 3,
             "station.initial_base_position", "needs 3 entries [m]")
    _require(len(st.initial_arm_position_deg) in (0, 6),
             "station.initial_arm_position_deg",
             "needs 6 entries [deg] or none (mid-range)")
    _require(st.payload_mass >= 0, "station.payload_mass",
             f"must be ≥ 0 kg, got {st.payload_mass}")
    _check_pose(st.target_pose, "station.target_pose")
    _require(st.camera_rate > 0, "station.camera_rate", "must be positive")
    _require(st.num_obstacle_vectors >= 1, "station.num_obstacle_vectors",
             "must be ≥ 1")
    _require(st.obstacle_range > 0, "station.obstacle_range",
             "must be positive")
    sizes = dict(box=3, sphere=1, cylinder=2)
    for i, obstacle in enumerate(st.obstacles):
        key = f"station.obstacles[{i}]"
        _require(obstacle.shape in sizes, f"{key}.shape",
                 f"must be box, sphere or cylinder, got '{obstacle.shape}'")
        _require(len(obstacle.size) == sizes[obstacle.shape]
                 and min(obstacle.size) > 0, f"{key}.size",
                 f"a {obstacle.shape} needs {sizes[obstacle.shape]} "
                 "positive sizes [m]")
        _check_pose(obstacle.pose, f"{key}.pose")
    a = st.attitude_loop
    _require(0 < a.period <= 0.01, "station.attitude_loop.period",
             "must be in (0, 0.01] s")
    for name in ("velocity_kp", "velocity_ki"):
        values = getattr(a, name)
        _require(len(values) == 3 and min(values) >= 0,
                 f"station.attitude_loop.{name}", "needs 3 entries ≥ 0")
    for name in ("attitude_kp", "attitude_kd", "yaw_rate_kp",
                 "max_rotor_thrust", "min_thrust", "integral_limit"):
        _require(getattr(a, name) > 0, f"station.attitude_loop.{name}",
                 "must be positive")
    _require(a.attitude_ki >= 0, "station.attitude_loop.attitude_ki",
             "must be ≥ 0")
    _require(0 < a.max_tilt_deg < 80, "station.attitude_loop.max_tilt_deg",
             "must be in (0, 80) deg")
    s = st.arm_servo
    _require(st.time_step <= s.period <= 0.05, "station.arm_servo.period",
             "must be between station.time_step and 0.05 s")
    for name in ("max_velocity", "max_acceleration", "kp", "kd"):
        _require(getattr(s, name) > 0, f"station.arm_servo.{name}",
                 "must be positive")


def _validate_hardware(h: HardwareConfig):
    m = h.mavlink
    _require(m.autopilot in ("px4", "ardupilot"), "hardware.mavlink.autopilot",
             f"must be 'px4' or 'ardupilot', got '{m.autopilot}'")
    _require(bool(m.connection), "hardware.mavlink.connection",
             "must not be empty")
    for name in ("source_system", "source_component", "target_system",
                 "target_component"):
        _require(0 <= getattr(m, name) <= 255, f"hardware.mavlink.{name}",
                 "must be in [0, 255]")
    for name in ("attitude_rate", "position_rate", "setpoint_rate",
                 "setpoint_watchdog", "heartbeat_timeout", "attitude_timeout",
                 "baudrate"):
        _require(getattr(m, name) > 0, f"hardware.mavlink.{name}",
                 "must be positive")
    _require(m.attitude_rate >= 50, "hardware.mavlink.attitude_rate",
             "must be at least 50 Hz (the attitude is the gyro of the "
             "servo's ϖ compensation; 0.25 s staleness fails the link)")
    _require(m.setpoint_rate > 2, "hardware.mavlink.setpoint_rate",
             "must be above 2 Hz (PX4 leaves offboard below)")
    _require(m.preflight_stream >= 1.0, "hardware.mavlink.preflight_stream",
             "must be at least 1 s (PX4 offboard rule)")
    _check_pose(m.local_frame, "hardware.mavlink.local_frame")
    a = h.arm_bus
    _require(len(a.ids) == 6 and len(set(a.ids)) == 6
             and all(0 <= i <= 252 for i in a.ids), "hardware.arm_bus.ids",
             "needs 6 distinct ids in [0, 252]")
    _require(len(a.directions) == 6 and all(d in (-1, 1) for d in a.directions),
             "hardware.arm_bus.directions", "needs 6 entries, each +1 or -1")
    _require(len(a.zero_ticks) == 6, "hardware.arm_bus.zero_ticks",
             "needs 6 entries")
    _require(a.mode in ("velocity", "position"), "hardware.arm_bus.mode",
             f"must be 'velocity' or 'position', got '{a.mode}'")
    _require(a.baudrate > 0, "hardware.arm_bus.baudrate", "must be positive")
    _require(bool(h.camera.source), "hardware.camera.source",
             "must not be empty")
    _require(h.camera.fps >= 0, "hardware.camera.fps", "must be ≥ 0")
    _require(h.duration >= 0, "hardware.duration", "must be ≥ 0 s")


def ScenarioDirectory() -> Path:
    """The folder of the scenario files shipped with the package."""
    return Path(str(files("uam_drake.scenarios")))


def LoadScenario(filename=None, *, text: str = None) -> Scenario:
    """Loads a scenario from ``filename`` or from YAML ``text``; with
    neither, the shipped default. Keys not given keep their defaults. A
    bare file name that is not in the working folder is looked up among
    the shipped scenarios.

    Raises:
        ScenarioError: the file is missing or unreadable, is not YAML, or
            has an unknown key or a bad value; the message names the file
            (when there is one) and the key.
    """
    if filename is not None and text is not None:
        raise ValueError("give filename or text, not both")
    if filename is None and text is None:
        filename = ScenarioDirectory() / DEFAULT_SCENARIO
    source = None
    if filename is not None:
        path = Path(filename)
        if not path.is_file():
            shipped = ScenarioDirectory() / path.name
            if path.parent == Path(".") and shipped.is_file():
                path = shipped
            elif path.is_dir():
                raise ScenarioError(f"{filename}: is a folder, not a "
                                    "scenario file")
            else:
                names = ", ".join(p.name for p in ShippedScenarios())
                raise ScenarioError(f"{filename}: no such scenario file "
                                    f"(shipped: {names})")
        source = str(filename)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            reason = getattr(e, "strerror", None) or str(e)
            raise ScenarioError(f"{filename}: cannot read: {reason}"
                                ) from None
    try:
        return _ParseScenario(text)
    except ScenarioError as e:
        if source is None:
            raise
        raise ScenarioError(f"{source}: {e}") from None


def _ParseScenario(text: str) -> Scenario:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = (f"line {mark.line + 1}, column {mark.column + 1}: "
                 if mark is not None else "")
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ScenarioError(f"{where}not valid YAML: {problem}") from None
    if data is None:
        data = {}
    _check_types(Scenario, data, "")
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text or "{}",
                                   defaults=Scenario())
    except RuntimeError as e:      # what _check_types did not foresee
        raise ScenarioError(" ".join(str(e).split())) from None
    return ValidateScenario(scenario)


def WithFeatureSource(scenario: Scenario, feature_source: str = None
                      ) -> Scenario:
    """Sets ``vision.feature_source`` when given ("ground-truth" is read as
    "ground_truth") and, when the source is ground truth, switches the
    station camera off: nothing reads its image then. Returns the scenario
    (changed in place)."""
    if feature_source is not None:
        scenario.vision.feature_source = feature_source.replace("-", "_")
    if scenario.vision.feature_source == "ground_truth":
        scenario.station.render_camera = False
    return scenario


def ShippedScenarios() -> list[Path]:
    """Every scenario file shipped in ``uam_drake/scenarios``."""
    return sorted(ScenarioDirectory().glob("*.yaml"))
