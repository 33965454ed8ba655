"""The camera frames of a run, tapped off the diagram for the recording."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.sensors import ImageRgba8U

from uam_drake.leaf_system import LeafSystem


class FrameTap(LeafSystem):
    """Hands each camera frame to ``sink(t, rgba)`` (a copy, (H, W, 4)
    uint8) every ``period`` [s] at ``offset`` [s].

    .. pydrake_system::

        name: FrameTap
        input_ports:
        - rgb_image

    Input ``rgb_image`` (ImageRgba8U). The tap is a periodic discrete
    update (its state counts the frames) rather than a publish: Drake
    evaluates every discrete update of a time against the context before
    any of them is applied, so with the detector's period and offset the
    tap reads the very image the detector reads (the render's cache entry,
    not a second render), where a publish would see the state after the
    updates (a moved free camera). ``sink`` must return quickly: it runs
    on the simulator's thread (:class:`~uam_drake.recording.recorder.
    McapRecorder` queues the work)."""

    def __init__(self, sink, *, width: int, height: int, period: float,
                 offset: float = 0.0):
        super().__init__()
        self.set_name("frame_tap")
        self._sink = sink
        self._image = self.DeclareAbstractInputPort(
            "rgb_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._count = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)

    def _update(self, context, discrete_state):
        image = self._image.Eval(context)
        self._sink(context.get_time(), np.array(image.data, copy=True))
        count = context.get_discrete_state(self._count).GetAtIndex(0)
        discrete_state.get_mutable_vector(self._count).SetAtIndex(
            0, count + 1.0)
