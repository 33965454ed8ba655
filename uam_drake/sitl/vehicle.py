"""The SITL vehicle: the simulated station behind a MAVLink endpoint with an
autopilot's personality (PX4 by default), its arm as an emulated Dynamixel
bus on a pseudo-terminal and its camera as an MJPEG stream, in real time,
so ``uam-drake deploy`` (and ground stations, MAVSDK, MAVROS, ``mavutil``)
connect to it as to a quadrotor with the arm and camera of the hardware.

Two parts: the MAVLink endpoint (:class:`MavlinkVehicle`, in
:mod:`uam_drake.sitl.mavlink_endpoint`, over a commander:
:class:`uam_drake.sitl.commander.Commander`) and, here, the Drake loop:

- :class:`SitlVehicle` — the station (``MakeUamStation``) in a Drake
  ``Simulator`` at real-time rate ``speedup`` (1: real time), advanced in
  steps of ``step`` [s];
  between steps the commander's command is fixed on
  ``base_velocity_command``, the Dynamixel goals on
  ``arm_velocity_command``, and the new state goes to the commander (NED,
  through :mod:`uam_drake.hardware.frames`), the servos and, at the camera
  rate, the MJPEG stream.

The clock: everything of the autopilot (the commander's timers and
failsafes, the endpoint's time_boot_ms / time_usec, stream intervals and
timeouts, the Dynamixel servos' watchdog and tick, the camera's frame
schedule) runs on the simulated time (``SitlVehicle.clock``, a
:class:`~uam_drake.hardware.mavlink_clock.SimClock`), which the simulator
advances at ``speedup`` × the wall clock — ArduPilot SITL's ``--speedup``
and PX4's lockstep with ``PX4_SIM_SPEED_FACTOR`` (docs/sitl_px4.md,
docs/sitl_ardupilot.md). A loop that falls behind its target slows every
timer with the physics; the endpoint answers SIM_SPEEDUP with the factor.

Frames: the local NED origin is where the vehicle starts, on the ground:
``X_WL`` = the initial base position (landed), identity rotation (L's x
north = W's x, y west = W's y; NED y east = −W y).
"""

import copy
import logging
import os
import threading
import time

import numpy as np

from uam_drake.hardware import dynamixel_table as dt
from uam_drake.hardware import frames
from uam_drake.hardware.mavlink_clock import CheckSpeedup, SimClock
from uam_drake.hardware.mavlink_transport import ParseConnection
from uam_drake.geometry import quaternion_to_rotation
from uam_drake.plant.attitude_loop_math import (
    GRAVITY, attitude_law, attitude_loop_gains)
from uam_drake.sitl import px4
# The endpoint's names, re-exported (they lived here).
from uam_drake.sitl.mavlink_endpoint import (  # noqa: F401
    DEFAULT_CONNECTION, DEFAULT_GCS_CONNECTION, EARTH_RADIUS, HOME_ALT_M,
    HOME_LAT_DEG, HOME_LON_DEG, MIN_INTERVAL, PX4_GCS_LOCAL_PORT,
    PX4_GCS_REMOTE_PORT, PX4_OFFBOARD_LOCAL_PORT, PX4_OFFBOARD_REMOTE_PORT,
    SITL_CONNECTION, STATUSTEXT_CHUNK, STREAM_IDS, UDP_MAX, MavlinkVehicle,
    VehicleSigning, _is_loopback, _lat_lon, _Link, _param_name,
    _quaternion_ned)
from uam_drake.sitl.commander import NO_ACK, Commander  # noqa: F401
from uam_drake.sitl.px4 import Px4Commander, VehicleState

_log = logging.getLogger(__name__)

# A mixer inverse that gives each rotor a quarter of the collective thrust
# and none of the torques (SitlVehicle.thrust).
COLLECTIVE_ONLY_MIXER = [[0.25, 0.0, 0.0, 0.0]] * 4


def MakeCommander(autopilot: str = "px4", params: dict = None,
                  now: float = None):
    """The commander of an autopilot personality ("px4", or "ardupilot":
    :class:`uam_drake.sitl.ardupilot.ArduCopterCommander`)."""
    now = time.monotonic() if now is None else now
    if autopilot == "px4":
        return Px4Commander(params, now=now)
    if autopilot == "ardupilot":
        try:
            from uam_drake.sitl import ardupilot
        except ImportError:
            raise ValueError("the ArduCopter personality (uam_drake.sitl."
                             "ardupilot) is not available yet") from None
        return ardupilot.ArduCopterCommander(params, now=now)
    raise ValueError(f"unknown autopilot '{autopilot}' (px4 or ardupilot)")


class SitlVehicle:
    """The simulated station flown through the SITL endpoints (see the
    module docstring).

    Args:
        scenario: the scenario; the station is built from it with
            ``station.start`` forced to "landed" (a SITL vehicle boots on
            the ground, disarmed). ``hardware.mavlink.target_system`` /
            ``target_component`` are the vehicle's MAVLink ids and
            ``hardware.arm_bus`` ids, zero ticks and directions its servos.
        mavlink: the offboard link's connection (``udpout:HOST:PORT``).
        gcs: the ground-station link's connection (None: no such link).
        camera_host, camera_port: the MJPEG server's address (0: free).
        step: simulation step between command/state exchanges [s].
        speedup: the simulated clock's rate against the wall clock (the
            Simulator's target real-time rate; see the module docstring).
        realtime_rate: the Simulator's target real-time rate (default:
            ``speedup``).
        params: parameter overrides for the commander.
        mavlink_bind_port, gcs_bind_port: the links' local ports (0: free).
        autopilot: the personality, "px4" (default) or "ardupilot".
        link_faults: a :class:`~uam_drake.hardware.mavlink_faults.
            LinkFaults` for every link, both ways (None: a clean link).
        signing_key_file: a MAVLink 2 signing key file (the rules of
            :func:`uam_drake.hardware.mavlink_signing.LoadSigningKey`):
            the links then sign and require signed messages (None: off).

    Attributes: ``station``, ``simulator``, ``commander``, ``mavlink``
    (MavlinkVehicle), ``arm_bus`` (DynamixelBusServer), ``camera``
    (MjpegServer), ``X_WL``, ``stats`` (sim_time, wall_time,
    realtime_factor, frames).
    """

    def __init__(self, scenario, mavlink: str = DEFAULT_CONNECTION, *,
                 camera_host: str = "127.0.0.1", camera_port: int = 0,
                 step: float = 0.005, realtime_rate: float = None,
                 params: dict = None, mavlink_bind_port: int = 0,
                 gcs: str = None, gcs_bind_port: int = 0,
                 autopilot: str = "px4", signing_key_file: str = None,
                 speedup: float = 1.0, link_faults=None):
        from pydrake.math import RigidTransform

        from uam_drake.hardware.mavlink_signing import LoadSigningKey

        # The key first: a refused key file stops before anything is built.
        self.signing_key_file = (None if not signing_key_file else
                                 os.path.abspath(os.path.expanduser(
                                     str(signing_key_file))))
        key = (None if self.signing_key_file is None
               else LoadSigningKey(self.signing_key_file, "--signing-key"))
        from pydrake.systems.analysis import Simulator

        from uam_drake.sitl.camera_stream import MjpegServer
        from uam_drake.sitl.dynamixel_server import DynamixelBusServer
        from uam_drake.assembly.station import MakeUamStation

        self.scenario = copy.deepcopy(scenario)
        self.scenario.station.start = "landed"
        self.step = float(step)
        self.speedup = CheckSpeedup(speedup)
        self.clock = SimClock(self.speedup, self.step)
        self.station = MakeUamStation(self.scenario)
        parts = self.station.parts
        self.X_WL = RigidTransform(parts.X_WB_initial.translation())
        self._m = len(parts.arm_joints)
        self._nq = 7 + self._m
        self._arm_max_velocity = self.scenario.station.arm_servo.max_velocity
        self.simulator = Simulator(self.station)
        self.simulator.set_target_realtime_rate(float(
            self.speedup if realtime_rate is None else realtime_rate))
        self._root = self.simulator.get_mutable_context()
        self._context = self.station.GetMyMutableContextFromRoot(self._root)
        self._ports = {name: self.station.GetOutputPort(name) for name in (
            "base_position", "base_attitude", "base_angular_velocity",
            "arm_position", "camera.rgb_image", "ground_truth.uam_state")}
        # The collective thrust command, for the land detectors: as a
        # fraction of the maximum collective thrust, with the velocity
        # loop's floor and the hover thrust (the estimate a converged hover
        # thrust estimator reports).
        loop = self.scenario.station.attitude_loop
        self._attitude = self.station.half.attitude
        self._gains = attitude_loop_gains(loop)
        self._max_thrust = 4.0 * loop.max_rotor_thrust
        self._thrust_floor = loop.min_thrust / self._max_thrust
        self._hover_thrust = (self.station.half.mass * GRAVITY
                              / self._max_thrust)
        self._base_command = self.station.GetInputPort("base_velocity_command")
        self._arm_command = self.station.GetInputPort("arm_velocity_command")
        self._camera_period = 1.0 / self.scenario.station.camera_rate
        self._next_frame = 0.0

        bus = self.scenario.hardware.arm_bus
        self.arm_bus = DynamixelBusServer(bus.ids, bus.zero_ticks,
                                          bus.directions, clock=self.clock)
        self.camera = None
        try:
            self.camera = MjpegServer(camera_host, camera_port)
            self.autopilot = autopilot
            self.commander = MakeCommander(autopilot, params,
                                           now=self.clock())
            m = self.scenario.hardware.mavlink
            signing = (None if key is None
                       else VehicleSigning(self.commander, key))
            self.mavlink = MavlinkVehicle(
                self.commander, mavlink, gcs_connection=gcs,
                system_id=m.target_system, component_id=m.target_component,
                bind_port=mavlink_bind_port, gcs_bind_port=gcs_bind_port,
                signing=signing, clock=self.clock, speedup=self.speedup,
                link_faults=link_faults)
        except BaseException:
            # A port in use, say: close what is open (the bus's
            # pseudo-terminal, the camera's socket) before passing it on.
            self.arm_bus.stop()
            if self.camera is not None:
                self.camera.stop()
            raise
        self.landings = []
        self._ports_collisions = (
            self.station.GetOutputPort("ground_truth.collisions")
            if self.station.contact_monitor is not None else None)
        self.stats = dict(sim_time=0.0, wall_time=0.0, realtime_factor=0.0,
                          frames=0, steps=0, landings=[],
                          landed_on_object=False)
        self._started = False
        self._initialized = False
        self._wall_start = None

    # -- lifecycle ------------------------------------------------------------
    def start(self):
        """Initializes the simulation, publishes the first state and starts
        the three servers."""
        if self._started:
            return self
        self.initialize()
        self.arm_bus.start()
        self.camera.start()
        self.mavlink.start()
        self._started = True
        self._wall_start = time.monotonic()
        self.simulator.ResetStatistics()
        return self

    def initialize(self):
        """Initializes the simulation and hands the first state to the
        commander, without starting the servers (a flight driven through
        :meth:`advance` and the commander alone, in simulated time)."""
        if self._initialized:
            return self
        self._base_command.FixValue(self._context, px4.DISARMED_COMMAND)
        self._arm_command.FixValue(self._context, np.zeros(self._m))
        self.simulator.Initialize()
        # The simulated clock runs from here (at most a step ahead of the
        # simulator until the loop advances it).
        self.clock.advance_to(self._root.get_time())
        # (no frame yet: the camera's first sample is taken in the first step)
        self._exchange(frame=False)
        self._initialized = True
        return self

    def stop(self):
        for server in (self.mavlink, self.camera, self.arm_bus):
            try:
                server.stop()
            except Exception:
                pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def endpoints(self) -> dict:
        """Where the deploy side connects: the ``hardware`` section of a
        scenario (a dict for ``yaml``) matching this SITL."""
        kind, (host, port) = ParseConnection(self.mavlink.connection,
                                             **SITL_CONNECTION)
        if kind == "udpout":
            connection = f"udpin:{host}:{port}"
        else:
            connection = f"udpout:{host}:{port}"
        return dict(
            mavlink=dict(
                connection=connection,
                target_system=self.mavlink.system_id,
                target_component=self.mavlink.component_id,
                autopilot=self.autopilot,
                local_frame=dict(
                    translation=[float(v) for v in self.X_WL.translation()],
                    rpy_deg=[0.0, 0.0, 0.0]),
                **({} if self.signing_key_file is None else dict(
                    signing=dict(key_file=self.signing_key_file)))),
            arm_bus=dict(device=self.arm_bus.device_path),
            camera=dict(source=self.camera.url),
            # The simulated clock's speed-up (deploy checks it against the
            # SIM_SPEEDUP the vehicle answers).
            speedup=self.speedup)

    # -- the loop -------------------------------------------------------------
    def advance(self):
        """One step: commands in, ``step`` of simulation, state out."""
        t = self._root.get_time() + self.step
        self.simulator.AdvanceTo(t)
        self.clock.advance_to(self._root.get_time())
        self._exchange()
        self.stats["steps"] += 1

    def run(self, duration: float = 0.0, stop_event: threading.Event = None,
            on_step=None):
        """Runs at ``speedup`` × real time until ``duration`` [s of
        simulated time] is over (0: forever) or ``stop_event`` is set."""
        self.start()
        start = self._root.get_time()
        while not (stop_event is not None and stop_event.is_set()):
            if duration > 0 and self._root.get_time() - start >= duration:
                break
            self.advance()
            # Hand the GIL over once a step: behind its pace (a speed-up
            # the machine does not sustain) the loop never sleeps, and the
            # endpoint's and the servos' threads would wait out Python's
            # switch interval (their streams thinned, the heartbeat late).
            time.sleep(0)
            if on_step is not None:
                on_step(self)
        return self.stats

    def _exchange(self, frame: bool = True):
        ctx = self._context
        now = self.clock()
        x = self._ports["ground_truth.uam_state"].Eval(ctx)
        nq, m = self._nq, self._m
        rpy = self._ports["base_attitude"].Eval(ctx)
        state = VehicleState(
            time=now,
            position=frames.world_to_ned_position(
                self._ports["base_position"].Eval(ctx), self.X_WL),
            velocity=frames.world_to_ned_velocity(x[nq + 3:nq + 6],
                                                  self.X_WL),
            attitude=frames.world_to_ned_attitude(rpy, self.X_WL),
            rates=frames.flu_to_frd(
                self._ports["base_angular_velocity"].Eval(ctx)),
            thrust=self.thrust(),
            thrust_floor=self._thrust_floor,
            hover_thrust=self._hover_thrust)
        was_landed = self.commander.landed
        command = self.commander.update(state, now)
        self._base_command.FixValue(ctx, command)
        if self.commander.landed and not was_landed:
            self._note_landing(now, x)
        q = self._ports["arm_position"].Eval(ctx)
        qdot = x[nq + 6:nq + 6 + m]
        self.arm_bus.set_present(q, qdot)
        self._arm_command.FixValue(ctx, self._arm_velocity(q))
        sim_time = self._root.get_time()
        if frame and sim_time >= self._next_frame - 1e-9:
            image = self._ports["camera.rgb_image"].Eval(ctx)
            self.camera.publish(image.data)
            self.stats["frames"] += 1
            self._next_frame += self._camera_period
            if self._next_frame < sim_time:
                self._next_frame = sim_time + self._camera_period
        wall = (0.0 if self._wall_start is None
                else time.monotonic() - self._wall_start)
        self.stats.update(sim_time=sim_time, wall_time=wall,
                          realtime_factor=(
                              self.simulator.get_actual_realtime_rate()
                              if self._wall_start is not None else 0.0))

    def _note_landing(self, now: float, x):
        """A landing the personality detected: on the ground, or on
        something (the rig, an obstacle: any contact of the UAM but its
        feet on the ground, from the station's contact monitor) — which
        the project counts as a failed mission; logged and kept in
        ``landings`` (and ``stats``)."""
        monitor = self.station.contact_monitor
        touching = 0
        names = []
        if monitor is not None:
            touching = int(self._ports_collisions.Eval(self._context)[1])
            names = sorted({f"{a}/{b}" for _, a, b, _ in monitor.Events(
                monitor.GetMyContextFromRoot(self._root))})
        height = float(x[6] - self.X_WL.translation()[2])   # p_WB z
        landing = dict(time=float(now), on_object=touching > 0,
                       height=height, contacts=names)
        self.landings.append(landing)
        self.stats["landings"] = list(self.landings)
        self.stats["landed_on_object"] = any(
            entry["on_object"] for entry in self.landings)
        if touching:
            _log.warning(
                "sitl: landing detected at %.2f s with the UAM touching "
                "something other than the ground (%s), %.3f m above its "
                "take-off height: landing on something fails the mission",
                now, ", ".join(names) or "?", height)
        else:
            _log.info("sitl: landing detected at %.2f s on the ground "
                      "(%.3f m above the take-off height)", now, height)

    def thrust(self) -> float:
        """The attitude loop's collective thrust command now (the thrust
        set-point the autopilots' land detectors read), a fraction of the
        maximum.

        Not the rotors' sum: the station's mixer clips each rotor at zero,
        so with the airframe tilted by a support (an arm on the rig) the
        rotors the attitude loop holds up raise the sum far above the
        command, where PX4's allocator without airmode would cut the
        torque instead. The command is the station's own law
        (:func:`~uam_drake.plant.attitude_loop_math.attitude_law`) on the
        state, the held command and the loop's integrals, through a mixer
        that spreads the collective alone."""
        x = self._ports["ground_truth.uam_state"].Eval(self._context)
        # (the AttitudeLoop's first state group: ∫e_v (3), ∫e_R (2), …)
        integrals = self._attitude.GetMyContextFromRoot(
            self._root).get_discrete_state(0).value()[:5]
        nq = self._nq
        f, _, _ = attitude_law(
            quaternion_to_rotation(x[:4]).tolist(), x[nq:nq + 3],
            x[nq + 3:nq + 6], self._base_command.Eval(self._context),
            integrals.tolist(), self.station.half.mass, np.eye(3).tolist(),
            COLLECTIVE_ONLY_MIXER, self._gains)
        return float(np.sum(f)) / self._max_thrust

    def _arm_velocity(self, q) -> np.ndarray:
        """``arm_velocity_command`` of the servos' goals: the goal velocity
        in velocity mode, a P law (5/s) to the goal position in position
        mode, zero with torque off (the emulated servos hold their pose
        instead of going limp)."""
        torque, mode, goal_velocity, goal_position = self.arm_bus.goals()
        command = np.zeros(self._m)
        velocity = torque & (mode == dt.OPERATING_MODE_VELOCITY)
        position = torque & (mode == dt.OPERATING_MODE_POSITION)
        command[velocity] = goal_velocity[velocity]
        command[position] = np.clip(
            5.0 * (goal_position[position] - np.asarray(q)[position]),
            -self._arm_max_velocity, self._arm_max_velocity)
        return command
