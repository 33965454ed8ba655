"""Speed of the hardware path's loops on this machine (what the tests no
longer assert): a round of 6-servo sync reads against the SITL's Dynamixel
emulator (a 100 Hz arm bus needs it well under 10 ms), the arm bus's
achieved cycle rate, and the real-time loop's pacing (real-time rate and
period jitter of a 20 Hz Drake loop). Writes JSON with the load average
and CPU count it ran under.

    python analysis/benchmark_hardware.py [--out out/benchmark_hardware.json]
        [--reads 500] [--seconds 3]
"""

import argparse
import time
from pathlib import Path

import numpy as np
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, PacketHandler, PortHandler
from pydrake.systems.analysis import Simulator

from uam_drake.analysis.machine import MachineInfo, Remeasure
from uam_drake.deploy.deploy import RealtimeLoop, TimingSummary
from uam_drake.hardware import dynamixel_table as dt
from uam_drake.hardware.arm_bus import DynamixelArmBus
from uam_drake.leaf_system import LeafSystem
from uam_drake.sitl.dynamixel_server import DynamixelBusServer
from uam_drake.logfile import JsonText

try:
    from uam_drake.hardware.config import ArmBusConfig
except ImportError:
    from uam_drake.hardware.config import ArmBusConfig

IDS = [1, 2, 3, 4, 5, 6]
LOWER = np.array([-2.0, -1.0, -2.5, -2.0, -2.0, -3.0])
UPPER = np.array([2.0, 2.356, 2.5, 2.0, 2.0, 3.0])


def _stats_ms(seconds) -> dict:
    ms = 1e3 * np.asarray(seconds, float)
    return dict(mean=float(ms.mean()), p50=float(np.percentile(ms, 50)),
                p95=float(np.percentile(ms, 95)), max=float(ms.max()))


def SyncReads(rounds: int) -> dict:
    """Wall time of one sync read of all six servos."""
    server = DynamixelBusServer(IDS).start()
    port = PortHandler(server.device_path)
    try:
        assert port.openPort() and port.setBaudRate(1000000)
        reader = GroupSyncRead(port, PacketHandler(dt.PROTOCOL_VERSION),
                               dt.ADDR_PRESENT_VELOCITY, 8)
        for i in IDS:
            reader.addParam(i)
        times = []
        for _ in range(rounds):
            start = time.perf_counter()
            assert reader.txRxPacket() == COMM_SUCCESS
            times.append(time.perf_counter() - start)
    finally:
        port.closePort()
        server.stop()
    return dict(rounds=rounds, servos=len(IDS), read_ms=_stats_ms(times))


def ArmBusRate(seconds: float) -> dict:
    """The arm bus thread's cycle rate (100 Hz asked) while commanded."""
    server = DynamixelBusServer(IDS, kinematic=True).start()
    bus = DynamixelArmBus(ArmBusConfig(device=server.device_path), LOWER,
                          UPPER, max_velocity=1.0, horizon=0.1)
    bus.start()
    rates = []
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            bus.command(np.zeros(6))
            time.sleep(0.05)
            rates.append(bus.latest().rate)
    finally:
        bus.stop()
        server.stop()
    rates = np.array(rates[len(rates) // 3:])      # past the first second
    return dict(asked_hz=1.0 / bus.period, seconds=seconds,
                rate_hz_mean=float(rates.mean()),
                rate_hz_min=float(rates.min()))


class _Ticker(LeafSystem):
    def __init__(self, period):
        super().__init__()
        self.times = []
        self.DeclarePeriodicPublishEvent(period, 0.0, self._tick)

    def _tick(self, context):
        self.times.append(time.monotonic())


def RealtimePacing(seconds: float, period: float = 0.05) -> dict:
    """RealtimeLoop on a trivial 20 Hz diagram: real-time rate and the
    period's spread."""
    ticker = _Ticker(period)
    simulator = Simulator(ticker)
    simulator.Initialize()
    loop = RealtimeLoop(simulator, period)
    stats = loop.run(lambda k, s: k * period >= seconds)
    timing = TimingSummary(ticker.times, [], period)
    return dict(period_ms=1e3 * period, periods=stats.periods,
                overruns=stats.overruns, max_lag_ms=1e3 * stats.max_lag,
                realtime_rate=stats.sim_time / stats.wall_time,
                latch_period_ms=timing["latch_period_ms"])


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/benchmark_hardware.json")
    parser.add_argument("--reads", type=int, default=500)
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    results = dict(
        machine=MachineInfo(),
        sync_read=SyncReads(args.reads),
        arm_bus=ArmBusRate(args.seconds),
        realtime_loop=RealtimePacing(args.seconds))
    Remeasure(results["machine"])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(JsonText(results))
    print(f"sync read {results['sync_read']['read_ms']['mean']:.2f} ms mean; "
          f"arm bus {results['arm_bus']['rate_hz_mean']:.0f} Hz; "
          f"real-time rate {results['realtime_loop']['realtime_rate']:.3f}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
