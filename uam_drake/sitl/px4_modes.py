"""PX4's mode and arming machine: health and arming checks per mode
(``mode_requirements.cpp``, ``offboardCheck.cpp``), mode changes
(user intention and nav state), arming and disarming, COMMAND_LONG
handling, the failsafe (``Failsafe::checkModeFallback``), the land
detector and the automatic transitions. A mixin of
:class:`uam_drake.sitl.px4.Px4Commander`: its state is made there."""

import math

import numpy as np

from uam_drake.sitl.px4_tables import (
    ALTITUDE_HOLD_MODES, FORCE_ARM_MAGIC, HEARTBEAT_TIMEOUT, HOLD_BRAKE_ACCEL,
    HOLD_MODES, HOME_ALT_M, MAIN_ACRO,
    MAIN_ALTCTL, MAIN_AUTO, MAIN_MANUAL, MAIN_OFFBOARD, MAIN_POSCTL,
    MAIN_STABILIZED, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_PROTOCOL_VERSION, MAV_COMP_ID_MISSIONPLANNER,
    MAV_MODE_FLAG_AUTO_ENABLED, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_GUIDED_ENABLED, MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    MAV_MODE_FLAG_STABILIZE_ENABLED, MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED, MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO,
    MAV_TYPE_GCS, MODE_REQUIREMENTS, NAV_ACRO, NAV_ALTCTL,
    NAV_AUTO_FOLLOW_TARGET, NAV_AUTO_LAND, NAV_AUTO_LOITER, NAV_AUTO_MISSION,
    NAV_AUTO_PRECLAND, NAV_AUTO_RTL, NAV_AUTO_TAKEOFF, NAV_DESCEND,
    NAV_EXTERNAL1, NAV_MANUAL, NAV_OFFBOARD, NAV_POSCTL, NAV_POSITION_SLOW,
    NAV_STAB, NAV_STATE_NAMES, NAV_TERMINATION, NO_ACK, OBL_DISARM,
    OBL_MANUAL_FALLBACKS, OBL_NAV, OBL_POSCTL, RCL_DISARM, RCL_NAV, REQ_ALT,
    REQ_GPOS, REQ_HOME, REQ_LPOS, REQ_LPOS_RELAXED, REQ_MANUAL, REQ_MISSION,
    REQ_OFFBOARD, REQ_OTHER, REQ_PREVENT_ARMING, RTL_ARRIVED, SUB_EXTERNAL1,
    SUB_FOLLOW_TARGET, SUB_LAND, SUB_LOITER, SUB_MISSION, SUB_POSCTL_SLOW,
    SUB_PRECLAND, SUB_RTL, SUB_TAKEOFF, TAKEOFF_ARRIVED, TAKEOFF_MODES,
    decode_px4_custom_mode)
from uam_drake.sitl.commander import VehicleState


class Px4ModeMachine:
    """The mode, arming and failsafe rules of
    :class:`~uam_drake.sitl.px4.Px4Commander`."""

    # -- health and arming checks ---------------------------------------------
    def offboard_available(self, now: float) -> bool:
        """offboardCheck.cpp: the newest offboard_control_mode has one of
        position / velocity / acceleration and is younger than
        COM_OF_LOSS_T; position needs a valid local position, velocity and
        acceleration a valid local velocity. No minimum streaming time."""
        sp = self._setpoint
        if sp is None:
            return False
        available = ((sp.has_position or sp.has_velocity
                      or sp.has_acceleration)
                     and now < sp.time + self.params["COM_OF_LOSS_T"])
        s = self.state
        if sp.has_position and not s.local_position_valid:
            return False
        if sp.has_velocity and not s.local_velocity_valid:
            return False
        if sp.has_acceleration and not s.local_velocity_valid:
            return False
        return available

    def _requirement_met(self, requirement, now) -> bool:
        s = self.state
        return {
            REQ_LPOS: s.local_position_valid,
            REQ_LPOS_RELAXED: s.local_position_valid,
            REQ_GPOS: s.global_position_valid,
            REQ_ALT: s.altitude_valid,
            REQ_OFFBOARD: requirement != REQ_OFFBOARD
            or self.offboard_available(now),
            REQ_MISSION: False,          # no mission can be uploaded
            REQ_HOME: s.global_position_valid,
            REQ_OTHER: False,
        }.get(requirement, True)

    def can_run(self, nav_state: int, now: float) -> bool:
        """HealthAndArmingChecks::canRun: every mode requirement met (the
        manual-control one is handled separately, for arming)."""
        requirements = MODE_REQUIREMENTS.get(nav_state)
        if requirements is None:
            return False
        return all(self._requirement_met(r, now) for r in requirements)

    def can_arm(self, nav_state: int, now: float) -> bool:
        """HealthAndArmingChecks::canArm: can run, the mode does not
        prevent arming, no manual control needed (there is no RC), and a
        GCS connection when NAV_DLL_ACT > 0 (rcAndDataLinkCheck.cpp)."""
        requirements = MODE_REQUIREMENTS.get(nav_state, {REQ_OTHER})
        if REQ_PREVENT_ARMING in requirements or REQ_MANUAL in requirements:
            return False
        if self.params["NAV_DLL_ACT"] > 0 and not self.gcs_connected(now):
            return False
        return self.can_run(nav_state, now)

    def gcs_connected(self, now: float) -> bool:
        t = self._gcs_heartbeat
        return t is not None and now - t <= HEARTBEAT_TIMEOUT

    def note_heartbeat(self, now: float, mav_type: int, source):
        if int(mav_type) == MAV_TYPE_GCS:
            self._gcs_heartbeat = now

    # -- the user intention ---------------------------------------------------
    def _change(self, nav_state: int, now: float,
                takeoff_altitude: float = math.nan) -> bool:
        """UserModeIntention::change: always allowed while disarmed; armed,
        the mode must be able to run; never out of TERMINATION."""
        allow = (not self.armed) or self.can_run(nav_state, now)
        if not allow and nav_state == NAV_POSCTL:
            allow = self.can_run(NAV_ALTCTL, now)
        if self.nav_state == NAV_TERMINATION:
            allow = False
        if allow:
            self.user_intention = nav_state
            requirements = MODE_REQUIREMENTS.get(nav_state, set())
            if ((REQ_PREVENT_ARMING not in requirements
                 and nav_state not in TAKEOFF_MODES)
                    or nav_state == NAV_TERMINATION):
                self._after_disarm = nav_state
            if nav_state == NAV_AUTO_TAKEOFF:
                self._set_takeoff_target(takeoff_altitude)
            self._evaluate(now)
        return allow

    def _print_reject(self, nav_state: int, now: float):
        """Commander::printRejectMode (at most once a second)."""
        if now - self._last_reject_print > 1.0:
            self._last_reject_print = now
            self._say(MAV_SEVERITY_CRITICAL,
                      f"Switching to {NAV_STATE_NAMES.get(nav_state, '')} "
                      "is currently not available\t")

    def set_mode(self, now: float, base_mode: int, main: int, sub: int = 0,
                 source=(255, 0)) -> int:
        """MAV_CMD_DO_SET_MODE (Commander::handle_command); a MAV_RESULT."""
        with self._lock:
            base_mode, main, sub = int(base_mode) & 0xFF, int(main) & 0xFF, \
                int(sub) & 0xFF
            desired = None
            if base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                if main == MAIN_MANUAL:
                    desired = NAV_MANUAL
                elif main == MAIN_ALTCTL:
                    desired = NAV_ALTCTL
                elif main == MAIN_POSCTL:
                    desired = (NAV_POSITION_SLOW if sub == SUB_POSCTL_SLOW
                               else NAV_POSCTL)
                elif main == MAIN_AUTO:
                    if sub == 0:
                        desired = NAV_AUTO_MISSION
                    else:
                        desired = {
                            SUB_LOITER: NAV_AUTO_LOITER,
                            SUB_MISSION: NAV_AUTO_MISSION,
                            SUB_RTL: NAV_AUTO_RTL,
                            SUB_TAKEOFF: NAV_AUTO_TAKEOFF,
                            SUB_LAND: NAV_AUTO_LAND,
                            SUB_FOLLOW_TARGET: NAV_AUTO_FOLLOW_TARGET,
                            SUB_PRECLAND: NAV_AUTO_PRECLAND,
                            **{SUB_EXTERNAL1 + k: NAV_EXTERNAL1 + k
                               for k in range(8)}}.get(sub)
                        if desired is None:
                            self._say(MAV_SEVERITY_CRITICAL,
                                      "Unsupported auto mode\t")
                            return MAV_RESULT_TEMPORARILY_REJECTED
                elif main == MAIN_ACRO:
                    desired = NAV_ACRO
                elif main == MAIN_STABILIZED:
                    desired = NAV_STAB
                elif main == MAIN_OFFBOARD:
                    desired = NAV_OFFBOARD
            elif base_mode & MAV_MODE_FLAG_AUTO_ENABLED:
                desired = NAV_AUTO_MISSION
            elif base_mode & MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
                if base_mode & MAV_MODE_FLAG_GUIDED_ENABLED:
                    desired = NAV_POSCTL
                elif base_mode & MAV_MODE_FLAG_STABILIZE_ENABLED:
                    desired = NAV_STAB
                else:
                    desired = NAV_MANUAL
            if desired is None:
                return MAV_RESULT_ACCEPTED      # nothing to change
            if self._change(desired, now):
                return MAV_RESULT_ACCEPTED
            if int(source[1]) == MAV_COMP_ID_MISSIONPLANNER:
                self._print_reject(desired, now)
            return MAV_RESULT_TEMPORARILY_REJECTED

    def handle_set_mode(self, now, base_mode, custom_mode, source) -> int:
        """The SET_MODE message: mavlink_receiver.cpp turns it into
        DO_SET_MODE(base_mode, main, sub)."""
        main, sub = decode_px4_custom_mode(custom_mode)
        return self.set_mode(now, base_mode, main, sub, source)

    def _set_takeoff_target(self, altitude_amsl: float):
        """navigator: NAV_TAKEOFF's param 7 is AMSL; NaN → current altitude
        + MIS_TAKEOFF_ALT (Takeoff::set_takeoff_position)."""
        p = self.state.position
        current_amsl = HOME_ALT_M - float(p[2])
        if not math.isfinite(altitude_amsl):
            altitude_amsl = current_amsl + self.params["MIS_TAKEOFF_ALT"]
            self._say(MAV_SEVERITY_INFO, "Using default takeoff altitude: "
                      f"{self.params['MIS_TAKEOFF_ALT']:.1f} m\t")
        elif altitude_amsl < current_amsl:
            self._say(MAV_SEVERITY_CRITICAL,
                      "Already higher than takeoff altitude\t")
            altitude_amsl = current_amsl
        self._takeoff_target = np.array([float(p[0]), float(p[1]),
                                         HOME_ALT_M - altitude_amsl])

    # -- arming ---------------------------------------------------------------
    def arm(self, now: float, arm: bool, force: bool = False) -> int:
        """Commander::arm / disarm for a MAVLink command (the preflight
        checks always run for external commands; the magic number forces a
        disarm only)."""
        with self._lock:
            if arm:
                if self.armed:
                    return MAV_RESULT_ACCEPTED
                if not self.can_arm(self.nav_state, now):
                    self._say(MAV_SEVERITY_CRITICAL, "Arming denied: Resolve "
                              "system health failures first\t")
                    return MAV_RESULT_TEMPORARILY_REJECTED
                self.armed = True
                self._armed_time = now
                self._took_off = False
                self._say(MAV_SEVERITY_INFO, "Armed by external command\t")
                self._evaluate(now)
                return MAV_RESULT_ACCEPTED
            if not self.armed:
                return MAV_RESULT_ACCEPTED
            if not force and not (self.landed or self.maybe_landed):
                self._say(MAV_SEVERITY_CRITICAL,
                          "Disarming denied: not landed\t")
                return MAV_RESULT_TEMPORARILY_REJECTED
            self._disarm(now, "external command")
            return MAV_RESULT_ACCEPTED

    def _disarm(self, now, reason):
        self.armed = False
        self._armed_time = None
        self._took_off = False
        self.user_intention = self._after_disarm
        self._say(MAV_SEVERITY_INFO, f"Disarmed by {reason}\t")
        self._evaluate(now)

    # -- commands -------------------------------------------------------------
    def command_target_ok(self, command, target_system, target_component
                          ) -> bool:
        """mavlink_receiver.cpp evaluate_target_ok: our system id exactly
        (0 only for REQUEST_AUTOPILOT_CAPABILITIES / PROTOCOL_VERSION,
        which take any component), our component or 0."""
        if int(command) in (MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                            MAV_CMD_REQUEST_PROTOCOL_VERSION):
            return int(target_system) in (0, self.system_id)
        return (int(target_system) == self.system_id
                and int(target_component) in (0, self.component_id))

    def handle_command(self, now: float, command: int, params,
                       source=(255, 0)):
        """Commander::handle_command for arm/disarm 400, set mode 176,
        take-off 22, land 21, RTL 20, flight termination 185; a MAV_RESULT,
        :data:`NO_ACK`, or None for a command not handled here."""
        p = [float(v) for v in params]
        if command == 400:  # MAV_CMD_COMPONENT_ARM_DISARM
            action = round(p[0]) if math.isfinite(p[0]) else None
            if action not in (0, 1):
                with self._lock:
                    self._say(MAV_SEVERITY_CRITICAL,
                              f"Unsupported ARM_DISARM param: {p[0]:.3f}\t")
                return NO_ACK
            forced = math.isfinite(p[1]) and round(p[1]) == FORCE_ARM_MAGIC
            return self.arm(now, action == 1, force=forced)
        if command == 176:  # MAV_CMD_DO_SET_MODE
            if not all(math.isfinite(v) for v in p[:3]):
                p[:3] = [0.0 if not math.isfinite(v) else v for v in p[:3]]
            return self.set_mode(now, int(p[0]), int(p[1]), int(p[2]),
                                 source)
        with self._lock:
            if command == 22:  # MAV_CMD_NAV_TAKEOFF
                if self._change(NAV_AUTO_TAKEOFF, now, p[6]):
                    return MAV_RESULT_ACCEPTED
                self._print_reject(NAV_AUTO_TAKEOFF, now)
                return MAV_RESULT_TEMPORARILY_REJECTED
            if command == 21:  # MAV_CMD_NAV_LAND
                if self._change(NAV_AUTO_LAND, now):
                    self._say(MAV_SEVERITY_INFO,
                              "Landing at current position\t")
                    return MAV_RESULT_ACCEPTED
                self._print_reject(NAV_AUTO_LAND, now)
                return MAV_RESULT_TEMPORARILY_REJECTED
            if command == 20:  # MAV_CMD_NAV_RETURN_TO_LAUNCH
                if self._change(NAV_AUTO_RTL, now):
                    self._say(MAV_SEVERITY_INFO, "Returning to launch\t")
                    return MAV_RESULT_ACCEPTED
                self._print_reject(NAV_AUTO_RTL, now)
                return MAV_RESULT_TEMPORARILY_REJECTED
            if command == 185:  # MAV_CMD_DO_FLIGHTTERMINATION
                if p[0] > 0.5 and self.armed and self._change(
                        NAV_TERMINATION, now):
                    return MAV_RESULT_ACCEPTED
                if p[0] > 0.5 and self.armed:
                    return MAV_RESULT_TEMPORARILY_REJECTED
                return MAV_RESULT_DENIED
        return None

    # -- failsafe -------------------------------------------------------------
    def _evaluate(self, now: float):
        """Failsafe::checkModeFallback and modeFromAction: the nav state
        flown for the user intention."""
        intention = self.user_intention
        nav = intention
        action = None
        if self._terminated or intention == NAV_TERMINATION:
            nav = NAV_TERMINATION          # "Terminate never clears"
        elif self.armed and intention == NAV_OFFBOARD and \
                not self.offboard_available(now):
            obl = int(self.params["COM_OBL_RC_ACT"])
            if obl not in OBL_NAV and obl != OBL_DISARM:
                obl = OBL_POSCTL
            action, disarm = OBL_NAV.get(obl), obl == OBL_DISARM
            if obl in OBL_MANUAL_FALLBACKS:
                # A manual-mode fallback with the manual control lost (this
                # vehicle has no RC): NAV_RCL_ACT's action instead
                # (checkModeFallback, manualControlLossFallbackAction;
                # PX4 1.17 on).
                rcl = int(self.params["NAV_RCL_ACT"])
                action, disarm = RCL_NAV.get(rcl), rcl == RCL_DISARM
            if disarm:
                self._say(MAV_SEVERITY_CRITICAL, "Failsafe activated\t")
                self._disarm(now, "failsafe")
                return
            if action is not None:
                nav = action
                if not self.can_run(nav, now):
                    nav = NAV_AUTO_LAND if self.can_run(NAV_AUTO_LAND, now) \
                        else NAV_DESCEND
        failsafe = action is not None
        if failsafe and not self.failsafe:
            self._say(MAV_SEVERITY_CRITICAL, "Failsafe activated\t")
        self.failsafe = failsafe
        if nav == NAV_TERMINATION:
            self._terminated = True
        self._enter(nav, now)

    def _enter(self, nav: int, now: float):
        if nav == self.nav_state:
            return
        previous, self.nav_state = self.nav_state, nav
        if nav in HOLD_MODES + ALTITUDE_HOLD_MODES + (
                NAV_AUTO_LAND, NAV_AUTO_RTL, NAV_DESCEND):
            if not (previous == NAV_AUTO_TAKEOFF and nav == NAV_AUTO_LOITER
                    and self._takeoff_target is not None):
                # Brake, and hold where the braking ends (PX4's hold).
                v = self.state.velocity
                stop = v * (np.linalg.norm(v) / (2.0 * HOLD_BRAKE_ACCEL))
                self._hold = (self.state.position + stop,
                              float(self.state.attitude[2]))
        if nav != NAV_AUTO_TAKEOFF and previous == NAV_AUTO_TAKEOFF:
            self._takeoff_target = None

    def _land_detector(self, s: VehicleState, now: float):
        """The land detector (:class:`uam_drake.sitl.land_detector.
        Px4LandDetector`, after PX4's MulticopterLandDetector.cpp) on the
        last trajectory set-point's vz, with the commander's reactions
        (Commander.cpp: "Takeoff detected" / "Landing detected", the
        take-off since arming that auto-disarm needs)."""
        was_landed = self.landed
        detector = self._detector
        if not self.armed:
            self._took_off = False
        detector.update(now, self.params, self.armed, s,
                        float(self.desired[0][2]))
        self._ground_contact = detector.ground_contact
        self.maybe_landed = detector.maybe_landed
        self.landed = detector.landed
        if was_landed and not self.landed:
            self._took_off = True
            self._say(MAV_SEVERITY_INFO, "Takeoff detected\t")
        elif not was_landed and self.landed:
            self._landed_time = now
            self._say(MAV_SEVERITY_INFO, "Landing detected\t")

    def _auto_disarm(self, now: float):
        """Commander::handleAutoDisarm."""
        if not self.armed:
            return
        if self.landed and self._took_off:
            delay = self.params["COM_DISARM_LAND"]
            if delay > 0 and self._landed_time is not None and \
                    now - self._landed_time >= delay:
                self._disarm(now, "landing")
        elif not self._took_off and self._armed_time is not None:
            delay = self.params["COM_DISARM_PRFLT"]
            if delay > 0 and now - self._armed_time >= delay:
                self._disarm(now, "auto preflight disarming")

    def _automatic_transitions(self, s: VehicleState, now: float):
        if (self.nav_state == NAV_AUTO_TAKEOFF and self.armed
                and self._takeoff_target is not None
                and abs(self._takeoff_target[2] - s.position[2])
                < TAKEOFF_ARRIVED):
            # Commander::checkForMissionUpdate, COM_TAKEOFF_ACT 0: Hold.
            self._hold = (self._takeoff_target.copy(), float(s.attitude[2]))
            self.user_intention = NAV_AUTO_LOITER
            self._after_disarm = NAV_AUTO_LOITER
            self._enter(NAV_AUTO_LOITER, now)
        if self.nav_state == NAV_AUTO_RTL and self.user_intention == \
                NAV_AUTO_RTL and np.linalg.norm(s.position[:2]) < RTL_ARRIVED:
            self.user_intention = NAV_AUTO_LAND
            self._enter(NAV_AUTO_LAND, now)
