"""analysis/reproduce.py: every committed results entry has a step (or is
an archive), the manifests, and ``--smoke`` end to end."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "analysis"))

import reproduce  # noqa: E402


def _covered(relative: str) -> bool:
    """Is ``relative`` (a path under analysis/results) a step's output, an
    archive, a manifest, or inside one of those?"""
    owners = [s.out for s in reproduce.STEPS] + [
        str(Path(a).relative_to("analysis/results"))
        for a in reproduce.ARCHIVES]
    path = Path(relative)
    if path.name == "manifest.json":
        return True
    return any(path == Path(o) or Path(o) in path.parents for o in owners)


def test_every_committed_results_entry_has_a_step_or_is_an_archive():
    listed = subprocess.run(
        ["git", "ls-files", "analysis/results"], cwd=ROOT, check=True,
        capture_output=True, text=True).stdout.split()
    assert listed
    orphans = [p for p in listed
               if not _covered(str(Path(p).relative_to("analysis/results")))]
    assert orphans == [], f"results files no step writes: {orphans}"


def test_coverage_check_catches_an_unowned_folder():
    assert not _covered("new_study/results.json")
    assert _covered("fig3/results.json")
    assert _covered("throughput/2026-12-22/new_1/benchmark_mission.json")


def test_step_names_are_unique_and_select_refuses_unknown_names():
    names = [s.name for s in reproduce.STEPS]
    assert len(names) == len(set(names))
    assert [s.name for s in reproduce.Select(["fig3", "fig2"])] == \
        ["fig2", "fig3"]                          # STEPS' order
    with pytest.raises(ValueError, match="nonesuch"):
        reproduce.Select(["nonesuch"])


def test_a_shared_folder_keeps_every_steps_manifest_entry(tmp_path):
    grid, cameras = (next(s for s in reproduce.STEPS if s.name == n)
                     for n in ("lens", "lens_cameras"))
    reproduce.WriteManifest(tmp_path, grid, dict(wall_seconds=1.0))
    reproduce.WriteManifest(tmp_path, cameras, dict(wall_seconds=2.0))
    manifest = json.loads((tmp_path / "lens" / "manifest.json").read_text())
    assert manifest["steps"] == {"lens": dict(wall_seconds=1.0),
                                 "lens_cameras": dict(wall_seconds=2.0)}
    # A file output's manifest is its folder's.
    step = next(s for s in reproduce.STEPS if s.name == "benchmark_vision")
    assert reproduce.ManifestPath(tmp_path, step) == tmp_path / "manifest.json"


def test_smoke_refuses_the_committed_results():
    run = subprocess.run(
        [sys.executable, "analysis/reproduce.py", "--smoke", "--results",
         "analysis/results", "--only", "benchmark_vision"], cwd=ROOT,
        capture_output=True, text=True)
    assert run.returncode == 2
    assert "never writes over the committed results" in run.stderr


# The smoke run in this many parts (every step in one of them), so the
# suite's workers share it.
SMOKE_PARTS = 3


@pytest.mark.parametrize("part", range(SMOKE_PARTS))
def test_smoke_runs_every_step_and_writes_its_manifest(tmp_path, part):
    steps = reproduce.STEPS[part::SMOKE_PARTS]
    results = tmp_path / "results"
    run = subprocess.run(
        [sys.executable, "analysis/reproduce.py", "--smoke", "--no-progress",
         "--results", str(results), "--only", *(s.name for s in steps)],
        cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT,
                          capture_output=True, text=True).stdout.strip()
    for step in steps:
        if step.smoke_skip:
            assert f"{step.name}: skipped" in run.stdout
            continue
        out = results / step.out
        assert out.exists(), step.name
        if out.is_dir():
            assert any(p.name != "manifest.json" for p in out.iterdir()), \
                step.name
        else:
            json.loads(out.read_text())          # strict JSON
        entry = json.loads(reproduce.ManifestPath(results, step)
                           .read_text())["steps"][step.name]
        assert entry["returncode"] == 0 and entry["smoke"] is True
        assert entry["commit"] == head
        assert entry["wall_seconds"] > 0
        assert set(entry["machine"]["reference_us"]) == {
            "python_floats", "numpy_eigh_7x7", "drake_free_fall_step",
            "opencv_aruco_640x480"}
        assert str(results / step.out) in entry["command"]
    # Nothing landed in the committed results.
    status = subprocess.run(["git", "status", "--porcelain",
                             "analysis/results"], cwd=ROOT,
                            capture_output=True, text=True).stdout
    assert status == ""
