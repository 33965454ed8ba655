"""The attitude plausibility gate: an attitude reading that the gyro
cannot explain is an outlier (a vehicle's attitude cannot jump), and the
gyro's prediction stands in for it (docs/faults.md). The same comparison of
the attitude readings with the gyro estimates the gyro's constant bias,
which the gate removes from the body rate it passes on. The math is
:func:`predicted_attitude`, :func:`gate_attitude` and
:func:`gyro_bias_step`; :class:`AttitudeGate` moves the data."""

import math

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.systems.framework import BasicVector

from uam_drake.leaf_system import LeafSystem


def angle_difference(a, b) -> np.ndarray:
    """a − b for angles [rad], wrapped into [-π, π)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return (d + math.pi) % (2.0 * math.pi) - math.pi


def predicted_attitude(rpy, w_B, dt: float) -> np.ndarray:
    """Roll-pitch-yaw [rad] ``dt`` [s] after ``rpy`` turning at the body
    rate ``w_B`` (the gyro, ω of B in B [rad/s]): one Euler step of the
    roll-pitch-yaw rates (Drake's
    ``RollPitchYaw.CalcRpyDtFromAngularVelocityInChild``); ``rpy`` itself
    at gimbal lock, where the rates are undefined."""
    rpy = np.asarray(rpy, dtype=float)
    try:
        rates = RollPitchYaw(rpy).CalcRpyDtFromAngularVelocityInChild(
            np.asarray(w_B, dtype=float))
    except RuntimeError:
        return rpy.copy()
    return rpy + dt * np.asarray(rates)


def gate_attitude(reading, predicted, rejections: int, tolerance: float,
                  resync_frames: int):
    """(the attitude to use, whether the reading was taken): the reading
    when every angle is within ``tolerance`` [rad] of the prediction, or
    after ``resync_frames`` consecutive rejections (``rejections`` so far;
    a prediction left alone drifts), else the prediction. A non-finite
    reading is never taken."""
    reading = np.asarray(reading, dtype=float)
    if not np.isfinite(reading).all():
        return np.asarray(predicted, dtype=float), False
    close = np.abs(angle_difference(reading, predicted)).max() <= tolerance
    if close or rejections >= resync_frames:
        return reading, True
    return np.asarray(predicted, dtype=float), False


def gyro_bias_step(bias, reading, predicted, dt: float,
                   time_constant: float) -> np.ndarray:
    """The gyro bias estimate [rad/s] (ω of B in B) after an accepted
    attitude ``reading`` [rad] that the gyro less ``bias`` predicted as
    ``predicted`` ``dt`` [s] after the last one: the difference, as a body
    rate, is how far the corrected gyro is off, and the estimate moves by
    dt / ``time_constant`` of it (a first-order filter of the gyro less the
    attitude's own rate). The attitude reading's constant offset cancels in
    the difference; a constant gyro bias b is then followed as
    b (1 − (1 − dt/τ)^k) over k readings."""
    bias = np.asarray(bias, dtype=float)
    if not dt > 0.0:
        return bias.copy()
    miss = angle_difference(reading, predicted) / dt
    w_miss = np.asarray(RollPitchYaw(np.asarray(reading, dtype=float))
                        .CalcAngularVelocityInChildFromRpyDt(miss))
    return bias - min(dt / time_constant, 1.0) * w_miss


class AttitudeGate(LeafSystem):
    """The station's attitude reading with its outliers replaced by the
    gyro's prediction.

    .. pydrake_system::

        name: AttitudeGate
        input_ports:
        - base_attitude
        - base_angular_velocity
        output_ports:
        - base_attitude
        - base_angular_velocity
        - gyro_bias

    Inputs: the station's ``base_attitude`` (3: roll, pitch, yaw [rad])
    and ``base_angular_velocity`` (3: the gyro, ω of B in B [rad/s]).
    Outputs: ``base_attitude`` (3): the reading when it agrees with the
    prediction from the last used attitude (:func:`gate_attitude`), the
    prediction otherwise; ``base_angular_velocity`` (3): the gyro less the
    bias estimate; ``gyro_bias`` (3): the estimate [rad/s]
    (:func:`gyro_bias_step`, from zero, on the readings within
    ``tolerance`` of their prediction only: neither a spike nor the jump
    of a resync is a rate). All direct feedthrough, so an accepted reading
    passes unchanged whenever it is read. The prediction turns at the
    corrected gyro's mean of its reading then and now (the trapezoid rule:
    the rate at one end alone misses half the change of rate over the
    frame, which would read as a bias while the vehicle turns). The state
    (the last used attitude, its time, the consecutive rejections, the
    bias, the gyro's reading then) is updated at ``period`` [s] with
    ``offset`` (before its readers' updates in the same frame); before the
    first update the reading passes.

    Why the bias: the controller cancels the base's roll and pitch rates
    from the servo's camera twist (the J̄_S ϖ of Eq. 15); a constant gyro
    bias there is a rotation that never happens, which the servo then
    balances with a constant image error (−Λ_S σ_S = J̄_S b), short of the
    goal. An autopilot removes its estimator's bias from the rates it
    publishes (PX4: src/modules/sensors/vehicle_angular_velocity/
    VehicleAngularVelocity.cpp, SensorBiasUpdate); the gate does it for a
    station that does not.
    """

    def __init__(self, *, tolerance: float, resync_frames: int,
                 period: float, offset: float = 0.0,
                 bias_time_constant: float = math.inf):
        super().__init__()
        self.set_name("AttitudeGate")
        self._tolerance = float(tolerance)
        self._resync = int(resync_frames)
        self._tau = float(bias_time_constant)
        self._attitude = self.DeclareVectorInputPort("base_attitude",
                                                     BasicVector(3))
        self._gyro = self.DeclareVectorInputPort("base_angular_velocity",
                                                 BasicVector(3))
        # [rpy (3), time [s], rejections, 1 once updated, gyro bias (3),
        # the gyro's reading then (3)]
        self._index = self.DeclareDiscreteState(np.zeros(12))
        self.DeclareVectorOutputPort(
            "base_attitude", 3,
            lambda context, output: output.SetFromVector(
                self._gated(context)[0]))
        self.DeclareVectorOutputPort(
            "base_angular_velocity", 3,
            lambda context, output: output.SetFromVector(
                self._corrected(context)))
        self.DeclareVectorOutputPort(
            "gyro_bias", 3,
            lambda context, output: output.SetFromVector(
                context.get_discrete_state(self._index).value()[6:9]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    def _corrected(self, context) -> np.ndarray:
        bias = context.get_discrete_state(self._index).value()[6:9]
        return np.asarray(self._gyro.Eval(context), dtype=float) - bias

    def _gated(self, context):
        """(the attitude to use, whether the reading was taken, the
        prediction or None before the first update)."""
        x = context.get_discrete_state(self._index).value()
        reading = np.asarray(self._attitude.Eval(context), dtype=float)
        if x[5] < 0.5:
            return reading, True, None
        rate = 0.5 * (x[9:12] + self._gyro.Eval(context)) - x[6:9]
        predicted = predicted_attitude(x[:3], rate, context.get_time() - x[3])
        return (*gate_attitude(reading, predicted, int(round(x[4])),
                               self._tolerance, self._resync), predicted)

    def _update(self, context, state):
        x = context.get_discrete_state(self._index).value()
        attitude, taken, predicted = self._gated(context)
        rejections = 0.0 if taken else x[4] + 1.0
        bias = x[6:9]
        if taken and predicted is not None and np.abs(angle_difference(
                attitude, predicted)).max() <= self._tolerance:
            bias = gyro_bias_step(bias, attitude, predicted,
                                  context.get_time() - x[3], self._tau)
        state.get_mutable_vector(self._index).SetFromVector(np.concatenate(
            (attitude, [context.get_time(), rejections, 1.0], bias,
             self._gyro.Eval(context))))
