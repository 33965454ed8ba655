"""Benchmark of the vision core: ``solve_upnp``, ``refine_upnp``,
``image_jacobian`` and one ``UibvsEstimator`` step for N = 10, 20, 50 points
(median and p95 in µs), written as JSON.

    python analysis/benchmark_vision.py [--out out/benchmark_vision.json]

Same as ``uam-drake benchmark``.
"""

import sys

from uam_drake.cli import main

if __name__ == "__main__":
    sys.exit(main(["benchmark", *sys.argv[1:]]))
