"""The free-camera experiment on rendered pixels: a free-flying
VTK camera looks at the ArUco rig and the marker detector feeds the servo;
compared with ground-truth features on the same rig points and poses, with
an unaccounted zoom (step and sine), the paper's planar-marker mode, and
classical IBVS. Writes results.json, report.md and plots.

    python analysis/free_camera_rendered.py [--out analysis/results/free_camera_rendered]
        [--smoke]

``--smoke`` (analysis/reproduce.py --smoke): every case for 1 s.
"""

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from uam_drake.analysis.sweep import ApplyPatch  # noqa: E402
from uam_drake.free_camera.diagram import RunFreeCamera  # noqa: E402
from uam_drake.scenario import LoadScenario  # noqa: E402
from uam_drake.logfile import JsonText

CASES = {
    "rendered (UIBVS, refined + filtered)": {},
    "ground truth, 0.2 px noise (same points and poses)": dict(
        vision=dict(feature_source="ground_truth"), noise=dict(pixel_std=0.2)),
    "rendered, zoom step ×1.25 at 25 s": dict(
        vision=dict(zoom=dict(profile="step", start_time=25.0, factor=1.25))),
    "rendered, zoom sine ±10 %, 8 s period, from 25 s": dict(
        vision=dict(zoom=dict(profile="sine", start_time=25.0, factor=1.1,
                              period=8.0))),
    "rendered, raw UPnP (no refinement, no filter)": dict(
        servo=dict(refine=False, focal_filter=False, intrinsics="centre")),
    "planar marker + virtual features (the paper's mode)": dict(
        vision=dict(feature_source="planar_marker")),
    "rendered, classical IBVS": dict(servo=dict(method="classical")),
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out",
                        default="analysis/results/free_camera_rendered")
    parser.add_argument("--smoke", action="store_true",
                        help="every case for 1 s (a toy run)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = LoadScenario("free_camera_rendered.yaml")
    rows, results = {}, {}
    if args.smoke:
        base.free_camera.duration = 1.0
    for name, patch in CASES.items():
        scenario = ApplyPatch(base, patch)
        start = time.perf_counter()
        result = RunFreeCamera(scenario)
        seconds = time.perf_counter() - start
        late = result.time >= result.time[-1] - 5.0
        rows[name] = dict(
            success=result.success, time_to_target=result.time_to_target,
            final_position_error=result.final_position_error,
            final_orientation_error=result.final_orientation_error,
            focal_length_final=float(result.focal_length[-1]),
            focal_length_true_final=float(result.focal_length_true[-1]),
            focal_error_late=float(np.mean(np.abs(
                result.focal_length[late] / result.focal_length_true[late]
                - 1.0))),
            detection_error_median_px=float(np.nanmedian(
                result.detection_error)),
            wall_seconds=seconds)
        results[name] = result
        print(f"{name}: {rows[name]}")
    (out / "results.json").write_text(JsonText(rows))

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name, result in results.items():
        axes[0].semilogy(result.time, np.maximum(result.position_error,
                                                 1e-5), label=name, lw=1)
        axes[1].plot(result.time, result.focal_length, lw=1)
    zoomed = results["rendered, zoom step ×1.25 at 25 s"]
    axes[1].plot(zoomed.time, zoomed.focal_length_true, "k--", lw=0.8,
                 label="true α (zoom step)")
    axes[0].axhline(base.success.position_tolerance, color="k", lw=0.6)
    axes[0].set_ylabel("position error [m]")
    axes[1].set_ylabel("α̂ [px]")
    axes[1].set_xlabel("time [s]")
    axes[0].legend(fontsize=6)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "rendered_vs_ground_truth.png", dpi=110)
    plt.close(fig)

    lines = ["# Free-camera servo on rendered pixels", "",
             "Produced by `python analysis/free_camera_rendered.py`. A "
             "free-flying VTK camera (640×480, true α = 800 px) looks at the "
             "ArUco rig (9 markers, 36 corners on three faces); the "
             "detector (ArUco + this project's edge-line corner refinement)"
             " feeds UIBVS; 50 s, dt 0.1 s, Λ = 0.125 I, α0 = 960 px (a "
             "20 % initialization error), success 5 cm / 0.026 rad.", "",
             "![](rendered_vs_ground_truth.png)", "",
             "| case | success | time to target [s] | final pos. err. [mm] "
             "| final orient. err. [mrad] | α̂ final [px] | true α [px] | "
             "α̂ error, last 5 s | feature error vs truth, median [px] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['success']} | {r['time_to_target']:.1f} | "
            f"{1000 * r['final_position_error']:.2f} | "
            f"{1000 * r['final_orientation_error']:.2f} | "
            f"{r['focal_length_final']:.1f} | "
            f"{r['focal_length_true_final']:.1f} | "
            f"{r['focal_error_late']:.2%} | "
            f"{r['detection_error_median_px']:.3f} |")
    planar = rows["planar marker + virtual features (the paper's mode)"]
    lines += ["", "Notes:", "",
              "- The planar-marker mode projects its virtual features with "
              "the intrinsic guess α0, so its α̂ stays at the guess "
              f"({planar['focal_length_final']:.0f} px here) and the camera "
              "settles where that wrong camera model says: it cannot see a "
              "focal-length error. The non-planar rig needs no intrinsics.",
              "- With the zoom, the true focal length changes in flight and "
              "UIBVS follows it: after the ×1.25 step α̂ ends within "
              f"{rows['rendered, zoom step ×1.25 at 25 s']['focal_error_late']:.2%}"
              " of the new α; under the ±10 % sine the filter lags, "
              f"{rows['rendered, zoom sine ±10 %, 8 s period, from 25 s']['focal_error_late']:.2%}"
              " mean error over the last 5 s; both hold the goal.",
              ""]
    (out / "report.md").write_text("\n".join(lines))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
