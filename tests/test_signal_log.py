"""SignalLog: many ports through one logger record what one logger per
port records."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource, LogVectorOutput, Sine)

from uam_drake.signal_log import SignalLog


def test_one_logger_records_what_one_logger_per_port_records():
    builder = DiagramBuilder()
    wave = builder.AddSystem(Sine(np.array([1.0, 2.0, 3.0]),
                                  np.array([1.0, 3.0, 7.0]),
                                  np.array([0.0, 0.5, 1.0])))
    constant = builder.AddSystem(ConstantVectorSource(np.array([4.0])))
    ports = {"wave": wave.get_output_port(0),
             "constant": constant.get_output_port()}
    log = SignalLog(builder, ports, 0.05)
    separate = {name: LogVectorOutput(port, builder, 0.05)
                for name, port in ports.items()}
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(1.0)
    context = simulator.get_context()
    time, logs = log.Read(context)
    assert log.names() == ["wave", "constant"]
    np.testing.assert_array_equal(
        time, separate["wave"].FindLog(context).sample_times())
    assert len(time) == 21
    for name, logger in separate.items():
        np.testing.assert_array_equal(logs[name],
                                      logger.FindLog(context).data().T)
    # Hand-computed: sample k of the wave at t = 0.05 k.
    t = 0.05 * np.arange(21)
    np.testing.assert_allclose(
        logs["wave"], np.array([1.0, 2.0, 3.0]) * np.sin(
            np.outer(t, [1.0, 3.0, 7.0]) + [0.0, 0.5, 1.0]), atol=1e-12)
    assert logs["constant"].shape == (21, 1)


def test_no_ports_or_empty_ports_are_refused():
    builder = DiagramBuilder()
    with pytest.raises(ValueError, match="at least one port"):
        SignalLog(builder, {}, 0.05)
    empty = builder.AddSystem(ConstantVectorSource(np.zeros(0)))
    with pytest.raises(ValueError, match="size 0.*empty"):
        SignalLog(builder, {"empty": empty.get_output_port()}, 0.05)
