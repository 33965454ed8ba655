"""How this machine's speed moves with nothing else running: the
reference workloads of uam_drake.analysis.machine, then the pure-Python
one timed over ``--seconds`` (median per ``--bucket`` seconds). Writes
JSON; the other benchmarks record the reference times before and after
themselves.

    python analysis/machine_speed.py [--out out/machine_speed.json]
"""

import argparse
import time
from pathlib import Path

import numpy as np

from uam_drake.analysis.machine import MachineInfo, Remeasure, python_floats
from uam_drake.logfile import JsonText


def SpeedTrace(seconds: float, bucket: float) -> list:
    """[(start [s], median python_floats time [µs], calls)] per bucket."""
    samples = []
    start = time.perf_counter()
    while (now := time.perf_counter()) - start < seconds:
        python_floats()
        samples.append((now - start, (time.perf_counter() - now) * 1e6))
    buckets = {}
    for t, us in samples:
        buckets.setdefault(int(t // bucket), []).append(us)
    return [(k * bucket, float(np.median(v)), len(v))
            for k, v in sorted(buckets.items())]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/machine_speed.json")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--bucket", type=float, default=2.0)
    args = parser.parse_args()
    machine = MachineInfo()
    trace = SpeedTrace(args.seconds, args.bucket)
    medians = np.array([m for _, m, _ in trace])
    results = dict(
        machine=Remeasure(machine), bucket_seconds=args.bucket,
        python_floats_trace=[dict(start_s=t, median_us=m, calls=n)
                             for t, m, n in trace],
        python_floats_min_us=float(medians.min()),
        python_floats_max_us=float(medians.max()),
        python_floats_max_over_min=float(medians.max() / medians.min()))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(JsonText(results))
    print(" ".join(f"{m:.0f}" for m in medians))
    print(f"python_floats per {args.bucket:g} s: {medians.min():.0f}–"
          f"{medians.max():.0f} µs; wrote {out}")


if __name__ == "__main__":
    main()
