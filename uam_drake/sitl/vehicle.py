"""The SITL vehicle: the simulated station behind a PX4-like MAVLink
endpoint, its arm as an emulated Dynamixel bus on a pseudo-terminal and its
camera as an MJPEG stream, in real time, so ``uam-drake deploy`` (and
ground stations, MAVSDK, MAVROS, ``mavutil``) connect to it as to a PX4
quadrotor with the arm and camera of the hardware.

Two classes:

- :class:`MavlinkVehicle` — the MAVLink 2 endpoint on a UDP socket of its
  own, in a thread, over a :class:`uam_drake.sitl.px4.Px4Commander` (the
  flight-mode logic). It sends, as PX4 does, ``HEARTBEAT`` (1 Hz,
  ``MAV_TYPE_QUADROTOR``, ``MAV_AUTOPILOT_PX4``, the PX4 custom mode,
  SAFETY_ARMED in ``base_mode`` when armed), ``SYS_STATUS`` (1 Hz),
  ``EXTENDED_SYS_STATE`` (2 Hz, the landed state), ``ATTITUDE`` (50 Hz),
  ``LOCAL_POSITION_NED`` (30 Hz) and ``GLOBAL_POSITION_INT`` (5 Hz, around
  PX4 SITL's default home 47.397742° N, 8.545594° E, 488 m), each rate
  changeable with ``MAV_CMD_SET_MESSAGE_INTERVAL`` (``ATTITUDE_QUATERNION``
  and ``HOME_POSITION`` too, off by default), and ``STATUSTEXT`` for mode
  changes and refusals. Beyond PX4, a mode, arming or system-status change
  sends a HEARTBEAT at once (clients see a failsafe without waiting up to
  a second). It answers ``COMMAND_LONG`` and ``COMMAND_INT``
  (arm/disarm 400, set mode 176, take-off 22, land 21, RTL 20, loiter 17,
  set/get message interval 511/510, request message 512, autopilot
  capabilities 520; anything else ``MAV_RESULT_UNSUPPORTED``) with
  ``COMMAND_ACK``, ``SET_MODE``, ``SET_POSITION_TARGET_LOCAL_NED``,
  ``TIMESYNC`` and the parameter protocol over the commander's PX4
  parameters (``COM_OF_LOSS_T``, ``COM_DISARM_LAND``, …; ``PARAM_SET``
  changes them). Messages for another system or component are ignored.

  Addressing, as PX4 SITL: ``udpout:HOST:PORT`` sends to HOST:PORT from a
  socket of its own (bound to a free port unless ``bind_port`` is given)
  until someone talks to it; from then on replies go to the address of
  the last datagram that held a valid MAVLink message. ``udpin:HOST:PORT``
  listens at HOST:PORT and sends nothing until someone talks.

  Robustness: every datagram is parsed on its own (the parser is reset, so
  a truncated message cannot swallow the next datagram); whatever the
  codec raises is caught and counted in ``stats["bad"]``; only messages
  with a valid CRC reach the commander, so garbage cannot change the mode.

- :class:`SitlVehicle` — the station (``MakeUamStation``) in a Drake
  ``Simulator`` at real-time rate 1, advanced in steps of ``step`` [s];
  between steps the commander's command is fixed on
  ``base_velocity_command``, the Dynamixel goals on
  ``arm_velocity_command``, and the new state goes to the commander (NED,
  through :mod:`uam_drake.hardware.frames`), the servos and, at the camera
  rate, the MJPEG stream.

Frames: the local NED origin is where the vehicle starts, on the ground:
``X_WL`` = the initial base position (landed), identity rotation (L's x
north = W's x, y west = W's y; NED y east = −W y).
"""

import copy
import math
import select
import socket
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware import dynamixel_table as dt
from uam_drake.hardware import frames
from uam_drake.sitl import px4
from uam_drake.sitl.px4 import Px4Commander, VehicleState

DEFAULT_CONNECTION = "udpout:127.0.0.1:14540"
# PX4 SITL's default home (Zurich) for GLOBAL_POSITION_INT.
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
EARTH_RADIUS = 6371000.0
UDP_MAX = 65535
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255  # 1.14.0 official
PARAM_TYPE_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

# Streams: message id → (name, default interval [s] or None for off).
DEFAULT_STREAMS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: ("HEARTBEAT", 1.0),
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: ("SYS_STATUS", 1.0),
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: ("EXTENDED_SYS_STATE", 0.5),
    mavlink.MAVLINK_MSG_ID_ATTITUDE: ("ATTITUDE", 1.0 / 50.0),
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: ("ATTITUDE_QUATERNION", None),
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: ("LOCAL_POSITION_NED",
                                                1.0 / 30.0),
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: ("GLOBAL_POSITION_INT", 0.2),
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: ("HOME_POSITION", None),
}
MIN_INTERVAL = 0.001  # fastest stream [s]


def ParseConnection(connection: str) -> tuple:
    """(kind "udpout" | "udpin", (host, port)) of a SITL connection
    string."""
    for prefix, kind in (("udpout:", "udpout"), ("udpin:", "udpin"),
                         ("udp:", "udpin")):
        if connection.startswith(prefix):
            host, _, port = connection[len(prefix):].rpartition(":")
            try:
                return kind, (host or "127.0.0.1", int(port))
            except ValueError:
                break
    raise ValueError(f"unsupported SITL connection '{connection}' (use "
                     "udpout:HOST:PORT or udpin:HOST:PORT)")


def _is_loopback(host: str) -> bool:
    return host.startswith("127.") or host == "localhost"


class MavlinkVehicle:
    """The PX4-like MAVLink endpoint (see the module docstring).

    Args:
        commander: the flight logic; its ``state`` feeds the telemetry.
        connection: ``udpout:HOST:PORT`` or ``udpin:HOST:PORT``.
        system_id, component_id: our MAVLink ids (PX4: 1, 1).
        bind_port: the local port of ``udpout`` (0: a free one).
        clock: the commander's clock (``time.monotonic``).

    Attributes: ``local_address`` (host, port) of our socket, ``peer``
    (where replies go, or None), ``stats`` (datagrams, messages, bad,
    commands, setpoints, sent: {name: count}).
    """

    def __init__(self, commander: Px4Commander,
                 connection: str = DEFAULT_CONNECTION, *,
                 system_id: int = 1, component_id: int = 1,
                 bind_port: int = 0, clock=time.monotonic):
        self.commander = commander
        self.system_id, self.component_id = int(system_id), int(component_id)
        self._clock = clock
        self._t0 = clock()
        kind, address = ParseConnection(connection)
        self.connection = connection
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        if kind == "udpout":
            host = "127.0.0.1" if _is_loopback(address[0]) else "0.0.0.0"
            self._sock.bind((host, int(bind_port)))
            self.peer = (socket.gethostbyname(address[0]), address[1])
        else:
            self._sock.bind(address)
            self.peer = None
        self._sock.setblocking(False)
        self.local_address = self._sock.getsockname()
        self._encoder = mavlink.MAVLink(None, self.system_id,
                                        self.component_id)
        self._parser = mavlink.MAVLink(None, 0, 0)
        self._parser.robust_parsing = True
        now = clock()
        self._streams = {i: [name, default, default, now]
                         for i, (name, default) in DEFAULT_STREAMS.items()}
        self._peer_heartbeat = None
        self._heartbeat_key = None
        self._lock = threading.Lock()
        self._running = threading.Event()
        self._thread = None
        self.stats = dict(datagrams=0, messages=0, bad=0, commands=0,
                          setpoints=0, sent={})
        self.errors = []

    # -- lifecycle ------------------------------------------------------------
    def start(self):
        if self._thread is None:
            self._running.set()
            self._thread = threading.Thread(target=self._loop, daemon=True,
                                            name="mavlink-vehicle")
            self._thread.start()
        return self

    def stop(self):
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._sock.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def is_alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def peer_heartbeat_age(self) -> float:
        """Seconds since the last HEARTBEAT from a peer (inf: never)."""
        t = self._peer_heartbeat
        return math.inf if t is None else self._clock() - t

    def message_interval(self, message_id: int):
        """The stream interval [s] of a message id, None when off."""
        with self._lock:
            entry = self._streams.get(int(message_id))
            return None if entry is None else entry[2]

    # -- the thread -----------------------------------------------------------
    def _loop(self):
        while self._running.is_set():
            try:
                self._iterate()
            except Exception as e:  # keep the link alive whatever happens
                self.errors.append(repr(e))
                del self.errors[:-20]
                time.sleep(0.001)

    def _iterate(self):
        now = self._clock()
        with self._lock:
            due = min((e[3] for e in self._streams.values()
                       if e[2] is not None), default=now + 0.05)
        timeout = min(max(due - now, 0.0), 0.02)
        ready, _, _ = select.select([self._sock], [], [], timeout)
        if ready:
            for _ in range(256):
                try:
                    data, sender = self._sock.recvfrom(UDP_MAX)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. an ICMP error queued on the socket
                    break
                self._datagram(data, sender)
        c = self.commander
        key = (c.base_mode, c.custom_mode, c.system_status)
        if key != self._heartbeat_key:
            self._heartbeat_key = key
            self._send_stream(mavlink.MAVLINK_MSG_ID_HEARTBEAT)
        for severity, text in self.commander.pop_messages():
            self._send(self._encoder.statustext_encode(
                severity, text.encode()[:50]))
        now = self._clock()
        with self._lock:
            send_now = []
            for message_id, entry in self._streams.items():
                interval, next_time = entry[2], entry[3]
                if interval is None or now < next_time:
                    continue
                entry[3] = next_time + interval
                if entry[3] < now:
                    entry[3] = now + interval
                send_now.append(message_id)
        for message_id in send_now:
            self._send_stream(message_id)

    def _datagram(self, data: bytes, sender):
        self.stats["datagrams"] += 1
        p = self._parser
        p.buf, p.buf_index = bytearray(), 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        try:
            messages = p.parse_buffer(data) or []
        except Exception:
            self.stats["bad"] += 1
            return
        for m in messages:
            try:
                kind = m.get_type()
                if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
                    self.stats["bad"] += 1
                    continue
                if (m.get_srcSystem() == self.system_id
                        and m.get_srcComponent() == self.component_id):
                    continue  # our own echo
                self.stats["messages"] += 1
                self.peer = sender
                self._handle(m, kind)
            except Exception as e:
                self.stats["bad"] += 1
                self.errors.append(repr(e))
                del self.errors[:-20]

    def _for_us(self, m) -> bool:
        system = getattr(m, "target_system", 0)
        component = getattr(m, "target_component", 0)
        return (system in (0, self.system_id)
                and component in (0, self.component_id))

    def _handle(self, m, kind: str):
        now = self._clock()
        src = (m.get_srcSystem(), m.get_srcComponent())
        if kind == "HEARTBEAT":
            self._peer_heartbeat = now
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_us(m):
                used = self.commander.handle_setpoint(
                    now, int(m.coordinate_frame), int(m.type_mask),
                    (m.x, m.y, m.z), (m.vx, m.vy, m.vz), m.yaw, m.yaw_rate)
                self.stats["setpoints"] += int(used)
        elif kind == "COMMAND_LONG":
            if self._for_us(m):
                params = (m.param1, m.param2, m.param3, m.param4, m.param5,
                          m.param6, m.param7)
                self._command(now, int(m.command), params, src)
        elif kind == "COMMAND_INT":
            if self._for_us(m):
                params = (m.param1, m.param2, m.param3, m.param4, m.x, m.y,
                          m.z)
                self._command(now, int(m.command), params, src)
        elif kind == "SET_MODE":
            if int(m.target_system) in (0, self.system_id):
                main, sub = px4.decode_px4_custom_mode(m.custom_mode)
                result = self.commander.set_mode(now, int(m.base_mode),
                                                 main, sub)
                self._ack(mavlink.MAV_CMD_DO_SET_MODE, result, src)
        elif kind == "TIMESYNC":
            if int(m.tc1) == 0:
                self._send(self._encoder.timesync_encode(
                    int((now - self._t0) * 1e9) + 1, int(m.ts1)))
        elif kind == "PARAM_REQUEST_LIST":
            if self._for_us(m):
                for index in range(len(self.commander.params)):
                    self._send_param(index)
        elif kind == "PARAM_REQUEST_READ":
            if self._for_us(m):
                names = list(self.commander.params)
                name = _param_name(m.param_id)
                index = int(m.param_index)
                if index < 0 and name in names:
                    index = names.index(name)
                if 0 <= index < len(names):
                    self._send_param(index)
        elif kind == "PARAM_SET":
            if self._for_us(m):
                name = _param_name(m.param_id)
                names = list(self.commander.params)
                value = float(m.param_value)
                if name in names and math.isfinite(value) and value >= 0:
                    self.commander.params[name] = float(
                        np.float32(value))
                if name in names:
                    self._send_param(names.index(name))

    def _command(self, now, command: int, params, src):
        self.stats["commands"] += 1
        try:
            if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                result = self._set_interval(params[0], params[1])
            elif command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
                result = self._get_interval(params[0])
            elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
                result = self._request_message(params[0])
            elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                result = self._request_message(
                    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            else:
                result = self.commander.handle_command(now, command, params)
                if result is None:
                    result = mavlink.MAV_RESULT_UNSUPPORTED
        except (ValueError, OverflowError, TypeError):
            result = mavlink.MAV_RESULT_DENIED
        self._ack(command, result, src)

    def _set_interval(self, message_id, interval_us) -> int:
        if not (math.isfinite(message_id) and math.isfinite(interval_us)):
            return mavlink.MAV_RESULT_DENIED
        with self._lock:
            entry = self._streams.get(int(message_id))
            if entry is None:
                return mavlink.MAV_RESULT_DENIED
            if interval_us == 0:
                entry[2] = entry[1]
            elif interval_us < 0:
                entry[2] = None
            else:
                entry[2] = max(interval_us * 1e-6, MIN_INTERVAL)
            entry[3] = self._clock()
        return mavlink.MAV_RESULT_ACCEPTED

    def _get_interval(self, message_id) -> int:
        if not math.isfinite(message_id):
            return mavlink.MAV_RESULT_DENIED
        with self._lock:
            entry = self._streams.get(int(message_id))
        if entry is None:
            interval_us = 0
        else:
            interval_us = -1 if entry[2] is None else int(entry[2] * 1e6)
        self._send(self._encoder.message_interval_encode(int(message_id),
                                                         interval_us))
        return mavlink.MAV_RESULT_ACCEPTED

    def _request_message(self, message_id) -> int:
        if not math.isfinite(message_id):
            return mavlink.MAV_RESULT_DENIED
        message_id = int(message_id)
        if message_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send(self._autopilot_version())
            return mavlink.MAV_RESULT_ACCEPTED
        if message_id in self._streams:
            self._send_stream(message_id)
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_DENIED

    # -- sending --------------------------------------------------------------
    def _send(self, message):
        peer = self.peer
        if peer is None:
            return
        try:
            data = message.pack(self._encoder)
            self._encoder.seq = (self._encoder.seq + 1) % 256
            self._sock.sendto(data, peer)
        except OSError:
            return
        sent = self.stats["sent"]
        name = message.get_type()
        sent[name] = sent.get(name, 0) + 1

    def _ack(self, command, result, src):
        self._send(self._encoder.command_ack_encode(
            int(command), int(result), 0, 0, int(src[0]), int(src[1])))

    def _send_param(self, index: int):
        names = list(self.commander.params)
        name = names[index]
        self._send(self._encoder.param_value_encode(
            name.encode(), float(self.commander.params[name]),
            PARAM_TYPE_REAL32, len(names), index))

    def _time_boot_ms(self, t=None) -> int:
        t = self._clock() if t is None else t
        return int(max(t - self._t0, 0.0) * 1e3) & 0xFFFFFFFF

    def _send_stream(self, message_id: int):
        c = self.commander
        s = c.state
        e = self._encoder
        ms = self._time_boot_ms(s.time)
        if message_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            message = e.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                c.base_mode, c.custom_mode, c.system_status, 3)
        elif message_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
                       | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | mavlink.MAV_SYS_STATUS_SENSOR_GPS
                       | mavlink.MAV_SYS_STATUS_AHRS)
            # (no geofence, but not a breached one either: its health bit
            # set, as ground stations read a clear bit as a breach)
            health = sensors | mavlink.MAV_SYS_STATUS_GEOFENCE
            message = e.sys_status_encode(sensors, sensors, health, 100,
                                          16200, 100, 100, 0, 0, 0, 0, 0, 0)
        elif message_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            message = e.extended_sys_state_encode(
                mavlink.MAV_VTOL_STATE_UNDEFINED, c.landed_state)
        elif message_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            a, w = s.attitude, s.rates
            message = e.attitude_encode(ms, *(float(v) for v in a),
                                        *(float(v) for v in w))
        elif message_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = _quaternion_ned(s.attitude)
            message = e.attitude_quaternion_encode(
                ms, *q, *(float(v) for v in s.rates))
        elif message_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            p, v = s.position, s.velocity
            message = e.local_position_ned_encode(
                ms, *(float(x) for x in p), *(float(x) for x in v))
        elif message_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon = _lat_lon(s.position)
            heading = math.degrees(s.attitude[2]) % 360.0
            message = e.global_position_int_encode(
                ms, int(lat * 1e7), int(lon * 1e7),
                int((HOME_ALT_M - s.position[2]) * 1e3),
                int(-s.position[2] * 1e3),
                *(int(np.clip(x * 100.0, -32767, 32767))
                  for x in s.velocity), int(heading * 100.0) % 36000)
        elif message_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            message = e.home_position_encode(
                int(HOME_LAT_DEG * 1e7), int(HOME_LON_DEG * 1e7),
                int(HOME_ALT_M * 1e3), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0)
        else:
            return
        self._send(message)

    def _autopilot_version(self):
        m = mavlink
        capabilities = (
            m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
        return self._encoder.autopilot_version_encode(
            capabilities, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
            [0] * 8, 0, 0, 0x5D11)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def _lat_lon(p_NED) -> tuple:
    lat = HOME_LAT_DEG + math.degrees(float(p_NED[0]) / EARTH_RADIUS)
    lon = HOME_LON_DEG + math.degrees(float(p_NED[1]) / (
        EARTH_RADIUS * math.cos(math.radians(HOME_LAT_DEG))))
    return lat, lon


def _quaternion_ned(rpy) -> list:
    """ATTITUDE_QUATERNION (w, x, y, z) of NED roll, pitch, yaw."""
    r, p, y = (0.5 * float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p),
                              math.sin(p), math.cos(y), math.sin(y))
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


class SitlVehicle:
    """The simulated station flown through the SITL endpoints (see the
    module docstring).

    Args:
        scenario: the scenario; the station is built from it with
            ``station.start`` forced to "landed" (a SITL vehicle boots on
            the ground, disarmed). ``hardware.mavlink.target_system`` /
            ``target_component`` are the vehicle's MAVLink ids and
            ``hardware.arm_bus`` ids, zero ticks and directions its servos.
        mavlink: the MAVLink connection string (``udpout:HOST:PORT``).
        camera_host, camera_port: the MJPEG server's address (0: free).
        step: simulation step between command/state exchanges [s].
        realtime_rate: the Simulator's target real-time rate.
        params: PX4 parameter overrides for the commander.

    Attributes: ``station``, ``simulator``, ``commander``, ``mavlink``
    (MavlinkVehicle), ``arm_bus`` (DynamixelBusServer), ``camera``
    (MjpegServer), ``X_WL``, ``stats`` (sim_time, wall_time,
    realtime_factor, frames).
    """

    def __init__(self, scenario, mavlink: str = DEFAULT_CONNECTION, *,
                 camera_host: str = "127.0.0.1", camera_port: int = 0,
                 step: float = 0.005, realtime_rate: float = 1.0,
                 params: dict = None, mavlink_bind_port: int = 0):
        from pydrake.math import RigidTransform
        from pydrake.systems.analysis import Simulator

        from uam_drake.sitl.camera_stream import MjpegServer
        from uam_drake.sitl.dynamixel_server import DynamixelBusServer
        from uam_drake.station import MakeUamStation

        self.scenario = copy.deepcopy(scenario)
        self.scenario.station.start = "landed"
        self.step = float(step)
        self.station = MakeUamStation(self.scenario)
        parts = self.station.parts
        self.X_WL = RigidTransform(parts.X_WB_initial.translation())
        self._m = len(parts.arm_joints)
        self._nq = 7 + self._m
        self._arm_max_velocity = self.scenario.station.arm_servo.max_velocity
        self.simulator = Simulator(self.station)
        self.simulator.set_target_realtime_rate(float(realtime_rate))
        self._root = self.simulator.get_mutable_context()
        self._context = self.station.GetMyMutableContextFromRoot(self._root)
        self._ports = {name: self.station.GetOutputPort(name) for name in (
            "base_position", "base_attitude", "base_angular_velocity",
            "arm_position", "camera.rgb_image", "ground_truth.uam_state")}
        self._base_command = self.station.GetInputPort("base_velocity_command")
        self._arm_command = self.station.GetInputPort("arm_velocity_command")
        self._camera_period = 1.0 / self.scenario.station.camera_rate
        self._next_frame = 0.0

        bus = self.scenario.hardware.arm_bus
        self.arm_bus = DynamixelBusServer(bus.ids, bus.zero_ticks,
                                          bus.directions)
        self.camera = MjpegServer(camera_host, camera_port)
        self.commander = Px4Commander(params, now=time.monotonic())
        m = self.scenario.hardware.mavlink
        self.mavlink = MavlinkVehicle(
            self.commander, mavlink, system_id=m.target_system,
            component_id=m.target_component, bind_port=mavlink_bind_port)
        self.stats = dict(sim_time=0.0, wall_time=0.0, realtime_factor=0.0,
                          frames=0, steps=0)
        self._started = False
        self._wall_start = None

    # -- lifecycle ------------------------------------------------------------
    def start(self):
        """Initializes the simulation, publishes the first state and starts
        the three servers."""
        if self._started:
            return self
        self._base_command.FixValue(self._context, px4.DISARMED_COMMAND)
        self._arm_command.FixValue(self._context, np.zeros(self._m))
        self.simulator.Initialize()
        # (no frame yet: the camera's first sample is taken in the first step)
        self._exchange(frame=False)
        self.arm_bus.start()
        self.camera.start()
        self.mavlink.start()
        self._started = True
        self._wall_start = time.monotonic()
        self.simulator.ResetStatistics()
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
        kind, (host, port) = ParseConnection(self.mavlink.connection)
        if kind == "udpout":
            connection = f"udpin:{host}:{port}"
        else:
            connection = f"udpout:{host}:{port}"
        return dict(
            mavlink=dict(
                connection=connection,
                target_system=self.mavlink.system_id,
                target_component=self.mavlink.component_id,
                autopilot="px4",
                local_frame=dict(
                    translation=[float(v) for v in self.X_WL.translation()],
                    rpy_deg=[0.0, 0.0, 0.0])),
            arm_bus=dict(device=self.arm_bus.device_path),
            camera=dict(source=self.camera.url))

    # -- the loop -------------------------------------------------------------
    def advance(self):
        """One step: commands in, ``step`` of simulation, state out."""
        t = self._root.get_time() + self.step
        self.simulator.AdvanceTo(t)
        self._exchange()
        self.stats["steps"] += 1

    def run(self, duration: float = 0.0, stop_event: threading.Event = None,
            on_step=None):
        """Runs in real time until ``duration`` [s, wall clock] is over (0:
        forever) or ``stop_event`` is set."""
        self.start()
        start = time.monotonic()
        while not (stop_event is not None and stop_event.is_set()):
            if duration > 0 and time.monotonic() - start >= duration:
                break
            self.advance()
            if on_step is not None:
                on_step(self)
        return self.stats

    def _exchange(self, frame: bool = True):
        ctx = self._context
        now = time.monotonic()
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
                self._ports["base_angular_velocity"].Eval(ctx)))
        command = self.commander.update(state, now)
        self._base_command.FixValue(ctx, command)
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
        wall = 0.0 if self._wall_start is None else now - self._wall_start
        self.stats.update(sim_time=sim_time, wall_time=wall,
                          realtime_factor=(
                              self.simulator.get_actual_realtime_rate()
                              if self._wall_start is not None else 0.0))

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
