"""The arm joint servos: velocity commands integrated under velocity,
acceleration and position bounds into a desired joint state, tracked by a
joint PD at the plant step built from Drake's C++ primitives.

The PD is explicit (MatrixGain/Adder/Saturation on the plant state) rather
than MultibodyPlant's implicit PD-controlled actuators: those make every
plant step a SAP solve (about 3× the plant's step time when measured),
while the explicit PD is stable at the default plant step for the default
gains and the servos' reflected inertia.
"""

import math

import numpy as np
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    Adder, Integrator, MatrixGain, Multiplexer, Saturation)

from uam_drake.leaf_system import LeafSystem
from uam_drake.plant.config import ArmServoConfig


def bounded_velocity_step(q, v, v_command, lower, upper, max_velocity,
                          max_acceleration, dt):
    """One step of the bounded integrator, per joint.

    The target velocity is the command clipped to ±max_velocity and, near a
    limit, to the largest velocity that can still stop at it under the
    acceleration bound; the velocity moves toward it by at most a·dt; the
    position
    integrates and is held at a limit it reaches (then braked to zero).
    A non-finite command counts as zero. Plain floats in lists (it runs at
    up to 1 kHz, where numpy's per-call cost on 6-vectors dominates).
    Returns (q, v) as lists.
    """
    a_dt = max_acceleration * dt
    # Braking in discrete time: from v = n a dt, the steps n a dt, …, a dt
    # cover a dt² n (n + 1) / 2, so the largest velocity that still stops
    # within d is n a dt with n = ⌊(√(1 + 8 d / (a dt²)) − 1) / 2⌋
    # (≈ √(2 a d) for d ≫ a dt²).
    k = 8.0 / (a_dt * dt)
    two_a = 2.0 * max_acceleration
    # (min/max written as conditionals: the same values, fewer calls.)
    q_out, v_out = [], []
    for qi, vi, ci, lo, hi in zip(q, v, v_command, lower, upper):
        target = ci if math.isfinite(ci) else 0.0
        target = max_velocity if max_velocity < target else (
            -max_velocity if -max_velocity > target else target)
        # stop(d) ≥ √(2 a d) − 1.5 a dt: skip it when far from the limit.
        if target > 0.0 and (target + 1.5 * a_dt) ** 2 > two_a * (hi - qi):
            target = min(target, _stop(hi - qi, a_dt, k))
        elif target < 0.0 and (target - 1.5 * a_dt) ** 2 > two_a * (qi - lo):
            target = max(target, -_stop(qi - lo, a_dt, k))
        incoming = vi
        dv = target - vi
        vi = vi + (a_dt if a_dt < dv else (-a_dt if -a_dt > dv else dv))
        qi = qi + vi * dt
        if qi < lo or qi > hi:
            # At the limit (reached, or passed by rounding): hold there; the
            # velocity stops now if that respects the acceleration bound,
            # else on the next step (the braking ladder leaves ≤ a·dt).
            qi = lo if qi < lo else hi
            if abs(incoming) <= a_dt:
                vi = 0.0
        q_out.append(qi)
        v_out.append(vi)
    return q_out, v_out


def _stop(d, a_dt, k):
    """The braking ladder's largest velocity that stops within ``d``."""
    return a_dt * math.floor(
        0.5 * (math.sqrt(1.0 + k * max(d, 0.0)) - 1.0) + 1e-6)


class ArmServo(LeafSystem):
    """Bounded integration of the arm velocity command.

    .. pydrake_system::

        name: ArmServo
        input_ports:
        - arm_velocity_command
        output_ports:
        - desired_state

    ``arm_velocity_command`` (m) [rad/s]; ``desired_state`` (2m): the
    reference [q_d; v_d] for the plant's PD-controlled joint actuators, a
    zero-order hold of the discrete state updated every ``period``.
    """

    def __init__(self, config: ArmServoConfig, *, lower, upper, initial,
                 period: float):
        super().__init__()
        self.set_name("ArmServo")
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        m = lower.size
        initial = np.clip(np.asarray(initial, dtype=float), lower, upper)
        self._lower, self._upper = lower.tolist(), upper.tolist()
        self._config = config
        self._period = period
        self._m = m
        self._command = self.DeclareVectorInputPort("arm_velocity_command",
                                                    BasicVector(m))
        self._state = self.DeclareDiscreteState(
            np.concatenate((initial, np.zeros(m))))
        self.DeclareStateOutputPort("desired_state", self._state)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=period, offset_sec=0.0, update=self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    def get_arm_velocity_command_input_port(self):
        return self._command

    def _update(self, context, discrete_state):
        # ``discrete_state`` comes in holding the current values: read it
        # and write through its array (the fewest calls into Drake).
        x = discrete_state.get_value(self._state).tolist()
        m = self._m
        c = self._config
        q, v = bounded_velocity_step(
            x[:m], x[m:], self._command.Eval(context).tolist(), self._lower,
            self._upper, c.max_velocity, c.max_acceleration, self._period)
        discrete_state.get_mutable_value(self._state)[:] = q + v


class JointPd(Diagram):
    """u = sat(K_p (q_d − q) + K_d (v_d − v)) from C++ primitives.

    .. pydrake_system::

        name: JointPd
        input_ports:
        - desired_state
        - model_state
        output_ports:
        - actuation

    ``desired_state`` (2m): [q_d; v_d]; ``model_state``: the model
    instance's full state, of which the joint positions are entries
    ``position_start``…+m and the velocities ``velocity_start``…+m;
    ``actuation`` (m): joint torques [N m], saturated at ``effort_limits``.
    """

    def __init__(self, kp: float, kd: float, *, num_joints: int,
                 state_size: int, position_start: int, velocity_start: int,
                 effort_limits):
        super().__init__()
        m = num_joints
        K = np.hstack((kp * np.eye(m), kd * np.eye(m)))
        S = np.zeros((2 * m, state_size))
        S[:m, position_start:position_start + m] = np.eye(m)
        S[m:, velocity_start:velocity_start + m] = np.eye(m)
        builder = DiagramBuilder()
        desired = builder.AddSystem(MatrixGain(K))
        measured = builder.AddSystem(MatrixGain(-K @ S))
        total = builder.AddSystem(Adder(2, m))
        limits = np.asarray(effort_limits, dtype=float)
        saturation = builder.AddSystem(Saturation(-limits, limits))
        builder.Connect(desired.get_output_port(), total.get_input_port(0))
        builder.Connect(measured.get_output_port(), total.get_input_port(1))
        builder.Connect(total.get_output_port(), saturation.get_input_port())
        builder.ExportInput(desired.get_input_port(), "desired_state")
        builder.ExportInput(measured.get_input_port(), "model_state")
        builder.ExportOutput(saturation.get_output_port(), "actuation")
        builder.BuildInto(self)
        self.set_name("JointPd")


def AddContinuousArmServo(builder, config: ArmServoConfig, num_joints: int):
    """The arm servos in continuous time (the continuous station's): the
    velocity command clipped to ±max_velocity and integrated
    (``Saturation`` → ``Integrator``, named "arm_reference") into the
    reference [q_d; v_d] for the JointPd; the sampling, the acceleration
    bound and the joint-limit braking of :func:`bounded_velocity_step` are
    left out (inactive near the servo goal). Returns (the command input
    port, the integrator, the desired-state output port)."""
    m = num_joints
    clip = builder.AddSystem(Saturation(np.full(m, -config.max_velocity),
                                        np.full(m, config.max_velocity)))
    integrator = builder.AddSystem(Integrator(m))
    integrator.set_name("arm_reference")
    builder.Connect(clip.get_output_port(), integrator.get_input_port())
    reference = builder.AddSystem(Multiplexer([m, m]))
    builder.Connect(integrator.get_output_port(), reference.get_input_port(0))
    builder.Connect(clip.get_output_port(), reference.get_input_port(1))
    return clip.get_input_port(), integrator, reference.get_output_port()
