"""The land detectors of the SITL's personalities, from the autopilots'
source: PX4's multicopter land detector (:class:`Px4LandDetector`) and
ArduCopter's (:class:`ArduCopterLandDetector`). Both decide a landing from
the thrust and the motion, never from the height above the take-off point:
a vehicle resting on a box, or with its arm on the target rig, is landed
as one resting on the ground is. Pure logic on the commander's clock [s].

The inputs come in a :class:`uam_drake.sitl.commander.VehicleState`: the
velocity (NED) and body rates as estimated, and ``thrust``, the collective
thrust the rotors deliver as a fraction of their maximum, with
``thrust_floor`` (the least the velocity loop asks for: ArduCopter's
throttle 0) and ``hover_thrust`` (the hover thrust, as the estimator
converges to it), both fractions of the same maximum.
"""

import math

import numpy as np

# PX4 src/modules/land_detector/MulticopterLandDetector.cpp (the version
# with LAND_DETECTOR_LAND_PHASE_TIME_US and the trajectory set-point's vz):
# the wider thresholds for this long after maybe-landed began [s], the
# hover thrust estimate's low-thrust fraction (0.6, else 0.3), the
# maybe-landed one (0.1), and without a vertical velocity the time at
# minimum thrust that counts as landed [s].
PX4_LAND_PHASE_TIME = 2.0
PX4_LOW_THRUST_HTE, PX4_LOW_THRUST, PX4_MIN_THRUST = 0.6, 0.3, 0.1
PX4_NO_VZ_LANDED_TIME = 8.0

# ArduCopter/config.h and land_detector.cpp: LAND_DETECTOR_TRIGGER_SEC,
# LAND_DETECTOR_MAYBE_TRIGGER_SEC [s], LAND_DETECTOR_VEL_Z_MAX [m/s],
# LAND_DETECTOR_ACCEL_MAX [m/s²] (of the 1 Hz filtered acceleration,
# LAND_DETECTOR_ACCEL_LPF_CUTOFF [Hz]), LAND_CHECK_ANGLE_ERROR_DEG and
# LAND_CHECK_ACCEL_MOVING [m/s²] (update_throttle_mix).
AP_TRIGGER, AP_MAYBE_TRIGGER = 1.0, 0.2
AP_VEL_Z_MAX, AP_ACCEL_MAX, AP_ACCEL_CUTOFF = 1.0, 1.0, 1.0
AP_ANGLE_ERROR_DEG, AP_ACCEL_MOVING = 30.0, 3.0
# The motors "at their lower limit" (limit.throttle_lower): "the average
# throttle output is near minimum (less than 12.5% hover throttle)", as
# land_detector.cpp put it, the throttle counted from the floor (ArduPilot's
# throttle 0 is MOT_SPIN_MIN). Not the floor itself: the delivered thrust
# there is raised by the rotors the attitude loop holds up against a
# support that tilts the airframe.
AP_LOWER_LIMIT_HOVER_FRACTION = 0.125


class Hysteresis:
    """PX4's ``systemlib::Hysteresis`` (src/lib/hysteresis/hysteresis.cpp):
    a requested state becomes the state once requested for the time from
    the current state (``time_from_false`` for false → true,
    ``time_from_true`` for true → false) [s]."""

    def __init__(self, state: bool, time_from_false: float = 0.0,
                 time_from_true: float = 0.0):
        self.state = self._requested = bool(state)
        self.time_from_false = float(time_from_false)
        self.time_from_true = float(time_from_true)
        self._since = -math.inf

    def set_state_and_update(self, state: bool, now: float):
        state = bool(state)
        if state != self.state:
            if state != self._requested:
                self._requested, self._since = state, now
        else:
            self._requested = self.state
        if self._requested != self.state:
            wait = self.time_from_true if self.state else self.time_from_false
            # (1 µs of tolerance: PX4's clock is in whole microseconds)
            if now >= self._since + wait - 1e-6:
                self.state = self._requested


def _finite(x) -> bool:
    return x is not None and math.isfinite(float(x))


class Px4LandDetector:
    """``MulticopterLandDetector`` and ``LandDetector::Run``: ground contact
    → maybe landed → landed, each stage's hysteresis LNDMC_TRIG_TIME / 3
    on the way in (``_set_hysteresis_factor(1)``: no distance sensor) and
    none on the way out, the stages updated in that order each cycle.

    - Ground contact: low thrust (at most MPC_THR_MIN + 0.6 (hover −
      MPC_THR_MIN) with a valid hover thrust estimate, 0.3 without), no
      vertical movement (|vz| ≤ min(0.45 MPC_LAND_SPEED, LNDMC_Z_VEL_MAX),
      2.5 LNDMC_Z_VEL_MAX for LAND_PHASE_TIME after maybe-landed began),
      no horizontal movement (≤ LNDMC_XY_VEL_MAX) and, until maybe-landed,
      a commanded descent (the set-point's vz ≥ 0.9 MPC_LAND_SPEED).
    - Maybe landed: ground contact (with a valid vertical velocity), the
      thrust at most MPC_THR_MIN + 0.1 (hover − MPC_THR_MIN) and no
      roll/pitch rotation over LNDMC_ROT_MAX (× 2.5 in the land phase).
    - Landed: maybe landed (mc_pos_control has the thrust at idle by then).

    Disarmed, every stage is true. The hover thrust is the estimate
    (``VehicleState.hover_thrust``) while it is valid — MPC_USE_HTE, in
    flight, and kept through a descent as the source keeps it — else
    MPC_THR_HOVER. Not modelled: the free-fall state, the ground-effect
    flag, the distance-to-ground check (the SITL has no range finder).

    Attributes: ``ground_contact``, ``maybe_landed``, ``landed`` (the
    hysteresis states), ``in_descend``, ``low_thrust`` (the last cycle's
    conditions, for the log)."""

    def __init__(self):
        self._ground = Hysteresis(True)
        self._maybe = Hysteresis(True)
        self._landed = Hysteresis(True)
        self._landed_time = None
        self._min_thrust_start = None
        self._hte_valid = False
        self._hover = None
        self.in_descend = False
        self.low_thrust = True

    @property
    def ground_contact(self) -> bool:
        return self._ground.state

    @property
    def maybe_landed(self) -> bool:
        return self._maybe.state

    @property
    def landed(self) -> bool:
        return self._landed.state

    def update(self, now: float, params: dict, armed: bool, s,
               setpoint_vz: float, climb_rate_control: bool = True):
        """One cycle at ``now`` with the estimate ``s`` (VehicleState) and
        the trajectory set-point's vz [m/s NED, NaN: none]."""
        trig = params["LNDMC_TRIG_TIME"] / 3.0
        for h in (self._ground, self._maybe, self._landed):
            h.time_from_false = trig
        hover = self._hover_thrust(params, armed, s)
        self._ground.set_state_and_update(
            self._ground_contact_state(now, params, armed, s, setpoint_vz,
                                       climb_rate_control, hover), now)
        self._maybe.set_state_and_update(
            self._maybe_landed_state(now, params, armed, s, hover), now)
        self._landed.set_state_and_update(self._landed_state(now, armed),
                                          now)

    def _in_land_phase(self, now) -> bool:
        return (self._landed_time is not None
                and now - self._landed_time < PX4_LAND_PHASE_TIME)

    def _hover_thrust(self, params, armed, s) -> float:
        # _update_params / _update_topics: the estimate replaces
        # MPC_THR_HOVER while it is valid (the last valid one is kept).
        estimate_valid = (bool(params["MPC_USE_HTE"]) and armed
                          and not self.landed
                          and _finite(getattr(s, "hover_thrust", None)))
        if not self.in_descend or estimate_valid:
            # "continue using valid hover thrust if it became invalid
            # during descent"
            self._hte_valid = estimate_valid
        if estimate_valid:
            self._hover = float(s.hover_thrust)
        if self._hover is None or not params["MPC_USE_HTE"]:
            return params["MPC_THR_HOVER"]
        return self._hover

    def _ground_contact_state(self, now, params, armed, s, setpoint_vz,
                              climb_rate_control, hover) -> bool:
        land_speed = 0.9 * max(params["MPC_LAND_SPEED"], 0.1)
        if s.local_velocity_valid:
            max_climb = min(0.5 * land_speed, params["LNDMC_Z_VEL_MAX"])
            if self._in_land_phase(now):
                max_climb = 2.5 * params["LNDMC_Z_VEL_MAX"]
            vertical = abs(float(s.velocity[2])) > max_climb
            horizontal = float(np.hypot(s.velocity[0], s.velocity[1])) > \
                params["LNDMC_XY_VEL_MAX"]
        else:
            vertical, horizontal = True, False
        fraction = PX4_LOW_THRUST_HTE if self._hte_valid else PX4_LOW_THRUST
        thr_min = params["MPC_THR_MIN"]
        thrust = getattr(s, "thrust", math.nan)
        # (an unknown thrust is never low: NaN compares false)
        self.low_thrust = bool(thrust <= thr_min + (hover - thr_min)
                               * fraction)
        ground_contact = self.low_thrust
        if climb_rate_control:
            self.in_descend = (_finite(setpoint_vz)
                               and float(setpoint_vz) >= land_speed)
            if not self.maybe_landed and not self.landed:
                ground_contact = ground_contact and self.in_descend
        else:
            self.in_descend = False
        if not armed:
            return True
        return ground_contact and not horizontal and not vertical

    def _maybe_landed_state(self, now, params, armed, s, hover) -> bool:
        if not armed:
            return True
        thr_min = params["MPC_THR_MIN"]
        minimum = thr_min + (hover - thr_min) * PX4_MIN_THRUST
        if getattr(s, "thrust", math.nan) <= minimum:
            if self._min_thrust_start is None:
                self._min_thrust_start = now
        else:
            self._min_thrust_start = None
            return False
        factor = 2.5 if self._in_land_phase(now) else 1.0
        rotation = float(np.hypot(s.rates[0], s.rates[1]))
        if rotation > math.radians(params["LNDMC_ROT_MAX"]) * factor:
            return False
        if s.local_velocity_valid:
            return self.ground_contact
        return now - self._min_thrust_start > PX4_NO_VZ_LANDED_TIME

    def _landed_state(self, now, armed) -> bool:
        if not self.maybe_landed:
            self._landed_time = None
        elif self._landed_time is None:
            self._landed_time = now
        if not armed:
            return True
        return self.maybe_landed


class ArduCopterLandDetector:
    """``Copter::update_land_detector`` (ArduCopter/land_detector.cpp) for a
    multicopter: disarmed, landed; landed, it stays so (the take-off is
    detected by the flight mode); else landed once, for
    LAND_DETECTOR_TRIGGER_SEC without a break, the motors are at their
    lower limit with the throttle mix at its minimum, the attitude error
    is under 30°, the 1 Hz filtered acceleration under
    LAND_DETECTOR_ACCEL_MAX and the vertical speed under
    LAND_DETECTOR_VEL_Z_MAX; maybe landed after
    LAND_DETECTOR_MAYBE_TRIGGER_SEC of it.

    The throttle mix (``Copter::update_throttle_mix``) is at its minimum
    while a descent is demanded and neither the attitude error nor the
    filtered acceleration (over LAND_CHECK_ACCEL_MOVING) is large. The
    attitude error is the tilt (the landing's attitude target is level);
    the large-angle *request* is not seen here (the station's loop makes
    the attitude target) and counts as absent; the acceleration is the
    estimated velocity's, differentiated and low-passed at 1 Hz as
    ArduCopter filters the AHRS's. No range finder, no weight-on-wheels.

    Attributes: ``landed`` (``ap.land_complete``), ``landed_maybe``,
    ``lower_limit`` (the last cycle's motor-limit condition, for the
    log)."""

    def __init__(self):
        self.landed = True
        self.landed_maybe = True
        self.lower_limit = True
        self._count_since = None
        self._accel = np.zeros(3)
        self._last = None       # (time, velocity)

    def _filter_accel(self, now, s):
        v = np.array(s.velocity, float)
        if self._last is not None:
            dt = now - self._last[0]
            if dt > 0.0:
                a = (v - self._last[1]) / dt
                # LowPassFilter: alpha = dt / (dt + 1 / (2π f_c)).
                alpha = dt / (dt + 1.0 / (2.0 * math.pi * AP_ACCEL_CUTOFF))
                self._accel = self._accel + alpha * (a - self._accel)
        self._last = (now, v)
        return float(np.linalg.norm(self._accel))

    def set_landed(self, landed: bool):
        """``Copter::set_land_complete`` (the count restarts)."""
        if self.landed != bool(landed):
            self._count_since = None
        self.landed = bool(landed)

    def update(self, now: float, armed: bool, s,
               descent_demanded: bool) -> bool:
        """One cycle; returns True when the landing was detected now."""
        accel = self._filter_accel(now, s)
        was = self.landed
        if not armed:
            self.set_landed(True)
        elif not self.landed:
            thrust = getattr(s, "thrust", math.nan)
            floor = getattr(s, "thrust_floor", math.nan)
            hover = getattr(s, "hover_thrust", math.nan)
            self.lower_limit = bool(thrust - floor < (
                AP_LOWER_LIMIT_HOVER_FRACTION * (hover - floor)))
            roll, pitch = float(s.attitude[0]), float(s.attitude[1])
            tilt = math.degrees(math.acos(min(1.0, math.cos(roll)
                                              * math.cos(pitch))))
            large_error = tilt > AP_ANGLE_ERROR_DEG
            mix_min = (descent_demanded and not large_error
                       and accel <= AP_ACCEL_MOVING)
            criteria = (self.lower_limit and mix_min and not large_error
                        and accel <= AP_ACCEL_MAX
                        and abs(float(s.velocity[2])) < AP_VEL_Z_MAX)
            if not criteria:
                self._count_since = None
            elif self._count_since is None:
                self._count_since = now
            elif now - self._count_since >= AP_TRIGGER - 1e-9:
                self.set_landed(True)
        self.landed_maybe = self.landed or (
            self._count_since is not None
            and now - self._count_since >= AP_MAYBE_TRIGGER - 1e-9)
        return self.landed and not was
