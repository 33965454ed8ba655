"""Table II and Fig. 5 under the paper's protocol (Sec. V-B): "multiple
realizations ... for varying initial conditions and final desired
configurations", stopped by the paper's rule (the true camera error under
5 cm and 0.026 rad), for the stacks S, S+G, S+G+L (hierarchical) and the
weighted sum of S+G+L, every variant on the same draws.

Each realization k (seed k) draws, around the default mission
(:func:`PaperDraw`; the ranges in ``RANGES``):

- the desired camera pose: the camera looking at the rig's aim point
  (0.15 m above the rig's origin) along the optical axis of a level hover
  with the arm at mid-range, from ``goal_distance`` [m], the base's
  heading turned by ``goal_yaw_deg`` about the vertical through the aim,
  the camera shifted by up to ``goal_shift`` [m] per axis;
- the servo's start: the approach waypoint the same way from
  ``start_distance`` [m] and ``start_yaw_deg``, moved by up to
  ``waypoint_shift`` [m] per axis;
- the take-off point: moved by up to ``takeoff_shift`` [m] in x and y and
  ``takeoff_yaw_deg`` of heading.

The vehicle can reach these: the waypoint and the goal are level-hover
base poses at 0.5–1.8 m from the rig with the rig on the optical axis, so
the rig is in view where the servo starts and at the goal. Each mission
stops at convergence (``--stop target`` of ``uam-drake sweep``: the hold
and the landing are not flown). "hierarchical" is the S+G+L row itself
(the same draws and law), not a second run of it. Writes ``results.csv``
(one row per run), ``results.json`` (per variant; the paper's Table II
beside), ``table.md``, ``report.md`` and ``fig5_time_vs_realization.png``
(the paper's Fig. 5 layout: time to target against the realization, the
weighted sum against the hierarchy).

    python analysis/paper_protocols.py [--runs 20] [--jobs 2]
        [--out analysis/results/paper_table2] [--smoke]

``--smoke`` (analysis/reproduce.py --smoke): missions of 3 simulated
seconds (nothing converges; the files come out).
"""

import argparse
import copy
import csv
import multiprocessing
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.math import RigidTransform, RollPitchYaw  # noqa: E402

from uam_drake.analysis.sweep import (  # noqa: E402
    StopPhase, StopSuccess, _camera_in_body)
from uam_drake.geometry import Pose  # noqa: E402
from uam_drake.logfile import JsonText  # noqa: E402
from uam_drake.scenario import LoadScenario, WithFeatureSource  # noqa: E402

#: The paper's Table II, time to target mean ± std [s] (Sec. V-B).
PAPER = {"S": (42.1, 17.4), "S+G": (30.0, 12.8), "S+G+L": (29.0, 11.9),
         "weighted_sum": (85.4, 46.6), "hierarchical": (51.0, 21.5)}

#: The ranges of the draws (uniform).
RANGES = dict(
    goal_distance=(0.5, 0.8),       # camera–aim distance at the goal [m]
    goal_yaw_deg=(-30.0, 30.0),     # heading about the aim's vertical [deg]
    goal_shift=0.05,                # camera shift per axis at the goal [m]
    start_distance=(1.0, 1.8),      # camera–aim distance at the waypoint [m]
    start_yaw_deg=(-35.0, 35.0),    # heading about the aim's vertical [deg]
    waypoint_shift=0.15,            # waypoint shift per axis [m]
    takeoff_shift=0.5,              # take-off point shift in x and y [m]
    takeoff_yaw_deg=30.0,           # take-off heading change [deg]
)

#: variant → controller patch (tasks, law).
VARIANTS = {
    "S": dict(tasks=["S"], law="hierarchical"),
    "S+G": dict(tasks=["S", "G"], law="hierarchical"),
    "S+G+L": dict(tasks=["S", "G", "L"], law="hierarchical"),
    "weighted_sum": dict(tasks=["S", "G", "L"], law="weighted_sum"),
}

_X_BC = {}


def PaperDraw(base, seed: int):
    """The realization ``seed`` of the protocol (module docstring): a copy
    of ``base`` with its desired camera pose, waypoint and take-off drawn
    from ``RANGES``."""
    scenario = copy.deepcopy(base)
    scenario.seed = int(seed)
    rng = np.random.default_rng([int(seed), 0x7AB2])
    key = base.station.uam_model
    if key not in _X_BC:
        _X_BC[key] = _camera_in_body(base)
    X_BC = _X_BC[key]
    X_WT = base.station.target_pose.ToRigidTransform()
    aim = X_WT.multiply([0.0, 0.0, 0.15])
    axis_B = X_BC.rotation().matrix()[:, 2]
    yaw0 = -np.arctan2(axis_B[1], axis_B[0])

    def looking(distance, yaw_deg, shift):
        R = RollPitchYaw(0.0, 0.0, yaw0 + np.deg2rad(yaw_deg)
                         ).ToRotationMatrix()
        p_WC = aim + shift - distance * (R.matrix() @ axis_B)
        X_WB = RigidTransform(R, p_WC - R.matrix() @ X_BC.translation())
        return X_WB, X_WB.multiply(X_BC)

    r = RANGES
    _, X_WCd = looking(rng.uniform(*r["goal_distance"]),
                       rng.uniform(*r["goal_yaw_deg"]),
                       rng.uniform(-r["goal_shift"], r["goal_shift"], 3))
    X_TCd = X_WT.inverse().multiply(X_WCd)
    scenario.servo.desired_camera_pose = Pose(
        translation=list(map(float, X_TCd.translation())),
        rpy_deg=list(map(float, np.rad2deg(
            RollPitchYaw(X_TCd.rotation()).vector()))))
    X_WB_view, _ = looking(rng.uniform(*r["start_distance"]),
                           rng.uniform(*r["start_yaw_deg"]), np.zeros(3))
    waypoint = X_WB_view.translation() + rng.uniform(
        -r["waypoint_shift"], r["waypoint_shift"], 3)
    scenario.mission.waypoints = [list(map(float, waypoint))]
    scenario.mission.waypoint_yaw_deg = [float(np.rad2deg(RollPitchYaw(
        X_WB_view.rotation()).yaw_angle()))]
    start = np.asarray(base.station.initial_base_position, dtype=float)
    start[:2] += rng.uniform(-r["takeoff_shift"], r["takeoff_shift"], 2)
    scenario.station.initial_base_position = list(map(float, start))
    scenario.station.initial_yaw_deg = float(
        base.station.initial_yaw_deg
        + rng.uniform(-r["takeoff_yaw_deg"], r["takeoff_yaw_deg"]))
    return scenario


def _run(args):
    """One realization of one variant → its row."""
    from uam_drake.mission.diagram import RunMission
    features, seed, variant, duration = args
    scenario = PaperDraw(WithFeatureSource(LoadScenario(), features), seed)
    scenario.controller.tasks = list(VARIANTS[variant]["tasks"])
    scenario.controller.law = VARIANTS[variant]["law"]
    row = dict(variant=variant, seed=seed)
    try:
        summary = RunMission(scenario, duration=duration,
                             stop_phase=StopPhase("target")).summary()
    except Exception as e:              # a crash is a row, not an abort
        return dict(row, status=f"crashed: {e}", success=False)
    return dict(row, status="ok",
                success=StopSuccess(summary, "target", scenario.success),
                time_to_target=float(summary["time_to_target"]),
                final_position_error=float(summary["final_position_error"]),
                final_orientation_error=float(
                    summary["final_orientation_error"]),
                collisions=int(summary["collisions"]),
                aborted=bool(summary["aborted"]))


def Stats(rows) -> dict:
    """Runs, success rate and time to target over the successful runs."""
    times = [r["time_to_target"] for r in rows if r["success"]]
    return dict(runs=len(rows),
                success_rate=sum(r["success"] for r in rows)
                / max(len(rows), 1),
                time_mean=float(np.mean(times)) if times else None,
                time_std=float(np.std(times)) if times else None,
                crashed=sum(r["status"] != "ok" for r in rows))


def _time(value):
    return "—" if value is None else f"{value:.1f}"


def Table(stats: dict) -> str:
    lines = ["| variant | runs | success | time to target [s] | paper [s] |",
             "|---|---|---|---|---|"]
    for name in ("S", "S+G", "S+G+L", "weighted_sum", "hierarchical"):
        s = stats[name]
        ours = (f"{_time(s['time_mean'])} ± {_time(s['time_std'])}"
                if s["time_mean"] is not None else "—")
        lines.append(f"| {name} | {s['runs']} | {s['success_rate']:.0%} | "
                     f"{ours} | {PAPER[name][0]} ± {PAPER[name][1]} |")
    return "\n".join(lines) + "\n"


def Fig5(rows, path: Path):
    """Time to target against the realization, weighted sum vs hierarchy
    (failed runs marked at the bottom)."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for variant, label, marker in (("weighted_sum", "weighted sum", "s"),
                                   ("S+G+L", "hierarchical", "o")):
        mine = sorted((r for r in rows if r["variant"] == variant),
                      key=lambda r: r["seed"])
        k = [r["seed"] for r in mine if r["success"]]
        t = [r["time_to_target"] for r in mine if r["success"]]
        ax.plot(k, t, marker + "-", ms=4, lw=0.8, label=label)
        failed = [r["seed"] for r in mine if not r["success"]]
        ax.plot(failed, [0.0] * len(failed), marker, mfc="none",
                color=ax.lines[-1].get_color(), ms=6,
                label=f"{label}: failed")
    ax.set_xlabel("realization")
    ax.set_ylabel("time to target [s]")
    ax.set_title("Fig. 5: weighted sum vs hierarchical (S+G+L)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=20,
                        help="realizations (seeds 0..RUNS-1)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--features", default="ground_truth",
                        choices=["ground_truth", "rendered"])
    parser.add_argument("--out", default="analysis/results/paper_table2")
    parser.add_argument("--smoke", action="store_true",
                        help="missions of 3 s (a toy run)")
    args = parser.parse_args()
    if args.runs < 1 or args.jobs < 1:
        parser.error("--runs and --jobs must be at least 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    duration = 3.0 if args.smoke else None
    work = [(args.features, seed, variant, duration)
            for variant in VARIANTS for seed in range(args.runs)]
    if args.jobs == 1:
        rows = [_run(w) for w in work]
    else:
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            rows = pool.map(_run, work, chunksize=1)
    keys = sorted({k for r in rows for k in r})
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    stats = {v: Stats([r for r in rows if r["variant"] == v])
             for v in VARIANTS}
    stats["hierarchical"] = dict(stats["S+G+L"])
    results = dict(variants=stats, paper=PAPER, ranges=RANGES,
                   runs=args.runs, features=args.features,
                   stop="target", seconds=time.perf_counter() - start)
    (out / "results.json").write_text(JsonText(results))
    table = Table(stats)
    (out / "table.md").write_text(table)
    Fig5(rows, out / "fig5_time_vs_realization.png")
    ranges = ", ".join(f"{k} {v}" for k, v in RANGES.items())
    (out / "report.md").write_text("\n".join([
        "# Table II and Fig. 5 under the paper's protocol", "",
        f"Produced by `python analysis/paper_protocols.py --runs "
        f"{args.runs}` ({args.features.replace('_', ' ')} features, "
        f"{results['seconds']:.0f} s). Realization k draws the desired "
        "camera pose, the servo's start and the take-off point "
        f"(analysis/paper_protocols.py, RANGES: {ranges}); every variant "
        "flies the same draws; each mission stops at convergence and "
        "succeeds when the true error is under 5 cm and 0.026 rad there. "
        "The hierarchical row is the S+G+L row.", "", table,
        "![](fig5_time_vs_realization.png)", ""]))
    print(table)


if __name__ == "__main__":
    main()
