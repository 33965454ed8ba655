"""Configuration of the simulated sensors: the disturbances on the
ground-truth features and the station's measurement errors. Every field
carries its unit and meaning in the comment beside it; the ``Validate*``
functions raise ScenarioError naming the key. Imports only the bottom of
the package and the configuration of perception.

``VisionConfig`` and ``ZoomConfig`` (where the features come from) are
perception's, in :mod:`uam_drake.vision.config`; deprecated here, they are
re-exported for the old import path."""

from dataclasses import dataclass

from uam_drake.errors import Require
from uam_drake.vision.config import (  # noqa: F401 (deprecated re-export)
    ValidateVisionConfig, VisionConfig, ZoomConfig)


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


# The camera's render engines (uam_drake.sensors.renderer): Drake's
# RenderEngineVtk, its RenderEngineGl (needs an X display), or "auto": gl
# where an X display answers, vtk otherwise.
RENDERERS = ("auto", "vtk", "gl")


def ValidateRenderer(name: str, key: str):
    """ScenarioError naming ``key`` unless ``name`` is one of
    :data:`RENDERERS` (whether gl can run here is checked where the camera
    is built: it depends on the machine, not the file)."""
    Require(name in RENDERERS, key,
            f"must be one of {', '.join(RENDERERS)}, got {name!r}")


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
