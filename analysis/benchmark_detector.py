"""Marker-detector time per frame (median, p95) at 640×480 and 1280×960 on
rendered views of the rig, for the default edge refinement and OpenCV's
cornerSubPix alone, with the corner accuracy of each. Writes JSON.

    python analysis/benchmark_detector.py [--out out/benchmark_detector.json]
        [--frames 40] [--repeats 5]
"""

import argparse
import time
from pathlib import Path

import numpy as np
from pydrake.systems.sensors import ImageRgba8U

from uam_drake.analysis.machine import MachineInfo, Remeasure
from uam_drake.vision.config import CameraIntrinsics
from uam_drake.vision.image_jacobian import project
from uam_drake.vision.marker_detector import detect_features, make_detector
from uam_drake.sensors.rig_camera import RigRenderer
from uam_drake.vision.target import CameraLookingAt, RigPoints
from uam_drake.logfile import JsonText


def Benchmark(frames: int = 40, repeats: int = 5) -> dict:
    results = dict(machine=MachineInfo())
    for scale in (1, 2):
        intrinsics = CameraIntrinsics(
            width=640 * scale, height=480 * scale,
            focal_length=800.0 * scale,
            principal_point=[319.5 * scale + 0.5 * (scale - 1),
                             239.5 * scale + 0.5 * (scale - 1)])
        renderer = RigRenderer(intrinsics)
        rng = np.random.default_rng(0)
        views = []
        for _ in range(frames):
            az = np.deg2rad(rng.uniform(-40, 40))
            el = np.deg2rad(rng.uniform(15, 60))
            d = rng.uniform(0.5, 1.2)
            p = np.array([d * np.cos(el) * np.cos(az),
                          d * np.cos(el) * np.sin(az), 0.15 + d * np.sin(el)])
            X_TC = CameraLookingAt(p, np.array([0.0, 0.0, 0.15]),
                            np.deg2rad(rng.uniform(-20, 20)))
            rgb = renderer.Render(X_TC)
            image = ImageRgba8U(intrinsics.width, intrinsics.height)
            image.mutable_data[:, :, :3] = rgb
            image.mutable_data[:, :, 3] = 255
            views.append((X_TC, image))
        size = f"{intrinsics.width}x{intrinsics.height}"
        results[size] = {}
        for method in ("edges", "subpix"):
            detector = make_detector(method)
            times, errors = [], []
            for X_TC, image in views:
                for _ in range(repeats):
                    start = time.perf_counter()
                    detection = detect_features(image, detector=detector,
                                                refine=method == "edges")
                    times.append((time.perf_counter() - start) * 1e3)
                truth = project(X_TC.inverse().multiply(RigPoints().T).T,
                                intrinsics.focal_length,
                                intrinsics.principal_point)
                errors.extend(np.linalg.norm(
                    detection.uv - truth, axis=1)[detection.visible])
            results[size][method] = dict(
                median_ms=float(np.median(times)),
                p95_ms=float(np.percentile(times, 95)),
                corner_error_median_px=float(np.median(errors)),
                corner_error_p90_px=float(np.percentile(errors, 90)),
                corners=len(errors), frames=frames)
    return results


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/benchmark_detector.json")
    parser.add_argument("--frames", type=int, default=40,
                        help="rendered views per image size")
    parser.add_argument("--repeats", type=int, default=5,
                        help="timed detections per view")
    args = parser.parse_args()
    results = Benchmark(args.frames, args.repeats)
    Remeasure(results["machine"])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(JsonText(results))
    for size, methods in results.items():
        if size == "machine":
            continue
        for method, r in methods.items():
            print(f"{size:9s} {method:7s} median {r['median_ms']:.2f} ms  "
                  f"p95 {r['p95_ms']:.2f} ms  corner error median "
                  f"{r['corner_error_median_px']:.3f} px")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
