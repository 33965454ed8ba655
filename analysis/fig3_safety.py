"""The paper's Fig. 3 (the safety task) in two geometries and two readings
of the activation (uam_drake/analysis/fig3.py):

- ``paper``: an obstacle appears, during the servo, 0.2 m to the left of
  the vehicle (+y_B) at the middle of its expected path (from the same
  mission without it), inflation radius 0.5 m;
- ``head_on``: a static pole 0.2 m left of the middle of the base's straight
  path (analysis/paper_uam_experiments.py's Fig. 3), the harder case;

each with ``controller.safety.activation`` "direction" (the default: the
one-row task blocks the direction H d_o) and "per_axis" (every clamped
axis blocked). Measures which body DoF the activation blocks, the time to
target, the minimum distance from B and the collisions; plots Fig. 3a
(base position errors, grey where the safety task is active) and Fig. 3b
(the servo task's velocities). Writes results.json, report.md and PNGs.

    python analysis/fig3_safety.py [--jobs 2] [--out analysis/results/fig3]
        [--smoke]

``--smoke`` (analysis/reproduce.py --smoke): the paper case with the
default reading only.
"""

import argparse
import multiprocessing
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from uam_drake.analysis.fig3 import (  # noqa: E402
    BlockedShares, Fig3Base, Fig3Mission, Fig3Path, HeadOnObstacle,
    MiddleOfPath, PaperObstacle)
from uam_drake.logfile import JsonText  # noqa: E402

READINGS = ("direction", "per_axis")
# The paper case's sphere sits this far below B [m]: at B's height it is
# under the left rotor disc (1.8 cm below it) and the descending vehicle
# strikes it 0.1 s after it appears (measured: a collision, `uam::disc`).
PAPER_HEIGHT = -0.06


def _run(args):
    """One mission → the numbers and curves of the report."""
    from uam_drake.control.supervisor import HOLD, PRECISION, SERVO
    from uam_drake.control.task_priority import (
        TASK_VELOCITY_SLOTS, UnpackDiagnostics)
    from uam_drake.mission.diagram import RunMission
    case, reading, obstacle = args
    base = Fig3Base(activation=reading)
    path = Fig3Path(base)
    scenario = Fig3Mission(base, path)
    scenario.station.obstacles = [obstacle] if obstacle is not None else []
    result = RunMission(scenario)
    summary = result.summary()
    activation = np.array([UnpackDiagnostics(d)["safety_activation"]
                           for d in result.diagnostics])
    shares = BlockedShares(result, scenario.controller.safety.axis_threshold,
                           reading)
    # The statistics cover the servo (servo, hold, precision hold): the
    # controller's activation; the landing's safety filter is not Fig. 3.
    servo = np.isin(result.phase, (SERVO, HOLD, PRECISION))
    activation = np.where(servo, activation, 0.0)
    shares[~servo] = 0.0
    full = activation >= 0.999
    nullity = [next((lv["nullity"] for lv in UnpackDiagnostics(d)["levels"]
                     if lv["task"] == "I"), None)
               for d in result.diagnostics[full]]
    present = result.obstacle_distance < 4.99
    c, s = np.cos(path.heading), np.sin(path.heading)
    R_BW = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    error_B = (result.state[:, 4:7] - path.near) @ R_BW.T
    servo_velocity = result.task_velocities[:, TASK_VELOCITY_SLOTS.index(
        "S")]
    return dict(
        case=case, reading=reading, summary=summary,
        active_seconds=float(np.sum(activation > 0.0)
                             * (result.time[1] - result.time[0])),
        first_active=(float(result.time[np.flatnonzero(activation > 0)[0]])
                      if (activation > 0).any() else None),
        blocked_share_mean=(shares[full] / 1.0).mean(axis=0).tolist()
        if full.any() else None,
        blocked_share_max=shares.max(axis=0).tolist(),
        blocked_share_first=(shares[np.flatnonzero(full)[0]].tolist()
                             if full.any() else None),
        safety_nullity=sorted(set(n for n in nullity if n is not None)),
        min_distance_present=(float(result.obstacle_distance[present].min())
                              if present.any() else None),
        time=result.time.tolist(), activation=activation.tolist(),
        error_B=error_B.tolist(), servo_velocity=servo_velocity.tolist(),
        servo=servo.tolist())


def _spans(ax, t, activation):
    on = np.asarray(activation) > 0.0
    starts = np.flatnonzero(on & ~np.r_[False, on[:-1]])
    ends = np.flatnonzero(on & ~np.r_[on[1:], False])
    for k, (a, b) in enumerate(zip(starts, ends)):
        ax.axvspan(t[a], t[b], color="0.85", zorder=0,
                   label="safety task active" if k == 0 else None)


def _figures(runs, case, out: Path):
    mine = [r for r in runs if r["case"] == case]
    fig_a, axes_a = plt.subplots(1, len(mine), sharey=True,
                                 figsize=(6 * len(mine), 3.8), squeeze=False)
    fig_b, axes_b = plt.subplots(2, len(mine), sharex="col",
                                 figsize=(6 * len(mine), 5.6), squeeze=False)
    for col, run in enumerate(mine):
        t = np.array(run["time"])
        e = np.array(run["error_B"])
        v = np.array(run["servo_velocity"])
        ax = axes_a[0, col]
        _spans(ax, t, run["activation"])
        for k, name in enumerate(("x_B", "y_B", "z_B")):
            ax.plot(t, e[:, k], label=f"e_{name}")
        ax.set_title(f"{run['reading']}: "
                     + ("converged" if run["summary"]["supervisor_success"]
                        else "aborted"), fontsize=10)
        ax.set_xlabel("time [s]")
        ax.legend(fontsize=7)
        for row, (sl, names) in enumerate((
                (slice(0, 4), ("ν_x", "ν_y", "ν_z", "ω_z")),
                (slice(4, 10), tuple(f"q̇_{i}" for i in range(1, 7))))):
            ax = axes_b[row, col]
            _spans(ax, t, run["activation"])
            for k, name in zip(range(sl.start, sl.stop), names):
                ax.plot(t, v[:, k], label=name, lw=1)
            ax.legend(fontsize=7, ncol=3)
        axes_b[0, col].set_title(run["reading"], fontsize=10)
        axes_b[1, col].set_xlabel("time [s]")
    axes_a[0, 0].set_ylabel("base position − goal, in B at the goal [m]")
    axes_b[0, 0].set_ylabel("servo task: base [m/s, rad/s]")
    axes_b[1, 0].set_ylabel("servo task: arm [rad/s]")
    title = dict(paper="obstacle appearing 0.2 m left of the vehicle",
                 head_on="static pole 0.2 m left of the path's middle")[case]
    fig_a.suptitle(f"Fig. 3a ({title}): position errors; grey: safety task "
                   "active")
    fig_b.suptitle(f"Fig. 3b ({title}): the servo task's velocities "
                   "N_I J_S^# σ̃_S; grey: safety task active")
    for fig, name in ((fig_a, f"fig3a_{case}.png"),
                      (fig_b, f"fig3b_{case}.png")):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)


def _shares(values):
    if values is None:
        return "—"
    return " / ".join(f"{v:.2f}" for v in values)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default="analysis/results/fig3")
    parser.add_argument("--smoke", action="store_true",
                        help="the paper case, default reading (a toy run)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    from uam_drake.mission.diagram import RunMission
    base = Fig3Base()
    path = Fig3Path(base)
    baseline = RunMission(Fig3Mission(base, path))
    t_mid, p_mid, yaw_mid = MiddleOfPath(baseline, path)
    paper = PaperObstacle(t_mid, p_mid, yaw_mid, PAPER_HEIGHT)
    head_on = HeadOnObstacle(path)
    geometries = (("paper", paper), ("head_on", head_on))
    cases = [(case, reading, obstacle)
             for case, obstacle in geometries[:1 if args.smoke else 2]
             for reading in READINGS[:1 if args.smoke else 2]]
    if args.jobs == 1:
        runs = [_run(c) for c in cases]
    else:
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            runs = pool.map(_run, cases)
    for case in sorted({r["case"] for r in runs}):
        _figures(runs, case, out)
    base_summary = baseline.summary()
    results = dict(
        baseline=dict(time_to_target=base_summary["time_to_target"],
                      collisions=base_summary["collisions"],
                      collision_events=base_summary["collision_events"]),
        paper_obstacle=dict(appear_time=t_mid, p_WB=p_mid.tolist(),
                            yaw_deg=float(np.rad2deg(yaw_mid)),
                            centre=paper.pose.translation,
                            radius=paper.size[0], height=PAPER_HEIGHT),
        head_on_obstacle=dict(centre=head_on.pose.translation,
                              radius=head_on.size[0]),
        runs=[{k: v for k, v in r.items() if k not in (
            "time", "activation", "error_B", "servo_velocity", "servo")}
            for r in runs],
        seconds=time.perf_counter() - start)
    (out / "results.json").write_text(JsonText(results))

    lines = [
        "# Fig. 3: the safety task", "",
        "Produced by `python analysis/fig3_safety.py` (ground-truth "
        f"features, stack I, S, G, L, {results['seconds']:.0f} s). A servo "
        "from 2.2 m to 0.6 m from the rig along the camera's optical axis "
        "(the base descends as it approaches), inflation radius r_I = "
        "0.5 m (the task engages at r_I + 0.15 m).", "",
        f"- **paper**: a sphere (radius {paper.size[0]:g} m) appears at "
        f"t = {t_mid:.2f} s, when the servoing base of the same mission "
        "without it is nearest the middle of its path, its nearest point "
        "0.2 m to the left (+y_B) of B and its centre "
        f"{-PAPER_HEIGHT:g} m below B (at B's height it lies 1.8 cm under "
        "the left rotor disc and the descending vehicle strikes it).",
        "- **head_on**: a static pole (radius 0.03 m) 0.2 m left of the "
        "middle of the base's straight path.", "",
        "Blocked share of body axis x / y / z: per_axis, the clamped axes "
        "h_k; direction, u_k² of the blocked unit direction "
        "u = H d_o/‖H d_o‖ (N_I leaves 1 − u_k² of axis k) — at the first "
        "fully active sample, the mean over the fully active samples, and "
        "the maximum, over the servo (servo, hold and precision-hold "
        "phases; \"active\" likewise). Time to target from the servo's "
        "start (baseline "
        f"without obstacle: {base_summary['time_to_target']:.1f} s).", "",
        "| case | reading | servo | time to target [s] | min distance B–"
        "obstacle [m] | active [s] | blocked x/y/z first | mean | max | "
        "dim of the blocked subspace | collisions (all; landing incl.) |",
        "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        s = r["summary"]
        lines.append(
            f"| {r['case']} | {r['reading']} | "
            f"{'converged' if s['supervisor_success'] else 'aborted'} | "
            + (f"{s['time_to_target']:.1f}" if s["supervisor_success"]
               else "—")
            + f" | {r['min_distance_present']:.3f} | "
            f"{r['active_seconds']:.2f} | "
            f"{_shares(r['blocked_share_first'])} | "
            f"{_shares(r['blocked_share_mean'])} | "
            f"{_shares(r['blocked_share_max'])} | "
            f"{', '.join(str(10 - n) for n in r['safety_nullity'])} | "
            f"{s['collisions']}: "
            + ", ".join(f"{e['a']}–{e['b']} at {e['time']:.1f} s"
                        for e in s["collision_events"]) + " |")
    lines += ["", "![](fig3a_paper.png)", "", "![](fig3b_paper.png)", "",
              "![](fig3a_head_on.png)", "", "![](fig3b_head_on.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
