"""Fault injection (simulation only, the scenario's ``faults`` section):
small discrete systems between a sensor and its reader, each scheduled in
simulated time and seeded from the scenario seed, that spoil what the
controller half sees. The controller half is not told: it judges what it
reads (docs/faults.md).

- :class:`FeatureFaults`: on the feature path, after any feature source
  (ground truth or detector): frame drops and freezes (the previous frame
  delivered again), hidden markers, a false detection;
- :class:`OdometryGap`: the position odometry held at its last value;
- :class:`AttitudeSpikes`: outliers on the attitude reading.

The draws of frame k of a fault are ``default_rng([seed, FAULT_SEED,
code, k])``: a function of the seed and k alone.
"""

import math

import numpy as np
from pydrake.systems.framework import BasicVector

from uam_drake.leaf_system import LeafSystem
from uam_drake.sensors.config import (
    FaultActive, FaultConfig, FaultOn, FalseDetectionFault)
from uam_drake.vision.upnp import UsableSubsets

# Added to the draws' seed so they never repeat another stream's.
FAULT_SEED = 7919
_DROP, _SPIKE, _FALSE = 1, 2, 3


def _rng(seed: int, code: int, k: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), FAULT_SEED, code, int(k)])


def unit_vector(rng: np.random.Generator, size: int) -> np.ndarray:
    """A direction drawn uniformly on the unit sphere of ``size``."""
    v = rng.standard_normal(size)
    return v / np.linalg.norm(v)


def false_detection_pixels(uv, visible, points, fault: FalseDetectionFault,
                           width: int, height: int, seed: int):
    """The features (uv (N, 2), visible (N,) bool; copies) with the rig
    marker whose point rows are ``points`` detected wrongly: "shift" moves
    each of its seen corners by ``fault.pixels`` along one seeded direction
    (a corner pushed out of the image is lost); "phantom" reports it, seen,
    as an axis-aligned square of side ``fault.pixels`` centred on a seeded
    spot of the image (corners in OpenCV's order: top-left, top-right,
    bottom-right, bottom-left)."""
    uv = np.array(uv, dtype=float)
    visible = np.array(visible, dtype=bool)
    rng = _rng(seed, _FALSE, 0)
    if fault.kind == "shift":
        shift = fault.pixels * unit_vector(rng, 2)
        rows = points[visible[points]]
        uv[rows] += shift
        inside = ((uv[rows] >= 0.0)
                  & (uv[rows] <= (width - 1, height - 1))).all(axis=1)
        visible[rows[~inside]] = False
        uv[rows[~inside]] = 0.0
        return uv, visible
    half = 0.5 * fault.pixels
    margin = np.minimum(half, 0.5 * np.array([width - 1, height - 1]))
    centre = rng.uniform(margin, np.array([width - 1, height - 1]) - margin)
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    uv[points] = np.clip(centre + square[:len(points)], 0.0,
                         (width - 1, height - 1))
    visible[points] = True
    return uv, visible


class FeatureFaults(LeafSystem):
    """The feature-path faults of a :class:`FaultConfig` on ``features``,
    ``visibility`` and ``features_valid``.

    .. pydrake_system::

        name: FeatureFaults
        input_ports:
        - features
        - visibility
        - features_valid
        output_ports:
        - features
        - visibility
        - features_valid

    Ports as a feature source's (2N pixels, N visibility flags, 1 validity
    flag). Discrete, periodic at ``period`` with ``offset`` (just after the
    source's update, before the estimator's); the outputs are its state.
    At frame k (t = k period + offset): a dropped frame (probability
    ``frame_drops.rate`` in its window) and every frame of the freeze keep
    the previous output, the same frame delivered again; otherwise the
    input is taken, the hidden markers' points made unseen and the false
    detection applied, and the validity is the input's and the test of a
    usable point set (at least 6 seen, not collinear) on what is left.

    Args:
        p_T: (N, 3) the points of the features in T [m].
        config: the faults.
        marker_points: {marker id: row indices of its corners in p_T}
            (the rig's; None when the features are not the rig's).
        width, height: the image size [px].
    """

    def __init__(self, p_T, config: FaultConfig, *, marker_points,
                 width: int, height: int, period: float, offset: float,
                 seed: int):
        super().__init__()
        self.set_name("FeatureFaults")
        p_T = np.asarray(p_T, dtype=float).reshape(-1, 3)
        n = len(p_T)
        self._config = config
        self._usable = UsableSubsets(p_T)
        self._period, self._offset = float(period), float(offset)
        self._seed = int(seed)
        self._size = (int(width), int(height))
        self._hidden = np.zeros(n, dtype=bool)
        self._false_points = None
        if FaultOn(config.hidden_markers):
            for marker in config.hidden_markers.ids:
                self._hidden[marker_points[marker]] = True
        if FaultOn(config.false_detection):
            self._false_points = np.asarray(
                marker_points[config.false_detection.marker_id])
        self._inputs = {}
        self._index = {}
        for name, size in (("features", 2 * n), ("visibility", n),
                           ("features_valid", 1)):
            self._inputs[name] = self.DeclareVectorInputPort(
                name, BasicVector(size))
            self._index[name] = self.DeclareDiscreteState(size)
            self.DeclareStateOutputPort(name, self._index[name])
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, self._offset,
                                                self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    def repeats(self, t: float) -> bool:
        """Whether the frame at time ``t`` is the previous one again (the
        freeze, or a drop drawn for that frame)."""
        c = self._config
        if FaultActive(c.frame_freeze, t):
            return True
        if FaultActive(c.frame_drops, t):
            k = int(round((t - self._offset) / self._period))
            return bool(_rng(self._seed, _DROP, k).random()
                        < c.frame_drops.rate)
        return False

    def _update(self, context, state):
        t = context.get_time()
        if self.repeats(t):
            return
        c = self._config
        uv = self._inputs["features"].Eval(context).reshape(-1, 2).copy()
        visible = self._inputs["visibility"].Eval(context) > 0.5
        valid = self._inputs["features_valid"].Eval(context)[0] > 0.5
        if FaultActive(c.hidden_markers, t):
            visible = visible & ~self._hidden
            uv[self._hidden] = 0.0
        if self._false_points is not None and FaultActive(c.false_detection,
                                                          t):
            uv, visible = false_detection_pixels(
                uv, visible, self._false_points, c.false_detection,
                *self._size, self._seed)
        valid = valid and self._usable(visible)
        for name, value in (("features", uv.reshape(-1)),
                            ("visibility", visible.astype(float)),
                            ("features_valid", [float(valid)])):
            state.get_mutable_vector(self._index[name]).SetFromVector(value)


class OdometryGap(LeafSystem):
    """The position odometry silent in [start, start + duration): its last
    value is held.

    .. pydrake_system::

        name: OdometryGap
        input_ports:
        - base_position
        output_ports:
        - base_position

    ``base_position`` (3) p_WB [m]. Outside the gap the output is the
    input (direct feedthrough); in it, the input sampled at the last tick
    (period ``period``) before the gap began.
    """

    def __init__(self, start: float, duration: float, *, period: float,
                 initial_position):
        super().__init__()
        self.set_name("OdometryGap")
        self._start, self._end = float(start), float(start) + float(duration)
        self._input = self.DeclareVectorInputPort("base_position",
                                                  BasicVector(3))
        self._held = self.DeclareDiscreteState(
            np.asarray(initial_position, dtype=float))
        self.DeclareVectorOutputPort("base_position", 3, self._calc)
        self.DeclarePeriodicDiscreteUpdateEvent(float(period), 0.0,
                                                self._sample)

    def silent(self, t: float) -> bool:
        return self._start <= t < self._end

    def _sample(self, context, state):
        if not self.silent(context.get_time()):
            state.get_mutable_vector(self._held).SetFromVector(
                self._input.Eval(context))

    def _calc(self, context, output):
        if self.silent(context.get_time()):
            output.SetFromVector(context.get_discrete_state(
                self._held).value())
        else:
            output.SetFromVector(self._input.Eval(context))


def wrap_angles(angles) -> np.ndarray:
    """Angles [rad] wrapped into [-π, π)."""
    return (np.asarray(angles, dtype=float) + math.pi) % (2 * math.pi) \
        - math.pi


class AttitudeSpikes(LeafSystem):
    """Outliers on the attitude reading.

    .. pydrake_system::

        name: AttitudeSpikes
        input_ports:
        - base_attitude
        output_ports:
        - base_attitude

    ``base_attitude`` (3) roll, pitch, yaw [rad]. At each tick (period
    ``period``, the camera's) in the fault's window a spike is drawn with
    probability ``rate``: ``magnitude`` times a seeded unit vector, added
    to the reading until the next tick (every read of that camera frame
    sees it), roll and yaw wrapped into [-π, π). Direct feedthrough plus
    the spike held in the state.
    """

    def __init__(self, fault, *, period: float, seed: int):
        super().__init__()
        self.set_name("AttitudeSpikes")
        self._fault = fault
        self._period = float(period)
        self._seed = int(seed)
        self._input = self.DeclareVectorInputPort("base_attitude",
                                                  BasicVector(3))
        self._spike = self.DeclareDiscreteState(3)
        self.DeclareVectorOutputPort(
            "base_attitude", 3, self._calc,
            prerequisites_of_calc={
                self.input_port_ticket(self._input.get_index()),
                self.discrete_state_ticket(self._spike)})
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0,
                                                self._draw)

    def spike(self, t: float) -> np.ndarray:
        """The spike of the frame at ``t`` (zeros for none)."""
        if not FaultActive(self._fault, t):
            return np.zeros(3)
        k = int(round(t / self._period))
        rng = _rng(self._seed, _SPIKE, k)
        if rng.random() >= self._fault.rate:
            return np.zeros(3)
        return self._fault.magnitude * unit_vector(rng, 3)

    def _draw(self, context, state):
        state.get_mutable_vector(self._spike).SetFromVector(
            self.spike(context.get_time()))

    def _calc(self, context, output):
        spike = context.get_discrete_state(self._spike).value()
        rpy = self._input.Eval(context)
        if not spike.any():
            output.SetFromVector(rpy)
            return
        rpy = rpy + spike
        rpy[[0, 2]] = wrap_angles(rpy[[0, 2]])
        output.SetFromVector(rpy)
