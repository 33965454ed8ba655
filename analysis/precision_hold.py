"""The precision hold of the default mission (calm air): hold precision and
time to target with the constant and the adaptive servo gain, with and
without the hold's settling, and a breakdown of the true camera error over
the hold (along the optical axis vs across it, its trend, the focal
estimate's share, the supervisor's estimate against the truth). Writes
``results.json`` and ``report.md``.

    python analysis/precision_hold.py [--out out/precision_hold]
        [--features rendered|ground_truth ...] [--scenario realistic.yaml]
        [--smoke]

``--smoke`` (analysis/reproduce.py --smoke): the first case only, its
mission ended after 3 simulated seconds.

About 5 min on 2 cores for the rendered cases alone.
"""

import argparse
import time
from pathlib import Path

import numpy as np

from uam_drake.control.supervisor import MissionState, PRECISION
from uam_drake.geometry import vector_to_pose
from uam_drake.mission.diagram import RunMission
from uam_drake.mission.outputs import TargetPoints
from uam_drake.scenario import LoadScenario, WithFeatureSource
from uam_drake.logfile import JsonText

#: name → (adaptive gain on, patch of the mission config)
CASES = {
    "constant gain": (False, {}),
    "adaptive gain": (True, {}),
    "constant gain, no settling": (False, {"hold_settle_timeout": 0.0}),
    "adaptive gain, no settling": (True, {"hold_settle_timeout": 0.0}),
}


def _rms(x):
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def HoldBreakdown(result, scenario) -> dict:
    """The true camera position error over the hold split into its part
    along the desired optical axis (depth) and across it, in the first and
    second half of the hold; the depth error a focal-estimate error
    predicts (Z·(α̂/α − 1), UPnP's scale ambiguity); the supervisor's
    estimated position error against the true one."""
    final = MissionState.from_vector(result.mission_state[-1])
    held = (result.phase == PRECISION) & (result.time >= final.hold_start)
    if final.hold_start < 0 or not held.any():
        return {}
    X_WT = scenario.station.target_pose.ToRigidTransform()
    X_WCd = X_WT.multiply(scenario.servo.desired_camera_pose
                          .ToRigidTransform())
    p_CdC = np.array([X_WCd.inverse().multiply(vector_to_pose(x))
                      .translation() for x in result.camera_pose[held]])
    p_CdT = X_WCd.inverse().multiply(X_WT).multiply(
        TargetPoints(scenario).T).T
    depth = float(np.mean(p_CdT[:, 2]))       # mean target depth at the goal
    focal = result.focal_length[held] / result.focal_length_true - 1.0
    estimate = result.error_estimate[held, 0]
    half = len(p_CdC) // 2
    # The base's speed v_WB (UAM state columns 22–24): the servo task's
    # self-motion, driven by the lower tasks, goes on during the hold.
    base_speed = np.linalg.norm(result.state[held, 22:25], axis=1)
    return dict(
        rms_base_speed=_rms(base_speed),
        rms_depth_error=_rms(p_CdC[:, 2]),
        rms_lateral_error=_rms(np.linalg.norm(p_CdC[:, :2], axis=1)),
        rms_position_error_first_half=_rms(np.linalg.norm(p_CdC[:half],
                                                          axis=1)),
        rms_position_error_second_half=_rms(np.linalg.norm(p_CdC[half:],
                                                           axis=1)),
        rms_focal_error_relative=_rms(focal),
        rms_depth_error_from_focal=_rms(depth * focal),
        rms_estimated_position_error=_rms(estimate[estimate >= 0]),
        rms_estimate_minus_true=_rms(estimate[estimate >= 0]
                                     - result.position_error[held][
                                         estimate >= 0]))


KEYS = ("success", "time_to_target", "final_position_error",
        "final_orientation_error", "hold_settle_time", "hold_duration",
        "hold_rms_position_error", "hold_rms_orientation_error",
        "hold_max_position_error", "hold_max_orientation_error",
        "wind_speed_mean", "mission_time")


def Table(results: dict) -> list:
    """The report's table (Markdown lines) of results.json's rows."""
    lines = ["| case | success | time to target [s] | settling [s] | "
             "hold RMS pos. [mm] | hold max pos. [mm] | hold RMS orient. "
             "[mrad] | depth / lateral RMS [mm] | 1st / 2nd half RMS [mm] "
             "| depth from α̂ error RMS [mm] | estimate − true RMS [mm] | "
             "base speed RMS [mm/s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        mm = lambda k: f"{1000 * r[k]:.1f}" if k in r else "—"  # noqa: E731
        lines.append(
            f"| {name} | {r['success']} | {r['time_to_target']:.2f} | "
            f"{r['hold_settle_time']:.2f} | {mm('hold_rms_position_error')}"
            f" | {mm('hold_max_position_error')} | "
            f"{1000 * r['hold_rms_orientation_error']:.2f} | "
            f"{mm('rms_depth_error')} / {mm('rms_lateral_error')} | "
            f"{mm('rms_position_error_first_half')} / "
            f"{mm('rms_position_error_second_half')} | "
            f"{mm('rms_depth_error_from_focal')} | "
            f"{mm('rms_estimate_minus_true')} | {mm('rms_base_speed')} |")
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/precision_hold")
    parser.add_argument("--features", nargs="+", default=["rendered"],
                        choices=["rendered", "ground_truth"])
    parser.add_argument("--scenario", default=None,
                        help="base scenario (default: default.yaml)")
    parser.add_argument("--pixel-std", type=float, default=None,
                        help="override noise.pixel_std (ground truth)")
    parser.add_argument("--tasks", default=None,
                        help="override controller.tasks, e.g. I+S")
    parser.add_argument("--smoke", action="store_true",
                        help="one case, 3 s (a toy run)")
    args = parser.parse_args()
    cases = dict(list(CASES.items())[:1]) if args.smoke else CASES
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for features in args.features:
        for name, (adaptive, patch) in cases.items():
            scenario = WithFeatureSource(LoadScenario(args.scenario),
                                         features)
            scenario.servo.adaptive_gain.enabled = adaptive
            if args.pixel_std is not None:
                scenario.noise.pixel_std = args.pixel_std
            if args.tasks is not None:
                scenario.controller.tasks = args.tasks.split("+")
            for key, value in patch.items():
                setattr(scenario.mission, key, value)
            start = time.perf_counter()
            result = RunMission(scenario,
                                duration=3.0 if args.smoke else None)
            wall = time.perf_counter() - start
            summary = result.summary()
            row = {k: summary[k] for k in KEYS}
            row.update(HoldBreakdown(result, scenario), wall_seconds=wall)
            results[f"{features}, {name}"] = row
            print(f"{features}, {name}: hold RMS "
                  f"{1000 * row['hold_rms_position_error']:.1f} mm, "
                  f"{1000 * row['hold_rms_orientation_error']:.2f} mrad; "
                  f"time to target {row['time_to_target']:.2f} s")
    (out / "results.json").write_text(JsonText(results))
    lines = Table(results)
    notes = [args.scenario or ""]
    if args.pixel_std is not None:
        notes.append(f"pixel_std {args.pixel_std:g}")
    if args.tasks:
        notes.append(f"tasks {args.tasks}")
    title = ("# Precision hold (written by analysis/precision_hold.py"
             + "".join(f", {n}" for n in notes if n) + ")")
    (out / "report.md").write_text(title + "\n\n" + "\n".join(lines)
                                   + "\n")
    print(f"wrote {out}/results.json, report.md")


if __name__ == "__main__":
    main()
