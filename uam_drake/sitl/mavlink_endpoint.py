"""The SITL's MAVLink endpoint, :class:`MavlinkVehicle`: MAVLink 2 in a
thread over a *commander* (the personality,
:class:`uam_drake.sitl.commander.Commander`:
:class:`uam_drake.sitl.px4.Px4Commander` or
:class:`uam_drake.sitl.ardupilot.ArduCopterCommander`). It has one or
more UDP
*links*, as PX4 SITL has: the offboard/API link (PX4: local 14580 →
remote 14540) and the ground-station link (local 18570 → remote 14550).
Each link has its own socket, its own peer, its own stream rates
(``MAV_CMD_SET_MESSAGE_INTERVAL`` acts on the link it came on) and its
own sequence numbers; replies to a message go out on the link it came
on; STATUSTEXTs go out on every link; command ACKs of the commander go
out on every link when the commander says so (PX4 does).

Generic (any personality): the streams (``HEARTBEAT``, ``SYS_STATUS``,
``EXTENDED_SYS_STATE``, ``ATTITUDE``, ``ATTITUDE_QUATERNION``,
``LOCAL_POSITION_NED``, ``GLOBAL_POSITION_INT`` around PX4 SITL's
default home 47.397742° N, 8.545594° E, 488 m, ``HOME_POSITION``) at the
commander's default rates, ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511),
``GET_MESSAGE_INTERVAL`` (510), ``REQUEST_MESSAGE`` (512),
``REQUEST_AUTOPILOT_CAPABILITIES`` (520) (the result for a message id
without a stream, HEARTBEAT's fixed interval and the rounding of the id
are the commander's: ``unknown_message_results``,
``fixed_interval_ids``, ``message_id_rounding``), ``TIMESYNC``, the parameter
protocol's framing, STATUSTEXT chunking (50 characters a chunk, ``id``
and ``chunk_seq``). A mode, arming or system-status change sends a
HEARTBEAT at once (beyond PX4, whose heartbeat is a constant 1 Hz; so
clients see a failsafe without waiting up to a second).

Addressing: ``udpout:HOST:PORT`` sends to HOST:PORT from a socket of its
own (bound to ``bind_port``, 0: a free one) until a datagram arrives;
then, with the commander's ``udp_peer_policy`` "first" (PX4's
``MavlinkReceiver::run``), replies go to the sender of the first
datagram received, for good; with "last", to the sender of the last
valid MAVLink message. ``udpin:HOST:PORT`` listens at HOST:PORT and
sends nothing until someone talks.

Signing (``signing``, a :class:`uam_drake.hardware.mavlink_signing.Signing`
made by :func:`VehicleSigning` with the personality's rules): every
message is checked before anything else looks at it; one that fails
(unsigned, wrong key, replayed or stale timestamp) is dropped without an
answer and counted in ``stats["signing"]`` — unless its id is in the
commander's ``signing_unsigned_ids`` (PX4: RADIO_STATUS, ADSB_VEHICLE,
COLLISION; ArduPilot: RADIO_STATUS, RADIO). One signing state (the
per-stream timestamps) is shared by all links, as both autopilots do;
each link signs what it sends with its ``signing_link_ids`` entry. The
peer of a "first" link is still learnt from the first datagram, signed
or not (PX4 learns it before parsing): an unsigned talker can take the
replies away, but cannot command the vehicle.

Robustness: every datagram is parsed on its own (the parser is reset, so
a truncated message cannot swallow the next datagram); whatever the
codec raises is caught and counted in ``stats["bad"]`` (a datagram
without one whole frame in ``stats["empty"]``); only messages
with a valid CRC reach the commander, so garbage cannot change the mode.
"""

import math
import select
import socket
import struct
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware.mavlink_clock import SPEEDUP_PARAM, WallSeconds
from uam_drake.hardware.mavlink_faults import FaultShim, LinkFaults
from uam_drake.hardware.mavlink_signing import CheckMessage, Signing
from uam_drake.hardware.mavlink_transport import UDP_MAX, ParseConnection
from uam_drake.sitl import px4
from uam_drake.sitl.commander import NO_ACK

# PX4 SITL's links (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink).
PX4_OFFBOARD_LOCAL_PORT, PX4_OFFBOARD_REMOTE_PORT = 14580, 14540
PX4_GCS_LOCAL_PORT, PX4_GCS_REMOTE_PORT = 18570, 14550
DEFAULT_CONNECTION = f"udpout:127.0.0.1:{PX4_OFFBOARD_REMOTE_PORT}"
DEFAULT_GCS_CONNECTION = f"udpout:127.0.0.1:{PX4_GCS_REMOTE_PORT}"
# PX4 SITL's default home (Zurich) for GLOBAL_POSITION_INT.
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = px4.HOME_LAT_DEG, px4.HOME_LON_DEG, \
    px4.HOME_ALT_M
EARTH_RADIUS = 6371000.0
STATUSTEXT_CHUNK = 50

STREAM_IDS = {
    "HEARTBEAT": mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    "SYS_STATUS": mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    "EXTENDED_SYS_STATE": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "ATTITUDE_QUATERNION": mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "GLOBAL_POSITION_INT": mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "HOME_POSITION": mavlink.MAVLINK_MSG_ID_HOME_POSITION,
}
MIN_INTERVAL = 0.001  # fastest stream [s]


# The SITL's links are UDP only; the rules of the string are the deploy
# side's (one parser: a HOST always given).
SITL_CONNECTION = dict(kinds=("udpout", "udpin"), name="SITL connection")


def _is_loopback(host: str) -> bool:
    return host.startswith("127.") or host == "localhost"


class _Link:
    """One UDP link: socket, peer, streams, STATUSTEXT cursor."""

    def __init__(self, name, connection, bind_port, streams, encoder_ids,
                 clock):
        self.name = name
        self.connection = connection
        kind, address = ParseConnection(connection, **SITL_CONNECTION)
        self.kind = kind
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        try:
            if kind == "udpout":
                host = "127.0.0.1" if _is_loopback(address[0]) else "0.0.0.0"
                self.sock.bind((host, int(bind_port)))
                self.peer = (socket.gethostbyname(address[0]), address[1])
            else:
                self.sock.bind(address)
                self.peer = None
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.local_address = self.sock.getsockname()
        self.learned = False
        self.encoder = mavlink.MAVLink(None, *encoder_ids)
        self.parser = mavlink.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True
        now = clock()
        self.streams = {}
        for message, interval in streams.items():
            self.streams[STREAM_IDS[message]] = [message, interval, interval,
                                                 now]
        for message, message_id in STREAM_IDS.items():
            self.streams.setdefault(message_id, [message, None, None, now])
        self.peer_heartbeat = None       # any HEARTBEAT [s]
        self.controller_heartbeat = None  # GCS / onboard-controller one [s]
        self.log_cursor = 0
        self.statustext_id = 0


def VehicleSigning(commander, key: bytes) -> Signing:
    """The vehicle's signing state for ``key`` with the personality's rules
    (``signing_unsigned_ids``; nothing else passes unsigned)."""
    return Signing(key, 0, unsigned_ids=getattr(
        commander, "signing_unsigned_ids", ()))


class MavlinkVehicle:
    """The MAVLink endpoint (see the module docstring).

    Args:
        commander: the personality; its ``state`` feeds the telemetry.
        connection: the offboard link, ``udpout:HOST:PORT`` or
            ``udpin:HOST:PORT``.
        gcs_connection: the ground-station link (None: none).
        system_id, component_id: our MAVLink ids (PX4: 1, 1).
        bind_port, gcs_bind_port: the local ports of ``udpout`` links (0:
            a free one).
        clock: the commander's clock (``time.monotonic``; the SITL's:
            its simulated time, :class:`~uam_drake.hardware.mavlink_clock.
            SimClock`). Every timestamp, stream interval and timeout is in
            its seconds; the thread's waits are divided by its
            ``speedup``.
        speedup: answered as the parameter SIM_SPEEDUP (read by name,
            REAL32, index 65535, not in the list: ArduPilot SITL's name)
            so that ``deploy --speedup`` can check it flies against this
            SITL at this speed-up (None: not answered).
        signing: a :class:`~uam_drake.hardware.mavlink_signing.Signing`
            (:func:`VehicleSigning`): sign everything, drop what fails the
            check (None: no signing).

    Attributes: ``links`` {"offboard": …, "gcs": …}; ``local_address`` and
    ``peer`` of the offboard link (where replies go, or None); ``stats``
    (datagrams, messages, bad, commands, setpoints, sent: {name: count}).
    """

    def __init__(self, commander, connection: str = DEFAULT_CONNECTION, *,
                 gcs_connection: str = None, system_id: int = 1,
                 component_id: int = 1, bind_port: int = 0,
                 gcs_bind_port: int = 0, clock=time.monotonic,
                 signing: Signing = None, speedup: float = None,
                 link_faults: LinkFaults = None):
        self.commander = commander
        self.speedup = None if speedup is None else float(speedup)
        self.signing = signing
        self.system_id, self.component_id = int(system_id), int(component_id)
        commander.system_id = self.system_id
        commander.component_id = self.component_id
        self._clock = clock
        self._t0 = clock()
        self.connection = connection
        ids = (self.system_id, self.component_id)
        self.links = {}
        try:
            self.links["offboard"] = _Link(
                "offboard", connection, bind_port,
                commander.default_streams("offboard"), ids, clock)
            if gcs_connection:
                self.links["gcs"] = _Link(
                    "gcs", gcs_connection, gcs_bind_port,
                    commander.default_streams("gcs"), ids, clock)
        except OSError:
            for link in self.links.values():
                link.sock.close()
            raise
        # The link faults (on the wall clock: a network's delays are not
        # simulated time), one seeded shim per link and direction.
        self.link_faults = (link_faults if link_faults is not None
                            and link_faults.active() else None)
        self._faults_lock = threading.Lock()
        for i, link in enumerate(self.links.values()):
            link.faults_out = link.faults_in = None
            if self.link_faults is not None:
                link.faults_out = FaultShim(self.link_faults, stream=2 * i)
                link.faults_in = FaultShim(self.link_faults,
                                           stream=2 * i + 1)
        if signing is not None:
            link_ids = getattr(commander, "signing_link_ids", {})
            for i, (name, link) in enumerate(self.links.items()):
                signing.attach(link.encoder, link_ids.get(name, i))
        self._log = []              # (time, severity, text), newest last
        self._log_base = 0          # index of _log[0] in the whole log
        self._heartbeat_key = None
        self._lock = threading.Lock()
        self._running = threading.Event()
        self._thread = None
        self.stats = dict(datagrams=0, messages=0, bad=0, commands=0,
                          setpoints=0, sent={}, signing_rejected=0,
                          empty=0)
        self.errors = []

    @property
    def local_address(self):
        return self.links["offboard"].local_address

    @property
    def peer(self):
        return self.links["offboard"].peer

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
        for link in self.links.values():
            link.sock.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def is_alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def peer_heartbeat_age(self) -> float:
        """Seconds since the last HEARTBEAT from a peer on any link (inf:
        never)."""
        times = [l.peer_heartbeat for l in self.links.values()
                 if l.peer_heartbeat is not None]
        return math.inf if not times else self._clock() - max(times)

    def message_interval(self, message_id: int, link: str = "offboard"):
        """The stream interval [s] of a message id on a link, None when
        off."""
        with self._lock:
            entry = self.links[link].streams.get(int(message_id))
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
        links = list(self.links.values())
        with self._lock:
            due = min((e[3] for link in links for e in link.streams.values()
                       if e[2] is not None), default=now + 0.05)
        timeout = WallSeconds(self._clock, min(max(due - now, 0.0), 0.02))
        if self.link_faults is not None:
            timeout = min(timeout, self._faults_wait(links))
        ready, _, _ = select.select([l.sock for l in links], [], [], timeout)
        for link in links:
            if link.sock in ready:
                for _ in range(256):
                    try:
                        data, sender = link.sock.recvfrom(UDP_MAX)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:  # e.g. an ICMP error queued on it
                        break
                    if link.faults_in is not None:
                        with self._faults_lock:
                            link.faults_in.push((data, sender))
                    else:
                        self._datagram(link, data, sender)
            if link.faults_in is not None:
                with self._faults_lock:
                    arrived = link.faults_in.due()
                for data, sender in arrived:
                    self._datagram(link, data, sender)
            if link.faults_out is not None:
                self._send_due(link)
        c = self.commander
        key = (c.base_mode, c.custom_mode, c.system_status)
        if key != self._heartbeat_key:
            self._heartbeat_key = key
            for link in links:
                self._send_stream(link, mavlink.MAVLINK_MSG_ID_HEARTBEAT)
        self._statustexts(links)
        now = self._clock()
        for link in links:
            with self._lock:
                send_now = []
                for message_id, entry in link.streams.items():
                    interval, next_time = entry[2], entry[3]
                    if interval is None or now < next_time:
                        continue
                    entry[3] = next_time + interval
                    if entry[3] < now:
                        entry[3] = now + interval
                    send_now.append(message_id)
            for message_id in send_now:
                self._send_stream(link, message_id)

    def _faults_wait(self, links) -> float:
        """Wall seconds until a delayed datagram is due (at most 20 ms)."""
        now = time.monotonic()
        wait = 0.02
        with self._faults_lock:
            dues = [shim.next_due() for link in links
                    for shim in (link.faults_in, link.faults_out)]
        for due in dues:
            if due is not None:
                wait = min(wait, max(due - now, 0.0))
        return wait

    def _send_due(self, link):
        with self._faults_lock:
            items = link.faults_out.due()
        for data, peer in items:
            try:
                link.sock.sendto(data, peer)
            except OSError:
                pass

    def _statustexts(self, links):
        c = self.commander
        now = self._clock()
        new = c.pop_messages()
        if new:
            self._log += [(now, severity, text) for severity, text in new]
            excess = len(self._log) - 64
            if excess > 0:
                del self._log[:excess]
                self._log_base += excess
        end = self._log_base + len(self._log)
        needs = getattr(c, "statustext_needs_heartbeat", False)
        timeout = getattr(c, "heartbeat_timeout", 2.5)
        max_age = getattr(c, "statustext_max_age", math.inf)
        for link in links:
            if link.log_cursor >= end:
                continue
            if needs and (link.controller_heartbeat is None
                          or now - link.controller_heartbeat > timeout):
                continue
            start = max(link.log_cursor, self._log_base)
            for t, severity, text in self._log[start - self._log_base:]:
                if now - t < max_age:
                    self._send_statustext(link, severity, text)
            link.log_cursor = end

    def _send_statustext(self, link, severity, text):
        data = text.encode("utf-8", "replace")
        message_id = link.statustext_id
        link.statustext_id = (link.statustext_id + 1) & 0xFFFF
        seq = 0
        while True:
            chunk = data[:STATUSTEXT_CHUNK]
            self._send(link, link.encoder.statustext_encode(
                int(severity), chunk, message_id, seq))
            if len(data) <= STATUSTEXT_CHUNK:
                break
            data = data[STATUSTEXT_CHUNK:]
            seq += 1
            if not data:
                break

    def _datagram(self, link, data: bytes, sender):
        self.stats["datagrams"] += 1
        policy = getattr(self.commander, "udp_peer_policy", "last")
        if policy == "first" and not link.learned:
            link.peer, link.learned = sender, True
        p = link.parser
        p.buf, p.buf_index = bytearray(), 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        try:
            messages = p.parse_buffer(data) or []
        except Exception:
            self.stats["bad"] += 1
            return
        if not messages:        # no whole frame in it (e.g. truncated)
            self.stats["empty"] += 1
        for m in messages:
            try:
                kind = m.get_type()
                if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
                    self.stats["bad"] += 1
                    continue
                # The signature first (the autopilots check it while
                # parsing, before anything looks at the message).
                if self.signing is not None and CheckMessage(self.signing,
                                                             m):
                    self.stats["signing_rejected"] += 1
                    continue
                if (m.get_srcSystem() == self.system_id
                        and m.get_srcComponent() == self.component_id):
                    continue  # our own echo
                self.stats["messages"] += 1
                if policy != "first":
                    link.peer, link.learned = sender, True
                self._handle(link, m, kind)
            except Exception as e:
                self.stats["bad"] += 1
                self.errors.append(repr(e))
                del self.errors[:-20]

    def _for_us(self, m) -> bool:
        system = getattr(m, "target_system", 0)
        component = getattr(m, "target_component", 0)
        return (system in (0, self.system_id)
                and component in (0, self.component_id))

    def _handle(self, link, m, kind: str):
        now = self._clock()
        c = self.commander
        src = (m.get_srcSystem(), m.get_srcComponent())
        if kind == "HEARTBEAT":
            link.peer_heartbeat = now
            if int(m.type) in (mavlink.MAV_TYPE_GCS,
                               mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
                link.controller_heartbeat = now
            c.note_heartbeat(now, int(m.type), src)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            used = c.handle_setpoint(now, m)
            self.stats["setpoints"] += int(bool(used))
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if kind == "COMMAND_LONG":
                params = (m.param1, m.param2, m.param3, m.param4, m.param5,
                          m.param6, m.param7)
            else:
                params = (m.param1, m.param2, m.param3, m.param4, m.x, m.y,
                          m.z)
            command = int(m.command)
            ok = c.command_target_ok(command, int(m.target_system),
                                     int(m.target_component))
            if ok is NO_ACK:
                return
            if not ok:
                self._ack([link], command, mavlink.MAV_RESULT_FAILED, src)
                return
            self._command(link, now, command, params, src)
        elif kind == "SET_MODE":
            if int(m.target_system) in (0, self.system_id):
                result = c.handle_set_mode(now, int(m.base_mode),
                                           int(m.custom_mode), src)
                self._ack(self._ack_links(link),
                          getattr(c, "set_mode_ack_command",
                                  mavlink.MAV_CMD_DO_SET_MODE), result, src)
        elif kind == "TIMESYNC":
            if int(m.tc1) == 0:
                self._send(link, link.encoder.timesync_encode(
                    int((now - self._t0) * 1e9) + 1, int(m.ts1)))
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ",
                      "PARAM_SET"):
            if c.param_target_ok(int(m.target_system),
                                 int(m.target_component)):
                self._param(link, kind, m, src)

    def _ack_links(self, link) -> list:
        if getattr(self.commander, "acks_on_all_links", False):
            return list(self.links.values())
        return [link]

    def _command(self, link, now, command: int, params, src):
        self.stats["commands"] += 1
        links = [link]
        try:
            if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                result = self._set_interval(link, params[0], params[1])
            elif command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
                result = self._get_interval(link, params[0])
            elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
                result = self._request_message(link, params[0])
            elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                result = self._request_message(
                    link, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            else:
                links = self._ack_links(link)
                result = self.commander.handle_command(now, command, params,
                                                       src)
                if result is None:
                    result = mavlink.MAV_RESULT_UNSUPPORTED
        except (ValueError, OverflowError, TypeError):
            result = mavlink.MAV_RESULT_DENIED
        if result is NO_ACK:
            return
        self._ack(links, command, result, src)

    def _message_id(self, value: float) -> int:
        """The message id of a command's param 1: PX4 rounds it
        (``roundf``), ArduPilot truncates (a ``uint32_t`` cast)."""
        if getattr(self.commander, "message_id_rounding", "") == "nearest":
            return int(math.floor(value + 0.5))
        return int(value)

    def _unknown_result(self, command: str) -> int:
        return getattr(self.commander, "unknown_message_results",
                       {}).get(command, mavlink.MAV_RESULT_DENIED)

    def _set_interval(self, link, message_id, interval_us) -> int:
        if not (math.isfinite(message_id) and math.isfinite(interval_us)):
            return mavlink.MAV_RESULT_DENIED
        message_id = self._message_id(message_id)
        if message_id in getattr(self.commander, "fixed_interval_ids", ()):
            return mavlink.MAV_RESULT_FAILED
        with self._lock:
            entry = link.streams.get(message_id)
            if entry is None:
                return self._unknown_result("set")
            if interval_us == 0:
                entry[2] = entry[1]
            elif interval_us < 0:
                entry[2] = None
            else:
                entry[2] = max(interval_us * 1e-6, MIN_INTERVAL)
            entry[3] = self._clock()
        return mavlink.MAV_RESULT_ACCEPTED

    def _get_interval(self, link, message_id) -> int:
        if not math.isfinite(message_id):
            return mavlink.MAV_RESULT_DENIED
        message_id = self._message_id(message_id)
        with self._lock:
            entry = link.streams.get(message_id)
        if entry is None:
            interval_us = 0
        else:
            interval_us = -1 if entry[2] is None else int(entry[2] * 1e6)
        if 0 <= message_id <= 0xFFFF:  # MESSAGE_INTERVAL's uint16 field
            self._send(link, link.encoder.message_interval_encode(
                message_id, interval_us))
        if entry is None:
            return self._unknown_result("get")
        return mavlink.MAV_RESULT_ACCEPTED

    def _request_message(self, link, message_id) -> int:
        if not math.isfinite(message_id):
            return mavlink.MAV_RESULT_DENIED
        message_id = self._message_id(message_id)
        if message_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send(link, link.encoder.autopilot_version_encode(
                **self.commander.autopilot_version()))
            return mavlink.MAV_RESULT_ACCEPTED
        if message_id in link.streams:
            self._send_stream(link, message_id)
            return mavlink.MAV_RESULT_ACCEPTED
        return self._unknown_result("request")

    # -- parameters -----------------------------------------------------------
    def _param(self, link, kind, m, src):
        c = self.commander
        if kind == "PARAM_REQUEST_LIST":
            hash_value = c.param_hash()
            names = c.param_ids()
            if hash_value is not None:
                wire = struct.unpack("<f", struct.pack("<I", hash_value))[0]
                self._send(link, link.encoder.param_value_encode(
                    b"_HASH_CHECK", wire, mavlink.MAV_PARAM_TYPE_UINT32,
                    len(names), 65535))
            for name in names:
                self._send_param(link, name, names)
        elif kind == "PARAM_REQUEST_READ":
            names = c.param_ids()
            index = int(m.param_index)
            if index < 0:
                name = _param_name(m.param_id)
                if name == "_HASH_CHECK" and c.param_hash() is not None:
                    wire = struct.unpack("<f", struct.pack(
                        "<I", c.param_hash()))[0]
                    self._send(link, link.encoder.param_value_encode(
                        b"_HASH_CHECK", wire, mavlink.MAV_PARAM_TYPE_UINT32,
                        len(names), 65535))
                elif name == SPEEDUP_PARAM and self.speedup is not None:
                    self._send(link, link.encoder.param_value_encode(
                        SPEEDUP_PARAM.encode(), self.speedup,
                        mavlink.MAV_PARAM_TYPE_REAL32, len(names), 65535))
                elif name in names:
                    self._send_param(link, name, names,
                                     getattr(c, "param_index_by_name", None))
                else:
                    self._param_error(link, name, -1, src)
            elif index < len(names):
                self._send_param(link, names[index], names)
            else:
                self._param_error(link, "", index, src)
        else:  # PARAM_SET
            name = _param_name(m.param_id)
            if name == "_HASH_CHECK":
                return
            outcome = c.param_set(name, float(m.param_value),
                                  int(m.param_type))
            if outcome == "set":
                self._send_param(link, name, c.param_ids(),
                                 getattr(c, "param_index_by_name", None))
            elif outcome == "unknown":
                self._param_error(link, name, -1, src)

    def _send_param(self, link, name, names, index=None):
        got = self.commander.param_get(name)
        if got is None:
            return
        wire, param_type = got
        self._send(link, link.encoder.param_value_encode(
            name.encode()[:16], wire, int(param_type), len(names),
            names.index(name) if index is None else int(index)))

    def _param_error(self, link, name, index, src):
        if not getattr(self.commander, "param_error_on_unknown", False):
            return
        self._send(link, link.encoder.param_error_encode(
            int(src[0]), int(src[1]), name.encode()[:16],
            int(index) if index >= 0 else -1,
            mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST))

    # -- sending --------------------------------------------------------------
    def _send(self, link, message):
        peer = link.peer
        if peer is None:
            return
        try:
            if self.signing is not None:
                self.signing.stamp(link.encoder)
            data = message.pack(link.encoder)
            link.encoder.seq = (link.encoder.seq + 1) % 256
            if link.faults_out is not None:
                with self._faults_lock:
                    link.faults_out.push((data, peer))
            else:
                link.sock.sendto(data, peer)
        except OSError:
            return
        sent = self.stats["sent"]
        name = message.get_type()
        sent[name] = sent.get(name, 0) + 1

    def _ack(self, links, command, result, src):
        for link in links:
            self._send(link, link.encoder.command_ack_encode(
                int(command), int(result), 0, 0, int(src[0]), int(src[1])))

    def _time_boot_ms(self, t=None) -> int:
        t = self._clock() if t is None else t
        return int(max(t - self._t0, 0.0) * 1e3) & 0xFFFFFFFF

    def _send_stream(self, link, message_id: int):
        c = self.commander
        s = c.state
        e = link.encoder
        ms = self._time_boot_ms(s.time)
        if message_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            message = e.heartbeat_encode(
                c.mav_type, c.mav_autopilot, c.base_mode, c.custom_mode,
                c.system_status, 3)
        elif message_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            message = e.sys_status_encode(**c.sys_status())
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
            home = getattr(c, "home_location",
                           (HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M))
            lat, lon = _lat_lon(s.position, home)
            heading = math.degrees(s.attitude[2]) % 360.0
            message = e.global_position_int_encode(
                ms, int(lat * 1e7), int(lon * 1e7),
                int((home[2] - s.position[2]) * 1e3),
                int(-s.position[2] * 1e3),
                *(int(np.clip(x * 100.0, -32767, 32767))
                  for x in s.velocity), int(heading * 100.0) % 36000)
        elif message_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            home = getattr(c, "home_location",
                           (HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M))
            message = e.home_position_encode(
                int(home[0] * 1e7), int(home[1] * 1e7),
                int(home[2] * 1e3), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0)
        else:
            return
        self._send(link, message)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def _lat_lon(p_NED, home=(HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M)
             ) -> tuple:
    lat = home[0] + math.degrees(float(p_NED[0]) / EARTH_RADIUS)
    lon = home[1] + math.degrees(float(p_NED[1]) / (
        EARTH_RADIUS * math.cos(math.radians(home[0]))))
    return lat, lon


def _quaternion_ned(rpy) -> list:
    """ATTITUDE_QUATERNION (w, x, y, z) of NED roll, pitch, yaw."""
    r, p, y = (0.5 * float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p),
                              math.sin(p), math.cos(y), math.sin(y))
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
