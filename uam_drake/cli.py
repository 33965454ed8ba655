"""The ``uam-drake`` command line.

    uam-drake simulate [SCENARIO.yaml] [--out DIR] [--features SOURCE] [--meshcat]
    uam-drake sweep [SCENARIO.yaml] [--runs N] [--jobs J] [--obstacle approach|servo] [--lens random] [--stop target|hold|landed] [--campaign] [--dask ADDRESS] [--resume DIR]
    uam-drake analyze [SCENARIO.yaml] [--out DIR] [--skip-linearization]
    uam-drake free-camera [SCENARIO.yaml] [--out DIR] [--no-replay]
    uam-drake fig2 [--out DIR] [--seeds N] [--jobs J]
    uam-drake benchmark [--out FILE]
    uam-drake export --ros2 RUN_DIR --out BAG_DIR
    uam-drake deploy HARDWARE.yaml [--engage] [--wait S] [--duration S] [--out DIR] [--camera-calibration FILE] [--speedup N]
    uam-drake sitl [SCENARIO.yaml] [--mavlink udpout:127.0.0.1:PORT] [--write-hardware FILE] [--speedup N]
    uam-drake --version

``uam-drake VERB --help`` documents each. Conventions shared by every verb:

- stdout carries only the verb's result, one JSON document (the summary),
  so ``uam-drake simulate | jq .success`` works; it is strict JSON
  (:func:`uam_drake.logfile.JsonText`: an undefined value is null, never
  NaN); messages and progress bars go to stderr through :mod:`logging`
  (``--log-level``).
- Exit codes: 0 done and successful; 1 the mission or servo failed, a
  sweep run crashed, or (deploy) the link or arm failed; 2 a user error —
  a missing or unreadable file, bad YAML, an unknown key or bad value, a
  bad flag or flag combination, a deploy that could not start — reported
  as one line ``uam-drake: error: …`` naming the file and key (``--debug``
  adds the traceback); 3 an internal error (a bug: the traceback is
  printed).
- The scenario is the positional argument of every verb that takes one;
  the feature source is spelled ``ground-truth`` or ``ground_truth`` alike.
- No Meshcat server is started for batch runs; ``--meshcat`` opens a live
  viewer (``simulate``, ``analyze``). The HTML replay records through a
  server bound to the loopback interface.
"""

import argparse
import importlib.util
import json
import logging
import os
import sys
import traceback
from pathlib import Path

from uam_drake import __version__
from uam_drake.errors import ScenarioError, UsageError
from uam_drake.logfile import JsonText

PROG = "uam-drake"
# Exit codes of every verb.
EXIT_OK = 0           # done; the mission or servo succeeded
EXIT_FAILED = 1       # ran, but the mission/servo failed or a run crashed
EXIT_USAGE = 2        # a user error: nothing (or nothing useful) was run
EXIT_INTERNAL = 3     # a bug: the traceback is printed
LOG_LEVELS = ("debug", "info", "warning", "error")
# The recording simulate and free-camera write (uam_drake.recording).
RUN_MCAP = "run.mcap"

_log = logging.getLogger("uam_drake.cli")    # also when run as __main__
_handler = None


class _Formatter(logging.Formatter):
    def format(self, record):
        message = record.getMessage()
        if record.levelno >= logging.WARNING:
            message = f"{record.levelname.lower()}: {message}"
        if record.exc_info:
            message += "\n" + self.formatException(record.exc_info)
        return f"{PROG}: {message}"


def ConfigureLogging(level: str = "info"):
    """Routes the package's loggers (and Drake's) to stderr at ``level``;
    stdout stays free for the result JSON. Idempotent."""
    global _handler
    root = logging.getLogger("uam_drake")
    if _handler is not None:
        root.removeHandler(_handler)
    _handler = logging.StreamHandler(sys.stderr)
    _handler.setFormatter(_Formatter())
    root.addHandler(_handler)
    root.setLevel(level.upper())
    root.propagate = False
    logging.getLogger("drake").setLevel(
        max(logging.getLevelName(level.upper()), logging.INFO))


def _print_result(data: dict):
    """The verb's result on stdout, as JSON (nothing else goes there)."""
    sys.stdout.write(JsonText(data))
    sys.stdout.flush()


def _out_dir(path, not_written=()) -> Path:
    """``--out`` as a folder, made if needed (UsageError if it cannot).
    ``not_written``: names of files this verb writes on other runs but not
    on this one (``replay.html`` under ``--no-replay``): an earlier run's
    copy is removed, so the folder holds one run's outputs only."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {path}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name in not_written:
            if (out / name).is_file():
                (out / name).unlink()
                _log.info("removed %s/%s of an earlier run (this run does "
                          "not write it)", out, name)
    except OSError as e:
        raise UsageError(f"--out {path}: {e.strerror or e}") from None
    return out


def _out_file(path) -> Path:
    """``--out`` as a file whose folder is made if needed."""
    out = Path(path)
    if out.is_dir():
        raise UsageError(f"--out {path}: is a folder; give a file name")
    _out_dir(out.parent if str(out.parent) else ".")
    return out


def _load(name, features=None, *, meshcat=False, renders="station"):
    """The scenario ``name`` with ``--features`` applied. ``renders``: the
    camera the verb renders ("station", "free_camera" or None); its
    renderer key is resolved here, before any diagram is built, so a gl
    that cannot run here stops the verb at once (exit 2) and "auto" is
    decided (and logged) once for every run of the verb."""
    from uam_drake.scenario import LoadScenario, WithFeatureSource
    from uam_drake.sensors.renderer import ResolveRenderer

    scenario = LoadScenario(name)
    try:
        WithFeatureSource(scenario, features)
    except ScenarioError as e:
        raise ScenarioError(f"{name or 'default.yaml'} with --features "
                            f"{features}: {e}") from None
    if meshcat:
        scenario.station.meshcat = True
    section = None
    if renders == "station" and scenario.station.render_camera:
        section = scenario.station
    elif (renders == "free_camera"
          and scenario.vision.feature_source != "ground_truth"):
        section = scenario.free_camera
    if section is not None:
        try:
            section.renderer = ResolveRenderer(section.renderer,
                                               f"{renders}.renderer")
        except ScenarioError as e:
            raise ScenarioError(f"{name or 'default.yaml'}: {e}") from None
    return scenario


def _simulate(args) -> int:
    from uam_drake.mission.outputs import FailureReasons, WriteMissionOutputs
    from uam_drake.mission.diagram import RunMission

    scenario = _load(args.scenario, args.features, meshcat=args.meshcat)
    out = _out_dir(args.out, (["replay.html"] if args.no_replay else [])
                   + ([RUN_MCAP] if args.no_mcap else []))
    recording = None
    if not args.no_mcap or _live(args):
        from uam_drake.mission.recording import MissionRecording
        recording = MissionRecording(
            scenario, None if args.no_mcap else out / RUN_MCAP,
            live=_live(args))
    try:
        result = RunMission(scenario, duration=args.duration,
                            progress=not args.no_progress,
                            replay_path=None if args.no_replay
                            else out / "replay.html", recording=recording)
    finally:
        _close_recording(recording)
    summary = WriteMissionOutputs(result, scenario, out)
    _log.info("wrote %s/: summary.json, log.npz, pose_error.png, "
              "actuator_velocities.png, task_velocities.png, "
              "focal_length.png, image_trajectories.png%s%s", out,
              "" if args.no_replay else ", replay.html",
              "" if args.no_mcap else f", {RUN_MCAP}")
    for reason in FailureReasons(result, scenario, summary):
        _log.warning("mission failed: %s", reason)
    _print_result(summary)
    return EXIT_OK if summary["success"] else EXIT_FAILED


def _sweep(args) -> int:
    from uam_drake.analysis import sweep as sweep_module
    from uam_drake.analysis.sweep import (
        CheckCases, SweepCase, WriteSweep, is_replaced, is_run, is_skipped)
    from uam_drake.analysis.sweep_store import (
        SWEEP_JSON, ReadSweepRecord, SweepFolderError)

    if args.dask is not None and importlib.util.find_spec(
            "distributed") is None:
        raise UsageError("--dask needs Dask's distributed scheduler, which "
                         "is an optional extra: pip install "
                         "'uam-drake[cluster]'")
    if (args.resume is not None and args.out is not None
            and Path(args.out) != Path(args.resume)):
        raise UsageError(f"--out {args.out} and --resume {args.resume}: "
                         "a resumed sweep writes into its own folder; give "
                         "one")
    if args.resume is not None:
        try:
            ReadSweepRecord(args.resume)
        except SweepFolderError as e:
            raise UsageError(f"--resume: {e}") from None
    if args.campaign and (args.obstacle != "none" or args.lens != "scenario"
                          or args.wind_speed):
        raise UsageError("--campaign draws the obstacle, the lens and the "
                         "wind itself: leave out --obstacle, --lens and "
                         "--wind-speed")
    scenario = _load(args.scenario, args.features)
    if args.wind_speed and not any(scenario.station.wind.mean_velocity[:2]):
        _log.warning("sweep: --wind-speed does nothing here: the base "
                     "scenario has no horizontal mean wind "
                     "(station.wind.mean_velocity)")
    if scenario.station.meshcat:
        _log.info("sweep: station.meshcat ignored (a batch run starts no "
                  "Meshcat server)")
        scenario.station.meshcat = False
    variants = {"default": {}}
    if args.tasks:
        variants = {stack: {"controller": {"tasks": list(stack.split("+"))}}
                    for stack in args.tasks}
    if args.law:
        variants = {f"{name}, {law}": dict(patch, controller=dict(
            patch.get("controller", {}), law=law))
            for name, patch in variants.items() for law in args.law}
    if args.campaign:
        from uam_drake.analysis.campaign import CampaignCase
        cases = [CampaignCase(seed, name, patch, stop=args.stop)
                 for name, patch in variants.items()
                 for seed in range(args.first_seed,
                                   args.first_seed + args.runs)]
    else:
        cases = [SweepCase(seed, name, patch, obstacle=args.obstacle,
                           wind_speed=args.wind_speed, lens=args.lens,
                           stop=args.stop)
                 for name, patch in variants.items()
                 for seed in range(args.first_seed,
                                   args.first_seed + args.runs)]
    try:
        CheckCases(scenario, cases)
    except ScenarioError as e:
        raise UsageError(f"{e} (--tasks/--law)") from None
    # What the results depend on (not --jobs, --dask, --out; the base
    # scenario's content is compared by RunSweep): a resume must be given
    # the same.
    arguments = dict(features=str(args.features).replace("-", "_"),
                     runs=args.runs, first_seed=args.first_seed,
                     tasks=args.tasks, law=args.law, obstacle=args.obstacle,
                     wind_speed=args.wind_speed, lens=args.lens,
                     stop=args.stop,
                     **({"campaign": True} if args.campaign else {}))
    out = _out_dir(args.resume or args.out or "out/sweep")
    if args.resume is None and (out / SWEEP_JSON).exists():
        _log.info("sweep: %s held an earlier sweep; starting afresh (sweep "
                  "--resume %s continues one instead)", out, out)
    try:
        rows = sweep_module.RunSweep(
            scenario, cases, jobs=args.jobs, dask_address=args.dask,
            progress=not args.no_progress, folder=out,
            resume=args.resume is not None, arguments=arguments)
    except SweepFolderError as e:
        raise UsageError(f"--resume: {e}") from None
    summary = WriteSweep(rows, out)
    replaced = [r for r in rows if is_replaced(r)]
    _log.info("wrote %s/: results.csv, %ssummary.json, table.md\n%s", out,
              "replaced.csv, " if replaced or any(
                  is_skipped(r) for r in rows) else "",
              (out / "table.md").read_text().rstrip())
    for variant in dict.fromkeys(r["variant"] for r in replaced):
        mine = [r for r in replaced if r["variant"] == variant]
        _log.info("variant %s: %d seeds replaced (no room for the pole on "
                  "their servo path; not runs): %s", variant, len(mine),
                  ", ".join(f"{r['seed']} by {r.get('replaced_by')}"
                            for r in mine))
    skipped = [r for r in rows if is_skipped(r)]
    if skipped:
        _log.warning("%d seeds skipped (%s): no room for the pole on their "
                     "servo path and no further draw left; fewer runs than "
                     "--runs", len(skipped),
                     " ".join(str(r["seed"]) for r in skipped))
    crashed = [r for r in rows if is_run(r) and r["status"] != "ok"]
    for row in crashed:
        _log.error("crashed: variant %s, seed %s: %s", row["variant"],
                   row["seed"], row["status"])
    if crashed:
        _log.error("%d of %d runs crashed (seeds %s)", len(crashed),
                   sum(1 for r in rows if is_run(r)),
                   " ".join(str(r["seed"]) for r in crashed))
    _print_result(summary)
    return EXIT_FAILED if crashed else EXIT_OK


def _analyze(args) -> int:
    import time

    from uam_drake.analysis.stability import (
        AnalyzeMission, WriteStabilityReport)
    from uam_drake.mission.diagram import RunMission

    if (args.scenario is not None and args.scenario_flag is not None
            and args.scenario != args.scenario_flag):
        raise UsageError(f"two scenarios given ({args.scenario} and "
                         f"--scenario {args.scenario_flag}); give one")
    started = time.perf_counter()
    scenario = _load(args.scenario or args.scenario_flag, args.features,
                     meshcat=args.meshcat)
    out = _out_dir(args.out, ["linearization_eigenvalues.png"]
                   if args.skip_linearization else [])
    result = RunMission(scenario, progress=not args.no_progress)
    timing = dict(mission_s=round(time.perf_counter() - started, 3))
    analysis = AnalyzeMission(result, scenario)
    timing["mission_analysis_s"] = round(
        time.perf_counter() - started - timing["mission_s"], 3)
    linearization = None
    if not args.skip_linearization:
        from uam_drake.analysis.linearization import AnalyzeLinearization
        lap = time.perf_counter()
        linearization = AnalyzeLinearization(scenario, rays=args.roa_rays)
        timing["linearization_s"] = round(time.perf_counter() - lap, 3)
    summary = WriteStabilityReport(analysis, out,
                                   linearization=linearization,
                                   timing=timing, started=started)
    if linearization is not None:
        lin = summary["linearization"]
        _log.info("linearized closed loop: %s zero eigenvalues "
                  "(self-motion), transversal max Re λ = %.4g (%s)",
                  lin["zero_eigenvalues"],
                  lin["transversal_max_real_eigenvalue"],
                  "Hurwitz" if lin["hurwitz"] else "not Hurwitz")
    _log.info("wrote %s/: stability.json, report.md, eigenvalues.png, "
              "coupling.png, lyapunov.png%s", out,
              "" if linearization is None
              else ", linearization_eigenvalues.png")
    _print_result(summary)
    return EXIT_OK


def _free_camera(args) -> int:
    from uam_drake.free_camera.outputs import WriteRunOutputs
    from uam_drake.free_camera.diagram import RunFreeCamera

    scenario = _load(args.scenario or "free_camera.yaml",
                     renders="free_camera")
    if args.duration is not None:
        scenario.free_camera.duration = args.duration
    out = _out_dir(args.out, (["replay.html"] if args.no_replay else [])
                   + ([RUN_MCAP] if args.no_mcap else []))
    recording = None
    if not args.no_mcap or _live(args):
        from uam_drake.free_camera.recording import FreeCameraRecording
        recording = FreeCameraRecording(
            scenario, None if args.no_mcap else out / RUN_MCAP,
            live=_live(args))
    try:
        result = RunFreeCamera(scenario, recording=recording)
    finally:
        _close_recording(recording)
    summary = WriteRunOutputs(result, scenario, result.p_T, out,
                              replay=not args.no_replay)
    _log.info("wrote %s/: summary.json, log.npz, pose_error.png, "
              "camera_twist.png, focal_length.png, image_trajectories.png"
              "%s%s", out, "" if args.no_replay else ", replay.html",
              "" if args.no_mcap else f", {RUN_MCAP}")
    _print_result(summary)
    return EXIT_OK if summary["success"] else EXIT_FAILED


def _close_recording(recording):
    """Closes a run's recording (its summary and footer written) and
    reports what it could not write."""
    if recording is None:
        return
    stats = recording.Close()
    if stats["errors"] or stats["dropped"]:
        _log.warning("%s: %d write errors, %d frames dropped", RUN_MCAP,
                     stats["errors"], stats["dropped"])


def _export(args) -> int:
    from uam_drake.recording.ros2 import ExportError, ExportRos2

    if importlib.util.find_spec("rosbags") is None:
        raise UsageError("export --ros2 needs the rosbags library, an "
                         "optional extra: pip install 'uam-drake[ros2]'")
    try:
        report = ExportRos2(args.ros2, args.out)
    except ExportError as e:
        raise UsageError(f"export --ros2 {args.ros2}: {e}") from None
    _log.info("wrote the ROS 2 bag %s/ (%d messages on %d topics)",
              args.out, report["messages"], len(report["topics"]))
    _print_result(report)
    return EXIT_OK


def _fig2(args) -> int:
    from uam_drake.analysis.free_camera_study import RewriteReport, RunStudy

    out = Path(args.out)
    if args.report_only:
        if not (out / "results.json").is_file():
            raise UsageError(f"--report-only: no results.json in {out}/ "
                             "(run without --report-only first)")
        try:
            results = json.loads((out / "results.json").read_text())
            report = RewriteReport(out)
        except (OSError, ValueError, KeyError, TypeError, IndexError) as e:
            raise UsageError(
                f"--report-only: the results in {out}/ are unreadable or "
                f"incomplete ({type(e).__name__}: {e}); run without "
                "--report-only to make them again") from None
        _log.info("rewrote %s", report)
        _print_result(results)
        return EXIT_OK
    results = RunStudy(_out_dir(out), seeds=args.seeds, jobs=args.jobs,
                       accuracy_scenes=args.accuracy_scenes,
                       progress=not args.no_progress)
    _log.info("wrote %s/ in %.0f s (report.md, results.json, "
              "monte_carlo.csv, plots)", out, results["seconds"])
    _print_result(results)
    return EXIT_OK


def _benchmark(args) -> int:
    from uam_drake.analysis.benchmark import Benchmark, WriteBenchmark

    out = _out_file(args.out)
    results = Benchmark(args.repeats)
    WriteBenchmark(results, out)
    _print_result(results)
    return EXIT_OK


def _deploy(args) -> int:
    from uam_drake.deploy.deploy import CheckDeployScenario, RunDeploy

    scenario = _load(args.scenario, renders=None)
    try:
        CheckDeployScenario(scenario)
    except ScenarioError as e:
        raise ScenarioError(f"{args.scenario}: {e}") from None
    if args.engage:
        scenario.hardware.mavlink.engage = True
    if args.camera_calibration is not None:
        from uam_drake.deploy.deploy import ApplyCameraCalibration
        from uam_drake.vision.calibration_file import CalibrationFileError
        try:
            ApplyCameraCalibration(scenario, args.camera_calibration)
        except CalibrationFileError as e:
            raise UsageError(f"--camera-calibration {e}") from None
        _log.info("deploy: the camera of %s, servo.intrinsics known",
                  args.camera_calibration)
    out = _out_dir(args.out)
    tty = sys.stderr.isatty()

    def status(line):
        if tty:
            sys.stderr.write("\r" + line + "\x1b[K")
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    summary = RunDeploy(scenario, duration=args.duration,
                        status=None if args.quiet else status, out=out,
                        failsafe_exit=args.exit_after_failsafe,
                        status_period=0.5 if tty else 1.0, wait=args.wait,
                        speedup=args.speedup, mcap=not args.no_mcap,
                        live=_live(args))
    if tty and not args.quiet:
        sys.stderr.write("\n")
    if summary.get("start_error"):
        _log.error("deploy: the start failed: %s", summary["start_error"])
    _log.info("wrote %s/: summary.json, log.npz, flight.tlog%s", out,
              "" if args.no_mcap else f", {RUN_MCAP}")
    _print_result(summary)
    return summary["exit_code"]


def _sitl(args) -> int:
    from uam_drake.sitl.cli import RunSitl
    return RunSitl(args)


def _positive_int(text):
    return _number(text, int, lambda v: v >= 1, "an integer ≥ 1")


def _count(text):
    return _number(text, int, lambda v: v >= 0, "an integer ≥ 0")


def _positive_float(text):
    return _number(text, float, lambda v: v > 0, "a number > 0")


def _nonnegative_float(text):
    return _number(text, float, lambda v: v >= 0, "a number ≥ 0")


def _number(text, kind, ok, what):
    import math
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {what}, got '{text}'") from None
    if not (math.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"expected {what}, got '{text}'")
    return value


FEATURE_SOURCES = ["rendered", "ground_truth", "planar_marker"]


def _feature_source(text):
    source = text.replace("-", "_")
    if source not in FEATURE_SOURCES:
        raise argparse.ArgumentTypeError(
            f"expected one of rendered, ground-truth, planar-marker, got "
            f"'{text}'")
    return source


class _Parser(argparse.ArgumentParser):
    """argparse with the package's error convention: one line
    ``uam-drake: error: …`` on stderr and exit code 2 (via UsageError)."""

    def error(self, message):
        command = self.prog.split(" ", 1)[1] if " " in self.prog else None
        raise UsageError(f"{command}: {message}" if command else message)


def MakeParser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--log-level", choices=LOG_LEVELS,
                        default=argparse.SUPPRESS,
                        help="messages on stderr from this level on "
                             "(default: info)")
    common.add_argument("--debug", action="store_true",
                        default=argparse.SUPPRESS,
                        help="show the traceback of a user error")
    parser = _Parser(
        prog=PROG, parents=[common],
        description="Uncalibrated image-based visual servoing of an "
                    "unmanned aerial manipulator, as a Drake diagram. "
                    "Every verb prints its result as JSON on stdout "
                    "(messages and progress go to stderr) and exits 0 on "
                    "success, 1 when the mission/servo failed or a run "
                    "crashed, 2 on a user error (one line on stderr), 3 on "
                    "an internal error.")
    parser.add_argument("--version", action="version",
                        version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", required=True,
                                metavar="VERB")

    def verb(name, **kwargs):
        return sub.add_parser(name, parents=[common], **kwargs)

    p = verb(
        "simulate", help="run the whole UAM mission (the main job)",
        description="Simulates the mission of the scenario — take-off, "
                    "approach, uncalibrated visual servo through the "
                    "task-priority controller, landing — and writes "
                    "summary.json, log.npz, PNG plots and a Meshcat HTML "
                    "replay to --out. Exits 1 if the mission fails.")
    _AddSimulateArguments(p)

    p = verb(
        "sweep", help="Monte Carlo over seeded random missions",
        description="Runs missions with seeded random start, approach "
                    "waypoint and desired camera pose (and, in wind, the "
                    "wind's direction; with --lens random the true "
                    "camera's principal point and distortion), on a local "
                    "process pool (or a Dask cluster with --dask), for "
                    "each task stack and law asked for; writes "
                    "results.csv (every run, crashes included; appended "
                    "as each run finishes, rewritten sorted by variant "
                    "and seed at the end), summary.json and table.md "
                    "(mean, std, success rate), and sweep.json (the "
                    "arguments, for --resume). --runs N flies N missions "
                    "per variant: a seed without room for its pole "
                    "(--obstacle servo) is no run; it is listed in "
                    "replaced.csv (replaced_by; the flown row's replaces "
                    "column names the seed it stands in for), counted in "
                    "summary.json's 'replaced', and replaced by the next "
                    "seed after FIRST_SEED + RUNS - 1 not yet drawn (the "
                    "seeds without room, in order, take the further draws "
                    "in order; every variant the same, as the pole "
                    "depends only on the base scenario and the seed; at "
                    "most 10 further draws per run). A killed sweep is "
                    "continued by the same command with --resume OUT: "
                    "finished runs are kept (a row torn by the kill is "
                    "dropped), the rest are run; other arguments are "
                    "refused.")
    _AddSweepArguments(p)

    p = verb(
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
    _AddAnalyzeArguments(p)

    p = verb(
        "free-camera",
        help="run the free-camera uncalibrated servo (paper Sec. V-A)",
        description="Simulates the free-flying camera servoed by the "
                    "scenario's method and writes summary.json, log.npz, "
                    "PNG plots and a Meshcat HTML replay to --out. Exits 1 "
                    "if the servo misses the success thresholds.")
    _AddFreeCameraArguments(p)

    p = verb(
        "fig2",
        help="the free-camera study: Fig. 2 and a Monte Carlo past it",
        description="Reproduces the paper's Fig. 2 (focal-noise velocities, "
                    "image trajectories) and runs a seeded Monte Carlo over "
                    "focal errors −50…+100 % and pixel noise 0–3 px for "
                    "classical IBVS, UIBVS and UIBVS with refinement and "
                    "filter, plus teach-by-showing. Writes plots, "
                    "results.json, monte_carlo.csv and report.md.")
    _AddFig2Arguments(p)

    p = verb(
        "benchmark",
        help="time UPnP, the image Jacobian and one estimator step",
        description="Times solve_upnp, refine_upnp, image_jacobian and one "
                    "UibvsEstimator update for N = 10, 20, 50 points "
                    "(median and p95 in µs) and writes JSON.")
    _AddBenchmarkArguments(p)

    p = verb(
        "export", help="a run's recording as a ROS 2 bag",
        description="Writes the run.mcap of RUN_DIR (simulate, "
                    "free-camera) as a rosbag2 folder with MCAP storage "
                    "(metadata.yaml and BAG_DIR.mcap) of standard ROS 2 "
                    "messages — sensor_msgs/CompressedImage, "
                    "sensor_msgs/CameraInfo, tf2_msgs/TFMessage, "
                    "geometry_msgs/PoseStamped of the camera, "
                    "std_msgs/Float64MultiArray of every log array — so "
                    "`ros2 bag play` feeds a ROS 2 graph. Needs the "
                    "rosbags library (pip install 'uam-drake[ros2]').")
    _AddExportArguments(p)

    p = verb(
        "deploy", help="fly the controller half on the hardware station",
        description="Runs the controller half (the same as in simulate) "
                    "against the hardware station of HARDWARE.yaml "
                    "(hardware.mavlink autopilot link, hardware.arm_bus "
                    "Dynamixel bus, hardware.camera capture) in real time, "
                    "with a status line (mission phase, link health, rate). "
                    "Without --engage it never arms: it connects, checks "
                    "health, streams zero set-points and waits (the "
                    "controller flies only if the pilot arms and selects "
                    "offboard/GUIDED). "
                    "Stops at --duration, --wait, when landed, or on Ctrl-C; "
                    "writes "
                    "summary.json (phase reached, servo reached, health "
                    "events, loop timing) and log.npz to --out. Exit code: "
                    "0 ended healthy, 1 a link/arm failure, 2 start failed.")
    _AddDeployArguments(p)

    p = verb(
        "sitl", help="the simulated vehicle behind PX4- or ArduPilot-like "
                     "MAVLink, a Dynamixel pty and an MJPEG camera stream",
        description="Runs the simulated station in real time as a PX4-like "
                    "MAVLink vehicle (offboard velocity set-points; "
                    "--autopilot ardupilot: ArduCopter-like, GUIDED), with "
                    "the arm as a Dynamixel Protocol 2.0 bus on a "
                    "pseudo-terminal and the camera as MJPEG over HTTP, for "
                    "`uam-drake deploy` (see uam_drake/sitl/vehicle.py).")
    _AddSitlArguments(p)
    return parser


def _AddSimulateArguments(p):
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario YAML (a path or a shipped name); default: "
                        "the shipped default.yaml")
    p.add_argument("--out", default="out/mission",
                   help="output folder (default: %(default)s)")
    _features(p)
    p.add_argument("--duration", type=_positive_float, default=None,
                   help="stop after this simulated time [s] (default: when "
                        "landed, or the servo timeout)")
    p.add_argument("--no-replay", action="store_true",
                   help="skip the Meshcat HTML replay")
    _no_mcap(p)
    _foxglove(p)
    _meshcat(p)
    _no_progress(p)
    p.set_defaults(run=_simulate)


def _AddSweepArguments(p):
    p.add_argument("scenario", nargs="?", default=None,
                   help="base scenario (default: the shipped default.yaml)")
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweep)")
    p.add_argument("--resume", default=None, metavar="OUT",
                   help="continue the sweep that was killed in folder OUT "
                        "(give the arguments it was started with: a "
                        "sweep.json of other arguments or another "
                        "scenario is refused); works on the pool and on "
                        "--dask alike")
    p.add_argument("--runs", type=_positive_int, default=20,
                   help="missions flown per variant (default: "
                        "%(default)s); seeds without room for their pole "
                        "are replaced, not counted")
    p.add_argument("--first-seed", type=_count, default=0,
                   help="the first seed; runs take seeds FIRST_SEED to "
                        "FIRST_SEED + RUNS - 1, then on in order for "
                        "replaced seeds (default: %(default)s)")
    p.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1,
                   help="local worker processes (default: the core count)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on this Dask distributed scheduler instead, "
                        "e.g. tcp://127.0.0.1:8786")
    _features(p, default="ground_truth",
              help="feature source (default: ground-truth, fast)")
    p.add_argument("--tasks", nargs="*", default=None, metavar="STACK",
                   help="task stacks to compare, e.g. S S+G S+G+L I+S+G+L")
    p.add_argument("--law", nargs="*", default=None,
                   choices=["hierarchical", "weighted_sum"],
                   help="laws to compare")
    p.add_argument("--obstacle", default="none",
                   choices=["none", "approach", "servo"],
                   help="a random pole per run: 'approach' beside the "
                        "approach route, 'servo' on or near B's servo path "
                        "(head-on included; each run is flown once "
                        "without it first to find that path); default: "
                        "none")
    p.add_argument("--wind-speed", action="store_true",
                   help="with a windy base scenario, draw each run's mean "
                        "wind speed (0.5-1.5 times the base's) as well as "
                        "its direction (always drawn)")
    p.add_argument("--lens", default="scenario",
                   choices=["scenario", "random"],
                   help="the true lens: 'scenario' (the base scenario's "
                        "camera) or 'random', drawn per seed from its own "
                        "stream (the other draws unchanged): principal "
                        "point within +-30 px of the image centre, k1 in "
                        "[-0.4, 0.2], k2 in [-0.1, 0.2], p1 and p2 within "
                        "+-0.003, k3 0 (from published calibrations), a "
                        "draw that folds inside the image drawn again; "
                        "results.csv gets the true (true_*) and estimated "
                        "(est_*) values and the errors, table.md the "
                        "errors (default: scenario)")
    p.add_argument("--stop", default="landed",
                   choices=["target", "hold", "landed"],
                   help="where each mission stops: 'target' at convergence "
                        "(the paper's stop rule: success is the true error "
                        "under the thresholds there; the hold and the "
                        "landing are not flown), 'hold' at the landing "
                        "after the precision hold, 'landed' the whole "
                        "mission (default: %(default)s); in results.csv")
    p.add_argument("--campaign", action="store_true",
                   help="a mixed campaign: every run draws the start, "
                        "waypoint and desired pose, the wind (speed, "
                        "direction, gusts), the sensor errors, the lens, "
                        "an obstacle (none, approach or servo) and one or "
                        "two faults at random times "
                        "(uam_drake/analysis/campaign.py); results.csv "
                        "records every draw and a failure's reasons, "
                        "table.md groups the failures by reason (not with "
                        "--obstacle, --lens or --wind-speed, which it "
                        "draws)")
    _no_progress(p)
    p.set_defaults(run=_sweep)


def _AddAnalyzeArguments(p):
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario YAML (a path or a shipped name); default: "
                        "the shipped default.yaml")
    p.add_argument("--scenario", dest="scenario_flag", default=None,
                   metavar="SCENARIO", help="the same as the positional "
                                            "SCENARIO (kept for old scripts)")
    p.add_argument("--out", default="out/stability",
                   help="output folder (default: %(default)s)")
    _features(p)
    p.add_argument("--skip-linearization", action="store_true",
                   help="skip the linearized closed loop with the plant "
                        "(Lyapunov, SDP, region of attraction; ~20 s)")
    p.add_argument("--roa-rays", type=_count, default=100,
                   help="random rays of the region-of-attraction estimate "
                        "(0 skips it; default: %(default)s)")
    _meshcat(p)
    _no_progress(p)
    p.set_defaults(run=_analyze)


def _AddFreeCameraArguments(p):
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario YAML (a path, or the name of a shipped "
                        "scenario); default: the shipped free_camera.yaml")
    p.add_argument("--out", default="out/free_camera",
                   help="output folder (default: %(default)s)")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help="override free_camera.duration [s]")
    p.add_argument("--no-replay", action="store_true",
                   help="skip the Meshcat HTML replay")
    _no_mcap(p)
    _foxglove(p)
    p.set_defaults(run=_free_camera)


def _AddFig2Arguments(p):
    p.add_argument("--out", default="out/fig2",
                   help="output folder (default: %(default)s)")
    p.add_argument("--seeds", type=_positive_int, default=20,
                   help="random scenarios in the Monte Carlo "
                        "(default: %(default)s)")
    p.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1,
                   help="worker processes (default: the core count)")
    p.add_argument("--accuracy-scenes", type=_positive_int, default=200,
                   help="scenes in the focal-accuracy part "
                        "(default: %(default)s)")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite report.md from the results.json and "
                        "monte_carlo.csv already in --out (no simulation)")
    _no_progress(p)
    p.set_defaults(run=_fig2)


def _AddBenchmarkArguments(p):
    p.add_argument("--out", default="out/benchmark_vision.json",
                   help="output JSON (default: %(default)s)")
    p.add_argument("--repeats", type=_positive_int, default=2000,
                   help="timed calls per entry (default: %(default)s)")
    p.set_defaults(run=_benchmark)


def _AddDeployArguments(p):
    p.add_argument("scenario", metavar="HARDWARE.yaml",
                   help="scenario YAML with the hardware section (a path or "
                        "a shipped name)")
    p.add_argument("--duration", type=_nonnegative_float, default=None,
                   help="stop after this wall-clock time [s] (default: "
                        "hardware.duration; 0: until landed or Ctrl-C)")
    p.add_argument("--engage", action="store_true",
                   help="switch the mode (offboard/GUIDED), ARM and take "
                        "off, then fly the mission (default: "
                        "hardware.mavlink.engage, false: never arm)")
    p.add_argument("--wait", type=_nonnegative_float, default=None,
                   metavar="S",
                   help="stop S seconds after the start if the link has "
                        "not engaged by then (exit 0 if it was healthy, 1 "
                        "if not; default: no bound)")
    p.add_argument("--out", default="out/deploy",
                   help="output folder (default: %(default)s)")
    p.add_argument("--exit-after-failsafe", type=_nonnegative_float,
                   default=None,
                   metavar="S",
                   help="stop S seconds after the link failed or was "
                        "disengaged (default: stay in the failsafe — zero "
                        "velocity, arm held — until a stop)")
    p.add_argument("--quiet", action="store_true",
                   help="no status line")
    p.add_argument("--speedup", type=_positive_float, default=None,
                   metavar="N",
                   help="fly N × faster than real time against a SITL "
                        "running `uam-drake sitl --speedup N` (every "
                        "timeout, rate, --duration and --wait in its "
                        "seconds); refused unless the autopilot reports "
                        "SIM_SPEEDUP N (default: hardware.speedup, 1)")
    p.add_argument("--camera-calibration", default=None, metavar="FILE",
                   help="the camera's calibration in OpenCV's layout "
                        "(camera_matrix, distortion_coefficients, "
                        "image_width, image_height; e.g. an earlier run's "
                        "camera_estimate.yaml): the controller uses it "
                        "(servo.intrinsics known) instead of estimating "
                        "the lens")
    _no_mcap(p)
    _foxglove(p)
    p.set_defaults(run=_deploy)


def _AddSitlArguments(p):
    from uam_drake.sitl.cli import AddSitlArguments
    AddSitlArguments(p)
    p.add_argument("--out", default="out/sitl",
                   help="output folder of run.mcap, the vehicle's true "
                        "state (default: %(default)s)")
    _no_mcap(p)
    _foxglove(p)
    p.set_defaults(run=_sitl)


def _features(parser, default=None, help="override vision.feature_source"):
    parser.add_argument("--features", type=_feature_source,
                        default=default,
                        metavar="{rendered,ground-truth,planar-marker}",
                        help=help + " (- or _ both work)")


def _no_mcap(parser):
    parser.add_argument("--no-mcap", action="store_true",
                        help="skip run.mcap, the recording for Foxglove "
                             "(camera frames, detections, transforms, "
                             "scene, every log array; docs/recordings.md)")


def _foxglove(parser):
    parser.add_argument("--foxglove", type=_port, nargs="?", const=8765,
                        default=None, metavar="PORT",
                        help="serve the run's channels live to Foxglove "
                             "(Open connection, Foxglove WebSocket) on "
                             "PORT (default 8765; 0: a free one, logged) "
                             "of --foxglove-host")
    parser.add_argument("--foxglove-host", default="127.0.0.1",
                        metavar="HOST",
                        help="the address the live server listens on "
                             "(default: %(default)s, this machine only; "
                             "0.0.0.0 lets other machines watch)")


def _port(text):
    return _number(text, int, lambda v: 0 <= v <= 65535,
                   "a port number 0-65535")


def _live(args):
    """The live server's (host, port) of ``--foxglove`` (None: off)."""
    if getattr(args, "foxglove", None) is None:
        return None
    return (args.foxglove_host, args.foxglove)


def _AddExportArguments(p):
    p.add_argument("--ros2", required=True, metavar="RUN_DIR",
                   help="a run's output folder (its run.mcap) to export as "
                        "a ROS 2 bag")
    p.add_argument("--out", required=True, metavar="BAG_DIR",
                   help="the bag folder to write (must not exist)")
    p.set_defaults(run=_export)


def _meshcat(parser):
    parser.add_argument("--meshcat", action="store_true",
                        help="watch live in Meshcat (its URL is printed on "
                             "stderr; default: no live viewer)")


def _no_progress(parser):
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar on stderr")


def main(argv=None) -> int:
    """Runs the command line ``argv`` (default ``sys.argv[1:]``) and
    returns its exit code (see the module docstring)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    ConfigureLogging("info")
    try:
        args = MakeParser().parse_args(argv)
        # (no set_defaults: the parent's actions are shared with the verbs)
        args.log_level = getattr(args, "log_level", "info")
        args.debug = getattr(args, "debug", False)
        ConfigureLogging(args.log_level)
        return args.run(args)
    except (ScenarioError, UsageError) as e:
        if debug:
            traceback.print_exc()
        message = " ".join(str(e).split())
        sys.stderr.write(f"{PROG}: error: {message}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG}: interrupted\n")
        return 130
    except Exception:
        traceback.print_exc()
        sys.stderr.write(f"{PROG}: internal error (a bug; please report it "
                         "with the traceback above)\n")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
