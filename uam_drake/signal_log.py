"""Many vector signals logged by one Drake logger.

A simulation that logs each of its signals with its own ``VectorLogSink``
pays for every one of them at every simulator step (each is a system with
a periodic event to schedule), even though they all sample at the same
period. :class:`SignalLog` sends the signals through one ``Multiplexer``
into one ``VectorLogSink``: the same samples at the same times, for one
logger's cost.
"""

import numpy as np
from pydrake.systems.primitives import LogVectorOutput, Multiplexer


class SignalLog:
    """Logs the vector output ports ``ports`` ({name: OutputPort}) of a
    diagram being built with ``builder`` every ``period`` seconds (a
    ``Multiplexer`` and a ``VectorLogSink`` added to ``builder``).

    :meth:`Read` gives what one logger per port would have recorded."""

    def __init__(self, builder, ports: dict, period: float):
        if not ports:
            raise ValueError("SignalLog needs at least one port")
        names = list(ports)
        sizes = [ports[name].size() for name in names]
        if min(sizes) < 1:
            empty = [name for name, size in zip(names, sizes) if size < 1]
            raise ValueError(f"SignalLog: ports of size 0 cannot be "
                             f"logged: {empty}")
        mux = builder.AddSystem(Multiplexer(sizes))
        mux.set_name("signal_log_inputs")
        for i, name in enumerate(names):
            builder.Connect(ports[name], mux.get_input_port(i))
        self._logger = LogVectorOutput(mux.get_output_port(), builder,
                                       period)
        self._logger.set_name("signal_log")
        ends = np.cumsum(sizes).tolist()
        self._slices = {name: slice(end - size, end) for name, size, end
                        in zip(names, sizes, ends)}

    def names(self) -> list:
        return list(self._slices)

    def Read(self, context) -> tuple:
        """(sample times (N,), {name: samples (N × size)}) from the root
        ``context`` of the built diagram."""
        log = self._logger.FindLog(context)
        data = log.data()
        return log.sample_times(), {
            name: data[rows].T for name, rows in self._slices.items()}
