"""The attitude plausibility gate: an attitude reading that the gyro
cannot explain is an outlier (a vehicle's attitude cannot jump), and the
gyro's prediction stands in for it (docs/faults.md). The math is
:func:`predicted_attitude` and :func:`gate_attitude`; :class:`AttitudeGate`
moves the data."""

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

    Inputs: the station's ``base_attitude`` (3: roll, pitch, yaw [rad])
    and ``base_angular_velocity`` (3: the gyro, ω of B in B [rad/s]).
    Output ``base_attitude`` (3): the reading when it agrees with the
    prediction from the last used attitude (:func:`gate_attitude`), the
    prediction otherwise; direct feedthrough, so an accepted reading passes
    unchanged whenever it is read. The state (the last used attitude, its
    time, the consecutive rejections) is updated at ``period`` [s] with
    ``offset`` (before its readers' updates in the same frame); before the
    first update the reading passes.
    """

    def __init__(self, *, tolerance: float, resync_frames: int,
                 period: float, offset: float = 0.0):
        super().__init__()
        self.set_name("AttitudeGate")
        self._tolerance = float(tolerance)
        self._resync = int(resync_frames)
        self._attitude = self.DeclareVectorInputPort("base_attitude",
                                                     BasicVector(3))
        self._gyro = self.DeclareVectorInputPort("base_angular_velocity",
                                                 BasicVector(3))
        # [rpy (3), time [s], rejections, 1 once updated]
        self._index = self.DeclareDiscreteState(np.zeros(6))
        self.DeclareVectorOutputPort(
            "base_attitude", 3,
            lambda context, output: output.SetFromVector(
                self._gated(context)[0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    def _gated(self, context):
        x = context.get_discrete_state(self._index).value()
        reading = self._attitude.Eval(context)
        if x[5] < 0.5:
            return np.asarray(reading, dtype=float), True
        predicted = predicted_attitude(x[:3], self._gyro.Eval(context),
                                       context.get_time() - x[3])
        return gate_attitude(reading, predicted, int(round(x[4])),
                             self._tolerance, self._resync)

    def _update(self, context, state):
        x = context.get_discrete_state(self._index).value()
        attitude, taken = self._gated(context)
        rejections = 0.0 if taken else x[4] + 1.0
        state.get_mutable_vector(self._index).SetFromVector(np.concatenate(
            (attitude, [context.get_time(), rejections, 1.0])))
