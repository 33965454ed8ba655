"""The simulated station built from a scenario: the plant half of
:mod:`uam_drake.plant.plant_half` on the UAM plant, the simulated sensors
of :mod:`uam_drake.sensors`, the camera, the contact monitor and the
visualizer, behind the port contract of docs/design.md §2 shared by
simulation and hardware.

The contract (ports, sizes, timing) is :mod:`uam_drake.contract`. The
simulated station also exports ground truth under the ``ground_truth.``
prefix (``ground_truth.uam_state``, ``ground_truth.camera_pose`` X_WC,
``ground_truth.camera_pose_vector`` [p_WC, quaternion wxyz] and
``ground_truth.collisions``, the collision count of
:mod:`uam_drake.plant.contact_monitor`), for the motion-capture feature
source and for logging.
"""

from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.math import RollPitchYaw
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource
from pydrake.systems.sensors import ImageRgba8U

from uam_drake.contract import GROUND_TRUTH_PREFIX, ContractPorts
from uam_drake.meshcat_server import StartMeshcat
from uam_drake.plant.contact_monitor import AddContactMonitor
from uam_drake.plant.plant_half import AddPlantHalf, BodyPose
from uam_drake.plant.uam_plant import AddUamPlant, UamPlant
from uam_drake.scenario import Scenario, ValidateScenario
from uam_drake.sensors.camera import AddUamCamera
from uam_drake.sensors.config import FaultOn
from uam_drake.sensors.faults import AttitudeSpikes, OdometryGap
from uam_drake.sensors.measurement_model import MeasurementModel
from uam_drake.sensors.station_sensors import ObstacleSensor, StationSensors


class UamStation(Diagram):
    """The simulated station (``MakeUamStation(scenario)``).

    Attributes: ``parts`` (UamPlant handles: plant, scene graph, model
    instances, joint limits, initial state), ``half`` (PlantHalf),
    ``contact_monitor`` (the ContactMonitor; None when continuous),
    ``meshcat`` and ``visualizer`` (None unless visualization is on).

    ``continuous``: the station on the continuous plant of
    :func:`AddUamPlant` with the continuous attitude loop and arm servos
    (:func:`AddPlantHalf`), the model the linearization differentiates, for
    simulating it through the contract: no camera image, no obstacle
    sensor (``obstacle_vectors`` is not exported), no contact monitor and no
    visualization;
    ``ground_truth.uam_state`` is then the plant's whole state in
    ``parts.layout``. Float only (its sensors are Python systems)."""

    def __init__(self, scenario: Scenario, meshcat: Meshcat = None, *,
                 continuous: bool = False):
        super().__init__()
        config = scenario.station
        builder = DiagramBuilder()
        parts: UamPlant = AddUamPlant(builder, config, continuous=continuous)
        plant, uam = parts.plant, parts.uam
        self.parts = parts
        self.set_name("uam_station")

        half = AddPlantHalf(builder, config, parts, scenario.seed)
        builder.ExportInput(half.base_velocity_command,
                            "base_velocity_command")
        builder.ExportInput(half.arm_velocity_command,
                            "arm_velocity_command")
        self.half = half
        m = len(parts.arm_joints)
        state = (plant.get_state_output_port() if continuous
                 else plant.get_state_output_port(uam))

        intrinsics = scenario.camera
        if continuous:
            pass
        elif config.render_camera:
            camera = AddUamCamera(builder, parts.scene_graph, plant, uam,
                                  intrinsics, config.camera_rate,
                                  config.camera_latency,
                                  renderer=config.renderer)
            builder.ExportOutput(camera.get_output_port(0),
                                 "camera.rgb_image")
            if config.camera_latency > 0.0:
                builder.ExportOutput(
                    camera.GetOutputPort("exposure_time"),
                    GROUND_TRUTH_PREFIX + "camera_exposure_time")
        else:
            blank = builder.AddSystem(ConstantValueSource(AbstractValue.Make(
                ImageRgba8U(intrinsics.width, intrinsics.height))))
            blank.set_name("camera_off")
            builder.ExportOutput(blank.get_output_port(), "camera.rgb_image")

        sensors = builder.AddSystem(StationSensors(m, parts.layout))
        builder.Connect(state, sensors.GetInputPort("uam_state"))
        measured = sensors
        if config.sensors.enabled and not continuous:
            X_WB = parts.X_WB_initial
            measured = builder.AddSystem(MeasurementModel(
                config.sensors, num_arm_joints=m, seed=scenario.seed,
                initial_position=X_WB.translation(),
                initial_rpy=RollPitchYaw(X_WB.rotation()).vector()))
            builder.Connect(state, measured.GetInputPort("uam_state"))
        ports = {name: measured.GetOutputPort(name)
                 for name in ("base_attitude", "base_angular_velocity",
                              "base_position")}
        if not continuous:
            ports.update(_AddSensorFaults(builder, scenario, ports,
                                          parts.X_WB_initial.translation()))
        for name, port in ports.items():
            builder.ExportOutput(port, name)
        builder.ExportOutput(sensors.GetOutputPort("arm_position"),
                             "arm_position")

        if not continuous:
            intervals = {
                geometry: config.obstacles[i].interval()
                for i, _, geometry in parts.scheduled_obstacles}
            obstacles = builder.AddSystem(ObstacleSensor(
                parts.obstacle_ids, config.num_obstacle_vectors,
                config.obstacle_range, m, intervals))
            builder.Connect(parts.scene_graph.get_query_output_port(),
                            obstacles.GetInputPort("query_object"))
            builder.Connect(plant.get_state_output_port(uam),
                            obstacles.GetInputPort("uam_state"))
            builder.ExportOutput(obstacles.GetOutputPort("obstacle_vectors"),
                                 "obstacle_vectors")
            self.contact_monitor = AddContactMonitor(builder, parts,
                                                     config.time_step)
            builder.ExportOutput(
                self.contact_monitor.GetOutputPort("collisions"),
                GROUND_TRUTH_PREFIX + "collisions")
        else:
            self.contact_monitor = None

        camera_pose = builder.AddSystem(BodyPose(
            plant.GetBodyByName("camera_link", uam).index()))
        builder.Connect(plant.get_body_poses_output_port(),
                        camera_pose.GetInputPort("body_poses"))
        builder.ExportOutput(camera_pose.GetOutputPort("pose"),
                             GROUND_TRUTH_PREFIX + "camera_pose")
        builder.ExportOutput(camera_pose.GetOutputPort("pose_vector"),
                             GROUND_TRUTH_PREFIX + "camera_pose_vector")
        builder.ExportOutput(state, GROUND_TRUTH_PREFIX + "uam_state")
        builder.ExportOutput(half.wind_velocity,
                             GROUND_TRUTH_PREFIX + "wind_velocity")

        self.meshcat = meshcat
        self.visualizer = None
        if meshcat is None and config.meshcat and not continuous:
            self.meshcat = StartMeshcat(live=True)
        if self.meshcat is not None and not continuous:
            self.visualizer = MeshcatVisualizer.AddToBuilder(
                builder, parts.scene_graph, self.meshcat,
                MeshcatVisualizerParams(publish_period=1.0 / 30.0))
        builder.BuildInto(self)

    def StartRecording(self):
        """Records the visualization for a standalone replay (needs Meshcat:
        ``station.meshcat: true`` or a ``meshcat`` argument)."""
        if self.visualizer is None:
            raise RuntimeError("the station has no Meshcat visualizer; set "
                               "station.meshcat: true")
        self.visualizer.StartRecording(False)

    def WriteReplay(self, path) -> str:
        """Stops the recording and writes the self-contained HTML replay."""
        self.visualizer.StopRecording()
        self.visualizer.PublishRecording()
        html = self.meshcat.StaticHtml()
        with open(path, "w") as f:
            f.write(html)
        return str(path)

    def contract_ports(self) -> dict:
        """{name: size or None (abstract)} of the contract ports exported."""
        return ContractPorts(self)


def _AddSensorFaults(builder, scenario: Scenario, ports: dict,
                     initial_position) -> dict:
    """The station's measurement faults of ``scenario.faults`` (the
    odometry gap, the attitude spikes) on ``ports`` ({name: output port});
    returns the faulted ports by name (none when the faults are off)."""
    faults = scenario.faults
    period = 1.0 / scenario.station.camera_rate
    faulted = {}
    if FaultOn(faults.odometry_gap):
        gap = builder.AddSystem(OdometryGap(
            faults.odometry_gap.start, faults.odometry_gap.duration,
            period=period, initial_position=initial_position))
        builder.Connect(ports["base_position"],
                        gap.GetInputPort("base_position"))
        faulted["base_position"] = gap.GetOutputPort("base_position")
    if FaultOn(faults.attitude_spikes):
        spikes = builder.AddSystem(AttitudeSpikes(
            faults.attitude_spikes, period=period, seed=scenario.seed))
        builder.Connect(ports["base_attitude"],
                        spikes.GetInputPort("base_attitude"))
        faulted["base_attitude"] = spikes.GetOutputPort("base_attitude")
    return faulted


def MakeUamStation(scenario: Scenario, *, meshcat: Meshcat = None,
                   continuous: bool = False):
    """The simulated station of ``scenario`` (the hardware station with the
    same contract is
    :class:`uam_drake.assembly.hardware_station.HardwareStation`);
    ``continuous``: the continuous-time model of it (see UamStation).
    The scenario is validated first (ScenarioError naming the key), so one
    changed in Python is checked as a loaded file is."""
    ValidateScenario(scenario)
    return UamStation(scenario, meshcat, continuous=continuous)
