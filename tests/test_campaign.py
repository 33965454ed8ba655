"""Mixed campaigns (uam_drake.analysis.campaign): seeded, valid draws; a
tiny campaign's results.csv records every draw and a failure's reason,
and table.md groups the failures by reason."""

import csv
import json

import numpy as np
import pytest

from uam_drake.analysis import campaign, sweep
from uam_drake.analysis.campaign import (
    CAMPAIGN_COLUMNS, CampaignCase, CampaignDraw, DrawCampaign)
from uam_drake.scenario import LoadScenario, ValidateScenario, WithFeatureSource
from uam_drake.sensors.config import FAULT_NAMES, FaultOn


def _base():
    return WithFeatureSource(LoadScenario(), "ground_truth")


def test_draws_are_a_function_of_the_seed():
    assert CampaignDraw(11) == CampaignDraw(11)
    assert CampaignDraw(11) != CampaignDraw(12)
    seed = next(s for s in range(100) if CampaignDraw(s).obstacle != "servo")
    a, b = DrawCampaign(_base(), CampaignCase(seed)), DrawCampaign(
        _base(), CampaignCase(seed))
    assert repr(a) == repr(b)


def test_draws_span_what_the_campaign_promises():
    draws = [CampaignDraw(seed) for seed in range(400)]
    kinds = [d.obstacle for d in draws]
    assert set(kinds) == set(sweep.OBSTACLE_KINDS)
    for kind in sweep.OBSTACLE_KINDS:     # uniform over the three
        assert abs(kinds.count(kind) / 400 - 1 / 3) < 0.08
    counts = [len(d.faults) for d in draws]
    assert set(counts) == {1, 2}
    names = [n for d in draws for n, _ in d.faults]
    assert set(names) == set(FAULT_NAMES)
    for d in draws:
        assert len({n for n, _ in d.faults}) == len(d.faults)
        assert 0.0 <= d.wind_speed <= campaign.CAMPAIGN_WIND_MAX
        assert not d.gusts or d.wind_speed >= 0.5
        for _, values in d.faults:
            assert campaign.CAMPAIGN_FAULT_START[0] <= values["start"] \
                <= campaign.CAMPAIGN_FAULT_START[1]
    assert 0.3 < np.mean([d.gusts for d in draws]) < 0.5


def _fake_segment(scenario):
    """A servo path without a flight: from the start to the goal's base
    position (a real one starts later on the way)."""
    from uam_drake.flight_bounds import GoalPoses
    _, X_WB = GoalPoses(scenario)
    return (np.asarray(scenario.station.initial_base_position[:2]),
            X_WB.translation()[:2].copy())


def test_three_hundred_campaign_draws_pass_the_scenario_checks(monkeypatch):
    monkeypatch.setattr(sweep, "servo_segment", _fake_segment)
    base = _base()
    kinds = set()
    for seed in range(300):
        case = CampaignCase(seed)
        try:
            scenario = DrawCampaign(base, case)
        except sweep.NoRoomForPole:
            continue
        ValidateScenario(scenario)
        draws = CampaignDraw(seed)
        kinds.add(draws.obstacle)
        on = [n for n in FAULT_NAMES if FaultOn(getattr(scenario.faults, n))]
        assert sorted(on) == sorted(n for n, _ in draws.faults)
        assert scenario.station.sensors.enabled
        assert scenario.camera.distortion != base.camera.distortion
        # The row records what the scenario flies.
        row = case.DrawColumns(base, scenario)
        assert set(row) <= set(CAMPAIGN_COLUMNS)
        name = row["fault_1"]
        assert row["fault_1_start"] == getattr(scenario.faults, name).start
        assert row["wind_vx"] == scenario.station.wind.mean_velocity[0]
        assert (row["gusts"]) == (scenario.station.wind.turbulence
                                  == "dryden")
        assert row["start_x"] == scenario.station.initial_base_position[0]
        assert (row["obstacle_x"] is None) == (draws.obstacle == "none")
    assert kinds == set(sweep.OBSTACLE_KINDS)


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_tiny_campaign_records_draws_and_reasons(tmp_path):
    """Two short ground-truth runs (stopped at the target) of seeds
    without a servo pole: one as drawn, one whose servo is given 1 s
    (mission.servo_timeout), which must fail for that reason."""
    seeds = [s for s in range(100) if CampaignDraw(s).obstacle != "servo"]
    cases = [CampaignCase(seeds[0], stop="target"),
             CampaignCase(seeds[1], "short servo",
                          {"mission": {"servo_timeout": 1.0}},
                          stop="target")]
    rows = sweep.RunSweep(_base(), cases, jobs=1, progress=False,
                          folder=tmp_path)
    summary = sweep.WriteSweep(rows, tmp_path)
    table = _read_csv(tmp_path / "results.csv")
    assert set(CAMPAIGN_COLUMNS) <= set(table[0])
    by_variant = {r["variant"]: r for r in table}
    ok, short = by_variant["default"], by_variant["short servo"]
    assert ok["status"] == "ok" and ok["success"] == "True"
    assert ok["failure_reasons"] == ""
    assert short["success"] == "False"
    assert short["failure_reasons"].split("; ")[0] == "servo_timeout"
    assert "mission.servo_timeout = 1 s" in short["failure_detail"]
    # Every draw is in the row, as drawn.
    draws = CampaignDraw(seeds[0])
    assert ok["obstacle"] == draws.obstacle
    assert float(ok["pixel_std"]) == draws.pixel_std
    assert ok["fault_1"] == draws.faults[0][0]
    assert float(ok["fault_1_start"]) == draws.faults[0][1]["start"]
    assert ok["true_k1"] != ""
    assert summary["short servo"]["failures_by_reason"] == {
        "servo_timeout": 1}
    assert summary["default"]["runs_inside_r_I"] == 0
    text = (tmp_path / "table.md").read_text()
    assert "Failures by reason" in text
    assert f"| short servo | servo_timeout | 1 | {seeds[1]} |" in text
    assert "| default | (no failures) | 0 | |" in text
    record = json.loads((tmp_path / "sweep.json").read_text())
    assert set(CAMPAIGN_COLUMNS) <= set(record["columns"])
    # Resumed, the finished campaign runs nothing again and reads back
    # the same rows.
    again = sweep.RunSweep(_base(), cases, jobs=1, progress=False,
                           folder=tmp_path, resume=True)
    assert len(again) == len(rows)
    def same(a, b):
        return a == b or (isinstance(a, float) and isinstance(b, float)
                          and np.isnan(a) and np.isnan(b))
    for new, old in zip(again, rows):
        assert set(new) == set(old)
        assert [k for k in new if not same(new[k], old[k])] == []


def _result(phase, commands=None):
    from types import SimpleNamespace

    from uam_drake.control.supervisor import MissionState
    final = MissionState(phase=phase, success=1)
    return SimpleNamespace(
        mission_state=[final.to_vector()], phase=np.array([phase]),
        position_error=np.zeros(1), orientation_error=np.zeros(1),
        base_command=np.zeros((3, 4)) if commands is None else commands,
        arm_command=np.zeros((3, 6)))


SUMMARY = dict(success=True, aborted=False, supervisor_success=True,
               final_position_error=0.01, final_orientation_error=0.01,
               hold_max_position_error=0.01, hold_max_orientation_error=0.01,
               collisions=0, min_obstacle_distance=5.0, mission_time=30.0)


def test_outcome_is_never_an_unexplained_failure():
    from uam_drake.control.supervisor import LANDED
    scenario = _base()
    # Judged failed (by a stop's rule) with nothing in the summary that
    # explains it: "unknown", never empty.
    out = campaign.OutcomeColumns(_result(LANDED), scenario, SUMMARY, False)
    assert out["failure_reasons"] == "unknown"
    assert out["nonfinite_commands"] == 0
    # B inside r_I is a failure's reason even where the mission's
    # summary calls it a success.
    out = campaign.OutcomeColumns(_result(LANDED), scenario, dict(
        SUMMARY, min_obstacle_distance=0.2), True)
    assert out["failure_reasons"] == "inside_r_I" and out["inside_r_I"]
    bad = np.array([[0.0, 0.0, np.nan, 0.0]] * 2 + [[0.0] * 4])
    assert campaign.OutcomeColumns(_result(LANDED, bad), scenario, SUMMARY,
                                   True)["nonfinite_commands"] == 2


def test_cli_refuses_campaign_with_the_flags_it_draws(capsys):
    from uam_drake.cli import main
    for flag in (["--obstacle", "servo"], ["--lens", "random"],
                 ["--wind-speed"]):
        assert main(["sweep", "--campaign", "--runs", "1", *flag]) == 2
        assert "--campaign draws" in capsys.readouterr().err


@pytest.mark.parametrize("reason", ["servo_timeout"])
def test_failure_table_groups_by_reason(reason):
    rows = [dict(seed=1, variant="v", status="ok", success=False,
                 failure_reasons=f"{reason}; contact"),
            dict(seed=2, variant="v", status="ok", success=False,
                 failure_reasons=reason),
            dict(seed=3, variant="v", status="crashed: RuntimeError: x",
                 success=False),
            dict(seed=4, variant="v", status="ok", success=True,
                 failure_reasons="")]
    assert sweep.FailureGroups(rows, "v") == {
        reason: [1, 2], "contact": [1], "crashed": [3]}
