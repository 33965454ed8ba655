"""Configuration of the simulated sensors: the feature source, the zoom lens
and the disturbances on the features. Every field carries its unit and
meaning in the comment beside it; :func:`ValidateNoiseConfig` and
:func:`ValidateVisionConfig` raise ScenarioError naming the key. Imports only
the bottom of the package."""

from dataclasses import dataclass, field

from uam_drake.errors import Require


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
class StationSensorConfig:
    """Errors of the station's measurement ports (uam_drake.sensors.
    measurement_model): attitude and gyro noise and per-run bias at the
    IMU rate, and the position odometry at its own rate with noise and
    latency. Off by default (exact, immediate measurements); the values
    below are the model's when it is on (a motion-capture odometry)."""

    # Model the measurement errors; false: the exact state at once.
    enabled: bool = False
    # Rate of the attitude and gyro samples [Hz].
    imu_rate: float = 200.0
    # White noise on roll, pitch and yaw, standard deviation [rad].
    attitude_noise_std: float = 0.002
    # Per-run constant bias on roll, pitch and yaw, standard deviation of
    # its draw [rad].
    attitude_bias_std: float = 0.005
    # White noise on each gyro axis [rad/s].
    gyro_noise_std: float = 0.005
    # Per-run constant gyro bias, standard deviation of its draw [rad/s].
    gyro_bias_std: float = 0.002
    # Rate of the position odometry [Hz] (motion capture: 100).
    odometry_rate: float = 100.0
    # Delay from a position sample to its delivery [s] (motion capture:
    # 5 ms).
    odometry_latency: float = 0.005
    # White noise on each position coordinate [m] (motion capture: 1 mm).
    odometry_noise_std: float = 0.001


def ValidateStationSensorConfig(c: StationSensorConfig,
                                p: str = "station.sensors"):
    for name in ("imu_rate", "odometry_rate"):
        Require(0 < getattr(c, name) <= 1000, f"{p}.{name}",
                "must be in (0, 1000] Hz")
    for name in ("attitude_noise_std", "attitude_bias_std",
                 "gyro_noise_std", "gyro_bias_std", "odometry_noise_std"):
        Require(getattr(c, name) >= 0, f"{p}.{name}", "must be ≥ 0")
    Require(0 <= c.odometry_latency <= 0.5, f"{p}.odometry_latency",
            "must be in [0, 0.5] s")


def ValidateNoiseConfig(n: NoiseConfig, p: str = "noise"):
    Require(n.pixel_std >= 0, f"{p}.pixel_std", "must be ≥ 0")
    Require(0 <= n.focal_std_fraction < 0.5, f"{p}.focal_std_fraction",
            "must be in [0, 0.5)")
    Require(n.focal_step_factor > 0, f"{p}.focal_step_factor",
            "must be positive")


def ValidateVisionConfig(v: VisionConfig, p: str = "vision"):
    """Also normalizes ``feature_source`` (both spellings, as on the command
    line: "ground-truth" is "ground_truth")."""
    v.feature_source = v.feature_source.replace("-", "_")
    Require(v.feature_source in ("ground_truth", "rendered",
                                 "planar_marker"), f"{p}.feature_source",
            "must be 'ground_truth', 'rendered' or 'planar_marker', got "
            f"'{v.feature_source}'")
    Require(v.corner_refinement in ("edges", "subpix", "contour",
                                    "apriltag", "none"),
            f"{p}.corner_refinement",
            f"unknown refinement '{v.corner_refinement}'")
    z = v.zoom
    Require(z.profile in ("none", "step", "ramp", "sine"),
            f"{p}.zoom.profile",
            f"must be none, step, ramp or sine, got '{z.profile}'")
    Require(0.2 < z.factor < 5.0, f"{p}.zoom.factor",
            f"must be in (0.2, 5), got {z.factor}")
    Require(z.duration > 0, f"{p}.zoom.duration", "must be positive")
    Require(v.occlusion_duration >= 0, f"{p}.occlusion_duration",
            "must be ≥ 0")
    Require(z.period > 0, f"{p}.zoom.period", "must be positive")
