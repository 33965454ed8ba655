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
(the servo task's velocities) over the whole mission (fig3a_CASE.png,
fig3b_CASE.png) and over the servo window as the paper plots them, from
the servo's start to the target reached or the abort, in time since the
servo started (fig3a_CASE_servo.png, fig3b_CASE_servo.png). Writes
results.json, report.md and PNGs.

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
from uam_drake.analysis.paper_figures import (  # noqa: E402
    InWindow, ServoWindow)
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
    window = ServoWindow(result.time, result.phase)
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
        servo=servo.tolist(), window=[window.start, window.stop])


def Fig3Series(run: dict, servo_window: bool = False):
    """The plotted series of one run of :func:`_run`: (time [s], safety
    activation, base position error in B at the goal (n, 3) [m], the servo
    task's velocities (n, 10)); with ``servo_window`` only the servo's
    samples (paper_figures.ServoWindow: its start to the target reached or
    the abort) and the time since the servo started, else the whole
    mission in mission time."""
    series = (run["activation"], run["error_B"], run["servo_velocity"])
    if not servo_window:
        return (np.asarray(run["time"], float),) + tuple(
            np.asarray(v, float) for v in series)
    window = slice(*run["window"])
    return tuple(np.asarray(v, float) for v in InWindow(
        run["time"], window, *series))


def _spans(ax, t, activation):
    on = np.asarray(activation) > 0.0
    starts = np.flatnonzero(on & ~np.r_[False, on[:-1]])
    ends = np.flatnonzero(on & ~np.r_[on[1:], False])
    for k, (a, b) in enumerate(zip(starts, ends)):
        ax.axvspan(t[a], t[b], color="0.85", zorder=0,
                   label="safety task active" if k == 0 else None)


def _figures(runs, case, out: Path, servo_window: bool = False):
    mine = [r for r in runs if r["case"] == case]
    fig_a, axes_a = plt.subplots(1, len(mine), sharey=True,
                                 figsize=(6 * len(mine), 3.8), squeeze=False)
    fig_b, axes_b = plt.subplots(2, len(mine), sharex="col",
                                 figsize=(6 * len(mine), 5.6), squeeze=False)
    for col, run in enumerate(mine):
        t, activation, e, v = Fig3Series(run, servo_window)
        xlabel = ("time since the servo started [s]" if servo_window
                  else "time [s]")
        ax = axes_a[0, col]
        _spans(ax, t, activation)
        for k, name in enumerate(("x_B", "y_B", "z_B")):
            ax.plot(t, e[:, k], label=f"e_{name}")
        ax.set_title(f"{run['reading']}: "
                     + ("converged" if run["summary"]["supervisor_success"]
                        else "aborted"), fontsize=10)
        ax.set_xlabel(xlabel)
        ax.legend(fontsize=7)
        for row, (sl, names) in enumerate((
                (slice(0, 4), ("ν_x", "ν_y", "ν_z", "ω_z")),
                (slice(4, 10), tuple(f"q̇_{i}" for i in range(1, 7))))):
            ax = axes_b[row, col]
            _spans(ax, t, activation)
            for k, name in zip(range(sl.start, sl.stop), names):
                ax.plot(t, v[:, k], label=name, lw=1)
            ax.legend(fontsize=7, ncol=3)
        axes_b[0, col].set_title(run["reading"], fontsize=10)
        axes_b[1, col].set_xlabel(xlabel)
    axes_a[0, 0].set_ylabel("base position − goal, in B at the goal [m]")
    axes_b[0, 0].set_ylabel("servo task: base [m/s, rad/s]")
    axes_b[1, 0].set_ylabel("servo task: arm [rad/s]")
    title = dict(paper="obstacle appearing 0.2 m left of the vehicle",
                 head_on="static pole 0.2 m left of the path's middle")[case]
    span = ("over the servo, its start to the target reached or the abort"
            if servo_window else "over the mission")
    fig_a.suptitle(f"Fig. 3a ({title}): position errors\n{span}; grey: "
                   "safety task active")
    fig_b.suptitle(f"Fig. 3b ({title}): the servo task's velocities "
                   f"N_I J_S^# σ̃_S\n{span}; grey: safety task active")
    suffix = "_servo" if servo_window else ""
    for fig, name in ((fig_a, f"fig3a_{case}{suffix}.png"),
                      (fig_b, f"fig3b_{case}{suffix}.png")):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)


def _window_times(run):
    """[first, last] mission time of the run's servo window [s] (None: no
    servo)."""
    start, stop = run["window"]
    return ([run["time"][start], run["time"][stop - 1]] if stop > start
            else None)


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
        _figures(runs, case, out, servo_window=True)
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
            "time", "activation", "error_B", "servo_velocity", "servo",
            "window")} | dict(servo_window=_window_times(r)) for r in runs],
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
    lines += [
        "", "The paper's Fig. 3 comes from its simulation (ROS/Gazebo, "
        "Sec. V-B), not from its real robot (Sec. VI: its Figs. 6–9); what "
        "stands in for each of the paper's figures here: "
        "analysis/results/paper_uam/report.md.", "",
        "Each case twice: over the servo window as the paper plots it "
        "(`*_servo.png`: time since the servo started, up to the target "
        "reached or the abort; the precision hold and the landing left "
        "out) and over the whole mission (mission time). Fig. 3a: B's "
        "position minus its position at the goal, in B's frame at the "
        "goal; Fig. 3b: the servo task's term N_I J_S^# σ̃_S of the command, "
        "the quadrotor's ν_x, ν_y, ν_z, ω_z (top) and the arm's "
        "q̇_1…q̇_6 (bottom); one column per reading of the activation; "
        "grey where the safety task is active. Servo windows [s of "
        "mission time]: "
        + "; ".join(f"{r['case']} {r['reading']} "
                    + ("—" if w is None else f"{w[0]:.2f}–{w[1]:.2f}")
                    for r, w in ((r, _window_times(r)) for r in runs))
        + "."]
    for case in sorted({r["case"] for r in runs}, reverse=True):
        lines += ["", f"### {case}: the servo window", "",
                  f"![](fig3a_{case}_servo.png)", "",
                  f"![](fig3b_{case}_servo.png)", "",
                  f"### {case}: the whole mission", "",
                  f"![](fig3a_{case}.png)", "", f"![](fig3b_{case}.png)"]
    lines += [""]
    (out / "report.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
