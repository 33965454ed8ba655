"""ArduCopter's mode and arming machine: the SITL receiver (RC present,
throttle), mode changes, arming and its checks, disarming, COMMAND_LONG
handling (take-off among them), the radio failsafe, the land detector and
the automatic disarm. A mixin of
:class:`uam_drake.sitl.ardupilot.ArduCopterCommander`: its state is made
there."""

import math

import numpy as np

from uam_drake.sitl.ardupilot_tables import (
    ARMABLE, FORCE_ARM_ONLY_MAGIC, FS_RADIO_TIMEOUT, GUIDED, LAND, LOITER,
    MAV_FRAME_GLOBAL_RELATIVE_ALT, MODES, RTL, SUB_TAKEOFF)
from uam_drake.sitl.px4_tables import (
    FORCE_ARM_MAGIC, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED, MAV_RESULT_FAILED, MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING)
from uam_drake.sitl.commander import VehicleState


class ArduCopterModeMachine:
    """The mode, arming and failsafe rules of
    :class:`~uam_drake.sitl.ardupilot.ArduCopterCommander`."""

    # -- RC (the SITL's simulated receiver) -----------------------------------
    @property
    def rc_present(self) -> bool:
        return int(self.params["SIM_RC_FAIL"]) != 1

    @property
    def throttle_zero(self) -> bool:
        """``ap.throttle_zero``: the throttle stick at the bottom (the SITL
        receiver's 1000 µs, or no receiver)."""
        return int(self.params["SIM_RC_FAIL"]) != 2

    def _pilot_climb_rate(self) -> float:
        """``get_pilot_desired_climb_rate`` with the sticks of the SITL
        receiver [m/s up]: full descent at zero throttle, 0 at mid."""
        if not self.throttle_zero:
            return 0.0
        down = self.params["PILOT_SPEED_DN"] or self.params["PILOT_SPEED_UP"]
        return -abs(down) * 0.01

    # -- mode changes ---------------------------------------------------------
    def _enter(self, mode: int, now: float, announce: bool = True):
        s = self.state
        self.mode = int(mode)
        self._pos.reset(s)
        self._yaw_mode, self._yaw_target = "hold", float(s.attitude[2])
        if mode == GUIDED:
            self._guided_stop()
            self._takeoff_alt = None
        elif mode == RTL:
            climb = self.params["RTL_CLIMB_MIN"] * 0.01
            height = self.home[2] - float(s.position[2])
            self._rtl_alt = max(height + climb,
                                self.params["RTL_ALT"] * 0.01)
            self._rtl_phase = "land" if self.landed else "climb"
            self._rtl_since = now

    def _change_mode(self, now: float, mode: int) -> bool:
        """``Copter::set_mode``: True when in ``mode`` afterwards."""
        mode = int(mode)
        if mode == self.mode:
            return True
        if mode not in MODES:
            self._say(MAV_SEVERITY_WARNING, f"No such mode {mode}")
            return False
        # (armed, the checks: "requires position", "need alt estimate" and
        # "throttle too high" cannot fail here: the SITL always has a
        # position and an altitude, and its throttle is never above the
        # take-off level on the ground.)
        self._enter(mode, now)
        return True

    def handle_set_mode(self, now, base_mode, custom_mode, source=None
                        ) -> int:
        """The SET_MODE message (``GCS_MAVLINK::handle_set_mode``)."""
        return self.set_mode(now, int(base_mode), int(custom_mode))

    def set_mode(self, now: float, base_mode: int, main: int, sub: int = 0
                 ) -> int:
        """SET_MODE / MAV_CMD_DO_SET_MODE (``_set_mode_common``): ``main``
        is the custom mode (the mode number); returns a MAV_RESULT."""
        with self._lock:
            if not int(base_mode) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return MAV_RESULT_DENIED
            return (MAV_RESULT_ACCEPTED if self._change_mode(now, main)
                    else MAV_RESULT_FAILED)

    @staticmethod
    def decode_mode(custom_mode: int) -> tuple:
        """(main, sub) of a SET_MODE ``custom_mode`` for :meth:`set_mode`."""
        return int(custom_mode), 0

    # -- arming ---------------------------------------------------------------
    def _arm_failed(self, reason: str) -> int:
        self._say(MAV_SEVERITY_CRITICAL, f"Arm: {reason}")
        return MAV_RESULT_FAILED

    def arm(self, now: float, arm: bool, force: bool = False,
            checks: bool = None) -> int:
        """Arms (``checks`` False: the forced arming, mandatory checks
        only) or disarms (``force``: even in the air)."""
        if checks is None:
            checks = not force
        with self._lock:
            if arm:
                if self.armed:
                    return MAV_RESULT_ACCEPTED
                if checks:
                    result = self._arming_checks()
                    if result is not None:
                        return result
                self.armed = True
                self._armed_time = now
                self.home = np.array(self.state.position, float)
                self._disarm_timer = None
                self._pos.reset(self.state)
                self._say(MAV_SEVERITY_INFO, "Arming motors")
                return MAV_RESULT_ACCEPTED
            if not self.armed:
                return MAV_RESULT_ACCEPTED
            if not self.landed and not force:
                return MAV_RESULT_FAILED
            self._disarm()
            return MAV_RESULT_ACCEPTED

    def _arming_checks(self):
        """AP_Arming::pre_arm_checks and arm_checks as far as they can
        fail in this SITL; None when they pass."""
        check = int(self.params["ARMING_CHECK"])
        rc_checks = bool(check & 1 or check & 64)
        if rc_checks and int(self.params["FS_THR_ENABLE"]) != 0:
            if not self._rc_seen:
                return self._arm_failed("RC not found")
            if self.failsafe_radio:
                return self._arm_failed("Radio failsafe on")
        if self.mode not in ARMABLE:
            return self._arm_failed(f"{self.mode_name} mode not armable")
        return None

    def _disarm(self):
        self.armed = False
        self.landed = True
        self._armed_time = None
        self._disarm_timer = None
        self._say(MAV_SEVERITY_INFO, "Disarming motors")

    # -- commands -------------------------------------------------------------
    def handle_command(self, now: float, command: int, params,
                       source=(255, 0), frame: int = None) -> int:
        """The flight COMMAND_LONG/COMMAND_INTs (arm/disarm 400, set mode
        176, take-off 22/84, land 21/85, RTL 20, loiter 17); returns a
        MAV_RESULT, or None for a command this class does not handle.
        ``frame``: COMMAND_INT's (None for COMMAND_LONG)."""
        p = [float(v) for v in params]
        if command == 400:  # MAV_CMD_COMPONENT_ARM_DISARM
            magic = p[1] if math.isfinite(p[1]) else 0.0
            if p[0] == 1.0:
                return self.arm(now, True, checks=magic not in (
                    FORCE_ARM_ONLY_MAGIC, FORCE_ARM_MAGIC))
            if p[0] == 0.0:
                return self.arm(now, False, force=magic == FORCE_ARM_MAGIC)
            return MAV_RESULT_UNSUPPORTED
        if command == 176:  # MAV_CMD_DO_SET_MODE
            if not all(math.isfinite(v) for v in p[:2]):
                return MAV_RESULT_DENIED
            return self.set_mode(now, int(p[0]), int(p[1]))
        with self._lock:
            if command in (22, 84):  # MAV_CMD_NAV_(VTOL_)TAKEOFF
                if frame is not None and frame != (
                        MAV_FRAME_GLOBAL_RELATIVE_ALT):
                    return MAV_RESULT_DENIED
                return self._takeoff(now, p[6])
            mode = {21: LAND, 85: LAND, 20: RTL, 17: LOITER}.get(command)
            if mode is not None:
                return (MAV_RESULT_ACCEPTED if self._change_mode(now, mode)
                        else MAV_RESULT_FAILED)
        return None

    def _takeoff(self, now: float, altitude: float) -> int:
        """``Mode::do_user_takeoff_U_m`` in GUIDED
        (``ModeGuided::do_user_takeoff_start``)."""
        s = self.state
        height = self.home[2] - float(s.position[2])
        if (not self.armed or not self.landed or self.mode != GUIDED
                or not math.isfinite(altitude) or altitude <= height):
            return MAV_RESULT_FAILED
        self.submode = SUB_TAKEOFF
        self._takeoff_alt = float(self.home[2] - altitude)
        self._takeoff_complete = False
        self._yaw_mode, self._yaw_target = "hold", float(s.attitude[2])
        self._pos.reset(s, keep_velocity=False)
        return MAV_RESULT_ACCEPTED

    def _radio(self, now: float):
        """The radio failsafe (``Copter::read_radio``,
        ``failsafe_radio_on_event``) with the SITL's receiver."""
        if self.rc_present:
            self._rc_seen = True
            self._rc_lost_since = None
            if self.failsafe_radio:
                self.failsafe_radio = False
                self._say(MAV_SEVERITY_WARNING, "Radio Failsafe Cleared")
            return
        if self._rc_lost_since is None:
            self._rc_lost_since = now
        action = int(self.params["FS_THR_ENABLE"])
        if (self.failsafe_radio or action == 0
                or now - self._rc_lost_since < FS_RADIO_TIMEOUT
                or not (self.armed or self._rc_seen)):
            return
        self.failsafe_radio = True
        if not self.armed:
            return
        if self.landed:
            self._say(MAV_SEVERITY_WARNING, "Radio Failsafe - Disarming")
            self._disarm()
            return
        if self.mode == GUIDED and int(self.params["FS_OPTIONS"]) & 4:
            self._say(MAV_SEVERITY_WARNING,
                      "Radio Failsafe - Continuing Guided Mode")
            return
        if self.mode == LAND:
            self._say(MAV_SEVERITY_WARNING,
                      "Radio Failsafe - Continuing Landing")
            return
        self._say(MAV_SEVERITY_WARNING, "Radio Failsafe")
        # FS_THR_ENABLE: 1 RTL, 2 continue in AUTO (→ RTL here), 3 LAND,
        # 4 SmartRTL→RTL, 5 SmartRTL→LAND, 6 DO_LAND_START→RTL, 7 BRAKE→LAND.
        self._change_mode(now, LAND if action in (3, 5, 7) else RTL)

    def _land_detector(self, s: VehicleState, now: float):
        """``Copter::update_land_detector``
        (:class:`uam_drake.sitl.land_detector.ArduCopterLandDetector`) with
        the descent demanded this cycle. The flight modes set ``landed``
        (the take-off, the disarm): the detector starts from it."""
        detector = self._detector
        detector.set_landed(self.landed)
        if detector.update(now, self.armed, s, self._command_down > 0.0):
            self._pos.reset(s, keep_velocity=False)
        self.landed = detector.landed

    def _auto_disarm(self, now: float):
        """LAND (``ModeLand::gps_run``) and RTL's landing
        (``ModeRTL::land_run``) disarm when landed at ground idle; else
        ``Copter::auto_disarm_check``: armed, landed, at ground idle and
        with the throttle at zero for DISARM_DELAY s."""
        if (self.armed and self.landed and self._ground_idle
                and (self.mode == LAND or (self.mode == RTL
                                           and self._rtl_phase == "land"))):
            self._disarm()
            return
        delay = self.params["DISARM_DELAY"]
        if (not self.armed or delay <= 0 or not self.landed
                or not self._ground_idle or not self.throttle_zero):
            self._disarm_timer = None
            return
        if self._disarm_timer is None:
            self._disarm_timer = now
        elif now - self._disarm_timer >= delay:
            self._disarm()
