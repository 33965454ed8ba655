"""The autopilot link behind the link fault shim, on an injected clock: a
simulated autopilot streams HEARTBEAT (armed, offboard), ATTITUDE and
LOCAL_POSITION_NED through a :class:`FaultShim` into
:class:`AutopilotLink`, whose send loop is ticked at its set-point rate by
the test. At 20 % loss the link stays engaged for minutes; heartbeats that
stop fail it within their limit (3 s on a clean link, 6.5–7.5 s at 20 %
loss); a 2 s blackout fails it within the attitude timeout (the failsafe:
zero set-points for good); a reboot of the autopilot (its time_boot_ms
back) disengages it, a single stale message does not; duplicates are
dropped before the telemetry log, which holds every other message once."""

import math
import re

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware import mavlink_link as ml
from uam_drake.hardware.mavlink_faults import FaultShim, LinkFaults
from uam_drake.hardware.mavlink_transport import TelemetryLog

from hardware.fakes import ARMED, CUSTOM, PX4_OFFBOARD, link_config

SENDER = ("127.0.0.1", 14580)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class Transport:
    """What the link sends, kept with the clock's time."""

    datagrams = True
    peer = SENDER

    def __init__(self, clock):
        self.clock = clock
        self.sent = []

    def send(self, data):
        self.sent.append((self.clock.t, bytes(data)))
        return True

    def accepts(self, sender):
        return True

    def pin(self, sender):
        pass

    def close(self):
        pass


def _sent(transport, kind):
    parser = mavlink.MAVLink(None)
    return [(t, m) for t, d in transport.sent
            for m in parser.parse_buffer(d) or [] if m.get_type() == kind]


def fly(faults, end, boot_ms=lambda t: 1e3 * t, stale=(), tlog=None,
        heartbeats_until=math.inf):
    """The link (engage off: it follows the armed, offboard vehicle) fed
    through a shim of ``faults`` until ``end`` [s]: ATTITUDE every 10 ms,
    LOCAL_POSITION_NED every 20 ms, HEARTBEAT every 1 s (none from
    ``heartbeats_until`` on: the autopilot stops them, its sequence number
    goes on with the rest), stamped ``boot_ms(t)``; ``stale``: times at
    which one extra ATTITUDE stamped 5 s in the past is sent. Returns
    (link, transport, shim, the phase at every tick [(t, phase)], every
    datagram the vehicle sent); ``fly.arrived`` holds every datagram
    delivered, ``fly.order`` their places in the sent list and
    ``fly.heartbeats_arrived`` the times the heartbeats arrived."""
    clock = Clock()
    transport = Transport(clock)
    link = ml.AutopilotLink(link_config(engage=False), transport=transport,
                            clock=clock, wall_clock=clock)
    if tlog is not None:
        link.set_telemetry_log(tlog)
    link.command([0.3, 0.0, 0.0, 0.0])
    shim = FaultShim(faults, clock)
    mav = mavlink.MAVLink(None, 1, 1)

    def send(message):
        data = bytes(message.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        shim.push((len(sent), data))
        sent.append(data)

    sent, phases, arrived, order, beats = [], [], [], [], []
    stale = sorted(stale)
    for k in range(int(round(end * 1000)) + 1):
        clock.t = t = k * 1e-3
        boot = int(boot_ms(t))
        if k % 1000 == 0 and t < heartbeats_until:
            send(mav.heartbeat_encode(2, 12, CUSTOM | ARMED, PX4_OFFBOARD,
                                      4))
        if k % 10 == 0:
            send(mav.attitude_encode(boot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        if k % 20 == 0:
            send(mav.local_position_ned_encode(boot, 0.0, 0.0, -1.0, 0.0,
                                               0.0, 0.0))
        if stale and t >= stale[0]:
            stale.pop(0)
            send(mav.attitude_encode(max(boot - 5000, 0), 0.0, 0.0, 0.0,
                                     0.0, 0.0, 0.0))
        for i, data in shim.due():
            arrived.append(data)
            order.append(i)
            if int.from_bytes(data[7:10], "little") == 0:    # HEARTBEAT
                beats.append(t)
            link._receive(data, SENDER)
        if k % 50 == 0:
            # (the command stays fresh: the controller keeps commanding)
            link._command_time = t
            link._tick(t)
            phases.append((t, link.latest().phase))
    fly.arrived = arrived
    fly.heartbeats_arrived = beats
    fly.order = order
    return link, transport, shim, phases, sent


def _nonzero(m):
    return abs(m.vx) + abs(m.vy) + abs(m.vz) + abs(m.yaw_rate) > 0


LOSSY = dict(loss=0.2, delay=0.05, jitter=0.03, seed=1)


def test_a_lossy_delayed_link_stays_engaged_and_a_2_s_blackout_fails_it():
    link, transport, shim, phases, _ = fly(
        LinkFaults(**LOSSY, blackouts=[(5.0, 7.0)]), end=10.0)
    config = link.config
    engaged = [t for t, p in phases if p == ml.ENGAGED]
    failed = [t for t, p in phases if p == ml.FAILED]
    # 20 % loss, 50 ± 30 ms: engaged from the first heartbeat to the
    # blackout, never unhealthy before it.
    assert engaged and engaged[0] <= 0.2
    assert all(p == ml.ENGAGED for t, p in phases if 0.2 <= t < 5.0)
    # The last ATTITUDE sent before the blackout arrives at most 80 ms
    # later; the link fails once it is attitude_timeout old, at the next
    # tick (50 ms), and stays failed after the link is back.
    assert failed and 5.0 < failed[0] <= (
        5.0 + 0.08 + config.attitude_timeout + 0.05)
    assert all(p == ml.FAILED for t, p in phases if t >= failed[0])
    assert "ATTITUDE stale" in link.latest().reason
    assert not link.latest().healthy
    setpoints = _sent(transport, "SET_POSITION_TARGET_LOCAL_NED")
    assert any(_nonzero(m) for t, m in setpoints if t < 5.0)
    after = [m for t, m in setpoints if t >= failed[0]]
    # The failsafe: zero set-points streamed to the end, no command.
    assert len(after) > 50 and not any(_nonzero(m) for m in after)
    assert not [m for t, m in _sent(transport, "COMMAND_LONG")
                if m.command in ml.ENGAGE_COMMANDS]
    assert shim.stats["blacked_out"] == 2 * (100 + 50) + 2


def test_a_20_percent_lossy_link_with_fresh_attitude_stays_engaged():
    """Five minutes at 20 % loss, 50 ± 30 ms: heartbeats go missing three
    and more in a row (the fixed 3 s timeout would have failed the link),
    the ATTITUDE stream stays fresh, and the link stays engaged: its
    heartbeat limit follows the loss it measures."""
    faults = LinkFaults(loss=0.2, delay=0.05, jitter=0.03, seed=4)
    link, transport, _, phases, sent = fly(faults, end=300.0)
    config = link.config
    assert all(p == ml.ENGAGED for t, p in phases if t >= 0.2), (
        link.latest().reason)
    snap = link.latest()
    assert snap.healthy and snap.engaged
    gaps = np.diff(fly.heartbeats_arrived)
    assert gaps.max() > config.heartbeat_timeout + 0.5, gaps.max()
    # The loss it measured from the sequence numbers: the vehicle's
    # datagrams that never arrived, sent after the first that did and
    # before the newest (the shim's own record), less at most one for each
    # sent before the first and arriving after it (taken for late ones of
    # a gap); 20 % of all (binomial, 5 σ); and over its last 10 s.
    order = fly.order
    assert order != sorted(order)       # the jitter reorders some
    first = order[0]
    lost = max(order) - first + 1 - sum(1 for i in order if i >= first)
    early = sum(1 for i in order if i < first)
    assert lost - early <= snap.messages_lost <= lost, (snap.messages_lost,
                                                        lost, early)
    n = len(sent)
    assert abs(snap.message_loss_total - 0.2) < 5 * math.sqrt(0.16 / n)
    assert abs(snap.message_loss - 0.2) < 5 * math.sqrt(0.16 / 1500)
    assert snap.heartbeat_limit == ml.heartbeat_limit(config,
                                                      snap.message_loss)
    assert 5.5 <= snap.heartbeat_limit <= 7.5
    assert gaps.max() < snap.heartbeat_limit
    setpoints = _sent(transport, "SET_POSITION_TARGET_LOCAL_NED")
    assert setpoints and _nonzero(setpoints[-1][1])


@pytest.mark.parametrize("loss", [0.0, 0.2])
def test_heartbeats_gone_fail_the_link_within_their_limit(loss):
    """The autopilot stops its heartbeat at 20 s (the rest streams on):
    the link fails once the last heartbeat that arrived is older than the
    limit at the measured loss — heartbeat_timeout (3 s) on a clean link,
    6.5–7.5 s at 20 % — at the next tick (50 ms), and stays failed."""
    faults = LinkFaults(loss=loss, delay=0.05, jitter=0.03, seed=5)
    link, transport, _, phases, _ = fly(faults, end=32.0,
                                        heartbeats_until=20.0)
    last = fly.heartbeats_arrived[-1]
    assert 15.0 < last < 20.1
    failed = [t for t, p in phases if p == ml.FAILED]
    assert failed and all(p == ml.FAILED for t, p in phases
                          if t >= failed[0])
    assert all(p == ml.ENGAGED for t, p in phases if 0.2 <= t < failed[0])
    reason = link.latest().reason
    assert "heartbeat lost" in reason, reason
    limit = float(re.search(r"> ([0-9.]+) s at", reason).group(1))
    expected = ((link.config.heartbeat_timeout,) if loss == 0.0
                else (6.5, 7.5))
    assert limit in expected, reason
    assert limit < failed[0] - last <= limit + 0.05 + 1e-6
    after = [m for t, m in _sent(transport, "SET_POSITION_TARGET_LOCAL_NED")
             if t >= failed[0]]
    assert after and not any(_nonzero(m) for m in after)


def _restart_at(t_boot):
    """time_boot_ms of a vehicle that boots again at ``t_boot`` [s] (its
    clock restarts from 0)."""
    return lambda t: 1e3 * (t + 100.0 if t < t_boot else t - t_boot)


def test_a_rebooted_autopilot_disengages_the_link_a_stale_message_not():
    link, transport, _, phases, _ = fly(
        LinkFaults(**LOSSY, reorder=0.1, duplicate=0.1),
        end=6.0, boot_ms=_restart_at(4.0),
        stale=[1.5, 2.0, 2.5, 3.0, 3.5])
    # The reorders, duplicates and the stale messages (5 s back, alone)
    # change nothing before the restart.
    assert all(p == ml.ENGAGED for t, p in phases if 0.2 <= t < 4.0)
    assert link.latest().reboots == 1
    disengaged = [t for t, p in phases if p == ml.DISENGAGED]
    # The first two messages of the new boot arrive within 80 ms + 10 ms.
    assert disengaged and 4.0 < disengaged[0] <= 4.0 + 0.09 + 0.05
    assert all(p == ml.DISENGAGED for t, p in phases if t >= disengaged[0])
    snap = link.latest()
    assert "rebooted" in snap.reason and snap.healthy
    assert any("rebooted" in text for _, text in link.events)
    after = [m for t, m in _sent(transport, "SET_POSITION_TARGET_LOCAL_NED")
             if t >= disengaged[0]]
    assert after and not any(_nonzero(m) for m in after)
    # The boot-time estimate starts again from the new boot.
    assert snap.time_boot_ms < 2100


def test_the_telemetry_log_holds_each_message_once_in_arrival_order(
        tmp_path):
    tlog = TelemetryLog(tmp_path / "flight.tlog", background=False,
                        fsync=False)
    faults = LinkFaults(loss=0.1, delay=0.05, jitter=0.03, duplicate=0.2,
                        reorder=0.2, seed=2)
    link, transport, shim, _, sent = fly(faults, end=3.0, tlog=tlog)
    link.stop()
    tlog.close()
    log = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
    received, sent_logged = [], []
    while True:
        m = log.recv_match()
        if m is None:
            break
        frame = bytes(m.get_msgbuf())
        (received if m.get_srcSystem() == 1 and m.get_srcComponent() == 1
         else sent_logged).append(frame)
    log.close()
    s = shim.stats
    assert s["duplicated"] > 50 and s["reordered"] > 50
    # Every message that arrived, once, at its first arrival: none lost,
    # no duplicate, the reordered ones where they arrived.
    first = list(dict.fromkeys(fly.arrived))
    assert received == first
    assert link.latest().duplicates == len(fly.arrived) - len(first) > 50
    order = [sent.index(f) for f in received]
    assert order != sorted(order)
    # Everything the link sent, once, in order.
    assert sent_logged == [d for _, d in transport.sent]
