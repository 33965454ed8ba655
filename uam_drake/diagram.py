"""The whole diagram: the controller half (features → UIBVS estimator →
task-priority controller → mission supervisor) wired to a station.

``AddControllerHalf`` is the one function that builds the controller half,
for simulation and (later) deployment alike. ``MakeMissionDiagram`` adds
the simulated station and loggers; ``RunMission`` simulates it.

Timing: the camera samples at t_k; the detector, the estimator, the
controller and the supervisor update at t_k + 1, 2, 3, 4 ms, so a frame's
command reaches the station within the same camera period (a pipelined
chain rather than four stacked zero-order holds).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from uam_drake.control.estimator import MakeServoEstimator
from uam_drake.control.mission import MissionSupervisor
from uam_drake.control.task_priority import TaskPriorityController
from uam_drake.scenario import Scenario
from uam_drake.station import MakeUamStation
from uam_drake.vision.feature_sources import AddImageFeatureSource
from uam_drake.vision.ground_truth import GroundTruthFeatures
from uam_drake.vision.upnp import prepare_target

# Update offsets within a camera period [s].
DETECTOR_OFFSET = 0.001
ESTIMATOR_OFFSET = 0.002
CONTROLLER_OFFSET = 0.003
SUPERVISOR_OFFSET = 0.004


@dataclass
class ControllerHalf:
    """Handles of the controller half."""

    features: object
    estimator: object
    controller: object
    supervisor: object
    p_T: np.ndarray


def AddControllerHalf(builder, scenario: Scenario, station) -> ControllerHalf:
    """Adds the feature source, the estimator, the task-priority controller
    and the mission supervisor, and connects them to ``station``'s contract
    ports (the ground-truth source also reads
    ``ground_truth.camera_pose``)."""
    servo = scenario.servo
    if scenario.vision.feature_source == "ground_truth":
        p_T = scenario.target.Points(scenario.seed)
        features = builder.AddSystem(GroundTruthFeatures(
            p_T, scenario.camera, scenario.noise, period=servo.period,
            seed=scenario.seed,
            X_WT=scenario.station.target_pose.ToRigidTransform()))
        builder.Connect(station.GetOutputPort("ground_truth.camera_pose"),
                        features.GetInputPort("camera_pose"))
    else:
        source = AddImageFeatureSource(
            builder, scenario, station.GetOutputPort("camera.rgb_image"),
            offset=DETECTOR_OFFSET)
        features, p_T = source.system, source.p_T
    estimator = builder.AddSystem(MakeServoEstimator(
        p_T, scenario.camera.principal_point, servo, offset=ESTIMATOR_OFFSET))
    for name in ("features", "features_valid", "visibility"):
        builder.Connect(features.GetOutputPort(name),
                        estimator.GetInputPort(name))
    if servo.method == "classical":
        raise ValueError("the mission flies UIBVS; classical IBVS is for the "
                         "free-camera experiment")
    controller = builder.AddSystem(TaskPriorityController(
        scenario.controller,
        num_obstacle_vectors=scenario.station.num_obstacle_vectors,
        offset=CONTROLLER_OFFSET))
    for name, port in (("camera_twist", "camera_twist"),
                       ("servo_error", "servo_error"),
                       ("control_points_C", "control_points_C"),
                       ("servo_status", "status")):
        builder.Connect(estimator.GetOutputPort(port),
                        controller.GetInputPort(name))
    for name in ("base_attitude", "base_angular_velocity", "arm_position",
                 "obstacle_vectors"):
        builder.Connect(station.GetOutputPort(name),
                        controller.GetInputPort(name))
    X_CdT = servo.desired_camera_pose.ToRigidTransform().inverse()
    c_T = prepare_target(p_T).control_points_T
    st = scenario.station
    parts = getattr(station, "parts", None)
    X_WB0 = parts.X_WB_initial if parts is not None else RigidTransform(
        RollPitchYaw(0, 0, np.deg2rad(st.initial_yaw_deg)),
        st.initial_base_position)
    supervisor = builder.AddSystem(MissionSupervisor(
        scenario.mission, scenario.success,
        desired_control_points_C=X_CdT.multiply(c_T.T).T,
        initial_position=X_WB0.translation(),
        initial_yaw=RollPitchYaw(X_WB0.rotation()).yaw_angle(),
        offset=SUPERVISOR_OFFSET))
    for name in ("base_position", "base_attitude"):
        builder.Connect(station.GetOutputPort(name),
                        supervisor.GetInputPort(name))
    builder.Connect(estimator.GetOutputPort("status"),
                    supervisor.GetInputPort("servo_status"))
    builder.Connect(estimator.GetOutputPort("control_points_C"),
                    supervisor.GetInputPort("control_points_C"))
    builder.Connect(controller.GetOutputPort("base_velocity_command"),
                    supervisor.GetInputPort("controller_base_command"))
    builder.Connect(controller.GetOutputPort("arm_velocity_command"),
                    supervisor.GetInputPort("controller_arm_command"))
    builder.Connect(controller.GetOutputPort("fault"),
                    supervisor.GetInputPort("controller_fault"))
    builder.Connect(supervisor.GetOutputPort("base_velocity_command"),
                    station.GetInputPort("base_velocity_command"))
    builder.Connect(supervisor.GetOutputPort("arm_velocity_command"),
                    station.GetInputPort("arm_velocity_command"))
    return ControllerHalf(features=features, estimator=estimator,
                          controller=controller, supervisor=supervisor,
                          p_T=p_T)


@dataclass
class MissionDiagram:
    diagram: object
    station: object
    half: ControllerHalf
    loggers: dict


def MakeMissionDiagram(scenario: Scenario, *, meshcat=None) -> MissionDiagram:
    """The simulated station and the controller half, with loggers."""
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeUamStation(scenario, meshcat=meshcat))
    half = AddControllerHalf(builder, scenario, station)
    period = scenario.servo.period
    loggers = {}
    for name, port in (
            ("state", station.GetOutputPort("ground_truth.uam_state")),
            ("camera_pose",
             station.GetOutputPort("ground_truth.camera_pose_vector")),
            ("obstacles", station.GetOutputPort("obstacle_vectors")),
            ("phase", half.supervisor.GetOutputPort("phase")),
            ("mission", half.supervisor.GetOutputPort("mission_state")),
            ("error_estimate",
             half.supervisor.GetOutputPort("camera_error_estimate")),
            ("command_base",
             half.supervisor.GetOutputPort("base_velocity_command")),
            ("command_arm",
             half.supervisor.GetOutputPort("arm_velocity_command")),
            ("focal_length", half.estimator.GetOutputPort("focal_length")),
            ("status", half.estimator.GetOutputPort("status")),
            ("features", half.features.GetOutputPort("features")),
            ("visibility", half.features.GetOutputPort("visibility")),
            ("diagnostics", half.controller.GetOutputPort("diagnostics")),
            ("fault", half.controller.GetOutputPort("fault"))):
        loggers[name] = LogVectorOutput(port, builder, period)
    diagram = builder.Build()
    diagram.set_name("uam_mission")
    return MissionDiagram(diagram=diagram, station=station, half=half,
                          loggers=loggers)
