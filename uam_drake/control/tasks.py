"""The tasks of the hierarchy (Sec. III–IV, Eqs. 10–19, 32–45): errors,
Jacobians on the 10 controlled DoF and, where they have them, the columns on
the uncontrolled ϖ; and the controller's own MultibodyPlant of the UAM
model (:class:`UamKinematics`), the only source of the robot kinematics.

Controlled DoF (docs/equations.md §4.3): q̇ = [ν_x, ν_y, ν_z, ω_z,
q̇_1…q̇_6], the base part in the body frame B; uncontrolled ϖ = [ω_x, ω_y]
(gyro, in B). Robot Jacobian columns (docs/equations.md §4.2):
v_qa = [ν_B (3), ω_B (3), q̇_a (m)], all base components in B. Camera twist
v_c = [t; Ω] in the camera frame C.

Conventions of every task (``Task``): ``error`` is the paper's task variable
σ_i (gain inside), ``jacobian`` the Jacobian the paper uses (with the
fixes of docs/equations.md), ``rate`` the desired task rate σ̃_i fed to the
hierarchy WITHOUT the ϖ term, ``bar_jacobian`` J̄_i (zero but for the servo
task); the hierarchy subtracts J̄_i ϖ (:meth:`Task.compensated_rate` gives
Eq. 15's ξ).
"""

import math
from dataclasses import dataclass, replace

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    JacobianWrtVariable, SpatialInertia, UnitInertia)

from uam_drake.model import ARM_JOINTS, AddModel

BASE_BODY = "base_link"
CAMERA_FRAME = "camera_link"
NUM_BASE = 4                      # ν_x, ν_y, ν_z, ω_z
NUM_UNCONTROLLED = 2              # ω_x, ω_y
# Columns of J_qa ([ν (3), ω (3), q̇_a]) that are controlled / uncontrolled
# (Eq. 14): 1, 2, 3, 6, 7.. and 4, 5 in the paper's 1-based numbering.
UNCONTROLLED_COLUMNS = [3, 4]

S_XY = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass
class Task:
    """One task of the hierarchy (see the module docstring).

    Attributes:
        name: "I", "S", "G", "L" (or "Σ" for a weighted sum).
        error: (r,) the task variable σ_i.
        jacobian: (r, n) J_i on the controlled DoF.
        bar_jacobian: (r, 2) J̄_i on ϖ = (ω_x, ω_y).
        rate: (r,) the desired rate σ̃_i (gains included), without ϖ.
        weight: None or (n,) the diagonal W of this task's inverse (Eq. 18).
    """

    name: str
    error: np.ndarray
    jacobian: np.ndarray
    bar_jacobian: np.ndarray
    rate: np.ndarray
    weight: np.ndarray = None

    def compensated_rate(self, varpi) -> np.ndarray:
        """σ̃_i − J̄_i ϖ (for the servo task: ξ of Eq. 15)."""
        return self.rate - self.bar_jacobian @ np.asarray(varpi, dtype=float)


# ----------------------------------------------------------------------------
# The controller's model.

class UamKinematics:
    """The controller's own MultibodyPlant of the UAM model (no SceneGraph,
    continuous, floating base) and the kinematic quantities of the tasks.

    The base pose is kept at the identity (X_WB = I), so W coincides with B
    and Drake's floating-base velocities [ω_WB; v_WB] (expressed in W) ARE
    the body-frame rates ω_B, ν_B of Eq. 12: J_qa relates body-frame base
    velocities and joint rates to the camera twist in C and does not depend
    on the base's attitude (left invariance), so the measured roll and pitch
    are not needed here (they enter only the CoG task, Eq. 36).

    Args:
        model: the UAM model (``package://uam_drake/…`` URL or file path).
        payload_mass: a point mass [kg] welded at the camera frame origin
            (the station's ``payload_mass``), 0 for none.
    """

    def __init__(self, model: str = "package://uam_drake/uam.urdf",
                 payload_mass: float = 0.0):
        plant = MultibodyPlant(0.0)
        (self.instance,) = AddModel(Parser(plant), model)
        if payload_mass > 0.0:
            payload = plant.AddRigidBody(
                "controller_payload", self.instance, SpatialInertia(
                    payload_mass, np.zeros(3),
                    UnitInertia.SolidSphere(0.01)))
            plant.WeldFrames(
                plant.GetFrameByName(CAMERA_FRAME, self.instance),
                payload.body_frame(), RigidTransform())
        self.arm_joints = [plant.GetJointByName(name, self.instance)
                           for name in ARM_JOINTS]
        plant.Finalize()
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.num_arm_joints = len(self.arm_joints)
        base = plant.GetBodyByName(BASE_BODY, self.instance)
        if not base.is_floating_base_body():
            raise ValueError(f"the model's {BASE_BODY} must be a free "
                             "(floating) body")
        self._base_frame = base.body_frame()
        self._camera_frame = plant.GetFrameByName(CAMERA_FRAME,
                                                  self.instance)
        self._world = plant.world_frame()
        v0 = base.floating_velocities_start_in_v()
        arm_v = [j.velocity_start() for j in self.arm_joints]
        self._arm_v = np.array(arm_v)
        self._arm_q = np.array([j.position_start() for j in self.arm_joints])
        # Drake's floating velocities are [ω (3), v (3)] and its spatial
        # Jacobian rows [ω; v]; J_qa's columns are [ν (3), ω (3), q̇_a] and
        # its rows [t; Ω].
        self._columns = np.array(
            [v0 + 3, v0 + 4, v0 + 5, v0, v0 + 1, v0 + 2] + arm_v)
        self._reorder = np.ix_([3, 4, 5, 0, 1, 2], self._columns)
        self.lower = np.array([j.position_lower_limits()[0]
                               for j in self.arm_joints])
        self.upper = np.array([j.position_upper_limits()[0]
                               for j in self.arm_joints])
        self._q = plant.GetPositions(self.context).copy()   # X_WB = I
        self._q_arm = None

        # The arm bodies: everything the arm joints move (Eq. 37's links,
        # plus massless frames and the payload). The rest is rigid with B.
        arm_bodies = plant.GetBodiesKinematicallyAffectedBy(
            [self.arm_joints[0].index()])
        self.arm_bodies = [plant.get_body(b) for b in arm_bodies]
        self.arm_mass = float(sum(b.default_mass() for b in self.arm_bodies))
        if not self.arm_mass > 0.0:
            raise ValueError("the arm of the model has no mass")
        self.total_mass = float(plant.CalcTotalMass(self.context))
        # Mass and CoM (in B) of the bodies rigid with B, from the default
        # (X_WB = I) configuration.
        p_total = plant.CalcCenterOfMassPositionInWorld(self.context)
        p_arm = self._arm_cog_by_bodies()
        self._fixed_mass = self.total_mass - self.arm_mass
        self._fixed_moment = (self.total_mass * p_total
                              - self.arm_mass * p_arm)

    def _set(self, q_a):
        values = np.asarray(q_a, dtype=float).reshape(
            self.num_arm_joints).tolist()
        if values != self._q_arm:
            self._q[self._arm_q] = values
            self.plant.SetPositions(self.context, self._q)
            self._q_arm = values

    def _arm_cog_by_bodies(self):
        """Σ m_i p^b_Gi / Σ m_i over the arm bodies (Eq. 37), body by
        body (used once at construction and by the tests)."""
        moment = np.zeros(3)
        for body in self.arm_bodies:
            X_WBi = self.plant.EvalBodyPoseInWorld(self.context, body)
            moment += body.default_mass() * X_WBi.multiply(
                body.default_com())
        return moment / self.arm_mass

    def camera_pose(self, q_a) -> RigidTransform:
        """X_BC, the camera frame in B (Sec. III-A)."""
        self._set(q_a)
        return self.plant.CalcRelativeTransform(
            self.context, self._base_frame, self._camera_frame)

    def camera_jacobian(self, q_a) -> np.ndarray:
        """J_qa (6 × (6+m)) of Eqs. 10–13: maps [ν_B; ω_B; q̇_a] to the camera
        twist [t; Ω] expressed in C, from Drake's
        ``CalcJacobianSpatialVelocity`` of the camera frame (measured in W = B
        at X_WB = I, expressed in C)."""
        self._set(q_a)
        J = self.plant.CalcJacobianSpatialVelocity(
            self.context, JacobianWrtVariable.kV, self._camera_frame,
            np.zeros(3), self._world, self._camera_frame)
        return J[self._reorder]

    def arm_cog(self, q_a):
        """(p^b_G (3,), J^b_G (3 × m)): the arm's CoG in B (Eq. 37) and its
        Jacobian ∂p^b_G/∂q_a (Eqs. 39–40).

        From Drake's ``CalcJacobianCenterOfMassTranslationalVelocity`` of the
        whole UAM, measured and expressed in B. The bodies rigid with B add a
        constant moment and no velocity in B, so the arm's CoG is
        (M p_total − m_fixed p_fixed)/m_arm and its Jacobian is
        (M/m_arm) × the arm columns of the total one (exact: pydrake has no
        body-subset overload and the arm shares the model instance)."""
        self._set(q_a)
        plant, context = self.plant, self.context
        p_total = plant.CalcCenterOfMassPositionInWorld(context)
        J_total = plant.CalcJacobianCenterOfMassTranslationalVelocity(
            context, JacobianWrtVariable.kV, self._base_frame,
            self._base_frame)
        p_BG = (self.total_mass * p_total - self._fixed_moment) / self.arm_mass
        J_BG = (self.total_mass / self.arm_mass) * J_total[:, self._arm_v]
        return p_BG, J_BG


# ----------------------------------------------------------------------------
# Visual servo (Eqs. 10–19).

_CONTROLLED = {}


def split_servo_jacobian(J_qa):
    """(J_S (6 × (4+m)), J̄_S (6 × 2)) (Eq. 14): J_qa without and with only
    its ω_x, ω_y columns."""
    J_qa = np.asarray(J_qa, dtype=float)
    columns = J_qa.shape[1]
    controlled = _CONTROLLED.get(columns)
    if controlled is None:
        controlled = _CONTROLLED[columns] = np.array(
            [c for c in range(columns) if c not in UNCONTROLLED_COLUMNS])
    return J_qa[:, controlled], J_qa[:, UNCONTROLLED_COLUMNS]


def motion_gamma(d: float, gamma_min: float, near: float, far: float,
                 margin: float = 1e-3) -> float:
    """γ(d) of Eq. 19, clamped to [γ̲, 1 − margin] (docs/equations.md §4.4:
    tanh rounds to 1 far away and W would be singular). γ(δ_W) ≅ γ̲,
    γ(Δ_W) ≅ 1."""
    g = (0.5 * (1.0 + gamma_min) + 0.5 * (1.0 - gamma_min)
         * math.tanh(2.0 * math.pi * (d - near) / (far - near) - math.pi))
    return float(min(max(g, gamma_min), 1.0 - margin))


def motion_weight(gamma: float, num_arm_joints: int = 6) -> np.ndarray:
    """The diagonal of W(d) = diag((1 − γ) I_4, γ I_m) (Eq. 19 with
    I_m, docs/equations.md §4.4)."""
    return np.array([1.0 - gamma] * NUM_BASE + [gamma] * num_arm_joints)


def servo_task(J_qa, camera_twist, sigma_S=None, weight=None) -> Task:
    """The servo task (Eqs. 13–18): J_S, J̄_S from J_qa; rate −Λ_S σ_S, i.e.
    the estimator's commanded camera twist; ``weight`` the diagonal W(d) of
    J_S^# (None: plain J_S⁺, Eq. 16). With ϖ, J_S q̇ = ξ = rate − J̄_S ϖ
    (Eq. 15)."""
    J_S, Jbar_S = split_servo_jacobian(J_qa)
    twist = np.asarray(camera_twist, dtype=float).reshape(6)
    error = (np.zeros(6) if sigma_S is None
             else np.asarray(sigma_S, dtype=float).reshape(6))
    return Task("S", error, J_S, Jbar_S, twist,
                None if weight is None else np.asarray(weight, dtype=float))


# ----------------------------------------------------------------------------
# Safety (Eqs. 32–34).

@dataclass(frozen=True)
class SafetyState:
    """Activation memory of the safety task: ``engaged`` (hysteresis),
    ``ramp`` ρ ∈ [0, 1] of the smooth activation, the escape's latched
    ``side`` (+1 / −1 about the vertical, 0 = not chosen; see
    :func:`escape_task`) and ``inside`` (1 while the goal lies inside the
    margins' band, :func:`goal_in_band`, :func:`safety_margins`)."""

    engaged: bool = False
    ramp: float = 0.0
    side: float = 0.0
    inside: float = 0.0     # 1: the goal lies inside the margins' band

    SIZE = 4                # entries of to_vector()

    def to_vector(self) -> list:
        """[engaged (0/1), ramp, side, inside], for a discrete state."""
        return [float(self.engaged), self.ramp, self.side, self.inside]

    @staticmethod
    def from_vector(x) -> "SafetyState":
        return SafetyState(bool(x[0] > 0.5), float(x[1]), float(x[2]),
                           float(x[3]))


def obstacle_offset(obstacle_vectors) -> np.ndarray:
    """d_o (3,) in B from the station's ``obstacle_vectors`` (3k: B's origin
    to the k nearest obstacle points): d_o points from the obstacle to the
    vehicle (docs/equations.md §7.2), d_o = −(the shortest vector)."""
    v = np.asarray(obstacle_vectors, dtype=float).reshape(-1, 3)
    if v.shape[0] == 0:
        raise ValueError("obstacle_vectors is empty")
    if v.shape[0] == 1:
        return -v[0]
    return -v[int(np.argmin((v * v).sum(axis=1)))]


def safety_axes(d_o, threshold: float) -> np.ndarray:
    """(h_x, h_y, h_z): h_k = 1 iff |d_o,k| > ε (docs/equations.md §7.2
    reading of Eq. 34; the distance condition is the engagement of
    :func:`update_safety`)."""
    return (np.abs(np.asarray(d_o, dtype=float)) > threshold).astype(float)


def update_safety(distance: float, state: SafetyState, radius: float,
                  hysteresis: float, activation_time: float, dt: float,
                  leaving: bool = False,
                  engage_margin: float = 0.0) -> SafetyState:
    """Hysteresis and smooth activation of the safety task (beyond the
    paper).

    Engages when ``distance`` < r_I + m (m = ``engage_margin``, so that the
    activation ramp completes before the vehicle reaches r_I; m = 0 is the
    paper's rule). Once engaged it releases when the distance exceeds
    r_I + m + b (b = ``hysteresis``), or, anywhere outside r_I,
    when the motion the other tasks ask for already leaves the obstacle
    (``leaving``: d_oᵀ ν ≥ 0 for the hierarchy without the safety task).
    The second rule makes the clamp unilateral: an equality task would also
    block motion AWAY from the obstacle and, pushing only asymptotically to
    r_I + b, would hold the vehicle on that sphere. The ramp ρ moves toward
    1 (engaged) or 0 by dt/τ per step (τ = ``activation_time``; τ = 0
    jumps). The escape's ``side`` is kept while ρ > 0 and cleared at 0."""
    if state.engaged:
        engaged = not (distance > radius + engage_margin + hysteresis
                       or (leaving and distance >= radius))
    else:
        engaged = distance < radius + engage_margin
    if activation_time <= 0.0:
        ramp = 1.0 if engaged else 0.0
    else:
        step = dt / activation_time
        ramp = (min(1.0, state.ramp + step) if engaged
                else max(0.0, state.ramp - step))
    # The escape's side stays latched until the activation has ramped out.
    return SafetyState(engaged=bool(engaged), ramp=float(ramp),
                       side=state.side if ramp > 0.0 else 0.0,
                       inside=state.inside)


def escape_direction(d_o) -> np.ndarray:
    """t̂ (3,) in B: the horizontal unit tangent of the obstacle's inflation
    sphere, t̂ = (ẑ × d_o)/‖ẑ × d_o‖ = (−d_y, d_x, 0)/‖(d_x, d_y)‖ (a
    counter-clockwise turn about the vehicle's vertical, seen from above);
    zero when the obstacle is straight above or below (no horizontal way
    round)."""
    d = np.asarray(d_o, dtype=float).reshape(3)
    horizontal = math.hypot(d[0], d[1])
    if not horizontal > 1e-9:
        return np.zeros(3)
    return np.array([-d[1] / horizontal, d[0] / horizontal, 0.0])


def obstacle_in_the_way(d_o, goal, radius: float) -> bool:
    """Whether the straight way to a goal displacement ``goal`` (3, same
    frame as d_o) passes the obstacle point o = −d_o closer than
    ``radius``: with ĝ = goal/‖goal‖ and λ = oᵀĝ, the obstacle lies along
    the way (0 < λ < ‖goal‖) and its lateral distance ‖o − λĝ‖ is under
    ``radius``. Once the vehicle has gone round far enough for the
    straight way to clear the obstacle (or when the goal lies short of it,
    or behind the vehicle) going further round would only circle it."""
    o = -np.asarray(d_o, dtype=float).reshape(3)
    g = np.asarray(goal, dtype=float).reshape(3)
    length = math.sqrt(float(g @ g))
    if not length > 0.0:
        return False
    g_hat = g / length
    along = float(o @ g_hat)
    if not 0.0 < along < length:
        return False
    lateral = o - along * g_hat
    return bool(float(lateral @ lateral) < radius * radius)


def goal_in_band(d_o, goal, inner: float, outer: float,
                 slack: float = 0.02, nearer: bool = True) -> bool:
    """Whether a goal displacement ``goal`` (3, same frame as d_o) ends
    inside the band inner ≤ ‖goal + d_o‖ < outer around the obstacle point
    o = −d_o and, with ``nearer``, nearer to it than the vehicle is (by
    more than ``slack`` [m]): to get there the vehicle must close in on
    the obstacle. (Once that holds, callers drop ``nearer`` until the goal
    leaves the band, so arriving at the goal does not flip it back.)"""
    r = np.asarray(goal, dtype=float).reshape(3) + np.asarray(
        d_o, dtype=float).reshape(3)
    goal_distance = math.sqrt(float(r @ r))
    distance = math.sqrt(float(np.asarray(d_o, dtype=float) @ np.asarray(
        d_o, dtype=float)))
    return bool(inner <= goal_distance < outer
                and (not nearer or goal_distance < distance - slack))


def safety_margins(config, goal_inside: bool):
    """(engagement margin m, hysteresis band b) [m] of the safety task
    (``config`` a SafetyTaskConfig): the configured ones, or
    (``goal_band_margin`` (at most m), 0), close to the paper's rule of engaging and
    pushing out at r_I, while the goal lies inside the band the margins
    would hold the vehicle out of (``goal_inside``, :func:`goal_in_band`
    between r_I + goal_band_margin and r_I + m + b): a goal there would
    stay out of reach. The approach brake (:func:`approach_brake`) still
    slows any closing in on r_I."""
    if goal_inside:
        return min(config.goal_band_margin, config.engage_margin), 0.0
    return config.engage_margin, config.hysteresis


def goal_relations(d_o, goal_B, config, state: SafetyState):
    """How the goal stands to the obstacle, for the safety task of the
    controller and of the supervisor's filter (``config`` a
    SafetyTaskConfig): (blocking, state, margin m, band b).

    ``blocking``: the obstacle stands in the way from B to the goal
    (:func:`obstacle_in_the_way` at r_I + m, with ``goal_B`` the goal's
    displacement in B); ``state``: ``state`` with ``inside`` set to
    whether the goal lies inside the margins' band (:func:`goal_in_band`,
    with the hysteresis of the previous ``inside``); (m, b): the margins
    for it (:func:`safety_margins`). An unknown goal (``goal_B`` None) is
    in the way and not inside."""
    r_I = config.inflation_radius
    if goal_B is None:
        blocking, inside = True, False
    else:
        blocking = obstacle_in_the_way(d_o, goal_B,
                                       r_I + config.engage_margin)
        inside = goal_in_band(d_o, goal_B, r_I + config.goal_band_margin,
                              r_I + config.engage_margin + config.hysteresis,
                              nearer=not state.inside > 0.5)
    state = replace(state, inside=float(inside))
    margin, band = safety_margins(config, inside)
    return blocking, state, margin, band


def escape_task(d_o, base_velocity, side: float, gain: float,
                max_speed: float = math.inf, num_arm_joints: int = 6):
    """The tangential escape from the safety task's local minimum (beyond
    the paper).

    With the safety task engaged, the part of the desired base velocity ν
    (the hierarchy WITHOUT the safety task) that heads into the obstacle,
    b = max(0, −d̂ᵀν) with d̂ = d_o/‖d_o‖, is what the clamp takes away;
    on a head-on approach it is all of ν and the vehicle stalls. The escape
    task gives that speed back along the sphere's horizontal tangent:
    J_E = [s t̂ᵀ, 0_{1×(m+1)}], σ̃_E = min(λ_E b, v_max) (``max_speed``:
    slow enough for the servo below to keep the target in view), with t̂ of
    :func:`escape_direction` and s = ±1 the side. It sits right under the
    safety task, so the servo keeps what the two leave.

    ``side`` is the latched side (0 = choose now: the sign of t̂ᵀν, the
    shorter way round; +1 on a tie, exactly head-on). With ``goal`` (the
    displacement to the goal, frame of d_o) the escape acts only while
    :func:`obstacle_in_the_way` with ``clear_radius``. Returns (task or None when nothing is
    blocked, the goal is on the near side or there is no horizontal
    tangent, the side to latch)."""
    d = np.asarray(d_o, dtype=float).reshape(3)
    v = np.asarray(base_velocity, dtype=float).reshape(-1)[:3]
    distance = math.sqrt(float(d @ d))
    t = escape_direction(d)
    if not distance > 0.0 or not t.any():
        return None, side
    blocked = max(0.0, -float(d @ v) / distance)
    if not blocked > 0.0:
        return None, side
    if side == 0.0:
        side = 1.0 if float(t @ v) >= 0.0 else -1.0
    J = np.zeros((1, NUM_BASE + num_arm_joints))
    J[0, :3] = side * t
    rate = np.array([min(gain * blocked, max_speed)])
    return Task("E", rate.copy(), J, np.zeros((1, 2)), rate), side


def point_interaction_matrix(p_C) -> np.ndarray:
    """L (2 × 6) of the normalized image point (x, y) = (p_x, p_y)/p_z of
    the point p_C (in C, p_z > 0) for the camera twist [t; Ω] in C:
    ẋ = −t_x/Z + x t_z/Z + x y Ω_x − (1 + x²) Ω_y + y Ω_z,
    ẏ = −t_y/Z + y t_z/Z + (1 + y²) Ω_x − x y Ω_y − x Ω_z (Z = p_z)."""
    p = np.asarray(p_C, dtype=float).reshape(3)
    if not p[2] > 0.0:
        raise ValueError("the point must be in front of the camera")
    x, y, z = p[0] / p[2], p[1] / p[2], p[2]
    return np.array([[-1.0 / z, 0.0, x / z, x * y, -(1.0 + x * x), y],
                     [0.0, -1.0 / z, y / z, 1.0 + y * y, -x * y, -x]])


def gaze_task(p_C, J_qa, gain: float):
    """The gaze (visibility) task V (beyond the paper): keeps the target's
    centroid p_C (the first control point c_1, in C) on the optical axis
    while the escape moves the base, so the target stays in view. Error
    σ_V = (x, y) = (p_x, p_y)/p_z, Jacobian J_V = L J_S and J̄_V = L J̄_S
    (L of :func:`point_interaction_matrix`, J_S, J̄_S of Eq. 14), rate
    σ̃_V = −λ_V σ_V. Returns None for a point not in front of the
    camera."""
    p = np.asarray(p_C, dtype=float).reshape(3)
    if not p[2] > 1e-6:
        return None
    L = point_interaction_matrix(p)
    J_S, Jbar_S = split_servo_jacobian(J_qa)
    error = p[:2] / p[2]
    return Task("V", error, L @ J_S, L @ Jbar_S, -gain * error)


def approach_brake(d_o, base_velocity, radius: float, gain: float):
    """The base velocity with its speed toward the obstacle capped at
    λ_B max(0, ‖d_o‖ − r_I) (a velocity damper, beyond the paper): the
    vehicle can close the last stretch to r_I only exponentially, so it
    arrives at the safety task's engagement slowly enough for the task's
    activation ramp and the velocity loop's lag (at cruise speed it would
    overshoot into r_I). ν' = ν + d̂ max(0, −d̂ᵀν − cap), d̂ = d_o/‖d_o‖;
    motion away from or along the obstacle is untouched, and so is the
    whole ν far from any obstacle (returned as given). ``base_velocity``
    (3,) or longer (only the first 3 entries change)."""
    v = np.asarray(base_velocity, dtype=float)
    d = np.asarray(d_o, dtype=float).reshape(3)
    distance = math.sqrt(float(d @ d))
    if not gain > 0.0 or not distance > 0.0:
        return v
    cap = gain * max(0.0, distance - radius)
    toward = -float(d @ v[:3]) / distance
    if toward <= cap:
        return v
    out = v.copy()
    out[:3] += (toward - cap) / distance * d
    return out


def smooth_activation(ramp: float) -> float:
    """a = 3ρ² − 2ρ³ (C¹ smoothstep), the blend weight of the hierarchy with
    the safety task."""
    r = min(max(float(ramp), 0.0), 1.0)
    return r * r * (3.0 - 2.0 * r)


def safety_task(d_o, active: bool, radius: float, gain: float,
                hysteresis: float = 0.0, axis_threshold: float = 0.0,
                num_arm_joints: int = 6, activation: str = "direction"):
    """The safety task (Eqs. 32–34) with joint clamping.

    σ_I = λ_I (r − ‖d_o‖) (Eq. 32); when ``active``, r = r_I + b (the
    hysteresis band b: the task pushes out to the release radius, where its
    rate vanishes; b = 0 is Eq. 32) and H = diag(h_x, h_y, h_z, 0) with the
    axes of :func:`safety_axes`; otherwise H = 0 and r = r_I.
    J_I = [−2 d_oᵀ, 0_{1×(m+1)}] (Eq. 33). The returned Task's ``jacobian``
    is the ACTIVATED row J_I H (docs/equations.md §7.1: every use of J_I, in
    J_I^# = (J_I H)⁺ and in the projectors, is J_I H). Its rate is
    σ̃_I = −σ_I while σ_I > 0 and 0 otherwise (unilateral: the task never
    pulls toward the obstacle, e.g. while its activation ramps out), and 0
    when not active.

    ``activation`` "per_axis" (docs/equations.md §7.2, a reading of Eq. 34
    beside the default "direction"): when active, one row e_kᵀ per clamped
    axis k with rate v_k = σ_I d_o,k / (2 ‖H d_o‖²) (0 when σ̃_I = 0), the
    component on k of the one-row task's minimum-norm push-away velocity
    H d_o σ_I / (2 ‖H d_o‖²), so the
    push is the same but every clamped axis is blocked entirely for the
    lower tasks (N_I removes span{e_k}); its error is σ_I split over the
    rows in proportion to d_o,k².

    Returns (task, J_I (1 × n), h (n,)).
    """
    d_o = np.asarray(d_o, dtype=float).reshape(3)
    n = NUM_BASE + num_arm_joints
    J_I = np.zeros((1, n))
    J_I[0, :3] = -2.0 * d_o
    h = np.zeros(n)
    distance = float(np.sqrt(d_o @ d_o))
    r = radius + (hysteresis if active else 0.0)
    sigma = gain * (r - distance)
    if active:
        h[:3] = safety_axes(d_o, axis_threshold)
    rate = np.array([-sigma if (active and sigma > 0.0) else 0.0])
    if active and activation == "per_axis" and h[:3].any():
        axes = np.flatnonzero(h[:3])
        Hd = d_o * h[:3]
        share = d_o[axes] ** 2 / float(Hd @ Hd)
        rows = np.zeros((len(axes), n))
        rows[np.arange(len(axes)), axes] = 1.0
        # −2 d_oᵀ H v = rate with v = H d_o rate / (−2 ‖H d_o‖²).
        v = -rate[0] * d_o[axes] / (2.0 * float(Hd @ Hd))
        task = Task("I", sigma * share, rows, np.zeros((len(axes), 2)), v)
        return task, J_I, h
    task = Task("I", np.array([sigma]), J_I * h, np.zeros((1, 2)), rate)
    return task, J_I, h


# ----------------------------------------------------------------------------
# Arm CoG alignment (Eqs. 35–41).

def horizontal_rotation(roll: float, pitch: float) -> np.ndarray:
    """R_b: B relative to the gravity-aligned frame, Ry(pitch) Rx(roll)
    (Drake's RollPitchYaw with zero yaw)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    return np.array([[cp, sp * sr, sp * cr],
                     [0.0, cr, -sr],
                     [-sp, cp * sr, cp * cr]])


def cog_task(p_BG, J_BG, roll: float, pitch: float, gain: float) -> Task:
    """σ_G = λ_G ‖p^i_Gxy‖², p^i_Gxy = S_xy R_b p^b_G (Eqs. 35–36);
    J_G = [0_{1×4}, 2 (p^i_Gxy)ᵀ S_xy R_b J^b_G] (Eq. 41, the Jacobian of
    ‖p^i_Gxy‖², without λ_G, so λ_G is the closed-loop rate); σ̃_G = −σ_G."""
    R = horizontal_rotation(roll, pitch)
    SR = S_XY @ R
    p = SR @ np.asarray(p_BG, dtype=float)
    J_BG = np.asarray(J_BG, dtype=float)
    sigma = gain * float(p @ p)
    J = np.zeros((1, NUM_BASE + J_BG.shape[1]))
    J[0, NUM_BASE:] = 2.0 * p @ SR @ J_BG
    return Task("G", np.array([sigma]), J, np.zeros((1, 2)),
                np.array([-sigma]))


def cog_horizontal_offset(p_BG, roll: float, pitch: float) -> np.ndarray:
    """p^i_Gxy (2,) of Eq. 36 [m]."""
    return S_XY @ horizontal_rotation(roll, pitch) @ np.asarray(p_BG, float)


# ----------------------------------------------------------------------------
# Joint limits (Eqs. 42–45).

_LIMIT_TERMS = {}


def _limit_terms(lower, upper):
    """(Λ_L diagonal, q*) of Eqs. 44–45, cached per limit vector pair."""
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    key = (lower.tobytes(), upper.tobytes())
    terms = _LIMIT_TERMS.get(key)
    if terms is None:
        span = upper - lower
        if not np.all(span > 0):
            raise ValueError("joint limits need upper > lower for every "
                             "joint")
        terms = (1.0 / span ** 2, 0.5 * (upper + lower))
        if len(_LIMIT_TERMS) < 64:
            _LIMIT_TERMS[key] = terms
    return terms


def joint_limit_task(q_a, lower, upper, gain: float = 1.0) -> Task:
    """σ_L = λ_L (q_a − q*)ᵀ Λ_L (q_a − q*) with Λ_L = diag((q̄ − q̲)⁻²) and
    q* = ½(q̄ + q̲) (Eqs. 43–44); J_L = [0_{1×4}, +2 (Λ_L (q_a − q*))ᵀ]
    (Eq. 45 with the sign of docs/equations.md §7.4, the gradient of the
    unscaled quadratic); σ̃_L = −σ_L."""
    q_a = np.asarray(q_a, dtype=float)
    Lambda, mid = _limit_terms(lower, upper)
    delta = q_a - mid
    sigma = gain * float(delta @ (Lambda * delta))
    J = np.zeros((1, NUM_BASE + q_a.size))
    J[0, NUM_BASE:] = 2.0 * Lambda * delta
    return Task("L", np.array([sigma]), J, np.zeros((1, 2)),
                np.array([-sigma]))
