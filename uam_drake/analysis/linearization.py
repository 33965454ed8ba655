"""The servo closed loop with the plant in it, linearized with Drake's
``Linearize`` about the servo equilibrium (beyond Eq. 29): its
eigenvalues, a quadratic Lyapunov function from
``RealContinuousLyapunovEquation``, a Lyapunov certificate with a decay
rate searched as an SDP with ``MathematicalProgram``, a sampled estimate
of the region of attraction of the servo error, and the eigenvalues of the
20 Hz sampled loop.

What is in the loop (:func:`MakeServoClosedLoop`, one Drake Diagram,
convertible to AutoDiffXd):

- the UAM model (``station.uam_model``, through the package map) in a
  *continuous* MultibodyPlant (time_step = 0), with its base on an
  ``RpyFloatingJoint`` (roll, pitch, yaw, p_WB: no quaternion, so no
  spurious zero eigenvalue from the unit-norm constraint), the arm's
  reflected rotor inertia and effort limits from the URDF, no ground and no
  contact (the servo happens in the air);
- the rotors: Drake's ``Propeller`` system (thrust along z_B, drag moment),
  behind the motors' speed lag (``ContinuousMotorLag``, 4 states, with
  the mean of the up and down time constants) when
  ``station.rotors.dynamics`` is on; the rotor and airframe drag and the
  wind are left out (at rest in calm air the quadratic drag has a zero
  derivative; the rotor drag's linear damping is not modelled here);
- the station's attitude loop (velocity PI, tilt and thrust limits,
  geometric attitude PID, yaw-rate P, mixer, rotor clipping, anti-windup)
  in continuous time, :func:`continuous_attitude_loop` (the integrators are
  continuous states; its sampling at ``station.attitude_loop.period`` and
  the one-step thrust hold are left out); it equals the station's
  ``attitude_step`` entry for entry (tested);
- the arm servos: the velocity command clipped to ±max_velocity and
  integrated (``Saturation`` → ``Integrator``) into the PD reference,
  tracked by the station's ``JointPd`` (``MatrixGain``/``Adder``/
  ``Saturation``); the 5 ms sampling, the acceleration bound and the
  joint-limit braking of ``bounded_velocity_step`` are left out (inactive
  near the equilibrium);
- the servo and the task-priority law, :class:`ServoLaw`: an *ideal*
  estimator (the control points c_C = X_CT c_T exactly, i.e. noise-free
  features, an exact UPnP and the true focal length — with an exact α̂
  the UIBVS twist does not depend on α, docs/equations.md §3) feeding the
  project's own ``uibvs_step`` (Eqs. 8–9, speed limits included), and the
  controller's own task functions and ``solve_hierarchy`` (Eqs. 13–19, 30
  with the additive or recursive ϖ compensation, W(d), damped inverses,
  the velocity bound that scales the whole q̇), treated as continuous
  (the 20 Hz sampling and the pipeline delay are taken up separately by
  :func:`SampledLoop`); the command's acceleration bound is left out
  (a rate limit, inactive near the equilibrium).

The controller's math is float-only numpy (SVDs, eigen-decompositions),
so ``ServoLaw``'s AutoDiffXd instantiation differentiates it by central
finite differences of the float math at the point of evaluation (step
``FD_STEP``): the derivative Drake's ``Linearize`` propagates through
this one block is numerical; the plant, the rotors, the attitude loop and
the arm servos are differentiated exactly by AutoDiff.

The equilibrium (:func:`FindServoEquilibrium`): the camera at the
scenario's desired pose, the base level and at rest, the arm at the
nearest point to mid-range (min-norm correction from q*), the attitude
integrators and the arm PD references at their trim.

The task stack: the servo task S alone (the top of every shipped stack;
the safety task I is left out too: with no obstacle in range it is
inactive, J_I H = 0, and changes nothing).
With the lower tasks in the loop (the scenario's S > G > L) the goal is
not an equilibrium: G's quadratic cost has a vanishing Jacobian at its
minimum and L conflicts with it, so the hierarchy keeps moving in the
servo task's null space and comes to rest only asymptotically (measured
by :func:`LowerTaskDrift`). S leaves the 4-D self-motion of the servo
task (10 − 6 DoF) undetermined, so the linearization has 4 zero
eigenvalues whose eigenvectors are the self-motion (the camera does not
move along them); stability is decided on the remaining, transversal
dynamics A_r = V_sᵀ A V_s (V_s an orthonormal basis of ker(A)^⊥), which
are autonomous because A V_0 = 0. The linearization is taken at one point
of that manifold (the arm at mid-range); elsewhere on it the numbers
differ.

The region of attraction (:func:`EstimateRegionOfAttraction`) is a sampled
estimate, not a proof: V̇ < 0 for the nonlinear loop and the target in
view for the estimator, checked on rays from the goal, reported as the
largest camera position / orientation error from rest it contains.
"""

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import (
    BasicVector_, DiagramBuilder, LeafSystem_)
from pydrake.systems.primitives import Demultiplexer
from pydrake.systems.scalar_conversion import TemplateSystem

from uam_drake.control.estimator import STATUS_OK
from uam_drake.model import ARM_JOINTS
# The continuous station's parts, re-exported for the analysis's users.
from uam_drake.plant.attitude_loop import (  # noqa: F401
    ContinuousAttitudeLoop, ContinuousAttitudeLoop_)
from uam_drake.plant.attitude_loop_math import (  # noqa: F401
    attitude_loop_gains, continuous_attitude_loop)
from uam_drake.plant.station import AddPlantHalf
from uam_drake.plant.uam_plant import (  # noqa: F401
    BASE_JOINT, AddUamPlant, StateLayout)

# Central-difference step of the controller's numerical derivative (the
# controller reads angles [rad], positions [m] and rates [rad/s], all O(1)).
FD_STEP = 1e-6
COMMAND_SIZE = 10


# ----------------------------------------------------------------------------
# The servo and the task-priority law.

class ServoLawMath:
    """The controller half's math on the UAM state (float only): the ideal
    UIBVS estimator and the task-priority law, as the mission's
    UibvsEstimator and TaskPriorityController compute them with the safety
    task inactive and without the command's acceleration bound.

    Args:
        scenario: the scenario (servo goal and gains, camera, target,
            controller configuration).
        layout: the plant's StateLayout.
        tasks: the task stack (subset of S, G, L, in priority order).
        servo_gain: overrides ``servo.gain`` (e.g. a negative one).
    """

    def __init__(self, scenario, layout: StateLayout, tasks=("S",),
                 servo_gain=None):
        from uam_drake.control.tasks import UamKinematics
        from uam_drake.vision.upnp import prepare_target

        self.scenario = scenario
        self.layout = layout
        self.tasks = tuple(tasks)
        if not self.tasks or any(t not in ("S", "G", "L")
                                 for t in self.tasks):
            raise ValueError(f"tasks must be a stack of S, G, L, got {tasks}")
        config = scenario.controller
        self.config = config
        self._configs = {}
        self.kin = UamKinematics(config.model, config.payload_mass)
        servo = scenario.servo
        self.gain = servo.gain if servo_gain is None else float(servo_gain)
        self.p_T = scenario.target.Points(scenario.seed)
        self.c_T = prepare_target(self.p_T).control_points_T
        self.X_WT = scenario.station.target_pose.ToRigidTransform()
        X_TCd = servo.desired_camera_pose.ToRigidTransform()
        self.X_WCd = self.X_WT.multiply(X_TCd)
        self.desired_C = X_TCd.inverse().multiply(self.c_T.T).T
        self.focal_length = scenario.camera.focal_length
        self.principal_point = np.asarray(scenario.camera.principal_point,
                                          dtype=float)
        # The entries of the UAM state the law reads.
        self.inputs = np.concatenate([
            np.arange(s.start, s.stop)
            for s in (layout.rpy, layout.p_WB, layout.q_a, layout.w_WB)])

    def base_pose(self, x) -> RigidTransform:
        lay = self.layout
        return RigidTransform(RollPitchYaw(x[lay.rpy]), x[lay.p_WB])

    def camera_pose(self, x) -> RigidTransform:
        """X_WC of the UAM state x."""
        return self.base_pose(x).multiply(
            self.kin.camera_pose(x[self.layout.q_a]))

    def servo_step(self, x):
        """The ideal estimator's UIBVS step (Eqs. 8–9) at state x."""
        from uam_drake.control.uibvs import uibvs_step
        X_CT = self.camera_pose(x).inverse().multiply(self.X_WT)
        c_C = X_CT.multiply(self.c_T.T).T
        servo = self.scenario.servo
        return uibvs_step(
            c_C, self.focal_length, self.principal_point,
            desired_control_points_C=self.desired_C, gain=self.gain,
            max_linear_speed=servo.max_linear_speed,
            max_angular_speed=servo.max_angular_speed), c_C

    def command(self, x, tasks=None) -> np.ndarray:
        """q̇ = [ν_B (3), ω_z, q̇_a (6)] commanded at UAM state x: the
        controller's own step (``controller_step``) on the ideal
        estimator's output and the state's attitude, gyro and arm
        position, without the acceleration bound (continuous time).
        Raises ValueError where the law is undefined (a controller
        fault)."""
        from uam_drake.control.task_priority import (
            ControllerInputs, ControllerState, controller_step)

        x = np.asarray(x, dtype=float)
        lay = self.layout
        names = self.tasks if tasks is None else tuple(tasks)
        config = self._configs.get(names)
        if config is None:
            config = self._configs[names] = dataclasses.replace(
                self.config, tasks=list(names))
        rpy = x[lay.rpy]
        R_WB = RollPitchYaw(rpy).ToRotationMatrix().matrix()
        step, c_C = self.servo_step(x)
        inputs = ControllerInputs(
            twist=step.twist, sigma=step.sigma,
            control_points=c_C.reshape(-1), status=STATUS_OK,
            attitude=rpy, gyro=R_WB.T @ x[lay.w_WB], q_a=x[lay.q_a],
            obstacles=None)
        out, _ = controller_step(inputs, ControllerState(np.zeros(10)),
                                 config, self.kin, acceleration_bound=False)
        if out.fault:
            raise ValueError("the controller faulted (law undefined)")
        return out.command

    def command_jacobian(self, x, step: float = FD_STEP) -> np.ndarray:
        """∂q̇/∂x (10 × len(x)) by central differences of :meth:`command`
        (only the entries the law reads are perturbed)."""
        x = np.asarray(x, dtype=float)
        K = np.zeros((COMMAND_SIZE, x.size))
        for i in self.inputs:
            plus, minus = x.copy(), x.copy()
            plus[i] += step
            minus[i] -= step
            K[:, i] = (self.command(plus) - self.command(minus)) / (2 * step)
        return K

    def camera_error(self, x) -> np.ndarray:
        """[p_WC − p_WC* (3) in W [m]; θ (3) [rad], the rotation vector of
        R_WC*ᵀ R_WC, in C*]."""
        X = self.camera_pose(x)
        R = self.X_WCd.rotation().inverse().multiply(X.rotation())
        aa = R.ToAngleAxis()
        return np.concatenate((X.translation() - self.X_WCd.translation(),
                               aa.axis() * aa.angle()))

    def visible_points(self, x) -> np.ndarray:
        """The mask of target points the camera sees at state x: in front
        of it and inside the image (true intrinsics); for the ArUco rig a
        marker counts only with all four corners in (the detector's
        rule)."""
        X_CT = self.camera_pose(x).inverse().multiply(self.X_WT)
        p_C = X_CT.multiply(self.p_T.T).T
        z = np.maximum(p_C[:, 2:3], 1e-9)
        uv = self.focal_length * p_C[:, :2] / z + self.principal_point
        camera = self.scenario.camera
        seen = ((p_C[:, 2] > 0.0)
                & (uv[:, 0] >= 0) & (uv[:, 0] <= camera.width)
                & (uv[:, 1] >= 0) & (uv[:, 1] <= camera.height))
        if self.scenario.target.kind == "rig":
            seen = np.repeat(seen.reshape(-1, 4).all(axis=1), 4)
        return seen

    def features_in_view(self, x) -> bool:
        """Enough of the target in view for the estimator: the visible
        points pass its UPnP precondition (≥ 6, not planar)."""
        from uam_drake.vision.upnp import prepare_target, subset_target
        mask = self.visible_points(x)
        key = mask.tobytes()
        cache = self.__dict__.setdefault("_view_cache", {})
        if key not in cache:
            try:
                subset_target(prepare_target(self.p_T), mask)
                cache[key] = True
            except ValueError:
                cache[key] = False
        return cache[key]


@TemplateSystem.define("ServoLaw_", T_list=[float, AutoDiffXd])
def ServoLaw_(T):

    class Impl(LeafSystem_[T]):
        """The servo and task-priority law on the UAM state
        (:class:`ServoLawMath`).

        .. pydrake_system::

            name: ServoLaw
            input_ports:
            - uam_state
            output_ports:
            - base_velocity_command
            - arm_velocity_command

        ``base_velocity_command`` (4) ν_B, ω_z; ``arm_velocity_command`` (6)
        q̇_a; direct feedthrough. The AutoDiffXd instantiation returns the
        float value with the derivatives K ẋ, K = ∂q̇/∂x by central
        differences of the float math (the law has no AutoDiff form).
        """

        def _construct(self, law: ServoLawMath, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.set_name("ServoLaw")
            self._law = law
            self._state = self.DeclareVectorInputPort(
                "uam_state", BasicVector_[T](law.layout.size))
            self._memo = (None, None)
            self.DeclareVectorOutputPort(
                "base_velocity_command", 4,
                lambda context, out: out.SetFromVector(
                    self._command(context)[:4]))
            self.DeclareVectorOutputPort(
                "arm_velocity_command", COMMAND_SIZE - 4,
                lambda context, out: out.SetFromVector(
                    self._command(context)[4:]))

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._law, converter=converter)

        def law(self) -> ServoLawMath:
            return self._law

        def _command(self, context):
            x = self._state.Eval(context)
            if T == float:
                key = x.tobytes()
                if self._memo[0] != key:
                    self._memo = (key, self._law.command(x))
                return self._memo[1]
            values = np.array([xi.value() for xi in x])
            size = max(xi.derivatives().size for xi in x)
            derivatives = np.zeros((x.size, size))
            for i, xi in enumerate(x):
                d = xi.derivatives()
                derivatives[i, :d.size] = d
            u = self._law.command(values)
            K = self._law.command_jacobian(values)
            du = K @ derivatives
            return np.array([AutoDiffXd(u[i], du[i]) for i in range(u.size)])

    return Impl


ServoLaw = ServoLaw_[None]


# ----------------------------------------------------------------------------
# The closed loop.

@dataclass
class ServoClosedLoop:
    """The closed-loop diagram and its handles.

    ``diagram`` has no ports with the law in the loop; with
    ``closed=False`` it has one input ``command`` (10: ν_B, ω_z, q̇_a)
    in place of the law (the plant half alone, for the sampled loop).
    ``slices`` gives each part of the diagram's continuous state vector:
    ``plant`` (the UAM state, layout ``layout``), ``integrals`` (the
    attitude loop's 5) and ``arm_reference`` (q_d, 6)."""

    diagram: object
    plant: object
    law: ServoLawMath
    layout: StateLayout
    slices: dict
    mass: float
    closed: bool
    attitude: object = None
    arm_integrator: object = None
    pd_gains: tuple = (0.0, 0.0)

    def derivatives(self, x, context=None) -> np.ndarray:
        """ẋ of the (float) diagram at the full state x."""
        context = context or self.diagram.CreateDefaultContext()
        context.SetContinuousState(x)
        if not self.closed:
            self.diagram.get_input_port(0).FixValue(
                context, np.zeros(COMMAND_SIZE))
        return self.diagram.EvalTimeDerivatives(context).CopyToVector()


def StateNames(loop: "ServoClosedLoop") -> list:
    """A name for every entry of the loop's continuous state vector."""
    lay = loop.layout
    plant = [""] * lay.size
    for part, names in (
            (lay.rpy, ["roll", "pitch", "yaw"]),
            (lay.p_WB, ["p_x", "p_y", "p_z"]),
            (lay.q_a, [f"q_{i}" for i in range(1, 7)]),
            (lay.w_WB, ["ω_x", "ω_y", "ω_z"]),
            (lay.v_WB, ["v_x", "v_y", "v_z"]),
            (lay.v_a, [f"q̇_{i}" for i in range(1, 7)])):
        plant[part] = names
    names = [""] * sum(s.stop - s.start for s in loop.slices.values())
    names[loop.slices["plant"]] = plant
    names[loop.slices["integrals"]] = ["∫e_vx", "∫e_vy", "∫e_vz", "∫e_R0",
                                       "∫e_R1"]
    names[loop.slices["arm_reference"]] = [f"q_d{i}" for i in range(1, 7)]
    if "motors" in loop.slices:
        names[loop.slices["motors"]] = [f"ω_r{i}" for i in range(4)]
    return names


def MakeServoClosedLoop(scenario, *, tasks=("S",), servo_gain=None,
                        closed: bool = True) -> ServoClosedLoop:
    """The continuous servo closed loop of the module docstring: plant,
    rotors, attitude loop, arm servos and (``closed``) the servo law with
    the task stack ``tasks`` and the servo gain (default
    ``servo.gain``)."""
    builder = DiagramBuilder()
    parts = AddUamPlant(builder, scenario.station, continuous=True)
    plant, layout = parts.plant, parts.layout
    half = AddPlantHalf(builder, scenario.station, parts)
    attitude, integrator = half.attitude, half.arm_reference
    mass = half.mass
    m = len(ARM_JOINTS)

    law = ServoLawMath(scenario, layout, tasks, servo_gain)
    if closed:
        controller = builder.AddSystem(ServoLaw(law))
        builder.Connect(plant.get_state_output_port(),
                        controller.GetInputPort("uam_state"))
        builder.Connect(controller.GetOutputPort("base_velocity_command"),
                        half.base_velocity_command)
        builder.Connect(controller.GetOutputPort("arm_velocity_command"),
                        half.arm_velocity_command)
    else:
        split = builder.AddSystem(Demultiplexer([4, m]))
        builder.Connect(split.get_output_port(0), half.base_velocity_command)
        builder.Connect(split.get_output_port(1), half.arm_velocity_command)
        builder.ExportInput(split.get_input_port(), "command")
    diagram = builder.Build()
    diagram.set_name("servo_closed_loop" if closed else "servo_plant_half")

    # Where each part sits in the diagram's continuous state vector.
    root = diagram.CreateDefaultContext()
    slices = {}
    parts_with_state = [("plant", plant), ("integrals", attitude),
                        ("arm_reference", integrator)]
    if half.rotors is not attitude:
        # station.rotors.dynamics: the motor speeds (ContinuousMotorLag).
        parts_with_state.append(("motors", half.rotors))
    for name, system in parts_with_state:
        marker = diagram.CreateDefaultContext()
        sub = system.GetMyMutableContextFromRoot(marker)
        n = sub.num_continuous_states()
        sub.SetContinuousState(np.full(n, 7.25))
        hits = np.flatnonzero(
            marker.get_continuous_state_vector().CopyToVector() == 7.25)
        if hits.size != n or np.any(np.diff(hits) != 1):
            raise RuntimeError(f"cannot locate the {name} state")
        slices[name] = slice(int(hits[0]), int(hits[-1]) + 1)
    if root.num_continuous_states() != sum(s.stop - s.start
                                           for s in slices.values()):
        raise RuntimeError("unexpected continuous states in the loop")
    return ServoClosedLoop(diagram=diagram, plant=plant, law=law,
                           layout=layout, slices=slices, mass=float(mass),
                           closed=closed, attitude=attitude,
                           arm_integrator=integrator,
                           pd_gains=half.pd_gains)


# ----------------------------------------------------------------------------
# The equilibrium.

@dataclass
class ServoEquilibrium:
    """The servo equilibrium: ``x`` the full state of the loop's diagram,
    ``configuration`` z = [p_WB (3), yaw, q_a (6)] (base level),
    ``residual`` ‖ẋ‖∞ there, ``camera_error`` (position [m], angle [rad])
    and the arm's distance from mid-range ``arm_offset`` ‖q_a − q*‖ [rad]."""

    x: np.ndarray
    configuration: np.ndarray
    residual: float
    camera_error: tuple
    arm_offset: float


def _plant_state(layout: StateLayout, z) -> np.ndarray:
    """The UAM state at rest, level, at configuration z."""
    x = np.zeros(layout.size)
    x[layout.rpy] = [0.0, 0.0, z[3]]
    x[layout.p_WB] = z[:3]
    x[layout.q_a] = z[4:10]
    return x


def SolveGoalConfiguration(law: ServoLawMath, iterations: int = 20):
    """z = [p_WB, yaw, q_a] with the base level and the camera at the
    desired pose, nearest (min-norm Gauss–Newton) to the arm at mid-range
    q* and the base that puts the camera there. Returns (z, error)."""
    kin, lay = law.kin, law.layout
    q_mid = 0.5 * (kin.lower + kin.upper)
    X_WB = law.X_WCd.multiply(kin.camera_pose(q_mid).inverse())
    z = np.concatenate((X_WB.translation(),
                        [RollPitchYaw(X_WB.rotation()).yaw_angle()], q_mid))

    def residual(z):
        return law.camera_error(_plant_state(lay, z))

    h = 1e-7
    for _ in range(iterations):
        r = residual(z)
        if np.max(np.abs(r)) < 1e-14:
            break
        J = np.column_stack([(residual(z + h * e) - residual(z - h * e))
                             / (2 * h) for e in np.eye(10)])
        z = z - np.linalg.pinv(J) @ r
    return z, residual(z)


def TrimState(loop: ServoClosedLoop, z, *, iterations: int = 10,
              context=None) -> tuple:
    """The state at rest at configuration z with the attitude integrators
    and the arm PD references at the values that make ẋ = 0 under the
    loop's command (the law's, or zero for the plant half): Gauss–Newton on
    those 11 unknowns (15 with the motor speeds) from the gravity-compensating guess. Returns
    (x, ‖ẋ‖∞)."""
    lay, s = loop.layout, loop.slices
    context = context or loop.diagram.CreateDefaultContext()
    x = np.zeros(context.num_continuous_states())
    x[s["plant"]] = _plant_state(lay, z)
    if "motors" in s:
        # Guess: the hover speeds the motor lag starts at.
        x[s["motors"]] = loop.diagram.CreateDefaultContext(
            ).get_continuous_state_vector().CopyToVector()[s["motors"]]
    # Guess: q_d = q − τ_g / k_p (the PD holds the arm against gravity).
    plant_context = loop.plant.CreateDefaultContext()
    loop.plant.SetPositionsAndVelocities(plant_context, x[s["plant"]])
    tau_g = loop.plant.CalcGravityGeneralizedForces(plant_context)
    arm_v = np.arange(lay.v_a.start, lay.v_a.stop) - loop.plant.num_positions()
    x[s["arm_reference"]] = z[4:10] - tau_g[arm_v] / loop.pd_gains[0]
    trimmed = [s["integrals"], s["arm_reference"]] + (
        [s["motors"]] if "motors" in s else [])
    unknowns = np.concatenate([np.arange(part.start, part.stop)
                               for part in trimmed])
    h = 1e-7
    f = loop.derivatives(x, context)
    for _ in range(iterations):
        if np.max(np.abs(f)) < 1e-12:
            break
        J = np.zeros((x.size, unknowns.size))
        for k, i in enumerate(unknowns):
            plus, minus = x.copy(), x.copy()
            plus[i] += h
            minus[i] -= h
            J[:, k] = (loop.derivatives(plus, context)
                       - loop.derivatives(minus, context)) / (2 * h)
        x[unknowns] -= np.linalg.lstsq(J, f, rcond=None)[0]
        f = loop.derivatives(x, context)
    return x, float(np.max(np.abs(f)))


def FindServoEquilibrium(loop: ServoClosedLoop) -> ServoEquilibrium:
    """The servo equilibrium of the module docstring."""
    z, error = SolveGoalConfiguration(loop.law)
    x, residual = TrimState(loop, z)
    kin = loop.law.kin
    e = loop.law.camera_error(x[loop.slices["plant"]])
    return ServoEquilibrium(
        x=x, configuration=z, residual=residual,
        camera_error=(float(np.linalg.norm(e[:3])),
                      float(np.linalg.norm(e[3:]))),
        arm_offset=float(np.linalg.norm(z[4:] - 0.5 * (kin.lower
                                                        + kin.upper))))


# ----------------------------------------------------------------------------
# Linearization, transversal dynamics, Lyapunov functions.

def LinearizeLoop(loop: ServoClosedLoop, x, *, tolerance: float = 1e-6):
    """Drake's ``Linearize`` of the loop's diagram at the full state x
    (an equilibrium within ``tolerance``; the plant half with its command
    fixed at zero). Returns the LinearSystem (A, and B for the plant
    half)."""
    from pydrake.systems.primitives import Linearize
    context = loop.diagram.CreateDefaultContext()
    context.SetContinuousState(x)
    if not loop.closed:
        loop.diagram.get_input_port(0).FixValue(context,
                                                np.zeros(COMMAND_SIZE))
    return Linearize(loop.diagram, context,
                     equilibrium_check_tolerance=tolerance)


def FiniteDifferenceA(loop: ServoClosedLoop, x, step: float = 1e-6):
    """∂ẋ/∂x by central differences of the float diagram's derivatives."""
    context = loop.diagram.CreateDefaultContext()
    x = np.asarray(x, dtype=float)
    columns = []
    for i in range(x.size):
        plus, minus = x.copy(), x.copy()
        plus[i] += step
        minus[i] -= step
        columns.append((loop.derivatives(plus, context)
                        - loop.derivatives(minus, context)) / (2 * step))
    return np.column_stack(columns)


@dataclass
class TransversalDynamics:
    """A split by its kernel: ``V0`` (n × k) an orthonormal basis of
    ker(A), ``Vs`` (n × (n − k)) of its orthogonal complement,
    ``A_r = Vsᵀ A Vs`` the transversal dynamics (exact: A V0 = 0), and
    the singular values of A that decided the split."""

    V0: np.ndarray
    Vs: np.ndarray
    A_r: np.ndarray
    singular_values: np.ndarray

    @property
    def kernel_dimension(self) -> int:
        return self.V0.shape[1]


def SplitKernel(A, tolerance: float = 1e-8) -> TransversalDynamics:
    """The kernel (singular values below ``tolerance`` × σ_max) and the
    transversal dynamics of A."""
    _, s, Vt = np.linalg.svd(A)
    k = int(np.count_nonzero(s < tolerance * s[0]))
    V = Vt.T
    Vs, V0 = V[:, :A.shape[0] - k], V[:, A.shape[0] - k:]
    return TransversalDynamics(V0=V0, Vs=Vs, A_r=Vs.T @ A @ Vs,
                               singular_values=s)


def LyapunovFunction(A_r, Q=None):
    """P with A_rᵀP + PA_r = −Q (Drake's RealContinuousLyapunovEquation),
    Q = I by default. Returns (P, relative residual)."""
    from pydrake.math import RealContinuousLyapunovEquation
    Q = np.eye(A_r.shape[0]) if Q is None else np.asarray(Q, dtype=float)
    P = RealContinuousLyapunovEquation(A_r, Q)
    P = 0.5 * (P + P.T)
    residual = np.linalg.norm(A_r.T @ P + P @ A_r + Q) / np.linalg.norm(Q)
    return P, float(residual)


@dataclass
class SdpCertificate:
    """V(z) = zᵀPz with I ⪯ P ⪯ κI and A_rᵀP + PA_r + 2αP ⪯ −δI, found by
    an SDP (Drake's MathematicalProgram, Clarabel) minimizing κ for the
    decay rate α: then ‖z(t)‖ ≤ √κ e^{−αt} ‖z(0)‖ for the linearization.
    A certificate exists iff α < α_max = −max Re λ(A_r). ``lmi`` holds the
    measured extreme eigenvalues (``P_min`` of P, ``P_max``, and
    ``decay_max`` of A_rᵀP + PA_r + 2αP)."""

    P: np.ndarray
    alpha: float
    alpha_max: float
    condition_bound: float
    margin: float
    solver: str
    solve_time: float
    lmi: dict

    @property
    def holds(self) -> bool:
        """The LMIs hold as measured (P ≻ 0, decay LMI ≺ 0)."""
        return bool(self.lmi["P_min"] > 0.0 and self.lmi["decay_max"] < 0.0)


def _lmi_margins(A_r, P, alpha):
    P = 0.5 * (P + P.T)
    L = A_r.T @ P + P @ A_r + 2.0 * alpha * P
    eig = np.linalg.eigvalsh(P)
    return dict(P_min=float(eig[0]), P_max=float(eig[-1]),
                decay_max=float(np.linalg.eigvalsh(0.5 * (L + L.T))[-1]))


def SdpLyapunovCertificate(A_r, *, fraction: float = 0.9,
                           margin: float = 1e-3) -> SdpCertificate:
    """The SDP of :class:`SdpCertificate` at α = ``fraction`` × α_max
    (α = 0, a plain Lyapunov certificate, when A_r is not Hurwitz: the SDP
    is then infeasible). Raises RuntimeError when the solver fails."""
    from pydrake.solvers import ClarabelSolver, MathematicalProgram
    A_r = np.asarray(A_r, dtype=float)
    n = A_r.shape[0]
    alpha_max = -float(np.max(np.linalg.eigvals(A_r).real))
    alpha = fraction * alpha_max if alpha_max > 0.0 else 0.0
    # P = Σ p_k E_k over the symmetric basis; each LMI as F_0 + Σ x_k F_k
    # (numeric matrices, no symbolic arithmetic).
    rows, cols = np.triu_indices(n)
    basis = []
    for i, j in zip(rows, cols):
        E = np.zeros((n, n))
        E[i, j] = E[j, i] = 1.0
        basis.append(E)
    prog = MathematicalProgram()
    p = prog.NewContinuousVariables(len(basis), "P")
    kappa = prog.NewContinuousVariables(1, "kappa")
    I, Z = np.eye(n), np.zeros((n, n))
    prog.AddLinearMatrixInequalityConstraint([-I] + basis, p)
    prog.AddLinearMatrixInequalityConstraint(
        [Z, I] + [-E for E in basis], np.concatenate((kappa, p)))
    prog.AddLinearMatrixInequalityConstraint(
        [-margin * I] + [-(A_r.T @ E + E @ A_r + 2.0 * alpha * E)
                         for E in basis], p)
    prog.AddLinearCost([1.0], 0.0, kappa)
    solver = ClarabelSolver()
    start = time.perf_counter()
    result = solver.Solve(prog)
    seconds = time.perf_counter() - start
    if not result.is_success():
        raise RuntimeError(f"the Lyapunov SDP failed "
                           f"({result.get_solution_result()})")
    values = result.GetSolution(p)
    Pv = np.zeros((n, n))
    Pv[rows, cols] = values
    Pv[cols, rows] = values
    return SdpCertificate(
        P=Pv, alpha=float(alpha), alpha_max=alpha_max,
        condition_bound=float(result.GetSolution(kappa)[0]), margin=margin,
        solver=solver.solver_id().name(), solve_time=seconds,
        lmi=_lmi_margins(A_r, Pv, alpha))


# ----------------------------------------------------------------------------
# Region of attraction of the servo error (sampled).

@dataclass
class RestStateMap:
    """Rest states near the goal, to first order: the configuration
    z = z0 + δz (base level, at rest, integrators and PD references at
    their zero-command trim) gives the state x0 + R δz and the camera error
    E δz. ``R`` (n × 10), ``E`` (6 × 10)."""

    R: np.ndarray
    E: np.ndarray

    def state_offset(self, camera_error) -> np.ndarray:
        """δx of the min-norm rest configuration with this camera error
        [δp (3) m, θ (3) rad]."""
        return self.R @ (np.linalg.pinv(self.E) @ np.asarray(camera_error))


def MakeRestStateMap(scenario, z0, *, step: float = 1e-5) -> RestStateMap:
    """:class:`RestStateMap` by central differences of :func:`TrimState`
    on the plant half with zero command."""
    half = MakeServoClosedLoop(scenario, closed=False)
    context = half.diagram.CreateDefaultContext()
    law = half.law
    R, E = [], []
    for e in np.eye(10):
        plus, _ = TrimState(half, z0 + step * e, context=context)
        minus, _ = TrimState(half, z0 - step * e, context=context)
        R.append((plus - minus) / (2 * step))
        E.append((law.camera_error(plus[half.slices["plant"]])
                  - law.camera_error(minus[half.slices["plant"]]))
                 / (2 * step))
    return RestStateMap(R=np.column_stack(R), E=np.column_stack(E))


@dataclass
class RegionOfAttraction:
    """The sampled estimate {x : V(x) ≤ ρ}, V(x) = δᵀ Vs P Vsᵀ δ,
    δ = x − x0: along every sampled ray from x0, up to V = ρ, V̇ < 0 with
    the nonlinear closed-loop dynamics and (``rho``) the target stays in
    view for the estimator (:meth:`ServoLawMath.features_in_view`);
    ``rho_dynamics`` drops the view condition (the ideal estimator sees the
    whole target), so it is what the dynamics alone allow. Not a proof:
    the rays are finite in number and checked on a grid.

    ``position_radius`` [m] and ``orientation_radius`` [rad]: the largest
    camera position (orientation) error, in any direction and with zero
    orientation (position) error, whose rest state (:class:`RestStateMap`)
    lies in {V ≤ ρ}; ``*_radius_dynamics`` the same for ``rho_dynamics``.
    ``camera_metric`` M: V of the rest state with camera error e is eᵀMe
    (independent of the self-motion chosen, up to ``self_motion_leak``).
    ``limited_by`` / ``worst_ray``: what failed first on the worst ray."""

    rho: float
    rho_dynamics: float
    limited_by: str
    worst_ray: str
    worst_ray_dynamics: str
    rays: int
    evaluations: int
    position_radius: float
    orientation_radius: float
    position_radius_dynamics: float
    orientation_radius_dynamics: float
    camera_metric: np.ndarray
    self_motion_leak: float
    seconds: float
    failures: dict = field(default_factory=dict)


def _check_point(loop, context, x0, Vs, P, x):
    """(target in view, V̇ < 0 or None when the law is undefined)."""
    view = loop.law.features_in_view(x[loop.slices["plant"]])
    try:
        f = loop.derivatives(x, context)
    except ValueError:
        return view, None
    d = Vs.T @ (x - x0)
    return view, bool(2.0 * float(d @ (P @ (Vs.T @ f))) < 0.0)


def _first_failure(check, grid, bisections, limit):
    """The first s on the grid (below ``limit``) where ``check(s)`` is
    False, refined by bisection; (s, evaluations), s = inf if none."""
    previous, failed, n = 0.0, None, 0
    for s in grid:
        if s >= limit:
            return math.inf, n
        n += 1
        if not check(s):
            failed = s
            break
        previous = s
    if failed is None:
        return math.inf, n
    lo, hi = previous, failed
    for _ in range(bisections):
        mid = math.sqrt(lo * hi) if lo > 0 else 0.5 * hi
        n += 1
        if check(mid):
            lo = mid
        else:
            hi = mid
    return hi, n


def EstimateRegionOfAttraction(loop: ServoClosedLoop, x0, td, P,
                               rest: RestStateMap, *, rays: int = 100,
                               seed: int = 0, s_min: float = 1e-3,
                               s_max: float = 1e2, grid: int = 36,
                               bisections: int = 6) -> RegionOfAttraction:
    """The sampled region of attraction of :class:`RegionOfAttraction`
    with V from P (on the transversal coordinates of ``td``). Rays,
    normalized to V = s²: ``rays`` random transversal directions, each
    also with a random self-motion offset of the same Euclidean size (the
    set is a cylinder along the self-motion, which V does not see), and
    the rest states of camera errors ±each axis and 24 random ones. On
    each ray s runs over a geometric grid [s_min, s_max] to the first
    failure, then bisects."""
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    x0 = np.asarray(x0, dtype=float)
    Vs, V0 = td.Vs, td.V0
    P = 0.5 * (P + P.T)
    L = np.linalg.cholesky(P)
    context = loop.diagram.CreateDefaultContext()
    directions = []
    for k in range(rays):
        u = rng.normal(size=Vs.shape[1])
        v = Vs @ np.linalg.solve(L.T, u / np.linalg.norm(u))
        directions.append((f"transversal #{k}", v))
        a = rng.normal(size=V0.shape[1])
        directions.append((f"transversal #{k} + self-motion",
                           v + V0 @ (a / np.linalg.norm(a))
                           * np.linalg.norm(v)))
    axes = ["x", "y", "z", "θx", "θy", "θz"]
    errors = [(f"rest, camera error {'+-'[j // 6]}{axes[j % 6]}",
               (1.0 - 2.0 * (j // 6)) * np.eye(6)[j % 6]) for j in range(12)]
    errors += [(f"rest, random camera error #{k}", rng.normal(size=6))
               for k in range(24)]
    for name, e in errors:
        dx = rest.state_offset(e)
        b = Vs.T @ dx
        directions.append((name, dx / math.sqrt(float(b @ P @ b))))
    grid_s = np.geomspace(s_min, s_max, grid)
    worst = [math.inf, "none within the scan", ""]
    worst_dynamics = [math.inf, ""]
    failures = {}
    evaluations = 0
    for name, v in directions:
        memo = {}

        def point(s):
            if s not in memo:
                memo[s] = _check_point(loop, context, x0, Vs, P, x0 + s * v)
            return memo[s]

        s_dyn, n1 = _first_failure(lambda s: point(s)[1] is True, grid_s,
                                   bisections, math.sqrt(worst_dynamics[0]))
        s_view, n2 = _first_failure(lambda s: point(s)[0], grid_s,
                                    bisections, math.sqrt(worst[0]))
        evaluations += len(memo)
        if s_dyn ** 2 < worst_dynamics[0]:
            worst_dynamics = [s_dyn ** 2, name]
        s_all = min(s_dyn, s_view)
        if math.isfinite(s_all):
            reason = ("target out of view" if s_view <= s_dyn else
                      "dV/dt >= 0 or the law undefined")
            failures[reason] = failures.get(reason, 0) + 1
            if s_all ** 2 < worst[0]:
                worst = [s_all ** 2, reason, name]
    rho = worst[0] if math.isfinite(worst[0]) else s_max ** 2
    rho_dyn = (worst_dynamics[0] if math.isfinite(worst_dynamics[0])
               else s_max ** 2)
    # V of a rest state in camera-error terms.
    E_pinv = np.linalg.pinv(rest.E)
    B = Vs.T @ rest.R @ E_pinv
    M = B.T @ P @ B
    M = 0.5 * (M + M.T)
    null = np.eye(10) - E_pinv @ rest.E
    leak = float(np.linalg.norm(Vs.T @ rest.R @ null)
                 / max(np.linalg.norm(Vs.T @ rest.R), 1e-300))
    m_p = float(np.linalg.eigvalsh(M[:3, :3])[-1])
    m_o = float(np.linalg.eigvalsh(M[3:, 3:])[-1])
    return RegionOfAttraction(
        rho=float(rho), rho_dynamics=float(rho_dyn), limited_by=worst[1],
        worst_ray=worst[2], worst_ray_dynamics=worst_dynamics[1],
        rays=len(directions), evaluations=evaluations,
        position_radius=math.sqrt(rho / m_p),
        orientation_radius=math.sqrt(rho / m_o),
        position_radius_dynamics=math.sqrt(rho_dyn / m_p),
        orientation_radius_dynamics=math.sqrt(rho_dyn / m_o),
        camera_metric=M, self_motion_leak=leak,
        seconds=time.perf_counter() - start, failures=failures)


def SimulateFromRest(loop: ServoClosedLoop, x, duration: float,
                     accuracy: float = 1e-4) -> dict:
    """Simulates the nonlinear loop from state x (Drake's Simulator,
    error-controlled RK3) and returns the camera errors at the end
    (``position`` [m], ``orientation`` [rad]) and whether the target
    stayed in view at every 0.5 s sample (``in_view``)."""
    from pydrake.systems.analysis import Simulator
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    context.SetContinuousState(np.asarray(x, dtype=float))
    simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    in_view = True
    plant = loop.slices["plant"]
    for t in np.arange(0.5, duration + 1e-9, 0.5):
        simulator.AdvanceTo(float(t))
        xp = context.get_continuous_state_vector().CopyToVector()[plant]
        in_view = in_view and loop.law.features_in_view(xp)
    e = loop.law.camera_error(xp)
    return dict(duration=float(duration),
                position=float(np.linalg.norm(e[:3])),
                orientation=float(np.linalg.norm(e[3:])),
                in_view=bool(in_view))


# ----------------------------------------------------------------------------
# The 20 Hz sampled loop, and the lower tasks.

def SampledLoop(A_p, B_p, K, period: float, delay: float) -> np.ndarray:
    """The one-period map of the sampled loop: the law sampled at the
    camera instants t_k (u_k = K x(t_k)) and applied through a zero-order
    hold from t_k + ``delay`` (the pipeline) to t_{k+1} + delay. State
    [x_k; u_{k−1}]; x_{k+1} = Φ(T) x_k + Φ(T−τ) Γ(τ) u_{k−1} + Γ(T−τ) u_k
    with Φ(h) = e^{A h}, Γ(h) = ∫₀ʰ e^{A s} ds B (exact ZOH, Drake's
    DiscreteTimeApproximation)."""
    from pydrake.systems.analysis import DiscreteTimeApproximation
    from pydrake.systems.primitives import LinearSystem
    n, m = B_p.shape

    def zoh(h):
        d = DiscreteTimeApproximation(
            LinearSystem(A_p, B_p, np.zeros((0, n)), np.zeros((0, m))), h)
        return d.A(), d.B()

    Phi_T, _ = zoh(period)
    Phi_rest, Gamma_rest = zoh(period - delay)
    if delay > 0.0:
        _, Gamma_delay = zoh(delay)
    else:
        Gamma_delay = np.zeros((n, m))
    top = np.hstack((Phi_T + Gamma_rest @ K, Phi_rest @ Gamma_delay))
    bottom = np.hstack((K, np.zeros((m, m))))
    return np.vstack((top, bottom))


def LowerTaskDrift(law_full: ServoLawMath, z0, *, duration: float = 300.0,
                   dt: float = 0.1, report=(10.0, 100.0, 300.0)) -> dict:
    """The kinematic loop of the whole stack (base and arm following the
    command exactly, base level) from the goal configuration z0: the
    command there, and ‖q̇‖, σ_G, σ_L and the camera error along the
    flow (explicit Euler, step dt) at the ``report`` times. It shows
    whether the lower tasks come to rest."""
    from uam_drake.control.tasks import cog_task, joint_limit_task
    lay, kin, config = law_full.layout, law_full.kin, law_full.config
    z = np.array(z0, dtype=float)

    def qdot(z):
        return law_full.command(_plant_state(lay, z))

    def world(z, q):
        c, s = math.cos(z[3]), math.sin(z[3])
        out = np.zeros(10)
        out[0] = c * q[0] - s * q[1]
        out[1] = s * q[0] + c * q[1]
        out[2:] = q[2:]
        return out

    start = qdot(z)
    samples = []
    steps = int(round(duration / dt))
    marks = {int(round(t / dt)) for t in report}
    for k in range(1, steps + 1):
        q = qdot(z)
        z = z + dt * world(z, q)
        if k in marks:
            q_a = z[4:]
            G = cog_task(*kin.arm_cog(q_a), 0.0, 0.0, config.cog.gain)
            L = joint_limit_task(q_a, kin.lower, kin.upper,
                                 config.joint_limits.gain)
            e = law_full.camera_error(_plant_state(lay, z))
            samples.append(dict(
                time=k * dt, command_norm=float(np.linalg.norm(qdot(z))),
                sigma_G=float(G.error[0]), sigma_L=float(L.error[0]),
                camera_position_error=float(np.linalg.norm(e[:3])),
                camera_orientation_error=float(np.linalg.norm(e[3:]))))
    decay = None
    if len(samples) >= 2 and samples[-1]["command_norm"] > 0.0:
        a, b = samples[-2], samples[-1]
        decay = float(-math.log(b["command_norm"] / a["command_norm"])
                      / math.log(b["time"] / a["time"]))
    return dict(tasks=list(law_full.tasks),
                command_norm_at_goal=float(np.linalg.norm(start)),
                arm_command_norm_at_goal=float(np.linalg.norm(start[4:])),
                samples=samples, command_decay_exponent=decay, dt=dt)


# ----------------------------------------------------------------------------
# The whole analysis.

MODEL_DESCRIPTION = {
    "plant": "continuous MultibodyPlant of station.uam_model (RPY floating "
             "base, arm reflected inertia and effort limits), no contact",
    "rotors": "Drake Propeller (thrust along z_B, drag moment), behind "
              "the motor-speed lag when station.rotors.dynamics is on",
    "attitude_loop": "the station's velocity PI / geometric attitude PID / "
                     "yaw-rate P / mixer with its limits and anti-windup, "
                     "continuous time (its sampling, station.attitude_loop."
                     "period, left out)",
    "arm_servos": "command clipped to ±max_velocity and integrated, joint "
                  "PD with effort limits (5 ms sampling, acceleration bound "
                  "and limit braking left out)",
    "estimator": "ideal: exact control points (noise-free features, exact "
                 "UPnP, true focal length), the project's uibvs_step with "
                 "its speed limits",
    "controller": "the project's task functions and solve_hierarchy (servo "
                  "task S, W(d), ϖ compensation, damped inverses, velocity "
                  "bound), continuous time (20 Hz sampling: see "
                  "sampled_loop); acceleration bound left out; AutoDiff "
                  "derivative by central differences of the float law",
}


def _copy_scenario(scenario):
    import copy
    return copy.deepcopy(scenario)


def _eig_pairs(values):
    values = np.asarray(values)
    order = np.lexsort((values.imag, -values.real))
    return [[float(v.real), float(v.imag)] for v in values[order]]


def AnalyzeLinearization(scenario, *, rays: int = 100, seed: int = 0,
                         validation_time: float = 15.0,
                         drift_time: float = 300.0) -> dict:
    """Builds the closed loop, finds the servo equilibrium, linearizes it
    with Drake's Linearize (checked against finite differences) and
    returns ``summary`` (JSON-ready: the ``linearization`` section of
    stability.json) and the arrays for the plots (``eigenvalues`` of A,
    ``sampled_eigenvalues`` of the one-period map). ``rays`` = 0 skips the
    region of attraction; ``validation_time`` = 0 the simulations from its
    boundary; ``drift_time`` = 0 the lower-task flow."""
    from uam_drake.contract import SUPERVISOR_OFFSET
    seconds = {}
    clock = time.perf_counter()

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        seconds[name] = round(now - clock, 3)
        clock = now

    loop = MakeServoClosedLoop(scenario)
    law = loop.law
    eq = FindServoEquilibrium(loop)
    A = LinearizeLoop(loop, eq.x).A()
    A_fd = FiniteDifferenceA(loop, eq.x)
    fd_error = float(np.max(np.abs(A - A_fd)) / np.max(np.abs(A)))
    td = SplitKernel(A)
    eigenvalues = np.linalg.eigvals(A)
    transversal = np.linalg.eigvals(td.A_r)
    max_real = float(np.max(transversal.real))
    hurwitz = bool(max_real < 0.0)
    plant = loop.slices["plant"]
    h = 1e-7
    C = np.column_stack([
        (law.camera_error((eq.x + h * e)[plant])
         - law.camera_error((eq.x - h * e)[plant])) / (2 * h)
        for e in np.eye(eq.x.size)])
    self_motion_camera = float(np.linalg.norm(C @ td.V0, 2))

    # The slowest transversal mode: its largest state components, and the
    # same loop without the velocity loop's integral action (a diagnosis).
    w, W = np.linalg.eig(td.A_r)
    mode = np.abs(td.Vs @ W[:, int(np.argmax(w.real))])
    mode /= mode.max()
    names = StateNames(loop)
    slowest_mode = [names[i] for i in np.argsort(-mode) if mode[i] > 0.3]
    no_ki = _copy_scenario(scenario)
    no_ki.station.attitude_loop.velocity_ki = [0.0, 0.0, 0.0]
    variant = MakeServoClosedLoop(no_ki)
    variant_eq = FindServoEquilibrium(variant)
    variant_td = SplitKernel(LinearizeLoop(variant, variant_eq.x).A())
    without_ki = float(np.max(np.linalg.eigvals(variant_td.A_r).real))
    lap("linearize_s")

    P_lyap, lyap_residual = LyapunovFunction(td.A_r)
    lyap_eig = np.linalg.eigvalsh(P_lyap)
    summary = dict(
        model=MODEL_DESCRIPTION,
        tasks=list(law.tasks),
        servo_gain=float(law.gain),
        state_dimension=int(A.shape[0]),
        equilibrium=dict(
            residual=eq.residual,
            camera_position_error=eq.camera_error[0],
            camera_orientation_error=eq.camera_error[1],
            arm_offset_from_mid_range=eq.arm_offset,
            base_position=[float(v) for v in eq.configuration[:3]],
            base_yaw=float(eq.configuration[3]),
            arm_position=[float(v) for v in eq.configuration[4:]]),
        linearize_vs_finite_differences=fd_error,
        eigenvalues=_eig_pairs(eigenvalues),
        zero_eigenvalues=td.kernel_dimension,
        self_motion_dimension=int(10 - 6),
        self_motion_camera_motion=self_motion_camera,
        transversal_max_real_eigenvalue=max_real,
        transversal_slowest=[float(v) for v in
                             sorted(transversal.real, reverse=True)[:6]],
        slowest_mode_states=slowest_mode,
        transversal_max_real_without_velocity_integral=without_ki,
        hurwitz=hurwitz,
        lyapunov=dict(Q="identity", residual=lyap_residual,
                      P_min_eigenvalue=float(lyap_eig[0]),
                      P_max_eigenvalue=float(lyap_eig[-1]),
                      positive_definite=bool(lyap_eig[0] > 0.0)))
    certificate = None
    if hurwitz:
        certificate = SdpLyapunovCertificate(td.A_r)
        summary["sdp"] = dict(
            solver=certificate.solver, decay_rate=certificate.alpha,
            decay_rate_bound=certificate.alpha_max,
            condition_bound=certificate.condition_bound,
            margin=certificate.margin, holds=certificate.holds,
            P_min_eigenvalue=certificate.lmi["P_min"],
            P_max_eigenvalue=certificate.lmi["P_max"],
            decay_lmi_max_eigenvalue=certificate.lmi["decay_max"],
            solve_time_s=round(certificate.solve_time, 3))
    else:
        summary["sdp"] = dict(holds=False, reason="the transversal "
                              "linearization is not Hurwitz: no quadratic "
                              "Lyapunov function exists")
    lap("sdp_s")

    if hurwitz and rays > 0:
        rest = MakeRestStateMap(scenario, eq.configuration)
        regions = {}
        for name, P in (("lyapunov_equation", P_lyap),
                        ("sdp", certificate.P)):
            roa = EstimateRegionOfAttraction(loop, eq.x, td, P, rest,
                                             rays=rays, seed=seed)
            regions[name] = dict(
                rho=roa.rho, limited_by=roa.limited_by,
                worst_ray=roa.worst_ray,
                position_radius=roa.position_radius,
                orientation_radius=roa.orientation_radius,
                rho_dynamics=roa.rho_dynamics,
                worst_ray_dynamics=roa.worst_ray_dynamics,
                position_radius_dynamics=roa.position_radius_dynamics,
                orientation_radius_dynamics=roa.orientation_radius_dynamics,
                rays=roa.rays, evaluations=roa.evaluations,
                self_motion_leak=roa.self_motion_leak,
                seconds=round(roa.seconds, 3),
                _metric=roa.camera_metric)
        best = max(regions, key=lambda k: regions[k]["position_radius"])
        lap("region_of_attraction_s")
        validation = []
        if validation_time > 0.0:
            M = regions[best]["_metric"]
            for kind, block, radius in (
                    ("position", slice(0, 3),
                     regions[best]["position_radius"]),
                    ("orientation", slice(3, 6),
                     regions[best]["orientation_radius"])):
                w, V = np.linalg.eigh(M[block, block])
                e = np.zeros(6)
                e[block] = radius * V[:, -1]
                run = SimulateFromRest(loop, eq.x + rest.state_offset(e),
                                       validation_time)
                run.update(start=kind, start_error=float(radius),
                           direction=[float(v) for v in V[:, -1]])
                validation.append(run)
        lap("validation_s")
        for region in regions.values():
            region.pop("_metric")
        summary["region_of_attraction"] = dict(
            sets=regions, best=best, validation=validation,
            note="sampled estimate, not a proof: V̇ < 0 and the target "
                 "in view checked on rays from the goal")
    else:
        summary["region_of_attraction"] = None

    # The 20 Hz sampled loop.
    half = MakeServoClosedLoop(scenario, closed=False)
    open_loop = LinearizeLoop(half, eq.x)
    K = np.zeros((COMMAND_SIZE, eq.x.size))
    K[:, plant] = law.command_jacobian(eq.x[plant])
    composition = float(np.max(np.abs(A - (open_loop.A() + open_loop.B() @ K)))
                        / np.max(np.abs(A)))
    period = scenario.MissionPeriod()
    delay = SUPERVISOR_OFFSET
    sampled = SampledLoop(open_loop.A(), open_loop.B(), K, period, delay)
    mu = np.linalg.eigvals(sampled)
    unit = np.abs(mu - 1.0) < 1e-6
    rest_mu = mu[~unit]
    radius = float(np.max(np.abs(rest_mu)))
    summary["sampled_loop"] = dict(
        period=period, delay=delay, unit_eigenvalues=int(unit.sum()),
        spectral_radius=radius, stable=bool(radius < 1.0),
        equivalent_rate=float(math.log(radius) / period),
        plant_half_composition_error=composition)
    lap("sampled_loop_s")

    if drift_time > 0.0:
        stack = tuple(t for t in scenario.controller.tasks
                      if t in ("S", "G", "L"))
        if stack != ("S",):
            full = ServoLawMath(scenario, loop.layout, stack)
            summary["lower_tasks"] = LowerTaskDrift(
                full, eq.configuration, duration=drift_time,
                report=(10.0, drift_time / 3.0, drift_time))
    lap("lower_tasks_s")
    summary["seconds"] = seconds
    return dict(summary=summary, eigenvalues=eigenvalues,
                sampled_eigenvalues=mu, A=A, transversal=td)
