"""What the live view (``--foxglove``) costs the control loop: a
ground-truth mission advanced one control period at a time (the log
samples handed to the recording every simulated second, as RunMission
does), timed period by period, in three cases run alternately —
run.mcap alone; run.mcap and the live server with no client; and with a
client (a separate process, the ``websockets`` library speaking
"foxglove.sdk.v1", subscribed to every channel and reading all it gets).
Reports each case's wall time per period (median, 95th percentile, max)
and this process's CPU time per period, and what the client received.
Writes JSON beside the machine's speed reference.

    python analysis/benchmark_live_view.py [--out analysis/results/recording/live_view.json]
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from uam_drake.analysis.machine import MachineInfo, WriteMeasured

# The client, in its own process: subscribes to every advertised channel,
# then counts messages and bytes until the server closes.
CLIENT = r"""
import json, sys, time
from websockets.sync.client import connect
from websockets.exceptions import ConnectionClosed
counts = dict(messages=0, bytes=0, channels=0)
with connect(sys.argv[1], subprotocols=["foxglove.sdk.v1"],
             open_timeout=30, max_size=None) as ws:
    print("connected", flush=True)
    subscribed = set()
    try:
        while True:
            m = ws.recv(timeout=60)
            if isinstance(m, str):
                op = json.loads(m)
                if op["op"] == "advertise":
                    new = [c for c in op["channels"]
                           if c["id"] not in subscribed]
                    subscribed |= {c["id"] for c in new}
                    ws.send(json.dumps(dict(op="subscribe", subscriptions=[
                        dict(id=c["id"], channelId=c["id"]) for c in new])))
                    counts["channels"] = len(subscribed)
            else:
                counts["messages"] += 1
                counts["bytes"] += len(m)
    except (ConnectionClosed, TimeoutError):
        pass
print(json.dumps(counts), flush=True)
"""


def _run(scenario, duration, path, live, client):
    """(per-period wall times [s], CPU [s], samples, client counts)."""
    from pydrake.systems.analysis import Simulator

    from uam_drake.assembly.mission_diagram import MakeMissionDiagram
    from uam_drake.mission.recording import MissionRecording

    recording = MissionRecording(scenario, path, live=live)
    process = None
    if client:
        process = subprocess.Popen(
            [sys.executable, "-c", CLIENT,
             f"ws://127.0.0.1:{recording.live.port}"],
            stdout=subprocess.PIPE, text=True)
        assert process.stdout.readline().strip() == "connected"
        # every channel has the client's subscription
        deadline = time.monotonic() + 30
        while not recording.tf.has_sinks() or not all(
                c.base.has_sinks() for c in recording.json.values()):
            if time.monotonic() > deadline:
                raise TimeoutError("the client never subscribed")
            time.sleep(0.01)
    built = MakeMissionDiagram(scenario, frame_sink=recording.OnFrame)
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    recording.Start(built)
    period = scenario.MissionPeriod()
    per_second = int(round(1.0 / period))
    steps = int(round(duration / period))
    walls = np.empty(steps)
    cpu = time.process_time()
    for k in range(1, steps + 1):
        start = time.perf_counter()
        simulator.AdvanceTo(k * period)
        if k % per_second == 0:
            recording.Advance(built, context)
        walls[k - 1] = time.perf_counter() - start
    cpu = time.process_time() - cpu
    recording.Advance(built, context)
    recording.Close()
    counts = None
    if process is not None:
        out, _ = process.communicate(timeout=120)
        counts = json.loads(out.strip().splitlines()[-1])
    return walls, cpu, steps, counts


def main():
    from uam_drake.scenario import LoadScenario, WithFeatureSource

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out",
                        default="analysis/results/recording/live_view.json")
    parser.add_argument("--duration", type=float, default=20.0,
                        help="simulated seconds per mission")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    results = dict(machine=MachineInfo(), duration=args.duration,
                   feature_source="ground_truth")
    scenario = WithFeatureSource(LoadScenario(None), "ground_truth")
    cases = dict(mcap=(None, False),
                 mcap_server_no_client=(("127.0.0.1", 0), False),
                 mcap_server_client=(("127.0.0.1", 0), True))
    runs = {name: [] for name in cases}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        _run(scenario, 2.0, path, None, False)          # warm-up
        for _ in range(max(args.repeats, 1)):
            for name, (live, client) in cases.items():
                runs[name].append(_run(scenario, args.duration, path, live,
                                       client))
    for name, rows in runs.items():
        walls = np.concatenate([r[0] for r in rows])
        cpu = min(r[1] / r[2] for r in rows)
        entry = dict(
            periods=int(len(walls)),
            wall_ms_per_period_p50=1e3 * float(np.median(walls)),
            wall_ms_per_period_p95=1e3 * float(np.percentile(walls, 95)),
            wall_ms_per_period_max=1e3 * float(walls.max()),
            wall_ms_per_period_mean=1e3 * float(walls.mean()),
            cpu_ms_per_period_best=1e3 * cpu)
        if rows[0][3] is not None:
            entry["client_received"] = [r[3] for r in rows]
        results[name] = entry
        print(f"{name:24s} p50 {entry['wall_ms_per_period_p50']:.2f} ms, "
              f"p95 {entry['wall_ms_per_period_p95']:.2f} ms, cpu "
              f"{entry['cpu_ms_per_period_best']:.2f} ms")
    WriteMeasured(results, args.out)


if __name__ == "__main__":
    main()
