"""The lens study: what a real lens does to the default mission, and what
estimating it in the loop buys. Over a grid of principal-point offsets
(0–30 px from the image centre, along (+1, −2/3): right and up) and k1
(−0.4…0.2, with k2 = 0.05 when k1 ≠ 0), for ``servo.intrinsics`` centre
(the paper's assumption), estimate (self-calibration) and known (the
calibrated reference), on ground-truth features and on rendered pixels,
the mission's success, its final and hold errors, and the intrinsics'
errors at the end of the hold. Writes ``results.csv``, ``results.json``,
``table.md`` and ``lens_study.png``. With ``--cameras``, instead, the
shipped real-camera scenarios (rendered, each mode) against the targets
of a real lens (success, hold RMS ≤ 5 mm and ≤ 5 mrad; at the end of the
hold α within 0.5 %, (u0, v0) within 2 px, k1 within 0.02): writes
``cameras.json`` and ``cameras.md``.

    python analysis/lens_study.py [--out analysis/results/lens]
        [--jobs 2] [--sources ground_truth rendered] [--quick]
    python analysis/lens_study.py --cameras [--out analysis/results/lens]
        [--sources rendered ground_truth]
    python analysis/lens_study.py --estimator-step [--out ...]
    python analysis/lens_study.py --render-accuracy [--out ...]
    python analysis/lens_study.py --sweep-targets SWEEP_DIR

About 4 min of ground truth and 12 min rendered on 2 cores; the cameras
about 5 min.
"""

import argparse
import csv
import itertools
import math
import multiprocessing
import time
from pathlib import Path

import numpy as np

from uam_drake.analysis.machine import MachineInfo, Remeasure
from uam_drake.control.supervisor import PRECISION
from uam_drake.logfile import JsonText
from uam_drake.mission.diagram import RunMission
from uam_drake.scenario import LoadScenario, WithFeatureSource
from uam_drake.vision.lens import camera_pixel_error

MODES = ("centre", "estimate", "known")
OFFSETS = (0.0, 10.0, 20.0, 30.0)
K1S = (-0.4, -0.2, 0.0, 0.2)
# The rendered grid: its corners and centre (each rendered mission costs
# about 15 s).
RENDERED_OFFSETS = (0.0, 30.0)
RENDERED_K1S = (-0.4, 0.0, 0.2)
# Direction of the principal point's offset from the centre [px/px].
DIRECTION = np.array([1.0, -2.0 / 3.0]) / math.hypot(1.0, 2.0 / 3.0)
K2 = 0.05


def Lens(offset: float, k1: float):
    """(principal point, distortion) of one grid point (640 × 480)."""
    pp = np.array([319.5, 239.5]) + offset * DIRECTION
    k2 = K2 if k1 != 0.0 else 0.0
    return [float(pp[0]), float(pp[1])], [float(k1), k2, 0.0, 0.0, 0.0]


# The shipped real cameras (docs/lens.md §1).
CAMERAS = ("euroc_mav_cam0.yaml", "tum_freiburg1_kinect.yaml",
           "raspberry_pi_camera_v2.yaml")
# The targets of a real lens, at the end of the hold.
TARGETS = dict(hold_rms_position_error=0.005,
               hold_rms_orientation_error=0.005, alpha_error_fraction=0.005,
               principal_point_error_px=2.0, k1_error=0.02)


def _case(args) -> dict:
    source, mode, offset, k1 = args
    scenario = WithFeatureSource(LoadScenario("default.yaml"), source)
    pp, distortion = Lens(offset, k1)
    scenario.camera.principal_point = pp
    scenario.camera.distortion = distortion
    return _fly(scenario, mode, dict(source=source, mode=mode,
                                     offset_px=offset, k1=k1))


def _camera_case(args) -> dict:
    name, mode, source = args
    scenario = WithFeatureSource(LoadScenario(name), source)
    row = _fly(scenario, mode, dict(camera=name, mode=mode, source=source))
    row["targets_met"] = {
        key: bool(abs(row[key]) <= bound) if math.isfinite(row[key])
        else False for key, bound in TARGETS.items()}
    row["all_targets_met"] = bool(row["success"]
                                  and all(row["targets_met"].values()))
    return row


def _fly(scenario, mode, row: dict) -> dict:
    """Flies ``scenario`` with ``servo.intrinsics`` = ``mode``; the row of
    its outcome and of the intrinsics at the end of the hold."""
    pp = list(scenario.camera.principal_point)
    distortion = list(scenario.camera.distortion)
    scenario.servo.intrinsics = mode
    start = time.perf_counter()
    result = RunMission(scenario)
    summary = result.summary()
    held = np.flatnonzero(result.phase == PRECISION)
    last = held[-1] if held.size else len(result.time) - 1
    values = result.intrinsics[last]
    # The estimate's pixel error on every corner seen over the flight.
    n = result.visibility.shape[1]
    seen = result.visibility > 0.5
    uv = result.features.reshape(len(result.time), n, 2)[seen]
    uv = uv[np.isfinite(uv).all(axis=1)]
    camera_error = camera_pixel_error(
        uv, (scenario.camera.focal_length, pp, distortion),
        (values[0], values[1:3], values[3:8]))
    return dict(
        **row,
        true_u0=pp[0], true_v0=pp[1], true_k1=distortion[0],
        true_k2=distortion[1], success=bool(summary["success"]),
        time_to_target=summary["time_to_target"],
        final_position_error=summary["final_position_error"],
        final_orientation_error=summary["final_orientation_error"],
        hold_rms_position_error=summary["hold_rms_position_error"],
        hold_rms_orientation_error=summary["hold_rms_orientation_error"],
        collisions=summary["collisions"],
        alpha_error_fraction=float(values[0] / scenario.camera.focal_length
                                   - 1.0),
        principal_point_error_px=float(np.hypot(*(values[1:3]
                                                  - np.asarray(pp)))),
        k1_error=float(values[3] - distortion[0]),
        k2_error=float(values[4] - distortion[1]),
        camera_error_rms_px=float(np.sqrt(np.mean(camera_error ** 2))),
        camera_error_max_px=float(camera_error.max()),
        wall_time_s=time.perf_counter() - start)


def Cases(sources, quick=False):
    cases = []
    for source in sources:
        offsets, k1s = ((RENDERED_OFFSETS, RENDERED_K1S)
                        if source == "rendered" else (OFFSETS, K1S))
        if quick:
            offsets, k1s = offsets[-1:], k1s[:1]
        cases += [(source, mode, o, k) for o, k, mode in
                  itertools.product(offsets, k1s, MODES)]
    return cases


def _fmt(x, digits=1, scale=1.0):
    if isinstance(x, bool):
        return "yes" if x else "**no**"
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x * scale:.{digits}f}"


def Table(rows) -> str:
    lines = ["| source | offset [px] | k1 | mode | success | hold RMS "
             "[mm / mrad] | final [mm / mrad] | α err [%] | (u0, v0) err "
             "[px] | k1 err | camera err. RMS / max [px] | time to target "
             "[s] |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['source']} | {r['offset_px']:g} | {r['k1']:g} | "
            f"{r['mode']} | {_fmt(r['success'])} | "
            f"{_fmt(r['hold_rms_position_error'], 1, 1e3)} / "
            f"{_fmt(r['hold_rms_orientation_error'], 2, 1e3)} | "
            f"{_fmt(r['final_position_error'], 1, 1e3)} / "
            f"{_fmt(r['final_orientation_error'], 1, 1e3)} | "
            f"{_fmt(r['alpha_error_fraction'], 2, 100)} | "
            f"{_fmt(r['principal_point_error_px'], 2)} | "
            f"{_fmt(r['k1_error'], 3)} | "
            f"{_fmt(r['camera_error_rms_px'], 2)} / "
            f"{_fmt(r['camera_error_max_px'], 2)} | "
            f"{_fmt(r['time_to_target'], 2)} |")
    return "\n".join(lines) + "\n"


def Figure(rows, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sources = sorted({r["source"] for r in rows})
    fig, axes = plt.subplots(len(sources), 2, figsize=(10, 3.6 * len(sources)),
                             squeeze=False)
    for row, source in enumerate(sources):
        mine = [r for r in rows if r["source"] == source]
        k1s = sorted({r["k1"] for r in mine})
        for column, (key, label) in enumerate((
                ("hold_rms_position_error", "hold RMS position [mm]"),
                ("hold_rms_orientation_error",
                 "hold RMS orientation [mrad]"))):
            ax = axes[row, column]
            for mode, marker in zip(MODES, "sox"):
                for k1, color in zip(k1s, ("C0", "C1", "C2", "C3")):
                    points = sorted((r["offset_px"], 1e3 * r[key])
                                    for r in mine if r["mode"] == mode
                                    and r["k1"] == k1)
                    if points:
                        x, y = zip(*points)
                        ax.plot(x, y, marker=marker, color=color,
                                ls="-" if mode == "estimate" else ":",
                                label=f"{mode}, k1 {k1:g}")
            ax.set_yscale("log")
            ax.set_xlabel("principal point offset [px]")
            ax.set_ylabel(label)
            ax.set_title(f"{source.replace('_', ' ')}", fontsize=10)
            ax.axhline(5.0, color="k", lw=0.6, ls="--")
        axes[row, 1].legend(fontsize=6, ncol=3)
    fig.suptitle("The default mission behind a real lens: servo.intrinsics "
                 "centre (squares, dotted), estimate (circles, solid),\n"
                 "known (crosses, dotted); the dashed line is 5 mm / 5 mrad",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def CamerasTable(rows) -> str:
    lines = ["| camera | mode | success | hold RMS [mm / mrad] | α err [%] | "
             "(u0, v0) err [px] | k1 err | camera err. RMS / max [px] | "
             "time to target [s] | all targets |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['camera']} | {r['mode']} | {_fmt(r['success'])} | "
            f"{_fmt(r['hold_rms_position_error'], 1, 1e3)} / "
            f"{_fmt(r['hold_rms_orientation_error'], 2, 1e3)} | "
            f"{_fmt(r['alpha_error_fraction'], 2, 100)} | "
            f"{_fmt(r['principal_point_error_px'], 2)} | "
            f"{_fmt(r['k1_error'], 3)} | "
            f"{_fmt(r['camera_error_rms_px'], 2)} / "
            f"{_fmt(r['camera_error_max_px'], 2)} | "
            f"{_fmt(r['time_to_target'], 2)} | "
            f"{_fmt(r['all_targets_met'])} |")
    return "\n".join(lines) + "\n"


def RunCameras(out: Path, jobs: int, source: str = "rendered"):
    """The shipped cameras, each mode, on ``source`` features: rendered
    (the targets' case) into cameras.md / cameras.json, ground truth (the
    same flights with white corner noise and no detector) into
    cameras_ground_truth.md / .json."""
    machine = MachineInfo()
    start = time.perf_counter()
    cases = [(name, mode, source) for name in CAMERAS for mode in MODES]
    with multiprocessing.get_context("spawn").Pool(jobs) as pool:
        rows = pool.map(_camera_case, cases, chunksize=1)
    stem = "cameras" if source == "rendered" else f"cameras_{source}"
    (out / f"{stem}.md").write_text(CamerasTable(rows))
    (out / f"{stem}.json").write_text(JsonText(dict(
        machine=Remeasure(machine), wall_time_s=time.perf_counter() - start,
        source=source, targets=TARGETS, rows=rows)))
    print(CamerasTable(rows))


def SweepTargets(folder: Path) -> dict:
    """The real-lens targets over a ``sweep --lens random`` folder's
    results.csv: the success rate, and the fraction of runs whose estimate
    (the summary's, at the end of the precision hold) has its principal
    point within 2 px, k1 within 0.02 and α within 0.5 % of the truth,
    each and all three; written to ``targets.json`` beside it."""
    rows = list(csv.DictReader(open(Path(folder) / "results.csv")))
    pp = np.array([float(r["principal_point_error"]) for r in rows])
    k1 = np.abs([float(r["k1_error"]) for r in rows])
    alpha = np.abs([float(r["focal_length_error_fraction"]) for r in rows])
    within = dict(principal_point=pp <= TARGETS["principal_point_error_px"],
                  k1=k1 <= TARGETS["k1_error"],
                  alpha=alpha <= TARGETS["alpha_error_fraction"])
    out = dict(
        runs=len(rows),
        success_rate=float(np.mean([r["success"] == "True" for r in rows])),
        collisions=int(sum(int(r["collisions"]) for r in rows)),
        within={k: float(v.mean()) for k, v in within.items()},
        within_all=float(np.mean(np.all(list(within.values()), axis=0))),
        worst=dict(principal_point_px=float(pp.max()), k1=float(k1.max()),
                   alpha_fraction=float(alpha.max())))
    (Path(folder) / "targets.json").write_text(JsonText(out))
    return out


def EstimatorStep(path: Path, repeats: int = 700, rounds: int = 7) -> dict:
    """One estimator step's cost, ``servo.intrinsics`` estimate against
    centre, timed in alternating rounds of one run
    (uam_drake.analysis.benchmark.LensSteps), with the machine's speed
    reference before and after; written to ``path``."""
    from uam_drake.analysis.benchmark import LensSteps
    machine = MachineInfo()
    out = dict(machine=None, units="microseconds",
               command="python analysis/lens_study.py --estimator-step",
               lens=LensSteps(repeats, rounds))
    out["machine"] = Remeasure(machine)
    path.write_text(JsonText(out))
    return out


def RenderAccuracy(path: Path, views: int = 40) -> dict:
    """How well the detector finds the rig's corners in each shipped
    camera's rendered image: the median distance [px] from every detected
    corner to its ``cv2.projectPoints`` projection, and the mean offset,
    over ``views`` random rig views (vision.target.RandomRigView, one
    seed), for the pinhole of the same α and principal point, the lens
    warped at the image's resolution, and the lens rendered
    LENS_SUPERSAMPLING times finer and averaged over each pixel (the
    simulator's camera); the refinement is given the true lens. Written
    to ``path``."""
    import cv2
    from uam_drake.sensors.lens_distortion import LENS_SUPERSAMPLING
    from uam_drake.sensors.rig_camera import RigRenderer
    from uam_drake.vision.config import CameraIntrinsics
    from uam_drake.vision.marker_detector import (
        detect_features, make_detector)
    from uam_drake.vision.target import RandomRigView, RigPoints
    machine = MachineInfo()
    start = time.perf_counter()
    detector = make_detector()
    rows = []
    for name in CAMERAS:
        camera = LoadScenario(name).camera
        pinhole = CameraIntrinsics(
            width=camera.width, height=camera.height,
            focal_length=camera.focal_length,
            principal_point=list(camera.principal_point))
        true_lens = (camera.focal_length,
                     np.array(camera.principal_point, dtype=float),
                     np.array(camera.distortion, dtype=float))
        K = np.array([[camera.focal_length, 0.0, camera.principal_point[0]],
                      [0.0, camera.focal_length, camera.principal_point[1]],
                      [0.0, 0.0, 1.0]])
        rng = np.random.default_rng(20261224)
        poses = [RandomRigView(rng) for _ in range(views)]
        for image, intrinsics, supersampling, lens_given in (
                ("pinhole", pinhole, 1, None),
                ("lens, warped at 1x", camera, 1, true_lens),
                (f"lens, {LENS_SUPERSAMPLING}x finer, averaged", camera,
                 LENS_SUPERSAMPLING, true_lens)):
            renderer = RigRenderer(intrinsics, supersampling=supersampling)
            distortion = np.array(intrinsics.distortion, dtype=float)
            errors = []
            for X_TC in poses:
                X_CT = X_TC.inverse()
                reference, _ = cv2.projectPoints(
                    RigPoints(), cv2.Rodrigues(X_CT.rotation().matrix())[0],
                    X_CT.translation(), K, distortion)
                detection = detect_features(renderer.Render(X_TC),
                                            detector=detector,
                                            lens=lens_given)
                errors.extend((detection.uv - reference.reshape(-1, 2))
                              [detection.visible])
            errors = np.array(errors)
            rows.append(dict(
                camera=name, image=image, corners=len(errors),
                median_error_px=float(np.median(
                    np.linalg.norm(errors, axis=1))),
                mean_offset_px=errors.mean(axis=0).tolist()))
    out = dict(command="python analysis/lens_study.py --render-accuracy",
               views=views, rows=rows, machine=Remeasure(machine),
               wall_time_s=time.perf_counter() - start)
    path.write_text(JsonText(out))
    return out


def RedrawFigure(folder: Path):
    """lens_study.png again from the folder's results.json."""
    import json
    rows = json.loads((Path(folder) / "results.json").read_text())["rows"]
    Figure(rows, Path(folder) / "lens_study.png")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="analysis/results/lens")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--sources", nargs="+", default=None,
                        choices=["ground_truth", "rendered"],
                        help="the grid's sources (default both); with "
                        "--cameras (default rendered)")
    parser.add_argument("--quick", action="store_true",
                        help="one grid point per source, or a short timing "
                        "(a smoke run)")
    parser.add_argument("--cameras", action="store_true",
                        help="the shipped real cameras instead of the grid")
    parser.add_argument("--estimator-step", action="store_true",
                        help="time one estimator step, estimate against "
                        "centre (estimator_step.json)")
    parser.add_argument("--render-accuracy", action="store_true",
                        help="the detector's corner error on each shipped "
                        "camera's render (render_accuracy.json)")
    parser.add_argument("--sweep-targets", metavar="SWEEP_DIR",
                        help="the targets over a `uam-drake sweep --lens "
                        "random` folder (its targets.json)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.cameras:
        for source in args.sources or ["rendered"]:
            RunCameras(out, args.jobs, source)
        return
    if args.estimator_step:
        EstimatorStep(out / "estimator_step.json",
                      *((20, 2) if args.quick else ()))
        return
    if args.sweep_targets:
        print(JsonText(SweepTargets(Path(args.sweep_targets))))
        return
    if args.render_accuracy:
        print(JsonText(RenderAccuracy(out / "render_accuracy.json",
                                      *((3,) if args.quick else ()))))
        return
    machine = MachineInfo()
    start = time.perf_counter()
    cases = Cases(args.sources or ["ground_truth", "rendered"], args.quick)
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        rows = pool.map(_case, cases, chunksize=1)
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / "table.md").write_text(Table(rows))
    (out / "results.json").write_text(JsonText(dict(
        machine=Remeasure(machine), wall_time_s=time.perf_counter() - start,
        direction=DIRECTION.tolist(), k2_when_distorted=K2, rows=rows)))
    Figure(rows, out / "lens_study.png")
    print(Table(rows))


if __name__ == "__main__":
    main()
