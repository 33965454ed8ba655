"""``uam-drake deploy``: the controller half (``AddControllerHalf``, the
same as in simulation) against the hardware station, in a ``Simulator``
at real-time rate 1.0.

The loop advances one control period T at a time. Drake paces each step
against a baseline (wall time, sim time) that ``Simulator.ResetStatistics``
sets (``PauseIfTooFast`` sleeps until initial_realtime + (t −
initial_simtime)/rate). When a period overruns and the wall clock is
behind the simulation by more than T, the loop re-baselines with
``ResetStatistics`` instead of letting Drake run the missed periods back
to back: the next period starts at once and the following ones are paced
again (a burst of stale catch-up commands would be worse than the lost
time). Smaller lags are absorbed by the idle time of the next periods.

Stops: the duration (``--duration`` or ``hardware.duration``; wall time),
the mission landed (plus 1 s), Ctrl-C (SIGINT, once: clean; twice:
abort), or ``failsafe_exit`` seconds after the link failed or was
disengaged. After a failure the loop stays alive until one of those:
the link streams zero velocity and heartbeats, the arm is held, nothing
re-engages. The shutdown sends zero, holds the arm (torque stays on) and
joins the device threads.

HARDWARE.yaml is a scenario (the mission, as for ``simulate``, with
``vision.feature_source: rendered``) plus its ``hardware`` section, e.g.::

    hardware:
      mavlink: {connection: "udpin:0.0.0.0:14540", autopilot: px4,
                local_frame: {translation: [0, 0, 0.21]}}
      arm_bus: {device: /dev/ttyUSB0, ids: [1, 2, 3, 4, 5, 6],
                zero_ticks: [2048, 2048, 2048, 2048, 2048, 2048]}
      camera: {source: "0"}

``local_frame`` (X_WL) must put the vehicle's odometry where the
supervisor expects the start (``station.initial_base_position``, z =
0.21 m when landed): a start more than ``START_POSE_TOLERANCE`` away is
reported as a health event.

Exit codes (:func:`ExitCode`): 0 — ended without a health failure; 1 —
the link failed, or the arm bus was lost for more than
``ARM_OUTAGE_FAILURE`` (shorter outages are counted in ``arm_outages``:
the arm joints read NaN meanwhile, so the controller faults and the
supervisor holds); 2 — the start failed (a device or the configuration).
"""

import json
import math
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uam_drake.errors import ScenarioError
from uam_drake.scenario import Scenario

LANDED_GRACE = 1.0        # [s] of loop after the mission landed
STATUS_PERIOD = 0.5       # [s] between console status lines
# An arm-bus outage longer than this counts as a failure [s] (shorter
# ones are reported: the supervisor holds through them).
ARM_OUTAGE_FAILURE = 2.0
# A start this far from the scenario's start pose is reported [m].
START_POSE_TOLERANCE = 0.3


def CheckDeployScenario(scenario: Scenario):
    """The deployable scenario: image-based features (no ground truth, no
    simulated occlusion). Raises ScenarioError naming the key."""
    vision = scenario.vision
    if vision.feature_source == "ground_truth":
        raise ScenarioError(
            "'vision.feature_source': ground_truth needs the simulator's true "
            "camera pose; on hardware use 'rendered' (ArUco detection on the "
            "camera image) or 'planar_marker'")
    if vision.occlusion_start >= 0.0 and vision.occlusion_duration > 0.0:
        raise ScenarioError(
            "'vision.occlusion_start': the occlusion is a simulation fault "
            "injection; set it to -1 (or occlusion_duration to 0) to deploy")


@dataclass
class LoopStats:
    """Wall-clock statistics of the real-time loop."""

    periods: int = 0
    overruns: int = 0             # re-baselines
    max_lag: float = 0.0          # [s] largest lag seen at a period end
    wall_time: float = 0.0
    sim_time: float = 0.0


class RealtimeLoop:
    """Advances ``simulator`` (target real-time rate 1.0) period by period,
    re-baselining on overruns (see the module docstring).

    ``on_period(k, stats)`` runs after each period and returns True to
    stop."""

    def __init__(self, simulator, period: float, *, rebaseline: bool = True):
        self.simulator = simulator
        self.period = float(period)
        self.rebaseline = rebaseline
        self.stats = LoopStats()

    def run(self, on_period) -> LoopStats:
        simulator = self.simulator
        simulator.set_target_realtime_rate(1.0)
        context = simulator.get_context()
        start_wall = time.monotonic()
        start_sim = context.get_time()
        simulator.ResetStatistics()
        base_wall, base_sim = time.monotonic(), context.get_time()
        k = 0
        while True:
            k += 1
            simulator.AdvanceTo(start_sim + k * self.period)
            now = time.monotonic()
            t = context.get_time()
            lag = (now - base_wall) - (t - base_sim)
            self.stats.max_lag = max(self.stats.max_lag, lag)
            if self.rebaseline and lag > self.period:
                simulator.ResetStatistics()
                base_wall, base_sim = time.monotonic(), t
                self.stats.overruns += 1
            self.stats.periods = k
            self.stats.wall_time = now - start_wall
            self.stats.sim_time = t - start_sim
            if on_period(k, self.stats):
                return self.stats


def ExitCode(summary: dict) -> int:
    if summary.get("start_error"):
        return 2
    return 1 if summary.get("failed") else 0


def _phase_rank(phase: int) -> int:
    from uam_drake.control.mission import (
        APPROACH, HOLD, LAND, LANDED, SERVO, TAKEOFF)
    return {TAKEOFF: 0, APPROACH: 1, SERVO: 2, HOLD: 2, LAND: 3,
            LANDED: 4}[int(phase)]


def _stats(values) -> dict:
    values = np.asarray(values, float)
    if values.size == 0:
        return {}
    return dict(mean=float(values.mean()), std=float(values.std()),
                p50=float(np.percentile(values, 50)),
                p95=float(np.percentile(values, 95)),
                max=float(values.max()))


def TimingSummary(latch_times, send_times, period: float) -> dict:
    """Loop jitter and latency [ms] from the station's wall-clock event
    times: ``latch_period`` (between latches), ``jitter`` (|period − T|)
    and ``latch_to_send`` (the controller chain: latch at offset 0 to the
    command send)."""
    latch = np.asarray(latch_times, float)
    send = np.asarray(send_times, float)
    out = dict(period_ms=1e3 * period)
    if latch.size > 2:
        d = np.diff(latch)
        out["latch_period_ms"] = _stats(1e3 * d)
        out["jitter_ms"] = _stats(1e3 * np.abs(d - period))
    if latch.size and send.size:
        idx = np.searchsorted(send, latch)
        ok = idx < send.size
        lat = send[idx[ok]] - latch[ok]
        out["latch_to_send_ms"] = _stats(1e3 * lat[lat < period])
    return out


def _realtime_rate(latch_times, period: float) -> float:
    """Sim seconds per wall second over the latches (one per period; the
    latch is a paced update, unlike the return of AdvanceTo)."""
    t = np.asarray(latch_times, float)
    return float((t.size - 1) * period / (t[-1] - t[0])) if t.size > 2 \
        else 0.0


def StatusLine(t: float, phase: str, snap, status, loop: LoopStats,
               rate: float) -> str:
    """The console status line (``rate``: the achieved real-time factor,
    ``loop``: latches per wall second)."""
    from uam_drake.hardware.station import STATUS

    def age(v):
        return "—" if not math.isfinite(v) else (
            f"{v * 1e3:.0f}ms" if v < 1 else f"{v:.1f}s")
    link = f"{snap.phase_name}{'' if snap.healthy else '!'}"
    return (f"t={t:7.1f}s  phase={phase:<8s} link={link:<11s} "
            f"hb={age(snap.heartbeat_age):>6s} "
            f"att={age(snap.attitude_age):>6s}"
            f"@{snap.attitude_rate:3.0f}Hz sp={snap.setpoint_rate:3.0f}Hz "
            f"arm={'ok' if status[STATUS['arm_healthy']] else 'NO'} "
            f"cam={'ok' if status[STATUS['camera_healthy']] else 'NO'} "
            f"rate={rate:4.2f}x loop={status[STATUS['loop_rate']]:4.1f}Hz "
            f"overruns={loop.overruns}")


def RunDeploy(scenario: Scenario, *, duration: float = None, status=print,
              out=None, station=None, failsafe_exit: float = None,
              stop_event: threading.Event = None,
              status_period: float = STATUS_PERIOD) -> dict:
    """Deploys the controller half on the hardware station and returns the
    summary (also written to ``out``/summary.json with a log.npz).

    Args:
        duration: wall-clock limit [s] (default ``hardware.duration``;
            0/None: until landed or interrupted).
        status: called with the status line (None: quiet).
        station: a HardwareStation (tests: with fake devices).
        failsafe_exit: stop this long [s] after the link failed or was
            disengaged (None: stay in the failsafe until a stop).
        stop_event: set it to stop (SIGINT sets it too, main thread only).
    """
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from uam_drake.control.mission import LANDED, PHASE_NAMES, SERVO
    from uam_drake.diagram import AddControllerHalf
    from uam_drake.hardware.mavlink_link import DISENGAGED, FAILED
    from uam_drake.hardware.station import STATUS, HardwareStation

    CheckDeployScenario(scenario)
    if duration is None:
        duration = scenario.hardware.duration or None
    stop_event = stop_event or threading.Event()
    builder = DiagramBuilder()
    station = builder.AddSystem(station or HardwareStation(scenario))
    half = AddControllerHalf(builder, scenario, station)
    diagram = builder.Build()
    diagram.set_name("uam_deploy")
    period = station.period

    summary = dict(scenario_duration=duration, period=period,
                   start_error=None, failed=False, arm_outages=0,
                   health_events=[])
    events = summary["health_events"]
    wall0 = time.monotonic()
    # The origin of the event times (time.monotonic of this process).
    summary["monotonic_start"] = wall0

    def event(text):
        events.append([round(time.monotonic() - wall0, 3), text])

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()      # no device I/O: the station has no
    #                             initialization or t = 0 publish events
    try:
        station.Start()
    except (Exception, KeyboardInterrupt) as e:
        summary["start_error"] = f"{type(e).__name__}: {e}"
        summary["exit_code"] = ExitCode(summary)
        _write(summary, None, out)
        return summary
    phase_port = half.supervisor.GetOutputPort("phase")
    mission_port = half.supervisor.GetOutputPort("mission_state")
    base_port = half.supervisor.GetOutputPort("base_velocity_command")
    arm_port = half.supervisor.GetOutputPort("arm_velocity_command")
    status_port = station.GetOutputPort("hardware.status")
    position_port = station.GetOutputPort("base_position")
    supervisor_context = half.supervisor.GetMyContextFromRoot(context)
    station_context = station.GetMyContextFromRoot(context)
    log = dict(time=[], wall=[], phase=[], status=[], base_command=[],
               arm_command=[], base_position=[])
    visited = []
    state = dict(landed_at=None, failsafe_at=None, last_status=-1e9,
                 reason=None, arm_was_healthy=False, arm_lost_at=None,
                 start_checked=False)
    X_WB0 = station.parts.X_WB_initial.translation()

    def on_period(k, loop):
        t = context.get_time()
        wall = time.monotonic() - wall0
        phase = int(round(phase_port.Eval(supervisor_context)[0]))
        st = status_port.Eval(station_context).copy()
        p_WB = position_port.Eval(station_context).copy()
        log["time"].append(t)
        log["wall"].append(wall)
        log["phase"].append(phase)
        log["status"].append(st)
        log["base_command"].append(base_port.Eval(supervisor_context).copy())
        log["arm_command"].append(arm_port.Eval(supervisor_context).copy())
        log["base_position"].append(p_WB)
        if not visited or visited[-1] != phase:
            if phase not in visited:
                event(f"mission phase {PHASE_NAMES[phase]}")
            visited.append(phase)
        link_phase = int(st[STATUS["link_phase"]])
        arm_ok = bool(st[STATUS["arm_healthy"]])
        if arm_ok:
            if state["arm_lost_at"] is not None:
                event(f"arm bus recovered after "
                      f"{wall - state['arm_lost_at']:.2f} s")
                state["arm_lost_at"] = None
            state["arm_was_healthy"] = True
        elif state["arm_was_healthy"]:
            if state["arm_lost_at"] is None:
                state["arm_lost_at"] = wall
                summary["arm_outages"] += 1
                event("arm bus unhealthy (arm_position NaN: the controller "
                      "faults, the supervisor holds)")
            elif (wall - state["arm_lost_at"] > ARM_OUTAGE_FAILURE
                  and not summary["failed"]):
                summary["failed"] = True
                event(f"arm bus lost for more than {ARM_OUTAGE_FAILURE:g} s")
        if link_phase == FAILED and not summary["failed"]:
            summary["failed"] = True
        if (not state["start_checked"] and np.all(np.isfinite(p_WB))):
            state["start_checked"] = True
            gap = float(np.linalg.norm(p_WB - X_WB0))
            if gap > START_POSE_TOLERANCE:
                event(f"warning: odometry p_WB = {np.round(p_WB, 2).tolist()}"
                      f" is {gap:.2f} m from the scenario's start "
                      f"{np.round(X_WB0, 2).tolist()} (the supervisor's "
                      f"take-off and landing assume the latter: set "
                      f"hardware.mavlink.local_frame or "
                      f"station.initial_base_position)")
        if link_phase in (FAILED, DISENGAGED) and state["failsafe_at"] is None:
            state["failsafe_at"] = wall
        if phase == LANDED and state["landed_at"] is None:
            state["landed_at"] = wall
        if status is not None and wall - state["last_status"] >= status_period:
            state["last_status"] = wall
            status(StatusLine(t, PHASE_NAMES[phase], station.link.latest(),
                              st, loop, st[STATUS["loop_rate"]] * period))
        if stop_event.is_set():
            state["reason"] = "interrupted"
        elif duration is not None and wall >= duration:
            state["reason"] = "duration"
        elif (state["landed_at"] is not None
              and wall - state["landed_at"] >= LANDED_GRACE):
            state["reason"] = "landed"
        elif (failsafe_exit is not None and state["failsafe_at"] is not None
              and wall - state["failsafe_at"] >= failsafe_exit):
            state["reason"] = ("link failed" if link_phase == FAILED
                               else "link disengaged")
        return state["reason"] is not None

    previous = None
    if threading.current_thread() is threading.main_thread():
        def interrupt(signum, frame):
            if stop_event.is_set():
                raise KeyboardInterrupt
            stop_event.set()
        previous = signal.signal(signal.SIGINT, interrupt)
    loop = RealtimeLoop(simulator, period)
    try:
        loop.run(on_period)
    except KeyboardInterrupt:
        state["reason"] = "aborted"
    except Exception as e:
        state["reason"] = f"error: {type(e).__name__}: {e}"
        summary["failed"] = True
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        snap = station.link.latest()
        station.Stop()
    for source in (station.link, station.arm_bus, station.camera):
        for t, text in getattr(source, "events", []):
            events.append([round(float(t) - wall0, 3),
                           f"{type(source).__name__}: {text}"])
    mission = (mission_port.Eval(supervisor_context) if log["time"]
               else None)
    from uam_drake.control.mission import MissionState
    final = MissionState.from_vector(mission) if mission is not None else None
    reached = max(visited, key=_phase_rank) if visited else None
    status_final = log["status"][-1] if log["status"] else None
    summary.update(
        exit_reason=state["reason"],
        wall_time=loop.stats.wall_time, sim_time=loop.stats.sim_time,
        realtime_rate=_realtime_rate(station.latch_times, period),
        periods=loop.stats.periods, overruns=loop.stats.overruns,
        max_lag_ms=1e3 * loop.stats.max_lag,
        phases_visited=[PHASE_NAMES[p] for p in visited],
        phase_reached=PHASE_NAMES[reached] if reached is not None else None,
        final_phase=PHASE_NAMES[visited[-1]] if visited else None,
        servo_reached=SERVO in visited,
        servo_success=bool(final.success) if final else False,
        aborted=bool(final.aborted) if final else False,
        link=dict(final_phase=snap.phase_name, healthy=snap.healthy,
                  reason=snap.reason, attitude_rate=snap.attitude_rate,
                  position_rate=snap.position_rate,
                  setpoint_rate=snap.setpoint_rate, received=snap.received,
                  rejected=snap.rejected, setpoints_sent=snap.setpoints_sent,
                  engaged_ever=bool(log["status"]) and bool(np.any(
                      np.array(log["status"])[:, STATUS["engaged"]] > 0.5))),
        healthy_final=bool(status_final[STATUS["healthy"]])
        if status_final is not None else False,
        timing=TimingSummary(station.latch_times, station.send_times,
                             period))
    events.sort(key=lambda e: e[0])
    summary["exit_code"] = ExitCode(summary)
    _write(summary, log, out)
    return summary


def _write(summary: dict, log, out):
    if out is None:
        return
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2,
                                                 default=_json_default))
    if log and log["time"]:
        np.savez_compressed(out / "log.npz",
                            **{k: np.asarray(v) for k, v in log.items()})


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)
