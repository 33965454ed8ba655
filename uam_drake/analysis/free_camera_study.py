"""The free-camera study: the paper's Fig. 2 and past it (Sec. V-A).

Parts, each written to the output folder:

1. Focal-length white noise (1 mm std on a 10 mm lens = 10 %), classical vs
   uncalibrated: camera twists over time (Fig. 2a/b) and their smoothness.
2. Image-plane trajectories of the control points, noise-free, with the
   exact focal length and with a 20 % initialization error (Fig. 2c/d).
3. Focal-length accuracy of raw UPnP, refined UPnP and refined + filtered
   UPnP at 1 px noise with 20 points (static camera).
4. Monte Carlo over seeded random scenarios: focal errors −50 % … +100 %,
   pixel noise 0–3 px, six methods (classical IBVS, UIBVS raw, UIBVS with
   refinement and filter and the lens estimated, the same with the
   distortion held at zero, and the teach-by-showing variants of classical
   IBVS and UIBVS). Success is 5 cm and 0.026 rad at the end of the run.

The paper's settings: 50 s, dt = 0.1 s, Λ = 0.125 I.
"""

import copy
import csv
import json
import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.math import RollPitchYaw, RotationMatrix  # noqa: E402
from tqdm import tqdm  # noqa: E402

from uam_drake.free_camera.outputs import PlotImageTrajectories  # noqa: E402
from uam_drake.free_camera.diagram import RunFreeCamera  # noqa: E402
from uam_drake.geometry import Pose  # noqa: E402
from uam_drake.logfile import JsonText  # noqa: E402
from uam_drake.scenario import LoadScenario, Scenario  # noqa: E402
from uam_drake.sensors.ground_truth import observe_points  # noqa: E402
from uam_drake.vision.image_jacobian import project  # noqa: E402
from uam_drake.vision.upnp import (  # noqa: E402
    focal_filter_init, focal_filter_update, prepare_target, refine_upnp,
    solve_upnp)

# The methods compared; each is a patch of the scenario's servo section.
METHODS = {
    "classical": dict(method="classical", desired_features="reproject"),
    "uibvs_raw": dict(method="uibvs", refine=False, focal_filter=False,
                      intrinsics="centre", desired_features="reproject"),
    "uibvs_refined_filtered": dict(method="uibvs", refine=True,
                                   focal_filter=True,
                                   desired_features="reproject"),
    # The same with the distortion held at zero: α and the principal point
    # estimated (what the lens estimate costs on a small target).
    "uibvs_principal_point": dict(method="uibvs", refine=True,
                                  focal_filter=True,
                                  desired_features="reproject",
                                  **{"lens.distortion_std": [0.0] * 5}),
    "classical_teach": dict(method="classical", desired_features="teach"),
    "uibvs_teach": dict(method="uibvs", refine=True, focal_filter=True,
                        desired_features="teach"),
}
FOCAL_ERRORS = (-0.5, -0.25, 0.0, 0.2, 0.5, 1.0)
PIXEL_NOISES = (0.0, 1.0, 2.0, 3.0)


def PaperScenario() -> Scenario:
    """The default scenario with the paper's Sec. V-A settings."""
    scenario = LoadScenario("free_camera.yaml")
    scenario.servo.gain = 0.125
    scenario.free_camera.camera_rate = 10.0
    scenario.free_camera.duration = 50.0
    scenario.noise.pixel_std = 0.0
    scenario.servo.assumed_focal_length = scenario.camera.focal_length
    return scenario


def WithMethod(scenario: Scenario, name: str, *, focal_error: float = None,
               pixel_std: float = None) -> Scenario:
    scenario = copy.deepcopy(scenario)
    for key, value in METHODS[name].items():
        *path, leaf = key.split(".")
        section = scenario.servo
        for part in path:
            section = getattr(section, part)
        setattr(section, leaf, copy.deepcopy(value))
    if focal_error is not None:
        scenario.servo.assumed_focal_length = (
            scenario.camera.focal_length * (1.0 + focal_error))
    if pixel_std is not None:
        scenario.noise.pixel_std = pixel_std
    return scenario


def _look_at(p_TC, p_Tgoal, roll, rng_tilt=np.zeros(2)) -> Pose:
    z = p_Tgoal - p_TC
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else \
        np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack((x, y, z))
    R = R @ RotationMatrix.MakeZRotation(roll).matrix() \
        @ RotationMatrix(RollPitchYaw(rng_tilt[0], rng_tilt[1], 0.0)).matrix()
    rpy = RollPitchYaw(RotationMatrix(R)).vector()
    return Pose(translation=list(map(float, p_TC)),
                rpy_deg=list(map(float, np.rad2deg(rpy))))


def _all_visible(scenario: Scenario, pose: Pose, p_T, margin=20.0) -> bool:
    X_CT = pose.ToRigidTransform().inverse()
    p_C = X_CT.multiply(p_T.T).T
    if np.any(p_C[:, 2] < 0.1):
        return False
    uv = project(p_C, scenario.camera.focal_length,
                 scenario.camera.principal_point)
    c = scenario.camera
    return bool(np.all((uv[:, 0] > margin) & (uv[:, 0] < c.width - margin)
                       & (uv[:, 1] > margin) & (uv[:, 1] < c.height - margin)))


def RandomScenario(base: Scenario, seed: int) -> Scenario:
    """A seeded random free-camera scenario: target points from the seed, a
    desired pose 0.4–0.6 m above the target looking at it with a random roll
    and tilt, and an initial pose 0.7–1.1 m away within 25° of the target's
    z axis, rolled by up to ±60° about the optical axis relative to the goal.
    Both poses see every point."""
    scenario = copy.deepcopy(base)
    scenario.seed = int(seed)
    rng = np.random.default_rng([int(seed), 0x5EED])
    p_T = scenario.target.Points(scenario.seed)
    for _ in range(1000):
        d = rng.uniform(0.4, 0.6)
        desired_roll = rng.uniform(-np.pi, np.pi)
        desired = _look_at(np.array([*rng.uniform(-0.05, 0.05, 2), d]),
                           np.zeros(3), desired_roll,
                           rng.uniform(-0.05, 0.05, 2))
        theta = np.deg2rad(rng.uniform(0.0, 25.0))
        phi = rng.uniform(-np.pi, np.pi)
        r = rng.uniform(0.7, 1.1)
        p0 = r * np.array([np.sin(theta) * np.cos(phi),
                           np.sin(theta) * np.sin(phi), np.cos(theta)])
        # The roll about the optical axis differs from the goal's by at most
        # ±60° (near 180° every IBVS law first retreats along the axis).
        initial = _look_at(p0, rng.uniform(-0.03, 0.03, 3),
                           desired_roll + rng.uniform(-np.pi / 3, np.pi / 3),
                           rng.uniform(-0.08, 0.08, 2))
        if _all_visible(scenario, desired, p_T) and \
                _all_visible(scenario, initial, p_T):
            scenario.servo.desired_camera_pose = desired
            scenario.free_camera.initial_pose = initial
            return scenario
    raise RuntimeError(f"no visible random scenario for seed {seed}")


def smoothness(result) -> dict:
    """RMS of the twist increments between control steps (linear [m/s],
    angular [rad/s]) and the RMS of the twist itself."""
    dv = np.diff(result.twist, axis=0)
    return dict(
        rms_linear_increment=float(np.sqrt(np.mean(np.sum(
            dv[:, :3] ** 2, axis=1)))),
        rms_angular_increment=float(np.sqrt(np.mean(np.sum(
            dv[:, 3:] ** 2, axis=1)))),
        rms_linear=float(np.sqrt(np.mean(np.sum(
            result.twist[:, :3] ** 2, axis=1)))))


# -- Part 1: focal white noise (Fig. 2a/b) -------------------------------------

def FocalNoiseExperiment(folder: Path) -> dict:
    base = PaperScenario()
    base.noise.focal_std_fraction = 0.1  # 1 mm std on 10 mm
    rows = {}
    results = {}
    for name in ("classical", "uibvs_raw", "uibvs_refined_filtered"):
        scenario = WithMethod(base, name)
        result = RunFreeCamera(scenario)
        results[name] = result
        rows[name] = dict(success=result.success,
                          time_to_target=result.time_to_target,
                          final_position_error=result.final_position_error,
                          final_orientation_error=(
                              result.final_orientation_error),
                          **smoothness(result))
    fig, axes = plt.subplots(2, 2, sharex=True, figsize=(11, 6))
    for column, name in enumerate(("classical", "uibvs_raw")):
        r = results[name]
        for i, label in enumerate(("t_x", "t_y", "t_z")):
            axes[0, column].plot(r.time, r.twist[:, i], label=label)
        for i, label in enumerate(("ω_x", "ω_y", "ω_z")):
            axes[1, column].plot(r.time, r.twist[:, 3 + i], label=label)
        axes[0, column].set_title(
            ("(a) classical IBVS" if name == "classical" else
             "(b) uncalibrated IBVS") + ", 10 % focal white noise")
        axes[1, column].set_xlabel("time [s]")
        axes[0, column].legend(ncol=3, fontsize=8)
        axes[1, column].legend(ncol=3, fontsize=8)
    axes[0, 0].set_ylabel("linear velocity [m/s]")
    axes[1, 0].set_ylabel("angular velocity [rad/s]")
    fig.tight_layout()
    fig.savefig(folder / "fig2ab_focal_noise_velocities.png", dpi=110)
    plt.close(fig)
    return rows


# -- Part 2: image trajectories (Fig. 2c/d) ----------------------------------

def ImageTrajectoryExperiment(folder: Path) -> dict:
    base = PaperScenario()
    rows = {}
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    for row, focal_error in enumerate((0.0, 0.2)):
        for column, name in enumerate(("classical", "uibvs_raw")):
            scenario = WithMethod(base, name, focal_error=focal_error)
            result = RunFreeCamera(scenario)
            rows[f"{name}, focal error {focal_error:+.0%}"] = dict(
                success=result.success,
                final_position_error=result.final_position_error,
                final_orientation_error=result.final_orientation_error)
            ax = axes[row, column]
            PlotImageTrajectories(ax, result, scenario)
            ax.set_title(
                f"({'c' if focal_error == 0 else 'd'}) "
                f"{'classical' if name == 'classical' else 'uncalibrated'}"
                f", focal error {focal_error:+.0%}: "
                f"{'reached' if result.success else 'missed'} "
                f"({result.final_position_error * 100:.1f} cm)", fontsize=9)
    fig.suptitle("control points in the image (o start, x goal)")
    fig.tight_layout()
    fig.savefig(folder / "fig2cd_image_trajectories.png", dpi=110)
    plt.close(fig)
    return rows


# -- Part 3: focal-length accuracy (static) ------------------------------------

def FocalAccuracyExperiment(scenes: int = 200, frames: int = 50,
                            pixel_std: float = 1.0,
                            pose: str = "initial") -> dict:
    """Median relative focal error at ``pixel_std`` px noise with 20 points,
    from one frame (raw, refined) and after ``frames`` frames of the filter
    (refined + filtered), over random scenes, with the camera at the
    scenes' initial poses (0.7–1.1 m) or desired poses (0.4–0.6 m)."""
    base = PaperScenario()
    pp = base.camera.principal_point
    alpha = base.camera.focal_length
    errors = dict(raw=[], refined=[], refined_filtered=[], raw_filtered=[])
    f = base.servo.filter
    for seed in range(scenes):
        scenario = RandomScenario(base, 10_000 + seed)
        p_T = scenario.target.Points(scenario.seed)
        target = prepare_target(p_T)
        X_TC = (scenario.free_camera.initial_pose if pose == "initial"
                else scenario.servo.desired_camera_pose)
        X_CT = X_TC.ToRigidTransform().inverse()
        p_C = X_CT.multiply(p_T.T).T
        rng = np.random.default_rng([seed, 77])
        states = {key: focal_filter_init(1.2 * alpha, f)
                  for key in ("refined_filtered", "raw_filtered")}
        for k in range(frames):
            uv, visible, valid = observe_points(
                p_C, alpha, scenario.camera, pixel_std, rng)
            raw = solve_upnp(target, uv, pp)
            refined = refine_upnp(target, uv, pp, raw)
            if k == 0:
                errors["raw"].append(abs(raw.focal_length / alpha - 1))
                errors["refined"].append(abs(refined.focal_length / alpha - 1))
            kwargs = dict(dt=base.FreeCameraPeriod(), config=f)
            states["refined_filtered"] = focal_filter_update(
                states["refined_filtered"], refined.focal_length,
                refined.focal_variance, **kwargs)
            states["raw_filtered"] = focal_filter_update(
                states["raw_filtered"], raw.focal_length, None, **kwargs)
        for key, state in states.items():
            errors[key].append(abs(state.estimate / alpha - 1))
    return {key: dict(median=float(np.median(v)),
                      p90=float(np.percentile(v, 90)), count=len(v))
            for key, v in errors.items()}


# -- Part 4: Monte Carlo -------------------------------------------------------

@dataclass
class Case:
    seed: int
    method: str
    focal_error: float
    pixel_std: float


def _run_case(case: Case) -> dict:
    row = dict(seed=case.seed, method=case.method,
               focal_error=case.focal_error, pixel_std=case.pixel_std)
    try:
        scenario = WithMethod(RandomScenario(PaperScenario(), case.seed),
                              case.method, focal_error=case.focal_error,
                              pixel_std=case.pixel_std)
        result = RunFreeCamera(scenario)
        late = result.time >= result.time[-1] - 10.0
        pp_true = np.asarray(scenario.camera.principal_point, dtype=float)
        row.update(
            status="ok", success=bool(result.success),
            time_to_target=result.time_to_target,
            final_position_error=result.final_position_error,
            final_orientation_error=result.final_orientation_error,
            focal_error_late=float(np.mean(np.abs(
                result.focal_length[late] / result.focal_length_true[late]
                - 1.0))),
            # The principal point the servo ended on, and how well the
            # estimator said it knew it (0: not estimated).
            principal_point_error_px=float(np.hypot(
                *(result.intrinsics[-1, 1:3] - pp_true))),
            principal_point_std_px=float(np.hypot(
                *result.intrinsics_std[-1, 1:3])),
            **smoothness(result))
    except Exception as e:  # a crashed run is recorded, never dropped
        row.update(status=f"crashed: {type(e).__name__}: {e}", success=False)
    return row


def MonteCarlo(seeds: int = 20, jobs: int = 2, methods=tuple(METHODS),
               focal_errors=FOCAL_ERRORS, pixel_noises=PIXEL_NOISES,
               progress: bool = True) -> list[dict]:
    cases = [Case(seed, method, fe, px) for seed in range(seeds)
             for method in methods for fe in focal_errors
             for px in pixel_noises]
    rows = []
    if jobs > 1:
        with multiprocessing.get_context("spawn").Pool(jobs) as pool:
            for row in tqdm(pool.imap_unordered(_run_case, cases,
                                                chunksize=4),
                            total=len(cases), disable=not progress,
                            desc="free-camera Monte Carlo"):
                rows.append(row)
    else:
        for case in tqdm(cases, disable=not progress,
                         desc="free-camera Monte Carlo"):
            rows.append(_run_case(case))
    rows.sort(key=lambda r: (r["method"], r["focal_error"], r["pixel_std"],
                             r["seed"]))
    return rows


def _rate(rows):
    return float(np.mean([r["success"] for r in rows])) if rows else \
        float("nan")


def SummarizeMonteCarlo(rows: list[dict]) -> dict:
    methods = sorted({r["method"] for r in rows}, key=list(METHODS).index)
    focal_errors = sorted({r["focal_error"] for r in rows})
    noises = sorted({r["pixel_std"] for r in rows})
    by_focal = {m: {fe: _rate([r for r in rows if r["method"] == m
                               and r["focal_error"] == fe])
                    for fe in focal_errors} for m in methods}
    by_noise = {m: {px: _rate([r for r in rows if r["method"] == m
                               and r["pixel_std"] == px])
                    for px in noises} for m in methods}
    overall = {}
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        ok = [r for r in mine if r.get("status") == "ok"]
        good = [r for r in ok if r["success"]]
        times = [r["time_to_target"] for r in good]
        overall[m] = dict(
            runs=len(mine), crashed=len(mine) - len(ok),
            success_rate=_rate(mine),
            time_to_target_mean=float(np.mean(times)) if times else None,
            time_to_target_std=float(np.std(times)) if times else None,
            final_position_error_median=float(np.median(
                [r["final_position_error"] for r in ok])) if ok else None,
            final_position_error_mean=float(np.mean(
                [r["final_position_error"] for r in ok])) if ok else None,
            final_position_error_std=float(np.std(
                [r["final_position_error"] for r in ok])) if ok else None,
            final_orientation_error_median=float(np.median(
                [r["final_orientation_error"] for r in ok])) if ok else None,
            focal_error_late_median=float(np.median(
                [r["focal_error_late"] for r in ok])) if ok else None)
    focal_accuracy_by_noise = {
        m: {px: float(np.median([r["focal_error_late"] for r in rows
                                 if r["method"] == m and r["pixel_std"] == px
                                 and r.get("status") == "ok"]))
            for px in noises}
        for m in methods if m.startswith("uibvs")}
    position_by_noise = {
        m: {px: float(np.median([r["final_position_error"] for r in rows
                                 if r["method"] == m and r["pixel_std"] == px
                                 and r.get("status") == "ok"]))
            for px in noises} for m in methods}
    def principal_point(m, px):
        ok = [r for r in rows if r["method"] == m and r["pixel_std"] == px
              and r.get("status") == "ok"]
        return {f"{name}_median": float(np.median(
            [r[f"principal_point_{name}_px"] for r in ok])) if ok else None
            for name in ("error", "std")}
    # How far the principal point ended from the truth against how well
    # the estimator said it knew it, where it estimated one.
    principal_point_by_noise = {
        m: {px: principal_point(m, px) for px in noises}
        for m in methods
        if any(r.get("principal_point_std_px", 0.0) > 0.0 for r in rows
               if r["method"] == m)}
    return dict(overall=overall, success_by_focal_error=by_focal,
                final_position_error_by_pixel_noise=position_by_noise,
                success_by_pixel_noise=by_noise,
                focal_error_by_pixel_noise=focal_accuracy_by_noise,
                principal_point_by_pixel_noise=principal_point_by_noise)


# -- Report --------------------------------------------------------------------

def _fmt(x, spec=".3f"):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    return format(x, spec)


def _findings(summary, noise_rows) -> list[str]:
    """Plain statements with the measured numbers behind them."""
    o = summary["overall"]
    pos = summary["final_position_error_by_pixel_noise"]
    foc = summary["focal_error_by_pixel_noise"]
    noises = sorted(next(iter(pos.values())), key=float)
    top = noises[-1]
    one = next((k for k in noises if float(k) == 1.0), noises[0])

    def rate(m):
        return f"{o[m]['success_rate']:.0%}" if m in o else "—"
    lines = ["## Findings", ""]
    c, u = noise_rows.get("classical"), noise_rows.get("uibvs_raw")
    if c and u:
        lines.append(
            "- Under 10 % white noise on the focal length (Fig. 2a/b) both "
            "reach the goal, but UIBVS commands are "
            f"{c['rms_linear_increment'] / u['rms_linear_increment']:.1f}× "
            "smoother in translation (RMS step-to-step change "
            f"{u['rms_linear_increment']:.2e} vs "
            f"{c['rms_linear_increment']:.2e} m/s) and end "
            f"{1000 * u['final_position_error']:.1f} mm from the goal vs "
            f"{1000 * c['final_position_error']:.1f} mm: classical IBVS "
            "reads each focal jump as motion along the optical axis. This "
            "reproduces the paper's claim.")
    if "classical" in o and "uibvs_raw" in o:
        lines.append(
            f"- UIBVS reached the goal in {rate('uibvs_raw')} of its runs "
            f"(refined + filtered: {rate('uibvs_refined_filtered')}) over "
            "focal errors −50 … +100 %; classical IBVS with s* from its "
            f"assumed camera in {rate('classical')} — only the runs with "
            "no focal error. With s* taught by the real camera, classical "
            f"IBVS reached it in {rate('classical_teach')}.")
    if "uibvs_raw" in foc and "uibvs_refined_filtered" in foc:
        lines.append(
            "- Refinement + filter cut the focal error of α̂ at "
            f"{float(one):g} px noise from {foc['uibvs_raw'][one]:.2%} to "
            f"{foc['uibvs_refined_filtered'][one]:.2%} (at {float(top):g} px:"
            f" {foc['uibvs_raw'][top]:.2%} → "
            f"{foc['uibvs_refined_filtered'][top]:.2%}), but **not** the "
            "final pose error (at "
            f"{float(top):g} px: {1000 * pos['uibvs_raw'][top]:.2f} mm raw, "
            f"{1000 * pos['uibvs_refined_filtered'][top]:.2f} mm filtered): "
            "the slow servo (Λ = 0.125) already averages the per-frame "
            "jitter of α, and the remaining error comes from the pixel "
            "noise on s itself.")
    pp = summary.get("principal_point_by_pixel_noise", {})
    if "uibvs_refined_filtered" in pp and "uibvs_principal_point" in pp:
        full, centre = pp["uibvs_refined_filtered"][top], \
            pp["uibvs_principal_point"][top]
        by_noise = summary["success_by_pixel_noise"]
        lines.append(
            "- With the whole lens estimated (`servo.intrinsics: estimate`) "
            f"UIBVS converges in {by_noise['uibvs_refined_filtered'][top]:.0%}"
            f" of the runs at {float(top):g} px; with the distortion held "
            "at zero and only α and the principal point estimated, in "
            f"{by_noise['uibvs_principal_point'][top]:.0%}. A target 0.2 m "
            "across at 0.5 m reaches about half the image's radius, where "
            "distortion and principal point trade against the pose and one "
            "another: the principal point ends "
            f"{_fmt(full['error_median'], '.1f')} px off (median) while the "
            f"filter states {_fmt(full['std_median'], '.1f')} px — it is "
            "overconfident there — against "
            f"{_fmt(centre['error_median'], '.1f')} px (stated "
            f"{_fmt(centre['std_median'], '.1f')}) without the distortion; "
            "each pixel of it tilts the goal by 1/α rad.")
    if "uibvs_teach" in pos:
        lines.append(
            "- Teach-by-showing is the most accurate at high noise "
            f"({1000 * pos['uibvs_teach'][top]:.2f} mm UIBVS, "
            f"{1000 * pos['classical_teach'][top]:.2f} mm classical at "
            f"{float(top):g} px), since its s* does not depend on α̂.")
    lines.append("")
    return lines


def WriteReport(folder: Path, results: dict, num_runs: int) -> Path:
    """Writes ``report.md`` from the results (as saved in results.json)."""
    noise_rows = results["focal_noise"]
    trajectory_rows = results["image_trajectories"]
    accuracy = results["focal_accuracy"]
    summary = results["monte_carlo"]
    seconds = results["seconds"]
    lines = ["# Free-camera study (paper Sec. V-A, Fig. 2)", "",
             "Produced by `uam-drake fig2`. Paper settings: 50 s, dt = 0.1 s,"
             " Λ = 0.125 I; success = final camera error under 5 cm and "
             "0.026 rad. True focal length 800 px (a 10 mm lens on 12.5 µm "
             "pixels), 640×480 image, 20 random non-planar target points. "
             f"Whole study: {seconds:.0f} s on this machine.", "",
             "## Assumption that decides the classical result", "",
             "Classical IBVS here builds its desired image s* from the "
             "desired pose through its *assumed* camera (α0), as the paper's"
             " text implies. Then a wrong α0 scales the goal image and no "
             "rigid pose reproduces it: classical IBVS settles at a wrong "
             "pose. With s* recorded by the real camera at the goal "
             "(teach-by-showing), classical IBVS with a wrong focal length "
             "**does converge** — the paper's claim that it \"is unable to "
             "reach the desired configuration\" holds only under the first "
             "assumption (see the teach rows below and docs/equations.md §3)."
             " UIBVS re-projects s* with its own α̂ every cycle, so it "
             "converges in both cases.", "",
             *_findings(summary, noise_rows),
             "## 1. Focal-length white noise (Fig. 2a/b)", "",
             "10 % white noise on the true focal length (1 mm std on 10 mm), "
             "no pixel noise, exact α0. Smoothness = RMS of the twist "
             "increments between control steps.", "",
             "![](fig2ab_focal_noise_velocities.png)", "",
             "| method | success | time to target [s] | final pos. err. [m] "
             "| RMS Δt [m/s] | RMS ΔΩ [rad/s] |", "|---|---|---|---|---|---|"]
    for name, r in noise_rows.items():
        lines.append(
            f"| {name} | {r['success']} | {_fmt(r['time_to_target'], '.1f')}"
            f" | {_fmt(r['final_position_error'], '.4f')} | "
            f"{_fmt(r['rms_linear_increment'], '.2e')} | "
            f"{_fmt(r['rms_angular_increment'], '.2e')} |")
    lines += ["", "## 2. Image trajectories (Fig. 2c/d)", "",
              "![](fig2cd_image_trajectories.png)", "",
              "| run | success | final pos. err. [m] | final orient. err. "
              "[rad] |", "|---|---|---|---|"]
    for name, r in trajectory_rows.items():
        lines.append(f"| {name} | {r['success']} | "
                     f"{_fmt(r['final_position_error'], '.4f')} | "
                     f"{_fmt(r['final_orientation_error'], '.4f')} |")
    lines += ["", "## 3. Focal-length accuracy (1 px noise, 20 points)", "",
              "Relative error |α̂/α − 1| over random scenes (target points "
              "within ±0.1 m), static camera; raw and refined from one "
              "frame, the filtered rows after 50 frames (5 s).", "",
              "| camera at | estimate | median | 90th percentile | scenes |",
              "|---|---|---|---|---|"]
    for where, table in accuracy.items():
        for key, r in table.items():
            lines.append(f"| {where} | {key} | {r['median']:.2%} | "
                         f"{r['p90']:.2%} | {r['count']} |")
    lines += ["", "## 4. Monte Carlo", "",
              f"{num_runs} runs: seeds × methods × focal errors "
              f"{list(FOCAL_ERRORS)} × pixel noise {list(PIXEL_NOISES)} px. "
              "Raw rows in `monte_carlo.csv`.", "",
              "| method | runs | crashed | success | time to target [s] "
              "(mean ± std, successes) | final pos. err. median [m] | "
              "final orient. err. median [rad] | α̂ error, last 10 s "
              "(median) |", "|---|---|---|---|---|---|---|---|"]
    for m, r in summary["overall"].items():
        tt = (f"{r['time_to_target_mean']:.1f} ± "
              f"{r['time_to_target_std']:.1f}"
              if r["time_to_target_mean"] is not None else "—")
        lines.append(
            f"| {m} | {r['runs']} | {r['crashed']} | "
            f"{r['success_rate']:.1%} | {tt} | "
            f"{_fmt(r['final_position_error_median'], '.4f')} | "
            f"{_fmt(r['final_orientation_error_median'], '.4f')} | "
            f"{_fmt(r['focal_error_late_median'], '.2%')} |")
    def table(title, by_method, header, cell):
        keys = sorted(next(iter(by_method.values())).keys(), key=float)
        out = ["", title, "", "| method | " + " | ".join(
            header(float(k)) for k in keys) + " |",
            "|---|" + "---|" * len(keys)]
        for m, by in by_method.items():
            out.append(f"| {m} | " + " | ".join(cell(by[k]) for k in keys)
                       + " |")
        return out

    lines += table("Success rate by focal initialization error:",
                   summary["success_by_focal_error"],
                   lambda k: f"{k:+.0%}", lambda v: f"{v:.0%}")
    lines += table("Success rate by pixel noise:",
                   summary["success_by_pixel_noise"],
                   lambda k: f"{k:g} px", lambda v: f"{v:.0%}")
    lines += table("Median final position error [mm] by pixel noise:",
                   summary["final_position_error_by_pixel_noise"],
                   lambda k: f"{k:g} px", lambda v: f"{1000 * v:.2f}")
    lines += table("Median α̂ error over the last 10 s by pixel noise:",
                   summary["focal_error_by_pixel_noise"],
                   lambda k: f"{k:g} px", lambda v: f"{v:.2%}")
    if summary.get("principal_point_by_pixel_noise"):
        lines += table(
            "Principal point at the end, median error / median stated "
            "std [px] by pixel noise (the true camera is centred):",
            summary["principal_point_by_pixel_noise"],
            lambda k: f"{k:g} px",
            lambda v: f"{_fmt(v['error_median'], '.1f')} / "
                      f"{_fmt(v['std_median'], '.1f')}")
    lines.append("")
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    return path


def RunStudy(folder, *, seeds: int = 20, jobs: int = 2,
             accuracy_scenes: int = 200, progress: bool = True) -> dict:
    """Runs all four parts and writes plots, ``results.json``,
    ``monte_carlo.csv`` and ``report.md`` to ``folder``."""
    start = time.perf_counter()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    noise_rows = FocalNoiseExperiment(folder)
    trajectory_rows = ImageTrajectoryExperiment(folder)
    accuracy = {
        "initial pose (0.7–1.1 m)": FocalAccuracyExperiment(
            scenes=accuracy_scenes, pose="initial"),
        "desired pose (0.4–0.6 m)": FocalAccuracyExperiment(
            scenes=accuracy_scenes, pose="desired")}
    rows = MonteCarlo(seeds=seeds, jobs=jobs, progress=progress)
    summary = SummarizeMonteCarlo(rows)
    seconds = time.perf_counter() - start
    with open(folder / "monte_carlo.csv", "w", newline="") as f:
        keys = sorted({k for r in rows for k in r})
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    results = dict(focal_noise=noise_rows, image_trajectories=trajectory_rows,
                   focal_accuracy=accuracy, monte_carlo=summary,
                   seconds=seconds, seeds=seeds)
    (folder / "results.json").write_text(
        JsonText(results))
    # Written from the JSON round trip, so --report-only gives the same.
    WriteReport(folder, json.loads((folder / "results.json").read_text()),
                len(rows))
    return results


def RewriteReport(folder) -> Path:
    """Regenerates ``report.md`` from ``results.json`` and
    ``monte_carlo.csv`` in ``folder`` (no simulation)."""
    folder = Path(folder)
    results = json.loads((folder / "results.json").read_text())
    with open(folder / "monte_carlo.csv") as f:
        num_runs = sum(1 for _ in csv.DictReader(f))
    return WriteReport(folder, results, num_runs)
