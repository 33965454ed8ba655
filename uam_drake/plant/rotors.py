"""The rotor model: the motors' speed lag and limits, the rotors' thrust,
drag moment, rotor drag and ground effect, and the airframe's drag in the
wind, as one discrete system at the plant step (:class:`RotorAerodynamics`,
the station's when ``station.rotors``, ``station.drag`` or
``station.wind`` is not ideal), and the motor lag in continuous time for
the linearization (:class:`ContinuousMotorLag_`).

The math is in :mod:`uam_drake.plant.aerodynamics`."""

import math

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.value import AbstractValue
from pydrake.math import sqrt
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import (
    BasicVector, BasicVector_, LeafSystem, LeafSystem_)
from pydrake.systems.scalar_conversion import TemplateSystem

from uam_drake.plant.aerodynamics import (
    lag_step, quadratic_drag, rotor_wrench, speed_command)


class RotorAerodynamics(LeafSystem):
    """Rotor speeds from thrust commands, and the quadrotor body's
    aerodynamic wrench.

    .. pydrake_system::

        name: RotorAerodynamics
        input_ports:
        - rotor_thrust_commands
        - uam_state
        - wind_velocity
        output_ports:
        - generalized_forces
        - rotor_speeds
        - rotor_thrusts

    ``rotor_thrust_commands`` (4) [N] (the attitude loop's);
    ``uam_state`` (13 + 2m): the UAM's plant state (quaternion floating
    base first); ``wind_velocity`` (3): the air's velocity at the vehicle
    in W [m/s]. ``generalized_forces`` (6 + m): the base wrench of
    :func:`rotor_wrench` as the floating base's generalized forces [τ_W,
    f_W] (the moment about B's origin and the force, in W; zero on the
    arm joints), for the plant's ``applied_generalized_force`` input;
    ``rotor_speeds`` (4) ω [rad/s] and ``rotor_thrusts`` (4) k_f ω² [N]
    (out of ground effect). All held over a period.

    Every ``period`` (the plant step, t_k) the speeds advance to ω(t_k)
    under the command held since t_(k−1) by the exact first-order lag
    (:func:`motor_speed_step`, :func:`lag_step`; without ``dynamics`` they are that
    command's, :func:`speed_command`), and the forces of ω(t_k) and the
    state at t_k are applied until t_(k+1): the thrust trails the ideal
    rotors' by one plant step, the sampling of the motor model.
    """

    def __init__(self, config, drag, *, num_arm_joints: int,
                 rotor_positions_B, spin, moment_ratio: float,
                 period: float, initial_thrust: float):
        super().__init__()
        self.set_name("rotor_aerodynamics")
        self._rotors, self._drag = config, drag
        self._period = float(period)
        self._p_BR = [tuple(float(c) for c in p) for p in rotor_positions_B]
        self._spin = [float(s) for s in spin]
        self._moment_ratio = float(moment_ratio)
        self._nv = 6 + num_arm_joints
        self._decays = (math.exp(-self._period / config.time_constant_up),
                        math.exp(-self._period / config.time_constant_down))
        self._commands = self.DeclareVectorInputPort(
            "rotor_thrust_commands", BasicVector(4))
        self._state = self.DeclareVectorInputPort(
            "uam_state", BasicVector(13 + 2 * num_arm_joints))
        self._wind = self.DeclareVectorInputPort("wind_velocity",
                                                 BasicVector(3))
        hover = speed_command([initial_thrust] * 4, config.motor_constant,
                              config.max_rotor_speed)
        # ω (4) [rad/s].
        self._speeds = self.DeclareDiscreteState(np.array(hover))
        # Until the first update: the hover thrust on the level body.
        wrench = np.zeros(self._nv)
        wrench[5] = 4.0 * initial_thrust
        self._wrench = self.DeclareDiscreteState(wrench)
        self.DeclareStateOutputPort("generalized_forces", self._wrench)
        self.DeclareVectorOutputPort(
            "rotor_speeds", 4, self._calc_speeds,
            prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort(
            "rotor_thrusts", 4, self._calc_thrusts,
            prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(
            self._period, 0.0, self._update)

    def _calc_speeds(self, context, output):
        output.SetFromVector(context.get_discrete_state(
            self._speeds).value())

    def _calc_thrusts(self, context, output):
        w = context.get_discrete_state(self._speeds).value()
        output.SetFromVector(self._rotors.motor_constant * w * w)

    def _update(self, context, discrete_state):
        r, d = self._rotors, self._drag
        x = context.get_discrete_state(self._speeds).value().tolist()
        # The command held since the last update.
        command = speed_command(self._commands.Eval(context).tolist(),
                                r.motor_constant, r.max_rotor_speed)
        speeds = (lag_step(x, command, *self._decays) if r.dynamics
                  else command)
        wrench, _ = rotor_wrench(
            self._state.Eval(context).tolist(), speeds, self._p_BR,
            self._spin,
            self._wind.Eval(context).tolist(),
            motor_constant=r.motor_constant,
            moment_ratio=self._moment_ratio,
            drag_coefficient=r.rotor_drag_coefficient,
            radius=r.rotor_radius, ground_effect=r.ground_effect,
            base_drag_area=d.base_drag_area, air_density=d.air_density,
            velocity_start=self._nv + 1)
        discrete_state.get_mutable_vector(self._speeds).SetFromVector(
            speeds)
        discrete_state.get_mutable_vector(self._wrench).SetFromVector(
            wrench + [0.0] * (self._nv - 6))


class ArmDrag(LeafSystem):
    """The quadratic drag of the arm links and the camera in the wind.

    .. pydrake_system::

        name: ArmDrag
        input_ports:
        - body_spatial_velocities
        - wind_velocity
        output_ports:
        - spatial_forces

    ``body_spatial_velocities``: the plant's; ``wind_velocity`` (3) [m/s]
    in W. ``spatial_forces``: for each body of ``link_indices``
    −½ ρ C_dA |v| v (:func:`quadratic_drag`) from its origin's velocity v
    relative to the air, at its origin, held over ``period`` (the drag
    changes with the gusts and the arm's motion, both slow next to it).
    """

    def __init__(self, drag, *, link_indices, period: float):
        super().__init__()
        self.set_name("arm_drag")
        self._drag = drag
        self._links = [int(i) for i in link_indices]
        self._velocities = self.DeclareAbstractInputPort(
            "body_spatial_velocities",
            AbstractValue.Make([SpatialVelocity()]))
        self._wind = self.DeclareVectorInputPort("wind_velocity",
                                                 BasicVector(3))
        self._zero = np.zeros(3)
        self._applied = [_Applied(i, self._zero, self._zero)
                         for i in self._links]
        self._forces = self.DeclareAbstractState(AbstractValue.Make(
            self._applied))
        self.DeclareStateOutputPort("spatial_forces", self._forces)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0,
                                                    self._update)

    def _update(self, context, state):
        d = self._drag
        velocities = self._velocities.Eval(context)
        v = np.array([velocities[i].translational() for i in self._links]
                     ) - self._wind.Eval(context)
        forces = quadratic_drag(v, d.arm_link_drag_area, d.air_density)
        for applied, f in zip(self._applied, forces):
            applied.F_Bq_W = SpatialForce(self._zero, f)
        state.get_mutable_abstract_state(self._forces).set_value(
            self._applied)


def _Applied(body_index: int, force_W, moment_W):
    """An ExternallyAppliedSpatialForce at the body's origin, in W."""
    applied = ExternallyAppliedSpatialForce()
    applied.body_index = BodyIndex(body_index)
    applied.p_BoBq_B = np.zeros(3)
    applied.F_Bq_W = SpatialForce(np.asarray(moment_W, dtype=float),
                                  np.asarray(force_W, dtype=float))
    return applied


@TemplateSystem.define("ContinuousMotorLag_", T_list=[float, AutoDiffXd])
def ContinuousMotorLag_(T):

    class Impl(LeafSystem_[T]):
        """The motors' speed lag in continuous time, for the
        linearization: ω̇ = (ω_c − ω)/τ with ω_c = √(f_c / k_f) and one τ
        (the linearization sits where speeding up and slowing down meet:
        it uses the mean of the two constants, see docs/design.md
        §9).

        .. pydrake_system::

            name: ContinuousMotorLag
            input_ports:
            - rotor_thrust_commands
            output_ports:
            - rotor_thrusts

        Continuous state ω (4) [rad/s], starting at ``initial_speeds``;
        ``rotor_thrusts`` (4) = k_f ω² [N] (no direct feedthrough).
        """

        def _construct(self, motor_constant: float, time_constant: float,
                       initial_speeds, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.set_name("ContinuousMotorLag")
            self._args = (motor_constant, time_constant, initial_speeds)
            self._k, self._tau = float(motor_constant), float(time_constant)
            self._command = self.DeclareVectorInputPort(
                "rotor_thrust_commands", BasicVector_[T](4))
            self.DeclareContinuousState(BasicVector_[T](
                np.asarray(initial_speeds, dtype=float)))
            self.DeclareVectorOutputPort(
                "rotor_thrusts", 4, self._calc,
                prerequisites_of_calc={self.xc_ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)

        def _calc(self, context, output):
            w = context.get_continuous_state_vector().CopyToVector()
            output.SetFromVector(self._k * w * w)

        def DoCalcTimeDerivatives(self, context, derivatives):
            w = context.get_continuous_state_vector().CopyToVector()
            f = self._command.Eval(context)
            target = np.array([sqrt(fi / self._k) for fi in f])
            derivatives.get_mutable_vector().SetFromVector(
                (target - w) / self._tau)

    return Impl


ContinuousMotorLag = ContinuousMotorLag_[None]
