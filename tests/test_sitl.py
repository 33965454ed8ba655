"""The SITL vehicle (uam_drake.sitl): the emulated Dynamixel bus with the
dynamixel_sdk client, the MJPEG stream with cv2.VideoCapture, the PX4
commander's rules on its own clock, the MAVLink endpoint with a pymavlink
client over a kinematic stand-in of the station (fast), fuzzing, and one
flight of the real `uam-drake sitl` process. Loopback only, free ports,
every wait bounded."""

import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request

import cv2
import numpy as np
import pytest
from dynamixel_sdk import (COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncRead,
                           GroupSyncWrite, PacketHandler, PortHandler)
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware import dynamixel_table as dt
from uam_drake.sitl.camera_stream import MjpegServer
from uam_drake.sitl.dynamixel_server import (
    DynamixelBusServer, crc16, make_packet, stuff, unstuff)
from uam_drake.sitl.px4 import Px4Commander, VehicleState, int_to_wire
from uam_drake.sitl.vehicle import MavlinkVehicle

IDS = [1, 2, 3, 4, 5, 6]
ZERO = [2048, 1000, 3000, 2048, 512, 2048]
DIRECTIONS = [1, -1, 1, -1, 1, 1]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout, period=0.01):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    return predicate()


# ----------------------------------------------------------------------------
# The Dynamixel bus.

@pytest.fixture
def bus():
    server = DynamixelBusServer(IDS, ZERO, DIRECTIONS).start()
    port = PortHandler(server.device_path)
    assert port.openPort()
    assert port.setBaudRate(1000000)  # termios on the pty slave
    yield server, port, PacketHandler(dt.PROTOCOL_VERSION)
    port.closePort()
    server.stop()


def test_crc_and_stuffing():
    # The e-Manual's example: PING of id 1 is FF FF FD 00 01 03 00 01 19 4E.
    assert make_packet(1, 0x01) == bytes.fromhex("FFFFFD00010300011 94E"
                                                 .replace(" ", ""))
    assert crc16(bytes.fromhex("FFFFFD0001030001")) == 0x4E19
    body = bytes([0x03, 0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD])
    assert stuff(body) == bytes([0x03, 0xFF, 0xFF, 0xFD, 0xFD, 0x00, 0xFF,
                                 0xFF, 0xFD, 0xFD])
    assert unstuff(stuff(body)) == body


def test_dynamixel_sdk_ping_sync_write_sync_read(bus):
    server, port, ph = bus
    for servo_id in IDS:
        model, result, error = ph.ping(port, servo_id)
        assert (model, result, error) == (dt.MODEL_NUMBER_XM430_W350,
                                          COMM_SUCCESS, 0)
    found, result = ph.broadcastPing(port)
    assert result == COMM_SUCCESS and sorted(found) == IDS
    assert ph.ping(port, 42)[1] != COMM_SUCCESS  # nobody there

    # Velocity mode and torque on for all, by sync write.
    for addr, value in ((dt.ADDR_OPERATING_MODE, dt.OPERATING_MODE_VELOCITY),
                        (dt.ADDR_TORQUE_ENABLE, 1)):
        group = GroupSyncWrite(port, ph, addr, 1)
        for servo_id in IDS:
            assert group.addParam(servo_id, [value])
        assert group.txPacket() == COMM_SUCCESS
    qdot = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
    units = dt.velocity_to_units(qdot, DIRECTIONS)
    group = GroupSyncWrite(port, ph, dt.ADDR_GOAL_VELOCITY, 4)
    for servo_id, u in zip(IDS, units):
        assert group.addParam(servo_id, dt.to_bytes32(u))
    assert group.txPacket() == COMM_SUCCESS

    def applied():
        torque, mode, goal_velocity, _ = server.goals()
        return (torque.all() and (mode == dt.OPERATING_MODE_VELOCITY).all()
                and np.allclose(goal_velocity, qdot,
                                atol=dt.RAD_S_PER_VELOCITY_UNIT))
    assert wait_for(applied, 1.0)

    q = np.array([0.5, -0.25, 1.0, -1.5, 0.1, 3.0])
    server.set_present(q, qdot)
    reader = GroupSyncRead(port, ph, dt.ADDR_PRESENT_VELOCITY, 8)
    for servo_id in IDS:
        assert reader.addParam(servo_id)
    assert reader.txRxPacket() == COMM_SUCCESS
    ticks = [dt.to_signed32(reader.getData(i, dt.ADDR_PRESENT_POSITION, 4))
             for i in IDS]
    vel = [dt.to_signed32(reader.getData(i, dt.ADDR_PRESENT_VELOCITY, 4))
           for i in IDS]
    np.testing.assert_allclose(dt.ticks_to_angle(ticks, ZERO, DIRECTIONS), q,
                               atol=dt.RAD_PER_TICK)
    np.testing.assert_allclose(dt.units_to_velocity(vel, DIRECTIONS), qdot,
                               atol=dt.RAD_S_PER_VELOCITY_UNIT)
    # Repeated sync reads keep answering (their speed, well under the
    # 10 ms a 100 Hz loop needs: analysis/benchmark_hardware.py).
    for _ in range(50):
        assert reader.txRxPacket() == COMM_SUCCESS


def test_dynamixel_servo_rules(bus):
    server, port, ph = bus
    # EEPROM writable with torque off only.
    assert ph.write1ByteTxRx(port, 1, dt.ADDR_OPERATING_MODE,
                             dt.OPERATING_MODE_VELOCITY) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, dt.ADDR_TORQUE_ENABLE, 1) == (
        COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, dt.ADDR_OPERATING_MODE, 3)[1] == 7
    # Goal velocity above the velocity limit: limit error, not written.
    too_fast = dt.DEFAULT_VELOCITY_LIMIT + 1
    assert ph.write4ByteTxRx(port, 1, dt.ADDR_GOAL_VELOCITY, too_fast)[1] == 6
    assert ph.read4ByteTxRx(port, 1, dt.ADDR_GOAL_VELOCITY)[0] == 0
    # Read-only registers and reads past the table: access error.
    assert ph.write4ByteTxRx(port, 1, dt.ADDR_PRESENT_POSITION, 5)[1] == 7
    assert ph.readTxRx(port, 1, dt.CONTROL_TABLE_SIZE - 1, 4)[2] == 7
    assert ph.read2ByteTxRx(port, 1, dt.ADDR_MODEL_NUMBER) == (
        dt.MODEL_NUMBER_XM430_W350, COMM_SUCCESS, 0)
    # Torque on sets the goal position to the present one.
    server.set_present(np.full(6, 0.3))
    assert ph.write1ByteTxRx(port, 2, dt.ADDR_TORQUE_ENABLE, 1)[1] == 0
    goal = ph.read4ByteTxRx(port, 2, dt.ADDR_GOAL_POSITION)[0]
    assert dt.ticks_to_angle(goal, ZERO[1], DIRECTIONS[1]) == pytest.approx(
        0.3, abs=dt.RAD_PER_TICK)
    # Bus watchdog (20 ms units): goal velocity forced to 0 when silent.
    assert ph.write4ByteTxRx(port, 1, dt.ADDR_GOAL_VELOCITY, 100)[1] == 0
    assert ph.write1ByteTxRx(port, 1, 98, 5)[1] == 0
    assert wait_for(lambda: server.goals()[2][0] == 0.0, 1.0)
    assert ph.write4ByteTxRx(port, 1, dt.ADDR_GOAL_VELOCITY, 100)[1] == 4
    assert ph.write1ByteTxRx(port, 1, 98, 0)[1] == 0   # clears it
    assert ph.write4ByteTxRx(port, 1, dt.ADDR_GOAL_VELOCITY, 100)[1] == 0
    # Values whose bytes hold the header pattern travel stuffed both ways.
    assert ph.write1ByteTxRx(port, 1, dt.ADDR_TORQUE_ENABLE, 0)[1] == 0
    pattern = 0x00FDFFFF  # little-endian FF FF FD 00
    assert ph.write4ByteTxRx(port, 1, dt.ADDR_GOAL_POSITION, pattern) == (
        COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 1, dt.ADDR_GOAL_POSITION) == (
        pattern, COMM_SUCCESS, 0)


def test_dynamixel_garbage_resync(bus):
    server, port, ph = bus
    rng = random.Random(7)
    header = b"\xff\xff\xfd\x00"
    for k in range(150):
        kind = k % 5
        if kind == 0:
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1,
                                                                        64)))
        elif kind == 1:   # a header with a huge length that never completes
            junk = header + bytes([1, 0xF0, 0x0F, 0x02])
        elif kind == 2:   # a valid packet, truncated
            packet = make_packet(1, 0x03, bytes([64, 0, 1]))
            junk = packet[:rng.randrange(1, len(packet))]
        elif kind == 3:   # a bad CRC
            packet = bytearray(make_packet(1, 0x03, bytes([64, 0, 1])))
            packet[-1] ^= 0x55
            junk = bytes(packet)
        else:             # headers back to back
            junk = header * 3 + bytes([0xFD, 0xFD])
        port.writePort(junk)
        # The SDK's reply timeout is a few tens of ms of wall time, which a
        # loaded machine can outlast before the server thread runs: a ping
        # that timed out (and only that) is sent again, as a real client
        # would. A server that stays out of sync fails every attempt.
        for _ in range(5):
            model, result, error = ph.ping(port, 1 + k % 6)
            if result != COMM_RX_TIMEOUT:
                break
        assert (model, result, error) == (dt.MODEL_NUMBER_XM430_W350,
                                          COMM_SUCCESS, 0), k
    assert server.read_register(1, dt.ADDR_TORQUE_ENABLE, 1) == 0
    assert server.stats["crc_errors"] >= 30
    assert server.stats["dropped_bytes"] > 0 and server.is_alive()


def test_dynamixel_kinematic_servo():
    """The kinematic servo integrates its goal velocity on the server's
    clock: 1 rad/s for 0.3 s of a fake clock is 0.3 rad (to the velocity
    unit's quantization), whatever the machine's load. Each bus read forces
    one pass of the server's loop, which integrates the clock's advance
    before it answers, so the 0.05 s steps are each integrated once."""
    now = [100.0]
    with DynamixelBusServer([3], kinematic=True,
                            clock=lambda: now[0]) as server:
        port = PortHandler(server.device_path)
        assert port.openPort() and port.setBaudRate(1000000)
        ph = PacketHandler(2.0)
        ph.write1ByteTxRx(port, 3, dt.ADDR_OPERATING_MODE,
                          dt.OPERATING_MODE_VELOCITY)
        ph.write1ByteTxRx(port, 3, dt.ADDR_TORQUE_ENABLE, 1)
        units = int(dt.velocity_to_units(1.0, 1))
        assert ph.write4ByteTxRx(port, 3, dt.ADDR_GOAL_VELOCITY,
                                 units)[1] == COMM_SUCCESS
        rate = units * dt.RAD_S_PER_VELOCITY_UNIT       # [rad/s]
        for _ in range(6):
            now[0] += 0.05
            assert ph.read4ByteTxRx(port, 3, dt.ADDR_PRESENT_POSITION
                                    )[1] == COMM_SUCCESS
        assert ph.write4ByteTxRx(port, 3, dt.ADDR_GOAL_VELOCITY,
                                 0)[1] == COMM_SUCCESS
        now[0] += 0.5                  # stopped: no further motion
        ph.read4ByteTxRx(port, 3, dt.ADDR_PRESENT_POSITION)
        q, _ = server.present()
        assert q[0] == pytest.approx(0.3 * rate, abs=2 * dt.RAD_PER_TICK)
        assert rate == pytest.approx(1.0, rel=0.03)
        port.closePort()


# ----------------------------------------------------------------------------
# The camera stream.

def test_mjpeg_stream_reads_in_cv2():
    with MjpegServer() as server:
        stop = threading.Event()

        def publish():
            k = 0
            while not stop.is_set():
                image = np.zeros((480, 640, 4), np.uint8)
                image[..., 0], image[..., 3] = 200, 255   # red
                image[:, (8 * k) % 640, 1] = 255
                server.publish(image)
                k += 1
                time.sleep(0.05)

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        try:
            capture = cv2.VideoCapture(server.url, cv2.CAP_FFMPEG)
            assert capture.isOpened()
            frames_read = []
            start = time.monotonic()
            while len(frames_read) < 10 and time.monotonic() - start < 5:
                ok, frame = capture.read()
                assert ok
                frames_read.append(frame)
            capture.release()
            assert len(frames_read) == 10
            assert frames_read[-1].shape == (480, 640, 3)
            b, g, r = frames_read[-1][100, 3].astype(int)
            assert abs(r - 200) < 8 and b < 8   # BGR, JPEG quality 95
            with urllib.request.urlopen(server.snapshot_url, timeout=2) as f:
                jpeg = np.frombuffer(f.read(), np.uint8)
            assert cv2.imdecode(jpeg, cv2.IMREAD_COLOR).shape == (480, 640, 3)
        finally:
            stop.set()
            thread.join(1)


# ----------------------------------------------------------------------------
# The MAVLink endpoint over a kinematic stand-in of the station.

# A kinematic stand-in's thrust (fractions of the maximum): the station's
# hover and its velocity loop's floor (tests/test_sitl_landing.py flies the
# real station).
HOVER_THRUST, THRUST_FLOOR = 0.434, 0.0357


def kinematic_thrust(resting: bool) -> float:
    """Resting on something (commanded down or idle): the floor; else the
    hover thrust."""
    return THRUST_FLOOR if resting else HOVER_THRUST


def thrust_fields(thrust: float) -> dict:
    """VehicleState's thrust keywords."""
    return dict(thrust=thrust, thrust_floor=THRUST_FLOOR,
                hover_thrust=HOVER_THRUST)


class KinematicPlant:
    """Integrates the commander's desired NED velocity and yaw rate at
    200 Hz (ground at z = 0): the station's closed velocity loop, ideal."""

    def __init__(self, commander):
        self.commander = commander
        self.p = np.zeros(3)
        self.yaw = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        v = np.zeros(3)
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            dt_s, last = now - last, now
            self.p = self.p + v * dt_s
            if self.p[2] >= 0.0:       # on the ground: stopped
                self.p[2] = 0.0
                v = np.array([0.0, 0.0, min(v[2], 0.0)])
            resting = self.p[2] >= 0.0 and v[2] >= 0.0
            state = VehicleState(now, self.p.copy(), v.copy(),
                                 np.array([0.0, 0.0, self.yaw]), np.zeros(3),
                                 **thrust_fields(kinematic_thrust(resting)))
            self.commander.update(state, now)
            desired, rate = self.commander.desired
            armed = self.commander.armed
            v = desired.copy() if armed else np.array([0.0, 0.0, 0.0])
            if self.commander.landed and v[2] > -0.1:
                v[:] = 0.0
            self.yaw += rate * dt_s if armed else 0.0
            time.sleep(0.005)

    def stop(self):
        self._stop.set()
        self._thread.join(1)


class Client:
    """A pymavlink ground-station client listening on a free port."""

    def __init__(self, port, source_component=190, **connection):
        self.link = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255,
            source_component=source_component, **connection)

    def recv(self, kind, timeout=2.0, condition=lambda m: True):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.link.recv_match(type=kind, blocking=True,
                                     timeout=max(end - time.monotonic(),
                                                 0.01))
            if m is not None and condition(m):
                return m
        return None

    def command(self, command, *params, timeout=2.0, target=(1, 1)):
        params = list(params) + [0.0] * (7 - len(params))
        self.link.mav.command_long_send(*target, command, 0, *params)
        ack = self.recv("COMMAND_ACK", timeout,
                        lambda m: m.command == command)
        return None if ack is None else ack.result

    def setpoint(self, vz=0.0, vx=0.0, frame=mavlink.MAV_FRAME_LOCAL_NED):
        self.last_setpoint = time.monotonic()
        self.link.mav.set_position_target_local_ned_send(
            0, 1, 1, frame, 1479, 0, 0, 0, vx, 0, vz, 0, 0, 0, 0, 0)

    def stream(self, seconds, vz=0.0, rate=20.0, collect="LOCAL_POSITION_NED"):
        end = time.monotonic() + seconds
        last = None
        while time.monotonic() < end:
            self.setpoint(vz)
            stop = min(time.monotonic() + 1.0 / rate, end)
            while time.monotonic() < stop:
                m = self.link.recv_match(type=collect, blocking=True,
                                         timeout=max(stop - time.monotonic(),
                                                     0.001))
                if m is not None:
                    last = m
        return last

    def mode(self, timeout=2.0):
        hb = self.recv("HEARTBEAT", timeout)
        return None if hb is None else (mavutil.mode_string_v10(hb),
                                        bool(hb.base_mode & 128), hb)

    def drain(self):
        while self.link.recv_match(blocking=False) is not None:
            pass

    def close(self):
        self.link.close()


@pytest.fixture
def vehicle():
    port = free_udp_port()
    commander = Px4Commander()
    endpoint = MavlinkVehicle(commander, f"udpout:127.0.0.1:{port}")
    plant = KinematicPlant(commander)
    endpoint.start()
    client = Client(port)
    yield endpoint, client
    client.close()
    plant.stop()
    endpoint.stop()


def test_heartbeat_and_telemetry(vehicle):
    endpoint, client = vehicle
    hb = client.recv("HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == 4 << 16 | 3 << 24
    assert mavutil.mode_string_v10(hb) == "LOITER"
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    assert hb.get_header().mlen and hb.get_msgbuf()[0] == 0xFD  # MAVLink 2
    ext = client.recv("EXTENDED_SYS_STATE")
    assert ext.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert client.recv("ATTITUDE") is not None
    assert client.recv("LOCAL_POSITION_NED").z == pytest.approx(0.0)
    assert client.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                          mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    # (sent before the ACK, so picked from what the client has parsed)
    assert client.link.messages["AUTOPILOT_VERSION"].capabilities & (
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
    assert client.command(31000) == mavlink.MAV_RESULT_UNSUPPORTED
    # Parameters: list, set, read back.
    client.link.mav.param_set_send(1, 1, b"COM_DISARM_LAND", 0.5,
                                   mavlink.MAV_PARAM_TYPE_REAL32)
    value = client.recv("PARAM_VALUE", 2.0,
                        lambda m: m.param_id == "COM_DISARM_LAND")
    assert value.param_value == pytest.approx(0.5)
    assert endpoint.commander.params["COM_DISARM_LAND"] == pytest.approx(0.5)


def test_message_interval(vehicle):
    endpoint, client = vehicle

    def rate(kind, seconds=1.0):
        client.drain()
        n, end = 0, time.monotonic() + seconds
        while time.monotonic() < end:
            if client.link.recv_match(type=kind, blocking=True,
                                      timeout=0.05) is not None:
                n += 1
        return n / seconds

    # The intervals take effect: never faster than asked, lower bounds
    # wide for a loaded machine.
    why = lambda r: (r, os.getloadavg(), os.cpu_count())
    r = rate("ATTITUDE")
    assert 20 <= r <= 60, why(r)                          # default 50 Hz
    ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE,
                          1e4) == 0                      # 100 Hz
    r = rate("ATTITUDE")
    assert 45 <= r <= 110, why(r)
    assert client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                          mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                          1e5) == 0                      # 10 Hz
    r = rate("LOCAL_POSITION_NED")
    assert 4 <= r <= 12, why(r)
    assert client.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
                          ATTITUDE) == 0
    assert client.link.messages["MESSAGE_INTERVAL"].interval_us == 10000
    assert client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE,
                          -1) == 0
    assert rate("ATTITUDE", 0.5) == 0
    assert client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 99999,
                          1e4) == mavlink.MAV_RESULT_FAILED      # PX4


def fuzz_datagrams(n, seed=1) -> list:
    """Random datagrams, truncated and corrupted MAVLink messages (arm and
    mode commands among them), none a valid message."""
    rng = random.Random(seed)
    encoder = mavlink.MAVLink(None, 255, 190)
    valid = [
        encoder.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        encoder.command_long_encode(1, 1, 176, 0, 1, 1, 0, 0, 0, 0, 0),
        encoder.command_long_encode(1, 1, 176, 0, 1, 4, 6, 0, 0, 0, 0),
        encoder.command_long_encode(1, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0),
        encoder.set_mode_encode(1, 1, 6 << 16),
        encoder.heartbeat_encode(6, 8, 0, 0, 4),
        encoder.set_position_target_local_ned_encode(
            0, 1, 1, 1, 1479, 0, 0, 0, 0, 0, -1, 0, 0, 0, 0, 0),
    ]
    packets = [bytes(m.pack(encoder)) for m in valid]
    out = []
    for k in range(n):
        kind = k % 4
        if kind == 0:
            out.append(rng.randbytes(rng.randrange(0, 300)))
        elif kind == 1:
            p = rng.choice(packets)
            out.append(p[:rng.randrange(1, len(p) - 1)])
        elif kind == 2:
            p = bytearray(rng.choice(packets))
            p[-1 - rng.randrange(2)] ^= 1 + rng.randrange(255)  # CRC broken
            out.append(bytes(p))
        else:
            p = rng.choice(packets)
            out.append(bytes([0xFD, rng.randrange(256)]) + rng.randbytes(
                rng.randrange(0, 40)) + p[:rng.randrange(1, len(p) - 1)])
    return out


def send_fuzz(address, datagrams):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for k, data in enumerate(datagrams):
            s.sendto(data, address)
            if k % 200 == 199:
                time.sleep(0.005)   # keep within the receive buffer


def test_fuzz_does_not_crash_or_change_mode(vehicle):
    endpoint, client = vehicle
    assert client.mode()[:2] == ("LOITER", False)
    # (the client talks first: PX4 keeps its first peer for good)
    assert client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                          mavlink.MAVLINK_MSG_ID_ATTITUDE, 2e4) == 0
    datagrams = fuzz_datagrams(10000)
    send_fuzz(endpoint.local_address, datagrams)
    assert wait_for(lambda: endpoint.stats["datagrams"] >= 10000, 10.0)
    assert endpoint.is_alive()
    assert endpoint.stats["messages"] < 10  # only the client's own
    assert endpoint.peer == client.link.port.getsockname()
    assert endpoint.commander.mode_name == "AUTO.LOITER"
    assert not endpoint.commander.armed
    client.drain()
    assert client.mode()[:2] == ("LOITER", False)
    assert client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                          mavlink.MAVLINK_MSG_ID_ATTITUDE, 2e4) == 0
    assert endpoint.errors == []


# ----------------------------------------------------------------------------
# The `uam-drake sitl` process: the real station, flown.

SITL_SCENARIO = """
station:
  render_camera: false
"""


def test_sitl_process_flight(tmp_path):
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(SITL_SCENARIO)
    hardware = tmp_path / "hardware.yaml"
    port, gcs_port = free_udp_port(), free_udp_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "uam_drake.cli", "sitl", str(scenario),
         "--offboard-port", str(port), "--offboard-local-port", "0",
         "--gcs-port", str(gcs_port), "--gcs-local-port", "0",
         "--write-hardware", str(hardware), "--duration", "90",
         "--out", str(tmp_path / "sitl")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    client = Client(port, source_component=191)
    gcs = Client(gcs_port)
    try:
        assert wait_for(hardware.exists, 60.0, 0.05), "SITL did not come up"
        from uam_drake.scenario import LoadScenario
        h = LoadScenario(hardware).hardware
        assert h.mavlink.connection == f"udpin:127.0.0.1:{port}"
        assert h.mavlink.local_frame.translation == pytest.approx(
            [0.0, 0.0, 0.21])
        assert os.path.exists(h.arm_bus.device)
        assert h.camera.source.startswith("http://127.0.0.1:")

        mode, armed, _ = client.mode(3.0)
        assert (mode, armed) == ("LOITER", False)
        assert gcs.mode(3.0)[:2] == ("LOITER", False)   # the GCS link
        assert client.recv("EXTENDED_SYS_STATE").landed_state == (
            mavlink.MAV_LANDED_STATE_ON_GROUND)
        assert client.recv("LOCAL_POSITION_NED").z == pytest.approx(
            0.0, abs=0.02)

        # The arm: joint 1 at 0.4 rad/s for 0.5 s over the Dynamixel bus.
        bus = PortHandler(h.arm_bus.device)
        assert bus.openPort() and bus.setBaudRate(h.arm_bus.baudrate)
        ph = PacketHandler(2.0)
        j1 = h.arm_bus.ids[0]

        def read(address):
            value, result, _ = ph.read4ByteTxRx(bus, j1, address)
            assert result == COMM_SUCCESS
            return dt.to_signed32(value)

        def present():
            return float(dt.ticks_to_angle(read(dt.ADDR_PRESENT_POSITION),
                                           h.arm_bus.zero_ticks[0],
                                           h.arm_bus.directions[0]))

        def present_velocity():
            return float(dt.units_to_velocity(read(dt.ADDR_PRESENT_VELOCITY),
                                              h.arm_bus.directions[0]))

        q0 = present()
        assert ph.write1ByteTxRx(bus, j1, dt.ADDR_OPERATING_MODE, 1)[1] == 0
        assert ph.write1ByteTxRx(bus, j1, dt.ADDR_TORQUE_ENABLE, 1)[1] == 0
        units = int(dt.velocity_to_units(0.4, h.arm_bus.directions[0]))
        commanded = float(dt.units_to_velocity(units,
                                               h.arm_bus.directions[0]))
        assert ph.write4ByteTxRx(bus, j1, dt.ADDR_GOAL_VELOCITY,
                                 units)[1] == 0
        moving = time.monotonic()
        time.sleep(0.25)
        speeds = [present_velocity()]
        time.sleep(0.25)
        speeds.append(present_velocity())
        assert ph.write4ByteTxRx(bus, j1, dt.ADDR_GOAL_VELOCITY, 0)[1] == 0
        moved = time.monotonic() - moving
        time.sleep(0.3)
        # The SITL simulates in real time: on a loaded machine it lags the
        # wall clock and then catches up in a burst, so the angle turned
        # between two commands follows the simulated time between them,
        # not the wall time. What holds whatever the load: the joint never
        # turns faster than commanded (one velocity unit of rounding), it
        # turned (the lag is under 3/4 of the half second), and once the
        # stop is acknowledged every later step has the zero goal: at most
        # the 4 rad/s² ramp-down (0.02 rad) follows.
        turned = present() - q0
        assert max(speeds) <= commanded + dt.RAD_S_PER_VELOCITY_UNIT + 1e-9, (
            speeds, os.getloadavg())
        assert turned > 0.25 * commanded * moved, (
            turned, moved, os.getloadavg())
        time.sleep(0.2)
        assert abs(present() - q0 - turned) < 0.025, (
            turned, os.getloadavg())
        bus.closePort()

        # The camera stream.
        capture = cv2.VideoCapture(h.camera.source, cv2.CAP_FFMPEG)
        ok, frame = capture.read()
        capture.release()
        assert ok and frame.shape == (480, 640, 3)

        # Offboard as PX4: disarmed, the mode is accepted without a
        # signal, arming needs one set-point less than COM_OF_LOSS_T old.
        OFFBOARD = (1, 6, 0)
        assert client.command(mavlink.MAV_CMD_DO_SET_MODE, *OFFBOARD) == 0
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 1
        client.setpoint(vz=-1.0)
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        start = client.stream(0.2, vz=-1.0)
        climbed = client.stream(1.8, vz=-1.0)
        assert climbed.z < start.z - 0.6 and climbed.vz < -0.4
        # Stop streaming with NAV_RCL_ACT 1: COM_OBL_RC_ACT 0 (Position
        # mode) with no RC is NAV_RCL_ACT's action, here Hold, holding.
        client.link.mav.param_set_send(1, 1, b"NAV_RCL_ACT",
                                       int_to_wire(1),
                                       mavlink.MAV_PARAM_TYPE_INT32)
        assert client.recv("PARAM_VALUE", 2.0) is not None
        client.setpoint(vz=-1.0)
        stopped = client.last_setpoint
        hb = client.recv("HEARTBEAT", 4.0,
                         lambda m: mavutil.mode_string_v10(m) == "LOITER")
        assert hb is not None and hb.base_mode & 128
        took = time.monotonic() - stopped
        assert took < 3.0, (took, os.getloadavg())   # COM_OF_LOSS_T = 1 s
        # (the last set-point held until the failsafe: it climbed on)
        z_hold = client.recv("LOCAL_POSITION_NED").z
        assert z_hold < climbed.z - 0.5

        # Fuzz while hovering: mode and arming unchanged, still answering.
        (sitl_address,) = client.link.clients   # learnt by udpin
        send_fuzz(sitl_address, fuzz_datagrams(10000, seed=2))
        assert process.poll() is None
        client.drain()
        mode, armed, _ = client.mode(2.0)
        assert (mode, armed) == ("LOITER", True)
        assert client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                              mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e4) == 0
        client.drain()
        position = client.recv("LOCAL_POSITION_NED")
        assert position.z == pytest.approx(z_hold, abs=0.4)
        assert abs(position.vz) < 0.3

        # Land: touches down and disarms (COM_DISARM_LAND shortened).
        client.link.mav.param_set_send(1, 1, b"COM_DISARM_LAND", 0.5,
                                       mavlink.MAV_PARAM_TYPE_REAL32)
        assert client.recv("PARAM_VALUE", 2.0) is not None
        assert client.command(mavlink.MAV_CMD_NAV_LAND) == 0
        hb = client.recv("HEARTBEAT", 10.0, lambda m: not m.base_mode & 128)
        # (disarmed, the intention is again the last mode that allows arming)
        assert hb is not None and mavutil.mode_string_v10(hb) == "OFFBOARD"
        assert client.recv("LOCAL_POSITION_NED").z == pytest.approx(
            0.0, abs=0.03)
    finally:
        client.close()
        gcs.close()
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
        try:
            output, _ = process.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            output, _ = process.communicate()
    assert process.returncode == 0, output
    assert "sitl: stopped" in output and "real-time factor" in output


def test_both_personalities_satisfy_the_commander_protocol():
    """The interface MavlinkVehicle uses is one typing.Protocol, and each
    personality has every member of it."""
    import typing

    from uam_drake.sitl.commander import Commander
    from uam_drake.sitl.vehicle import MakeCommander
    members = set(typing.get_type_hints(Commander)) | {
        name for name in vars(Commander) if not name.startswith("_")}
    for autopilot in ("px4", "ardupilot"):
        commander = MakeCommander(autopilot, now=0.0)
        assert isinstance(commander, Commander)
        missing = [m for m in members if not hasattr(commander, m)]
        assert not missing, (autopilot, missing)
