"""Configuration of the simulated sensors: the disturbances on the
ground-truth features and the station's measurement errors. Every field
carries its unit and meaning in the comment beside it; the ``Validate*``
functions raise ScenarioError naming the key. Imports only the bottom of
the package and the configuration of perception.

``VisionConfig`` and ``ZoomConfig`` (where the features come from) are
perception's, in :mod:`uam_drake.vision.config`; deprecated here, they are
re-exported for the old import path."""

from dataclasses import dataclass, field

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


# ----------------------------------------------------------------------------
# Fault injection (simulation only): the ``faults`` section. Every fault is
# off while its ``start`` is negative; on, it acts in [start, start +
# duration) of simulated time, with its random draws seeded from the
# scenario seed. docs/faults.md gives each one's safe response.

@dataclass
class FrameDropFault:
    """Camera frames lost at random: a lost frame never reaches the
    detector, so the feature path delivers the previous frame again."""

    # Start of the window of drops [s]; negative: off.
    start: float = -1.0
    # Length of the window [s].
    duration: float = 0.0
    # Probability that a frame of the window is lost, each frame drawn on
    # its own [-].
    rate: float = 0.0


@dataclass
class FrameFreezeFault:
    """The camera repeats one frame for a while (a stuck driver buffer):
    the feature path delivers the frame before ``start`` throughout."""

    # Start of the freeze [s]; negative: off.
    start: float = -1.0
    # Length of the freeze [s].
    duration: float = 0.0


@dataclass
class HiddenMarkersFault:
    """Some of the rig's markers are not seen for a while (covered, in
    glare)."""

    # Start [s]; negative: off.
    start: float = -1.0
    # Length [s].
    duration: float = 0.0
    # Ids of the hidden rig markers.
    ids: list[int] = field(default_factory=list)


@dataclass
class FalseDetectionFault:
    """A wrong detection of one rig marker for a while: "shift" moves its
    corners off their true image (a mis-fitted quad), "phantom" reports
    the marker where it is not (a look-alike elsewhere in the image)."""

    # Start [s]; negative: off.
    start: float = -1.0
    # Length [s].
    duration: float = 0.0
    # Id of the rig marker detected wrongly.
    marker_id: int = 0
    # "shift" or "phantom".
    kind: str = "shift"
    # shift: how far every corner moves, along one seeded direction [px];
    # phantom: the side of the phantom square, placed at a seeded spot of
    # the image [px].
    pixels: float = 20.0


@dataclass
class OdometryGapFault:
    """The position odometry stops updating for a while (its last sample
    is held, as a driver does when its source goes quiet)."""

    # Start [s]; negative: off.
    start: float = -1.0
    # Length [s].
    duration: float = 0.0


@dataclass
class AttitudeSpikeFault:
    """Outliers in the attitude measurement: in a camera frame drawn with
    probability ``rate`` the roll-pitch-yaw reading is off by
    ``magnitude`` about a seeded axis for that frame."""

    # Start of the window of spikes [s]; negative: off.
    start: float = -1.0
    # Length of the window [s].
    duration: float = 0.0
    # Probability that a camera frame of the window carries a spike [-].
    rate: float = 0.0
    # Size of a spike, the norm of the roll-pitch-yaw error [rad].
    magnitude: float = 0.3


@dataclass
class FaultConfig:
    """The injected faults of a simulated run, each off by default."""

    # Camera frames lost at random.
    frame_drops: FrameDropFault = field(default_factory=FrameDropFault)
    # One camera frame repeated for a while.
    frame_freeze: FrameFreezeFault = field(default_factory=FrameFreezeFault)
    # A subset of the rig's markers unseen for a while.
    hidden_markers: HiddenMarkersFault = field(
        default_factory=HiddenMarkersFault)
    # A wrong detection of one marker for a while.
    false_detection: FalseDetectionFault = field(
        default_factory=FalseDetectionFault)
    # The position odometry silent for a while.
    odometry_gap: OdometryGapFault = field(default_factory=OdometryGapFault)
    # Outliers in the attitude measurement.
    attitude_spikes: AttitudeSpikeFault = field(
        default_factory=AttitudeSpikeFault)


FEATURE_FAULTS = ("frame_drops", "frame_freeze", "hidden_markers",
                  "false_detection")
FAULT_NAMES = FEATURE_FAULTS + ("odometry_gap", "attitude_spikes")


def FaultOn(fault) -> bool:
    """Whether a fault of the ``faults`` section is switched on."""
    return fault.start >= 0.0


def FaultActive(fault, t: float) -> bool:
    """Whether a fault acts at time ``t`` [s]: on, and t in its window."""
    return fault.start >= 0.0 and fault.start <= t < (fault.start
                                                      + fault.duration)


def FeatureFaultsOn(c: FaultConfig) -> bool:
    """Whether any fault of the feature path is on."""
    return any(FaultOn(getattr(c, name)) for name in FEATURE_FAULTS)


def ValidateFaultConfig(c: FaultConfig, p: str = "faults"):
    """Ranges of the ``faults`` section; the marker ids are checked against
    the target by the scenario (they need the rig)."""
    for name in FAULT_NAMES:
        fault = getattr(c, name)
        if not FaultOn(fault):
            continue
        Require(fault.duration > 0, f"{p}.{name}.duration",
                f"must be positive when the fault is on (start ≥ 0), got "
                f"{fault.duration}")
    for name in ("frame_drops", "attitude_spikes"):
        fault = getattr(c, name)
        if FaultOn(fault):
            Require(0 < fault.rate <= 1, f"{p}.{name}.rate",
                    f"must be in (0, 1] when the fault is on, got "
                    f"{fault.rate}")
    spikes = c.attitude_spikes
    Require(0 < spikes.magnitude <= 3.14159, f"{p}.attitude_spikes.magnitude",
            f"must be in (0, π] rad, got {spikes.magnitude}")
    hidden = c.hidden_markers
    if FaultOn(hidden):
        Require(len(hidden.ids) > 0, f"{p}.hidden_markers.ids",
                "must name at least one marker when the fault is on")
        Require(len(set(hidden.ids)) == len(hidden.ids),
                f"{p}.hidden_markers.ids", f"repeats an id: {hidden.ids}")
    false = c.false_detection
    Require(false.kind in ("shift", "phantom"), f"{p}.false_detection.kind",
            f"must be 'shift' or 'phantom', got '{false.kind}'")
    Require(0 < false.pixels <= 10000, f"{p}.false_detection.pixels",
            f"must be in (0, 10000] px, got {false.pixels}")
