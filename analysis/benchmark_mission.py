"""Mission real-time factor with ground-truth and with rendered features,
and sweep throughput (missions per minute on the local process pool).
Writes JSON. ``--scenario realistic.yaml`` times that scenario instead
(``--sweep-runs 0`` skips the sweep); besides the wall-clock factor it
records the one over the process's CPU time, which a loaded machine
inflates less. Each mission runs once untimed (imports, VTK and caches
warm up) and then ``--repeats`` times; the factors are of the fastest run
(the least disturbed by other load), the median run's beside them.

    python analysis/benchmark_mission.py [--out out/benchmark_mission.json]
        [--duration S]

``--duration S`` ends each mission after S simulated seconds (a toy run
for analysis/reproduce.py --smoke; the factors then are of that part).
"""

import argparse
import os
import time
from pathlib import Path

import numpy as np

from uam_drake.analysis.machine import MachineInfo, Remeasure
from uam_drake.analysis.sweep import RunSweep, SweepCase
from uam_drake.mission.diagram import RunMission
from uam_drake.scenario import LoadScenario, WithFeatureSource
from uam_drake.logfile import JsonText


def _scenario(features, name=None):
    return WithFeatureSource(LoadScenario(name), features)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/benchmark_mission.json")
    parser.add_argument("--sweep-runs", type=int, default=8)
    parser.add_argument("--scenario", default=None,
                        help="scenario file (default: the shipped default)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="timed runs per mission after one warm-up")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds per mission (default: "
                             "until it lands)")
    args = parser.parse_args()
    results = dict(machine=MachineInfo())
    for features in ("ground_truth", "rendered"):
        scenario = _scenario(features, args.scenario)
        RunMission(scenario, duration=args.duration)          # warm-up
        walls, cpus = [], []
        for _ in range(max(args.repeats, 1)):
            start = time.perf_counter()
            cpu = time.process_time()
            result = RunMission(scenario, duration=args.duration)
            walls.append(time.perf_counter() - start)
            cpus.append(time.process_time() - cpu)
        wall, cpu = min(walls), min(cpus)
        simulated = float(result.time[-1])
        results[features] = dict(
            simulated_seconds=simulated, wall_seconds=wall,
            real_time_factor=simulated / wall,
            median_real_time_factor=simulated / float(np.median(walls)),
            cpu_seconds=cpu, cpu_real_time_factor=simulated / cpu,
            repeats=len(walls), success=result.summary()["success"])
        print(f"{features:12s} real-time factor {simulated / wall:.2f} "
              f"(median {simulated / float(np.median(walls)):.2f})")
    jobs = os.cpu_count() or 1
    if args.sweep_runs <= 0:
        _write(results, args.out)
        return
    start = time.perf_counter()
    rows = RunSweep(_scenario("ground_truth", args.scenario),
                    [SweepCase(seed) for seed in range(args.sweep_runs)],
                    jobs=jobs, progress=False)
    wall = time.perf_counter() - start
    simulated = sum(float(r["mission_time"]) for r in rows)
    results["sweep"] = dict(missions=len(rows), jobs=jobs, wall_seconds=wall,
                            missions_per_minute=60.0 * len(rows) / wall,
                            simulated_seconds=simulated,
                            real_time_factor=simulated / wall,
                            successes=sum(bool(r["success"]) for r in rows))
    print(f"sweep: {results['sweep']['missions_per_minute']:.1f} missions/min"
          f" on {jobs} processes")
    _write(results, args.out)


def _write(results, path):
    Remeasure(results["machine"])
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(JsonText(results))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
