"""Pieces of the free-camera study: random scenarios, one Monte Carlo cell,
crash recording and the summary."""

import numpy as np
import pytest

from uam_drake.analysis import free_camera_study as study


def test_random_scenarios_see_every_point_and_are_seeded():
    base = study.PaperScenario()
    for seed in range(5):
        scenario = study.RandomScenario(base, seed)
        p_T = scenario.target.Points(scenario.seed)
        assert study._all_visible(scenario, scenario.free_camera.initial_pose,
                                  p_T)
        assert study._all_visible(scenario,
                                  scenario.servo.desired_camera_pose, p_T)
    a = study.RandomScenario(base, 3)
    b = study.RandomScenario(base, 3)
    assert a.free_camera.initial_pose == b.free_camera.initial_pose


def test_monte_carlo_cell_and_summary():
    rows = study.MonteCarlo(seeds=2, jobs=1,
                            methods=("classical", "uibvs_refined_filtered"),
                            focal_errors=(0.2,), pixel_noises=(1.0,),
                            progress=False)
    assert len(rows) == 4
    summary = study.SummarizeMonteCarlo(rows)
    # With s* from the assumed camera, a 20 % focal error defeats classical
    # IBVS and not UIBVS (docs/equations.md §3).
    assert summary["overall"]["uibvs_refined_filtered"]["success_rate"] == 1.0
    assert summary["overall"]["classical"]["success_rate"] == 0.0


def test_crashed_run_is_recorded(monkeypatch):
    def explode(scenario):
        raise RuntimeError("boom")
    monkeypatch.setattr(study, "RunFreeCamera", explode)
    row = study._run_case(study.Case(0, "uibvs_raw", 0.0, 0.0))
    assert row["success"] is False and row["status"].startswith("crashed")


def test_smoothness_hand_computed():
    class R:
        twist = np.array([[0, 0, 0, 0, 0, 0], [3, 4, 0, 0, 0, 1],
                          [3, 4, 0, 0, 0, 1]], dtype=float)
    s = study.smoothness(R)
    # Increments: (3,4,0) then 0 → RMS of |Δt| = sqrt((25 + 0)/2).
    assert s["rms_linear_increment"] == pytest.approx(np.sqrt(12.5))
    assert s["rms_angular_increment"] == pytest.approx(np.sqrt(0.5))
