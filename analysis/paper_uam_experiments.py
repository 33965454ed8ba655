"""The paper's UAM experiments (Sec. V-B), criteria 5 cm and 0.026 rad:

- Table II / Fig. 4: time to target and the camera position error over
  time for the task stacks S, S+G, S+G+L (hierarchical), over seeded random
  missions;
- Table II / Fig. 5: weighted sum (ref. [28]) vs hierarchical, S+G+L;
- Fig. 3: the safety task with an obstacle 0.2 m beside the expected path
  and a 0.5 m inflation radius (grey: task active); the minimum distance;
- Fig. 7: the arm's gravity torque on the base, ‖m_arm g p^i_Gxy‖, with and
  without G; Fig. 8: the normalized joint-limit error σ_L with and without
  L;
- Figs. 8 and 9 of the paper's real flights (Sec. VI) from the log of one
  simulated mission of the default scenario (stack I, S, G, L): the arm's
  joints against their limits and the joint-limit task's desired
  configuration, one panel per joint (fig8_joints.png), and the actuator
  velocities each task asks for over the servo (fig9_task_velocities.png),
  both drawn from the log's arrays (uam_drake/analysis/paper_figures.py).

Ground-truth features (the paper's simulations use a motion-capture-like
source) unless --features rendered. Writes results.json, report.md and
PNGs.

    python analysis/paper_uam_experiments.py [--runs 20] [--jobs 2]
        [--out analysis/results/paper_uam] [--smoke]

``--smoke`` (analysis/reproduce.py --smoke) ends every mission after 3
simulated seconds: the figures and the report come out, of nothing.
"""

import argparse
import multiprocessing
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from uam_drake.analysis.sweep import ApplyPatch, RandomMission  # noqa: E402
from uam_drake.control.supervisor import HOLD, SERVO  # noqa: E402
from uam_drake.scenario import LoadScenario, WithFeatureSource  # noqa: E402
from uam_drake.logfile import JsonText

PAPER = {"S": (42.1, 17.4), "S+G": (30.0, 12.8), "S+G+L": (29.0, 11.9),
         "weighted_sum": (85.4, 46.6), "hierarchical": (51.0, 21.5)}
GRID = np.linspace(0.0, 20.0, 81)   # servo time grid for the curves [s]


def _base(features):
    return WithFeatureSource(LoadScenario(), features)


def _run(args):
    """One mission → summary + curves resampled on the servo-time grid."""
    features, seed, patch, random, duration = args
    from uam_drake.control.tasks import (
        UamKinematics, cog_horizontal_offset)
    from uam_drake.mission.diagram import RunMission
    from uam_drake.plant.attitude_loop_math import roll_pitch_yaw, \
        quaternion_to_rotation
    base = _base(features)
    scenario = ApplyPatch(RandomMission(base, seed) if random else base,
                          patch)
    try:
        result = RunMission(scenario, duration=duration)
    except Exception as e:
        return dict(seed=seed, status=f"crashed: {e}", success=False)
    summary = result.summary()
    # The curves cover the servo (and hold) phase only, not the landing.
    in_servo = (result.phase == SERVO) | (result.phase == HOLD)
    servo = np.flatnonzero(in_servo)
    start = result.time[servo[0]] if servo.size else 0.0
    t = result.time - start
    end = t[servo[-1]] if servo.size else 0.0
    position = np.interp(GRID, t, result.position_error, left=np.nan,
                         right=np.nan)
    position[GRID > end] = np.nan
    kin = UamKinematics()
    lower, upper = kin.lower, kin.upper
    torque, sigma_l = [], []
    for x in result.state:
        R = quaternion_to_rotation(x[0:4])
        roll, pitch, _ = roll_pitch_yaw(R)
        p_BG, _ = kin.arm_cog(x[7:13])
        offset = cog_horizontal_offset(p_BG, roll, pitch)
        torque.append(kin.arm_mass * 9.81 * np.linalg.norm(offset))
        sigma_l.append(float(np.sum(((x[7:13] - 0.5 * (lower + upper))
                                     / (upper - lower)) ** 2)))
    safety, servo_sigma = [], []
    if result.diagnostics.size:
        from uam_drake.control.task_priority import UnpackDiagnostics
        for d in result.diagnostics:
            unpacked = UnpackDiagnostics(d)
            safety.append(unpacked["safety_activation"])
            # The servo's smallest singular value in the null space of the
            # levels above it (σ_min of J_S N_I with the safety task on).
            servo_sigma.append(min(
                (float(level["singular_values"][-1])
                 for level in unpacked["levels"] if level["task"] == "S"),
                default=float("nan")))
    return dict(
        seed=seed, status="ok", **summary,
        curve_position=position.tolist(),
        curve_torque=np.where(GRID > end, np.nan, np.interp(
            GRID, t, torque, left=np.nan, right=np.nan)).tolist(),
        curve_sigma_l=np.where(GRID > end, np.nan, np.interp(
            GRID, t, sigma_l, left=np.nan, right=np.nan)).tolist(),
        trajectory=result.state[:, 4:7][::4].tolist(),
        obstacle_distance=result.obstacle_distance[::4].tolist(),
        safety=safety[::4], servo_sigma_min=servo_sigma[::4],
        time=result.time[::4].tolist())


def _batch(cases, jobs, desc, duration=None):
    cases = [(*c, duration) for c in cases]
    if jobs == 1:
        return [_run(c) for c in tqdm(cases, desc=desc)]
    with multiprocessing.get_context("spawn").Pool(jobs) as pool:
        return list(tqdm(pool.imap(_run, cases), total=len(cases),
                         desc=desc))


def Fig3Cases(features, far_distance=2.2, start_x=-1.0):
    """Fig. 3: a long servo (from ``far_distance`` to 0.6 m along the
    optical axis, the vehicle starting at x = ``start_x``) with an obstacle
    0.2 m left of the middle of the base's straight path; the start of the
    servo, its goal and the approach stay outside the 0.5 m inflation
    radius. Returns ([without, with obstacle] cases, obstacle p_W)."""
    from uam_drake.plant.uam_plant import BasePoseLookingAt
    from uam_drake.geometry import Pose
    from uam_drake.plant.config import ObstacleConfig
    from uam_drake.assembly.station import MakeUamStation
    probe = _base(features)
    probe.station.render_camera = False
    parts = MakeUamStation(probe).parts
    aim = parts.X_WT.multiply([0.0, 0.0, 0.15])
    far = BasePoseLookingAt(parts, aim, far_distance)
    near = BasePoseLookingAt(parts, aim, 0.6)
    heading = np.arctan2(far.rotation().matrix()[1, 0],
                         far.rotation().matrix()[0, 0])
    left = np.array([-np.sin(heading), np.cos(heading), 0.0])
    obstacle = 0.5 * (far.translation() + near.translation()) + 0.2 * left
    cases = []
    for with_obstacle in (False, True):
        patch = {"mission": {"waypoints": [list(map(float,
                                                    far.translation()))],
                             "waypoint_yaw_deg": [float(np.rad2deg(heading))],
                             "takeoff_altitude": float(
                                 far.translation()[2] - 0.21)},
                 "controller": {"tasks": ["I", "S", "G", "L"]},
                 "station": {"initial_base_position": [start_x, 0.0, 1.0],
                             "obstacles": [ObstacleConfig(
                                 shape="cylinder", size=[0.03, 3.0],
                                 pose=Pose(translation=[float(obstacle[0]),
                                                        float(obstacle[1]),
                                                        1.5]))]
                             if with_obstacle else []}}
        cases.append((features, 0, patch, False))
    return cases, obstacle


def PaperMissionLog(features, duration=None):
    """The default scenario's mission (``features``, its stack I, S, G, L,
    hierarchical): (scenario, summary, log arrays, log columns), the
    arrays and columns of its ``log.npz`` (uam_drake.mission.outputs)."""
    from uam_drake.mission.diagram import RunMission
    from uam_drake.mission.outputs import MissionLog
    scenario = _base(features)
    result = RunMission(scenario, duration=duration)
    arrays, columns, _ = MissionLog(result, scenario)
    return scenario, result.summary(), arrays, columns


def Fig8Fig9(arrays, columns, out: Path) -> dict:
    """Writes fig8_joints.png and fig9_task_velocities.png from a mission
    log's arrays; returns their numbers (paper_figures.Fig8Numbers,
    Fig9Numbers) and the servo window [s of mission time]."""
    from uam_drake.analysis.paper_figures import (
        Fig8Figure, Fig8Numbers, Fig9Figure, Fig9Numbers, JointSeries,
        TaskVelocitySeries)
    from uam_drake.control.tasks import UamKinematics
    kin = UamKinematics()
    joints = JointSeries(arrays, columns, kin.lower, kin.upper)
    tasks = TaskVelocitySeries(arrays)
    for fig, name in ((Fig8Figure(joints), "fig8_joints.png"),
                      (Fig9Figure(tasks), "fig9_task_velocities.png")):
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)
    w, t = tasks["window"], np.asarray(arrays["time"], float)
    window = ([float(t[w.start]), float(t[w.stop - 1])]
              if w.stop > w.start else None)
    return dict(servo_window=window, joint_lower=joints["lower"].tolist(),
                joint_upper=joints["upper"].tolist(),
                joint_desired=joints["desired"].tolist(),
                fig8=Fig8Numbers(joints), fig9=Fig9Numbers(tasks))


def _fmt(value):
    return "n/a" if value is None else f"{value:.3f}"


def _seconds(value):
    return "—" if value is None or not np.isfinite(value) else \
        f"{value:.1f} s"


def _rms_pair(numbers, task, part):
    n = numbers["tasks"][task]
    return (f"{_fmt(n[part + '_rms_early'])} → "
            f"{_fmt(n[part + '_rms_late'])}")


def _fig8_fig9_section(m) -> list:
    """The report's section on fig8_joints.png and fig9_task_velocities.png
    (``m``: results.json's fig8_fig9_mission)."""
    f9, f8 = m["fig9"], m["fig8"]
    window = ("no servo in the log" if m["servo_window"] is None else
              f"{m['servo_window'][0]:.2f}–{m['servo_window'][1]:.2f} s of "
              "mission time")
    lines = [
        "## Figs. 8 and 9: one mission, per joint and per task", "",
        "One mission of the default scenario (ground-truth features unless "
        "`--features rendered`; stack I, S, G, L, hierarchical: the "
        "paper's Sec. VI flights ran the whole hierarchy): take-off, "
        "approach, servo, precision hold, landing. "
        + ("It succeeded" if m["success"] else "It failed")
        + f"; the servo window is {window} (time to target "
        f"{_seconds(m['time_to_target'])}). Both figures are drawn from the "
        "arrays of the mission's `log.npz` (`task_velocities`, `state`, "
        "`time`, `phase`; uam_drake/analysis/paper_figures.py), so a "
        "`deploy` flight's log gives the same figures.", "",
        "**Fig. 9** (fig9_task_velocities.png), over the servo window, "
        "time since the servo started. One row per task slot of the log: "
        "I, the safety task (with the escape tasks under it; zero while no "
        "obstacle is within the engagement band, as here); S, the visual "
        "servo's term N_I J_S^# σ̃_S; G, the CoG alignment's term; L, the "
        "joint-limit task's term; and a last row with their sum, the "
        "command q̇ of Eq. 24 before the approach brake and the command "
        "bounds (the weighted-sum baseline's Σ slot would get a row of its "
        "own; it is zero in the hierarchy). Left column: the quadrotor's "
        "ν_x, ν_y, ν_z (in B) [m/s] and ω_z [rad/s]; right column: the "
        "arm's q̇_1…q̇_6 [rad/s] — the paper's 3 linear velocities, yaw "
        "rate and 6 joint rates. The paper plots S, G and L; how it "
        "arranged the panels beyond that it does not say.", "",
        f"The paper reads off its Fig. 9 that the quadrotor's linear "
        f"velocities carry the servo in the first {f9['split_s']:g} s and "
        "the arm's joints the fine positioning later. Here (RMS over the "
        f"first {f9['split_s']:g} s → after): the servo term's ‖ν‖ "
        f"{_rms_pair(f9, 'S', 'base_linear')} m/s and ‖q̇‖ "
        f"{_rms_pair(f9, 'S', 'arm')} rad/s; G's ‖q̇‖ "
        f"{_rms_pair(f9, 'G', 'arm')} rad/s, L's "
        f"{_rms_pair(f9, 'L', 'arm')} rad/s.", "",
        "![](fig9_task_velocities.png)", "",
        "**Fig. 8** (fig8_joints.png), one panel per joint over the whole "
        "mission (grey: the servo window): the joint's position q_i, the "
        "joint-limit task's desired q*_i = ½(q̲_i + q̄_i) (dashed) and the "
        "limits q̲_i, q̄_i (dotted). The paper plots the error q_i − q*_i of "
        "its flight with the task at the lowest priority: here it is the "
        "gap between the line and the dashed one. Over the servo window "
        "the largest |q_i − q*_i| per joint was "
        + (" / ".join(f"{v:.3f}" for v in f8["max_abs_error"])
           if f8["max_abs_error"] else "—")
        + " rad and the smallest margin to a limit "
        + (" / ".join(f"{v:.3f}" for v in f8["min_limit_margin"])
           if f8["min_limit_margin"] else "—")
        + " rad (joints 1–6). The limits are this project's choice "
        "(models/uam.urdf says why; the paper names none).", "",
        "![](fig8_joints.png)", ""]
    return lines


# The paper's figures: what each shows, where the paper's comes from, what
# stands in for it here.
PAPER_FIGURES = [
    ("Fig. 1", "the robot (Kinton) and its frames", "photograph of the "
     "real robot", "the URDF model (not a result)"),
    ("Fig. 2", "IBVS vs UIBVS under focal-length noise, image "
     "trajectories", "simulation (Sec. V-A)", "analysis/results/fig2/"),
    ("Fig. 3", "the safety task: position errors, servo velocities",
     "simulation (ROS/Gazebo, Sec. V-B)",
     "analysis/results/fig3/ (whole mission and servo window), "
     "fig3_safety.png here (top view)"),
    ("Fig. 4", "camera pose RMSE, S / S+G / S+G+L", "simulation (Sec. V-B)",
     "fig4_stacks_rmse.png here"),
    ("Fig. 5", "time to target per realization, weighted sum vs "
     "hierarchical", "simulation (Sec. V-B)",
     "analysis/results/paper_table2/ (the paper's layout); "
     "fig5_laws_rmse.png here (RMSE curves)"),
    ("Table II", "time to target per stack and law",
     "simulation (Sec. V-B)",
     "analysis/results/paper_table2/ (the paper's protocol); the table "
     "above"),
    ("Fig. 6", "pose errors with and without the hierarchy (0.15 m / "
     "0.2 rad, 3 min abort)", "**real robot** (Sec. VI)",
     "nothing yet in a results folder"),
    ("Fig. 7", "arm torque with and without CoG alignment",
     "**real robot** (Sec. VI)",
     "simulated torque curves, S vs S+G (fig7_fig8_cog_limits.png, left)"),
    ("Fig. 8", "joint errors to the desired configuration with L",
     "**real robot** (Sec. VI)",
     "one simulated mission per joint (fig8_joints.png); σ_L with and "
     "without L (fig7_fig8_cog_limits.png, right)"),
    ("Fig. 9", "actuator velocities per task", "**real robot** (Sec. VI)",
     "one simulated mission (fig9_task_velocities.png)"),
]


def _sources_section() -> list:
    lines = ["## Which of the paper's figures are real flights", "",
             "The paper's Sec. V figures are simulations; Figs. 6–9 "
             "(Sec. VI) come from its real robot, Kinton, flying indoors. "
             "No real robot flies here: every stand-in is a simulated "
             "mission of this package (ground-truth features unless the "
             "report says rendered), so where the paper shows a real "
             "flight's noise, ours shows the model's.", "",
             "| paper | shows | the paper's comes from | here |",
             "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in PAPER_FIGURES]
    return lines + [""]


def _median_where(run, active: bool):
    """Median of the servo's σ_min(J_S N) over the servo steps with the
    safety task fully active (``active``) or off."""
    sigma = np.asarray(run["servo_sigma_min"], float)
    on = np.asarray(run["safety"], float)
    mask = (on >= 0.999) if active else (on <= 0.0)
    mask &= np.isfinite(sigma) & (sigma > 0)
    return float(np.median(sigma[mask])) if mask.any() else None


def _stats(rows):
    good = [r for r in rows if r.get("success")]
    times = [r["time_to_target"] for r in good]
    return dict(runs=len(rows), success_rate=len(good) / max(len(rows), 1),
                time_mean=float(np.mean(times)) if times else None,
                time_std=float(np.std(times)) if times else None,
                min_obstacle_distance=float(min(
                    r["min_obstacle_distance"] for r in rows
                    if r["status"] == "ok")),
                max_joint_limit_violation=float(max(
                    r["max_joint_limit_violation"] for r in rows
                    if r["status"] == "ok")))


def _curve(rows, key):
    data = np.array([r[key] for r in rows if r["status"] == "ok"], float)
    return np.sqrt(np.nanmean(data ** 2, axis=0)) if key == \
        "curve_position" else np.nanmean(data, axis=0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--features", default="ground_truth",
                        choices=["ground_truth", "rendered"])
    parser.add_argument("--out", default="analysis/results/paper_uam")
    parser.add_argument("--smoke", action="store_true",
                        help="missions of 3 s (a toy run)")
    args = parser.parse_args()
    duration = 3.0 if args.smoke else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    seeds = range(args.runs)
    stacks = {"S": ["S"], "S+G": ["S", "G"], "S+G+L": ["S", "G", "L"]}
    rows = {}
    for name, tasks in stacks.items():
        rows[name] = _batch([(args.features, s, {"controller": {
            "tasks": tasks}}, True) for s in seeds], args.jobs, name, duration)
    for law in ("weighted_sum", "hierarchical"):
        rows[law] = _batch([(args.features, s, {"controller": {
            "tasks": ["S", "G", "L"], "law": law}}, True) for s in seeds],
            args.jobs, law, duration)
    fig3_cases, obstacle = Fig3Cases(args.features)
    fig3 = _batch(fig3_cases, args.jobs, "fig3", duration)
    _, paper_summary, log, log_columns = PaperMissionLog(args.features,
                                                         duration)

    results = {name: _stats(r) for name, r in rows.items()}
    results["fig3"] = dict(
        obstacle=obstacle.tolist(), inflation_radius=0.5,
        min_distance=float(min(fig3[1]["obstacle_distance"])),
        success=bool(fig3[1]["success"]),
        time_to_target=fig3[1]["time_to_target"],
        time_to_target_without=fig3[0]["time_to_target"],
        servo_sigma_min_safety_on=_median_where(fig3[1], True),
        servo_sigma_min_safety_off=_median_where(fig3[1], False))

    def final(name, key):
        """The curve's mean over 8–9 s of servo (all runs still servoing);
        None when no run got that far (a smoke run)."""
        window = (GRID >= 8.0) & (GRID <= 9.0)
        values = _curve(rows[name], key)[window]
        return (float(np.nanmean(values)) if np.isfinite(values).any()
                else None)
    results["fig7"] = dict(window_s=[8.0, 9.0],
                           torque_S=final("S", "curve_torque"),
                           torque_SG=final("S+G", "curve_torque"))
    results["fig8"] = dict(window_s=[8.0, 9.0],
                           sigma_l_SG=final("S+G", "curve_sigma_l"),
                           sigma_l_SGL=final("S+G+L", "curve_sigma_l"))
    results["fig8_fig9_mission"] = dict(
        scenario="default.yaml", tasks=["I", "S", "G", "L"],
        law="hierarchical", success=paper_summary["success"],
        servo_start_time=paper_summary["servo_start_time"],
        time_to_target=paper_summary["time_to_target"],
        **Fig8Fig9(log, log_columns, out))
    results["seconds"] = time.perf_counter() - start
    results["features"] = args.features
    (out / "results.json").write_text(JsonText(results))

    # Figures.
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in stacks:
        ax.semilogy(GRID, _curve(rows[name], "curve_position"), label=name)
    ax.axhline(0.05, color="k", ls="--", lw=0.7)
    ax.set_xlabel("time since the servo started [s]")
    ax.set_ylabel("camera position RMSE [m]")
    ax.legend()
    ax.set_title("Fig. 4: task stacks")
    fig.tight_layout()
    fig.savefig(out / "fig4_stacks_rmse.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in ("weighted_sum", "hierarchical"):
        ax.semilogy(GRID, _curve(rows[name], "curve_position"), label=name)
    ax.axhline(0.05, color="k", ls="--", lw=0.7)
    ax.set_xlabel("time since the servo started [s]")
    ax.set_ylabel("camera position RMSE [m]")
    ax.legend()
    ax.set_title("Fig. 5: weighted sum vs hierarchical (S+G+L)")
    fig.tight_layout()
    fig.savefig(out / "fig5_laws_rmse.png", dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    axes[0].plot(GRID, _curve(rows["S"], "curve_torque"), label="S")
    axes[0].plot(GRID, _curve(rows["S+G"], "curve_torque"), label="S+G")
    axes[0].set_ylabel("arm gravity torque on the base [N m]")
    axes[0].set_title("Fig. 7: CoG alignment")
    axes[1].plot(GRID, _curve(rows["S+G"], "curve_sigma_l"), label="S+G")
    axes[1].plot(GRID, _curve(rows["S+G+L"], "curve_sigma_l"),
                 label="S+G+L")
    axes[1].set_ylabel("σ_L = Σ((q − q*)/(q̄ − q̲))²")
    axes[1].set_title("Fig. 8: joint-limit avoidance")
    for ax in axes:
        ax.set_xlabel("time since the servo started [s]")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig7_fig8_cog_limits.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 5))
    for run, label in ((fig3[0], "no obstacle"), (fig3[1], "obstacle")):
        p = np.array(run["trajectory"])
        ax.plot(p[:, 0], p[:, 1], label=label)
        if label == "obstacle" and run["safety"]:
            active = np.array(run["safety"]) > 0.5
            ax.plot(p[active, 0], p[active, 1], ".", color="0.5", ms=3,
                    label="safety task active")
    ax.add_patch(plt.Circle(obstacle[:2], 0.5, fill=False, ls="--",
                            color="r", label="inflation radius 0.5 m"))
    ax.plot(*obstacle[:2], "rx")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7)
    ax.set_title("Fig. 3: safety task (base path, top view)")
    fig.tight_layout()
    fig.savefig(out / "fig3_safety.png", dpi=110)
    plt.close(fig)

    def row(name, paper_key=None):
        r = results[name]
        ours = (f"{r['time_mean']:.1f} ± {r['time_std']:.1f}"
                if r["time_mean"] is not None else "—")
        paper = PAPER.get(paper_key or name)
        return (f"| {name} | {r['runs']} | {r['success_rate']:.0%} | {ours} "
                f"| {paper[0]} ± {paper[1]} | "
                f"{r['max_joint_limit_violation']:.3f} |")
    lines = ["# The paper's UAM experiments (Sec. V-B)", "",
             f"Produced by `python analysis/paper_uam_experiments.py` "
             f"({args.runs} seeded random missions per row, "
             f"{args.features.replace('_', ' ')} features, "
             f"{results['seconds']:.0f} s). Success: the camera within 5 cm "
             "and 0.026 rad of the goal when the servo ends. Time to target "
             "= servo start to convergence, over the successful runs.", "",
             "| stack / law | runs | success | time to target [s] | paper "
             "[s] | max joint-limit violation [rad] |",
             "|---|---|---|---|---|---|"]
    for name in ("S", "S+G", "S+G+L", "weighted_sum", "hierarchical"):
        lines.append(row(name))
    f3 = results["fig3"]

    times = {n: (results[n]["time_mean"] if results[n]["time_mean"]
                 is not None else float("nan")) for n in
             ("S", "S+G", "S+G+L", "weighted_sum", "hierarchical")}
    rates = [results[n]["success_rate"] for n in times]
    ratios = [PAPER[n][0] / t for n, t in times.items() if t > 0]
    lines += ["", "## Findings", "",
              "- Every stack converged "
              + ("in all runs" if min(rates) == 1.0 else
                 f"in {min(rates):.0%}–{max(rates):.0%} of the runs")
              + (f", in {min(times.values()):.1f}–"
                 f"{max(times.values()):.1f} s from the servo's start: "
                 f"{min(ratios):.1f}–{max(ratios):.1f}× faster than"
                 if all(np.isfinite(list(times.values()))) else
                 " (times in the table):")
              + " the paper's times at the "
              "same thresholds (our servo gain 0.3 and speed limits; a "
              "simulated vehicle without the real one's hover noise).",
              "- **The paper's orderings do not reproduce.** S, S+G and "
              "S+G+L take the same time here, and so do the weighted sum "
              "and the hierarchy: the servo task is on top in every "
              "arrangement and the lower tasks act only in its 4-D null "
              "space, so they cannot change the servo's convergence; our "
              "attitude loop rejects the arm's CoG torque well enough that "
              "it does not slow the servo either. (Our weighted-sum "
              "baseline keeps S on top and sums G and L; the paper's ref. "
              "[28] may also have summed the servo, which would slow it.)",
              "- What the lower tasks do reproduce (means over 8–9 s of "
              "servo): G cuts the arm's gravity torque on the base from "
              f"{_fmt(results['fig7']['torque_S'])} to "
              f"{_fmt(results['fig7']['torque_SG'])} N m (Fig. 7), and L "
              "lowers the normalized joint-limit error σ_L from "
              f"{_fmt(results['fig8']['sigma_l_SG'])} to "
              f"{_fmt(results['fig8']['sigma_l_SGL'])} (Fig. 8); no run "
              "came near a joint limit.",
              "- Fig. 3 reproduces only its safety half: the inflation "
              "radius holds (the task engages at r_I + 0.15 m, so its "
              "activation ramp completes before r_I; B stayed "
              f"{f3['min_distance']:.2f} m from the obstacle, 0.5 m "
              "required), but the servo does not reach the target. With "
              "the base's motion along d_o taken by the safety task the "
              "arm must supply the camera's motion toward the obstacle, "
              "and it barely can: the servo's smallest singular value in "
              "the safety null space is "
              f"{_fmt(f3['servo_sigma_min_safety_on'])} against "
              f"{_fmt(f3['servo_sigma_min_safety_off'])} with the task "
              "off. Eq. 24's level term N_I J_S^# then does not realize "
              "the servo's twist (the safety task is not orthogonal to it, "
              "docs/equations.md §6), the camera motion departs from the "
              "IBVS one, the rig drifts out of view, and the supervisor "
              "holds and aborts after the lost-marker timeout. "
              "Take-off, approach and hold pass the same safety task (the "
              "supervisor's safety filter)."
              if not f3["success"] else
              "- Fig. 3: with the obstacle 0.2 m beside the path the "
              f"mission succeeded; B came to {f3['min_distance']:.2f} m "
              "of the obstacle (inflation radius 0.5 m).",
              ""]
    lines += ["", "![](fig4_stacks_rmse.png)", "",
              "![](fig5_laws_rmse.png)", "",
              "![](fig7_fig8_cog_limits.png)", "",
              "## Fig. 3: safety", "",
              f"A servo from 2.2 m to 0.6 m from the rig with an obstacle "
              f"0.2 m left of the middle of the base's straight path "
              f"(inflation radius 0.5 m; the servo's start and goal and the "
              f"approach lie outside it): the minimum distance from B to it "
              f"was "
              f"{f3['min_distance']:.3f} m; the mission "
              f"{'succeeded' if f3['success'] else 'failed'} (time to target "
              f"{_seconds(f3['time_to_target'])} vs "
              f"{_seconds(f3['time_to_target_without'])} without the "
              "obstacle). The same experiment over time, the paper's "
              "Fig. 3a/3b layout, whole mission and servo window, is "
              "analysis/results/fig3/ (its head_on case).",
              "", "![](fig3_safety.png)", ""]
    lines += _fig8_fig9_section(results["fig8_fig9_mission"])
    lines += _sources_section()
    (out / "report.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
