"""The command line: --help on every subcommand, and the main job."""

import json
import subprocess
import sys

import numpy as np
import pytest

from uam_drake.cli import MakeParser, main

SUBCOMMANDS = ["simulate", "sweep", "analyze", "free-camera", "fig2",
               "benchmark", "export", "deploy", "sitl"]


def assert_log_has_columns(path):
    """Every array of a log.npz carries its column names (numpy alone)."""
    with np.load(path, allow_pickle=False) as log:
        data = [k for k in log.files
                if not k.endswith((".columns", ".axes")) and k != "format"]
        assert "time" in data
        for name in data:
            width = 1 if log[name].ndim == 1 else log[name].shape[1]
            assert len(log[name + ".columns"]) == width, name


def test_subcommands_are_the_documented_ones():
    parser = MakeParser()
    choices = parser._subparsers._group_actions[0].choices
    assert sorted(choices) == sorted(SUBCOMMANDS)


@pytest.mark.parametrize("command", [[], *[[c] for c in SUBCOMMANDS]])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([*command, "--help"])
    assert exit_info.value.code == 0
    assert "usage: uam-drake" in capsys.readouterr().out


def test_free_camera_writes_outputs(tmp_path):
    out = tmp_path / "run"
    code = main(["free-camera", "--out", str(out), "--duration", "30"])
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["success"] is True
    assert summary["final_position_error"] < 0.05
    for name in ("log.npz", "pose_error.png", "camera_twist.png",
                 "focal_length.png", "image_trajectories.png"):
        assert (out / name).stat().st_size > 0
    assert_log_has_columns(out / "log.npz")
    html = (out / "replay.html").read_text()
    assert "<html" in html.lower() and len(html) > 10_000


def test_free_camera_exit_code_reports_failure(tmp_path):
    # An earlier run's replay would be taken for this run's: removed;
    # a file the verb never writes stays.
    (tmp_path / "replay.html").write_text("<html>an earlier run</html>")
    (tmp_path / "notes.txt").write_text("mine")
    code = main(["free-camera", "free_camera_classical.yaml", "--out",
                 str(tmp_path), "--no-replay"])
    assert code == 1
    assert json.loads((tmp_path / "summary.json").read_text())[
        "success"] is False
    assert not (tmp_path / "replay.html").exists()
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_bad_scenario_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("servo: {gian: 1}\n")
    result = subprocess.run(
        [sys.executable, "-m", "uam_drake.cli", "free-camera", str(bad),
         "--out", str(tmp_path / "o")], capture_output=True, text=True,
        timeout=120)
    assert result.returncode != 0
    assert "servo.gian" in result.stderr


def test_simulate_writes_the_mission_outputs(tmp_path):
    code = main(["simulate", "--out", str(tmp_path), "--features",
                 "ground-truth"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert code == 0 and summary["success"] is True
    for key in ("time_to_target", "final_position_error",
                "final_orientation_error", "min_obstacle_distance",
                "max_joint_limit_violation", "focal_length_estimate",
                "focal_length_true"):
        assert key in summary
    for name in ("log.npz", "pose_error.png", "actuator_velocities.png",
                 "task_velocities.png", "focal_length.png",
                 "image_trajectories.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert_log_has_columns(tmp_path / "log.npz")
    assert "<html" in (tmp_path / "replay.html").read_text().lower()


def test_analyze_writes_the_stability_report(tmp_path):
    # 8 rays of the region of attraction, not 100: its sampling is
    # tested in test_linearization; here the verb's wiring and report.
    assert main(["analyze", "--out", str(tmp_path), "--features",
                 "ground-truth", "--roa-rays", "8"]) == 0
    summary = json.loads((tmp_path / "stability.json").read_text())
    for key in ("hurwitz", "max_real_eigenvalue", "nullspace_dims",
                "independence_max", "orthogonality_max"):
        assert key in summary
    assert summary["nullspace_dims"][:3] == [10, 4, 3]
    assert "Hurwitz" in (tmp_path / "report.md").read_text()
    # The linearized closed loop with the plant (servo task alone).
    linearization = summary["linearization"]
    assert linearization["hurwitz"] is True
    assert linearization["transversal_max_real_eigenvalue"] < 0.0
    roa = linearization["region_of_attraction"]
    assert roa["best"] in roa["sets"]
