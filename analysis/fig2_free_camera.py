"""The free-camera study (paper Sec. V-A, Fig. 2, and a Monte Carlo past
it): plots, results.json, monte_carlo.csv and report.md.

    python analysis/fig2_free_camera.py [--out out/fig2] [--seeds 20]
        [--smoke]

Same as ``uam-drake fig2``. ``--smoke`` (for analysis/reproduce.py
--smoke) keeps one focal error (+20 %) and one pixel noise (1 px) in the
Monte Carlo, so the whole study runs in seconds; combine it with
``--seeds 1 --accuracy-scenes 1``.
"""

import functools
import sys

from uam_drake.analysis import free_camera_study
from uam_drake.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--smoke" in args:
        args.remove("--smoke")
        # RunStudy looks MonteCarlo up at call time.
        free_camera_study.MonteCarlo = functools.partial(
            free_camera_study.MonteCarlo, focal_errors=(0.2,),
            pixel_noises=(1.0,))
    sys.exit(main(["fig2", *args]))
