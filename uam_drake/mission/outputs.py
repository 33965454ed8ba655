"""Writing one mission to a folder: ``summary.json``, ``log.npz`` (a
self-describing log, :mod:`uam_drake.logfile`) and PNG plots (the replay is
written by RunMission while it records)."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from uam_drake import log_columns as C  # noqa: E402
from uam_drake.control.estimator import STATUS_OK  # noqa: E402
from uam_drake.control.supervisor import HOLD, PHASE_NAMES, SERVO  # noqa: E402
from uam_drake.sensors.renderer import RendererUsed  # noqa: E402
from uam_drake.mission.diagram import MissionResult  # noqa: E402
from uam_drake.logfile import JsonText, SaveLog  # noqa: E402
from uam_drake.plot_style import GOAL_STYLE, START_STYLE  # noqa: E402
from uam_drake.scenario import Scenario  # noqa: E402

#: gid and legend label of the grey servo-phase band.
BAND_GID = "servo-phase-band"
BAND_LABEL = "servo phase (grey band)"
BAND_COLOR = "0.9"


def _phase_bands(ax, result: MissionResult):
    """Shades the servo phase; the first band carries the legend label
    :data:`BAND_LABEL` (so a legend drawn afterwards explains it)."""
    servo = result.phase == SERVO
    if servo.any():
        t = result.time
        starts = np.flatnonzero(servo & ~np.r_[False, servo[:-1]])
        ends = np.flatnonzero(servo & ~np.r_[servo[1:], False])
        for k, (s, e) in enumerate(zip(starts, ends)):
            ax.axvspan(t[s], t[e], color=BAND_COLOR, zorder=0, gid=BAND_GID,
                       label=BAND_LABEL if k == 0 else None)


def _legend(ax, **kwargs):
    """``ax.legend`` with the servo-phase band's entry last (one row when
    ``ncol`` is the number of entries)."""
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: labels[i] == BAND_LABEL)
    if kwargs.pop("one_row", False):
        kwargs["ncol"] = len(order)
    return ax.legend([handles[i] for i in order], [labels[i] for i in order],
                     **kwargs)


def _save(fig, path):
    fig.tight_layout()
    # "tight": legends outside the axes are never cut off.
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def TargetPoints(scenario: Scenario) -> np.ndarray:
    """(N, 3) the points in T the mission's features belong to (as
    AddControllerHalf picks them: the planar-marker mode's virtual points,
    else the scenario's target)."""
    vision = scenario.vision
    if vision.feature_source == "planar_marker":
        from uam_drake.vision.planar_marker import virtual_points_T
        return virtual_points_T(vision.planar_marker_id)
    return scenario.target.Points(scenario.seed)


def FeaturePointNames(scenario: Scenario) -> list[str]:
    """Names of the feature points (``m<id>.<corner>`` for the rig)."""
    vision = scenario.vision
    return C.TargetPointNames(
        TargetPoints(scenario),
        vision.planar_marker_id if vision.feature_source == "planar_marker"
        else None)


def _project_all(points_T, X_WC_list, X_WT, focal, pp):
    """(T, k, 2) the true image of ``points_T`` from each camera pose
    (NaN for points behind the camera)."""
    from uam_drake.vision.image_jacobian import project
    out = np.full((len(X_WC_list), len(points_T), 2), np.nan)
    for i, X_WC in enumerate(X_WC_list):
        p_C = X_WC.inverse().multiply(X_WT).multiply(points_T.T).T
        front = p_C[:, 2] > 1e-6
        if front.any():
            out[i, front] = project(p_C[front], focal, pp)
    return out


def ControlPointPixels(result: MissionResult, scenario: Scenario):
    """(T, 4, 2) the true image of the four UPnP control points c_j (the
    points the UIBVS law servos, docs/equations.md §3) from the logged
    camera pose with the true α, and (4, 2) their image at the desired pose."""
    return ControlPointPixelsOf(result.camera_pose, scenario)


def ControlPointPixelsOf(camera_pose: np.ndarray, scenario: Scenario,
                         control_points_T=None):
    """:func:`ControlPointPixels` of the camera pose rows ``camera_pose``
    (T, 7) X_WC [p, quaternion wxyz]; ``control_points_T``: the target's
    c_j (4, 3) when the caller keeps them (a recording, block by block)."""
    from uam_drake.geometry import vector_to_pose
    from uam_drake.vision.upnp import prepare_target
    c_T = (prepare_target(TargetPoints(scenario)).control_points_T
           if control_points_T is None else control_points_T)
    X_WT = scenario.station.target_pose.ToRigidTransform()
    X_TCd = scenario.servo.desired_camera_pose.ToRigidTransform()
    camera = scenario.camera
    poses = [vector_to_pose(x) for x in camera_pose]
    pixels = _project_all(c_T, poses, X_WT, camera.focal_length,
                          camera.principal_point)
    goal = _project_all(c_T, [X_WT.multiply(X_TCd)], X_WT,
                        camera.focal_length, camera.principal_point)[0]
    return pixels, goal


def DesiredFeaturePixels(scenario: Scenario) -> np.ndarray:
    """(N, 2) the true image of the feature points at the desired pose."""
    X_WT = scenario.station.target_pose.ToRigidTransform()
    X_TCd = scenario.servo.desired_camera_pose.ToRigidTransform()
    return _project_all(TargetPoints(scenario), [X_WT.multiply(X_TCd)],
                        X_WT, scenario.camera.focal_length,
                        scenario.camera.principal_point)[0]


def _start_goal_handles():
    return [Line2D([], [], color="k", **START_STYLE,
                   label="start (first frame used)"),
            Line2D([], [], color="k", **GOAL_STYLE,
                   label="goal (desired pose)")]


def _image_axes(ax, scenario: Scenario, title: str, points=()):
    """Image axes (v down) showing the image frame and ``points`` (the
    control points may leave the image: they are virtual)."""
    width, height = scenario.camera.width, scenario.camera.height
    ax.add_patch(Rectangle((0, 0), width, height, fill=False, lw=0.8,
                           ls=":", color="0.4", zorder=0))
    lo, hi = np.array([0.0, 0.0]), np.array([width, height], dtype=float)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    points = points[np.isfinite(points).all(axis=1)]
    if len(points):
        lo = np.minimum(lo, points.min(axis=0))
        hi = np.maximum(hi, points.max(axis=0))
    margin = 0.03 * (hi - lo).max()
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    ax.set_ylim(hi[1] + margin, lo[1] - margin)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title(title, fontsize=9)


def _outside_legend(ax, handles, ncol=1):
    ax.legend(handles=handles, fontsize=8, ncol=ncol, loc="upper center",
              bbox_to_anchor=(0.5, -0.13), frameon=False)


def ImageTrajectoryFigure(result: MissionResult, scenario: Scenario):
    """The image trajectories of what the estimator used during the servo
    (phases servo and hold), as a Figure: left, the four UPnP control
    points c_1…c_4 (their true image, over the frames with a valid
    estimate); right, the detected features (the estimator's input), one
    colour per marker. Start o, goal x."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6))
    servo = (result.phase == SERVO) | (result.phase == HOLD)
    used = servo & (result.status == STATUS_OK)
    pixels, goal = ControlPointPixels(result, scenario)
    ax = axes[0]
    for j in range(pixels.shape[1]):
        track = np.where(used[:, None], pixels[:, j], np.nan)
        line, = ax.plot(track[:, 0], track[:, 1], lw=1.4,
                        label=f"c_{j + 1}")
        first = np.flatnonzero(used & np.isfinite(pixels[:, j, 0]))
        if first.size:
            ax.plot(*pixels[first[0], j], color=line.get_color(),
                    **START_STYLE)
        ax.plot(*goal[j], color=line.get_color(), **GOAL_STYLE)
    _image_axes(ax, scenario, "the 4 UPnP control points c_j the servo law "
                "drives\n(true image, frames with a valid estimate; dotted: "
                "the image border)",
                np.concatenate((pixels[used].reshape(-1, 2), goal)))
    _outside_legend(ax, ax.get_legend_handles_labels()[0]
                    + _start_goal_handles(), ncol=3)

    ax = axes[1]
    names = FeaturePointNames(scenario)
    uv = result.features.reshape(len(result.time), -1, 2)
    seen = servo[:, None] & (result.visibility > 0.5)
    desired = DesiredFeaturePixels(scenario)
    groups = {}
    for j, name in enumerate(names):
        groups.setdefault(name.split(".")[0] if "." in name else "points",
                          []).append(j)
    colors = plt.get_cmap("tab10" if len(groups) <= 10 else "tab20")
    handles = []
    for g, (group, members) in enumerate(groups.items()):
        color = colors(g % colors.N)
        ever = False
        for j in members:
            if not seen[:, j].any():
                continue
            ever = True
            pts = np.where(seen[:, j, None], uv[:, j], np.nan)
            ax.plot(pts[:, 0], pts[:, 1], lw=0.8, color=color)
            first = np.flatnonzero(seen[:, j])[0]
            ax.plot(*uv[first, j], color=color, **START_STYLE)
            ax.plot(*desired[j], color=color, **GOAL_STYLE)
        if ever:
            label = (f"marker {group[1:]}" if group.startswith("m")
                     and group[1:].isdigit() else group)
            handles.append(Line2D([], [], color=color, lw=1.5, label=label))
    source = dict(rendered="the detected ArUco corners",
                  ground_truth="the ground-truth features (true image + "
                  "noise)", planar_marker="the planar-marker virtual points"
                  ).get(scenario.vision.feature_source, "the features")
    _image_axes(ax, scenario, f"{source}, the estimator's input,\n"
                "while seen (one colour per marker)")
    handles += _start_goal_handles()
    _outside_legend(ax, handles, ncol=4)
    title = ("image trajectories during the servo: o start, x goal (the "
             "image at the desired camera pose)")
    if servo.any():
        end = np.flatnonzero(servo)[-1]
        title += (f"\nthe tracks end where the servo stopped: "
                  f"{100 * result.position_error[end]:.1f} cm, "
                  f"{result.orientation_error[end]:.3f} rad from the goal "
                  f"(thresholds "
                  f"{100 * scenario.success.position_tolerance:g} cm, "
                  f"{scenario.success.orientation_tolerance:g} rad)")
    fig.suptitle(title, fontsize=11)
    return fig


def MissionFigures(result: MissionResult, scenario: Scenario) -> dict:
    """The mission's figures, file name → matplotlib Figure (open; the
    caller saves and closes them)."""
    figures = {}
    t = result.time
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for ax in axes:
        _phase_bands(ax, result)
    axes[0].semilogy(t, np.maximum(result.position_error, 1e-4),
                     label="true")
    estimate = result.error_estimate[:, 0]
    ok = estimate >= 0
    axes[0].semilogy(t[ok], np.maximum(estimate[ok], 1e-4), ".", ms=2,
                     label="estimated (control points)")
    axes[0].axhline(scenario.success.position_tolerance, color="k", lw=0.7,
                    ls="--", label="threshold")
    axes[0].set_ylabel("camera position error [m]")
    _legend(axes[0], fontsize=8)
    axes[1].semilogy(t, np.maximum(result.orientation_error, 1e-4))
    ok = result.error_estimate[:, 1] >= 0
    axes[1].semilogy(t[ok], np.maximum(result.error_estimate[ok, 1], 1e-4),
                     ".", ms=2)
    axes[1].axhline(scenario.success.orientation_tolerance, color="k",
                    lw=0.7, ls="--")
    axes[1].set_ylabel("orientation error [rad]")
    axes[2].plot(t, result.phase, drawstyle="steps-post")
    axes[2].set_yticks(range(len(PHASE_NAMES)), PHASE_NAMES, fontsize=7)
    axes[2].set_ylabel("mission phase")
    axes[2].set_xlabel("time [s]")
    fig.suptitle("camera pose error (grey band: servo phase)")
    figures["pose_error.png"] = fig

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for ax in axes:
        _phase_bands(ax, result)
    for i, name in enumerate(("ν_x", "ν_y", "ν_z", "ω_z")):
        axes[0].plot(t, result.base_command[:, i], label=name)
    for i in range(6):
        axes[1].plot(t, result.arm_command[:, i], label=f"q̇_{i + 1}")
    axes[0].set_ylabel("base command (in B)\n[m/s, rad/s]")
    axes[1].set_ylabel("arm command [rad/s]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        _legend(ax, one_row=True, fontsize=7, loc="upper right")
    fig.suptitle("actuator velocity commands (grey band: servo phase)")
    figures["actuator_velocities.png"] = fig

    from uam_drake.control.task_priority import TASK_VELOCITY_SLOTS
    present = [i for i, name in enumerate(TASK_VELOCITY_SLOTS)
               if np.any(result.task_velocities[:, i] != 0.0)]
    if present:
        fig, axes = plt.subplots(len(present), 2, sharex=True, squeeze=False,
                                 figsize=(11, 2.2 * len(present) + 0.8))
        for row, i in enumerate(present):
            for ax in axes[row]:
                _phase_bands(ax, result)
            terms = result.task_velocities[:, i]
            for k, name in enumerate(("ν_x", "ν_y", "ν_z", "ω_z")):
                axes[row, 0].plot(t, terms[:, k], label=name, lw=1)
            for k in range(6):
                axes[row, 1].plot(t, terms[:, 4 + k], label=f"q̇_{k + 1}",
                                  lw=1)
            name = TASK_VELOCITY_SLOTS[i]
            axes[row, 0].set_ylabel(f"{C.TASK_TITLES[name]}\n[m/s, rad/s]",
                                    fontsize=8)
            axes[row, 1].set_ylabel("[rad/s]", fontsize=8)
        for ax in axes[0]:
            _legend(ax, one_row=True, fontsize=7, loc="lower center",
                    bbox_to_anchor=(0.5, 1.0), frameon=False,
                    columnspacing=1.0, handlelength=1.5)
        axes[-1, 0].set_xlabel("time [s]")
        axes[-1, 1].set_xlabel("time [s]")
        fig.suptitle("actuator velocities by task (Fig. 9): base (left), "
                     "arm (right); grey band: servo phase")
        figures["task_velocities.png"] = fig

    figures["focal_length.png"] = IntrinsicsFigure(result, scenario)

    figures["image_trajectories.png"] = ImageTrajectoryFigure(result,
                                                              scenario)
    return figures


def IntrinsicsFigure(result: MissionResult, scenario: Scenario):
    """α̂ against the true α; with ``servo.intrinsics`` "estimate" also the
    principal point and the radial distortion against the true lens."""
    t = result.time
    estimated = (scenario.servo.intrinsics == "estimate"
                 and result.intrinsics is not None)
    rows = 3 if estimated else 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 3.5 * rows), sharex=True,
                             squeeze=False)
    axes = axes[:, 0]
    ax = axes[0]
    _phase_bands(ax, result)
    ax.plot(t, result.focal_length, label="α̂ (estimate)")
    ax.axhline(result.focal_length_true, color="k", ls="--", lw=0.8,
               label="true α")
    ax.set_ylabel("focal length [px]")
    _legend(ax, fontsize=8)
    ax.set_title("focal length estimate", fontsize=10)
    if estimated:
        camera = scenario.camera
        for ax, indices, truth, unit, title in (
                (axes[1], (1, 2), camera.principal_point, "[px]",
                 "principal point estimate"),
                (axes[2], (3, 4), camera.distortion[:2], "[-]",
                 "radial distortion estimate")):
            _phase_bands(ax, result)
            for index, true, color in zip(indices, truth, ("C0", "C1")):
                name = C.INTRINSICS[index].split(" ")[0]
                ax.plot(t, result.intrinsics[:, index], color=color,
                        label=name)
                ax.axhline(true, color=color, ls="--", lw=0.8,
                           label=name.replace("_hat", " true"))
            ax.set_ylabel(unit)
            _legend(ax, fontsize=8)
            ax.set_title(title, fontsize=10)
    axes[-1].set_xlabel("time [s]")
    return fig


def PlotMission(result: MissionResult, scenario: Scenario, folder: Path):
    """Writes the mission's PNG plots to ``folder``; returns their paths."""
    return [_save(fig, Path(folder) / name)
            for name, fig in MissionFigures(result, scenario).items()]


def MissionLog(result: MissionResult, scenario: Scenario):
    """(arrays, columns, axes) of the mission's ``log.npz``."""
    pixels, goal = ControlPointPixels(result, scenario)
    arrays = dict(
        time=result.time, phase=result.phase, camera_pose=result.camera_pose,
        position_error=result.position_error,
        orientation_error=result.orientation_error,
        error_estimate=result.error_estimate, state=result.state,
        base_command=result.base_command, arm_command=result.arm_command,
        focal_length=result.focal_length, status=result.status,
        features=result.features, visibility=result.visibility,
        obstacle_distance=result.obstacle_distance,
        joint_limit_violation=result.joint_limit_violation,
        mission_state=result.mission_state,
        diagnostics=result.diagnostics,
        task_velocities=result.task_velocities, fault=result.fault,
        collisions=result.collisions,
        control_point_pixels=pixels, desired_control_point_pixels=goal,
        intrinsics=result.intrinsics, intrinsics_std=result.intrinsics_std)
    columns, axes = MissionLogColumns(scenario)
    return arrays, columns, axes


def MissionLogColumns(scenario: Scenario):
    """(columns, axes) of the mission's ``log.npz`` arrays."""
    features, visibility = C.FeatureNames(FeaturePointNames(scenario))
    columns = dict(
        time=C.TIME, phase=C.PHASE, camera_pose=C.Pose("WC"),
        position_error=C.POSITION_ERROR,
        orientation_error=C.ORIENTATION_ERROR,
        error_estimate=C.ERROR_ESTIMATE, state=C.UAM_STATE,
        base_command=C.BASE_COMMAND, arm_command=C.ARM_COMMAND,
        focal_length=C.FOCAL_LENGTH_ESTIMATE, status=C.ESTIMATOR_STATUS,
        features=features, visibility=visibility,
        obstacle_distance=C.OBSTACLE_DISTANCE,
        joint_limit_violation=C.JOINT_LIMIT_VIOLATION,
        mission_state=C.MISSION_STATE, diagnostics=C.DIAGNOSTICS,
        task_velocities=C.TASK_SLOTS, fault=C.CONTROLLER_FAULT,
        collisions=C.COLLISIONS, control_point_pixels=C.CONTROL_POINTS,
        desired_control_point_pixels=C.PIXEL_UV,
        intrinsics=C.INTRINSICS, intrinsics_std=C.INTRINSICS_STD)
    axes = dict(
        task_velocities=C.TASK_VELOCITIES_AXES,
        control_point_pixels=C.CONTROL_POINT_PIXELS_AXES)
    return columns, axes


# The codes of FailureCauses, each one kind of failure.
FAILURE_CODES = ("odometry_lost", "never_in_view", "servo_timeout",
                 "target_lost", "time_limit_servo", "time_limit_hold",
                 "error_at_convergence", "error_while_settling",
                 "error_in_hold", "contact")


def FailureReasons(result: MissionResult, scenario: Scenario,
                   summary: dict) -> list[str]:
    """Why the mission of ``summary`` (``result.summary()``) failed, one
    sentence per reason, from the supervisor's last state and the summary's
    criteria; empty when it succeeded. For the user's stderr: the summary's
    fields stay the record."""
    return [sentence for _, sentence in
            FailureCauses(result, scenario, summary)]


def FailureCauses(result: MissionResult, scenario: Scenario,
                  summary: dict) -> list[tuple[str, str]]:
    """:func:`FailureReasons` as (code, sentence) pairs, the code one of
    :data:`FAILURE_CODES` (what a sweep groups failures by)."""
    from uam_drake.control.supervisor import PRECISION, MissionState

    if summary["success"]:
        return []
    final = MissionState.from_vector(result.mission_state[-1])
    mission = scenario.mission
    reasons = []
    if summary["aborted"]:
        if final.blind_landing:
            reasons.append(("odometry_lost",
                f"aborted: the odometry reading stopped changing for more "
                f"than mission.lost_timeout = {mission.lost_timeout:g} s; "
                "it landed where it was"))
        elif summary["servo_start_time"] is None:
            reasons.append(("never_in_view",
                f"aborted: the target never came into view on the approach "
                f"(given up {mission.lost_timeout:g} s after the last of "
                f"{len(mission.waypoints)} waypoint(s), "
                "mission.lost_timeout)"))
        elif final.servo_time > mission.servo_timeout:
            reasons.append(("servo_timeout",
                            f"aborted: the servo did not converge within "
                            f"mission.servo_timeout = "
                            f"{mission.servo_timeout:g} s"))
        else:
            reasons.append(("target_lost",
                            f"aborted: the target was out of view (or the "
                            f"controller faulted) for more than "
                            f"mission.lost_timeout = "
                            f"{mission.lost_timeout:g} s during the servo"))
    elif not summary["supervisor_success"]:
        reasons.append(("time_limit_servo",
                        f"the run ended at {summary['mission_time']:g} s "
                        "(--duration or the time limit) before the servo "
                        "converged"))
    elif final.phase == PRECISION:
        reasons.append(("time_limit_hold",
                        f"the run ended at {summary['mission_time']:g} s "
                        "(--duration or the time limit) during the "
                        "precision hold, so the hold was not shown"))
    criteria = scenario.success
    if summary["supervisor_success"]:
        if summary["final_position_error"] >= criteria.position_tolerance or (
                summary["final_orientation_error"]
                >= criteria.orientation_tolerance):
            reasons.append(("error_at_convergence",
                f"the true camera error at convergence, "
                f"{1e3 * summary['final_position_error']:.1f} mm / "
                f"{1e3 * summary['final_orientation_error']:.1f} mrad, is "
                f"not under success.position_tolerance / "
                f"orientation_tolerance "
                f"({1e3 * criteria.position_tolerance:g} mm / "
                f"{1e3 * criteria.orientation_tolerance:g} mrad)"))
        held = [summary["hold_max_position_error"],
                summary["hold_max_orientation_error"]]
        # The success rule's precision phase includes the settling before
        # the hold proper (summary()'s "kept").
        precision = result.phase == PRECISION
        settled = [float(result.position_error[precision].max()),
                   float(result.orientation_error[precision].max())
                   ] if precision.any() else [0.0, 0.0]
        if held[0] >= criteria.position_tolerance or (
                held[1] >= criteria.orientation_tolerance):
            reasons.append(("error_in_hold",
                f"the true camera error left the tolerances during the "
                f"precision hold (max {1e3 * held[0]:.1f} mm / "
                f"{1e3 * held[1]:.1f} mrad)"))
        elif settled[0] >= criteria.position_tolerance or (
                settled[1] >= criteria.orientation_tolerance):
            reasons.append(("error_while_settling",
                f"the true camera error left the tolerances while settling "
                f"into the precision hold (max {1e3 * settled[0]:.1f} mm / "
                f"{1e3 * settled[1]:.1f} mrad)"))
    if summary["collisions"]:
        first = summary["collision_events"][0]
        reasons.append(("contact",
                        f"{summary['collisions']} contact event(s) with "
                        f"something other than the ground under its feet "
                        f"(first at {first['time']:.2f} s: {first['a']} – "
                        f"{first['b']})"))
    return reasons


def WriteMissionOutputs(result: MissionResult, scenario: Scenario,
                        folder) -> dict:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    summary = result.summary()
    summary.update(feature_source=scenario.vision.feature_source,
                   renderer=RendererUsed(scenario.vision.feature_source,
                                         scenario.station.renderer,
                                         "station.renderer"),
                   tasks=list(scenario.controller.tasks),
                   law=scenario.controller.law, seed=scenario.seed,
                   position_tolerance=scenario.success.position_tolerance,
                   orientation_tolerance=(
                       scenario.success.orientation_tolerance))
    (folder / "summary.json").write_text(JsonText(summary))
    SaveLog(folder / "log.npz", *MissionLog(result, scenario))
    PlotMission(result, scenario, folder)
    return summary
