"""Writing one free-camera run to a folder: ``summary.json``, ``log.npz``
(a self-describing log, :mod:`uam_drake.logfile`), PNG plots and a
self-contained Meshcat HTML replay."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from uam_drake import log_columns as C  # noqa: E402
from uam_drake.free_camera.diagram import FreeCameraResult  # noqa: E402
from uam_drake.logfile import JsonText, SaveLog  # noqa: E402
from uam_drake.plot_style import GOAL_STYLE, START_STYLE  # noqa: E402
from uam_drake.scenario import Scenario  # noqa: E402
from uam_drake.sensors.renderer import RendererUsed  # noqa: E402


def WriteSummary(result: FreeCameraResult, scenario: Scenario, path: Path):
    summary = result.summary()
    summary.update(
        method=scenario.servo.method, refine=scenario.servo.refine,
        focal_filter=scenario.servo.focal_filter,
        assumed_focal_length=scenario.servo.assumed_focal_length,
        pixel_noise_std=scenario.noise.pixel_std,
        renderer=RendererUsed(scenario.vision.feature_source,
                              scenario.free_camera.renderer,
                              "free_camera.renderer"),
        position_tolerance=scenario.success.position_tolerance,
        orientation_tolerance=scenario.success.orientation_tolerance,
        duration=scenario.free_camera.duration, seed=scenario.seed)
    path.write_text(JsonText(summary))
    return summary


def RunLog(result: FreeCameraResult):
    """(arrays, columns, axes) of the free-camera ``log.npz``."""
    arrays = dict(
        time=result.time, position_error=result.position_error,
        orientation_error=result.orientation_error, twist=result.twist,
        focal_length=result.focal_length,
        focal_length_true=result.focal_length_true, status=result.status,
        control_point_pixels=result.control_point_pixels,
        desired_control_point_pixels=result.desired_control_point_pixels,
        pose=result.pose, detection_error=result.detection_error)
    columns, axes = RunLogColumns()
    return arrays, columns, axes


def RunLogColumns():
    """(columns, axes) of the free-camera ``log.npz`` arrays."""
    columns = dict(
        time=C.TIME,
        position_error=["true camera position error |p_TC - p_TCd| [m]"],
        orientation_error=C.ORIENTATION_ERROR, twist=C.CAMERA_TWIST,
        focal_length=["alpha_hat, the estimator's focal length (alpha_0 "
                      "for classical IBVS) [px]"],
        focal_length_true=C.FOCAL_LENGTH_TRUE, status=C.ESTIMATOR_STATUS,
        control_point_pixels=C.CONTROL_POINTS,
        desired_control_point_pixels=C.PIXEL_UV, pose=C.Pose("TC"),
        detection_error=["median feature error against the true image, "
                         "over the points seen (NaN none) [px]"])
    axes = dict(control_point_pixels=C.CONTROL_POINT_PIXELS_AXES)
    return columns, axes


def WriteLog(result: FreeCameraResult, path: Path):
    return SaveLog(path, *RunLog(result))


def PlotRun(result: FreeCameraResult, scenario: Scenario, folder: Path,
            title: str = "") -> list[Path]:
    """Pose error, twist, α̂ and image trajectories; returns the PNG paths."""
    paths = []
    t = result.time
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    axes[0].semilogy(t, np.maximum(result.position_error, 1e-6))
    axes[0].axhline(scenario.success.position_tolerance, color="k", ls="--",
                    lw=0.8, label="threshold")
    axes[0].set_ylabel("position error [m]")
    axes[0].legend()
    axes[1].semilogy(t, np.maximum(result.orientation_error, 1e-6))
    axes[1].axhline(scenario.success.orientation_tolerance, color="k",
                    ls="--", lw=0.8)
    axes[1].set_ylabel("orientation error [rad]")
    axes[1].set_xlabel("time [s]")
    fig.suptitle(title or "camera pose error")
    paths.append(_save(fig, folder / "pose_error.png"))

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    for i, name in enumerate(("t_x", "t_y", "t_z")):
        axes[0].plot(t, result.twist[:, i], label=name)
    for i, name in enumerate(("ω_x", "ω_y", "ω_z")):
        axes[1].plot(t, result.twist[:, 3 + i], label=name)
    axes[0].set_ylabel("linear [m/s]")
    axes[1].set_ylabel("angular [rad/s]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.legend(ncol=3, fontsize=8)
    fig.suptitle(title or "commanded camera twist")
    paths.append(_save(fig, folder / "camera_twist.png"))

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, result.focal_length, label="α̂ (controller)")
    ax.plot(t, result.focal_length_true, lw=0.8, alpha=0.7, label="α (true)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("focal length [px]")
    ax.legend()
    fig.suptitle(title or "focal length estimate")
    paths.append(_save(fig, folder / "focal_length.png"))

    fig, ax = plt.subplots(figsize=(6, 4.5))
    PlotImageTrajectories(ax, result, scenario)
    fig.suptitle(title or "the UPnP control points in the image (true "
                 "image): o start, x goal")
    paths.append(_save(fig, folder / "image_trajectories.png"))
    return paths


def PlotImageTrajectories(ax, result: FreeCameraResult, scenario: Scenario,
                          label_prefix: str = ""):
    """The four control points' true image tracks c_1…c_4, o at the start,
    x at the goal (the image at the desired pose), with a legend."""
    pixels = result.control_point_pixels
    goal = result.desired_control_point_pixels
    for j in range(pixels.shape[1]):
        line, = ax.plot(pixels[:, j, 0], pixels[:, j, 1], lw=1.2,
                        label=f"{label_prefix}c_{j + 1}")
        ax.plot(pixels[0, j, 0], pixels[0, j, 1], color=line.get_color(),
                **START_STYLE)
        ax.plot(goal[j, 0], goal[j, 1], color=line.get_color(),
                **GOAL_STYLE)
    ax.set_xlim(0, scenario.camera.width)
    ax.set_ylim(scenario.camera.height, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    handles = ax.get_legend_handles_labels()[0] + [
        Line2D([], [], color="k", label="start", **START_STYLE),
        Line2D([], [], color="k", label="goal (desired pose)",
               **GOAL_STYLE)]
    ax.legend(handles=handles, fontsize=7, ncol=2)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def WriteReplay(result: FreeCameraResult, p_T: np.ndarray, path: Path):
    """A self-contained Meshcat HTML page replaying the camera motion about
    the target points (Meshcat.StaticHtml)."""
    from pydrake.geometry import (
        Box, MeshcatAnimation, Rgba, Sphere)
    from pydrake.math import RigidTransform

    from uam_drake.geometry import vector_to_pose
    from uam_drake.meshcat_server import StartMeshcat

    meshcat = StartMeshcat()
    for i, p in enumerate(p_T):
        meshcat.SetObject(f"target/point_{i}", Sphere(0.006),
                          Rgba(0.9, 0.2, 0.1, 1.0))
        meshcat.SetTransform(f"target/point_{i}", RigidTransform(p))
    # The camera: a body box and a lens box along its optical (z) axis.
    meshcat.SetObject("camera/body", Box(0.06, 0.04, 0.03),
                      Rgba(0.2, 0.3, 0.8, 1.0))
    meshcat.SetObject("camera/lens", Box(0.02, 0.02, 0.04),
                      Rgba(0.1, 0.1, 0.1, 1.0))
    meshcat.SetTransform("camera/lens", RigidTransform([0.0, 0.0, 0.035]))
    goal = result.desired_pose
    meshcat.SetObject("goal/body", Box(0.06, 0.04, 0.03),
                      Rgba(0.2, 0.8, 0.3, 0.4))
    meshcat.SetTransform("goal", goal)
    dt = float(np.median(np.diff(result.time))) if len(result.time) > 1 \
        else 0.1
    animation = MeshcatAnimation(frames_per_second=1.0 / dt)
    for frame, x in enumerate(result.pose):
        animation.SetTransform(frame, "camera", vector_to_pose(x))
    meshcat.SetAnimation(animation)
    path.write_text(meshcat.StaticHtml())


def WriteRunOutputs(result: FreeCameraResult, scenario: Scenario,
                    p_T: np.ndarray, folder, *, replay: bool = True) -> dict:
    """Writes summary, log, plots and (optionally) the replay to ``folder``;
    returns the summary dict."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    summary = WriteSummary(result, scenario, folder / "summary.json")
    WriteLog(result, folder / "log.npz")
    PlotRun(result, scenario, folder)
    if replay:
        WriteReplay(result, p_T, folder / "replay.html")
    return summary
