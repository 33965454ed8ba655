"""``uam-drake deploy``: the controller half (``AddControllerHalf``, the
same as in simulation) against the hardware station, in a ``Simulator``
at real-time rate 1.0 (``speedup`` N against a SITL at ``--speedup N``).

Speed-up (``--speedup N`` or ``hardware.speedup``, docs/hardware.md §7):
the Simulator paces at real-time rate N and every clock of the station —
the link's (heartbeat, attitude and position timeouts, the set-point
rate and watchdog, command retries, the engage timeout), the arm bus's
and the camera's (staleness) — and of this loop (``--duration``,
``--wait``, ``--exit-after-failsafe``, the landing grace, the arm-outage
limit, the status period) is a
:class:`~uam_drake.hardware.mavlink_clock.ScaledClock`, N × the wall
clock, so the flight is the same flight N times faster. Before anything
is built the autopilot must answer SIM_SPEEDUP with N
(:func:`QuerySpeedup`, :func:`SpeedupRefusal`): a vehicle, or a SITL at
another speed-up, is refused (UsageError, exit 2).

The loop advances one control period T at a time. Drake paces each step
against a baseline (wall time, sim time) that ``Simulator.ResetStatistics``
sets (``PauseIfTooFast`` sleeps until initial_realtime + (t −
initial_simtime)/rate). When a period overruns and the wall clock is
behind the simulation by more than T, the loop re-baselines with
``ResetStatistics`` instead of letting Drake run the missed periods back
to back: the next period starts at once and the following ones are paced
again (a burst of stale catch-up commands would be worse than the lost
time). Smaller lags are absorbed by the idle time of the next periods.

Stops: the duration (``--duration`` or ``hardware.duration``; wall time
× the speed-up),
the mission landed (plus 1 s), Ctrl-C or SIGTERM (SIGINT or SIGTERM
once: clean; twice: abort), or ``failsafe_exit`` seconds after the link
failed or was disengaged. After a failure the loop stays alive until one
of those: the link streams zero velocity and heartbeats, the arm is held,
nothing re-engages. The shutdown sends zero, holds the arm (torque stays
on), joins the device threads and closes the logs (a further SIGINT or
SIGTERM does not interrupt it).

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

Logs (with ``out``), written as the flight goes so that a SIGKILL, a
crash or a power cut loses at most the last second:

- ``log.chunks/`` while flying, ``log.npz`` after a clean end
  (:mod:`uam_drake.logfile`: every array with its column names; read
  either with :func:`uam_drake.logfile.ReadLog`): one row per control
  period of the controller half's outputs as ``simulate`` logs them
  (``time``, ``phase``, ``features``, ``visibility``, ``focal_length``
  α̂, ``status`` of the estimator, ``error_estimate``, ``mission_state``,
  ``diagnostics``, ``task_velocities``, ``fault``, ``base_command``,
  ``arm_command``), the station's measurements (``base_position``,
  ``base_attitude``, ``base_angular_velocity``, ``arm_position``,
  ``obstacle_distance``) and ``hardware_status``, the clocks (``wall``
  since the start on time.monotonic, ``unix_time``), the autopilot's
  clock (``autopilot_clock``: time_boot_ms of its newest message, of the
  newest ATTITUDE and LOCAL_POSITION_NED, the arrival time of the newest
  and the estimated epoch time of its boot: ``unix = boot_unix_time +
  time_boot_ms / 1000`` maps its log onto ours), the telemetry log's
  counters (``tlog``), and the health events as they happen
  (``event_time``, ``event_text``; their own row count);
- ``flight.tlog``: every MAVLink message sent and received
  (:class:`~uam_drake.hardware.mavlink_transport.TelemetryLog`);
- ``summary.json`` at the end (not after a SIGKILL), with the camera's
  final estimate (``principal_point_estimate``, ``distortion_estimate``,
  ``focal_length_estimate`` and their ``intrinsics_std``);
- ``camera_estimate.yaml``: that estimate in OpenCV's calibration layout
  (:mod:`uam_drake.vision.calibration_file`), written when the
  estimator produced one: a calibration as a by-product of the flight,
  which ``--camera-calibration`` reads back.

A previous run's files in ``out`` are moved to ``out/previous-<time>/``
first, never overwritten.

Engaging: only with ``hardware.mavlink.engage`` true (``--engage``); by
default deploy connects, streams zero set-points and never sends a mode,
arm or take-off command (:func:`DeployIntent` is logged at the start and
is the first health event); ``wait`` ends a run not engaged by then
(exit reason "not engaged"; a failure only if the link was unhealthy).

Exit codes (:func:`ExitCode`): 0 — ended without a health failure; 1 —
the link failed, the autopilot rebooted (the link disengages at once), or the arm bus was lost for more than
``ARM_OUTAGE_FAILURE`` (shorter outages are counted in ``arm_outages``:
the arm joints read NaN meanwhile, so the controller faults and the
supervisor holds); 2 — the start failed (a device or the configuration).
"""

import logging
import math
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uam_drake.errors import ScenarioError
from uam_drake.logfile import CHUNK_DIR, JsonText
from uam_drake.scenario import Scenario
from uam_drake.sensors.config import FAULT_NAMES, FaultOn

# The files of one run in its output folder.
LOG_FILE = "log.npz"
TLOG_FILE = "flight.tlog"
SUMMARY_FILE = "summary.json"
CAMERA_ESTIMATE_FILE = "camera_estimate.yaml"
RUN_MCAP = "run.mcap"     # uam_drake.deploy.recording
RUN_FILES = (SUMMARY_FILE, LOG_FILE, CHUNK_DIR, TLOG_FILE,
             CAMERA_ESTIMATE_FILE, RUN_MCAP)

LANDED_GRACE = 1.0        # [s] of loop after the mission landed
STATUS_PERIOD = 0.5       # [s] between console status lines
# An arm-bus outage longer than this counts as a failure [s] (shorter
# ones are reported: the supervisor holds through them).
ARM_OUTAGE_FAILURE = 2.0
# A start this far from the scenario's start pose is reported [m].
START_POSE_TOLERANCE = 0.3
# [s, wall clock] the speed-up check waits for the autopilot's SIM_SPEEDUP.
SPEEDUP_QUERY_TIMEOUT = 5.0

_log = logging.getLogger(__name__)


def DeployIntent(mavlink, takeoff_altitude: float) -> str:
    """What deploy is about to do with the vehicle, in words (logged at the
    start): with ``engage`` it switches the mode, arms and takes off; without,
    it never sends a mode, arm or take-off command."""
    where = (f"{mavlink.autopilot} at {mavlink.connection}, "
             + (f"signed (link id {mavlink.signing.link_id})"
                if mavlink.signing.key_file else "UNSIGNED"))
    if not mavlink.engage:
        pilot = ("arms and selects offboard" if mavlink.autopilot == "px4"
                 else "arms, selects GUIDED and takes off")
        return (f"deploy: NOT engaging ({where}): connecting, checking "
                f"health and streaming zero set-points; no mode, arm or "
                f"take-off command is sent. The controller flies only if "
                f"the pilot {pilot}. Pass --engage (or "
                f"write hardware.mavlink.engage: true) to arm and fly.")
    if mavlink.autopilot == "px4":
        steps = (f"switch to offboard, ARM, and fly the mission (take-off to "
                 f"{takeoff_altitude:g} m on our set-points)")
    else:
        steps = (f"switch to GUIDED, ARM, take off to {takeoff_altitude:g} m "
                 f"(MAV_CMD_NAV_TAKEOFF), then fly the mission")
    return (f"deploy: ENGAGING ({where}): after {mavlink.preflight_stream:g} "
            f"s of zero set-points it will {steps}.")


def CheckDeployScenario(scenario: Scenario):
    """The deployable scenario: image-based features (no ground truth, no
    simulated occlusion, no injected fault), static obstacles only. Raises ScenarioError
    naming the key."""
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
    for name in FAULT_NAMES:
        if FaultOn(getattr(scenario.faults, name)):
            raise ScenarioError(
                f"'faults.{name}.start': an injected fault is a simulation "
                "scenario; set it to -1 (off) to deploy")
    for i, obstacle in enumerate(scenario.station.obstacles):
        if obstacle.scheduled():
            raise ScenarioError(
                f"'station.obstacles[{i}]': an obstacle that appears, "
                "disappears or moves is a simulation scenario; on hardware "
                "the obstacles are static (uam_drake/hardware/obstacles.py)")


def ApplyCameraCalibration(scenario: Scenario, path) -> Scenario:
    """The scenario with the camera of the calibration file ``path``
    (:mod:`uam_drake.vision.calibration_file`) and ``servo.intrinsics``
    "known", so the controller uses it. Raises CalibrationFileError (one
    line) for a file that cannot be read or whose image size is not the
    scenario camera's."""
    from uam_drake.vision.calibration_file import (
        CalibrationFileError, ReadCameraCalibration)
    calibration = ReadCameraCalibration(path)
    camera = scenario.camera
    if (calibration.width, calibration.height) != (camera.width,
                                                   camera.height):
        raise CalibrationFileError(
            f"{path}: calibrated for {calibration.width} × "
            f"{calibration.height} images, the scenario's camera gives "
            f"{camera.width} × {camera.height} (camera.width, "
            f"camera.height)")
    camera.focal_length = calibration.focal_length
    camera.principal_point = list(calibration.principal_point)
    camera.distortion = list(calibration.distortion)
    scenario.servo.intrinsics = "known"
    from uam_drake.scenario import ValidateScenario
    try:
        ValidateScenario(scenario)
    except ScenarioError as e:
        raise CalibrationFileError(f"{path}: {e}") from None
    return scenario


@dataclass
class LoopStats:
    """Wall-clock statistics of the real-time loop."""

    periods: int = 0
    overruns: int = 0             # re-baselines
    max_lag: float = 0.0          # [s] largest lag seen at a period end
    wall_time: float = 0.0
    sim_time: float = 0.0


class RealtimeLoop:
    """Advances ``simulator`` (target real-time rate ``rate``, 1.0 by
    default) period by period, re-baselining on overruns (see the module
    docstring).

    ``on_period(k, stats)`` runs after each period and returns True to
    stop. ``clock``: the clock the lag is measured on (the one Drake
    paces on, ``time.monotonic``, × ``rate`` at a speed-up: a
    :class:`~uam_drake.hardware.mavlink_clock.ScaledClock`; tests drive a
    fake simulator on a fake clock)."""

    def __init__(self, simulator, period: float, *, rebaseline: bool = True,
                 clock=time.monotonic, rate: float = 1.0):
        self.simulator = simulator
        self.clock = clock
        self.period = float(period)
        self.rebaseline = rebaseline
        self.rate = float(rate)
        self.stats = LoopStats()

    def run(self, on_period) -> LoopStats:
        simulator = self.simulator
        simulator.set_target_realtime_rate(self.rate)
        context = simulator.get_context()
        clock = self.clock
        start_wall = clock()
        start_sim = context.get_time()
        simulator.ResetStatistics()
        base_wall, base_sim = clock(), context.get_time()
        k = 0
        while True:
            k += 1
            simulator.AdvanceTo(start_sim + k * self.period)
            now = clock()
            t = context.get_time()
            lag = (now - base_wall) - (t - base_sim)
            self.stats.max_lag = max(self.stats.max_lag, lag)
            if self.rebaseline and lag > self.period:
                simulator.ResetStatistics()
                base_wall, base_sim = clock(), t
                self.stats.overruns += 1
            self.stats.periods = k
            self.stats.wall_time = now - start_wall
            self.stats.sim_time = t - start_sim
            if on_period(k, self.stats):
                return self.stats


def SpeedupRefusal(reported, speedup: float, connection: str) -> str:
    """Why deploy at ``speedup`` must not fly against an autopilot that
    reported SIM_SPEEDUP ``reported`` (None: it did not answer), in one
    line; "" when they agree (to 1e-3)."""
    from uam_drake.hardware.mavlink_clock import SPEEDUP_PARAM
    if reported is None:
        return (f"deploy --speedup {speedup:g}: the autopilot at "
                f"{connection} did not report {SPEEDUP_PARAM} within "
                f"{SPEEDUP_QUERY_TIMEOUT:g} s: not a SITL (a vehicle flies "
                f"at --speedup 1; a SITL: `uam-drake sitl --speedup "
                f"{speedup:g}`)")
    if not math.isclose(float(reported), speedup, rel_tol=1e-3):
        return (f"deploy --speedup {speedup:g}: the autopilot at "
                f"{connection} reports {SPEEDUP_PARAM} {float(reported):g}: "
                f"fly it at --speedup {float(reported):g}, or start the "
                f"SITL with --speedup {speedup:g}")
    return ""


def QuerySpeedup(config, timeout: float = SPEEDUP_QUERY_TIMEOUT):
    """The autopilot's SIM_SPEEDUP (None when it gives none within
    ``timeout`` wall seconds): a link of ``config`` that never engages
    (``engage`` off: no mode, arm or take-off command) and sends no
    set-point asks for it by name until it answers, then closes."""
    import dataclasses

    from uam_drake.hardware.mavlink_clock import SPEEDUP_PARAM
    from uam_drake.hardware.mavlink_link import AutopilotLink
    probe = AutopilotLink(dataclasses.replace(config, engage=False),
                          setpoints=False)
    probe.start()
    try:
        deadline = time.monotonic() + timeout
        next_request = 0.0
        while time.monotonic() < deadline:
            value = probe.parameters.get(SPEEDUP_PARAM)
            if value is not None:
                return value
            if (time.monotonic() >= next_request
                    and probe.request_parameter(SPEEDUP_PARAM)):
                next_request = time.monotonic() + 0.25
            time.sleep(0.02)
        return probe.parameters.get(SPEEDUP_PARAM)
    finally:
        probe.stop()


def ExitCode(summary: dict) -> int:
    if summary.get("start_error"):
        return 2
    return 1 if summary.get("failed") else 0


def _phase_rank(phase: int) -> int:
    from uam_drake.control.supervisor import (
        APPROACH, HOLD, LAND, LANDED, PRECISION, SERVO, TAKEOFF)
    return {TAKEOFF: 0, APPROACH: 1, SERVO: 2, HOLD: 2, PRECISION: 3,
            LAND: 4, LANDED: 5}[int(phase)]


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
    from uam_drake.hardware.station_system import STATUS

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


_STATUS_UNITS = dict(
    healthy="[0/1]", engaged="[0/1]", armed="[0/1]", link_healthy="[0/1]",
    heartbeat_age="[s]", attitude_age="[s]", position_age="[s]",
    attitude_rate="[Hz]", setpoint_rate="[Hz]", rejected="[-]",
    signing="[0/1]",
    arm_healthy="[0/1]", arm_age="[s]", arm_held="[0/1]",
    arm_blocked="[-]", camera_healthy="[0/1]", camera_age="[s]",
    frame_index="[-]", loop_rate="[Hz]")

AUTOPILOT_CLOCK = [
    "time_boot_ms of the autopilot's newest message [ms]",
    "arrival of that message [unix s]",
    "time_boot_ms of the newest ATTITUDE [ms]",
    "time_boot_ms of the newest LOCAL_POSITION_NED [ms]",
    "autopilot boot, estimated: min(arrival - time_boot_ms) [unix s]"]
TLOG_COUNTS = [
    "messages sent [-]", "messages received [-]",
    "flight.tlog bytes on disk [-]", "sent messages on disk [-]",
    "received messages on disk [-]"]
LINK_COUNTS = [
    "messages sent [-]", "messages received (any sender) [-]",
    "messages used (the autopilot's) [-]", "rejected [-]",
    "set-points sent [-]"]


def DeployLogColumns(scenario: Scenario, p_T) -> tuple:
    """(columns, axes) of the deploy log (see the module docstring); the
    controller half's arrays are named and described as in ``simulate``'s
    log (:mod:`uam_drake.log_columns`)."""
    from uam_drake import log_columns as C
    from uam_drake.hardware.mavlink_link import LINK_PHASE_NAMES
    from uam_drake.hardware.station_system import STATUS_FIELDS

    vision = scenario.vision
    features, visibility = C.FeatureNames(C.TargetPointNames(
        p_T, vision.planar_marker_id
        if vision.feature_source == "planar_marker" else None))
    link_phase = "link_phase (" + ", ".join(
        f"{i} {n}" for i, n in enumerate(LINK_PHASE_NAMES)) + ")"
    status = [link_phase if name == "link_phase" else
              f"{name} {_STATUS_UNITS.get(name, '[-]')}"
              for name in STATUS_FIELDS]
    columns = dict(
        time=C.TIME,
        wall=["the flight's clock since the start: time.monotonic "
              "(× speedup) [s]"],
        unix_time=["wall-clock time, time.time [unix s]"],
        phase=C.PHASE,
        base_command=C.BASE_COMMAND, arm_command=C.ARM_COMMAND,
        base_position=C.BASE_POSITION, base_attitude=C.BASE_ATTITUDE,
        base_angular_velocity=[f"w_WB_B.{a} [rad/s]" for a in C.XYZ],
        arm_position=C.ARM_POSITION,
        obstacle_distance=C.OBSTACLE_DISTANCE,
        error_estimate=C.ERROR_ESTIMATE, mission_state=C.MISSION_STATE,
        focal_length=C.FOCAL_LENGTH_ESTIMATE, status=C.ESTIMATOR_STATUS,
        intrinsics=C.INTRINSICS, intrinsics_std=C.INTRINSICS_STD,
        features=features, features_valid=["features valid [0/1]"],
        visibility=visibility, diagnostics=C.DIAGNOSTICS,
        task_velocities=C.TASK_SLOTS, fault=C.CONTROLLER_FAULT,
        hardware_status=status, autopilot_clock=AUTOPILOT_CLOCK,
        link_counts=LINK_COUNTS, tlog=TLOG_COUNTS,
        event_time=["the flight's clock since the start: time.monotonic "
                    "(× speedup) [s]",
                    "wall-clock time [unix s]"],
        event_text=["health event"])
    axes = dict(task_velocities=C.TASK_VELOCITIES_AXES)
    return columns, axes


def SetAsidePreviousRun(out) -> Path:
    """Moves a previous run's files (summary, logs, chunks, tlog) in
    ``out`` to ``out/previous-<their time>/``; returns that folder (None
    when there was nothing)."""
    out = Path(out)
    found = [out / name for name in RUN_FILES if (out / name).exists()]
    if not found:
        return None
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(
        max(f.stat().st_mtime for f in found)))
    dest = out / f"previous-{stamp}"
    n = 1
    while dest.exists():
        n += 1
        dest = out / f"previous-{stamp}-{n}"
    dest.mkdir()
    for f in found:
        os.replace(f, dest / f.name)
    return dest


def RunDeploy(scenario: Scenario, *, duration: float = None, status=print,
              out=None, station=None, failsafe_exit: float = None,
              stop_event: threading.Event = None,
              status_period: float = STATUS_PERIOD,
              log_flush_period: float = None, wait: float = None,
              speedup: float = None, speedup_probe=None,
              mcap: bool = True, live=None) -> dict:
    """Deploys the controller half on the hardware station and returns the
    summary (also written to ``out``/summary.json, with log.npz and
    flight.tlog written as it flies: see the module docstring).

    Args:
        duration: wall-clock limit [s] (default ``hardware.duration``;
            0/None: until landed or interrupted).
        status: called with the status line (None: quiet).
        out: the output folder (None: no files).
        station: a HardwareStation (tests: with fake devices).
        failsafe_exit: stop this long [s] after the link failed or was
            disengaged (None: stay in the failsafe until a stop).
        wait: stop this long [s] after the start if the link has not
            engaged by then (exit reason "not engaged"; a failure only
            when the link was not healthy at that moment). None: no bound
            (the duration, a landing or a signal ends the run).
        stop_event: set it to stop (SIGINT and SIGTERM set it too, main
            thread only).
        log_flush_period: [s] between log chunks at most (default
            :data:`uam_drake.logfile.FLUSH_PERIOD`).
        speedup: the flight's speed-up (default ``hardware.speedup``, 1);
            every duration above is then in seconds of the flight's clock
            (N × the wall clock; see the module docstring).
        speedup_probe: ``probe(mavlink_config) -> SIM_SPEEDUP or None``
            (default :func:`QuerySpeedup`), asked when the speed-up or
            ``hardware.speedup`` is not 1; a mismatch raises UsageError
            before anything is built or opened.
        mcap: with ``out``, write ``out``/run.mcap as it flies
            (:mod:`uam_drake.deploy.recording`).
        live: (host, port) of a Foxglove WebSocket server serving the
            recording's channels live (None: none).
    """
    stop_event = stop_event or threading.Event()
    signals = dict(name=None, stopping=False)
    with StopOnSignals(stop_event, signals):
        return _RunDeploy(scenario, duration=duration, status=status,
                          out=out, station=station,
                          failsafe_exit=failsafe_exit, stop_event=stop_event,
                          status_period=status_period,
                          log_flush_period=log_flush_period, signals=signals,
                          wait=wait, speedup=speedup,
                          speedup_probe=speedup_probe, mcap=mcap,
                          live=live).Run()


class StopOnSignals:
    """While in the ``with`` block (main thread only; elsewhere it does
    nothing): the first SIGINT or SIGTERM sets ``stop_event`` (the loop
    ends at the period's end: zero set-points, arm held, logs closed) and
    names the signal in ``signals["name"]``; a second one raises
    KeyboardInterrupt (the loop aborts at once, the same shutdown);
    once ``signals["stopping"]`` is set (the shutdown, bounded by the
    devices' join timeouts) they are ignored, so the logs always get
    closed. The previous handlers are restored on exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, stop_event: threading.Event, signals: dict):
        self.stop_event = stop_event
        self.signals = signals
        self._previous = {}

    def _handle(self, signum, frame):
        if self.signals.get("stopping"):
            return
        if self.stop_event.is_set():
            raise KeyboardInterrupt
        self.signals["name"] = signal.Signals(signum).name
        self.stop_event.set()

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}
        return False


class _RunDeploy:
    """One run of :func:`RunDeploy`, stage by stage: the speed-up check
    and the diagram (:meth:`_Build`), the summary and the logs
    (:meth:`_OpenLogs`), the start, the flight (:meth:`_Fly`, calling
    :meth:`_OnPeriod` every period: the log row, the health events, the
    stop rules), the shutdown and the summary (:meth:`_Summarize`)."""

    def __init__(self, scenario: Scenario, *, duration, status, out,
                 station, failsafe_exit, stop_event, status_period,
                 log_flush_period, signals, wait, speedup=None,
                 speedup_probe=None, mcap=True, live=None):
        self.scenario = scenario
        self.duration = duration
        self.status = status
        self.out = out
        self.station = station
        self.failsafe_exit = failsafe_exit
        self.stop_event = stop_event
        self.status_period = status_period
        self.log_flush_period = log_flush_period
        self.signals = signals
        self.wait = wait
        self.speedup = speedup
        self.speedup_probe = speedup_probe
        self.mcap = bool(mcap) and out is not None
        self.live = live
        self.writer = self.tlog = self.recording = None

    def Run(self) -> dict:
        """Flies the run; returns the summary (written to ``out``)."""
        from pydrake.systems.analysis import Simulator

        self._Build()
        self._OpenLogs()
        self._AnnounceIntent()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.simulator.Initialize()     # no device I/O: the station has no
        #                                 initialization or t = 0 publish
        #                                 events
        try:
            self.station.Start()
        except (Exception, KeyboardInterrupt) as e:
            summary = self.summary
            summary["start_error"] = f"{type(e).__name__}: {e}"
            summary["exit_code"] = ExitCode(summary)
            _close_logs(summary, self.writer, self.tlog, self.out,
                        self.recording)
            _write(summary, self.out)
            return summary
        self._ConnectPorts()
        loop, snap = self._Fly()
        return self._Summarize(loop, snap)

    def _Build(self):
        """Checks the scenario and the speed-up (before anything is
        opened) and builds the station and the controller half."""
        from pydrake.systems.framework import DiagramBuilder

        from uam_drake.assembly.controller_half import AddControllerHalf
        from uam_drake.assembly.hardware_station import HardwareStation
        from uam_drake.errors import UsageError
        from uam_drake.hardware.mavlink_clock import CheckSpeedup, ScaledClock

        scenario = self.scenario
        CheckDeployScenario(scenario)
        if self.duration is None:
            self.duration = scenario.hardware.duration or None
        hw = scenario.hardware
        written = float(getattr(hw, "speedup", 1.0))
        speedup = CheckSpeedup(written if self.speedup is None
                               else self.speedup)
        if speedup != 1.0 or written != 1.0:
            # Only a SITL at this speed-up: asked before anything is opened.
            probe = self.speedup_probe or QuerySpeedup
            refusal = SpeedupRefusal(probe(hw.mavlink), speedup,
                                     hw.mavlink.connection)
            if refusal:
                raise UsageError(refusal)
        self.speedup = speedup
        self.clock = clock = (time.monotonic if speedup == 1.0
                              else ScaledClock(speedup))
        station = self.station
        if station is None and speedup != 1.0:
            station = _ScaledStation(scenario, clock)
        builder = DiagramBuilder()
        self.station = station = builder.AddSystem(
            station or HardwareStation(scenario))
        self.half = AddControllerHalf(builder, scenario, station)
        if self.mcap or self.live:
            from uam_drake.assembly.feature_sources import AddFrameTap
            AddFrameTap(builder, self.half.image_source, self._OnFrame)
        self.diagram = builder.Build()
        self.diagram.set_name("uam_deploy")
        self.period = station.period

    def _OpenLogs(self):
        """The summary's first keys, the clocks' origins, and the log and
        telemetry log in ``out`` (the previous run's files set aside)."""
        from uam_drake.hardware.mavlink_transport import TelemetryLog
        from uam_drake.logfile import FLUSH_PERIOD, LogWriter

        station = self.station
        self.mavlink_config = getattr(station.link, "config",
                                      self.scenario.hardware.mavlink)
        self.summary = summary = dict(
            scenario_duration=self.duration, period=self.period,
            start_error=None, failed=False, arm_outages=0,
            engage=bool(self.mavlink_config.engage), wait=self.wait,
            speedup=self.speedup, health_events=[])
        self.events = summary["health_events"]
        # The flight's clock (the devices' too): time.monotonic × speedup.
        self.wall0 = self.clock()
        self.unix0 = time.time()
        # The origin of the event times (time.monotonic of this process) and
        # the same instant on the epoch clock.
        summary["monotonic_start"] = self.wall0
        summary["unix_start"] = self.unix0

        self.previous = None
        if self.out is None:
            self._OpenRecording()
            return
        out = self.out = Path(self.out)
        out.mkdir(parents=True, exist_ok=True)
        self.previous = SetAsidePreviousRun(out)
        columns, axes = DeployLogColumns(self.scenario, self.half.p_T)
        self.writer = LogWriter(
            out / CHUNK_DIR, columns, axes,
            flush_period=self.log_flush_period or FLUSH_PERIOD)
        if hasattr(station.link, "set_telemetry_log"):
            self.tlog = TelemetryLog(out / TLOG_FILE)
            station.link.set_telemetry_log(self.tlog)
        summary["log"] = dict(path=str(out / LOG_FILE),
                              chunks_path=str(out / CHUNK_DIR))
        if self.tlog is not None:
            summary["tlog"] = dict(path=str(out / TLOG_FILE))
        self._OpenRecording()

    def _OpenRecording(self):
        """run.mcap in ``out`` and/or the live server."""
        if not (self.mcap or self.live):
            return
        from uam_drake.deploy.recording import DeployRecording
        path = self.out / RUN_MCAP if self.mcap else None
        columns, _ = DeployLogColumns(self.scenario, self.half.p_T)
        self.recording = DeployRecording(self.scenario, path, columns,
                                         self.half.p_T, live=self.live)
        self.summary["recording"] = dict(
            path=None if path is None else str(path),
            live_port=None if self.recording.live is None
            else self.recording.live.port)

    def _OnFrame(self, t, rgba):
        """The frame tap's sink (the recording opens after the diagram is
        built)."""
        if self.recording is not None:
            self.recording.OnFrame(t, rgba)

    def _Event(self, text, t=None):
        """A health event at time ``t`` of the flight's clock (default
        now)."""
        t = self.clock() if t is None else float(t)
        self.events.append([round(t - self.wall0, 3), text])
        if self.writer is not None:
            self.writer.append(
                event_time=[t - self.wall0,
                            self.unix0 + (t - self.wall0) / self.speedup],
                event_text=text)
        if self.recording is not None:
            context = getattr(self, "context", None)
            self.recording.AddEvent(
                context.get_time() if context is not None else 0.0, text)

    def _AnnounceIntent(self):
        """The first events: the previous run set aside, what the run
        will do (arm or not); the devices whose events are followed."""
        if self.out is not None and self.previous is not None:
            self._Event(f"moved the previous run's files to "
                        f"{self.previous}")
        intent = DeployIntent(self.mavlink_config,
                              self.scenario.mission.takeoff_altitude)
        _log.log(logging.WARNING if self.mavlink_config.engage
                 else logging.INFO, "%s", intent)
        self._Event(intent)
        station = self.station
        self.sources = [(source, 0) for source in (
            station.link, station.arm_bus, station.camera)]

    def _DeviceEvents(self):
        """Logs the devices' new events (their lists only grow)."""
        for i, (source, seen) in enumerate(self.sources):
            new = list(getattr(source, "events", []))[seen:]
            for t, text in new:
                self._Event(f"{type(source).__name__}: {text}", t)
            self.sources[i] = (source, seen + len(new))

    def _ConnectPorts(self):
        """The ports read every period (with their contexts) and the
        state the period callback keeps."""
        half, station = self.half, self.station
        sup, est = half.supervisor, half.estimator
        ctrl, feat = half.controller, half.features
        self.ports = ports = dict(
            phase=sup.GetOutputPort("phase"),
            base_command=sup.GetOutputPort("base_velocity_command"),
            arm_command=sup.GetOutputPort("arm_velocity_command"),
            error_estimate=sup.GetOutputPort("camera_error_estimate"),
            mission_state=sup.GetOutputPort("mission_state"),
            focal_length=est.GetOutputPort("focal_length"),
            intrinsics=est.GetOutputPort("intrinsics"),
            intrinsics_std=est.GetOutputPort("intrinsics_std"),
            status=est.GetOutputPort("status"),
            features=feat.GetOutputPort("features"),
            features_valid=feat.GetOutputPort("features_valid"),
            visibility=feat.GetOutputPort("visibility"),
            diagnostics=ctrl.GetOutputPort("diagnostics"),
            task_velocities=ctrl.GetOutputPort("task_velocities"),
            fault=ctrl.GetOutputPort("fault"),
            base_position=station.GetOutputPort("base_position"),
            base_attitude=station.GetOutputPort("base_attitude"),
            base_angular_velocity=station.GetOutputPort(
                "base_angular_velocity"),
            arm_position=station.GetOutputPort("arm_position"),
            obstacle_vectors=station.GetOutputPort("obstacle_vectors"),
            hardware_status=station.GetOutputPort("hardware.status"))
        self.port_contexts = {
            name: port.get_system().GetMyContextFromRoot(self.context)
            for name, port in ports.items()}
        self.visited = []
        self.state = dict(
            landed_at=None, failsafe_at=None, last_status=-1e9,
            reason=None, arm_was_healthy=False, arm_lost_at=None,
            start_checked=False, samples=0, last_status_vector=None,
            engaged_ever=False, camera_estimate=None)
        self.X_WB0 = station.parts.X_WB_initial.translation()

    def _OnPeriod(self, k, loop):
        """Every period: the log row, the health events, the status line;
        True (stop) when a stop rule holds."""
        from uam_drake.control.estimator import STATUS_OK
        from uam_drake.control.supervisor import LANDED, PHASE_NAMES
        from uam_drake.hardware.mavlink_link import DISENGAGED, FAILED
        from uam_drake.hardware.station_system import STATUS

        state = self.state
        t = self.context.get_time()
        wall = self.clock() - self.wall0
        unix = time.time()
        v = {name: port.Eval(self.port_contexts[name])
             for name, port in self.ports.items()}
        phase = int(round(v["phase"][0]))
        st = v["hardware_status"]
        p_WB = v["base_position"]
        state["samples"] += 1
        state["last_status_vector"] = st
        state["engaged_ever"] |= bool(st[STATUS["engaged"]] > 0.5)
        if v["status"][0] == STATUS_OK:
            state["camera_estimate"] = (v["intrinsics"].copy(),
                                        v["intrinsics_std"].copy())
        snap = self.station.link.latest()
        if self.writer is not None or self.recording is not None:
            self._LogRow(t, wall, unix, phase, v, snap)
        self._HealthEvents(phase, st, p_WB, wall)
        link_phase = int(st[STATUS["link_phase"]])
        if link_phase in (FAILED, DISENGAGED) and state["failsafe_at"] is None:
            state["failsafe_at"] = wall
        if phase == LANDED and state["landed_at"] is None:
            state["landed_at"] = wall
        if (self.status is not None
                and wall - state["last_status"] >= self.status_period):
            state["last_status"] = wall
            self.status(StatusLine(t, PHASE_NAMES[phase], snap, st, loop,
                                   st[STATUS["loop_rate"]] * self.period))
        state["reason"] = self._StopReason(wall, link_phase)
        return state["reason"] is not None

    def _LogRow(self, t, wall, unix, phase, v, snap):
        """The period's row of the log (``v``: the ports' values; its
        obstacle_vectors and task_velocities are taken out)."""
        obstacles = np.asarray(v.pop("obstacle_vectors")).reshape(-1, 3)
        nearest = (float(np.linalg.norm(obstacles, axis=1).min())
                   if len(obstacles) else math.inf)
        tc = self.tlog.counts() if self.tlog is not None else {}
        row = dict(
            time=t, wall=wall, unix_time=unix, phase=phase,
            obstacle_distance=nearest,
            task_velocities=np.asarray(v.pop("task_velocities")).reshape(
                -1, 10),
            **{name: v[name] for name in (
                "base_command", "arm_command", "base_position",
                "base_attitude", "base_angular_velocity", "arm_position",
                "error_estimate", "mission_state", "diagnostics",
                "hardware_status", "intrinsics", "intrinsics_std")},
            **{name: v[name][0] for name in (
                "focal_length", "status", "features_valid", "fault")},
            features=v["features"], visibility=v["visibility"],
            autopilot_clock=[getattr(snap, name, math.nan) for name in (
                "time_boot_ms", "time_boot_received",
                "attitude_time_boot_ms", "position_time_boot_ms",
                "boot_unix_time")],
            link_counts=[getattr(snap, name, 0) for name in (
                "messages_sent", "messages_received", "received",
                "rejected", "setpoints_sent")],
            tlog=[tc.get(name, 0) for name in (
                "sent", "received", "flushed_bytes", "flushed_sent",
                "flushed_received")])
        if self.writer is not None:
            self.writer.append(**row)
        if self.recording is not None:
            self.recording.AddSample(t, row)

    def _HealthEvents(self, phase, st, p_WB, wall):
        """The period's events: a new mission phase, the devices' events,
        the arm bus lost or back, a link failure, the start pose."""
        from uam_drake.control.supervisor import PHASE_NAMES
        from uam_drake.hardware.mavlink_link import FAILED
        from uam_drake.hardware.station_system import STATUS

        state, summary, visited = self.state, self.summary, self.visited
        if not visited or visited[-1] != phase:
            if phase not in visited:
                self._Event(f"mission phase {PHASE_NAMES[phase]}")
            visited.append(phase)
        self._DeviceEvents()
        arm_ok = bool(st[STATUS["arm_healthy"]])
        if arm_ok:
            if state["arm_lost_at"] is not None:
                self._Event(f"arm bus recovered after "
                            f"{wall - state['arm_lost_at']:.2f} s")
                state["arm_lost_at"] = None
            state["arm_was_healthy"] = True
        elif state["arm_was_healthy"]:
            if state["arm_lost_at"] is None:
                state["arm_lost_at"] = wall
                summary["arm_outages"] += 1
                self._Event("arm bus unhealthy (arm_position NaN: the "
                            "controller faults, the supervisor holds)")
            elif (wall - state["arm_lost_at"] > ARM_OUTAGE_FAILURE
                  and not summary["failed"]):
                summary["failed"] = True
                self._Event(f"arm bus lost for more than "
                            f"{ARM_OUTAGE_FAILURE:g} s")
        if int(st[STATUS["link_phase"]]) == FAILED and not summary["failed"]:
            summary["failed"] = True
        if (not state["start_checked"] and np.all(np.isfinite(p_WB))):
            state["start_checked"] = True
            gap = float(np.linalg.norm(p_WB - self.X_WB0))
            if gap > START_POSE_TOLERANCE:
                self._Event(
                    f"warning: odometry p_WB = {np.round(p_WB, 2).tolist()}"
                    f" is {gap:.2f} m from the scenario's start "
                    f"{np.round(self.X_WB0, 2).tolist()} (the supervisor's "
                    f"take-off and landing assume the latter: set "
                    f"hardware.mavlink.local_frame or "
                    f"station.initial_base_position)")

    def _StopReason(self, wall, link_phase):
        """Why the run stops after this period (None: it goes on)."""
        from uam_drake.hardware.mavlink_link import FAILED

        state, signals = self.state, self.signals
        if self.stop_event.is_set():
            return "interrupted" + (
                f" ({signals['name']})" if signals["name"] else "")
        if self.duration is not None and wall >= self.duration:
            return "duration"
        if (state["landed_at"] is not None
                and wall - state["landed_at"] >= LANDED_GRACE):
            return "landed"
        if (self.wait is not None and not state["engaged_ever"]
                and wall >= self.wait):
            return "not engaged"
        if (self.failsafe_exit is not None
                and state["failsafe_at"] is not None
                and wall - state["failsafe_at"] >= self.failsafe_exit):
            return ("link failed" if link_phase == FAILED
                    else "link disengaged")
        return None

    def _Fly(self):
        """The real-time loop until a stop rule, an abort or an error, and
        the shutdown (the station stopped: zero set-points, arm held);
        returns the loop and the link's last snapshot before the stop."""
        loop = RealtimeLoop(self.simulator, self.period, clock=self.clock,
                            rate=self.speedup)
        snap = None
        try:
            loop.run(self._OnPeriod)
        except KeyboardInterrupt:
            self.state["reason"] = "aborted"
        except Exception as e:
            self.state["reason"] = f"error: {type(e).__name__}: {e}"
            self.summary["failed"] = True
        finally:
            self.signals["stopping"] = True
            snap = self.station.link.latest()
            self.station.Stop()
        if self.signals["name"]:
            self.summary["signal"] = self.signals["name"]
        return loop, snap

    def _Summarize(self, loop, snap) -> dict:
        """The summary of the flight, the last events, the camera
        estimate; closes the logs and writes summary.json."""
        summary, state = self.summary, self.state
        self._SummarizeFlight(loop, snap)
        if state["reason"] == "not engaged" and not summary["healthy_final"]:
            summary["failed"] = True
            self._Event(f"not engaged after the {self.wait:g} s wait and "
                        f"the link was not healthy: "
                        f"{snap.reason or 'no autopilot heartbeat'}")
        self._SummarizeLink()
        self._DeviceEvents()
        summary.update(CameraEstimateSummary(state["camera_estimate"]))
        summary["exit_code"] = ExitCode(summary)
        WriteCameraEstimate(state["camera_estimate"], self.scenario,
                            self.out, summary)
        _close_logs(summary, self.writer, self.tlog, self.out,
                    self.recording)
        self.events.sort(key=lambda e: e[0])
        _write(summary, self.out)
        return summary

    def _SummarizeFlight(self, loop, snap):
        """The summary's exit reason, timing, phases, servo and link."""
        from uam_drake.control.supervisor import (
            PHASE_NAMES, SERVO, MissionState)
        from uam_drake.hardware.station_system import STATUS

        state, visited, station = self.state, self.visited, self.station
        mission = (self.ports["mission_state"].Eval(
            self.port_contexts["mission_state"])
            if state["samples"] else None)
        final = (MissionState.from_vector(mission) if mission is not None
                 else None)
        reached = max(visited, key=_phase_rank) if visited else None
        status_final = state["last_status_vector"]
        self.summary.update(
            exit_reason=state["reason"],
            wall_time=loop.stats.wall_time, sim_time=loop.stats.sim_time,
            realtime_rate=_realtime_rate(station.latch_times, self.period),
            wall_seconds=loop.stats.wall_time / self.speedup,
            periods=loop.stats.periods, overruns=loop.stats.overruns,
            max_lag_ms=1e3 * loop.stats.max_lag,
            phases_visited=[PHASE_NAMES[p] for p in visited],
            phase_reached=(PHASE_NAMES[reached] if reached is not None
                           else None),
            final_phase=PHASE_NAMES[visited[-1]] if visited else None,
            servo_reached=SERVO in visited,
            servo_success=bool(final.success) if final else False,
            aborted=bool(final.aborted) if final else False,
            link=dict(final_phase=snap.phase_name, healthy=snap.healthy,
                      reason=snap.reason, attitude_rate=snap.attitude_rate,
                      position_rate=snap.position_rate,
                      setpoint_rate=snap.setpoint_rate,
                      received=snap.received, rejected=snap.rejected,
                      setpoints_sent=snap.setpoints_sent,
                      engaged_ever=state["engaged_ever"]),
            healthy_final=bool(status_final[STATUS["healthy"]])
            if status_final is not None else False,
            # (the latch and send times are wall clock: a period / speedup)
            timing=TimingSummary(station.latch_times, station.send_times,
                                 self.period / self.speedup))

    def _SummarizeLink(self):
        """The link's counts after the shutdown (its last zero sent)."""
        final_link = self.station.link.latest()      # after the last zero
        self.summary["link"].update(
            messages_sent=getattr(final_link, "messages_sent", 0),
            messages_received=getattr(final_link, "messages_received", 0),
            # The autopilot's texts are in health_events ("AutopilotLink:
            # STATUSTEXT …"); the newest refusal in its words.
            statustexts=getattr(final_link, "statustexts", 0),
            refusal=getattr(final_link, "refusal", ""),
            retransmissions=getattr(final_link, "retransmissions", 0),
            # Duplicate messages dropped (none in the tlog) and reboots of
            # the autopilot seen (each disengages the link).
            duplicates=getattr(final_link, "duplicates", 0),
            reboots=getattr(final_link, "reboots", 0),
            # The autopilot's messages lost on the way (their sequence
            # numbers' gaps), in all and as a fraction of those it sent.
            messages_lost=getattr(final_link, "messages_lost", 0),
            message_loss=getattr(final_link, "message_loss_total", 0.0),
            # MAVLink 2 signing: on or off, and what the incoming check
            # counted (signed, bad_signature, replayed, stale, streams_full,
            # unsigned_rejected, unsigned_accepted).
            signing=bool(getattr(final_link, "signing", False)),
            signing_counts=dict(getattr(final_link, "signing_counts", {})))
        if self.summary["link"]["reboots"]:
            # The autopilot rebooted under the flight: a failed run.
            self.summary["failed"] = True
        self.summary["autopilot_clock"] = dict(
            time_boot_ms=getattr(final_link, "time_boot_ms", math.nan),
            boot_unix_time=getattr(final_link, "boot_unix_time", math.nan))


def _ScaledStation(scenario: Scenario, clock):
    """The HardwareStation of ``scenario`` with its link, arm bus and
    camera grabber on ``clock`` (a ScaledClock: every timeout, rate and
    staleness of theirs N × faster on the wall clock)."""
    from uam_drake.hardware.arm_bus import DynamixelArmBus
    from uam_drake.hardware.camera_capture import FrameGrabber
    from uam_drake.hardware.mavlink_link import AutopilotLink
    from uam_drake.assembly.hardware_station import HardwareStation
    from uam_drake.hardware.station_system import ArmJointLimits
    st, hw = scenario.station, scenario.hardware
    lower, upper = ArmJointLimits(st.uam_model)
    return HardwareStation(
        scenario,
        link=AutopilotLink(hw.mavlink,
                           takeoff_altitude=scenario.mission.takeoff_altitude,
                           clock=clock),
        arm_bus=DynamixelArmBus(
            hw.arm_bus, lower, upper, max_velocity=st.arm_servo.max_velocity,
            horizon=1.0 / st.camera_rate,
            watchdog=hw.mavlink.setpoint_watchdog, clock=clock),
        camera=FrameGrabber(hw.camera, scenario.camera.width,
                            scenario.camera.height,
                            default_fps=st.camera_rate, clock=clock))


def CameraEstimateSummary(estimate) -> dict:
    """The summary's camera keys, as ``simulate`` names them, from the
    estimator's last good (intrinsics, intrinsics_std); NaN without one."""
    from uam_drake.vision.self_calibration import (
        INTRINSIC_SIZE, IntrinsicsSummary)
    if estimate is None:
        nan = np.full(INTRINSIC_SIZE, math.nan)
        return IntrinsicsSummary(nan, nan)
    return IntrinsicsSummary(*estimate)


def WriteCameraEstimate(estimate, scenario: Scenario, out, summary: dict):
    """Writes the estimator's last good intrinsics to
    ``out``/camera_estimate.yaml (OpenCV's calibration layout); the
    summary names the file (None when the estimator never had an
    estimate or there is no output folder)."""
    from uam_drake.vision.calibration_file import (
        CameraCalibration, WriteCameraCalibration)
    summary["camera_estimate_file"] = None
    if out is None or estimate is None:
        return
    values, _ = estimate
    camera = scenario.camera
    Path(out).mkdir(parents=True, exist_ok=True)
    path = WriteCameraCalibration(Path(out) / CAMERA_ESTIMATE_FILE,
                                  CameraCalibration(
                                      camera.width, camera.height,
                                      float(values[0]),
                                      (float(values[1]), float(values[2])),
                                      tuple(float(x) for x in values[3:8])))
    summary["camera_estimate_file"] = path.name


def _close_logs(summary: dict, writer, tlog, out, recording=None):
    """Closes the telemetry log (after the link stopped: its last zero is
    in it), the log (consolidated into log.npz) and the recording, with
    their counts in the summary."""
    if recording is not None:
        try:
            summary["recording"].update(recording.Close())
        except Exception as e:      # the flushed chunks stay readable
            summary["recording"]["error"] = f"{type(e).__name__}: {e}"
    if tlog is not None:
        tlog.close()
        c = tlog.counts()
        summary["tlog"].update(
            messages_sent=c["sent"], messages_received=c["received"],
            messages=c["sent"] + c["received"], bytes=c["flushed_bytes"],
            flushes=c["flushes"], dropped=c["dropped"],
            write_errors=c["errors"], record_us_mean=c["record_us"])
    if writer is not None:
        path = None
        try:
            path = writer.close(consolidate=out / LOG_FILE)
        except Exception as e:      # the chunks stay: ReadLog reads them
            summary["log"]["error"] = f"{type(e).__name__}: {e}"
        stats = writer.stats()
        summary["log"].update(
            samples=stats["rows"]["time"], events=stats["rows"]["event_text"],
            chunks=stats["chunks"], chunk_write_errors=stats["errors"],
            chunk_bytes=stats["bytes"],
            chunk_write_ms_mean=stats["write_ms_mean"],
            consolidated=path is not None,
            chunks_kept=(out / CHUNK_DIR).exists())


def _write(summary: dict, out):
    """summary.json (through a temporary file: never half written)."""
    if out is None:
        return
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / (SUMMARY_FILE + ".tmp")
    tmp.write_text(JsonText(summary))
    os.replace(tmp, out / SUMMARY_FILE)
