"""The controller half (features → UIBVS estimator → task-priority
controller → mission supervisor, on the attitude through the attitude
gate) of a scenario, wired to a station's
contract ports: :func:`AddControllerHalf`, the one builder of it for
simulation and deployment alike.

Timing: the offsets within a camera period of :mod:`uam_drake.contract`.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from uam_drake.assembly.feature_sources import AddImageFeatureSource
from uam_drake.contract import (
    CONTROLLER_OFFSET, DETECTOR_OFFSET, ESTIMATOR_OFFSET, SUPERVISOR_OFFSET)
from uam_drake.control.attitude_gate import AttitudeGate
from uam_drake.control.estimator import MakeServoEstimator
from uam_drake.control.supervisor import MissionSupervisor
from uam_drake.control.task_priority import TaskPriorityController
from uam_drake.scenario import Scenario
from uam_drake.sensors.ground_truth import GroundTruthFeatures
from uam_drake.sensors.config import FeatureFaultsOn
from uam_drake.sensors.faults import FeatureFaults
from uam_drake.sensors.occlusion import FeatureOcclusion
from uam_drake.vision.camera_knowledge import ControllerCamera
from uam_drake.vision.marker_detector import ConnectLensToDetector
from uam_drake.vision.upnp import prepare_target


@dataclass
class ControllerHalf:
    """Handles of the controller half."""

    features: object
    estimator: object
    controller: object
    supervisor: object
    p_T: np.ndarray
    # The image feature source (its image port and timing), or None for
    # the ground-truth source.
    image_source: object = None
    attitude_gate: object = None


def CheckMissionPeriods(scenario: Scenario):
    """The controller half runs at one period, the station camera's
    (:meth:`Scenario.MissionPeriod`); its update offsets within a frame
    must fit in it. Raises ScenarioError naming ``station.camera_rate``."""
    from uam_drake.errors import ScenarioError
    period = scenario.MissionPeriod()
    if not SUPERVISOR_OFFSET < period:
        raise ScenarioError(
            f"'station.camera_rate': the controller half's update offsets "
            f"(up to {SUPERVISOR_OFFSET:g} s) must fit in the camera period, "
            f"got {period:g} s")
    latency = scenario.station.camera_latency
    if not latency + SUPERVISOR_OFFSET < period:
        raise ScenarioError(
            f"'station.camera_latency': the frame must be delivered and "
            f"processed ({latency:g} + {SUPERVISOR_OFFSET:g} s) within the "
            f"camera period, {period:g} s")


def _DetectionGroups(scenario: Scenario, n: int):
    """(n,) the detection of each feature point: the rig's marker (four
    corners each, :func:`uam_drake.vision.target.RigPoints`), else each
    point its own."""
    if scenario.target.kind == "rig" and (
            scenario.vision.feature_source != "planar_marker"):
        return np.arange(n) // 4
    return np.arange(n)


def _AddFeatureFaults(builder, scenario: Scenario, features, p_T, *,
                      offset: float):
    """The feature-path faults of ``scenario.faults`` after the system
    ``features`` (its three feature outputs), updating at ``offset`` [s]
    within the camera period; returns the FeatureFaults system."""
    from uam_drake.vision.target import RigMarkerIds
    marker_points = None
    if scenario.target.kind == "rig" and (
            scenario.vision.feature_source != "planar_marker"):
        marker_points = {marker: [4 * i + k for k in range(4)]
                         for i, marker in enumerate(RigMarkerIds())}
    camera = scenario.camera
    faults = builder.AddSystem(FeatureFaults(
        p_T, scenario.faults, marker_points=marker_points,
        width=camera.width, height=camera.height,
        period=scenario.MissionPeriod(), offset=offset, seed=scenario.seed))
    for name in ("features", "features_valid", "visibility"):
        builder.Connect(features.GetOutputPort(name),
                        faults.GetInputPort(name))
    return faults


def AddControllerHalf(builder, scenario: Scenario, station) -> ControllerHalf:
    """Adds the feature source, the estimator, the task-priority controller
    and the mission supervisor, and connects them to ``station``'s contract
    ports (the ground-truth source also reads
    ``ground_truth.camera_pose``). Every system runs at the camera period,
    1/``station.camera_rate`` (:func:`CheckMissionPeriods`)."""
    CheckMissionPeriods(scenario)
    period = scenario.MissionPeriod()
    servo = scenario.servo
    # The frame exposed at t_k arrives at t_k + latency: every update of
    # the controller half shifts by as much (docs/design.md §6).
    latency = scenario.station.camera_latency
    image_source = None
    if scenario.vision.feature_source == "ground_truth":
        p_T = scenario.target.Points(scenario.seed)
        features = builder.AddSystem(GroundTruthFeatures(
            p_T, scenario.camera, scenario.noise, period=period,
            seed=scenario.seed,
            X_WT=scenario.station.target_pose.ToRigidTransform()))
        builder.Connect(station.GetOutputPort("ground_truth.camera_pose"),
                        features.GetInputPort("camera_pose"))
    else:
        source = AddImageFeatureSource(
            builder, scenario, station.GetOutputPort("camera.rgb_image"),
            period=period, offset=latency + DETECTOR_OFFSET)
        features, p_T = source.system, source.p_T
        image_source = source
    source = features
    vision = scenario.vision
    if vision.occlusion_start >= 0.0 and vision.occlusion_duration > 0.0:
        # Fault injection (simulation only): the target hidden for a while.
        occlusion = builder.AddSystem(FeatureOcclusion(
            len(p_T), vision.occlusion_start, vision.occlusion_duration))
        for name in ("features", "features_valid", "visibility"):
            builder.Connect(features.GetOutputPort(name),
                            occlusion.GetInputPort(name))
        features = occlusion
    if FeatureFaultsOn(scenario.faults):
        features = _AddFeatureFaults(builder, scenario, features, p_T,
                                     offset=latency + 0.5 * (
                                         DETECTOR_OFFSET + ESTIMATOR_OFFSET))
    estimator = builder.AddSystem(MakeServoEstimator(
        p_T, ControllerCamera(scenario.camera, servo.intrinsics), servo,
        offset=latency + ESTIMATOR_OFFSET, period=period,
        prediction_time=latency + SUPERVISOR_OFFSET,
        point_groups=_DetectionGroups(scenario, len(p_T))))
    for name in ("features", "features_valid", "visibility"):
        builder.Connect(features.GetOutputPort(name),
                        estimator.GetInputPort(name))
    ConnectLensToDetector(builder, estimator, source)
    if servo.method == "classical":
        raise ValueError("the mission flies UIBVS; classical IBVS is for the "
                         "free-camera experiment")
    controller = builder.AddSystem(TaskPriorityController(
        scenario.controller,
        num_obstacle_vectors=scenario.station.num_obstacle_vectors,
        offset=latency + CONTROLLER_OFFSET, period=period))
    for name, port in (("camera_twist", "camera_twist"),
                       ("servo_error", "servo_error"),
                       ("control_points_C", "control_points_C"),
                       ("servo_status", "status")):
        builder.Connect(estimator.GetOutputPort(port),
                        controller.GetInputPort(name))
    # The attitude that controller and supervisor fly on: the station's,
    # with the readings the gyro cannot explain replaced (docs/faults.md);
    # and the body rate, the gyro less the bias the gate estimates.
    mission = scenario.mission
    gate = builder.AddSystem(AttitudeGate(
        tolerance=mission.attitude_tolerance,
        resync_frames=mission.attitude_resync_frames, period=period,
        offset=latency + ESTIMATOR_OFFSET,
        bias_time_constant=mission.gyro_bias_time_constant))
    for name in ("base_attitude", "base_angular_velocity"):
        builder.Connect(station.GetOutputPort(name), gate.GetInputPort(name))
        builder.Connect(gate.GetOutputPort(name),
                        controller.GetInputPort(name))
    for name in ("arm_position", "obstacle_vectors"):
        builder.Connect(station.GetOutputPort(name),
                        controller.GetInputPort(name))
    X_CdT = servo.desired_camera_pose.ToRigidTransform().inverse()
    c_T = prepare_target(p_T).control_points_T
    st = scenario.station
    parts = getattr(station, "parts", None)
    X_WB0 = parts.X_WB_initial if parts is not None else RigidTransform(
        RollPitchYaw(0, 0, np.deg2rad(st.initial_yaw_deg)),
        st.initial_base_position)
    # The arm's stowed pose: the one it takes off with (known with the
    # simulated station; the hardware's landing does not stow).
    stow = getattr(parts, "initial_arm_position", None)
    supervisor = builder.AddSystem(MissionSupervisor(
        scenario.mission, scenario.success,
        desired_control_points_C=X_CdT.multiply(c_T.T).T,
        initial_position=X_WB0.translation(),
        initial_yaw=RollPitchYaw(X_WB0.rotation()).yaw_angle(),
        period=period, offset=latency + SUPERVISOR_OFFSET,
        safety=(scenario.controller.safety if "I" in scenario.controller.tasks
                else None),
        num_obstacle_vectors=scenario.station.num_obstacle_vectors,
        stow_position=stow))
    if stow is not None:
        builder.Connect(station.GetOutputPort("arm_position"),
                        supervisor.GetInputPort("arm_position"))
    if "I" in scenario.controller.tasks:
        builder.Connect(station.GetOutputPort("obstacle_vectors"),
                        supervisor.GetInputPort("obstacle_vectors"))
    for source, output, sink, input_name in (
            (station, "base_position", supervisor, "base_position"),
            (gate, "base_attitude", supervisor, "base_attitude"),
            (estimator, "status", supervisor, "servo_status"),
            (estimator, "control_points_C", supervisor, "control_points_C"),
            (controller, "base_velocity_command", supervisor,
             "controller_base_command"),
            (controller, "arm_velocity_command", supervisor,
             "controller_arm_command"),
            (controller, "fault", supervisor, "controller_fault"),
            (supervisor, "base_velocity_command", station,
             "base_velocity_command"),
            (supervisor, "arm_velocity_command", station,
             "arm_velocity_command")):
        builder.Connect(source.GetOutputPort(output),
                        sink.GetInputPort(input_name))
    return ControllerHalf(features=features, estimator=estimator,
                          controller=controller, supervisor=supervisor,
                          p_T=p_T, image_source=image_source,
                          attitude_gate=gate)
