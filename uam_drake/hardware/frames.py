"""The one place where MAVLink's NED/FRD meets the project's frames.

Project frames (Drake, z up): W world, B body with x forward, y left, z up
(FLU). MAVLink: the autopilot's local frame is NED (x north, y east, z
down) and the body frame FRD (x forward, y right, z down).

The local frame L is the autopilot's NED frame re-expressed z-up: x north,
y west, z up, sharing the NED origin. Its pose in W is ``X_WL``
(``hardware.mavlink.local_frame``). With F = diag(1, −1, −1):

    p_L = F p_NED,   R_LB = F R_NED_FRD F,   ω_B(FLU) = F ω_B(FRD).

Conjugation by F maps Rz(ψ)Ry(θ)Rx(φ) to Rz(−ψ)Ry(−θ)Rx(φ), so the ZYX
Euler angles convert as (φ, θ, ψ) ↔ (φ, −θ, −ψ).

Velocity set-points go out in MAV_FRAME_BODY_NED (PX4: the heading frame H,
yawed with the vehicle but level, FRD axes). A body-frame command
(ν_B, ω_z) of the tilted body is rotated into H first: v_H = R_HB ν_B with
R_HB = Rz(ψ)ᵀ R_LB; the yaw rate is ψ̇ = ω_z cos φ / cos θ (the Euler-rate
relation with the uncontrolled ω_x = ω_y = 0), negated for NED.
"""

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

F = np.diag([1.0, -1.0, -1.0])


def _rz(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ned_to_world_position(p_NED, X_WL: RigidTransform) -> np.ndarray:
    """p_WB from a LOCAL_POSITION_NED (x, y, z)."""
    return X_WL.multiply(F @ np.asarray(p_NED, float))


def world_to_ned_position(p_WB, X_WL: RigidTransform) -> np.ndarray:
    """LOCAL_POSITION_NED (x, y, z) of p_WB."""
    return F @ X_WL.inverse().multiply(np.asarray(p_WB, float))


def ned_to_world_velocity(v_NED, X_WL: RigidTransform) -> np.ndarray:
    """v_WB from a LOCAL_POSITION_NED (vx, vy, vz)."""
    return X_WL.rotation().matrix() @ (F @ np.asarray(v_NED, float))


def world_to_ned_velocity(v_WB, X_WL: RigidTransform) -> np.ndarray:
    return F @ (X_WL.rotation().matrix().T @ np.asarray(v_WB, float))


def ned_to_world_attitude(rpy_NED, X_WL: RigidTransform) -> np.ndarray:
    """Roll, pitch, yaw of B in W from ATTITUDE's (roll, pitch, yaw)."""
    roll, pitch, yaw = (float(v) for v in rpy_NED)
    R_LB = RotationMatrix(RollPitchYaw(roll, -pitch, -yaw))
    return RollPitchYaw(X_WL.rotation() @ R_LB).vector()


def world_to_ned_attitude(rpy_WB, X_WL: RigidTransform) -> np.ndarray:
    """ATTITUDE's (roll, pitch, yaw) of a body at roll, pitch, yaw in W."""
    R_LB = X_WL.rotation().inverse() @ RotationMatrix(
        RollPitchYaw(np.asarray(rpy_WB, float)))
    roll, pitch, yaw = RollPitchYaw(R_LB).vector()
    return np.array([roll, -pitch, -yaw])


def frd_to_flu(w_FRD) -> np.ndarray:
    """A body vector (rates, velocities) from FRD to FLU (its own inverse)."""
    return F @ np.asarray(w_FRD, float)


flu_to_frd = frd_to_flu


def body_command_to_heading_ned(command_B, rpy_NED) -> tuple:
    """(vx, vy, vz, yaw_rate) in MAV_FRAME_BODY_NED of the station command
    ``command_B`` = (ν_x, ν_y, ν_z, ω_z) of the tilted body (FLU), given the
    autopilot's attitude (ATTITUDE roll, pitch, yaw)."""
    command_B = np.asarray(command_B, float)
    roll, pitch, yaw = (float(v) for v in rpy_NED)
    R_LB = RotationMatrix(RollPitchYaw(roll, -pitch, -yaw)).matrix()
    R_HB = _rz(-yaw).T @ R_LB  # the L-frame yaw of B is −yaw
    v_H = F @ (R_HB @ command_B[:3])
    yaw_rate_L = command_B[3] * np.cos(roll) / max(np.cos(pitch), 1e-3)
    return float(v_H[0]), float(v_H[1]), float(v_H[2]), float(-yaw_rate_L)


def heading_ned_to_body_command(v_H_NED, yaw_rate_NED, rpy_NED
                                ) -> np.ndarray:
    """The inverse of :func:`body_command_to_heading_ned`: the body-frame
    (FLU) command (ν_x, ν_y, ν_z, ω_z) of a MAV_FRAME_BODY_NED set-point
    (used by the SITL vehicle)."""
    roll, pitch, yaw = (float(v) for v in rpy_NED)
    R_LB = RotationMatrix(RollPitchYaw(roll, -pitch, -yaw)).matrix()
    R_HB = _rz(-yaw).T @ R_LB
    v_B = R_HB.T @ (F @ np.asarray(v_H_NED, float))
    w_z = -float(yaw_rate_NED) * np.cos(pitch) / max(np.cos(roll), 1e-3)
    return np.array([v_B[0], v_B[1], v_B[2], w_z])
