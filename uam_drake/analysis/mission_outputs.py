"""Writing one mission to a folder: ``summary.json``, ``log.npz`` and PNG
plots (the replay is written by RunMission while it records)."""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from uam_drake.control.mission import PHASE_NAMES, SERVO  # noqa: E402
from uam_drake.diagram import MissionResult  # noqa: E402
from uam_drake.scenario import Scenario  # noqa: E402


def _phase_bands(ax, result: MissionResult):
    """Shades the servo phase."""
    servo = result.phase == SERVO
    if servo.any():
        t = result.time
        starts = np.flatnonzero(servo & ~np.r_[False, servo[:-1]])
        ends = np.flatnonzero(servo & ~np.r_[servo[1:], False])
        for s, e in zip(starts, ends):
            ax.axvspan(t[s], t[e], color="0.9", zorder=0)


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def PlotMission(result: MissionResult, scenario: Scenario, folder: Path):
    t = result.time
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    axes[0].semilogy(t, np.maximum(result.position_error, 1e-4),
                     label="true")
    estimate = result.error_estimate[:, 0]
    ok = estimate >= 0
    axes[0].semilogy(t[ok], np.maximum(estimate[ok], 1e-4), ".", ms=2,
                     label="estimated (control points)")
    axes[0].axhline(scenario.success.position_tolerance, color="k", lw=0.7,
                    ls="--")
    axes[0].set_ylabel("camera position error [m]")
    axes[0].legend(fontsize=8)
    axes[1].semilogy(t, np.maximum(result.orientation_error, 1e-4))
    ok = result.error_estimate[:, 1] >= 0
    axes[1].semilogy(t[ok], np.maximum(result.error_estimate[ok, 1], 1e-4),
                     ".", ms=2)
    axes[1].axhline(scenario.success.orientation_tolerance, color="k",
                    lw=0.7, ls="--")
    axes[1].set_ylabel("orientation error [rad]")
    axes[2].plot(t, result.phase, drawstyle="steps-post")
    axes[2].set_yticks(range(len(PHASE_NAMES)), PHASE_NAMES, fontsize=7)
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        _phase_bands(ax, result)
    fig.suptitle("camera pose error (grey: servo phase)")
    _save(fig, folder / "pose_error.png")

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for i, name in enumerate(("ν_x", "ν_y", "ν_z", "ω_z")):
        axes[0].plot(t, result.base_command[:, i], label=name)
    for i in range(6):
        axes[1].plot(t, result.arm_command[:, i], label=f"q̇_{i + 1}")
    axes[0].set_ylabel("base command [m/s, rad/s]")
    axes[1].set_ylabel("arm command [rad/s]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.legend(ncol=6, fontsize=7)
        _phase_bands(ax, result)
    fig.suptitle("actuator velocity commands")
    _save(fig, folder / "actuator_velocities.png")

    from uam_drake.control.task_priority import TASK_VELOCITY_SLOTS
    present = [i for i, name in enumerate(TASK_VELOCITY_SLOTS)
               if np.any(result.task_velocities[:, i] != 0.0)]
    if present:
        titles = dict(I="safety", S="visual servo", G="CoG alignment",
                      L="joint limits", Σ="weighted sum of G and L")
        fig, axes = plt.subplots(len(present), 2, sharex=True, squeeze=False,
                                 figsize=(11, 2.2 * len(present) + 0.8))
        for row, i in enumerate(present):
            terms = result.task_velocities[:, i]
            for k, name in enumerate(("ν_x", "ν_y", "ν_z", "ω_z")):
                axes[row, 0].plot(t, terms[:, k], label=name, lw=1)
            for k in range(6):
                axes[row, 1].plot(t, terms[:, 4 + k], label=f"q̇_{k + 1}",
                                  lw=1)
            name = TASK_VELOCITY_SLOTS[i]
            axes[row, 0].set_ylabel(f"{titles[name]}\n[m/s, rad/s]",
                                    fontsize=8)
            axes[row, 1].set_ylabel("[rad/s]", fontsize=8)
            for ax in axes[row]:
                _phase_bands(ax, result)
        axes[0, 0].legend(ncol=4, fontsize=7)
        axes[0, 1].legend(ncol=6, fontsize=7)
        axes[-1, 0].set_xlabel("time [s]")
        axes[-1, 1].set_xlabel("time [s]")
        fig.suptitle("actuator velocities by task (Fig. 9): base (left), "
                     "arm (right)")
        _save(fig, folder / "task_velocities.png")

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, result.focal_length, label="α̂")
    ax.axhline(result.focal_length_true, color="k", ls="--", lw=0.8,
               label="true α")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("focal length [px]")
    ax.legend()
    _phase_bands(ax, result)
    _save(fig, folder / "focal_length.png")

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    uv = result.features.reshape(len(t), -1, 2)
    seen = result.visibility > 0.5
    for j in range(uv.shape[1]):
        pts = np.where(seen[:, j, None], uv[:, j], np.nan)
        ax.plot(pts[:, 0], pts[:, 1], lw=0.6)
    ax.set_xlim(0, scenario.camera.width)
    ax.set_ylim(scenario.camera.height, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title("rig corners in the image")
    _save(fig, folder / "image_trajectories.png")


def WriteMissionOutputs(result: MissionResult, scenario: Scenario,
                        folder) -> dict:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    summary = result.summary()
    summary.update(feature_source=scenario.vision.feature_source,
                   tasks=list(scenario.controller.tasks),
                   law=scenario.controller.law, seed=scenario.seed,
                   position_tolerance=scenario.success.position_tolerance,
                   orientation_tolerance=(
                       scenario.success.orientation_tolerance))
    (folder / "summary.json").write_text(json.dumps(summary, indent=2)
                                         + "\n")
    np.savez_compressed(
        folder / "log.npz", time=result.time, phase=result.phase,
        camera_pose=result.camera_pose, position_error=result.position_error,
        orientation_error=result.orientation_error,
        error_estimate=result.error_estimate, state=result.state,
        base_command=result.base_command, arm_command=result.arm_command,
        focal_length=result.focal_length, status=result.status,
        features=result.features, visibility=result.visibility,
        obstacle_distance=result.obstacle_distance,
        joint_limit_violation=result.joint_limit_violation,
        diagnostics=result.diagnostics,
        task_velocities=result.task_velocities, fault=result.fault)
    PlotMission(result, scenario, folder)
    return summary
