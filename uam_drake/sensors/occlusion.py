"""A fault injection: the target is hidden (no feature seen) in a time
window, as when something passes in front of the camera."""

import numpy as np
from pydrake.systems.framework import BasicVector

from uam_drake.leaf_system import LeafSystem


class FeatureOcclusion(LeafSystem):
    """Passes ``features``, ``visibility`` and ``features_valid`` through,
    except in [start, start + duration) where nothing is visible and the
    features are invalid.

    .. pydrake_system::

        name: FeatureOcclusion
        input_ports:
        - features
        - visibility
        - features_valid
        output_ports:
        - features
        - visibility
        - features_valid
    """

    def __init__(self, num_points: int, start: float, duration: float):
        super().__init__()
        self.set_name("FeatureOcclusion")
        self._start, self._end = start, start + duration
        self._inputs = {}
        for name, size in (("features", 2 * num_points),
                           ("visibility", num_points), ("features_valid", 1)):
            self._inputs[name] = self.DeclareVectorInputPort(
                name, BasicVector(size))
            self.DeclareVectorOutputPort(name, size, self._make_calc(name))

    def occluded(self, t: float) -> bool:
        return self._start <= t < self._end

    def _make_calc(self, name):
        def calc(context, output):
            value = self._inputs[name].Eval(context)
            if name != "features" and self.occluded(context.get_time()):
                value = np.zeros_like(value)
            output.SetFromVector(value)
        return calc
