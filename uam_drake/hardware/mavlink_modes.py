"""The autopilot's modes and the set-points the link sends: HEARTBEAT
mode decoding (PX4 main/sub, ArduPilot number), the DO_SET_MODE
parameters, the velocity set-point in MAV_FRAME_BODY_NED and the choice of
the set-point (or zero) per link phase. Pure functions."""

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware import frames
from uam_drake.hardware.config import MavlinkConfig

# The link's phases (uam_drake.hardware.mavlink_link_state.link_step).
CONNECTING, PREFLIGHT, ENGAGING, ENGAGED, DISENGAGED, FAILED = range(6)
LINK_PHASE_NAMES = ("connecting", "preflight", "engaging", "engaged",
                    "disengaged", "failed")

PX4_MAIN_MODE_OFFBOARD = 6
ARDUPILOT_MODE_GUIDED = 4
# SET_POSITION_TARGET_LOCAL_NED: ignore position (bits 0-2), acceleration
# (6-8) and yaw (10); use velocity and yaw rate.
TYPE_MASK_VELOCITY_YAW_RATE = 1479
FRAME = mavlink.MAV_FRAME_BODY_NED   # 8


def decode_mode(autopilot: str, custom_mode: int) -> tuple:
    """(main, sub) mode of a HEARTBEAT's ``custom_mode``: PX4 packs
    main = bits 16-23, sub = bits 24-31; ArduPilot's is the mode number
    (sub 0)."""
    custom_mode = int(custom_mode) & 0xFFFFFFFF
    if autopilot == "px4":
        return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return custom_mode, 0


def in_control_mode(autopilot: str, base_mode: int, custom_mode: int
                    ) -> bool:
    """Whether a HEARTBEAT shows the mode our set-points fly in (PX4
    offboard, ArduPilot GUIDED)."""
    if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return False
    main, _ = decode_mode(autopilot, custom_mode)
    return main == (PX4_MAIN_MODE_OFFBOARD if autopilot == "px4"
                    else ARDUPILOT_MODE_GUIDED)


def is_armed(base_mode: int) -> bool:
    return bool(int(base_mode) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def set_mode_params(autopilot: str) -> tuple:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE: the custom-mode
    flag and the main (PX4: 6, sub 0) or mode number (ArduPilot: 4)."""
    flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if autopilot == "px4":
        return flag, float(PX4_MAIN_MODE_OFFBOARD), 0.0
    return flag, float(ARDUPILOT_MODE_GUIDED), 0.0


def setpoint(command_B, rpy_NED) -> tuple:
    """(frame, type_mask, vx, vy, vz, yaw_rate) of the station command
    (ν_x, ν_y, ν_z [m/s] in the tilted body B (FLU), ω_z [rad/s]) at the
    autopilot's attitude (ATTITUDE roll, pitch, yaw)."""
    vx, vy, vz, yaw_rate = frames.body_command_to_heading_ned(command_B,
                                                              rpy_NED)
    return FRAME, TYPE_MASK_VELOCITY_YAW_RATE, vx, vy, vz, yaw_rate


ZERO_SETPOINT = (FRAME, TYPE_MASK_VELOCITY_YAW_RATE, 0.0, 0.0, 0.0, 0.0)


def choose_setpoint(phase: int, command, command_time, rpy_NED, now: float,
                    watchdog: float) -> tuple:
    """(setpoint tuple, reason it is zero or "") for one send tick: the
    command only when engaged, fresh (``watchdog``), finite and with an
    attitude to rotate it by."""
    if phase != ENGAGED:
        return ZERO_SETPOINT, "not engaged"
    if command is None or command_time is None:
        return ZERO_SETPOINT, "no command yet"
    if now - command_time > watchdog:
        return ZERO_SETPOINT, "watchdog"
    if rpy_NED is None:
        return ZERO_SETPOINT, "no attitude"
    command = np.asarray(command, float)
    if command.shape != (4,) or not np.all(np.isfinite(command)):
        return ZERO_SETPOINT, "non-finite command"
    return setpoint(command, rpy_NED), ""


# The autopilot's heartbeat period [s]: MAVLink's 1 Hz, which PX4 and
# ArduPilot keep on every link (mavlink.io, services/heartbeat).
AUTOPILOT_HEARTBEAT_PERIOD = 1.0
# The chance, per heartbeat, that the radio alone loses enough of them in a
# row to trip the timeout, at the measured loss (heartbeat_limit).
HEARTBEAT_FALSE_ALARM = 1e-4


def heartbeat_limit(config: MavlinkConfig, loss: float) -> float:
    """The autopilot heartbeat's age [s] past which the link fails, at the
    fraction ``loss`` of the autopilot's messages measured lost
    (uam_drake.hardware.mavlink_loss).

    A link that loses nothing fails at ``heartbeat_timeout`` (3 s, as
    MAVSDK's HEARTBEAT_TIMEOUT_S: mavlink/MAVSDK
    src/mavsdk/core/system_impl.h). On a lossy link heartbeats go missing
    in runs: with n lost in a row the one that arrives is (n + 1) periods
    after the last, so the limit is (n + 1/2) periods — the half a margin
    for the delay jitter — with n the shortest run whose chance ``loss``ⁿ
    is at most HEARTBEAT_FALSE_ALARM: 6.5 s at 20 % loss, 4.5 s at
    5–10 %, 3.5 s at 1–4.6 %, ``heartbeat_timeout`` itself at 1 % or
    less. Independent draws are the right model: a burst that takes two
    heartbeats in a row lasts over a second and leaves ATTITUDE older than
    ``attitude_timeout`` first. Never beyond ``heartbeat_timeout_max``
    (10 s, PX4's data-link loss default COM_DL_LOSS_T: PX4/PX4-Autopilot
    src/modules/commander/commander_params.c), never below
    ``heartbeat_timeout``."""
    base = config.heartbeat_timeout
    top = max(base, config.heartbeat_timeout_max)
    if not loss > 0.0:          # NaN too
        return base
    if loss >= 1.0:
        return top
    run = math.ceil(math.log(HEARTBEAT_FALSE_ALARM) / math.log(loss) - 1e-9)
    return min(top, max(base, (run + 0.5) * AUTOPILOT_HEARTBEAT_PERIOD))


def health_reason(now: float, heartbeat_time, attitude_time,
                  config: MavlinkConfig, loss: float = 0.0) -> str:
    """"" when the autopilot heartbeat (within :func:`heartbeat_limit` at
    the measured message ``loss``) and ATTITUDE (within
    ``attitude_timeout``) are fresh, else why not. The ATTITUDE stream is
    the link's liveness (any traffic proves a link alive, as
    QGroundControl's VehicleLinkManager::mavlinkMessageReceived counts it;
    a 100 Hz stream proves it within 0.25 s); the heartbeat is the
    autopilot's own word that it runs, and the mode and arming state."""
    if heartbeat_time is None:
        return "no autopilot heartbeat"
    limit = heartbeat_limit(config, loss)
    if now - heartbeat_time > limit:
        return (f"autopilot heartbeat lost ({now - heartbeat_time:.1f} s > "
                f"{limit:g} s at {100 * loss:.0f} % message loss)")
    if attitude_time is None:
        return "no ATTITUDE"
    if now - attitude_time > config.attitude_timeout:
        return (f"ATTITUDE stale ({1e3 * (now - attitude_time):.0f} ms > "
                f"{1e3 * config.attitude_timeout:.0f} ms)")
    return ""
