"""Configuration of the hardware station (``HardwareStation(scenario)``,
``uam-drake deploy``): the autopilot link, the arm bus and the camera.
Every field carries its unit and meaning in the comment beside it;
:func:`ValidateHardwareConfig` raises ScenarioError naming the key. Imports
only the bottom of the package."""

from dataclasses import dataclass, field

from uam_drake.errors import Require
from uam_drake.geometry import CheckPose, Pose


@dataclass
class MavlinkSigningConfig:
    """MAVLink 2 message signing of the autopilot link
    (uam_drake.hardware.mavlink_signing). The key itself never goes in the
    scenario: only the path of its file."""

    # Path of the 32-byte secret key (32 raw bytes or 64 hex digits), the
    # one the autopilot holds; "" signs nothing and checks nothing. The
    # file must be accessible by its owner only (chmod 600), else deploy
    # refuses to start.
    key_file: str = ""
    # Our link id in the signatures [0, 255].
    link_id: int = 0
    # Accept unsigned (or badly signed) incoming messages (counted); false
    # drops them, except RADIO_STATUS (as the autopilots do).
    accept_unsigned: bool = False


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
    # Unhealthy when the autopilot heartbeat is older than this [s] on a
    # link that loses (almost) nothing; on a lossy one the limit grows with
    # the autopilot's messages measured lost, so that heartbeats lost to
    # the radio alone trip it at most once in 10 000 heartbeats (6.5 s at
    # 20 % loss; uam_drake.hardware.mavlink_modes.heartbeat_limit).
    heartbeat_timeout: float = 3.0
    # The longest the heartbeat limit grows to, at any loss [s] (never
    # below heartbeat_timeout).
    heartbeat_timeout_max: float = 10.0
    # Unhealthy when ATTITUDE is older than this [s].
    attitude_timeout: float = 0.25
    # Set-points streamed before arming and switching mode [s] (PX4 needs
    # more than 1 s).
    preflight_stream: float = 1.5
    # Arm, switch to offboard/GUIDED and (ArduPilot) take off ourselves.
    # false (the default; `uam-drake deploy --engage` or `engage: true`
    # written here turns it on): never send a mode, arm or take-off
    # command — connect, check health, stream zero set-points and wait
    # (for the pilot to arm and select the mode, then follow).
    engage: bool = False
    # Pose in W of the autopilot's local frame L, expressed z-up: L's x is
    # north, y west, z up, with its origin at the NED origin.
    local_frame: Pose = field(default_factory=Pose)
    # MAVLink 2 signing (off unless signing.key_file is set).
    signing: MavlinkSigningConfig = field(
        default_factory=MavlinkSigningConfig)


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
    # The flight's speed against the wall clock: 1 on a vehicle; N > 1
    # only against a SITL at `uam-drake sitl --speedup N` (which writes
    # it here): every timeout, rate and period of the station in seconds
    # of a clock N × the wall clock. deploy checks the autopilot's
    # SIM_SPEEDUP and refuses a mismatch (`uam-drake deploy --speedup`
    # overrides it).
    speedup: float = 1.0


def ValidateHardwareConfig(h: HardwareConfig, p: str = "hardware"):
    m = h.mavlink
    Require(m.autopilot in ("px4", "ardupilot"), f"{p}.mavlink.autopilot",
            f"must be 'px4' or 'ardupilot', got '{m.autopilot}'")
    Require(bool(m.connection), f"{p}.mavlink.connection",
            "must not be empty")
    for name in ("source_system", "source_component", "target_system",
                 "target_component"):
        Require(0 <= getattr(m, name) <= 255, f"{p}.mavlink.{name}",
                "must be in [0, 255]")
    for name in ("attitude_rate", "position_rate", "setpoint_rate",
                 "setpoint_watchdog", "heartbeat_timeout",
                 "heartbeat_timeout_max", "attitude_timeout", "baudrate"):
        Require(getattr(m, name) > 0, f"{p}.mavlink.{name}",
                "must be positive")
    Require(m.attitude_rate >= 50, f"{p}.mavlink.attitude_rate",
            "must be at least 50 Hz (the attitude is the gyro of the "
            "servo's ϖ compensation; 0.25 s staleness fails the link)")
    Require(m.setpoint_rate > 2, f"{p}.mavlink.setpoint_rate",
            "must be above 2 Hz (PX4 leaves offboard below)")
    Require(m.preflight_stream >= 1.0, f"{p}.mavlink.preflight_stream",
            "must be at least 1 s (PX4 offboard rule)")
    CheckPose(m.local_frame, f"{p}.mavlink.local_frame")
    Require(0 <= m.signing.link_id <= 255, f"{p}.mavlink.signing.link_id",
            "must be in [0, 255]")
    a = h.arm_bus
    Require(len(a.ids) == 6 and len(set(a.ids)) == 6
            and all(0 <= i <= 252 for i in a.ids), f"{p}.arm_bus.ids",
            "needs 6 distinct ids in [0, 252]")
    Require(len(a.directions) == 6 and all(d in (-1, 1)
                                           for d in a.directions),
            f"{p}.arm_bus.directions", "needs 6 entries, each +1 or -1")
    Require(len(a.zero_ticks) == 6, f"{p}.arm_bus.zero_ticks",
            "needs 6 entries")
    Require(a.mode in ("velocity", "position"), f"{p}.arm_bus.mode",
            f"must be 'velocity' or 'position', got '{a.mode}'")
    Require(a.baudrate > 0, f"{p}.arm_bus.baudrate", "must be positive")
    Require(bool(h.camera.source), f"{p}.camera.source",
            "must not be empty")
    Require(h.camera.fps >= 0, f"{p}.camera.fps", "must be ≥ 0")
    Require(h.duration >= 0, f"{p}.duration", "must be ≥ 0 s")
    Require(h.speedup > 0 and h.speedup != float("inf"), f"{p}.speedup",
            "must be a positive number (1: real time)")
