"""The mission application: :func:`RunMission` simulates the mission
diagram of a scenario (built by :mod:`uam_drake.assembly.mission_diagram`
from the station and the controller half of
:mod:`uam_drake.assembly.controller_half`) and returns its
:class:`MissionResult`.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# The builders live in the assembly; their names here still work.
from uam_drake.assembly.controller_half import (  # noqa: F401
    AddControllerHalf, CheckMissionPeriods, ControllerHalf)
from uam_drake.assembly.mission_diagram import (  # noqa: F401
    WIND_PORT, MakeMissionDiagram, MissionDiagram)
from uam_drake.scenario import Scenario
from uam_drake.vision.self_calibration import IntrinsicsSummary


def HoldMetrics(time, phase, position_error, orientation_error,
                hold_start: float) -> dict:
    """The true camera error during the precision hold: the logged samples
    in the precision-hold phase from ``hold_start`` (the mission time the
    hold began after settling; < 0 none) on. RMS and largest position [m]
    and orientation [rad] errors and the hold's logged duration [s] (number
    of samples × the log period); NaN (duration 0) without a hold."""
    from uam_drake.control.supervisor import PRECISION
    time = np.asarray(time, dtype=float)
    held = (np.asarray(phase) == PRECISION) & (time >= hold_start - 1e-9) \
        if hold_start >= 0.0 else np.zeros(len(time), dtype=bool)
    if not held.any():
        nan = float("nan")
        return dict(hold_rms_position_error=nan,
                    hold_rms_orientation_error=nan,
                    hold_max_position_error=nan,
                    hold_max_orientation_error=nan, hold_duration=0.0)
    p = np.asarray(position_error, dtype=float)[held]
    o = np.asarray(orientation_error, dtype=float)[held]
    step = float(np.median(np.diff(time))) if len(time) > 1 else 0.0
    return dict(hold_rms_position_error=float(np.sqrt(np.mean(p * p))),
                hold_rms_orientation_error=float(np.sqrt(np.mean(o * o))),
                hold_max_position_error=float(p.max()),
                hold_max_orientation_error=float(o.max()),
                hold_duration=float(held.sum() * step))


@dataclass
class MissionResult:
    """Logs and outcome of one mission (see ``summary()``)."""

    time: np.ndarray
    phase: np.ndarray
    camera_pose: np.ndarray          # (T, 7) X_WC [p, quaternion wxyz]
    position_error: np.ndarray       # (T,) true camera error to the goal [m]
    orientation_error: np.ndarray    # (T,) [rad]
    error_estimate: np.ndarray       # (T, 2) the supervisor's estimate
    state: np.ndarray                # (T, 25) UAM state
    base_command: np.ndarray         # (T, 4)
    arm_command: np.ndarray          # (T, 6)
    focal_length: np.ndarray         # (T,) α̂
    status: np.ndarray               # (T,) estimator status
    features: np.ndarray             # (T, 2N)
    visibility: np.ndarray           # (T, N)
    obstacle_distance: np.ndarray    # (T,) nearest obstacle to B [m]
    joint_limit_violation: np.ndarray  # (T,) [rad], ≥ 0
    mission_state: np.ndarray        # (T, len(MissionState.FIELDS))
    diagnostics: np.ndarray
    task_velocities: np.ndarray      # (T, 5, 10) per task, TASK_VELOCITY_SLOTS
    fault: np.ndarray
    focal_length_true: float
    criteria: object
    # (T,) collision events so far (uam_drake.plant.contact_monitor) and
    # the pairs that collided [(first time [s], geometry, geometry,
    # events)] over the whole run.
    collisions: np.ndarray = None
    collision_events: list = None
    # (T, k, 3) the station's obstacle_vectors (B to the k nearest, in B).
    obstacle_vectors: np.ndarray = None
    # (T, 3) wind velocity at the vehicle [m/s] (zeros: still air).
    wind_velocity: np.ndarray = None
    # (T, 8) the estimator's intrinsics [α̂, u0, v0, k1, k2, p1, p2, k3]
    # and their standard deviations (0 where held fixed).
    intrinsics: np.ndarray = None
    intrinsics_std: np.ndarray = None
    # The true camera's principal point [px] and distortion.
    principal_point_true: tuple = None
    distortion_true: tuple = None
    # (T, 3) the roll, pitch, yaw the controller half flew on (the
    # station's reading through the attitude gate) [rad].
    attitude: np.ndarray = None
    # (T, 3) the attitude gate's estimate of the gyro's bias [rad/s].
    gyro_bias: np.ndarray = None

    def summary(self) -> dict:
        from uam_drake.control.supervisor import (
            HOLD, PRECISION, SERVO, MissionState)
        final = MissionState.from_vector(self.mission_state[-1])
        servo = np.flatnonzero((self.phase == SERVO) | (self.phase == HOLD))
        servo_start = float(self.time[servo[0]]) if servo.size else None
        # The true camera error when the servo ended (convergence, abort or
        # the end of the log), before any precision hold.
        end = servo[-1] if servo.size else len(self.time) - 1
        position, orientation = (float(self.position_error[end]),
                                 float(self.orientation_error[end]))
        collisions = sum(n for *_, n in (self.collision_events or ()))
        # Success: converged with the true error under the thresholds, and
        # kept under them through the precision hold (settling included).
        precision = self.phase == PRECISION
        kept = (not precision.any() or (
            self.position_error[precision].max()
            < self.criteria.position_tolerance and
            self.orientation_error[precision].max()
            < self.criteria.orientation_tolerance))
        # A run cut off (duration) during the precision hold has not shown
        # the hold: the supervisor leaves PRECISION only when it has ended.
        hold_ended = final.phase != PRECISION
        success = bool(final.success and kept and hold_ended and
                       position < self.criteria.position_tolerance and
                       orientation < self.criteria.orientation_tolerance
                       and collisions == 0)
        hold = HoldMetrics(self.time, self.phase, self.position_error,
                           self.orientation_error, final.hold_start)
        # Mean wind speed at the vehicle during the servo and the hold.
        flying = (self.phase == SERVO) | (self.phase == HOLD) | precision
        wind = (np.zeros((len(self.time), 3)) if self.wind_velocity is None
                else np.asarray(self.wind_velocity, dtype=float))
        wind_speed_mean = (float(np.linalg.norm(wind[flying], axis=1).mean())
                           if flying.any() else 0.0)
        time_to_target = (final.time_to_target - servo_start
                          if final.success and servo_start is not None
                          else float("nan"))
        return dict(
            success=success, supervisor_success=bool(final.success),
            aborted=bool(final.aborted),
            time_to_target=float(time_to_target),
            servo_start_time=servo_start,
            mission_time=float(self.time[-1]),
            final_phase=int(final.phase),
            final_position_error=position,
            final_orientation_error=orientation,
            min_obstacle_distance=float(np.min(self.obstacle_distance)),
            max_joint_limit_violation=float(np.max(
                self.joint_limit_violation)),
            focal_length_estimate=float(self.focal_length[end]),
            focal_length_true=float(self.focal_length_true),
            **self._lens_summary(end),
            controller_faults=int(np.sum(self.fault > 0.5)),
            collisions=collisions,
            collision_events=[dict(time=t, a=a, b=b, events=n)
                              for t, a, b, n in
                              (self.collision_events or ())[:10]],
            hold_settle_time=(final.hold_start - final.time_to_target
                              if final.hold_start >= 0.0 else float("nan")),
            **hold, wind_speed_mean=wind_speed_mean)


    def _lens_summary(self, end: int) -> dict:
        """The estimator's intrinsics at the end of the precision hold (the
        servo's end, ``end``, without one): the longest the views flown
        have informed them. The principal point, the distortion, their
        standard deviations (0 where held fixed, ``servo.intrinsics``),
        α̂ then (``intrinsics_focal_length``; ``focal_length_estimate``
        stays the servo's), the time they were taken, and the true
        ones."""
        from uam_drake.control.supervisor import PRECISION

        if self.intrinsics is None:
            return {}
        held = np.flatnonzero(self.phase == PRECISION)
        if held.size:
            end = held[-1]
        summary = IntrinsicsSummary(self.intrinsics[end],
                                    self.intrinsics_std[end])
        summary["intrinsics_focal_length"] = summary.pop(
            "focal_length_estimate")
        return dict(
            **summary, intrinsics_time=float(self.time[end]),
            principal_point_true=[float(x) for x in
                                  self.principal_point_true],
            distortion_true=[float(x) for x in self.distortion_true])


def RunMission(scenario: Scenario, *, duration: float = None,
               progress: bool = False, meshcat=None, replay_path=None,
               stop_phase: int = None, recording=None) -> MissionResult:
    """Simulates the mission until it has landed (or ``duration``, default
    take-off + approach + the servo timeout + landing). With
    ``stop_phase`` (a phase of uam_drake.control.supervisor, e.g. LAND) it
    stops once the supervisor is in that phase instead (checked every
    simulated second, then 0.5 s more are logged); the samples before
    are the same as a whole run's. With ``recording`` (a
    :class:`uam_drake.mission.recording.MissionRecording`), the run is
    recorded as it goes: its frames tapped, the new samples handed to it
    after every simulated second; the caller closes it."""
    from pydrake.systems.analysis import Simulator
    from tqdm import tqdm

    from uam_drake.control.supervisor import LANDED

    if duration is not None and not 0.0 < duration < math.inf:
        raise ValueError(f"RunMission: duration must be a finite number of "
                         f"seconds > 0, got {duration}")
    if replay_path is not None and not Path(replay_path).parent.is_dir():
        raise FileNotFoundError(f"RunMission: no folder for the replay "
                                f"{replay_path}")
    if replay_path is not None and meshcat is None:
        from uam_drake.meshcat_server import StartMeshcat
        meshcat = StartMeshcat()
    built = MakeMissionDiagram(
        scenario, meshcat=meshcat,
        frame_sink=None if recording is None else recording.OnFrame)
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    if replay_path is not None:
        built.station.StartRecording()
    if recording is not None:
        recording.Start(built)
    if duration is None:
        duration = 30.0 + scenario.mission.servo_timeout + 20.0
    phase_port = built.half.supervisor.GetOutputPort("phase")
    supervisor_context = built.half.supervisor.GetMyContextFromRoot(context)
    if stop_phase is None:
        stop_phase = LANDED
    chunk = 1.0
    # The bar's total is the longest the mission may last; when it lands
    # sooner the total becomes the simulated time, so the bar ends full.
    with tqdm(total=duration, disable=not progress, unit="sim s",
              desc="mission", bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f}"
              " s [{elapsed}<{remaining}]") as bar:
        t = 0.0
        while t < duration - 1e-9:
            t_next = min(t + chunk, duration)
            simulator.AdvanceTo(t_next)
            bar.update(t_next - t)
            t = t_next
            if recording is not None:
                recording.Advance(built, context)
            if phase_port.Eval(supervisor_context)[0] == stop_phase:
                # Log a little of that phase, then stop.
                simulator.AdvanceTo(t + 0.5)
                bar.total = t + 0.5
                bar.update(0.5)
                break
    if replay_path is not None:
        built.station.WriteReplay(replay_path)
    if recording is not None:
        recording.Advance(built, context)
    time, logs = built.log.Read(context)
    rows = MissionRows(logs, scenario, built.station.parts)
    monitor = built.station.contact_monitor
    events = monitor.Events(monitor.GetMyContextFromRoot(context))
    return MissionResult(
        time=time, **rows,
        focal_length_true=scenario.camera.focal_length,
        criteria=scenario.success, collision_events=events,
        principal_point_true=tuple(scenario.camera.principal_point),
        distortion_true=tuple(scenario.camera.distortion))


def MissionRows(logs: dict, scenario: Scenario, parts) -> dict:
    """The :class:`MissionResult` time series of the mission diagram's raw
    log samples ``logs`` ({port name: (n, size)}, any n ≥ 0, e.g. the new
    ones of a recording): the true camera error to the goal, the arm's
    joint-limit violation (``parts``: the station's UamPlant), the
    nearest obstacle and the rest as logged."""
    from uam_drake.geometry import pose_error, vector_to_pose

    n = len(logs["phase"])
    X_WT = scenario.station.target_pose.ToRigidTransform()
    X_WCd = X_WT.multiply(
        scenario.servo.desired_camera_pose.ToRigidTransform())
    errors = np.array([pose_error(vector_to_pose(x), X_WCd)
                       for x in logs["camera_pose"]]).reshape(n, 2)
    q = logs["state"][:, 7:13]
    violation = np.maximum(np.maximum(q - parts.arm_upper,
                                      parts.arm_lower - q), 0.0).max(
        axis=1, initial=0.0)
    obstacles = logs["obstacles"].reshape(n, -1, 3)
    return dict(
        phase=logs["phase"][:, 0].round().astype(int),
        camera_pose=logs["camera_pose"], position_error=errors[:, 0],
        orientation_error=errors[:, 1], error_estimate=logs["error_estimate"],
        state=logs["state"], base_command=logs["command_base"],
        arm_command=logs["command_arm"],
        focal_length=logs["focal_length"][:, 0], status=logs["status"][:, 0],
        features=logs["features"], visibility=logs["visibility"],
        obstacle_distance=np.linalg.norm(obstacles, axis=2).min(axis=1),
        joint_limit_violation=violation, mission_state=logs["mission"],
        diagnostics=logs["diagnostics"],
        task_velocities=logs["task_velocities"].reshape(n, -1, 10),
        fault=logs["fault"][:, 0], collisions=logs["collisions"][:, 0],
        obstacle_vectors=obstacles,
        wind_velocity=logs.get("wind", np.zeros((n, 3))),
        intrinsics=logs["intrinsics"], intrinsics_std=logs["intrinsics_std"],
        attitude=logs["attitude"],
        gyro_bias=logs.get("gyro_bias", np.zeros((n, 3))))
