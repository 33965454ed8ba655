"""Mission real-time factor with ground-truth and with rendered features,
and sweep throughput (missions per minute on the local process pool).
Writes JSON. ``--scenario realistic.yaml`` times that scenario instead
(``--sweep-runs 0`` skips the sweep); besides the wall-clock factor it
records the one over the process's CPU time, which a loaded machine
inflates less.

    python analysis/benchmark_mission.py [--out out/benchmark_mission.json]
"""

import argparse
import json
import os
import time
from pathlib import Path

from uam_drake.analysis.sweep import RunSweep, SweepCase
from uam_drake.mission.diagram import RunMission
from uam_drake.scenario import LoadScenario, WithFeatureSource


def _scenario(features, name=None):
    return WithFeatureSource(LoadScenario(name), features)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/benchmark_mission.json")
    parser.add_argument("--sweep-runs", type=int, default=8)
    parser.add_argument("--scenario", default=None,
                        help="scenario file (default: the shipped default)")
    args = parser.parse_args()
    results = {}
    for features in ("ground_truth", "rendered"):
        start = time.perf_counter()
        cpu = time.process_time()
        result = RunMission(_scenario(features, args.scenario))
        wall = time.perf_counter() - start
        cpu = time.process_time() - cpu
        simulated = float(result.time[-1])
        results[features] = dict(simulated_seconds=simulated,
                                 wall_seconds=wall,
                                 real_time_factor=simulated / wall,
                                 cpu_seconds=cpu,
                                 cpu_real_time_factor=simulated / cpu,
                                 success=result.summary()["success"])
        print(f"{features:12s} real-time factor {simulated / wall:.2f}")
    jobs = os.cpu_count() or 1
    if args.sweep_runs <= 0:
        _write(results, args.out)
        return
    start = time.perf_counter()
    rows = RunSweep(_scenario("ground_truth", args.scenario),
                    [SweepCase(seed) for seed in range(args.sweep_runs)],
                    jobs=jobs, progress=False)
    wall = time.perf_counter() - start
    results["sweep"] = dict(missions=len(rows), jobs=jobs, wall_seconds=wall,
                            missions_per_minute=60.0 * len(rows) / wall,
                            successes=sum(bool(r["success"]) for r in rows))
    print(f"sweep: {results['sweep']['missions_per_minute']:.1f} missions/min"
          f" on {jobs} processes")
    _write(results, args.out)


def _write(results, path):
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
