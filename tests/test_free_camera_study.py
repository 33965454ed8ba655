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


def test_the_principal_point_method_holds_the_distortion_and_rows_report_it():
    """"uibvs_principal_point" estimates α and (u0, v0) with the distortion
    held at zero (its stated std 0), the full estimate moves the
    distortion; each row's principal-point error is the distance of the
    last estimate from the true centre, and "centre" reports 0 for both."""
    rows = {}
    for method in ("uibvs_principal_point", "uibvs_refined_filtered",
                   "uibvs_raw"):
        scenario = study.WithMethod(study.RandomScenario(
            study.PaperScenario(), 1), method, focal_error=0.2,
            pixel_std=1.0)
        scenario.free_camera.duration = 3.0
        result = study.RunFreeCamera(scenario)
        rows[method] = result
    held = rows["uibvs_principal_point"]
    assert not held.intrinsics[:, 3:].any()
    assert not held.intrinsics_std[:, 3:].any()
    assert held.intrinsics_std[-1, 1:3].min() > 0.0
    assert np.abs(rows["uibvs_refined_filtered"].intrinsics[-1, 3:]).max() \
        > 0.0
    assert study.METHODS["uibvs_refined_filtered"].get(
        "lens.distortion_std") is None
    # The row's numbers from _run_case, against the result's own series.
    row = study._run_case(study.Case(1, "uibvs_raw", 0.2, 1.0))
    assert row["principal_point_error_px"] == 0.0
    assert row["principal_point_std_px"] == 0.0
    row = study._run_case(study.Case(1, "uibvs_principal_point", 0.2, 1.0))
    full = study.RunFreeCamera(study.WithMethod(study.RandomScenario(
        study.PaperScenario(), 1), "uibvs_principal_point", focal_error=0.2,
        pixel_std=1.0))
    pp = np.array(study.PaperScenario().camera.principal_point)
    assert row["principal_point_error_px"] == pytest.approx(
        np.linalg.norm(full.intrinsics[-1, 1:3] - pp), abs=1e-12)
    assert row["principal_point_error_px"] > 0.0
    assert row["principal_point_std_px"] == pytest.approx(
        np.linalg.norm(full.intrinsics_std[-1, 1:3]), abs=1e-12)
    assert study.WithMethod(study.PaperScenario(), "uibvs_principal_point"
                            ).servo.lens.distortion_std == [0.0] * 5
    # The method table is not shared between scenarios.
    assert study.PaperScenario().servo.lens.distortion_std != [0.0] * 5
