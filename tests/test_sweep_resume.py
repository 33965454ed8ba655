"""The sweep's N runs (seeds without room for their pole replaced by
further draws), its resume after a SIGKILL (process pool and a real local
Dask cluster on 127.0.0.1), the journal's torn last line, a resume with
other arguments refused, and ``--lens random``."""

import csv
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uam_drake.analysis import sweep
from uam_drake.analysis import sweep_store
from uam_drake.cli import main
from uam_drake.scenario import LoadScenario, WithFeatureSource
from uam_drake.vision.lens import folds_inside_image

SEEDS = 3          # ground-truth missions of the resume tests (~2-4 s each)
FIRST_SEED = 70
WALL = "wall_seconds"


def base():
    return WithFeatureSource(LoadScenario(), "ground_truth")


def sweep_args(*extra):
    return ["sweep", "--runs", str(SEEDS), "--first-seed", str(FIRST_SEED),
            "--no-progress", *extra]


def read_csv(path):
    """The whole rows of a CSV (a line without its end, torn by a kill,
    left out)."""
    with open(path, newline="") as f:
        text = f.read()
    return list(csv.DictReader(io.StringIO(text[:text.rfind("\n") + 1])))


def without_wall(path):
    """results.csv's header and rows with the wall-time column blanked."""
    text = Path(path).read_text()
    rows = list(csv.reader(io.StringIO(text)))
    wall = rows[0].index(WALL)
    return [r[:wall] + r[wall + 1:] for r in rows]


# ---------------------------------------------------------------- fakes

class _FakeResult:
    def __init__(self, summary):
        self._summary = summary

    def summary(self):
        return dict(self._summary)


def fake_summary(scenario, **extra):
    """A successful mission's summary whose numbers come from the seed."""
    s = dict(success=True, aborted=False, focal_length_estimate=801.0,
             focal_length_true=scenario.camera.focal_length,
             collisions=0, time_to_target=9.0 + scenario.seed,
             final_position_error=0.01, final_orientation_error=0.01,
             min_obstacle_distance=0.7, max_joint_limit_violation=0.0,
             mission_time=30.0, hold_rms_position_error=0.003,
             hold_rms_orientation_error=0.0005,
             hold_max_position_error=0.004, wind_speed_mean=0.0)
    s.update(extra)
    return s


@pytest.fixture
def no_room_for(monkeypatch):
    """Seeds in the returned set have a servo path too short for a pole
    (0.5 m); the others 1.2 m. Missions are not flown: RunMission returns
    fake_summary. Serial sweeps only (--jobs 1: the patches do not reach
    worker processes)."""
    seeds = set()

    def segment(scenario):
        # 3 m to the side of the start, the waypoint and the goal, which
        # the pole must keep r_I from: only the length decides.
        length = 0.5 if scenario.seed in seeds else 1.2
        return np.array([0.0, 3.0]), np.array([length, 3.0])
    monkeypatch.setattr(sweep, "servo_segment", segment)
    monkeypatch.setattr("uam_drake.mission.diagram.RunMission",
                        lambda scenario, **kw: _FakeResult(
                            fake_summary(scenario)))
    return seeds


# ---------------------------------------------------------- replacement

def test_runs_are_missions_flown_with_seeds_replaced_in_order(
        no_room_for, tmp_path, capsys):
    """--runs 4 with seeds 1 and 4 without room: seeds 0, 2, 3, 5 flown
    in both variants (1 replaced by 4, which is replaced by 5), reported
    on stderr, in replaced.csv and summary.json, never as runs; the same
    command gives the same seeds."""
    no_room_for.update({1, 4})
    args = ["sweep", "--runs", "4", "--obstacle", "servo", "--jobs", "1",
            "--no-progress", "--tasks", "S+G", "I+S+G+L"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    for variant in ("S+G", "I+S+G+L"):
        entry = summary[variant]
        assert entry["runs"] == 4 and entry["replaced"] == 2
        assert entry["skipped"] == 0 and entry["crashed"] == 0
        assert entry["replacements"] == [[1, 4], [4, 5]]
    runs = read_csv(tmp_path / "a" / "results.csv")
    assert [(r["variant"], r["seed"], r["replaces"]) for r in runs] == [
        (v, s, p) for v in ("I+S+G+L", "S+G")
        for s, p in (("0", ""), ("2", ""), ("3", ""), ("5", "4"))]
    replaced = read_csv(tmp_path / "a" / "replaced.csv")
    assert [(r["variant"], r["seed"], r["replaced_by"]) for r in replaced
            ] == [(v, s, b) for v in ("I+S+G+L", "S+G")
                  for s, b in (("1", "4"), ("4", "5"))]
    assert all(r["status"].startswith("replaced: servo path 0.50 m")
               for r in replaced)
    assert "seed 1: servo path 0.50 m" in captured.err
    assert "replaced by a further draw (seed 4 drawn)" in captured.err
    assert "variant S+G: 2 seeds replaced" in captured.err
    assert "2 seeds replaced (no room for the pole on their servo path; " \
        "not runs): 1 by 4, 4 by 5" in captured.err
    # The same command, the same seeds and files (but the wall time).
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    assert (without_wall(tmp_path / "a" / "results.csv")
            == without_wall(tmp_path / "b" / "results.csv"))


def test_pairing_does_not_depend_on_the_order_runs_finish():
    """The seeds without room take the further draws in seed order
    whichever order the rows come back in."""
    cases = [sweep.SweepCase(s, obstacle="servo") for s in range(4)]
    no_room = {1, 2, 5}
    rows = [dict(variant="default", seed=s,
                 status=(f"{sweep.NO_ROOM}: short" if s in no_room
                         else "ok"), success=s not in no_room)
            for s in range(7)]     # 0-3, then the further draws 4, 5, 6
    labelled = []
    for order in (range(7), reversed(range(7)), [5, 0, 2, 6, 1, 4, 3]):
        plan = sweep._Plan(cases)
        for _ in no_room:
            plan.Draw("default")
        labelled.append(plan.Label([rows[i] for i in order]))
    assert labelled[0] == labelled[1] == labelled[2]
    by_seed = {r["seed"]: r for r in labelled[0]}
    # 1 by 4; 2 by 5, which has no room either and is replaced by 6.
    assert [by_seed[s]["replaced_by"] for s in (1, 2, 5)] == [4, 5, 6]
    assert [by_seed[s]["replaces"] for s in (0, 3, 4, 6)] == [
        None, None, 1, 5]
    assert all(by_seed[s]["status"].startswith("replaced: ")
               for s in (1, 2, 5))


def test_draw_budget_leaves_a_seed_skipped_and_says_so(no_room_for,
                                                      tmp_path):
    no_room_for.update({1, 4})
    rows = sweep.RunSweep(base(), [sweep.SweepCase(s, obstacle="servo")
                                   for s in range(4)], jobs=1,
                          progress=False, max_draws=1)
    summary = sweep.Summarize(rows)["default"]
    assert summary["runs"] == 3 and summary["replaced"] == 1
    assert summary["skipped"] == 1
    skipped = [r for r in rows if sweep.is_skipped(r)]
    assert [r["seed"] for r in skipped] == [4]


# --------------------------------------------------------------- resume

def test_resume_continues_the_replacement_draws(no_room_for, tmp_path):
    """A sweep killed after seed 1 was found without room (its further
    draw, 4, not yet run) resumes to the same seeds, pairing and files."""
    no_room_for.update({1, 4})
    cases = [sweep.SweepCase(s, obstacle="servo") for s in range(4)]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    sweep.WriteSweep(sweep.RunSweep(base(), cases, jobs=1, progress=False,
                                    folder=whole), whole)
    killed.mkdir()
    shutil.copy(whole / "sweep.json", killed)
    for name, seeds in (("results.csv", ("0", "2")), ("replaced.csv", ("1",))):
        lines = (whole / name).read_text().splitlines(keepends=True)
        (killed / name).write_text("".join(
            [lines[0]] + [line for line in lines[1:]
                          if next(csv.reader([line]))[
                              next(csv.reader([lines[0]])).index("seed")]
                          in seeds]))
    rows = sweep.RunSweep(base(), cases, jobs=1, progress=False,
                          folder=killed, resume=True)
    sweep.WriteSweep(rows, killed)
    for name in ("results.csv", "replaced.csv"):
        assert without_wall(killed / name) == without_wall(whole / name)
    assert [r["seed"] for r in rows if sweep.is_run(r)] == [0, 2, 3, 5]



@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted ground-truth sweep of SEEDS seeds (in process)."""
    out = tmp_path_factory.mktemp("reference")
    assert main(sweep_args("--jobs", "1", "--out", str(out))) == 0
    return out


def _start(args, log):
    return subprocess.Popen(
        [sys.executable, "-m", "uam_drake.cli", *args], stdout=log,
        stderr=subprocess.STDOUT, start_new_session=True)


def _kill_after_first_row(proc, results, log, timeout=120.0):
    """SIGKILLs ``proc``'s process group once results.csv holds a row;
    returns the rows there after the kill."""
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if results.exists() and len(
                    results.read_text().splitlines()) >= 2:
                break
            if proc.poll() is not None:
                pytest.fail(f"the sweep ended (code {proc.returncode}) "
                            "before it could be killed:\n"
                            + Path(log.name).read_text())
            time.sleep(0.02)
        else:
            pytest.fail("no row in results.csv within the time out")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    return read_csv(results)


def _kill_and_resume(tmp_path, reference, extra):
    out = tmp_path / "killed"
    with open(tmp_path / "log.txt", "w") as log:
        proc = _start(sweep_args(*extra, "--out", str(out)), log)
        before = _kill_after_first_row(proc, out / "results.csv", log)
    assert 1 <= len(before) < SEEDS, "the kill came too late to test"
    with open(tmp_path / "resume.txt", "w") as log:
        proc = _start(sweep_args(*extra, "--resume", str(out)), log)
        assert proc.wait(timeout=300) == 0, (
            tmp_path / "resume.txt").read_text()
    after = read_csv(out / "results.csv")
    # Nothing redone: the rows written before the kill kept as they were.
    kept = {(r["variant"], r["seed"]): r for r in after}
    for row in before:
        assert kept[(row["variant"], row["seed"])] == row
    assert len(after) == SEEDS
    assert (without_wall(out / "results.csv")
            == without_wall(reference / "results.csv"))
    for name in ("summary.json", "table.md"):
        assert (out / name).read_text() == (reference / name).read_text()


def test_a_killed_sweep_resumes_on_the_process_pool(tmp_path, reference):
    _kill_and_resume(tmp_path, reference, ["--jobs", "2"])


def test_a_killed_sweep_resumes_on_a_local_dask_cluster(tmp_path,
                                                        reference):
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True,
        host="127.0.0.1", scheduler_port=0, dashboard_address=None)
    try:
        _kill_and_resume(tmp_path, reference,
                         ["--dask", cluster.scheduler_address])
    finally:
        cluster.close()


def test_a_torn_last_line_is_dropped_and_run_again(tmp_path, reference,
                                                   capsys):
    out = tmp_path / "torn"
    shutil.copytree(reference, out)
    lines = (out / "results.csv").read_bytes().split(b"\r\n")
    # Header, the first run, and half of the second (no line end).
    (out / "results.csv").write_bytes(
        b"\r\n".join(lines[:2]) + b"\r\n" + lines[2][:len(lines[2]) // 2])
    rows, torn = sweep_store.ReadJournal(out / "results.csv")
    assert torn and len(rows) == 1
    assert main(sweep_args("--jobs", "1", "--resume", str(out))) == 0
    assert "torn last line" in capsys.readouterr().err
    assert (without_wall(out / "results.csv")
            == without_wall(reference / "results.csv"))


def test_journal_reads_back_what_it_wrote(tmp_path):
    """Values round-trip exactly; a damaged line before the last is an
    error, not a silent drop."""
    columns = ["a", "b", "status", "variant"]
    path = tmp_path / "j.csv"
    appender = sweep_store._Appender(path, columns)
    rows = [dict(a=0.1 + 0.2, b=None, status="crashed: X:\nline two",
                 variant="1"),
            dict(a=float("nan"), b=True, status="ok", variant="v"),
            dict(a=3, b=-1e-300, status="ok", variant="v")]
    for row in rows:
        appender.Write(row)
    appender.Close()
    back, torn = sweep_store.ReadJournal(path, columns)
    assert not torn and back[0]["a"] == 0.1 + 0.2 and back[0]["b"] is None
    assert back[0]["status"] == "crashed: X: line two"
    assert back[0]["variant"] == "1" and np.isnan(back[1]["a"])
    assert back[1]["b"] is True and back[2]["a"] == 3
    assert back[2]["b"] == -1e-300
    text = path.read_text()
    path.write_text(text.replace("True", "True,extra"))
    with pytest.raises(sweep_store.SweepFolderError, match="line 3"):
        sweep_store.ReadJournal(path, columns)
    # A torn tail is cut off before the next row is appended.
    path.write_text(text + "0.5,Fal")
    appender = sweep_store._Appender(path, columns)
    appender.Write(dict(a=1.0, status="ok", variant="w"))
    appender.Close()
    back, torn = sweep_store.ReadJournal(path, columns)
    assert not torn and [r["variant"] for r in back] == ["1", "v", "v", "w"]


def test_resume_with_other_arguments_is_refused(tmp_path, reference,
                                                capsys):
    """Other flags, another scenario, a folder without sweep.json, or
    --out elsewhere: one line, exit 2, and nothing run or written."""
    out = tmp_path / "other"
    shutil.copytree(reference, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    resume = ["--first-seed", str(FIRST_SEED), "--jobs", "1",
              "--no-progress", "--resume", str(out)]
    for args, says in (
            (["--runs", str(SEEDS + 1), *resume],
             "--runs: 3 in the folder, 4 here"),
            (["--runs", str(SEEDS), "--obstacle", "approach", *resume],
             "--obstacle: 'none' in the folder, 'approach' here"),
            (["realistic.yaml", "--runs", str(SEEDS), *resume],
             "another base scenario"),
            (["--runs", str(SEEDS), *resume[:-1], str(tmp_path)],
             "no sweep.json"),
            (["--runs", str(SEEDS), *resume, "--out", str(tmp_path / "x")],
             "give one")):
        assert main(["sweep", *args]) == 2, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1, err
        assert err.startswith("uam-drake: error: ") and says in err, err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not (tmp_path / "x").exists()


# ------------------------------------------------------------------ lens

def test_random_lens_is_seeded_in_range_and_never_folds():
    camera = base().camera
    centre = np.array(camera.ImageCentre())
    draws = []
    for seed in range(300):
        s = sweep.RandomLens(base(), seed)
        pp, d = np.array(s.camera.principal_point), s.camera.distortion
        assert np.all(np.abs(pp - centre) <= sweep.LENS_PRINCIPAL_POINT_OFFSET)
        assert -0.4 <= d[0] <= 0.2 and -0.1 <= d[1] <= 0.2
        assert abs(d[2]) <= 0.003 and abs(d[3]) <= 0.003 and d[4] == 0.0
        assert not folds_inside_image(camera.width, camera.height,
                                      camera.focal_length, pp, d)
        draws.append([*pp, *d])
    draws = np.array(draws)
    assert draws[:, 2].min() < -0.35 and draws[:, 2].max() > 0.15
    again = sweep.RandomLens(base(), 17).camera
    assert again.principal_point == list(draws[17, :2])
    assert again.distortion == list(draws[17, 2:])
    # The lens has its own stream: the mission's draws do not change.
    plain = sweep.DrawScenario(base(), sweep.SweepCase(17))
    lens = sweep.DrawScenario(base(), sweep.SweepCase(17, lens="random"))
    assert lens.servo.desired_camera_pose == plain.servo.desired_camera_pose
    assert (lens.station.initial_base_position
            == plain.station.initial_base_position)
    assert lens.mission.waypoints == plain.mission.waypoints
    assert lens.camera.distortion == list(draws[17, 2:])


def test_random_lens_redraws_a_folding_lens_from_its_stream():
    """With a short focal length (the image's corners 2 normalized units
    out) most draws fold: the lens is the first draw of the stream that
    does not."""
    wide = base()
    wide.camera.focal_length = 200.0
    c = wide.camera
    for seed in range(20):
        rng = np.random.default_rng([seed, sweep._LENS_STREAM])
        folded = 0
        while True:
            pp = np.array(c.ImageCentre()) + rng.uniform(-30, 30, 2)
            k1, k2 = rng.uniform(-0.4, 0.2), rng.uniform(-0.1, 0.2)
            p1, p2 = rng.uniform(-0.003, 0.003, 2)
            d = [k1, k2, p1, p2, 0.0]
            if not folds_inside_image(c.width, c.height, 200.0, pp, d):
                break
            folded += 1
        got = sweep.RandomLens(base_with(200.0), seed).camera
        assert got.distortion == d and got.principal_point == list(pp)
        assert not folds_inside_image(c.width, c.height, 200.0,
                                      got.principal_point, got.distortion)
        if folded:
            return
    pytest.fail("no seed drew a folding lens first: the test shows nothing")


def base_with(focal_length):
    s = base()
    s.camera.focal_length = focal_length
    return s


@pytest.mark.parametrize("estimates", [True, False])
def test_lens_columns_in_results_csv(monkeypatch, tmp_path, estimates):
    """--lens random: results.csv holds the drawn lens (true_*), the
    summary's estimates (est_*; empty when the summary has none) and the
    errors; table.md the errors."""
    def fake(scenario, **kw):
        cam = scenario.camera
        extra = dict(principal_point_estimate=[
            cam.principal_point[0] + 3.0, cam.principal_point[1] - 4.0],
            distortion_estimate=[cam.distortion[0] + 0.01,
                                 *cam.distortion[1:]]) if estimates else {}
        return _FakeResult(fake_summary(scenario, focal_length_estimate=808.0,
                                        **extra))
    monkeypatch.setattr("uam_drake.mission.diagram.RunMission", fake)
    out = tmp_path / "lens"
    assert main(["sweep", "--runs", "2", "--lens", "random", "--jobs", "1",
                 "--no-progress", "--out", str(out)]) == 0
    rows = read_csv(out / "results.csv")
    for row in rows:
        drawn = sweep.RandomLens(base(), int(row["seed"])).camera
        true = [*drawn.principal_point, *drawn.distortion]
        assert [float(row[f"true_{k}"]) for k in (
            "u0", "v0", "k1", "k2", "p1", "p2", "k3")] == true
        assert float(row["focal_length_error_fraction"]) == pytest.approx(
            0.01)
        if estimates:
            assert float(row["est_u0"]) == pytest.approx(true[0] + 3.0)
            assert float(row["principal_point_error"]) == pytest.approx(5.0)
            assert float(row["k1_error"]) == pytest.approx(0.01)
        else:
            assert row["est_u0"] == row["principal_point_error"] == ""
            assert row["k1_error"] == ""
    table = (out / "table.md").read_text()
    assert "principal point err. [px]" in table and "k1 err." in table
    summary = json.loads((out / "summary.json").read_text())["default"]
    assert summary["focal_length_error_fraction"]["mean"] == pytest.approx(
        0.01)
