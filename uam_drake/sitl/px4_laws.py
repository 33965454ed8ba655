"""PX4's flight laws: the offboard set-point (SET_POSITION_TARGET_LOCAL_NED
as offboard_control_mode and trajectory_setpoint) and the velocity laws of
the modes flown, in local NED, turned into the station's command
(:meth:`Px4FlightLaws.update`, the control step). A mixin of
:class:`uam_drake.sitl.px4.Px4Commander`: its state is made there."""

import math
from dataclasses import dataclass

import numpy as np

from uam_drake.hardware.frames import heading_ned_to_body_command
from uam_drake.sitl.px4_tables import (
    ALTITUDE_HOLD_MODES, DISARMED_COMMAND, FORCE_SET, GROUND_COMMAND,
    HOLD_POSITION_GAIN, HOLD_YAW_GAIN, IGNORE_AX, IGNORE_AY, IGNORE_AZ,
    IGNORE_VX, IGNORE_VY, IGNORE_VZ, IGNORE_X, IGNORE_Y, IGNORE_YAW,
    IGNORE_YAW_RATE, IGNORE_Z, MAV_FRAME_BODY_NED, MAV_FRAME_LOCAL_NED,
    MAV_SEVERITY_CRITICAL, MAX_YAW_RATE, NAV_AUTO_LAND, NAV_AUTO_RTL,
    NAV_AUTO_TAKEOFF, NAV_DESCEND, NAV_OFFBOARD, NAV_TERMINATION, RTL_ARRIVED,
    RTL_SPEED)
from uam_drake.sitl.commander import VehicleState


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _rz(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def _finite(values) -> np.ndarray:
    return np.array([float(v) for v in values], dtype=float)


@dataclass
class _Setpoint:
    """An accepted SET_POSITION_TARGET_LOCAL_NED, as offboard_control_mode
    (which of position, velocity, acceleration) and trajectory_setpoint."""
    time: float
    position: np.ndarray            # NED [m], NaN where not set
    velocity: np.ndarray            # NED [m/s], NaN where not set
    acceleration: np.ndarray        # NED [m/s²], NaN where not set
    yaw: float                      # NED heading [rad] or NaN
    yaw_rate: float                 # [rad/s] or NaN

    @property
    def has_position(self):
        return bool(np.isfinite(self.position).any())

    @property
    def has_velocity(self):
        return bool(np.isfinite(self.velocity).any())

    @property
    def has_acceleration(self):
        return bool(np.isfinite(self.acceleration).any())


class Px4FlightLaws:
    """The set-points and the control step of
    :class:`~uam_drake.sitl.px4.Px4Commander`."""

    # -- set-points -----------------------------------------------------------
    def handle_setpoint(self, now: float, m) -> bool:
        """mavlink_receiver.cpp handle_message_set_position_target_local_ned
        with a pymavlink SET_POSITION_TARGET_LOCAL_NED ``m``; True when it
        published an offboard_control_mode (the offboard signal)."""
        if not self.params["MAV_FWDEXTSP"]:
            return False
        if int(m.target_system) not in (0, self.system_id) or int(
                m.target_component) not in (0, self.component_id):
            return False
        return self.setpoint(now, int(m.coordinate_frame), int(m.type_mask),
                             (m.x, m.y, m.z), (m.vx, m.vy, m.vz),
                             (m.afx, m.afy, m.afz), m.yaw, m.yaw_rate)

    def setpoint(self, now, frame, type_mask, position, velocity,
                 acceleration=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0
                 ) -> bool:
        """The set-point rules (frames LOCAL_NED 1 and BODY_NED 8 only;
        per-field ignore bits; BODY_NED: position ignored, velocity and
        acceleration all-or-nothing, rotated by the heading)."""
        mask = int(type_mask)
        with self._lock:
            if frame == MAV_FRAME_LOCAL_NED:
                p = np.where([mask & b for b in (IGNORE_X, IGNORE_Y,
                                                 IGNORE_Z)],
                             np.nan, _finite(position))
                v = np.where([mask & b for b in (IGNORE_VX, IGNORE_VY,
                                                 IGNORE_VZ)],
                             np.nan, _finite(velocity))
                a = np.where([mask & b for b in (IGNORE_AX, IGNORE_AY,
                                                 IGNORE_AZ)],
                             np.nan, _finite(acceleration))
            elif frame == MAV_FRAME_BODY_NED:
                R = _rz(float(self.state.attitude[2]))
                p = np.full(3, np.nan)
                if mask & (IGNORE_VX | IGNORE_VY | IGNORE_VZ):
                    v = np.full(3, np.nan)
                else:
                    v = R @ _finite(velocity)
                if mask & (IGNORE_AX | IGNORE_AY | IGNORE_AZ):
                    a = np.full(3, np.nan)
                else:
                    a = R @ _finite(acceleration)
            else:
                self._say(MAV_SEVERITY_CRITICAL, "SET_POSITION_TARGET_LOCAL_"
                          f"NED coordinate frame {int(frame)} unsupported")
                return False
            sp = _Setpoint(
                now, p, v, a,
                math.nan if mask & IGNORE_YAW else float(yaw),
                math.nan if mask & IGNORE_YAW_RATE else float(yaw_rate))
            if sp.has_acceleration and mask & FORCE_SET:
                self._say(MAV_SEVERITY_CRITICAL,
                          "SET_POSITION_TARGET_LOCAL_NED force not supported")
                return False
            if not (sp.has_position or sp.has_velocity
                    or sp.has_acceleration):
                self._say(MAV_SEVERITY_CRITICAL,
                          "SET_POSITION_TARGET_LOCAL_NED invalid")
                return False
            self._setpoint = sp
            # Commander::offboardControlCheck: re-evaluated at once.
            self._evaluate(now)
        return True

    # -- the control step -----------------------------------------------------
    def update(self, state: VehicleState, now: float) -> np.ndarray:
        """Advances the logic to ``now`` with the newest estimate and
        returns the station's ``base_velocity_command`` (ν_B FLU, ω_z)."""
        with self._lock:
            self.state = state
            self._land_detector(state, now)
            self._auto_disarm(now)
            self._automatic_transitions(state, now)
            self._evaluate(now)
            if not self.armed or self.nav_state == NAV_TERMINATION:
                self.desired = (np.zeros(3), 0.0)
                return DISARMED_COMMAND.copy()
            v, yaw_rate = self._law(state, now)
            v[:2] = _clip_norm(v[:2], self.params["MPC_XY_VEL_MAX"])
            v[2] = min(max(v[2], -self.params["MPC_Z_VEL_MAX_UP"]),
                       self.params["MPC_Z_VEL_MAX_DN"])
            limit = math.radians(self.params["MC_YAWRATE_MAX"])
            yaw_rate = min(max(yaw_rate, -limit), limit)
            self.desired = (v, yaw_rate)
            # MulticopterPositionControl.cpp: not taken off, or flying but
            # in ground contact → "High downwards acceleration to make sure
            # there's no thrust" (a climb takes off).
            ground = self.landed or (self._took_off and self._ground_contact)
            if ground and v[2] > -0.1:
                return GROUND_COMMAND.copy()
            heading = float(state.attitude[2])
            v_H = _rz(heading).T @ v
            return heading_ned_to_body_command(v_H, yaw_rate, state.attitude)

    def _hold_law(self, s: VehicleState, target, yaw) -> tuple:
        v = HOLD_POSITION_GAIN * (np.asarray(target, float) - s.position)
        v = np.where(np.isfinite(v), v, 0.0)
        yaw_rate = 0.0 if yaw is None else min(max(
            HOLD_YAW_GAIN * _wrap(yaw - float(s.attitude[2])),
            -MAX_YAW_RATE), MAX_YAW_RATE)
        return v, yaw_rate

    def _law(self, s: VehicleState, now: float) -> tuple:
        if self._hold is None:
            self._hold = (s.position.copy(), float(s.attitude[2]))
        hold_p, hold_yaw = self._hold
        nav = self.nav_state
        if nav == NAV_OFFBOARD and self._setpoint is not None:
            sp = self._setpoint
            v = np.nan_to_num(sp.velocity, nan=0.0)
            if sp.has_position:
                correction, _ = self._hold_law(s, sp.position, None)
                v = v + correction
            yaw_rate = 0.0 if math.isnan(sp.yaw_rate) else sp.yaw_rate
            if not math.isnan(sp.yaw):
                yaw_rate += self._hold_law(s, s.position, sp.yaw)[1]
            return v.astype(float), float(yaw_rate)
        if nav == NAV_AUTO_TAKEOFF and self._takeoff_target is not None:
            v, yaw_rate = self._hold_law(s, self._takeoff_target, hold_yaw)
            speed = self.params["MPC_TKO_SPEED"]
            v[2] = min(max(v[2], -speed), speed)
            return v, yaw_rate
        if nav in (NAV_AUTO_LAND, NAV_DESCEND):
            v, yaw_rate = self._hold_law(s, hold_p, hold_yaw)
            if nav == NAV_DESCEND:
                v[:2] = 0.0
            v[2] = self.params["MPC_LAND_SPEED"]
            return v, yaw_rate
        if nav == NAV_AUTO_RTL:
            v, yaw_rate = self._hold_law(
                s, [0.0, 0.0, min(float(s.position[2]), hold_p[2])],
                hold_yaw)
            v[:2] = _clip_norm(v[:2], RTL_SPEED)
            if np.linalg.norm(s.position[:2]) < RTL_ARRIVED:
                # Return ends in a landing over home (navigator/
                # rtl_direct.cpp, its land stage), a failsafe's Return too.
                v[2] = self.params["MPC_LAND_SPEED"]
            return v, yaw_rate
        if nav in ALTITUDE_HOLD_MODES:
            v, yaw_rate = self._hold_law(s, hold_p, None)
            v[:2] = 0.0
            return v, 0.0
        return self._hold_law(s, hold_p, hold_yaw)
