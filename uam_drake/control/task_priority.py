"""The task-priority controller as a Drake LeafSystem: the hierarchy of
Eq. 30 on the UAM (or the weighted-sum baseline of the paper's ref. [28]).

The math is in ``uam_drake.control.hierarchy`` (projectors, inverses, Eq. 24)
and ``uam_drake.control.tasks`` (task errors and Jacobians, the controller's
own MultibodyPlant); this module only moves data, applies the command
bounds and guards against bad values.
"""

import math
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.systems.framework import BasicVector

from uam_drake.control.controller_config import (
    TaskPriorityConfig, ValidateTaskPriorityConfig)
from uam_drake.control.estimator import STATUS_OK
from uam_drake.control.hierarchy import (
    Damping, level_inverse, solve_hierarchy)
from uam_drake.control.tasks import (
    NUM_BASE, SafetyState, Task, UamKinematics, approach_brake, cog_task,
    escape_task, gaze_task, goal_relations, joint_limit_task, motion_gamma,
    motion_weight, obstacle_offset, safety_task, servo_task,
    smooth_activation, update_safety)
from uam_drake.leaf_system import LeafSystem

# Diagnostics layout: MAX_LEVELS blocks of LEVEL_FIELDS (in the order of the
# configured stack; absent levels are zero with present = 0), then
# GLOBAL_FIELDS.
MAX_LEVELS = 4
MAX_SINGULAR_VALUES = 6
LEVEL_FIELDS = ("task", "present", "error", "rank", "nullity") + tuple(
    f"singular_value_{i}" for i in range(MAX_SINGULAR_VALUES))
GLOBAL_FIELDS = ("law", "gamma", "servo_distance", "obstacle_distance",
                 "safety_engaged", "safety_activation", "velocity_scale",
                 "acceleration_scale", "servo_ok", "fault")
DIAGNOSTICS_SIZE = MAX_LEVELS * len(LEVEL_FIELDS) + len(GLOBAL_FIELDS)
# Codes of the `task` field and of the `law` field.
TASK_CODES = {"I": 1.0, "S": 2.0, "G": 3.0, "L": 4.0, "Σ": 5.0}
LAW_CODES = {"hierarchical": 1.0, "weighted_sum": 2.0}

NUM_DOF = 10
# The ``task_velocities`` output: one NUM_DOF block per task, in this order
# (Σ is the weighted-sum baseline's combined secondary task).
TASK_VELOCITY_SLOTS = ("I", "S", "G", "L", "Σ")
TASK_VELOCITIES_SIZE = len(TASK_VELOCITY_SLOTS) * NUM_DOF
# The escape's tasks (tangential escape E, gaze V): under the safety task
# while it is engaged, reported in its slot (no diagnostics level).
ESCAPE_TASKS = ("E", "V")
_SLOT_OF_TASK = {name: TASK_VELOCITY_SLOTS.index(
    "I" if name in ESCAPE_TASKS else name)
    for name in TASK_VELOCITY_SLOTS + ESCAPE_TASKS}
# Within r_I + m + b + this [m] of an obstacle the controller estimates
# whether it stands in the way to the goal.
NEAR_OBSTACLE = 0.5


def UnpackDiagnostics(vector) -> dict:
    """The ``diagnostics`` output as a dict: ``levels`` (list of dicts with
    ``task`` (name), ``error``, ``rank``, ``nullity``, ``singular_values``),
    present levels only, and the GLOBAL_FIELDS."""
    v = np.asarray(vector, dtype=float)
    names = {code: name for name, code in TASK_CODES.items()}
    levels = []
    k = len(LEVEL_FIELDS)
    for i in range(MAX_LEVELS):
        block = v[i * k:(i + 1) * k]
        if block[1] < 0.5:
            continue
        rows = 1 if block[0] != TASK_CODES["S"] else 6
        levels.append(dict(task=names.get(block[0], "?"), error=block[2],
                           rank=int(round(block[3])),
                           nullity=int(round(block[4])),
                           singular_values=block[5:5 + rows].copy()))
    out = dict(levels=levels)
    start = MAX_LEVELS * k
    for j, name in enumerate(GLOBAL_FIELDS):
        out[name] = float(v[start + j])
    return out


# ----------------------------------------------------------------------------
# Command bounds (plain functions).

def velocity_scale(qdot, max_linear_speed, max_yaw_rate,
                   max_joint_speed) -> float:
    """The largest s ≤ 1 with s q̇ within the bounds: ‖ν‖ ≤ max_linear_speed,
    |ω_z| ≤ max_yaw_rate, |q̇_i| ≤ max_joint_speed."""
    q = np.asarray(qdot, dtype=float).tolist()   # floats: 10 entries
    s = 1.0
    linear = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    if linear > max_linear_speed:
        s = min(s, max_linear_speed / linear)
    yaw = abs(q[3])
    if yaw > max_yaw_rate:
        s = min(s, max_yaw_rate / yaw)
    joint = max(map(abs, q[NUM_BASE:]), default=0.0)
    if joint > max_joint_speed:
        s = min(s, max_joint_speed / joint)
    return s


def limit_command(desired, previous, limits, dt):
    """The bounded command: the velocity bounds scale the whole desired
    vector (direction kept), then the acceleration bounds scale the whole
    change from ``previous`` (the command moves along the straight segment
    toward the velocity-limited one). Never clipped per component.

    Returns (command, velocity_scale, acceleration_scale)."""
    desired = np.asarray(desired, dtype=float)
    s_v = velocity_scale(desired, limits.max_linear_speed,
                         limits.max_yaw_rate, limits.max_joint_speed)
    target = s_v * desired
    previous = np.asarray(previous, dtype=float)
    change = target - previous
    s_a = velocity_scale(change,
                         limits.max_linear_acceleration * dt,
                         limits.max_yaw_acceleration * dt,
                         limits.max_joint_acceleration * dt)
    return previous + s_a * change, s_v, s_a


# ----------------------------------------------------------------------------

def solve_stack(stack, config: TaskPriorityConfig, varpi,
                damping: Damping = None, inverses: dict = None):
    """The hierarchy (Eq. 24) of ``stack`` (Tasks, highest priority first)
    with the configured ϖ compensation: "additive" folds −J̄_i ϖ into the
    rates (Eq. 15; only S has a J̄), "recursive" is Eq. 25. ``inverses``
    (None or {task name: J^# from level_inverse}) are tasks' inverses
    already computed (with ``damping``)."""
    jacobians = [t.jacobian for t in stack]
    weights = [t.weight for t in stack]
    if inverses:
        inverses = [inverses.get(t.name) for t in stack]
    if config.compensation == "additive":
        rates = [t.compensated_rate(varpi) if t.name in ("S", "V")
                 else t.rate for t in stack]
        return solve_hierarchy(
            jacobians, rates, weights, damping=damping,
            rank_tolerance=config.rank_tolerance, check=False,
            inverses=inverses or None)
    return solve_hierarchy(
        jacobians, [t.rate for t in stack], weights,
        bar_jacobians=[t.bar_jacobian for t in stack], varpi=varpi,
        compensation="recursive", damping=damping,
        rank_tolerance=config.rank_tolerance, check=False,
        inverses=inverses or None)


@dataclass
class ControllerInputs:
    """One sample of the controller's input ports (see
    :class:`TaskPriorityController`); ``obstacles`` None = unconnected."""

    twist: np.ndarray
    sigma: np.ndarray
    control_points: np.ndarray
    status: float
    attitude: np.ndarray
    gyro: np.ndarray
    q_a: np.ndarray
    obstacles: np.ndarray


@dataclass(frozen=True)
class ControllerState:
    """The controller's memory between steps: the last ``command`` (10,
    ν_B, ω_z, q̇_a: the acceleration bound's reference) and the safety
    task's activation ``safety`` (hysteresis flag and ramp)."""

    command: np.ndarray
    safety: SafetyState = field(default_factory=SafetyState)


@dataclass(frozen=True)
class ControllerOutputs:
    """One step's outputs: ``command`` (10), ``diagnostics``
    (DIAGNOSTICS_SIZE, see UnpackDiagnostics), ``task_velocities``
    (TASK_VELOCITIES_SIZE) and ``fault`` (the inputs or the solution were
    non-finite, or the law undefined: the command is then zero)."""

    command: np.ndarray
    diagnostics: np.ndarray
    task_velocities: np.ndarray
    fault: bool


def diagnostics_template(config: TaskPriorityConfig) -> np.ndarray:
    """The diagnostics before any step (and of a faulted one, with the
    fault flag set): zero but the law code."""
    d = np.zeros(DIAGNOSTICS_SIZE)
    d[MAX_LEVELS * len(LEVEL_FIELDS)] = LAW_CODES[config.law]
    return d


def controller_step(inputs: ControllerInputs, state: ControllerState,
                    config: TaskPriorityConfig, kinematics: UamKinematics,
                    *, acceleration_bound: bool = True):
    """One step of the task-priority controller (the law of
    :class:`TaskPriorityController`, which only reads its ports, calls
    this and stores the result): a pure function of the inputs, the state
    and the configuration (``kinematics`` is the controller's model of
    ``config.model``).

    ``acceleration_bound`` False leaves the command's acceleration bound
    out (the continuous-time law of the linearization; the bound is a rate
    limit over ``config.period``). Returns (ControllerOutputs, the next
    ControllerState); a fault leaves the safety state as it was and the
    command zero. Raises nothing for bad values (they are faults)."""
    result = None
    if _finite(inputs):
        try:
            result = _step(inputs, state, config, kinematics,
                           acceleration_bound)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError):
            result = None
    if result is None:
        diag = diagnostics_template(config)
        diag[-1] = 1.0
        return (ControllerOutputs(np.zeros(NUM_DOF), diag,
                                  np.zeros(TASK_VELOCITIES_SIZE), True),
                ControllerState(np.zeros(NUM_DOF), state.safety))
    command, diag, safety, terms = result
    return (ControllerOutputs(command, diag, terms, False),
            ControllerState(command, safety))


# The step's parts.

_sum = np.add.reduce     # ndarray.sum without its Python-level wrapper


def _finite(inputs: ControllerInputs) -> bool:
    total = (_sum(inputs.twist) + _sum(inputs.sigma)
             + _sum(inputs.control_points) + inputs.status
             + _sum(inputs.attitude) + _sum(inputs.gyro)
             + _sum(inputs.q_a))
    if inputs.obstacles is not None:
        total += _sum(inputs.obstacles)
    return bool(np.isfinite(total))


def _step(inputs: ControllerInputs, state: ControllerState, config,
          kin: UamKinematics, acceleration_bound: bool):
    """One control step; returns (command, diagnostics, safety state, task
    terms) or None if anything came out non-finite."""
    m = kin.num_arm_joints
    period = config.period
    damping = (Damping(config.damping.threshold, config.damping.max_damping)
               if config.damping.enabled else None)
    servo_ok = inputs.status == STATUS_OK
    varpi = inputs.gyro[:2]
    roll, pitch = float(inputs.attitude[0]), float(inputs.attitude[1])
    q_a = inputs.q_a
    names = list(config.tasks)

    # Motion distribution (Eqs. 17–19).
    c_1 = inputs.control_points[:3]
    distance = math.sqrt(float(c_1 @ c_1))
    if not distance > 0.0:
        distance = config.servo.default_distance
    sv = config.servo
    gamma = motion_gamma(distance, sv.gamma_min, sv.near_distance,
                         sv.far_distance, sv.gamma_margin)

    tasks = {}
    J_qa = None
    if "S" in names:
        J_qa = kin.camera_jacobian(q_a)
        twist = inputs.twist if servo_ok else np.zeros(6)
        weight = motion_weight(gamma, m) if sv.motion_distribution \
            else None
        tasks["S"] = servo_task(J_qa, twist, inputs.sigma, weight)
    if "G" in names:
        p_BG, J_BG = kin.arm_cog(q_a)
        tasks["G"] = cog_task(p_BG, J_BG, roll, pitch, config.cog.gain)
    if "L" in names:
        tasks["L"] = joint_limit_task(q_a, kin.lower,
                                      kin.upper,
                                      config.joint_limits.gain)
    # The servo task's inverse (Eq. 18) is the same in every hierarchy of
    # the step (with and without the safety task): inverted once.
    shared = ({"S": level_inverse(tasks["S"].jacobian, tasks["S"].weight,
                                  damping)} if "S" in tasks else None)

    # Safety (Eqs. 32–34) with hysteresis and smooth activation.
    safety = state.safety
    obstacle_distance = 0.0
    activation = 0.0
    result_off = None
    escape = brake = None
    if "I" in names:
        sc = config.safety
        if inputs.obstacles is not None:
            d_o = obstacle_offset(inputs.obstacles)
        else:
            d_o = np.array([-1e3, 0.0, 0.0])  # none
        obstacle_distance = math.sqrt(float(d_o @ d_o))
        if inputs.obstacles is not None:
            brake = d_o
        # Inactive: H = 0, so J_I H = 0 and no rate (Eq. 34).
        off = Task("I", np.array([sc.gain * (sc.inflation_radius
                                             - obstacle_distance)]),
                   np.zeros((1, NUM_DOF)), np.zeros((1, 2)),
                   np.zeros(1))
        # The goal's displacement in B: the camera moves along −σ_S (rate
        # −Λ_S σ_S), so ≈ −R_BC σ_S[:3]. It tells whether the obstacle is
        # in the way (then the escape) and whether the goal lies inside
        # the margins' band (then the paper's radius alone, so the goal
        # stays reachable). Unknown (no servo estimate): in the way, not
        # inside.
        goal_B = None
        if (servo_ok and J_qa is not None and inputs.obstacles is not None
                and obstacle_distance < sc.inflation_radius
                + sc.engage_margin + sc.hysteresis + NEAR_OBSTACLE):
            goal_B = -(kin.camera_pose(q_a).rotation().matrix()
                       @ inputs.sigma[:3])
        blocking, safety, margin, band = goal_relations(d_o, goal_B, sc,
                                                        safety)
        leaving = False
        if safety.engaged and obstacle_distance >= sc.inflation_radius:
            # Release test: does the motion without the safety task
            # leave the obstacle (unilateral clamp)?
            result_off = _solve(names, tasks, off, varpi, config, damping,
                                shared)
            leaving = float(d_o @ result_off[0].velocity[:3]) >= 0.0
        safety = update_safety(obstacle_distance, safety,
                               sc.inflation_radius, band,
                               sc.activation_time, period,
                               leaving, margin)
        activation = smooth_activation(safety.ramp)
        # Engaged, the task pushes out to r_I + m + b.
        on = (safety_task(d_o, True,
                          sc.inflation_radius + margin, sc.gain,
                          band, sc.axis_threshold, m, sc.activation)[0]
              if activation > 0.0 else None)
        if activation > 0.0 and sc.escape_gain > 0.0 and blocking:
            # The tangential escape from what the clamp blocks of the
            # motion without the safety task.
            if result_off is None:
                result_off = _solve(names, tasks, off, varpi, config,
                                    damping, shared)
            escape, side = escape_task(d_o, result_off[0].velocity[:3],
                                       safety.side, sc.escape_gain,
                                       sc.escape_speed, m)
            safety = replace(safety, side=side)
            if (escape is not None and J_qa is not None and servo_ok
                    and sc.gaze_gain > 0.0):
                gaze = gaze_task(c_1, J_qa, sc.gaze_gain)
                escape = [escape] + ([gaze] if gaze is not None else [])
            elif escape is not None:
                escape = [escape]
    else:
        on = off = None

    result_on = (_solve(names, tasks, on, varpi, config, damping, shared,
                        escape)
                 if activation > 0.0 else None)
    if activation < 1.0 and result_off is None:
        result_off = _solve(names, tasks, off, varpi, config, damping, shared)
    if activation <= 0.0:
        qdot = result_off[0].velocity
    elif activation >= 1.0:
        qdot = result_on[0].velocity
    else:
        qdot = (activation * result_on[0].velocity
                + (1.0 - activation) * result_off[0].velocity)
    report = result_on if activation >= 0.5 else result_off

    if brake is not None:
        qdot = approach_brake(brake, qdot, config.safety.inflation_radius,
                              config.safety.brake_gain)
    if acceleration_bound:
        command, s_v, s_a = limit_command(qdot, state.command,
                                          config.limits, period)
    else:
        lim = config.limits
        s_v = velocity_scale(qdot, lim.max_linear_speed, lim.max_yaw_rate,
                             lim.max_joint_speed)
        command, s_a = qdot * s_v, 1.0
    values = []
    result, level_tasks = report
    level_pairs = [(task, level) for task, level in zip(level_tasks,
                                                         result.levels)
                   if task.name not in ESCAPE_TASKS]   # no slots of their own
    for task, level in level_pairs:
        sv_values = level.singular_values.tolist()[:MAX_SINGULAR_VALUES]
        error = (math.sqrt(float(task.error @ task.error))
                 if task.name == "S" else float(task.error.sum())
                 if task.name == "I" else float(task.error[0]))
        values += [TASK_CODES[task.name], 1.0, error, level.rank,
                   level.nullity] + sv_values + [0.0] * (
                       MAX_SINGULAR_VALUES - len(sv_values))
    values += [0.0] * (len(LEVEL_FIELDS) * (MAX_LEVELS
                                             - len(level_pairs)))
    values += [LAW_CODES[config.law], gamma, distance, obstacle_distance,
               float(safety.engaged), activation, s_v, s_a,
               float(servo_ok), 0.0]
    diag = np.array(values)
    # Each task's term N_{0|…|i−1} J_i^# σ̃_i (blended like q̇ during
    # the safety ramp), for the actuator-velocities-per-task plots.
    terms = np.zeros((len(TASK_VELOCITY_SLOTS), NUM_DOF))
    for weight, solved in ((activation, result_on),
                           (1.0 - activation, result_off)):
        if solved is None or weight <= 0.0:
            continue
        for task, level in zip(solved[1], solved[0].levels):
            terms[_SLOT_OF_TASK[task.name]] += weight * level.contribution
    terms = terms.reshape(-1)
    if not math.isfinite(float(_sum(command)) + float(_sum(diag))
                         + float(_sum(terms))):
        return None
    return command, diag, safety, terms


def _solve(names, tasks, safety, varpi, config, damping, inverses,
           escape=None):
    """The hierarchy (or weighted sum) for one safety variant, with the
    ``escape`` tasks (None or a list: E, and V when the target is tracked)
    right under the safety task (``inverses``: see solve_stack); returns
    (HierarchyResult, level tasks)."""
    stack = []
    for name in names:
        stack.append(safety if name == "I" else tasks[name])
        if name == "I" and escape is not None:
            stack.extend(escape)
    if config.law == "weighted_sum":
        split = [t.name for t in stack].index("S") + 1
        subtasks = stack[split:]
        stack = stack[:split]
        if subtasks:
            w = {"G": config.weighted_sum.cog_weight,
                 "L": config.weighted_sum.joint_limit_weight}
            weights = [w[t.name] for t in subtasks]
            stack.append(Task(
                "Σ",
                np.array([sum(wk * t.error[0]
                              for wk, t in zip(weights, subtasks))]),
                sum(wk * t.jacobian for wk, t in zip(weights, subtasks)),
                np.zeros((1, 2)),
                np.array([sum(wk * t.rate[0]
                              for wk, t in zip(weights, subtasks))])))
    return solve_stack(stack, config, varpi, damping, inverses), stack


class TaskPriorityController(LeafSystem):
    """The hierarchical task-priority controller of Eq. 30 (or the
    weighted-sum baseline), periodic at the camera period.

    .. pydrake_system::

        name: TaskPriorityController
        input_ports:
        - camera_twist
        - servo_error
        - control_points_C
        - servo_status
        - base_attitude
        - base_angular_velocity
        - arm_position
        - obstacle_vectors
        output_ports:
        - base_velocity_command
        - arm_velocity_command
        - diagnostics
        - fault
        - task_velocities

    Inputs, from the estimator (``uam_drake.control.estimator``):
    ``camera_twist`` (6) −Λ_S σ_S = [t; Ω] in C, the servo task's rate
    (Eqs. 9, 13); ``servo_error`` (6) σ_S (Eq. 13; reported only);
    ``control_points_C`` (12) c_j in C [m], d = ‖c_1‖ drives γ(d) (Eq. 19);
    ``servo_status`` (1) the estimator's ``status`` (1 = OK; otherwise the
    servo rate is zero: the servo task keeps its place and holds the
    camera, with the gyro compensation). From the station:
    ``base_attitude`` (3) roll, pitch, yaw [rad] (R_b of Eq. 36);
    ``base_angular_velocity`` (3) gyro in B, ϖ = (ω_x, ω_y) (Eq. 14);
    ``arm_position`` (6) q_a [rad]; ``obstacle_vectors`` (3k) B to the k
    nearest obstacle points, in B [m] (d_o = −nearest, Eq. 32; unconnected
    = no obstacle).

    Outputs (state, zero-order hold): ``base_velocity_command`` (4)
    ν_x, ν_y, ν_z [m/s] in B, ω_z [rad/s]; ``arm_velocity_command`` (6)
    q̇_a [rad/s]; ``diagnostics`` (DIAGNOSTICS_SIZE, see UnpackDiagnostics):
    per level the task error, rank and singular values of J_i N_{0|…|i−1},
    dim N_{0|…|i}, then γ, d, safety state, the bound scales and flags;
    ``fault`` (1): 1 when an input or the solution was non-finite (the
    command is then zero), else 0; ``task_velocities`` (50): each task's
    term N_{0|…|i−1} J_i^# σ̃_i of Eq. 24 (before the command bounds), one
    10-vector per task in TASK_VELOCITY_SLOTS order (I, S, G, L, Σ), zero
    for absent tasks — the actuator velocities split by task (Fig. 9).
    Nothing non-finite ever leaves the system.

    The law (Eq. 30 with docs/equations.md §7.1): q̇ = J_I^# σ̃_I + N_I J_S^# ξ
    + N_{I|S} J_G⁺ σ̃_G + N_{I|S|G} J_L⁺ σ̃_L with ξ = −Λ_S σ_S − J̄_S ϖ
    (Eq. 15, additive compensation) or the Eq. 25 recursion, in the order
    and subset of ``config.tasks``; J_S^# weighted by W(d) (Eqs. 17–19);
    J_I^# = (J_I H)⁺ (Eq. 34). Beyond the paper, the safety task engages
    below r_I and releases beyond r_I + b (hysteresis) or, outside r_I, when
    the hierarchy without it already leaves the obstacle (unilateral); its
    activation is smoothed in time: q̇ = a q̇(with I) + (1 − a) q̇(without I),
    a = smoothstep of a ramp over ``safety.activation_time``.

    Bounds (``config.limits``): the velocity bounds scale the whole q̇, the
    acceleration bounds the whole change from the previous command; never
    per component.

    Args:
        config: the controller configuration (validated here).
        num_obstacle_vectors: k, the size of ``obstacle_vectors`` / 3.
        kinematics: an existing UamKinematics (default: a new one from
            ``config.model``).
        offset: time offset [s] of the periodic update within the period
            (e.g. a few ms after the estimator's, for a pipelined chain).
    """

    def __init__(self, config: TaskPriorityConfig = None,
                 num_obstacle_vectors: int = 1,
                 kinematics: UamKinematics = None, offset: float = 0.0):
        super().__init__()
        self.set_name("TaskPriorityController")
        config = config or TaskPriorityConfig()
        ValidateTaskPriorityConfig(config)
        if num_obstacle_vectors < 1:
            raise ValueError("num_obstacle_vectors must be ≥ 1")
        if not 0.0 <= offset < config.period:
            raise ValueError(f"offset must be in [0, period), got {offset}")
        self._config = config
        self._kin = kinematics or UamKinematics(config.model,
                                                config.payload_mass)
        self._m = self._kin.num_arm_joints
        if NUM_BASE + self._m != NUM_DOF:
            raise ValueError(f"the model has {self._m} arm joints, the "
                             "controller needs 6")
        self._period = config.period
        self._k = num_obstacle_vectors

        self._camera_twist = self.DeclareVectorInputPort(
            "camera_twist", BasicVector(6))
        self._servo_error = self.DeclareVectorInputPort(
            "servo_error", BasicVector(6))
        self._control_points = self.DeclareVectorInputPort(
            "control_points_C", BasicVector(12))
        self._servo_status = self.DeclareVectorInputPort(
            "servo_status", BasicVector(1))
        self._attitude = self.DeclareVectorInputPort(
            "base_attitude", BasicVector(3))
        self._gyro = self.DeclareVectorInputPort(
            "base_angular_velocity", BasicVector(3))
        self._arm_position = self.DeclareVectorInputPort(
            "arm_position", BasicVector(self._m))
        self._obstacles = self.DeclareVectorInputPort(
            "obstacle_vectors", BasicVector(3 * num_obstacle_vectors))

        # State: command (10), fault (1), diagnostics, task terms, the
        # safety task's memory (SafetyState.to_vector()).
        self._s_cmd = slice(0, NUM_DOF)
        self._s_fault = NUM_DOF
        self._s_diag = slice(NUM_DOF + 1, NUM_DOF + 1 + DIAGNOSTICS_SIZE)
        self._s_terms = slice(self._s_diag.stop,
                              self._s_diag.stop + TASK_VELOCITIES_SIZE)
        self._s_safety = slice(self._s_terms.stop,
                               self._s_terms.stop + SafetyState.SIZE)
        size = self._s_safety.stop
        initial = np.zeros(size)
        initial[self._s_diag] = self._diagnostics_template()
        self._index = self.DeclareDiscreteState(initial)
        ticket = {self.discrete_state_ticket(self._index)}

        def output(part):
            def calc(context, out):
                out.SetFromVector(
                    context.get_discrete_state(self._index).value()[part])
            return calc

        self._base_command = self.DeclareVectorOutputPort(
            "base_velocity_command", NUM_BASE, output(slice(0, NUM_BASE)),
            prerequisites_of_calc=ticket)
        self._arm_command = self.DeclareVectorOutputPort(
            "arm_velocity_command", self._m,
            output(slice(NUM_BASE, NUM_DOF)), prerequisites_of_calc=ticket)
        self._diagnostics = self.DeclareVectorOutputPort(
            "diagnostics", DIAGNOSTICS_SIZE, output(self._s_diag),
            prerequisites_of_calc=ticket)
        self._fault = self.DeclareVectorOutputPort(
            "fault", 1, output(slice(self._s_fault, self._s_fault + 1)),
            prerequisites_of_calc=ticket)
        self._task_velocities = self.DeclareVectorOutputPort(
            "task_velocities", TASK_VELOCITIES_SIZE, output(self._s_terms),
            prerequisites_of_calc=ticket)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._period, offset_sec=offset, update=self._update)
        # The same update on demand (CalcForcedDiscreteVariableUpdate).
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    # -- port accessors -------------------------------------------------------

    def kinematics(self) -> UamKinematics:
        return self._kin

    def config(self) -> TaskPriorityConfig:
        return self._config

    def get_arm_position_input_port(self):
        return self._arm_position

    def get_base_velocity_command_output_port(self):
        return self._base_command

    def get_arm_velocity_command_output_port(self):
        return self._arm_command

    def get_diagnostics_output_port(self):
        return self._diagnostics

    def get_fault_output_port(self):
        return self._fault

    def SetSafetyState(self, context, engaged: bool, ramp: float):
        """Sets the safety task's activation memory (hysteresis flag and
        ramp ρ ∈ [0, 1]) in ``context``, e.g. to start a run engaged."""
        x = context.get_discrete_state(self._index).value().copy()
        safety = SafetyState.from_vector(x[self._s_safety])
        x[self._s_safety] = SafetyState(
            bool(engaged), min(max(float(ramp), 0.0), 1.0), safety.side,
            safety.inside).to_vector()
        context.SetDiscreteState(self._index, x)

    # -- the update -----------------------------------------------------------

    def _diagnostics_template(self):
        return diagnostics_template(self._config)

    def _read(self, context) -> ControllerInputs:
        if self._obstacles.HasValue(context):
            obstacles = self._obstacles.Eval(context)
        else:
            obstacles = None
        return ControllerInputs(
            twist=self._camera_twist.Eval(context),
            sigma=self._servo_error.Eval(context),
            control_points=self._control_points.Eval(context),
            status=float(self._servo_status.Eval(context)[0]),
            attitude=self._attitude.Eval(context),
            gyro=self._gyro.Eval(context),
            q_a=self._arm_position.Eval(context),
            obstacles=obstacles)

    def _update(self, context, discrete_state):
        previous = context.get_discrete_state(self._index).value()
        x = previous.copy()
        state = ControllerState(
            previous[self._s_cmd],
            SafetyState.from_vector(previous[self._s_safety]))
        out, new = controller_step(self._read(context), state, self._config,
                                   self._kin)
        x[self._s_cmd] = out.command
        x[self._s_fault] = float(out.fault)
        x[self._s_diag] = out.diagnostics
        x[self._s_safety] = new.safety.to_vector()
        x[self._s_terms] = out.task_velocities
        discrete_state.get_mutable_vector(self._index).SetFromVector(x)
