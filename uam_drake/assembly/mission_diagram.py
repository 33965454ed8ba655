"""The mission diagram: the simulated station of a scenario and its
controller half, with their signals logged at the mission period.
"""

from dataclasses import dataclass

from pydrake.systems.framework import DiagramBuilder

from uam_drake.assembly.controller_half import AddControllerHalf, ControllerHalf
from uam_drake.assembly.feature_sources import AddFrameTap
from uam_drake.assembly.station import MakeUamStation
from uam_drake.scenario import Scenario
from uam_drake.signal_log import SignalLog

#: The station's output of the wind velocity at the vehicle (m/s, in W), when
#: it models wind; without it the air is still.
WIND_PORT = "ground_truth.wind_velocity"


@dataclass
class MissionDiagram:
    diagram: object
    station: object
    half: ControllerHalf
    log: SignalLog


def MakeMissionDiagram(scenario: Scenario, *, meshcat=None,
                       frame_sink=None) -> MissionDiagram:
    """The simulated station and the controller half, with their signals
    logged at the mission period (one :class:`SignalLog`); with
    ``frame_sink`` and an image feature source, a :func:`AddFrameTap`
    hands it every frame the source reads."""
    if (scenario.vision.feature_source != "ground_truth"
            and not scenario.station.render_camera):
        from uam_drake.errors import ScenarioError
        raise ScenarioError(
            f"'station.render_camera': the '{scenario.vision.feature_source}'"
            " feature source reads the station camera's image; set it true"
            " (or use the ground_truth source)")
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeUamStation(scenario, meshcat=meshcat))
    half = AddControllerHalf(builder, scenario, station)
    if frame_sink is not None:
        AddFrameTap(builder, half.image_source, frame_sink)
    period = scenario.MissionPeriod()
    ports = {
        "state": station.GetOutputPort("ground_truth.uam_state"),
        "camera_pose": station.GetOutputPort(
            "ground_truth.camera_pose_vector"),
        "obstacles": station.GetOutputPort("obstacle_vectors"),
        "phase": half.supervisor.GetOutputPort("phase"),
        "mission": half.supervisor.GetOutputPort("mission_state"),
        "error_estimate": half.supervisor.GetOutputPort(
            "camera_error_estimate"),
        "command_base": half.supervisor.GetOutputPort(
            "base_velocity_command"),
        "command_arm": half.supervisor.GetOutputPort(
            "arm_velocity_command"),
        "focal_length": half.estimator.GetOutputPort("focal_length"),
        "intrinsics": half.estimator.GetOutputPort("intrinsics"),
        "intrinsics_std": half.estimator.GetOutputPort("intrinsics_std"),
        "status": half.estimator.GetOutputPort("status"),
        "features": half.features.GetOutputPort("features"),
        "visibility": half.features.GetOutputPort("visibility"),
        "diagnostics": half.controller.GetOutputPort("diagnostics"),
        "task_velocities": half.controller.GetOutputPort("task_velocities"),
        "fault": half.controller.GetOutputPort("fault"),
        "collisions": station.GetOutputPort("ground_truth.collisions"),
        "attitude": half.attitude_gate.GetOutputPort("base_attitude"),
        "gyro_bias": half.attitude_gate.GetOutputPort("gyro_bias")}
    if station.HasOutputPort(WIND_PORT):
        ports["wind"] = station.GetOutputPort(WIND_PORT)
    log = SignalLog(builder, ports, period)
    diagram = builder.Build()
    diagram.set_name("uam_mission")
    return MissionDiagram(diagram=diagram, station=station, half=half,
                          log=log)

