"""Regenerates every results folder under ``analysis/results/`` from the
current code, one named step per experiment, and writes beside each
output a manifest of how it was made.

    python analysis/reproduce.py --list
    python analysis/reproduce.py [--only NAME ...] [--jobs 2]
        [--dask tcp://HOST:8786] [--results analysis/results]
    python analysis/reproduce.py --smoke [--results out/reproduce_smoke]
    python analysis/reproduce.py --text [--check]

Each step runs its command (an ``analysis/*.py`` script or a ``uam-drake``
verb) as a child process with this checkout first on ``PYTHONPATH``, its
output going to ``NAME.log`` under
``out/reproduce_logs/`` (``out/`` is not committed). ``--jobs`` is handed to the
steps that run a process pool, ``--dask`` to those that can run on a Dask
scheduler (the sweeps); steps run one after another, each using the
cores it is given. A step that renders with RenderEngineGl runs under
``xvfb-run -a``.

Every output gets a manifest: a folder its ``manifest.json``, a JSON file
directly in the results folder the ``manifest.json`` of that folder; a
manifest maps step name → the exact command, the commit (``git rev-parse
HEAD``) and whether the tree was dirty, the date (UTC), the machine's
description and speed reference (``uam_drake.analysis.machine``), the wall
time, the exit code and whether it was a smoke run. Several steps may
share a folder (the lens study's grid and its cameras); each keeps its
own entry.

``--smoke`` runs every step at toy size (one seed, one case, a short
simulated time: the ``smoke`` arguments of each step) into a scratch
folder (default ``out/reproduce_smoke``, never the committed results);
tests/test_reproduce.py runs it. The machine reference is measured once
per smoke run, not before each step.

``ARCHIVES`` lists the folders that record older code (the "before" of a
comparison, a session's snapshot); they are kept as they are and no step
writes them. Every entry of ``analysis/results/`` is either a step's
output or an archive (tests/test_reproduce.py).

``--text`` regenerates the numbers quoted in README.md and docs/*.md from
the results files (analysis/quote.py); ``--text --check`` only reports
the blocks that differ.
"""

import argparse
import dataclasses
import datetime
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "analysis" / "results"
sys.path.insert(0, str(ROOT))

PY = "python"          # stands for this interpreter in a step's command
CLI = "uam-drake"      # stands for ``python -m uam_drake.cli``


@dataclasses.dataclass
class Step:
    """One experiment: what it runs, where it writes, how long it takes."""
    name: str               # the step's name (``--only NAME``)
    out: str                # output folder or JSON file, relative to the results folder
    command: list           # argv; "python"/"uam-drake" stand for this interpreter/the CLI
    smoke: list             # the arguments replacing ``command[2:]`` (scripts) or
                            # ``command[2:]`` after the verb (CLI) in a smoke run
    writes: str             # what it writes, for --list
    cost: str               # rough wall time of the full step on 2 cores, for --list
    jobs: bool = False      # takes --jobs N
    dask: bool = False      # takes --dask ADDRESS
    display: bool = False   # needs an X display (runs under xvfb-run -a)
    out_flag: str = "--out"  # the flag that names the output
    post: str = None        # a function of this module run after the command: f(out, smoke)
    smoke_skip: str = None  # why the step has no toy size (then smoke runs skip it)

    def argv(self, results: Path, smoke: bool, jobs: int, dask: str) -> list:
        """The full argv of this step (interpreter included)."""
        head, body = _split(self.command)
        args = list(self.smoke if smoke else body)
        out = results / self.out
        args += [self.out_flag, str(out)]
        if self.jobs:
            args += ["--jobs", str(1 if smoke else jobs)]
        if self.dask and dask:
            args += ["--dask", dask]
        argv = [sys.executable if a == PY else a for a in head] + args
        if head[0] == CLI:
            argv = [sys.executable, "-m", "uam_drake.cli"] + head[1:] + args
        if self.display and not os.environ.get("DISPLAY"):
            argv = ["xvfb-run", "-a"] + argv
        return argv

    def shown(self, results: Path, smoke: bool, jobs: int, dask: str) -> str:
        """The command as a person would type it (paths relative to the
        checkout)."""
        argv = self.argv(results, smoke, jobs, dask)
        text = shlex.join(argv).replace(sys.executable + " -m uam_drake.cli",
                                        CLI).replace(sys.executable, PY)
        return text.replace(str(ROOT) + "/", "")


def _split(command):
    """(head, body): head is the program (``python script`` or ``uam-drake
    verb``), body its arguments."""
    return command[:2], command[2:]


def _script(path, *args):
    return [PY, path, *args]


def _cli(verb, *args):
    return [CLI, verb, *args]


SWEEP_SMOKE = ["--runs", "1", "--stop", "target", "--no-progress"]

STEPS = [
    # --- benchmarks (one JSON each, directly in the results folder)
    Step("benchmark_vision", "benchmark_vision.json",
         _cli("benchmark"), ["--repeats", "5"],
         "UPnP, refinement, image Jacobian, estimator step timings", "1 min"),
    Step("benchmark_controller", "benchmark_controller.json",
         _script("analysis/benchmark_controller.py"),
         ["--repeats", "3", "--rounds", "1"],
         "one controller step per task arrangement (median, p95)", "3 min"),
    Step("benchmark_detector", "benchmark_detector.json",
         _script("analysis/benchmark_detector.py"),
         ["--frames", "1", "--repeats", "1"],
         "marker detector time and corner accuracy, 640x480 and 1280x960",
         "2 min"),
    Step("benchmark_pipeline", "benchmark_pipeline.json",
         _script("analysis/benchmark_pipeline.py"),
         ["--repeats", "2", "--times", "1"],
         "pixels -> command per stage (detector, estimator, controller)",
         "2 min"),
    Step("benchmark_mission", "benchmark_mission.json",
         _script("analysis/benchmark_mission.py"),
         ["--repeats", "1", "--sweep-runs", "0", "--duration", "1"],
         "mission real-time factors (ground truth, rendered), sweep "
         "throughput", "5 min"),
    Step("benchmark_mission_realistic", "benchmark_mission_realistic.json",
         _script("analysis/benchmark_mission.py", "--scenario",
                 "realistic.yaml", "--sweep-runs", "0"),
         ["--scenario", "realistic.yaml", "--repeats", "1", "--sweep-runs",
          "0", "--duration", "1"],
         "realistic.yaml's real-time factors", "3 min"),
    Step("benchmark_station", "benchmark_station.json",
         _script("analysis/benchmark_station.py"), ["--duration", "0.2"],
         "the station alone, with and without the camera", "1 min"),
    Step("benchmark_signing", "benchmark_signing.json",
         _script("analysis/benchmark_signing.py"),
         ["--repeats", "20", "--seconds", "0.3"],
         "MAVLink 2 signing's cost per message and on the link's loop",
         "1 min"),
    Step("benchmark_hardware", "benchmark_hardware.json",
         _script("analysis/benchmark_hardware.py"),
         ["--reads", "3", "--seconds", "0.3"],
         "sync reads on the Dynamixel emulator, arm bus rate, real-time "
         "loop pacing", "1 min"),
    Step("station_characterization", "station_characterization.json",
         _script("analysis/station_characterization.py"), ["--smoke"],
         "open-loop station responses (hover, steps, arm disturbance)",
         "2 min"),
    Step("plant_rate", "throughput/plant_rate/plant_rate.json",
         _script("analysis/benchmark_plant_rate.py", "--rounds", "3"),
         ["--rounds", "1", "--duration", "1"],
         "the plant's step times by cause, one more step's cost, the servo "
         "on the grid (without --compare: that needs a second checkout)",
         "5 min"),
    Step("recording", "recording/benchmark.json",
         _script("analysis/benchmark_recording.py"),
         ["--duration", "1", "--repeats", "1"],
         "run.mcap's cost per control period and size per minute", "4 min"),
    Step("live_view", "recording/live_view.json",
         _script("analysis/benchmark_live_view.py"),
         ["--duration", "1", "--repeats", "1"],
         "the control period with run.mcap, the live server and a client",
         "3 min"),
    Step("renderer", "renderer/benchmark_renderer.json",
         _script("analysis/benchmark_renderer.py", "--mission"),
         ["--views", "1", "--rounds", "1"],
         "RenderEngineVtk vs RenderEngineGl: frame time, corner error, "
         "a rendered mission each", "6 min", display=True),
    Step("profile", "profile",
         _script("analysis/profile_mission.py"), ["--duration", "1"],
         "where a ground-truth and a rendered mission spend their time; "
         "the floors", "4 min"),
    # --- the paper's experiments
    Step("fig2", "fig2", _script("analysis/fig2_free_camera.py"),
         ["--seeds", "1", "--accuracy-scenes", "1", "--smoke"],
         "Fig. 2 plots, focal accuracy, Monte Carlo (results.json, "
         "monte_carlo.csv, report.md)", "8 min", jobs=True),
    Step("fig3", "fig3", _script("analysis/fig3_safety.py"),
         ["--smoke"],
         "Fig. 3 in the paper's and the head-on geometry, both readings",
         "5 min", jobs=True),
    Step("paper_uam", "paper_uam",
         _script("analysis/paper_uam_experiments.py", "--runs", "20"),
         ["--runs", "1", "--smoke"],
         "Table II (stacks, laws), Figs. 3, 4, 5, 7, 8, 9", "10 min",
         jobs=True),
    Step("paper_table2", "paper_table2",
         _script("analysis/paper_protocols.py", "--runs", "20"),
         ["--runs", "1", "--smoke"],
         "Table II and Fig. 5 under the paper's protocol: varied initial "
         "conditions and desired camera poses, stop at the target",
         "30 min", jobs=True),
    Step("free_camera_rendered", "free_camera_rendered",
         _script("analysis/free_camera_rendered.py"), ["--smoke"],
         "the free camera on rendered pixels vs ground truth, zoom, planar "
         "mode, classical IBVS", "6 min"),
    Step("stability", "stability", _cli("analyze"),
         ["--features", "ground-truth", "--skip-linearization",
          "--roa-rays", "0"],
         "stability along the servo (Eq. 29), the plant-in-the-loop "
         "linearization and its certificates", "1 min"),
    # --- the precision hold (docs/precision_hold.md)
    Step("precision_hold", "precision_hold",
         _script("analysis/precision_hold.py"),
         ["--features", "ground_truth", "--smoke"],
         "the rendered default mission's hold, constant/adaptive gain, "
         "with and without settling", "5 min"),
    Step("precision_hold_ground_truth", "precision_hold/ground_truth",
         _script("analysis/precision_hold.py", "--features", "ground_truth"),
         ["--features", "ground_truth", "--smoke"],
         "the same on ground-truth features", "1 min"),
    Step("precision_hold_no_pixel_noise",
         "precision_hold/ground_truth_no_pixel_noise",
         _script("analysis/precision_hold.py", "--features", "ground_truth",
                 "--pixel-std", "0"),
         ["--features", "ground_truth", "--pixel-std", "0", "--smoke"],
         "ground truth without pixel noise", "1 min"),
    Step("precision_hold_tasks_IS",
         "precision_hold/ground_truth_no_pixel_noise_tasks_IS",
         _script("analysis/precision_hold.py", "--features", "ground_truth",
                 "--pixel-std", "0", "--tasks", "I+S"),
         ["--features", "ground_truth", "--pixel-std", "0", "--tasks", "I+S",
          "--smoke"],
         "ground truth without pixel noise, stack I+S only", "1 min"),
    Step("precision_hold_realistic", "precision_hold/realistic",
         _script("analysis/precision_hold.py", "--scenario", "realistic.yaml",
                 "--features", "rendered", "ground_truth"),
         ["--scenario", "realistic.yaml", "--features", "ground_truth",
          "--smoke"],
         "the hold in realistic.yaml's wind", "6 min"),
    Step("precision_hold_sweep_default", "precision_hold/sweep_default",
         _cli("sweep", "default.yaml", "--features", "ground-truth", "--runs",
              "100"), ["default.yaml", "--features", "ground-truth",
                       *SWEEP_SMOKE],
         "100 seeds, constant gain", "12 min", jobs=True, dask=True),
    Step("precision_hold_sweep_adaptive_gain",
         "precision_hold/sweep_adaptive_gain",
         _cli("sweep", "adaptive_gain.yaml", "--features", "ground-truth",
              "--runs", "100"),
         ["adaptive_gain.yaml", "--features", "ground-truth", *SWEEP_SMOKE],
         "100 seeds, adaptive gain", "10 min", jobs=True, dask=True),
    Step("precision_hold_sweep_obstacle_default",
         "precision_hold/sweep_obstacle_default",
         _cli("sweep", "default.yaml", "--features", "ground-truth", "--runs",
              "100", "--obstacle", "approach"),
         ["default.yaml", "--features", "ground-truth", "--obstacle",
          "approach", *SWEEP_SMOKE],
         "100 seeds with a pole beside the approach, constant gain",
         "12 min", jobs=True, dask=True),
    Step("precision_hold_sweep_obstacle_adaptive_gain",
         "precision_hold/sweep_obstacle_adaptive_gain",
         _cli("sweep", "adaptive_gain.yaml", "--features", "ground-truth",
              "--runs", "100", "--obstacle", "approach"),
         ["adaptive_gain.yaml", "--features", "ground-truth", "--obstacle",
          "approach", *SWEEP_SMOKE],
         "100 seeds with a pole beside the approach, adaptive gain",
         "10 min", jobs=True, dask=True),
    # --- obstacle and no-obstacle sweeps (docs/results.md §2)
    Step("sweep_no_obstacle", "sweep_no_obstacle/after",
         _cli("sweep", "--runs", "100", "--first-seed", "50000"),
         ["--first-seed", "50000", *SWEEP_SMOKE],
         "100 seeds without obstacles (seeds 50000 on)", "12 min",
         jobs=True, dask=True),
    Step("sweep_obstacle_approach", "sweep_obstacle_approach",
         _cli("sweep", "--obstacle", "approach", "--runs", "200",
              "--first-seed", "50000"),
         ["--obstacle", "approach", "--first-seed", "50000", *SWEEP_SMOKE],
         "200 seeds with a pole beside the approach route", "25 min",
         jobs=True, dask=True),
    Step("sweep_obstacle_servo", "sweep_obstacle_servo",
         _cli("sweep", "--obstacle", "servo", "--runs", "480",
              "--first-seed", "50000"),
         ["--obstacle", "servo", "--first-seed", "50000", *SWEEP_SMOKE],
         "a pole on or near each servo path (480 seeds; skipped ones "
         "replaced)", "60 min", jobs=True, dask=True),
    Step("sweep_realistic", "sweep_realistic",
         _cli("sweep", "realistic.yaml", "--features", "ground-truth",
              "--runs", "100"),
         ["realistic.yaml", "--features", "ground-truth", *SWEEP_SMOKE],
         "100 seeds of realistic.yaml, random wind direction", "15 min",
         jobs=True, dask=True),
    Step("realistic", "realistic",
         _script("analysis/realistic_flight.py"),
         ["--features", "ground_truth", "--cases", "calm"],
         "realistic.yaml and what each of its parts costs (seed 0)",
         "8 min", jobs=True),
    # --- mixed campaigns (issue 30)
    Step("campaign", "campaign",
         _cli("sweep", "--campaign", "--runs", "150", "--first-seed",
              "300000"),
         ["--campaign", *SWEEP_SMOKE],
         "a mixed campaign: random start, goal, wind, sensor errors, lens, "
         "obstacle and one or two faults per run", "30 min", jobs=True,
         dask=True),
    # --- the lens (docs/lens.md)
    Step("lens", "lens", _script("analysis/lens_study.py"),
         ["--quick", "--sources", "ground_truth"],
         "the lens grid: centre / estimate / known over principal-point "
         "offsets and k1, ground truth and rendered", "16 min", jobs=True),
    Step("lens_cameras", "lens", _script("analysis/lens_study.py",
                                         "--cameras"), [],
         "the shipped real-camera scenarios against the real-lens targets "
         "(cameras.json, cameras.md)", "5 min", jobs=True,
         smoke_skip="lens_study.py --cameras has no toy size"),
    Step("lens_cameras_ground_truth", "lens",
         _script("analysis/lens_study.py", "--cameras", "--sources",
                 "ground_truth"), [],
         "the same cameras' flights on ground-truth corners "
         "(cameras_ground_truth.json, .md)", "1 min", jobs=True,
         smoke_skip="lens_study.py --cameras has no toy size"),
    Step("lens_sweep_random", "lens/sweep_random",
         _cli("sweep", "--features", "ground-truth", "--lens", "random",
              "--runs", "200"),
         ["--features", "ground-truth", "--lens", "random", *SWEEP_SMOKE],
         "200 seeds, each behind a random true lens; targets.json "
         "(lens_study.SweepTargets)", "25 min", jobs=True, dask=True,
         post="_lens_targets"),
    Step("lens_render_accuracy", "lens",
         _script("analysis/lens_study.py", "--render-accuracy"),
         ["--render-accuracy", "--quick"],
         "the detector's corner error on each shipped camera's render, "
         "pinhole / lens at 1x / lens supersampled "
         "(render_accuracy.json)", "1 min"),
    Step("lens_estimator_step", "lens",
         _script("analysis/lens_study.py", "--estimator-step"),
         ["--estimator-step", "--quick"],
         "the estimator step through a real lens, centre vs estimate "
         "(estimator_step.json)", "1 min"),
]

#: Folders and files that record older code or a session's snapshot (paths
#: from the checkout): kept as committed, written by no step (each with why).
ARCHIVES = {
    "analysis/results/profile/before":
        "profile of the code before the throughput work",
    "analysis/results/profile/session_start":
        "profile at the start of a throughput session",
    "analysis/results/profile/README.md": "hand-written notes on profiles",
    "analysis/results/throughput/before": "benchmarks before issue 17",
    "analysis/results/throughput/session_start":
        "benchmarks at a session's start",
    "analysis/results/throughput/2026-12-22":
        "one day's benchmark series and its notes",
    "analysis/results/throughput/plant_rate/README.md":
        "notes on plant_rate.json's --compare run against another branch",
    "analysis/results/sweep_no_obstacle/before":
        "the no-obstacle sweep before the escape",
    "analysis/results/campaign/README.md":
        "hand-written notes on how the committed campaign was run",
    "analysis/results/sweep_obstacle":
        "the approach-obstacle sweep before the escape (8 runs); "
        "superseded by sweep_obstacle_approach",
}


def _lens_targets(out: Path, smoke: bool):
    sys.path.insert(0, str(ROOT / "analysis"))
    from lens_study import SweepTargets
    SweepTargets(out)


def _json(value) -> str:
    from uam_drake.logfile import JsonText
    return JsonText(value)


def Commit() -> dict:
    """The checkout's commit and whether its tracked files differ from it."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True,
                              text=True).stdout.strip()
    return dict(commit=git("rev-parse", "HEAD"),
                dirty=bool(git("status", "--porcelain", "--untracked-files=no",
                               "--", ".", ":(exclude)analysis/results")))


def ManifestPath(results: Path, step: Step) -> Path:
    out = results / step.out
    return (out.parent if out.suffix == ".json" else out) / "manifest.json"


def WriteManifest(results: Path, step: Step, entry: dict) -> Path:
    """Adds ``step``'s entry to its folder's manifest.json (other steps'
    entries kept)."""
    path = ManifestPath(results, step)
    path.parent.mkdir(parents=True, exist_ok=True)
    manifest = {"steps": {}}
    if path.exists():
        manifest = json.loads(path.read_text())
    manifest["steps"][step.name] = entry
    manifest["steps"] = dict(sorted(manifest["steps"].items()))
    path.write_text(_json(manifest))
    return path


def RunStep(step: Step, results: Path, *, smoke: bool, jobs: int, dask: str,
            machine: dict = None, logs: Path) -> dict:
    """Runs one step; returns its manifest entry (also written)."""
    from uam_drake.analysis.machine import MachineInfo
    argv = step.argv(results, smoke, jobs, dask)
    out = results / step.out
    (out.parent if out.suffix == ".json" else out).mkdir(parents=True,
                                                         exist_ok=True)
    logs.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join(
                   [str(ROOT)] + [p for p in os.environ.get(
                       "PYTHONPATH", "").split(os.pathsep) if p]))
    commit = Commit()
    machine = machine if machine is not None else MachineInfo()
    started = datetime.datetime.now(datetime.timezone.utc)
    start = time.perf_counter()
    with open(logs / f"{step.name}.log", "w") as log:
        log.write("$ " + shlex.join(argv) + "\n")
        log.flush()
        code = subprocess.run(argv, cwd=ROOT, env=env, stdout=log,
                              stderr=subprocess.STDOUT,
                              stdin=subprocess.DEVNULL).returncode
        if code == 0 and step.post:
            globals()[step.post](out, smoke)
    wall = time.perf_counter() - start
    entry = dict(command=step.shown(results, smoke, jobs, dask), argv=argv,
                 **commit, date=started.isoformat(timespec="seconds"),
                 machine=machine, wall_seconds=wall, returncode=code,
                 smoke=smoke)
    WriteManifest(results, step, entry)
    return entry


def Select(names) -> list:
    """The steps named (all when ``names`` is empty), in STEPS' order;
    an unknown name is a ValueError listing the known ones."""
    if not names:
        return list(STEPS)
    known = {s.name for s in STEPS}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown step(s) {', '.join(unknown)}; known: "
                         f"{', '.join(s.name for s in STEPS)}")
    return [s for s in STEPS if s.name in names]


def Listing() -> str:
    rows = ["| step | writes (under analysis/results/) | what | cost (2 "
            "cores) | --jobs | --dask |", "|---|---|---|---|---|---|"]
    for s in STEPS:
        rows.append(f"| {s.name} | {s.out} | {s.writes} | {s.cost} | "
                    f"{'yes' if s.jobs else ''} | {'yes' if s.dask else ''} |")
    rows += ["", "Archives (kept, not regenerated):"]
    rows += [f"- {k}: {v}" for k, v in ARCHIVES.items()]
    return "\n".join(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--list", action="store_true",
                        help="list the steps, what each writes, its cost")
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME",
                        help="run only these steps")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="worker processes for the steps that take "
                             "--jobs (default: the core count)")
    parser.add_argument("--dask", default=None, metavar="ADDRESS",
                        help="a Dask scheduler for the steps that take "
                             "--dask (the sweeps)")
    parser.add_argument("--smoke", action="store_true",
                        help="every step at toy size into a scratch folder")
    parser.add_argument("--results", default=None,
                        help="where to write (default analysis/results, "
                             "with --smoke out/reproduce_smoke)")
    parser.add_argument("--text", action="store_true",
                        help="regenerate the numbers quoted in README.md "
                             "and docs/ from the results (analysis/quote.py)")
    parser.add_argument("--check", action="store_true",
                        help="with --text: only report what differs")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    if args.list:
        print(Listing())
        return 0
    if args.text:
        from analysis import quote
        return quote.main(["--check"] if args.check else [])
    try:
        steps = Select(args.only)
    except ValueError as e:
        parser.error(str(e))
    results = Path(args.results or (ROOT / "out" / "reproduce_smoke"
                                    if args.smoke else RESULTS)).resolve()
    if args.smoke and results == RESULTS.resolve():
        parser.error("--smoke never writes over the committed results")
    if any(s.display for s in steps) and not os.environ.get("DISPLAY") \
            and shutil.which("xvfb-run") is None:
        parser.error("the renderer step needs an X display or xvfb-run")
    logs = ROOT / "out" / "reproduce_logs" / ("smoke" if args.smoke
                                              else "full")
    machine = None
    if args.smoke:
        from uam_drake.analysis.machine import MachineInfo
        machine = MachineInfo()
    from tqdm import tqdm
    failed, skipped = [], []
    with tqdm(steps, disable=args.no_progress, unit="step") as bar:
        for step in bar:
            bar.set_postfix_str(step.name)
            if args.smoke and step.smoke_skip:
                skipped.append(step.name)
                continue
            entry = RunStep(step, results, smoke=args.smoke, jobs=args.jobs,
                            dask=args.dask, machine=machine, logs=logs)
            status = "ok" if entry["returncode"] == 0 else "FAILED"
            tqdm.write(f"{step.name}: {status} in {entry['wall_seconds']:.1f}"
                       f" s -> {step.out}")
            if entry["returncode"]:
                failed.append(step.name)
    for name in skipped:
        print(f"{name}: skipped in a smoke run "
              f"({next(s for s in STEPS if s.name == name).smoke_skip})")
    if failed:
        print(f"failed: {', '.join(failed)} (logs in {logs})")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
