"""The mission supervisor: take-off → approach along waypoints until the
target is in view → visual servo until the camera-pose error is under the
thresholds → precision hold (the servo keeps running; optional) → land. It outputs the phase and switches the command source
between its own position hold and the task-priority controller.

The camera-pose error is *estimated* from the servo estimate alone (no
ground truth, so the same supervisor flies the hardware): the control
points c_j in C from UPnP and the desired control points c*_j = X_CdT c^T_j
give X_CCd by a rigid fit (c_C = X_CCd c_Cd).
"""

import math
from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.framework import BasicVector

from uam_drake.control.task_priority_config import SafetyTaskConfig
from uam_drake.control.estimator import STATUS_OK
from uam_drake.control.hierarchy import solve_hierarchy
from uam_drake.control.tasks import (
    SafetyState, approach_brake, escape_task, goal_relations,
    obstacle_offset, safety_task, smooth_activation, update_safety)
from uam_drake.control.supervisor_config import MissionConfig, SuccessCriteria
from uam_drake.leaf_system import LeafSystem
from uam_drake.vision.upnp import fit_rigid_transform

# HOLD: the marker is lost (or the controller faulted) during the servo,
# the supervisor holds the position. PRECISION: the precision hold after
# convergence, the servo running (appended last so the other codes keep
# their values).
TAKEOFF, APPROACH, SERVO, HOLD, LAND, LANDED, PRECISION = range(7)
PHASE_NAMES = ("takeoff", "approach", "servo", "hold", "land", "landed",
               "precision_hold")
# Touchdown: vertical speed below this [m/s] for this long [s] while landing.
TOUCHDOWN_SPEED = 0.03
TOUCHDOWN_TIME = 1.0
# The stages of the landing phase: stow the arm in place, fly back over
# the take-off point at the same altitude, descend.
STOW, RETURN, DESCEND = range(3)
# Height above the start [m] from which the take-off counts as airborne
# (on the ground an unchanged odometry reading is no gap).
LIFTOFF_HEIGHT = 0.05


@dataclass(frozen=True)
class MissionState:
    """Phase and bookkeeping of the supervisor (all plain numbers so it
    lives in a discrete state vector)."""

    phase: int = TAKEOFF
    waypoint: int = 0
    in_view: int = 0          # consecutive valid frames
    converged: int = 0        # consecutive frames under the thresholds
    lost_time: float = 0.0    # [s] since the marker was lost
    servo_time: float = 0.0   # [s] in servo + hold
    hold_x: float = 0.0       # position held while the marker is lost [m]
    hold_y: float = 0.0
    hold_z: float = 0.0
    hold_yaw: float = 0.0
    start_x: float = 0.0      # take-off position and heading
    start_y: float = 0.0
    start_z: float = 0.0
    start_yaw: float = 0.0
    success: int = 0          # 1 once the servo converged
    aborted: int = 0          # 1 if the servo was abandoned
    time_to_target: float = -1.0  # [s] mission time of convergence
    last_z: float = 0.0       # altitude at the previous step [m]
    still_time: float = 0.0   # [s] descending without moving (touchdown)
    hold_time: float = 0.0    # [s] in the precision-hold phase
    hold_start: float = -1.0  # [s] mission time the precision hold began
    #                           (after its settling; -1 not yet)
    land_stage: int = STOW    # STOW, RETURN or DESCEND while landing
    stage_time: float = 0.0   # [s] in the current landing stage
    blind_time: float = 0.0   # [s] since the odometry reading last changed
    blind_landing: int = 0    # 1: landing where it was, without odometry

    FIELDS = ("phase", "waypoint", "in_view", "converged", "lost_time",
              "servo_time", "hold_x", "hold_y", "hold_z", "hold_yaw",
              "start_x", "start_y", "start_z", "start_yaw", "success",
              "aborted", "time_to_target", "last_z", "still_time",
              "hold_time", "hold_start", "land_stage", "stage_time",
              "blind_time", "blind_landing")

    def to_vector(self) -> np.ndarray:
        return np.array([float(getattr(self, f)) for f in self.FIELDS])

    @staticmethod
    def from_vector(x) -> "MissionState":
        values = dict(zip(MissionState.FIELDS, x))
        for name in ("phase", "waypoint", "in_view", "converged", "success",
                     "aborted", "land_stage", "blind_landing"):
            values[name] = int(round(values[name]))
        return MissionState(**values)


_FIELD_NAMES = frozenset(MissionState.FIELDS)


def _replace(s: MissionState, **changes) -> MissionState:
    """``dataclasses.replace(s, **changes)`` for a MissionState without
    running its frozen ``__init__`` again (a mission step makes
    several copies): every field is an init field and there is no
    ``__post_init__``, so the copy is the same."""
    if not _FIELD_NAMES.issuperset(changes):
        raise TypeError(f"MissionState has no field(s) "
                        f"{sorted(set(changes) - _FIELD_NAMES)}")
    copy = object.__new__(MissionState)
    values = copy.__dict__
    values.update(s.__dict__)
    values.update(changes)
    return copy


def estimated_camera_error(control_points_C, desired_control_points_C):
    """(position [m], orientation [rad]) of the camera's error to the goal
    from the estimated control points (rigid fit c_C = X_CCd c_Cd)."""
    R, t = fit_rigid_transform(np.asarray(desired_control_points_C),
                               np.asarray(control_points_C))
    angle = math.acos(min(1.0, max(-1.0, 0.5 * (np.trace(R) - 1.0))))
    return float(np.linalg.norm(t)), angle


def _R_WB(rpy) -> np.ndarray:
    """R_WB = Rz(yaw) Ry(pitch) Rx(roll) (Drake's RollPitchYaw)."""
    roll, pitch, yaw = rpy
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), \
        math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def hold_command(p_WB, rpy, target, yaw_target, config: MissionConfig):
    """Body-frame velocity command toward ``target`` (P, speed-limited) and
    a heading P loop: [ν_B (3), ω_z]."""
    v_W = config.position_gain * (np.asarray(target) - np.asarray(p_WB))
    speed = np.linalg.norm(v_W)
    if speed > config.cruise_speed:
        v_W *= config.cruise_speed / speed
    yaw = rpy[2]
    error = math.atan2(math.sin(yaw_target - yaw), math.cos(yaw_target - yaw))
    return np.concatenate((_R_WB(rpy).T @ v_W, [config.yaw_gain * error]))


def _under(camera_error, fraction: float, criteria: SuccessCriteria):
    """The estimated error is under ``fraction`` of both thresholds."""
    return (camera_error is not None
            and camera_error[0] < fraction * criteria.position_tolerance
            and camera_error[1] < fraction * criteria.orientation_tolerance)


def _precision_step(s: MissionState, *, t, p_WB, rpy, camera_error,
                    ok: bool, config: MissionConfig,
                    criteria: SuccessCriteria, dt: float) -> MissionState:
    """The precision hold after convergence: the servo keeps running. It
    first settles (``converged_frames`` consecutive frames with the
    estimated error under ``hold_settle_fraction`` of the thresholds, or
    ``hold_settle_timeout``), then holds for ``hold_duration`` and lands.
    While the marker is lost or the controller faults the supervisor holds
    the position where that began (``lost_time`` > 0: its own command, as
    in HOLD) and the phase's clocks run on; the servo resumes when both
    are back, and after ``lost_timeout`` the mission lands (it had
    converged: no abort)."""
    s = _replace(s, hold_time=s.hold_time + dt)
    if not ok:
        if s.lost_time == 0.0:
            s = _replace(s, hold_x=p_WB[0], hold_y=p_WB[1], hold_z=p_WB[2],
                         hold_yaw=rpy[2], converged=0)
        s = _replace(s, lost_time=s.lost_time + dt)
        if s.lost_time > config.lost_timeout:
            s = _begin_landing(s, p_WB)
        return s
    s = _replace(s, lost_time=0.0)
    if s.hold_start < 0.0:
        inside = _under(camera_error, config.hold_settle_fraction, criteria)
        s = _replace(s, converged=s.converged + 1 if inside else 0)
        if (s.converged >= config.converged_frames
                or s.hold_time >= config.hold_settle_timeout - 1e-9):
            s = _replace(s, hold_start=t)
    elif t - s.hold_start >= config.hold_duration - 1e-9:
        s = _begin_landing(s, p_WB)
    return s
def _begin_landing(s: MissionState, p_WB, **changes) -> MissionState:
    """The switch to LAND: its first stage (stow) holds where it starts."""
    return _replace(s, phase=LAND, land_stage=STOW, stage_time=0.0,
                    hold_x=float(p_WB[0]), hold_y=float(p_WB[1]),
                    hold_z=float(p_WB[2]), **changes)


def odometry_lost(state: MissionState, p_WB, config: MissionConfig) -> bool:
    """Whether the supervisor flies without odometry: its reading
    unchanged for ``config.odometry_timeout`` in flight. Not on the ground
    (before lift-off, landed) nor in a landing's descent with odometry,
    where an unchanged reading is the touchdown it waits for."""
    s = state
    if s.blind_time < config.odometry_timeout - 1e-9 or s.phase == LANDED:
        return False
    if s.phase == LAND and s.land_stage == DESCEND and not s.blind_landing:
        return False
    return not (s.phase == TAKEOFF and p_WB[2] < s.start_z + LIFTOFF_HEIGHT)


def _blind_step(s: MissionState, p_WB, config: MissionConfig, dt: float,
                arm_stowed: bool) -> MissionState:
    """A step without odometry: the phase waits (the vehicle hovers,
    :func:`blind_command`); after ``lost_timeout`` the mission lands where
    it is (aborted unless it had converged): the arm stowed, then straight
    down for the time the last known height takes at the landing speed,
    plus TOUCHDOWN_TIME."""
    if s.phase != LAND:
        if s.blind_time > config.lost_timeout:
            s = _begin_landing(s, p_WB, aborted=0 if s.success else 1,
                               blind_landing=1)
        return s
    s = _replace(s, stage_time=s.stage_time + dt)
    if s.land_stage == DESCEND:
        height = max(s.last_z - s.start_z, 0.0)
        if s.stage_time >= height / config.landing_speed + TOUCHDOWN_TIME:
            s = _replace(s, phase=LANDED)
    elif s.land_stage == RETURN or arm_stowed or (
            s.stage_time > config.stow_timeout):
        # No return without odometry: down from where it is.
        s = _replace(s, land_stage=DESCEND, stage_time=0.0, blind_landing=1,
                     hold_x=float(p_WB[0]), hold_y=float(p_WB[1]))
    return s


def blind_command(state: MissionState, rpy,
                  config: MissionConfig) -> np.ndarray:
    """The base command without odometry: hover (zero velocity; the
    station's velocity loop holds it on its own inertial estimate), and in
    a landing's descent straight down at the landing speed."""
    command = np.zeros(4)
    if state.phase == LAND and state.land_stage == DESCEND:
        command[:3] = _R_WB(rpy).T @ np.array(
            [0.0, 0.0, -config.landing_speed])
    return command


def mission_step(state: MissionState, *, t: float, p_WB, rpy, servo_ok: bool,
                 camera_error, controller_ok: bool, config: MissionConfig,
                 criteria: SuccessCriteria, period: float,
                 arm_stowed: bool = True, odometry_fresh: bool = True):
    """One supervisor step: the new state and whether the controller's
    commands pass through (servo and precision-hold phases).
    ``camera_error`` is the estimated (position, orientation) error or None
    when unknown; ``period`` [s] is the supervisor's (the camera period);
    ``arm_stowed``: the arm is at its stowed pose (ends the landing's first
    stage).

    The landing (beyond the paper: it never strikes the target or lands
    beside it) goes through three stages: STOW (hold in place while the arm
    returns to its stowed pose, or ``stow_timeout``), RETURN (fly back over
    the take-off point at the same altitude, to within
    ``landing_tolerance``, or ``return_timeout``: e.g. the safety task
    keeps it off a take-off point beside an obstacle), DESCEND (straight
    down there until touchdown). The take-off point is clear ground: the
    vehicle stood there.

    ``odometry_fresh``: the odometry reading changed since the last step;
    while it has not for ``odometry_timeout`` in flight
    (:func:`odometry_lost`) the step is :func:`_blind_step`'s."""
    dt = period
    s = _replace(state, blind_time=(0.0 if odometry_fresh
                                    else state.blind_time + dt))
    if odometry_lost(s, p_WB, config):
        return _blind_step(s, p_WB, config, dt, arm_stowed)
    if s.phase == TAKEOFF:
        if p_WB[2] >= s.start_z + config.takeoff_altitude - 0.05:
            s = _replace(s, phase=APPROACH)
    if s.phase == APPROACH:
        s = _replace(s, in_view=s.in_view + 1 if servo_ok else 0)
        if s.waypoint < len(config.waypoints) and np.linalg.norm(
                np.asarray(config.waypoints[s.waypoint]) - p_WB) \
                < config.waypoint_tolerance:
            s = _replace(s, waypoint=s.waypoint + 1)
        if s.in_view >= config.in_view_frames:
            s = _replace(s, phase=SERVO, lost_time=0.0)
        elif s.waypoint >= len(config.waypoints):
            # Nothing in view at the end of the route: wait, then give up.
            s = _replace(s, lost_time=s.lost_time + dt)
            if s.lost_time > config.lost_timeout:
                s = _begin_landing(s, p_WB, aborted=1)
    elif s.phase in (SERVO, HOLD):
        s = _replace(s, servo_time=s.servo_time + dt)
        if s.phase == SERVO and not (servo_ok and controller_ok):
            s = _replace(s, phase=HOLD, lost_time=0.0, hold_x=p_WB[0],
                         hold_y=p_WB[1], hold_z=p_WB[2], hold_yaw=rpy[2],
                         converged=0)
        elif s.phase == HOLD:
            if servo_ok and controller_ok:
                s = _replace(s, phase=SERVO)
            else:
                s = _replace(s, lost_time=s.lost_time + dt)
                if s.lost_time > config.lost_timeout:
                    s = _begin_landing(s, p_WB, aborted=1)
        if s.phase == SERVO and camera_error is not None:
            inside = _under(camera_error, config.convergence_margin,
                            criteria)
            s = _replace(s, converged=s.converged + 1 if inside else 0)
            if s.converged >= config.converged_frames:
                # Converged: the time to target is now; the precision hold
                # (if any) follows before landing.
                s = _replace(s, success=1, time_to_target=t)
                s = (_replace(s, phase=PRECISION, converged=0, lost_time=0.0)
                     if config.hold_duration > 0.0
                     else _begin_landing(s, p_WB))
        if s.phase in (SERVO, HOLD) and s.servo_time > config.servo_timeout:
            s = _begin_landing(s, p_WB, aborted=1)
    elif s.phase == PRECISION:
        s = _precision_step(s, t=t, p_WB=p_WB, rpy=rpy,
                            camera_error=camera_error,
                            ok=servo_ok and controller_ok, config=config,
                            criteria=criteria, dt=dt)
    elif s.phase == LAND:
        s = _replace(s, stage_time=s.stage_time + dt)
        if s.land_stage == STOW and (
                arm_stowed or s.stage_time > config.stow_timeout):
            s = _replace(s, land_stage=RETURN, stage_time=0.0)
        if s.land_stage == RETURN and (math.hypot(
                p_WB[0] - s.start_x, p_WB[1] - s.start_y)
                < config.landing_tolerance
                or s.stage_time > config.return_timeout):
            s = _replace(s, land_stage=DESCEND, stage_time=0.0)
        if s.land_stage == DESCEND:
            # Touchdown: back at the take-off height, or no longer
            # descending for TOUCHDOWN_TIME (landed on something higher
            # than the start).
            still = abs(p_WB[2] - s.last_z) < TOUCHDOWN_SPEED * dt
            s = _replace(s, still_time=s.still_time + dt if still else 0.0)
            if p_WB[2] < s.start_z + 0.02 or s.still_time >= TOUCHDOWN_TIME:
                s = _replace(s, phase=LANDED)
    return _replace(s, last_z=float(p_WB[2]))


def servo_commands(state: MissionState) -> bool:
    """Whether the controller's commands pass through: the servo phase, and
    the precision hold while the servo is available."""
    return state.phase == SERVO or (state.phase == PRECISION
                                    and state.lost_time == 0.0)


def phase_target(state: MissionState, p_WB, config: MissionConfig):
    """The position p_WB the supervisor's own command heads for in its
    non-servo phases (None when landed)."""
    if state.phase == TAKEOFF:
        return np.array([state.start_x, state.start_y,
                         state.start_z + config.takeoff_altitude])
    if state.phase == APPROACH:
        if state.waypoint < len(config.waypoints):
            return np.asarray(config.waypoints[state.waypoint], float)
        if config.waypoints:
            return np.asarray(config.waypoints[-1], float)
        return np.array([state.start_x, state.start_y,
                         state.start_z + config.takeoff_altitude])
    if state.phase in (HOLD, PRECISION) or (state.phase == LAND
                                            and state.land_stage == STOW):
        return np.array([state.hold_x, state.hold_y, state.hold_z])
    if state.phase == LAND and state.land_stage == RETURN:
        return np.array([state.start_x, state.start_y, state.hold_z])
    if state.phase == LAND and state.blind_landing:
        return np.array([state.hold_x, state.hold_y, p_WB[2]])
    if state.phase == LAND:
        return np.array([state.start_x, state.start_y, p_WB[2]])
    return None


def stow_command(q_a, q_stow, config: MissionConfig) -> np.ndarray:
    """Arm rates toward the stowed pose: q̇ = k (q_stow − q_a), the whole
    vector scaled (direction kept) to at most ``config.stow_speed`` per
    joint (k = ``config.stow_gain``)."""
    qdot = config.stow_gain * (np.asarray(q_stow, float)
                               - np.asarray(q_a, float))
    peak = float(np.max(np.abs(qdot))) if qdot.size else 0.0
    if peak > config.stow_speed:
        qdot *= config.stow_speed / peak
    return qdot


def _phase_yaw(state: MissionState, rpy, config: MissionConfig) -> float:
    """The heading the supervisor's own command holds in its phase."""
    if state.phase == TAKEOFF:
        return state.start_yaw
    if state.phase == APPROACH:
        if not config.waypoint_yaw_deg:
            return state.start_yaw
        k = (state.waypoint if state.waypoint < len(config.waypoints)
             else -1)
        return math.radians(config.waypoint_yaw_deg[k])
    if state.phase in (HOLD, PRECISION):
        return state.hold_yaw
    return rpy[2]                         # LAND: the heading it has


def phase_command(state: MissionState, p_WB, rpy, config: MissionConfig,
                  target=None):
    """The supervisor's own command in its non-servo phases (and in the
    precision hold while the servo is unavailable): toward
    :func:`phase_target` (or ``target``, when the caller has it) with the
    phase's heading, and straight down at the landing speed in the last
    stage of the landing."""
    if state.phase == LANDED:
        return np.array([0.0, 0.0, -0.1, 0.0])  # keep it pressed down
    if state.phase not in (TAKEOFF, APPROACH, HOLD, PRECISION, LAND):
        raise ValueError(f"no own command in phase {state.phase}")
    if target is None:
        target = phase_target(state, p_WB, config)
    command = hold_command(p_WB, rpy, target, _phase_yaw(state, rpy, config),
                           config)
    if state.phase == LAND and state.land_stage == DESCEND:
        # Straight down at the landing speed, in B.
        command[:3] += _R_WB(rpy).T @ np.array(
            [0.0, 0.0, -config.landing_speed])
    return command


def safety_filter(command, obstacle_vectors, state: SafetyState,
                  config: SafetyTaskConfig, dt: float, goal_B=None):
    """The supervisor's own base command (take-off, approach, hold, land)
    through the same safety task the controller puts on top of its stack
    (Eqs. 32–34 with the engagement margin, hysteresis and smooth
    activation of :func:`update_safety`): q̇ = J_I^# σ̃_I + N_I u, with the
    command u = [ν_B, ω_z] as the only lower task, and, with
    ``config.escape_gain`` > 0, the tangential escape of
    :func:`uam_drake.control.tasks.escape_task` between the two (the part
    of u into the obstacle given back along the sphere's tangent, when the
    obstacle stands between B and ``goal_B``, the displacement (3, in B)
    to the command's target, or always if None); u is
    first capped by :func:`uam_drake.control.tasks.approach_brake`. Returns
    (filtered command (4), new SafetyState, obstacle distance [m])."""
    d_o = obstacle_offset(obstacle_vectors)
    u = approach_brake(d_o, np.asarray(command, dtype=float),
                       config.inflation_radius, config.brake_gain)
    distance = float(np.linalg.norm(d_o))
    blocking, state, margin, band = goal_relations(d_o, goal_B, config,
                                                   state)
    leaving = float(d_o @ u[:3]) >= 0.0
    state = update_safety(distance, state, config.inflation_radius,
                          band, config.activation_time, dt,
                          leaving, margin)
    activation = smooth_activation(state.ramp)
    if activation <= 0.0:
        return u.copy(), state, distance
    task = safety_task(d_o, True, config.inflation_radius + margin,
                       config.gain, band, config.axis_threshold,
                       num_arm_joints=0, activation=config.activation)[0]
    jacobians, rates = [task.jacobian], [task.rate]
    if config.escape_gain > 0.0 and blocking:
        escape, side = escape_task(d_o, u[:3], state.side,
                                   config.escape_gain, config.escape_speed,
                                   num_arm_joints=0)
        state = replace(state, side=side)
        if escape is not None:
            jacobians.append(escape.jacobian)
            rates.append(escape.rate)
    result = solve_hierarchy(jacobians + [np.eye(4)], rates + [u],
                             check=False)
    filtered = activation * result.velocity + (1.0 - activation) * u
    return filtered, state, distance


class MissionSupervisor(LeafSystem):
    """The mission's phases and the switch of the command source.

    .. pydrake_system::

        name: MissionSupervisor
        input_ports:
        - base_position
        - base_attitude
        - servo_status
        - control_points_C
        - controller_base_command
        - controller_arm_command
        - controller_fault
        - obstacle_vectors (with a safety config)
        output_ports:
        - base_velocity_command
        - arm_velocity_command
        - phase
        - mission_state
        - camera_error_estimate

    Inputs: the station's ``base_position`` (odometry p_WB),
    ``base_attitude`` (rpy) and, with a ``safety`` config,
    ``obstacle_vectors`` (3k; the own commands then pass the safety task,
    :func:`safety_filter`); the estimator's ``servo_status`` and
    ``control_points_C`` (12); the task-priority controller's commands and
    its fault flag (1; > 0.5 = fault). Outputs: the commands for the
    station (the controller's in the servo phase and in the precision hold
    while the servo is available, :func:`servo_commands`; the supervisor's
    position hold, take-off, approach or landing otherwise, with the arm
    held still), ``phase`` (1; see PHASE_NAMES), ``mission_state``
    (the MissionState vector) and ``camera_error_estimate`` (2: position
    [m], orientation [rad], from the control points). Discrete, periodic at
    ``period`` [s] (the camera period) with ``offset`` (set it just after
    the controller's tick so its fresh command passes through within the
    same frame).
    """

    def __init__(self, config: MissionConfig, criteria: SuccessCriteria, *,
                 desired_control_points_C, initial_position,
                 initial_yaw: float, period: float, offset: float = 0.0,
                 safety: SafetyTaskConfig = None,
                 num_obstacle_vectors: int = 1, stow_position=None):
        super().__init__()
        self.set_name("MissionSupervisor")
        self._config = config
        self._period = float(period)
        self._criteria = criteria
        self._desired = np.asarray(desired_control_points_C, dtype=float)
        self._position = self.DeclareVectorInputPort("base_position",
                                                     BasicVector(3))
        self._attitude = self.DeclareVectorInputPort("base_attitude",
                                                     BasicVector(3))
        self._status = self.DeclareVectorInputPort("servo_status",
                                                   BasicVector(1))
        self._control_points = self.DeclareVectorInputPort(
            "control_points_C", BasicVector(12))
        self._base = self.DeclareVectorInputPort("controller_base_command",
                                                 BasicVector(4))
        self._arm = self.DeclareVectorInputPort("controller_arm_command",
                                                BasicVector(6))
        self._fault = self.DeclareVectorInputPort("controller_fault",
                                                  BasicVector(1))
        # With ``safety``, the own commands pass the safety task
        # (:func:`safety_filter`) on the station's ``obstacle_vectors``.
        self._safety = safety
        self._obstacles = None
        if safety is not None:
            self._obstacles = self.DeclareVectorInputPort(
                "obstacle_vectors", BasicVector(3 * num_obstacle_vectors))
        self._safety_state = self.DeclareDiscreteState(SafetyState.SIZE)
        # With ``stow_position`` (the arm's take-off pose q_a [rad]), the
        # landing first stows the arm, read on ``arm_position``.
        self._stow = None
        self._arm_position = None
        if stow_position is not None:
            self._stow = np.asarray(stow_position, dtype=float).reshape(6)
            self._arm_position = self.DeclareVectorInputPort(
                "arm_position", BasicVector(6))
        p = np.asarray(initial_position, dtype=float)
        initial = MissionState(start_x=p[0], start_y=p[1], start_z=p[2],
                               start_yaw=initial_yaw, hold_x=p[0],
                               hold_y=p[1], hold_z=p[2],
                               hold_yaw=initial_yaw)
        self._state = self.DeclareDiscreteState(initial.to_vector())
        # The previous step's odometry reading (none yet).
        self._last_position = self.DeclareDiscreteState(np.full(3, np.nan))
        self._commands = self.DeclareDiscreteState(10)
        self._error = self.DeclareDiscreteState(np.full(2, -1.0))
        self.DeclareVectorOutputPort(
            "base_velocity_command", 4,
            lambda c, o: o.SetFromVector(
                c.get_discrete_state(self._commands).value()[:4]),
            prerequisites_of_calc={self.discrete_state_ticket(
                self._commands)})
        self.DeclareVectorOutputPort(
            "arm_velocity_command", 6,
            lambda c, o: o.SetFromVector(
                c.get_discrete_state(self._commands).value()[4:]),
            prerequisites_of_calc={self.discrete_state_ticket(
                self._commands)})
        self.DeclareVectorOutputPort(
            "phase", 1, lambda c, o: o.SetAtIndex(
                0, c.get_discrete_state(self._state).value()[0]),
            prerequisites_of_calc={self.discrete_state_ticket(self._state)})
        self.DeclareStateOutputPort("mission_state", self._state)
        self.DeclareStateOutputPort("camera_error_estimate", self._error)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, offset,
                                                self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    def _update(self, context, discrete_state):
        state = MissionState.from_vector(
            context.get_discrete_state(self._state).value())
        p_WB = self._position.Eval(context)
        rpy = self._attitude.Eval(context)
        servo_ok = bool(self._status.Eval(context)[0] == STATUS_OK)
        controller_ok = not (self._fault.Eval(context)[0] > 0.5)
        error = None
        if servo_ok:
            c_C = self._control_points.Eval(context).reshape(4, 3)
            if np.isfinite(c_C).all():
                error = estimated_camera_error(c_C, self._desired)
        if not (np.isfinite(p_WB).all() and np.isfinite(rpy).all()):
            # Odometry lost: hover in place with the arm still.
            discrete_state.get_mutable_vector(self._commands).SetZero()
            return
        q_a = (self._arm_position.Eval(context) if self._stow is not None
               else None)
        if q_a is not None and not np.isfinite(q_a).all():
            q_a = None
        # (Only a step that starts in LAND reads it.)
        stowed = (state.phase != LAND or q_a is None
                  or float(np.max(np.abs(q_a - self._stow)))
                  < self._config.stow_tolerance)
        fresh = not np.array_equal(
            p_WB, context.get_discrete_state(self._last_position).value())
        discrete_state.get_mutable_vector(self._last_position).SetFromVector(
            p_WB)
        state = mission_step(state, t=context.get_time(), p_WB=p_WB, rpy=rpy,
                             servo_ok=servo_ok, camera_error=error,
                             controller_ok=controller_ok,
                             config=self._config, criteria=self._criteria,
                             period=self._period, arm_stowed=stowed,
                             odometry_fresh=fresh)
        blind = odometry_lost(state, p_WB, self._config)
        if servo_commands(state) and not blind:
            base = self._base.Eval(context)
            arm = self._arm.Eval(context)
            command = np.concatenate((base, arm))
            if not np.isfinite(command).all():
                command = np.zeros(10)
        else:
            target = (None if blind
                      else phase_target(state, p_WB, self._config))
            base = (blind_command(state, rpy, self._config) if blind
                    else phase_command(state, p_WB, rpy, self._config,
                                       target))
            if self._safety is not None and state.phase != LANDED:
                x = context.get_discrete_state(self._safety_state).value()
                vectors = self._obstacles.Eval(context)
                if np.isfinite(vectors).all():
                    goal_B = (None if target is None else
                              _R_WB(rpy).T @ (target - np.asarray(p_WB)))
                    base, safety, _ = safety_filter(
                        base, vectors,
                        SafetyState.from_vector(x), self._safety,
                        self._period, goal_B)
                    discrete_state.get_mutable_vector(
                        self._safety_state).SetFromVector(
                            safety.to_vector())
            arm = np.zeros(6)
            if state.phase == LAND and q_a is not None:
                arm = stow_command(q_a, self._stow, self._config)
            command = np.concatenate((base, arm))
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            state.to_vector())
        discrete_state.get_mutable_vector(self._commands).SetFromVector(
            command)
        discrete_state.get_mutable_vector(self._error).SetFromVector(
            error if error is not None else [-1.0, -1.0])
