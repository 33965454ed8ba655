"""The paper's per-task and per-joint figures drawn from a mission log
(``log.npz``, docs/outputs.md §4): Fig. 9, the actuator velocities each
task asks for over the servo, and Fig. 8, the arm joints against their
limits and the joint-limit task's desired configuration, one panel per
joint.

The series are plain slices of the log's arrays (``task_velocities``,
``state`` or ``arm_position``, ``time``, ``phase``), so the same figures
come from a simulated mission's log and from a ``deploy`` flight's.
:func:`ServoWindow` is the servo as the paper plots it: from the servo's
start to the target reached or the abort (the supervisor's servo and hold
phases; the precision hold and the landing after it are left out).

Used by analysis/paper_uam_experiments.py and analysis/fig3_safety.py."""

import numpy as np

from uam_drake import log_columns as C
from uam_drake.control.supervisor import HOLD, SERVO
from uam_drake.control.task_priority import TASK_VELOCITY_SLOTS
from uam_drake.plot_style import DESIRED_STYLE, LIMIT_STYLE, SERVO_BAND

BASE_NAMES = ("ν_x", "ν_y", "ν_z", "ω_z")
ARM_NAMES = tuple(f"q̇_{i}" for i in range(1, C.NUM_ARM_JOINTS + 1))
# Fig. 9's rows: the tasks of the paper's hierarchy, always drawn (a task
# that asked for nothing shows a flat line), then the weighted-sum
# baseline's combined task when it is in the log.
ALWAYS_DRAWN = ("I", "S", "G", "L")
SUM_TITLE = "sum of the task terms (q̇ before the bounds)"


def ServoWindow(time, phase) -> slice:
    """The samples of the servo: from the first sample in the servo or
    hold phase to the last one (the target reached, the abort, or the end
    of the log), both included; an empty slice when the log has no servo.
    The hold (marker lost) inside the servo belongs to it."""
    phase = np.asarray(phase)
    if len(phase) != len(np.asarray(time)):
        raise ValueError(f"time has {len(time)} samples, phase "
                         f"{len(phase)}")
    servo = np.flatnonzero((phase == SERVO) | (phase == HOLD))
    if servo.size == 0:
        return slice(0, 0)
    return slice(int(servo[0]), int(servo[-1]) + 1)


def InWindow(time, window: slice, *series):
    """(time since the window's start [s], each of ``series`` sliced to
    ``window``)."""
    time = np.asarray(time, dtype=float)
    t = time[window]
    t = t - t[0] if t.size else t
    return (t,) + tuple(np.asarray(s)[window] for s in series)


def TaskVelocitySeries(arrays: dict) -> dict:
    """Fig. 9's data from a log's ``arrays``: ``time`` (since the servo's
    start [s]), ``window`` (the slice of the log), ``tasks`` (slot name →
    (n, 10) velocities [m/s, rad/s], the ALWAYS_DRAWN slots and any other
    slot that is non-zero in the window) and ``sum`` (n, 10), their total
    — every slot summed, the command q̇ of Eq. 24 before the approach
    brake and the command bounds. Columns: ``log_columns.ACTUATOR_VELOCITIES``
    (ν_x, ν_y, ν_z in B, ω_z, q̇_1…q̇_6)."""
    terms = np.asarray(arrays["task_velocities"], dtype=float)
    if terms.ndim != 3 or terms.shape[1:] != (len(TASK_VELOCITY_SLOTS),
                                             len(C.ACTUATOR_VELOCITIES)):
        raise ValueError(f"task_velocities of shape {terms.shape}; expected "
                         f"(T, {len(TASK_VELOCITY_SLOTS)}, "
                         f"{len(C.ACTUATOR_VELOCITIES)})")
    window = ServoWindow(arrays["time"], arrays["phase"])
    t, inside = InWindow(arrays["time"], window, terms)
    tasks = {name: inside[:, k] for k, name in enumerate(TASK_VELOCITY_SLOTS)
             if name in ALWAYS_DRAWN or np.any(inside[:, k] != 0.0)}
    return dict(time=t, window=window, tasks=tasks, sum=inside.sum(axis=1))


def JointPositions(arrays: dict, columns: dict) -> np.ndarray:
    """(T, 6) q_1…q_6 [rad] of a log: ``arm_position`` (a deploy log) or
    the ``q_i [rad]`` columns of ``state`` (a simulated mission's)."""
    if "arm_position" in arrays:
        return np.asarray(arrays["arm_position"], dtype=float)
    names = list(columns["state"])
    missing = [n for n in C.ARM_POSITION if n not in names]
    if missing:
        raise ValueError(f"the log's state has no columns {missing}")
    state = np.asarray(arrays["state"], dtype=float)
    return state[:, [names.index(n) for n in C.ARM_POSITION]]


def JointSeries(arrays: dict, columns: dict, lower, upper) -> dict:
    """Fig. 8's data: ``time`` (mission time [s]), ``q`` (T, 6) [rad],
    ``desired`` q* = ½(q̲ + q̄) (the joint-limit task's, Eq. 43) and
    ``error`` q − q* (T, 6) [rad], ``lower`` and ``upper`` (6,) [rad], and
    ``window``, the servo's slice (:func:`ServoWindow`)."""
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    q = JointPositions(arrays, columns)
    desired = 0.5 * (lower + upper)
    return dict(time=np.asarray(arrays["time"], dtype=float), q=q,
                desired=desired, error=q - desired, lower=lower, upper=upper,
                window=ServoWindow(arrays["time"], arrays["phase"]))


def _band(ax, t, window: slice, label=None):
    if window.stop > window.start:
        ax.axvspan(t[window.start], t[window.stop - 1], label=label,
                   **SERVO_BAND)


def Fig9Figure(series: dict, title: str = ""):
    """Fig. 9 from :func:`TaskVelocitySeries`: one row per task and a last
    row with their sum; the base's velocities (left) and the arm's joint
    rates (right) over the servo. Returns the open Figure."""
    import matplotlib.pyplot as plt
    rows = list(series["tasks"].items()) + [("sum", series["sum"])]
    fig, axes = plt.subplots(len(rows), 2, sharex=True, squeeze=False,
                             figsize=(11, 1.9 * len(rows) + 0.9))
    t = series["time"]
    for row, (name, v) in enumerate(rows):
        for k, label in enumerate(BASE_NAMES):
            axes[row, 0].plot(t, v[:, k], lw=1, label=label)
        for k, label in enumerate(ARM_NAMES):
            axes[row, 1].plot(t, v[:, 4 + k], lw=1, label=label)
        heading = SUM_TITLE if name == "sum" else (
            f"{name}: {C.TASK_TITLES[name]}")
        axes[row, 0].set_title(heading, fontsize=9, loc="left")
        axes[row, 0].set_ylabel("[m/s, rad/s]", fontsize=8)
        axes[row, 1].set_ylabel("[rad/s]", fontsize=8)
        if name != "sum" and t.size and not np.any(v != 0.0):
            for ax in axes[row]:
                ax.text(0.5, 0.75, "zero over the servo", fontsize=8,
                        ha="center", va="center", transform=ax.transAxes,
                        color="0.4")
    for ax, names in zip(axes[0], (BASE_NAMES, ARM_NAMES)):
        ax.legend(ncol=len(names), fontsize=7, loc="lower center",
                  bbox_to_anchor=(0.5, 1.12), frameon=False,
                  columnspacing=1.0, handlelength=1.5)
    for ax in axes[-1]:
        ax.set_xlabel("time since the servo started [s]")
    fig.suptitle(title or "Fig. 9: the actuator velocities each task asks "
                 "for; quadrotor (left), arm (right)")
    return fig


def Fig8Figure(series: dict, title: str = ""):
    """Fig. 8 from :func:`JointSeries`: one panel per joint over the
    mission — q_i, the desired q*_i of the joint-limit task (dashed, so
    the paper's plotted error q_i − q*_i is the gap) and the limits
    (dotted); grey: the servo. Returns the open Figure."""
    import matplotlib.pyplot as plt
    n = series["q"].shape[1]
    fig, axes = plt.subplots((n + 1) // 2, 2, sharex=True, squeeze=False,
                             figsize=(11, 2.3 * ((n + 1) // 2) + 0.8))
    t = series["time"]
    for j, ax in enumerate(axes.flat[:n]):
        _band(ax, t, series["window"],
              label="servo (start to target reached or abort)")
        ax.plot(t, series["q"][:, j], lw=1.2, label="q_i")
        ax.axhline(series["desired"][j], label="q*_i (task L's desired)",
                   **DESIRED_STYLE)
        ax.axhline(series["lower"][j], label="limits", **LIMIT_STYLE)
        ax.axhline(series["upper"][j], **LIMIT_STYLE)
        ax.set_title(f"joint {j + 1}", fontsize=9, loc="left")
        ax.set_ylabel(f"q_{j + 1} [rad]", fontsize=8)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("mission time [s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, ncol=len(labels), fontsize=8,
               loc="upper center", bbox_to_anchor=(0.5, 0.965),
               frameon=False)
    fig.suptitle(title or "Fig. 8: arm joint positions, the joint-limit "
                 "task's desired configuration and the limits")
    fig.subplots_adjust(top=0.88)
    return fig


def Fig9Numbers(series: dict, split: float = 5.0) -> dict:
    """What the paper reads off Fig. 9, measured: per task, the RMS of the
    quadrotor's linear velocity ‖ν‖ [m/s] and of the arm's joint rates
    ‖q̇‖ [rad/s] in the servo's first ``split`` seconds and after; the
    window's start and length. None where a part is empty."""
    t = series["time"]

    def rms(v, mask):
        return (float(np.sqrt(np.mean(np.sum(v[mask] ** 2, axis=1))))
                if mask.any() else None)
    early, late = t < split, t >= split
    out = dict(split_s=split, servo_seconds=float(t[-1]) if t.size else None,
               tasks={})
    for name, v in list(series["tasks"].items()) + [("sum", series["sum"])]:
        out["tasks"][name] = dict(
            base_linear_rms_early=rms(v[:, :3], early),
            base_linear_rms_late=rms(v[:, :3], late),
            arm_rms_early=rms(v[:, 4:], early),
            arm_rms_late=rms(v[:, 4:], late))
    return out


def Fig8Numbers(series: dict) -> dict:
    """Per joint over the servo: the largest |q − q*| [rad] and the
    smallest margin to a limit [rad] (negative: past it)."""
    w = series["window"]
    q, e = series["q"][w], series["error"][w]
    if not len(q):
        return dict(max_abs_error=None, min_limit_margin=None)
    margin = np.minimum(q - series["lower"], series["upper"] - q)
    return dict(max_abs_error=np.abs(e).max(axis=0).tolist(),
                min_limit_margin=margin.min(axis=0).tolist())
