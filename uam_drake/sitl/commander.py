"""The commander: what the SITL's MAVLink endpoint
(:class:`uam_drake.sitl.mavlink_endpoint.MavlinkVehicle`) asks of an
autopilot personality (:class:`Commander`, a ``typing.Protocol`` that
:class:`uam_drake.sitl.px4.Px4Commander` and
:class:`uam_drake.sitl.ardupilot.ArduCopterCommander` satisfy), and the
pieces both personalities share: the estimate they read
(:class:`VehicleState`), their STATUSTEXT queue and their parameter store.

Everything autopilot-specific lives behind the protocol. The endpoint sets
``system_id`` and ``component_id`` (its MAVLink ids) before starting.
Times are the vehicle's clock (``time.monotonic`` by default) [s].
"""

import threading
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

# A result meaning "send no COMMAND_ACK".
NO_ACK = object()


@dataclass
class VehicleState:
    """The autopilot's estimate: local NED position [m] and velocity
    [m/s], ATTITUDE roll, pitch, yaw [rad] (NED) and body rates [rad/s]
    (FRD), sampled at ``time`` (the commander's clock) [s], the
    validity flags of the estimator (estimatorCheck.cpp's
    local_position/velocity/global_position/local_altitude valid), and
    the thrust the land detectors read (:mod:`uam_drake.sitl.land_detector`),
    each a fraction of the rotors' maximum collective thrust: ``thrust``
    delivered, ``thrust_floor`` the least the velocity loop asks for,
    ``hover_thrust`` the hover thrust estimate (NaN: not known; an unknown
    thrust is never low, so no landing is detected)."""

    time: float = 0.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    attitude: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rates: np.ndarray = field(default_factory=lambda: np.zeros(3))
    local_position_valid: bool = True
    local_velocity_valid: bool = True
    global_position_valid: bool = True
    altitude_valid: bool = True
    thrust: float = float("nan")
    thrust_floor: float = float("nan")
    hover_thrust: float = float("nan")


@runtime_checkable
class Commander(Protocol):
    """An autopilot personality as the MAVLink endpoint uses it.

    Optional (read with ``getattr`` and a default, so not part of the
    protocol): ``set_mode_ack_command`` (the ``command`` of SET_MODE's
    ACK, default 176; ArduPilot: 11), ``param_index_by_name`` (not None:
    the ``param_index`` of PARAM_VALUE answering a read by name or echoing
    a PARAM_SET; ArduPilot: 65535), ``home_location`` ((lat°, lon°, alt m)
    of GLOBAL_POSITION_INT and HOME_POSITION; default PX4 SITL's),
    ``heartbeat_timeout`` and ``statustext_max_age`` [s] (with
    ``statustext_needs_heartbeat``), ``fixed_interval_ids``.
    """

    # "px4" or "ardupilot".
    autopilot: str
    # HEARTBEAT.autopilot (MAV_AUTOPILOT).
    mav_autopilot: int
    # Where a udpout link replies: "first" (the first datagram's sender,
    # for good) or "last" (the last valid message's).
    udp_peer_policy: str
    # STATUSTEXT only on a link that heard a GCS or onboard-controller
    # HEARTBEAT within ``heartbeat_timeout`` [s] (PX4's STATUSTEXT stream).
    statustext_needs_heartbeat: bool
    # The commander's COMMAND_ACKs go out on every link (PX4), else on the
    # asking link only.
    acks_on_all_links: bool
    # An unknown parameter name gets a PARAM_ERROR (PX4), else no reply.
    param_error_on_unknown: bool
    # Message ids accepted unsigned on a signed link.
    signing_unsigned_ids: frozenset
    # Link name ("offboard", "gcs") → the signing link id.
    signing_link_ids: dict
    # MAV_CMD_*_MESSAGE_INTERVAL's param 1: "nearest" (PX4) or "truncate".
    message_id_rounding: str
    # MAV_RESULT for a message id without a stream, per command kind
    # ("set", "get", "request").
    unknown_message_results: dict
    # The endpoint's MAVLink ids (set by it before starting).
    system_id: int
    component_id: int
    # The last estimate (telemetry) and the last desired (v NED [m/s],
    # yaw rate [rad/s]).
    state: VehicleState
    desired: tuple
    armed: bool

    # HEARTBEAT fields (read each heartbeat) and EXTENDED_SYS_STATE's.
    @property
    def mav_type(self) -> int: ...
    @property
    def base_mode(self) -> int: ...
    @property
    def custom_mode(self) -> int: ...
    @property
    def system_status(self) -> int: ...
    @property
    def landed_state(self) -> int: ...
    @property
    def mode_name(self) -> str: ...

    def default_streams(self, link: str) -> dict:
        """{message name: interval [s] or None} of link "offboard" or
        "gcs"."""

    def sys_status(self) -> dict:
        """Keyword arguments of pymavlink's ``sys_status_encode``."""

    def autopilot_version(self) -> dict:
        """Keyword arguments of ``autopilot_version_encode``."""

    def note_heartbeat(self, now: float, mav_type: int, source):
        """Every peer HEARTBEAT (source = (system, component))."""

    def command_target_ok(self, command, target_system, target_component):
        """False → the vehicle answers MAV_RESULT_FAILED; :data:`NO_ACK`
        → the command is dropped without an answer."""

    def handle_command(self, now: float, command: int, params, source):
        """COMMAND_LONG / COMMAND_INT (params 5-7 are x, y, z of a
        COMMAND_INT) not handled by the vehicle itself: a MAV_RESULT, None
        (→ UNSUPPORTED) or :data:`NO_ACK`."""

    def handle_set_mode(self, now: float, base_mode: int, custom_mode: int,
                        source) -> int:
        """The SET_MODE message: a MAV_RESULT."""

    def set_mode(self, now: float, base_mode: int, main: int, sub: int = 0,
                 **kwargs) -> int:
        """MAV_CMD_DO_SET_MODE's mode change: a MAV_RESULT."""

    def arm(self, now: float, arm: bool, force: bool = False,
            **kwargs) -> int:
        """Arm or disarm: a MAV_RESULT."""

    def handle_setpoint(self, now: float, m) -> bool:
        """A SET_POSITION_TARGET_LOCAL_NED (pymavlink message); True when
        it counted as a set-point."""

    def setpoint(self, now: float, *args, **kwargs) -> bool:
        """The set-point of :meth:`handle_setpoint`, by its fields."""

    def param_ids(self) -> list:
        """The parameter names in wire order (index = position)."""

    def param_get(self, name: str):
        """(wire float, MAV_PARAM_TYPE) or None (the float field as sent:
        PX4 byte-copies an INT32 into it)."""

    def param_set(self, name: str, wire_value: float, param_type: int
                  ) -> str:
        """"set" (echoed with PARAM_VALUE), "unknown" (a PARAM_ERROR when
        ``param_error_on_unknown``) or "rejected" (no reply)."""

    def param_hash(self):
        """uint32 (PARAM_REQUEST_LIST starts with ``_HASH_CHECK``: PX4) or
        None."""

    def param_target_ok(self, target_system, target_component) -> bool:
        """Whether PARAM_* addressed so are for us."""

    def pop_messages(self) -> list:
        """(severity, text) STATUSTEXTs to send."""

    def update(self, state: VehicleState, now: float) -> np.ndarray:
        """The control step: the station's ``base_velocity_command``."""


class StatusTextQueue:
    """The STATUSTEXTs a commander queues for its MAVLink endpoint (the
    newest 32 are kept); the commander owns ``_lock`` and ``_messages``."""

    def pop_messages(self) -> list:
        """(severity, text) STATUSTEXTs queued since the last call."""
        with self._lock:
            messages, self._messages = self._messages, []
        return messages

    def _say(self, severity, text):
        self._messages.append((severity, text))
        del self._messages[:-32]


class ParameterStore:
    """The parameter protocol's side of a commander: ``PARAMETERS`` (name
    → (MAV_PARAM_TYPE, default), the personality's), the live values in
    ``params`` (read by its rules; the commander owns ``_lock``). The
    personality says how a received wire value is stored
    (:meth:`_param_receive`: the value, or None to refuse it) and how a
    stored one is sent (:meth:`_param_wire`)."""

    PARAMETERS: dict = {}
    _lock: threading.RLock

    def param_ids(self) -> list:
        """The parameters in wire order: sorted by name (both autopilots)."""
        return sorted(self.PARAMETERS)

    def param_get(self, name):
        if name not in self.PARAMETERS:
            return None
        return self._param_wire(name), self.PARAMETERS[name][0]

    def param_set(self, name, wire_value: float, param_type: int) -> str:
        if name not in self.PARAMETERS:
            return "unknown"
        stored = self._param_receive(name, wire_value, int(param_type))
        if stored is None:
            return "rejected"
        with self._lock:
            self.params[name] = stored
        return "set"

    def param_hash(self):
        return None

    def _param_wire(self, name) -> float:
        return float(self.params[name])

    def _param_receive(self, name, wire_value: float, param_type: int):
        raise NotImplementedError
