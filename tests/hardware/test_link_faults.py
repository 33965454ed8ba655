"""The autopilot link behind the link fault shim, on an injected clock: a
simulated autopilot streams HEARTBEAT (armed, offboard), ATTITUDE and
LOCAL_POSITION_NED through a :class:`FaultShim` into
:class:`AutopilotLink`, whose send loop is ticked at its set-point rate
by the test. A 2 s blackout fails the link (the failsafe: zero set-points
for good); a reboot of the autopilot (its time_boot_ms back) disengages
it, a single stale message does not; duplicates are dropped before the
telemetry log, which holds every other message once."""

import numpy as np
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


def fly(faults, end, boot_ms=lambda t: 1e3 * t, stale=(), tlog=None):
    """The link (engage off: it follows the armed, offboard vehicle) fed
    through a shim of ``faults`` until ``end`` [s]: ATTITUDE every 10 ms,
    LOCAL_POSITION_NED every 20 ms, HEARTBEAT every 1 s, stamped
    ``boot_ms(t)``; ``stale``: times at which one extra ATTITUDE stamped
    5 s in the past is sent. Returns (link, transport, shim, the phase at
    every tick [(t, phase)], every datagram the vehicle sent)."""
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
        shim.push(data)
        sent.append(data)

    sent, phases, arrived = [], [], []
    stale = sorted(stale)
    for k in range(int(round(end * 1000)) + 1):
        clock.t = t = k * 1e-3
        boot = int(boot_ms(t))
        if k % 1000 == 0:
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
        for data in shim.due():
            arrived.append(data)
            link._receive(data, SENDER)
        if k % 50 == 0:
            # (the command stays fresh: the controller keeps commanding)
            link._command_time = t
            link._tick(t)
            phases.append((t, link.latest().phase))
    fly.arrived = arrived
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
