"""Configuration of the simulated UAM station
(:func:`uam_drake.assembly.station.MakeUamStation`): the models, the start,
the camera rate, the obstacles, the attitude loop and the arm servos; and of
the free camera (:class:`FreeCameraConfig`). Every field carries its unit
and meaning in the comment beside it; :func:`ValidateStationConfig` raises
ScenarioError naming the key. Imports only the bottom of the package and
the sensors' configuration."""

import math
from dataclasses import dataclass, field
from pathlib import Path

from uam_drake.errors import Require, ScenarioError
from uam_drake.geometry import CheckPose, Pose
from uam_drake.sensors.config import (
    StationSensorConfig, ValidateRenderer, ValidateStationSensorConfig)


@dataclass
class ObstacleKeyframe:
    """One keyframe of an obstacle's pose schedule."""

    # Time [s] (simulated, from the start of the run).
    time: float = 0.0
    # Position of the shape's centre in W at that time [m].
    translation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class ObstacleConfig:
    """An obstacle: static (collision and visual geometry welded to W), or
    scheduled — present only from ``appear_time`` until ``disappear_time``,
    or moving along ``path`` — and then a kinematically driven body
    (:mod:`uam_drake.plant.obstacle_schedule` describes the mechanism and
    its limits)."""

    # "box", "sphere" or "cylinder" (axis along the pose's z).
    shape: str = "cylinder"
    # box: [x, y, z] sizes; sphere: [radius]; cylinder: [radius, length] [m].
    size: list[float] = field(default_factory=lambda: [0.05, 2.0])
    # Pose of the shape's centre in W (with a path: its orientation only).
    pose: Pose = field(default_factory=lambda: Pose(
        translation=[1.0, 0.2, 1.0]))
    # Time it appears [s] (0: there from the start).
    appear_time: float = 0.0
    # Time it disappears [s] (negative: never).
    disappear_time: float = -1.0
    # Pose schedule: the centre's position interpolated linearly between
    # keyframes (times strictly increasing), held before the first and
    # after the last; empty: at pose.translation.
    path: list[ObstacleKeyframe] = field(default_factory=list)

    def scheduled(self) -> bool:
        """Whether it appears, disappears or moves (else it is static)."""
        return (self.appear_time > 0.0 or self.disappear_time >= 0.0
                or bool(self.path))

    def interval(self) -> tuple:
        """(appear, disappear) [s], disappear inf when it never does."""
        return (self.appear_time, self.disappear_time
                if self.disappear_time >= 0.0 else float("inf"))


@dataclass
class AttitudeLoopConfig:
    """The quadrotor's cascaded loop: body velocity ν_B and yaw rate → thrust
    and attitude set-points → rotor thrusts (uam_drake.plant.attitude_loop)."""

    # Update period [s] (500 Hz; at 1 kHz the velocity and yaw-rate step
    # responses and the moving arm's disturbance agree within 0.6 %, the
    # sub-milliradian hover attitude excursions within 27 %:
    # analysis/results/station_characterization.json, "fine_step").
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
    tracked by the explicit joint PD at the plant step."""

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
class RotorConfig:
    """The rotor model (uam_drake.plant.rotors). Off by default: the
    ideal rotors, whose thrust is the attitude loop's command at once
    (Drake's Propeller). On, each rotor's speed follows its command
    through a first-order lag with separate time constants for speeding up
    and slowing down (RotorS' motor model), thrust k_f ω² and drag moment
    within the speed limit, and the in-plane rotor drag."""

    # Model the motors (lag, speed limit); false: ideal rotors.
    dynamics: bool = False
    # Thrust constant k_f: thrust = k_f ω² [N s²/rad²] (RotorS Pelican).
    motor_constant: float = 9.9865e-6
    # Largest rotor speed [rad/s] (838: 7.0 N per rotor).
    max_rotor_speed: float = 838.0
    # Time constant of the speed lag when speeding up [s] (RotorS: 12.5 ms).
    time_constant_up: float = 0.0125
    # Time constant when slowing down [s] (RotorS: 25 ms).
    time_constant_down: float = 0.025
    # Rotor drag λ: in-plane force −λ ω v⊥ from the rotor's in-plane air
    # velocity v⊥ [N s²/(rad m)] (RotorS' multirotors: 8.06428e-5; 0: none).
    rotor_drag_coefficient: float = 0.0
    # Ground effect on the thrust (Cheeseman–Bennett) below one rotor
    # diameter above the ground.
    ground_effect: bool = False
    # Rotor radius [m] (the model's 10-inch propellers), for ground effect.
    rotor_radius: float = 0.127


@dataclass
class DragConfig:
    """Aerodynamic drag on the airframe, −½ ρ C_d A |v| v from the air
    velocity v relative to each body (uam_drake.plant.rotors_math)."""

    # Air density ρ [kg/m³].
    air_density: float = 1.225
    # Drag area C_d A of the quadrotor body along x_B, y_B, z_B [m²]
    # (zeros: no body drag).
    base_drag_area: list[float] = field(
        default_factory=lambda: [0.0, 0.0, 0.0])
    # Drag area C_d A of every arm link and of the camera [m²] (isotropic,
    # at the link's origin; 0: none).
    arm_link_drag_area: float = 0.0


# The strongest mean wind a scenario may give [m/s] (a gale, Beaufort 8).
MAX_WIND_SPEED = 20.0


@dataclass
class WindConfig:
    """The wind at the vehicle: a mean vector plus Dryden turbulence
    (MIL-F-8785C low-altitude form, uam_drake.plant.wind). Calm by
    default."""

    # Mean wind velocity in W [m/s] (the direction the air moves).
    mean_velocity: list[float] = field(
        default_factory=lambda: [0.0, 0.0, 0.0])
    # "none" or "dryden".
    turbulence: str = "none"
    # MIL-F-8785C's W20, the wind speed at 20 ft that sets the turbulence
    # intensities (σ_w = 0.1 W20) [m/s]; negative: the mean wind's
    # horizontal speed.
    w20: float = -1.0
    # Altitude at which the scale lengths and intensities are evaluated
    # [m]; the low-altitude model starts at 10 ft (3.048 m), below which it
    # is held (the vehicle flies lower).
    reference_altitude: float = 3.048
    # Update period of the turbulence filters [s].
    period: float = 0.01


@dataclass
class StationConfig:
    """The simulated UAM station (uam_drake.assembly.station.MakeUamStation)."""

    # The UAM model (package://uam_drake/... or a file path).
    uam_model: str = "package://uam_drake/uam.urdf"
    # The target rig model.
    target_model: str = "package://uam_drake/target_rig.sdf"
    # MultibodyPlant discrete step [s] (2 ms: against 1 ms, the responses
    # of the attitude loop's comment above).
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
    # Camera frame rate [Hz] (the intrinsics are `camera`): the one rate of
    # the mission's controller half (feature source, estimator,
    # task-priority controller and supervisor run at its period).
    camera_rate: float = 20.0
    # Delay from a frame's exposure to its delivery [s]: the image (and
    # the ground-truth features) of the exposure at t_k reach the
    # controller half at t_k + camera_latency, its updates shift by as
    # much (0: delivered at exposure).
    camera_latency: float = 0.0
    # Render the camera (off: `camera.rgb_image` is a blank image; for
    # ground-truth features and fast runs).
    render_camera: bool = True
    # The camera's render engine: "vtk" (Drake's RenderEngineVtk, needs no
    # display), "gl" (RenderEngineGl: faster, needs an X display such as
    # Xvfb) or "auto" (gl where an X display answers, else vtk).
    renderer: str = "auto"
    # Obstacles (static or scheduled, see ObstacleConfig).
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
    # The rotor model (off: ideal rotors).
    rotors: RotorConfig = field(default_factory=RotorConfig)
    # Airframe drag (none by default).
    drag: DragConfig = field(default_factory=DragConfig)
    # The wind (calm by default).
    wind: WindConfig = field(default_factory=WindConfig)
    # Errors of the measurement ports (exact by default).
    sensors: StationSensorConfig = field(default_factory=StationSensorConfig)
    # Show the simulation in Meshcat.
    meshcat: bool = False


def CheckModel(url: str, key: str):
    """Raises ScenarioError naming ``key`` unless ``url`` (package:// or a
    path) names an existing file."""
    try:
        from uam_drake.model import ResolveModelUrl
        path = Path(ResolveModelUrl(url)) if url.startswith("package://") \
            else Path(url)
    except Exception as e:  # Drake raises for an unknown package
        raise ScenarioError(f"'{key}': cannot resolve '{url}': {e}") from None
    Require(path.is_file(), key, f"model file '{url}' does not exist")


def CheckObstacleSchedule(obstacle: ObstacleConfig, key: str):
    """Raises ScenarioError naming the key of a bad appear/disappear time
    or path keyframe."""
    import math
    appear, disappear = obstacle.appear_time, obstacle.disappear_time
    Require(math.isfinite(appear) and appear >= 0.0, f"{key}.appear_time",
            f"must be a finite time ≥ 0 s, got {appear}")
    Require(disappear < 0.0 or disappear > appear, f"{key}.disappear_time",
            f"must be later than appear_time ({appear} s), or negative "
            f"(never), got {disappear}")
    previous = -math.inf
    for j, frame in enumerate(obstacle.path):
        k = f"{key}.path[{j}]"
        Require(math.isfinite(frame.time) and frame.time >= 0.0,
                f"{k}.time", f"must be a finite time ≥ 0 s, got {frame.time}")
        Require(frame.time > previous, f"{k}.time",
                f"keyframe times must increase strictly, got {frame.time} "
                f"after {previous}")
        previous = frame.time
        Require(len(frame.translation) == 3 and all(
            math.isfinite(v) for v in frame.translation),
            f"{k}.translation", "needs 3 finite entries [m]")


def ValidateStationConfig(st: StationConfig, p: str = "station"):
    CheckModel(st.uam_model, f"{p}.uam_model")
    CheckModel(st.target_model, f"{p}.target_model")
    Require(0 < st.time_step <= 0.01, f"{p}.time_step",
            f"must be in (0, 0.01] s, got {st.time_step}")
    Require(st.start in ("landed", "hovering"), f"{p}.start",
            f"must be 'landed' or 'hovering', got '{st.start}'")
    Require(len(st.initial_base_position) == 3,
            f"{p}.initial_base_position", "needs 3 entries [m]")
    Require(len(st.initial_arm_position_deg) in (0, 6),
            f"{p}.initial_arm_position_deg",
            "needs 6 entries [deg] or none (mid-range)")
    Require(st.payload_mass >= 0, f"{p}.payload_mass",
            f"must be ≥ 0 kg, got {st.payload_mass}")
    CheckPose(st.target_pose, f"{p}.target_pose")
    Require(st.camera_rate > 0, f"{p}.camera_rate", "must be positive")
    ValidateRenderer(st.renderer, f"{p}.renderer")
    Require(st.num_obstacle_vectors >= 1, f"{p}.num_obstacle_vectors",
            "must be ≥ 1")
    Require(st.obstacle_range > 0, f"{p}.obstacle_range",
            "must be positive")
    sizes = dict(box=3, sphere=1, cylinder=2)
    for i, obstacle in enumerate(st.obstacles):
        key = f"{p}.obstacles[{i}]"
        Require(obstacle.shape in sizes, f"{key}.shape",
                f"must be box, sphere or cylinder, got '{obstacle.shape}'")
        Require(len(obstacle.size) == sizes[obstacle.shape]
                and min(obstacle.size) > 0, f"{key}.size",
                f"a {obstacle.shape} needs {sizes[obstacle.shape]} "
                "positive sizes [m]")
        CheckPose(obstacle.pose, f"{key}.pose")
        CheckObstacleSchedule(obstacle, key)
    a = st.attitude_loop
    Require(0 < a.period <= 0.01, f"{p}.attitude_loop.period",
            "must be in (0, 0.01] s")
    for name in ("velocity_kp", "velocity_ki"):
        values = getattr(a, name)
        Require(len(values) == 3 and min(values) >= 0,
                f"{p}.attitude_loop.{name}", "needs 3 entries ≥ 0")
    for name in ("attitude_kp", "attitude_kd", "yaw_rate_kp",
                 "max_rotor_thrust", "min_thrust", "integral_limit"):
        Require(getattr(a, name) > 0, f"{p}.attitude_loop.{name}",
                "must be positive")
    Require(a.attitude_ki >= 0, f"{p}.attitude_loop.attitude_ki",
            "must be ≥ 0")
    # (Four rotors: the total thrust cannot exceed 4 max_rotor_thrust.)
    Require(a.min_thrust < 4 * a.max_rotor_thrust,
            f"{p}.attitude_loop.min_thrust",
            f"must be under the four rotors' 4 × max_rotor_thrust = "
            f"{4 * a.max_rotor_thrust:g} N, got {a.min_thrust}")
    Require(0 < a.max_tilt_deg < 80, f"{p}.attitude_loop.max_tilt_deg",
            "must be in (0, 80) deg")
    s = st.arm_servo
    Require(st.time_step <= s.period <= 0.05, f"{p}.arm_servo.period",
            f"must be between {p}.time_step and 0.05 s")
    for name in ("max_velocity", "max_acceleration", "kp", "kd"):
        Require(getattr(s, name) > 0, f"{p}.arm_servo.{name}",
                "must be positive")
    ValidateRotorConfig(st.rotors, f"{p}.rotors")
    ValidateDragConfig(st.drag, f"{p}.drag")
    ValidateWindConfig(st.wind, f"{p}.wind")
    ValidateStationSensorConfig(st.sensors, f"{p}.sensors")
    Require(st.camera_latency >= 0, f"{p}.camera_latency", "must be ≥ 0")


def ValidateRotorConfig(r: RotorConfig, p: str = "station.rotors"):
    for name in ("motor_constant", "max_rotor_speed", "time_constant_up",
                 "time_constant_down", "rotor_radius"):
        Require(getattr(r, name) > 0, f"{p}.{name}", "must be positive")
    Require(r.rotor_drag_coefficient >= 0, f"{p}.rotor_drag_coefficient",
            "must be ≥ 0")


def ValidateDragConfig(d: DragConfig, p: str = "station.drag"):
    Require(d.air_density > 0, f"{p}.air_density", "must be positive")
    Require(len(d.base_drag_area) == 3 and min(d.base_drag_area) >= 0,
            f"{p}.base_drag_area", "needs 3 entries ≥ 0 [m²]")
    Require(d.arm_link_drag_area >= 0, f"{p}.arm_link_drag_area",
            "must be ≥ 0")


def ValidateWindConfig(w: WindConfig, p: str = "station.wind"):
    Require(len(w.mean_velocity) == 3, f"{p}.mean_velocity",
            "needs 3 entries [m/s]")
    Require(math.hypot(*w.mean_velocity) <= MAX_WIND_SPEED,
            f"{p}.mean_velocity",
            f"must be at most {MAX_WIND_SPEED:g} m/s (no small multirotor "
            f"flies in more), got {math.hypot(*w.mean_velocity):.3g} m/s")
    Require(w.turbulence in ("none", "dryden"), f"{p}.turbulence",
            f"must be 'none' or 'dryden', got '{w.turbulence}'")
    if w.turbulence == "dryden":
        # The Dryden filters move the frozen turbulence past the vehicle
        # at the mean wind: they need one.
        Require(math.hypot(w.mean_velocity[0], w.mean_velocity[1]) >= 0.5,
                f"{p}.mean_velocity", "Dryden turbulence needs a mean "
                "horizontal wind of at least 0.5 m/s")
    Require(w.reference_altitude > 0, f"{p}.reference_altitude",
            "must be positive")
    Require(0 < w.period <= 0.1, f"{p}.period", "must be in (0, 0.1] s")


@dataclass
class FreeCameraConfig:
    """The free-flying camera experiment (paper Sec. V-A): a 6-DoF
    kinematic camera that integrates the commanded twist
    (:class:`uam_drake.plant.kinematic_camera.FreeCamera`)."""

    # Initial camera pose X_TC0.
    initial_pose: Pose = field(default_factory=lambda: Pose(
        translation=[0.15, -0.1, 0.85], rpy_deg=[-170.0, 8.0, 35.0]))
    # Simulated duration [s] (the paper's Sec. V-A uses 50).
    duration: float = 50.0
    # Camera frame rate [Hz]: the one rate of the experiment (the feature
    # source and the servo run at its period; the paper's Sec. V-A uses
    # 0.1 s).
    camera_rate: float = 10.0
    # The render engine of the rig camera (rendered feature sources):
    # "vtk", "gl" or "auto", as `station.renderer`.
    renderer: str = "auto"


def ValidateFreeCameraConfig(f: FreeCameraConfig, p: str = "free_camera"):
    CheckPose(f.initial_pose, f"{p}.initial_pose")
    Require(0 < f.duration < math.inf, f"{p}.duration",
            f"must be a finite number of seconds > 0, got {f.duration}")
    Require(f.camera_rate > 0, f"{p}.camera_rate", "must be positive")
    ValidateRenderer(f.renderer, f"{p}.renderer")
