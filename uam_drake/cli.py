"""The ``uam-drake`` command line.

    uam-drake simulate [SCENARIO.yaml] [--out DIR] [--features rendered|ground-truth]
    uam-drake sweep [SCENARIO.yaml] [--runs N] [--jobs J] [--dask ADDRESS]
    uam-drake analyze [--scenario F] [--out DIR]
    uam-drake free-camera [SCENARIO.yaml] [--out DIR] [--no-replay]
    uam-drake fig2 [--out DIR] [--seeds N] [--jobs J]
    uam-drake benchmark [--out FILE]
    uam-drake deploy HARDWARE.yaml [--duration S] [--out DIR]
    uam-drake sitl [SCENARIO.yaml] [--mavlink udpout:127.0.0.1:PORT] [--write-hardware FILE]

``uam-drake SUBCOMMAND --help`` documents each.
"""

import argparse
import json
import os
import sys
from pathlib import Path


def _simulate(args) -> int:
    from uam_drake.analysis.mission_outputs import WriteMissionOutputs
    from uam_drake.diagram import RunMission
    from uam_drake.scenario import LoadScenario, WithFeatureSource

    scenario = WithFeatureSource(LoadScenario(args.scenario), args.features)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = RunMission(scenario, duration=args.duration, progress=True,
                        replay_path=None if args.no_replay
                        else out / "replay.html")
    summary = WriteMissionOutputs(result, scenario, out)
    print(json.dumps(summary, indent=2))
    print(f"wrote {out}/: summary.json, log.npz, pose_error.png, "
          "actuator_velocities.png, task_velocities.png, focal_length.png, "
          "image_trajectories.png" + ("" if args.no_replay
                                      else ", replay.html"))
    return 0 if summary["success"] else 1


def _sweep(args) -> int:
    from uam_drake.analysis.sweep import RunSweep, SweepCase, WriteSweep
    from uam_drake.scenario import LoadScenario, WithFeatureSource

    scenario = WithFeatureSource(LoadScenario(args.scenario), args.features)
    variants = {"default": {}}
    if args.tasks:
        variants = {stack: {"controller": {"tasks": list(stack.split("+"))}}
                    for stack in args.tasks}
    if args.law:
        variants = {f"{name}, {law}": dict(patch, controller=dict(
            patch.get("controller", {}), law=law))
            for name, patch in variants.items() for law in args.law}
    cases = [SweepCase(seed, name, patch, obstacle=args.obstacle)
             for name, patch in variants.items()
             for seed in range(args.first_seed, args.first_seed + args.runs)]
    rows = RunSweep(scenario, cases, jobs=args.jobs,
                    dask_address=args.dask)
    WriteSweep(rows, args.out)
    print(Path(args.out, "table.md").read_text())
    print(f"wrote {args.out}/: results.csv, summary.json, table.md")
    return 0


def _analyze(args) -> int:
    import time

    from uam_drake.analysis.stability import (
        AnalyzeMission, WriteStabilityReport)
    from uam_drake.diagram import RunMission
    from uam_drake.scenario import LoadScenario, WithFeatureSource

    started = time.perf_counter()
    scenario = WithFeatureSource(LoadScenario(args.scenario), args.features)
    result = RunMission(scenario, progress=True)
    timing = dict(mission_s=round(time.perf_counter() - started, 3))
    analysis = AnalyzeMission(result, scenario)
    timing["mission_analysis_s"] = round(
        time.perf_counter() - started - timing["mission_s"], 3)
    linearization = None
    if not getattr(args, "skip_linearization", False):
        from uam_drake.analysis.linearization import AnalyzeLinearization
        lap = time.perf_counter()
        linearization = AnalyzeLinearization(
            scenario, rays=getattr(args, "roa_rays", 100))
        timing["linearization_s"] = round(time.perf_counter() - lap, 3)
    summary = WriteStabilityReport(analysis, args.out,
                                   linearization=linearization,
                                   timing=timing, started=started)
    print(json.dumps({k: v for k, v in summary.items()
                      if k != "linearization"}, indent=2))
    if linearization is not None:
        lin = summary["linearization"]
        print(f"linearized closed loop: {lin['zero_eigenvalues']} zero "
              "eigenvalues (self-motion), transversal max Re λ = "
              f"{lin['transversal_max_real_eigenvalue']:.4g} "
              f"({'Hurwitz' if lin['hurwitz'] else 'not Hurwitz'}); "
              "details in stability.json 'linearization'")
    print(f"wrote {args.out}/: stability.json, report.md, eigenvalues.png, "
          "coupling.png, lyapunov.png" + (
              "" if linearization is None
              else ", linearization_eigenvalues.png"))
    return 0


def _free_camera(args) -> int:
    from uam_drake.analysis.outputs import WriteRunOutputs
    from uam_drake.free_camera import RunFreeCamera
    from uam_drake.scenario import LoadScenario, WithFeatureSource

    scenario = LoadScenario(args.scenario or "free_camera.yaml")
    if args.duration is not None:
        scenario.free_camera.duration = args.duration
    result = RunFreeCamera(scenario)
    summary = WriteRunOutputs(result, scenario, result.p_T, args.out,
                              replay=not args.no_replay)
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out}/: summary.json, log.npz, pose_error.png, "
          "camera_twist.png, focal_length.png, image_trajectories.png"
          + ("" if args.no_replay else ", replay.html"))
    return 0 if summary["success"] else 1


def _fig2(args) -> int:
    from uam_drake.analysis.free_camera_study import RewriteReport, RunStudy

    if args.report_only:
        print(RewriteReport(args.out).read_text())
        return 0
    results = RunStudy(args.out, seeds=args.seeds, jobs=args.jobs,
                       accuracy_scenes=args.accuracy_scenes)
    print(Path(args.out, "report.md").read_text())
    print(f"wrote {args.out}/ in {results['seconds']:.0f} s")
    return 0


def _benchmark(args) -> int:
    from uam_drake.analysis.benchmark import Benchmark, WriteBenchmark

    WriteBenchmark(Benchmark(args.repeats), args.out)
    return 0


def _deploy(args) -> int:
    from uam_drake.hardware.deploy import RunDeploy
    from uam_drake.scenario import LoadScenario

    scenario = LoadScenario(args.scenario)
    tty = sys.stderr.isatty()

    def status(line):
        if tty:
            sys.stderr.write("\r" + line + "\x1b[K")
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    summary = RunDeploy(scenario, duration=args.duration,
                        status=None if args.quiet else status, out=args.out,
                        failsafe_exit=args.exit_after_failsafe,
                        status_period=0.5 if tty else 1.0)
    if tty and not args.quiet:
        sys.stderr.write("\n")
    print(json.dumps(summary, indent=2, default=str))
    print(f"wrote {args.out}/: summary.json, log.npz")
    return summary["exit_code"]


def MakeParser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uam-drake",
        description="Uncalibrated image-based visual servoing of an "
                    "unmanned aerial manipulator, as a Drake diagram.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "simulate", help="run the whole UAM mission (the main job)",
        description="Simulates the mission of the scenario — take-off, "
                    "approach, uncalibrated visual servo through the "
                    "task-priority controller, landing — and writes "
                    "summary.json, log.npz, PNG plots and a Meshcat HTML "
                    "replay to --out. Exits 1 if the mission fails.")
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario YAML (a path or a shipped name); default: "
                        "the shipped default.yaml")
    p.add_argument("--out", default="out/mission",
                   help="output folder (default: %(default)s)")
    p.add_argument("--features", choices=["rendered", "ground-truth",
                                          "planar-marker"], default=None,
                   help="override vision.feature_source")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this simulated time [s] (default: when "
                        "landed, or the servo timeout)")
    p.add_argument("--no-replay", action="store_true",
                   help="skip the Meshcat HTML replay")
    p.set_defaults(run=_simulate)

    p = sub.add_parser(
        "sweep", help="Monte Carlo over seeded random missions",
        description="Runs missions with seeded random start, approach "
                    "waypoint and desired camera pose, on a local process "
                    "pool (or a Dask cluster with --dask), for each task "
                    "stack and law asked for; writes results.csv (every "
                    "run, crashes included), summary.json and table.md "
                    "(mean, std, success rate).")
    p.add_argument("scenario", nargs="?", default=None,
                   help="base scenario (default: the shipped default.yaml)")
    p.add_argument("--out", default="out/sweep",
                   help="output folder (default: %(default)s)")
    p.add_argument("--runs", type=int, default=20,
                   help="seeds per variant (default: %(default)s)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="local worker processes (default: the core count)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on this Dask distributed scheduler instead, "
                        "e.g. tcp://127.0.0.1:8786")
    p.add_argument("--features", choices=["rendered", "ground-truth"],
                   default="ground-truth",
                   help="feature source (default: %(default)s, fast)")
    p.add_argument("--tasks", nargs="*", default=None, metavar="STACK",
                   help="task stacks to compare, e.g. S S+G S+G+L I+S+G+L")
    p.add_argument("--law", nargs="*", default=None,
                   choices=["hierarchical", "weighted_sum"],
                   help="laws to compare")
    p.add_argument("--obstacle", action="store_true",
                   help="put a random pole beside each run's approach route "
                        "(the safety task deflects it)")
    p.set_defaults(run=_sweep)

    p = sub.add_parser(
        "analyze", help="stability along a mission (corrected Eq. 29)",
        description="Runs the scenario's mission and evaluates, at every "
                    "servo step, the closed-loop matrix of the task errors "
                    "(corrected Eq. 29), its eigenvalues, the orthogonality "
                    "and independence conditions, the null-space "
                    "dimensions and the tasks' Lyapunov functions; then "
                    "linearizes the servo closed loop with the plant in it "
                    "(Drake's Linearize) about the servo equilibrium: "
                    "eigenvalues, Lyapunov equation, an SDP certificate, a "
                    "sampled region of attraction, the 20 Hz sampled loop. "
                    "Writes stability.json, PNG plots and report.md.")
    p.add_argument("--scenario", default=None,
                   help="scenario YAML (default: the shipped default.yaml)")
    p.add_argument("--out", default="out/stability",
                   help="output folder (default: %(default)s)")
    p.add_argument("--features", choices=["rendered", "ground-truth"],
                   default=None, help="override vision.feature_source")
    p.add_argument("--skip-linearization", action="store_true",
                   help="skip the linearized closed loop with the plant "
                        "(Lyapunov, SDP, region of attraction; ~20 s)")
    p.add_argument("--roa-rays", type=int, default=100,
                   help="random rays of the region-of-attraction estimate "
                        "(0 skips it; default: %(default)s)")
    p.set_defaults(run=_analyze)

    p = sub.add_parser(
        "free-camera",
        help="run the free-camera uncalibrated servo (paper Sec. V-A)",
        description="Simulates the free-flying camera servoed by the "
                    "scenario's method and writes summary.json, log.npz, "
                    "PNG plots and a Meshcat HTML replay to --out. Exits 1 "
                    "if the servo misses the success thresholds.")
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario YAML (a path, or the name of a shipped "
                        "scenario); default: the shipped free_camera.yaml")
    p.add_argument("--out", default="out/free_camera",
                   help="output folder (default: %(default)s)")
    p.add_argument("--duration", type=float, default=None,
                   help="override free_camera.duration [s]")
    p.add_argument("--no-replay", action="store_true",
                   help="skip the Meshcat HTML replay")
    p.set_defaults(run=_free_camera)

    p = sub.add_parser(
        "fig2",
        help="the free-camera study: Fig. 2 and a Monte Carlo past it",
        description="Reproduces the paper's Fig. 2 (focal-noise velocities, "
                    "image trajectories) and runs a seeded Monte Carlo over "
                    "focal errors −50…+100 %% and pixel noise 0–3 px for "
                    "classical IBVS, UIBVS and UIBVS with refinement and "
                    "filter, plus teach-by-showing. Writes plots, "
                    "results.json, monte_carlo.csv and report.md.")
    p.add_argument("--out", default="out/fig2",
                   help="output folder (default: %(default)s)")
    p.add_argument("--seeds", type=int, default=20,
                   help="random scenarios in the Monte Carlo "
                        "(default: %(default)s)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="worker processes (default: the core count)")
    p.add_argument("--accuracy-scenes", type=int, default=200,
                   help="scenes in the focal-accuracy part "
                        "(default: %(default)s)")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite report.md from the results.json and "
                        "monte_carlo.csv already in --out (no simulation)")
    p.set_defaults(run=_fig2)

    p = sub.add_parser(
        "benchmark",
        help="time UPnP, the image Jacobian and one estimator step",
        description="Times solve_upnp, refine_upnp, image_jacobian and one "
                    "UibvsEstimator update for N = 10, 20, 50 points "
                    "(median and p95 in µs) and writes JSON.")
    p.add_argument("--out", default="out/benchmark_vision.json",
                   help="output JSON (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=2000,
                   help="timed calls per entry (default: %(default)s)")
    p.set_defaults(run=_benchmark)

    p = sub.add_parser(
        "deploy", help="fly the controller half on the hardware station",
        description="Runs the controller half (the same as in simulate) "
                    "against the hardware station of HARDWARE.yaml "
                    "(hardware.mavlink autopilot link, hardware.arm_bus "
                    "Dynamixel bus, hardware.camera capture) in real time, "
                    "with a status line (mission phase, link health, rate). "
                    "Stops at --duration, when landed, or on Ctrl-C; writes "
                    "summary.json (phase reached, servo reached, health "
                    "events, loop timing) and log.npz to --out. Exit code: "
                    "0 ended healthy, 1 a link/arm failure, 2 start failed.")
    p.add_argument("scenario", metavar="HARDWARE.yaml",
                   help="scenario YAML with the hardware section (a path or "
                        "a shipped name)")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this wall-clock time [s] (default: "
                        "hardware.duration; 0: until landed or Ctrl-C)")
    p.add_argument("--out", default="out/deploy",
                   help="output folder (default: %(default)s)")
    p.add_argument("--exit-after-failsafe", type=float, default=None,
                   metavar="S",
                   help="stop S seconds after the link failed or was "
                        "disengaged (default: stay in the failsafe — zero "
                        "velocity, arm held — until a stop)")
    p.add_argument("--quiet", action="store_true",
                   help="no status line")
    p.set_defaults(run=_deploy)

    from uam_drake.sitl.cli import AddSitlArguments, RunSitl
    p = sub.add_parser(
        "sitl", help="the simulated vehicle behind PX4-like MAVLink, a "
                     "Dynamixel pty and an MJPEG camera stream",
        description="Runs the simulated station in real time as a PX4-like "
                    "MAVLink vehicle (offboard velocity set-points), with "
                    "the arm as a Dynamixel Protocol 2.0 bus on a "
                    "pseudo-terminal and the camera as MJPEG over HTTP, for "
                    "`uam-drake deploy` (see uam_drake/sitl/vehicle.py).")
    AddSitlArguments(p)
    p.set_defaults(run=RunSitl)
    return parser


def main(argv=None) -> int:
    args = MakeParser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
