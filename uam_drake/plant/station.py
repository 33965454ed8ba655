"""The UAM station: the plant half of the diagram, with the port contract of
docs/design.md §2 shared by simulation and hardware.

The contract (ports, sizes, timing) is :mod:`uam_drake.contract`. The
simulated station also exports ground truth under the ``ground_truth.``
prefix (``ground_truth.uam_state``, ``ground_truth.camera_pose`` X_WC,
``ground_truth.camera_pose_vector`` [p_WC, quaternion wxyz] and
``ground_truth.collisions``, the collision count of
:mod:`uam_drake.plant.contact_monitor`), for the motion-capture feature
source and for logging.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import (
    ExternallyAppliedSpatialForceMultiplexer, Propeller, PropellerInfo)
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource
from pydrake.systems.sensors import ImageRgba8U

from uam_drake.contract import GROUND_TRUTH_PREFIX, ContractPorts
from uam_drake.leaf_system import LeafSystem
from uam_drake.meshcat_server import StartMeshcat
from uam_drake.plant.contact_monitor import AddContactMonitor
from uam_drake.plant.arm_servo import AddContinuousArmServo, ArmServo, JointPd
from uam_drake.plant.attitude_loop import AttitudeLoop, ContinuousAttitudeLoop
from uam_drake.plant.attitude_loop_math import attitude_loop_gains, mixer_matrix
from uam_drake.plant.rotors import Aerodynamics, ContinuousMotorLag
from uam_drake.plant.wind import AddWind
from uam_drake.sensors.camera import AddUamCamera
from uam_drake.sensors.measurement_model import MeasurementModel
from uam_drake.sensors.station_sensors import ObstacleSensor, StationSensors
from uam_drake.plant.uam_plant import (
    ROTOR_MOMENT_RATIO, ROTOR_SPIN, AddUamPlant, UamPlant)
from uam_drake.scenario import Scenario, ValidateScenario

# The bodies whose drag ``station.drag.arm_link_drag_area`` sets.
LINK_NAMES = ["arm_base"] + [f"arm_link_{i}" for i in range(1, 7)] + [
    "camera_link"]


class BodyPose(LeafSystem):
    """Selects one body's pose X_WB from the plant's ``body_poses``.

    Input ``body_poses`` (list of RigidTransform); outputs ``pose``
    (RigidTransform) and ``pose_vector`` (7: p_WB, quaternion wxyz, for
    loggers)."""

    def __init__(self, body_index):
        super().__init__()
        self._index = int(body_index)
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort(
            "pose", lambda: AbstractValue.Make(RigidTransform()), self._calc)
        self.DeclareVectorOutputPort("pose_vector", 7, self._calc_vector)

    def _calc(self, context, output):
        output.set_value(self._poses.Eval(context)[self._index])

    def _calc_vector(self, context, output):
        X = self._poses.Eval(context)[self._index]
        output.SetFromVector(np.concatenate(
            (X.translation(), X.rotation().ToQuaternion().wxyz())))


@dataclass
class PlantHalf:
    """Handles of :func:`AddPlantHalf`: the input ports
    ``base_velocity_command`` (4) and ``arm_velocity_command`` (m), the
    ``attitude`` loop and ``arm_servo`` systems (the continuous one's arm
    reference integrator as ``arm_reference``), the ``mass`` the attitude
    loop uses and the JointPd ``pd_gains`` (k_p, k_d)."""

    base_velocity_command: object
    arm_velocity_command: object
    attitude: object
    rotors: object
    wind_velocity: object
    arm_servo: object
    arm_reference: object
    mass: float
    pd_gains: tuple


def NeedsAerodynamics(config) -> bool:
    """Whether the station's air does more than carry the rotors' thrust
    (rotor drag, ground effect, airframe drag or wind): then
    :class:`Aerodynamics` is in the station."""
    r, d, w = config.rotors, config.drag, config.wind
    return (r.rotor_drag_coefficient > 0.0 or r.ground_effect
            or max(d.base_drag_area) > 0.0 or d.arm_link_drag_area > 0.0
            or any(v != 0.0 for v in w.mean_velocity)
            or w.turbulence != "none")


def AddRotors(builder, config, parts: UamPlant, attitude, wind, mass):
    """The rotors between the attitude loop's ``rotor_thrusts`` and the
    plant: Drake's Propeller (thrust along z_B, drag moment; the attitude
    loop's thrusts are the motors' when ``rotors.dynamics``, or, on the
    continuous plant, those of the :class:`ContinuousMotorLag` put
    between), and, on the discrete plant when :func:`NeedsAerodynamics`,
    the :class:`Aerodynamics` of the ``wind`` port's air (left out of the
    continuous model). Returns the system the Propeller reads (the loop
    or the lag)."""
    plant, uam = parts.plant, parts.uam
    base = plant.GetBodyByName("base_link", uam)
    thrusts = attitude.GetOutputPort("rotor_thrusts")
    r = config.rotors
    propellers = builder.AddSystem(Propeller([
        PropellerInfo(base.index(), X_BP, 1.0, spin * ROTOR_MOMENT_RATIO)
        for X_BP, spin in zip(parts.rotor_poses_B, ROTOR_SPIN)]))
    propellers.set_name("propellers")
    builder.Connect(plant.get_body_poses_output_port(),
                    propellers.get_body_poses_input_port())
    air = not parts.continuous and NeedsAerodynamics(config)
    forces = plant.get_applied_spatial_force_input_port()
    if air and config.drag.arm_link_drag_area > 0.0:
        # The Propeller's forces and the links' drag, in one list.
        both = builder.AddSystem(ExternallyAppliedSpatialForceMultiplexer(2))
        builder.Connect(both.get_output_port(), forces)
        forces = both.get_input_port(0)
    builder.Connect(propellers.get_spatial_forces_output_port(), forces)
    source = attitude
    if parts.continuous and r.dynamics:
        hover = np.sqrt(mass * 9.81 / 4.0 / r.motor_constant)
        source = builder.AddSystem(ContinuousMotorLag(
            r.motor_constant,
            0.5 * (r.time_constant_up + r.time_constant_down),
            np.full(4, hover)))
        builder.Connect(thrusts, source.GetInputPort(
            "rotor_thrust_commands"))
        thrusts = source.GetOutputPort("rotor_thrusts")
    builder.Connect(thrusts, propellers.get_command_input_port())
    if not air:
        return source
    air = builder.AddSystem(Aerodynamics(
        r, config.drag, num_arm_joints=len(parts.arm_joints),
        rotor_positions_B=[X.translation() for X in parts.rotor_poses_B],
        link_indices=[plant.GetBodyByName(name, uam).index()
                      for name in LINK_NAMES], period=config.wind.period))
    builder.Connect(plant.get_state_output_port(uam),
                    air.GetInputPort("uam_state"))
    builder.Connect(thrusts, air.GetInputPort("rotor_thrusts"))
    builder.Connect(wind, air.GetInputPort("wind_velocity"))
    builder.Connect(air.GetOutputPort("generalized_forces"),
                    plant.get_applied_generalized_force_input_port())
    if config.drag.arm_link_drag_area > 0.0:
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        air.GetInputPort("body_spatial_velocities"))
        builder.Connect(air.GetOutputPort("spatial_forces"),
                        both.get_input_port(1))
    return source


def AddPlantHalf(builder, config, parts: UamPlant, seed: int = 0
                 ) -> PlantHalf:
    """The station's actuation on ``parts`` (from :func:`AddUamPlant`):
    the propellers (Drake's Propeller, thrust along z_B, drag moment), the
    attitude loop and the arm servos with their joint PD. Discrete (the
    station's AttitudeLoop and ArmServo at their periods) or, for a
    ``parts.continuous`` plant, in continuous time
    (ContinuousAttitudeLoop, AddContinuousArmServo): the one builder of the
    simulated station and of the model the linearization differentiates."""
    plant, uam = parts.plant, parts.uam
    continuous = parts.continuous
    base = plant.GetBodyByName("base_link", uam)
    wind = AddWind(builder, config.wind, seed)
    # The continuous plant holds the UAM alone: its whole state.
    state = (plant.get_state_output_port() if continuous
             else plant.get_state_output_port(uam))

    context = plant.CreateDefaultContext()
    mass = plant.CalcTotalMass(context, [uam])
    inertia = base.default_rotational_inertia().CopyToFullMatrix3()
    positions = np.array([X.translation() for X in parts.rotor_poses_B])
    mixer = mixer_matrix(positions, ROTOR_SPIN, ROTOR_MOMENT_RATIO)
    m = len(parts.arm_joints)
    if continuous:
        attitude = builder.AddSystem(ContinuousAttitudeLoop(
            attitude_loop_gains(config.attitude_loop), mass, inertia,
            np.linalg.inv(mixer), parts.layout, np.zeros(5)))
        attitude_command = attitude.GetInputPort("base_velocity_command")
        builder.Connect(state, attitude.GetInputPort("uam_state"))
    else:
        X_WB = plant.EvalBodyPoseInWorld(context, base)
        p_BCm = X_WB.inverse().multiply(
            plant.CalcCenterOfMassPositionInWorld(context, [uam]))
        attitude = builder.AddSystem(AttitudeLoop(
            config.attitude_loop, mass=mass, inertia=inertia, mixer=mixer,
            num_arm_joints=m, p_BCm_initial=p_BCm, rotors=config.rotors))
        attitude_command = attitude.get_base_velocity_command_input_port()
        builder.Connect(state, attitude.get_uam_state_input_port())
    rotors = AddRotors(builder, config, parts, attitude, wind, mass)

    if continuous:
        arm_command, reference, desired = AddContinuousArmServo(
            builder, config.arm_servo, m)
        # Its reference starts at the arm's initial pose, as the discrete
        # servo's does (the linearization sets its own trim state).
        reference.set_default_integral_value(parts.initial_arm_position)
        servo = None
        lay = parts.layout
        size, q_start, v_start = lay.size, lay.q_a.start, lay.v_a.start
    else:
        servo = builder.AddSystem(ArmServo(
            config.arm_servo, lower=parts.arm_lower, upper=parts.arm_upper,
            initial=parts.initial_arm_position,
            period=config.arm_servo.period))
        arm_command = servo.get_arm_velocity_command_input_port()
        desired = servo.GetOutputPort("desired_state")
        reference = None
        size, q_start, v_start = (plant.num_multibody_states(uam), 7,
                                  7 + m + 6)
    effort = [plant.get_joint_actuator(i).effort_limit()
              for i in plant.GetJointActuatorIndices(uam)]
    pd = builder.AddSystem(JointPd(
        config.arm_servo.kp, config.arm_servo.kd, num_joints=m,
        state_size=size, position_start=q_start, velocity_start=v_start,
        effort_limits=effort))
    builder.Connect(desired, pd.GetInputPort("desired_state"))
    builder.Connect(state, pd.GetInputPort("model_state"))
    builder.Connect(pd.GetOutputPort("actuation"),
                    plant.get_actuation_input_port(uam))
    return PlantHalf(base_velocity_command=attitude_command,
                     arm_velocity_command=arm_command, attitude=attitude,
                     rotors=rotors, wind_velocity=wind,
                     arm_servo=servo, arm_reference=reference,
                     mass=float(mass),
                     pd_gains=(config.arm_servo.kp, config.arm_servo.kd))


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
                                  config.camera_latency)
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
        for name in ("base_attitude", "base_angular_velocity",
                     "base_position"):
            builder.ExportOutput(measured.GetOutputPort(name), name)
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


def MakeUamStation(scenario: Scenario, *, meshcat: Meshcat = None,
                   continuous: bool = False):
    """The simulated station of ``scenario`` (the hardware station with the
    same contract is :class:`uam_drake.hardware.station.HardwareStation`);
    ``continuous``: the continuous-time model of it (see UamStation).
    The scenario is validated first (ScenarioError naming the key), so one
    changed in Python is checked as a loaded file is."""
    ValidateScenario(scenario)
    return UamStation(scenario, meshcat, continuous=continuous)
