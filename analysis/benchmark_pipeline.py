"""Pixels → command: the time from a rendered 640×480 frame to the velocity
command, i.e. one discrete update each of the feature system (ArUco
detector with its edge refinement), the UIBVS estimator (UPnP, refinement,
focal filter, image Jacobian, servo law) and the task-priority controller
(4 tasks, 10 DoF), as the default rendered mission runs them; median and
p95 per stage and of their sum, in µs, written as JSON.

    python analysis/benchmark_pipeline.py
        [--out out/benchmark_pipeline.json] [--repeats 300] [--times 12 14 16]

The default rendered mission is simulated to each of ``--times`` (during
the servo: the rig fills much of the frame), then each stage's update
(``CalcForcedDiscreteVariableUpdate``, as the Simulator calls it, Drake's
dispatch included) is timed ``--repeats`` times on that context, the
stages interleaved so load from other processes spreads over all of them
alike. The sum of the stage medians is the pixels → command figure.
Target (issue 17): ≤ 2 ms.
"""

import argparse
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from uam_drake.analysis.machine import MachineInfo, WriteMeasured
from uam_drake.assembly.mission_diagram import MakeMissionDiagram
from uam_drake.scenario import LoadScenario, WithFeatureSource

TARGET_US = 2000.0
STAGES = ("features", "estimator", "controller")


def _stats(samples_s) -> dict:
    us = 1e6 * np.asarray(samples_s, dtype=float)
    return dict(median_us=float(np.median(us)),
                p95_us=float(np.percentile(us, 95)), repeats=int(us.size))


def Benchmark(times=(12.0, 14.0, 16.0), repeats=300) -> dict:
    machine = MachineInfo()
    scenario = WithFeatureSource(LoadScenario(), "rendered")
    mission = MakeMissionDiagram(scenario)
    simulator = Simulator(mission.diagram)
    simulator.Initialize()
    root = simulator.get_mutable_context()
    systems = {name: getattr(mission.half, name) for name in STAGES}
    samples = {name: [] for name in STAGES}
    phases = []
    for t in sorted(times):
        simulator.AdvanceTo(t)
        phases.append(float(mission.half.supervisor.GetOutputPort(
            "phase").Eval(mission.half.supervisor.GetMyContextFromRoot(
                root))[0]))
        contexts = {name: system.GetMyContextFromRoot(root)
                    for name, system in systems.items()}
        values = {name: system.AllocateDiscreteVariables()
                  for name, system in systems.items()}
        for name, system in systems.items():   # warm-up
            system.CalcForcedDiscreteVariableUpdate(contexts[name],
                                                    values[name])
        for _ in range(repeats):
            for name, system in systems.items():
                start = time.perf_counter()
                system.CalcForcedDiscreteVariableUpdate(contexts[name],
                                                        values[name])
                samples[name].append(time.perf_counter() - start)
    stages = {name: _stats(s) for name, s in samples.items()}
    total = sum(s["median_us"] for s in stages.values())
    return dict(
        machine=machine,
        frame=dict(width=scenario.camera.width,
                   height=scenario.camera.height),
        mission_times=[float(t) for t in sorted(times)],
        mission_phases=phases,
        stages=stages, pixels_to_command_median_us=total,
        target_us=TARGET_US, meets_target=bool(total <= TARGET_US))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/benchmark_pipeline.json")
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--times", type=float, nargs="+",
                        default=[12.0, 14.0, 16.0])
    args = parser.parse_args()
    results = Benchmark(args.times, args.repeats)
    for name, s in results["stages"].items():
        print(f"{name:10s} median {s['median_us']:7.0f} µs  "
              f"p95 {s['p95_us']:7.0f} µs")
    print(f"pixels → command {results['pixels_to_command_median_us']:.0f} µs"
          f" (target {TARGET_US:.0f} µs)")
    WriteMeasured(results, args.out)


if __name__ == "__main__":
    main()
