"""The free-camera study (paper Sec. V-A, Fig. 2, and a Monte Carlo past
it): plots, results.json, monte_carlo.csv and report.md.

    python analysis/fig2_free_camera.py [--out out/fig2] [--seeds 20]

Same as ``uam-drake fig2``.
"""

import sys

from uam_drake.cli import main

if __name__ == "__main__":
    sys.exit(main(["fig2", *sys.argv[1:]]))
