"""The paper's per-task and per-joint figures (Figs. 8 and 9,
uam_drake/analysis/paper_figures.py) and Fig. 3's servo window
(analysis/fig3_safety.py): the series plotted are the log's arrays, sliced
to the servo."""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from uam_drake import log_columns as C  # noqa: E402
from uam_drake.analysis.paper_figures import (  # noqa: E402
    Fig8Figure, Fig8Numbers, Fig9Figure, Fig9Numbers, JointSeries,
    ServoWindow, TaskVelocitySeries)
from uam_drake.control.supervisor import (  # noqa: E402
    APPROACH, HOLD, LAND, LANDED, PRECISION, SERVO, TAKEOFF)

ROOT = Path(__file__).resolve().parents[1]
# Take-off, approach, a servo with a hold (marker lost) inside it, the
# precision hold, the landing: the servo is samples 2..5.
PHASES = [TAKEOFF, APPROACH, SERVO, SERVO, HOLD, SERVO, PRECISION,
          PRECISION, LAND, LANDED]
FIRST, LAST = 2, 5


def _log(rng, sigma_outside=False):
    """A hand-made mission log: arrays as log.npz holds them."""
    n = len(PHASES)
    time = 1.0 + 0.05 * np.arange(n)
    terms = rng.normal(size=(n, 5, 10))
    terms[:, 4] = 0.0                       # Σ: absent in the hierarchy
    terms[:, 0] = 0.0                       # I: no obstacle
    if sigma_outside:
        terms[FIRST - 1, 4] = 1.0           # Σ non-zero outside the servo
    state = rng.normal(size=(n, len(C.UAM_STATE)))
    arrays = dict(time=time, phase=np.array(PHASES, float),
                  task_velocities=terms, state=state)
    return arrays, dict(state=list(C.UAM_STATE))


def test_servo_window_is_servo_start_to_its_end_hold_included():
    assert ServoWindow(np.arange(10), PHASES) == slice(FIRST, LAST + 1)
    assert ServoWindow(np.arange(3), [TAKEOFF, APPROACH, LAND]) == \
        slice(0, 0)
    with pytest.raises(ValueError, match="samples"):
        ServoWindow(np.arange(4), PHASES)


def test_fig9_series_is_the_logs_task_velocities_over_the_servo(rng):
    arrays, _ = _log(rng, sigma_outside=True)
    s = TaskVelocitySeries(arrays)
    t = arrays["time"]
    np.testing.assert_allclose(s["time"], t[FIRST:LAST + 1] - t[FIRST])
    # The slots I, S, G, L always (I is zero here), Σ only where it is
    # non-zero inside the window (here only outside it).
    assert list(s["tasks"]) == ["I", "S", "G", "L"]
    for k, name in enumerate("ISGL"):
        np.testing.assert_array_equal(
            s["tasks"][name], arrays["task_velocities"][FIRST:LAST + 1, k])
    expected_sum = sum(arrays["task_velocities"][FIRST:LAST + 1, k]
                       for k in range(5))
    np.testing.assert_allclose(s["sum"], expected_sum)
    # The weighted-sum baseline's Σ: a row of its own and in the sum.
    arrays["task_velocities"][FIRST + 1, 4] = 2.0
    with_sigma = TaskVelocitySeries(arrays)
    np.testing.assert_array_equal(with_sigma["tasks"]["Σ"][1], 2.0)
    np.testing.assert_allclose(
        with_sigma["sum"], arrays["task_velocities"][FIRST:LAST + 1].sum(
            axis=1))
    assert with_sigma["sum"][1, 0] == pytest.approx(expected_sum[1, 0] + 2.0)
    with pytest.raises(ValueError, match="task_velocities"):
        TaskVelocitySeries(dict(arrays, task_velocities=np.zeros((10, 4,
                                                                  10))))


def test_fig9_figure_plots_the_series(rng):
    arrays, _ = _log(rng)
    s = TaskVelocitySeries(arrays)
    fig = Fig9Figure(s)
    axes = np.array(fig.axes).reshape(-1, 2)
    assert axes.shape == (5, 2)              # I, S, G, L, sum
    for row, v in enumerate(list(s["tasks"].values()) + [s["sum"]]):
        base, arm = axes[row, 0].get_lines(), axes[row, 1].get_lines()
        assert len(base) == 4 and len(arm) == 6
        for k, line in enumerate(base + arm):
            np.testing.assert_array_equal(line.get_xdata(), s["time"])
            np.testing.assert_array_equal(line.get_ydata(), v[:, k])
    plt.close(fig)


def test_fig9_numbers_against_hand_values():
    n = 10
    terms = np.zeros((n, 5, 10))
    terms[:5, 1, 0:2] = [0.3, 0.4]           # S: ‖ν‖ 0.5 early
    terms[5:, 1, 4] = 0.2                    # S: ‖q̇‖ 0.2 late
    arrays = dict(time=np.arange(n, dtype=float), phase=np.full(n, SERVO),
                  task_velocities=terms)
    numbers = Fig9Numbers(TaskVelocitySeries(arrays), split=5.0)
    s = numbers["tasks"]["S"]
    assert s["base_linear_rms_early"] == pytest.approx(0.5)
    assert s["base_linear_rms_late"] == pytest.approx(0.0)
    assert s["arm_rms_early"] == pytest.approx(0.0)
    assert s["arm_rms_late"] == pytest.approx(0.2)
    assert numbers["servo_seconds"] == 9.0


def test_fig8_series_is_the_logs_joints_per_panel(rng):
    arrays, columns = _log(rng)
    lower = np.array([-1.0, 0.0, 0.0, -1.5, -0.5, -2.0])
    upper = np.array([1.0, 2.0, 2.0, 1.5, 0.5, 2.0])
    s = JointSeries(arrays, columns, lower, upper)
    q = arrays["state"][:, 7:13]             # q_1…q_6 in the UAM state
    np.testing.assert_array_equal(s["q"], q)
    np.testing.assert_allclose(s["desired"], [0, 1, 1, 0, 0, 0])
    np.testing.assert_allclose(s["error"], q - [0, 1, 1, 0, 0, 0])
    # A deploy log's arm_position wins over the state.
    deploy = dict(arrays, arm_position=q + 1.0)
    np.testing.assert_array_equal(
        JointSeries(deploy, columns, lower, upper)["q"], q + 1.0)
    fig = Fig8Figure(s)
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == 6
    for j, ax in enumerate(panels):
        q_line, desired, low, high = ax.get_lines()
        np.testing.assert_array_equal(q_line.get_xdata(), arrays["time"])
        np.testing.assert_array_equal(q_line.get_ydata(), q[:, j])
        assert desired.get_ydata()[0] == pytest.approx(s["desired"][j])
        assert (low.get_ydata()[0], high.get_ydata()[0]) == \
            (lower[j], upper[j])
    plt.close(fig)
    numbers = Fig8Numbers(s)
    w = q[FIRST:LAST + 1]
    np.testing.assert_allclose(numbers["max_abs_error"],
                               np.abs(w - s["desired"]).max(axis=0))
    np.testing.assert_allclose(
        numbers["min_limit_margin"],
        np.minimum(w - lower, upper - w).min(axis=0))


def test_fig3_servo_window_series_is_the_runs_servo_slice(rng):
    sys.path.insert(0, str(ROOT / "analysis"))
    from fig3_safety import Fig3Series
    n = len(PHASES)
    time = 3.0 + 0.1 * np.arange(n)
    run = dict(time=time.tolist(), activation=rng.uniform(size=n).tolist(),
               error_B=rng.normal(size=(n, 3)).tolist(),
               servo_velocity=rng.normal(size=(n, 10)).tolist(),
               window=[FIRST, LAST + 1])
    t, a, e, v = Fig3Series(run, servo_window=True)
    np.testing.assert_allclose(t, time[FIRST:LAST + 1] - time[FIRST])
    np.testing.assert_array_equal(a, run["activation"][FIRST:LAST + 1])
    np.testing.assert_array_equal(e, np.array(run["error_B"])[FIRST:LAST + 1])
    np.testing.assert_array_equal(
        v, np.array(run["servo_velocity"])[FIRST:LAST + 1])
    whole = Fig3Series(run)
    np.testing.assert_array_equal(whole[0], time)
    assert len(whole[3]) == n


def test_a_short_missions_log_gives_fig9_its_servo_samples(tmp_path):
    """Through a real log.npz: a 6 s mission (the servo starts near
    4.5 s), written and read back."""
    from uam_drake.logfile import ReadLog, SaveLog
    from uam_drake.mission.diagram import RunMission
    from uam_drake.mission.outputs import MissionLog
    from uam_drake.scenario import LoadScenario, WithFeatureSource
    scenario = WithFeatureSource(LoadScenario(), "ground_truth")
    result = RunMission(scenario, duration=6.0)
    SaveLog(tmp_path / "log.npz", *MissionLog(result, scenario))
    arrays, columns = ReadLog(tmp_path)
    s = TaskVelocitySeries(arrays)
    in_servo = np.isin(result.phase, (SERVO, HOLD))
    assert in_servo.sum() > 10 and len(s["time"]) == in_servo.sum()
    np.testing.assert_array_equal(s["tasks"]["S"],
                                  result.task_velocities[in_servo, 1])
    assert np.abs(s["tasks"]["S"]).max() > 0.01      # the servo asks
    np.testing.assert_allclose(
        s["time"], result.time[in_servo] - result.time[in_servo][0])
