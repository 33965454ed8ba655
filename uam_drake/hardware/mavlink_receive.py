"""The receiving half of :class:`~uam_drake.hardware.mavlink_link.AutopilotLink`:
datagrams parsed, checked (signature, sender), and their HEARTBEAT,
ATTITUDE, LOCAL_POSITION_NED, COMMAND_ACK and STATUSTEXT taken in under
the link's lock. A mixin: the state it fills is created by
``AutopilotLink.__init__``."""

import logging
import math

from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware.mavlink_commands import (
    StatusText, _progress_text, command_name, logging_level, result_name,
    severity_name)
from uam_drake.hardware.mavlink_signing import CheckMessage

# One logger for the whole link, the name users filter by.
log = logging.getLogger("uam_drake.hardware.mavlink_link")
# time_boot_ms this far back [ms] is a reboot of the autopilot (messages
# of different streams may arrive slightly out of order).
REBOOT_BACKSTEP_MS = 1000
# Consecutive messages that far back make a reboot (that far ahead, a jump
# after a gap): one alone is a stale
# message (a late duplicate, a router's buffer) and is ignored, as MAVROS's
# time synchroniser resets only after consecutive samples far off its
# estimate (mavros sys_time plugin, add_timesync_observation).
REBOOT_CONFIRM = 2
# A message of the autopilot's byte for byte equal to one of its last this
# many is a duplicate (a radio or router sending a frame twice): dropped before
# anything, the telemetry log included, sees it. No true message can be
# one: the same sender's sequence number wraps after 256 of its messages,
# more than the window holds.
DUPLICATE_WINDOW = 128


class LinkReceiver:
    """Receive loop and message handling of the autopilot link."""

    def _parse(self, data: bytes, datagram: bool) -> tuple:
        """(valid messages, count of bad frames) of one datagram (parsed
        with a parser of its own) or stream chunk; never raises."""
        parser = None if datagram else self._stream_parser
        if parser is None:
            parser = mavlink.MAVLink(None)
            parser.robust_parsing = True
            if not datagram:
                self._stream_parser = parser
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:
            self._stream_parser = None
            return [], 1
        good = [m for m in messages if m.get_type() != "BAD_DATA"
                and not m.get_type().startswith("UNKNOWN")]
        return good, len(messages) - len(good)

    def _receive_loop(self):
        transport = self._transport
        while not self._stop.is_set():
            for data, sender in transport.receive(0.05):
                self._receive(data, sender)

    def _receive(self, data: bytes, sender):
        """One datagram (or stream chunk) from ``sender``. Counts as
        rejected: a datagram that gives no message of the autopilot (unless
        the signature check dropped it: counted there), and (streams) each
        bad frame or foreign message. On a signed link every message is
        checked first (:meth:`Signing.check`); a dropped one is never
        used."""
        transport = self._transport
        if not transport.accepts(sender):
            with self._lock:
                self._rejected += 1
            return
        messages, bad = self._parse(data, transport.datagrams)
        parsed = len(messages)
        if self._signing is None:
            # A signed link needs no such filter: a repeated frame repeats
            # its signature's timestamp, and the check below drops it as
            # replayed (counted there).
            messages = self._drop_duplicates(messages)
        if parsed and not messages and not bad:
            return      # only duplicates: dropped, not rejected
        self._record_received(messages)
        used = dropped = 0
        signing = self._signing
        for m in messages:
            try:
                why = "" if signing is None else CheckMessage(signing, m)
                if why:
                    dropped += 1
                    self._signing_drop(why, m)
                    continue
                if (m.get_srcSystem() != self.config.target_system
                        or m.get_srcComponent()
                        != self.config.target_component):
                    bad += 1
                    continue
                transport.pin(sender)
                now = self._clock()
                self._note_sequence(m, now)
                self._handle(m, now)
                self._note_boot_time(m)
                used += 1
            except Exception:   # a malformed field
                bad += 1
        if transport.datagrams:
            bad = 0 if used or dropped else 1
        if bad:
            with self._lock:
                self._rejected += bad

    def _signing_drop(self, why: str, m):
        """An event on the first drop of each kind (the rest are only
        counted)."""
        if self._signing.counts.get(why) == 1:
            self._event(f"signing: dropped {m.get_type()} from "
                        f"{m.get_srcSystem()}/{m.get_srcComponent()} "
                        f"({why}); further drops are counted in "
                        f"hardware.status")

    def _drop_duplicates(self, messages) -> list:
        """``messages`` without the autopilot's byte-identical repeats of
        its last DUPLICATE_WINDOW (counted in ``_duplicates``; another
        sender's are rejected anyway)."""
        kept = []
        recent = self._recent_frames
        ids = (self.config.target_system, self.config.target_component)
        for m in messages:
            if (m.get_srcSystem(), m.get_srcComponent()) != ids:
                kept.append(m)
                continue
            frame = bytes(m.get_msgbuf())
            if frame in recent:
                with self._lock:
                    self._duplicates += 1
                continue
            recent.append(frame)
            kept.append(m)
        return kept

    def _record_received(self, messages):
        """Counts (and records in the telemetry log) every valid message
        received, whoever sent it."""
        if not messages:
            return
        tlog = self._tlog
        if tlog is not None:
            for m in messages:
                tlog.record(bytes(m.get_msgbuf()), sent=False)
        with self._lock:
            self._messages_received += len(messages)

    def _note_sequence(self, m, now: float):
        """Counts the autopilot's messages lost on the way from the gaps
        in their sequence numbers. Not RADIO_STATUS: a telemetry radio
        may send it in the autopilot's name with its own numbering, and it
        says nothing of the other end (QGroundControl leaves it out of the
        link's liveness for that reason: VehicleLinkManager.cc,
        ``mavlinkMessageReceived``)."""
        if m.get_type() == "RADIO_STATUS":
            return
        with self._lock:
            self._sequence_loss.add(m.get_seq(), now)

    def _note_boot_time(self, m):
        """The autopilot's clock from a message of the autopilot's that
        has ``time_boot_ms``; REBOOT_CONFIRM consecutive messages more
        than REBOOT_BACKSTEP_MS behind the newest are a reboot (counted in
        ``_reboots``: the link disengages, :func:`link_step`), as many
        ahead a jump of the clock (a gap in the link)."""
        boot = getattr(m, "time_boot_ms", None)
        if boot is None:
            return
        boot = int(boot)
        arrival = self._wall_clock()
        kind = m.get_type()
        rebooted = None
        with self._lock:
            newest = None if self._time_boot is None else self._time_boot[0]
            previous = self._previous_boot_ms
            if (previous is not None and newest is not None
                    and newest + REBOOT_BACKSTEP_MS < boot
                    <= previous + REBOOT_BACKSTEP_MS):
                return      # sent before the reboot, arriving late
            if newest is not None and abs(boot - newest) > REBOOT_BACKSTEP_MS:
                # Far from the newest: back (a reboot) or ahead (after a
                # gap) only when the next messages agree; alone it is a
                # stale or stray message and leaves the clock as it was.
                back = boot < newest
                way, count = self._clock_jumps
                count = count + 1 if way == back else 1
                self._clock_jumps = (back, count)
                if count < REBOOT_CONFIRM:
                    return
                if back:
                    rebooted = int(newest)
                    self._previous_boot_ms = newest
                    self._reboots += 1
                    self._reboot_text = (
                        f"autopilot rebooted: time_boot_ms went back from "
                        f"{rebooted} to {boot} ms")
                    self._boot_unix = math.nan
                    self._attitude_boot = self._position_boot = math.nan
            self._clock_jumps = (None, 0)
            self._time_boot = (float(boot), arrival)
            # The autopilot's clock runs at the link clock's speed-up (a
            # SITL at --speedup N): its boot on the epoch clock is
            # arrival − time_boot_ms / N.
            offset = arrival - 1e-3 * boot / getattr(self._clock, "speedup",
                                                      1.0)
            if not offset >= self._boot_unix:     # NaN too
                self._boot_unix = offset
            if kind == "ATTITUDE":
                self._attitude_boot = float(boot)
            elif kind == "LOCAL_POSITION_NED":
                self._position_boot = float(boot)
        if rebooted is not None:
            log.warning("%s", self._reboot_text)
            self._event(self._reboot_text)

    def _handle(self, m, now: float):
        kind = m.get_type()
        with self._lock:
            if kind == "HEARTBEAT":
                self._heartbeat = (now, int(m.base_mode), int(m.custom_mode))
            elif kind == "ATTITUDE":
                rpy = (float(m.roll), float(m.pitch), float(m.yaw))
                rates = (float(m.rollspeed), float(m.pitchspeed),
                         float(m.yawspeed))
                if not all(map(math.isfinite, rpy + rates)):
                    self._rejected += 1
                    return
                self._attitude = (now, rpy, rates)
                self._attitude_rate.add(now)
            elif kind == "LOCAL_POSITION_NED":
                p = (float(m.x), float(m.y), float(m.z))
                v = (float(m.vx), float(m.vy), float(m.vz))
                if not all(map(math.isfinite, p + v)):
                    self._rejected += 1
                    return
                self._position = (now, p, v)
                self._position_rate.add(now)
            elif kind == "COMMAND_ACK":
                # Only the acks addressed to us (0: the sender left the
                # MAVLink 2 target fields out).
                if (getattr(m, "target_system", 0) not in
                        (0, self.config.source_system)
                        or getattr(m, "target_component", 0) not in
                        (0, self.config.source_component)):
                    return
                self._on_ack(int(m.command), int(m.result),
                             int(getattr(m, "progress", 0) or 0), now)
            elif kind == "PARAM_VALUE":
                name = m.param_id
                if isinstance(name, bytes):
                    name = name.decode("ascii", "replace")
                self.parameters[str(name).rstrip("\x00")] = float(
                    m.param_value)
            elif kind == "STATUSTEXT":
                raw = getattr(m, "_text_raw", None)
                if raw is None:
                    raw = str(m.text).encode("utf-8")
                for text in self._assembler.add(
                        int(m.severity), raw, int(getattr(m, "id", 0) or 0),
                        int(getattr(m, "chunk_seq", 0) or 0), now):
                    self._on_statustext(text)
            else:
                return
            self._received += 1

    def _on_statustext(self, text: StatusText):
        """Logs a (reassembled) STATUSTEXT: module logger, events, the
        list (under the lock)."""
        self.statustexts.append(text)
        self._recent_texts.append(text)
        name = severity_name(text.severity)
        log.log(logging_level(text.severity), "autopilot STATUSTEXT %s: %s",
                name, text.display)
        self._event(f"STATUSTEXT {name}: {text.display}")

    def _on_ack(self, command: int, result: int, progress: int, now: float):
        """A COMMAND_ACK for us (under the lock): settles the pending
        command; a refusal is explained once the STATUSTEXTs around it
        are in (:meth:`_service`)."""
        entry, final = self._tracker.ack(command, result, progress, now)
        if not final:
            if entry is not None and entry.in_progress_since == now:
                self._event(f"{command_name(command)} in progress"
                            + _progress_text(progress))
            if command == mavlink.MAV_CMD_NAV_TAKEOFF:
                self._takeoff_result = result
            return
        if entry is not None and entry.in_progress_since is not None:
            self._event(f"{command_name(command)} finished after "
                        f"{now - entry.in_progress_since:.1f} s in "
                        f"progress: {result_name(result)}")
        if result == mavlink.MAV_RESULT_ACCEPTED:
            if command == mavlink.MAV_CMD_NAV_TAKEOFF:
                self._takeoff_result = result
            return
        self._denials.append((now, command, result))
