"""The link fault shim (uam_drake.hardware.mavlink_faults): its statistics
against what was asked — loss, delay and jitter, duplicates, order,
blackouts — on an injected clock, then on loopback UDP through a
transport and through the SITL's MAVLink endpoint, and the ``sitl
--link-*`` flags. Bounds are binomial (4 σ) around the asked rates."""

import argparse
import math
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware.mavlink_faults import (
    REORDER_HOLD, FaultShim, FaultyTransport, LinkFaults)
from uam_drake.hardware.mavlink_transport import UdpTransport
from uam_drake.sitl.cli import AddSitlArguments, SitlLinkFaults


def _within(count, n, p, sigmas=4.0):
    return abs(count - n * p) <= sigmas * math.sqrt(n * p * (1 - p)) + 1


def _run(shim, n, spacing=0.001, step=0.0005, tail=1.0):
    """Pushes 0..n-1 every ``spacing`` [s] of the shim's clock and polls
    every ``step``; returns [(item, push time, delivery time)] in delivery
    order."""
    sent, out = {}, []
    t, k = 0.0, 0
    end = n * spacing + tail
    while t <= end:
        while k < n and k * spacing <= t + 1e-12:
            sent[k] = k * spacing
            shim.push(k, now=k * spacing)
            k += 1
        for item in shim.due(now=t):
            out.append((item, sent[item], t))
        t += step
    return out


def test_loss_and_duplicates_at_the_asked_rates():
    n = 20000
    shim = FaultShim(LinkFaults(loss=0.2, duplicate=0.1, seed=3))
    out = _run(shim, n)
    s = shim.stats
    # (a lost datagram's duplicate is lost with it: 0.1 of the kept 0.8)
    assert _within(s["lost"], n, 0.2)
    assert _within(s["duplicated"], n, 0.1 * 0.8)
    items = [item for item, _, _ in out]
    unique = set(items)
    # Each kept datagram once, each duplicated one twice, the lost never.
    assert len(unique) == n - s["lost"]
    assert len(items) - len(unique) == s["duplicated"]
    assert s["delivered"] == len(items)


def test_delay_and_jitter_follow_the_asked_distribution():
    n = 4000
    shim = FaultShim(LinkFaults(delay=0.05, jitter=0.03, seed=1))
    out = _run(shim, n, step=0.0001)
    delays = np.array([t - t0 for _, t0, t in out])
    assert len(delays) == n
    # Uniform on [0.02, 0.08] (polled every 0.1 ms): mean 0.05, standard
    # deviation 0.06/√12 = 0.0173.
    assert delays.min() >= 0.02 - 1e-9 and delays.max() <= 0.08 + 1e-4
    assert delays.mean() == pytest.approx(0.05, abs=4 * 0.0173 / math.sqrt(n))
    assert delays.std() == pytest.approx(0.06 / math.sqrt(12), rel=0.05)
    # A delay drawn under zero is zero (never before it was sent).
    shim = FaultShim(LinkFaults(delay=0.01, jitter=0.03, seed=2))
    out = _run(shim, 2000, step=0.0001)
    delays = np.array([t - t0 for _, t0, t in out])
    assert delays.min() >= 0.0
    assert np.mean(delays < 1e-4) == pytest.approx(1 / 3, abs=0.05)


def test_reorder_swaps_a_datagram_with_the_next():
    n = 20000
    shim = FaultShim(LinkFaults(reorder=0.1, seed=5))
    items = [item for item, _, _ in _run(shim, n)]
    assert sorted(items) == list(range(n))
    inversions = sum(1 for a, b in zip(items, items[1:]) if b < a)
    # Each held datagram comes right after the one that overtook it.
    assert inversions == shim.stats["reordered"]
    assert _within(inversions, n, 0.1 * (1 - 0.1), sigmas=5)
    # Nothing to overtake it: held at most REORDER_HOLD.
    shim = FaultShim(LinkFaults(reorder=0.999999, seed=0))
    shim.push("only", now=0.0)
    assert shim.due(now=REORDER_HOLD - 1e-6) == []
    assert shim.due(now=REORDER_HOLD) == ["only"]


def test_blackout_loses_everything_sent_in_it_and_nothing_else():
    shim = FaultShim(LinkFaults(blackouts=[(1.0, 3.0)]))
    out = _run(shim, 4000)
    items = {item for item, _, _ in out}
    assert items == set(range(1000)) | set(range(3000, 4000))
    assert shim.stats["blacked_out"] == 2000


def test_seeded():
    def draw(seed):
        shim = FaultShim(LinkFaults(loss=0.3, jitter=0.01, delay=0.01,
                                    seed=seed))
        return [(i, round(t, 6)) for i, _, t in _run(shim, 500)]
    assert draw(7) == draw(7) != draw(8)


@pytest.mark.parametrize("bad", [dict(loss=1.0), dict(loss=-0.1),
                                 dict(duplicate=math.nan),
                                 dict(delay=-1.0), dict(jitter=math.inf),
                                 dict(blackouts=[(2.0, 1.0)])])
def test_bad_faults_are_refused_by_name(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        FaultShim(LinkFaults(**bad))


# -- on loopback ---------------------------------------------------------------

def test_loopback_transport_counts_match_the_shim_and_the_rates():
    receiver = UdpTransport("udpin", ("127.0.0.1", 0))
    receiver._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    sender = FaultyTransport(
        UdpTransport("udpout", receiver.local_address),
        LinkFaults(loss=0.2, duplicate=0.1, reorder=0.1, seed=11))
    n = 1500
    got = []
    try:
        for k in range(n):
            sender.send(k.to_bytes(4, "big"))
            if k % 20 == 19:
                # (drained as it goes: a socket buffer never overflows)
                got += receiver.receive(0.002)
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            batch = receiver.receive(0.3)
            if not batch and sender.stats["sent"]["delivered"] + \
                    sender.stats["sent"]["lost"] >= n:
                break
            got += batch
        got += receiver.receive(0.2)
    finally:
        stats = sender.stats["sent"]
        sender.close()
        receiver.close()
    items = [int.from_bytes(data, "big") for data, _ in got]
    assert stats["pushed"] == n
    assert len(items) == stats["delivered"]          # loopback loses none
    assert len(set(items)) == n - stats["lost"]
    assert len(items) - len(set(items)) == stats["duplicated"]
    assert _within(stats["lost"], n, 0.2)
    assert _within(stats["duplicated"], n, 0.1 * 0.8)
    first = []
    seen = set()
    for item in items:
        if item not in seen:
            seen.add(item)
            first.append(item)
    inversions = sum(1 for a, b in zip(first, first[1:]) if b < a)
    # A held datagram arrives after the one that overtook it, unless its
    # own duplicate (sent at once) came first.
    assert 0.7 * stats["reordered"] <= inversions <= stats["reordered"]
    assert _within(stats["reordered"], n, 0.1 * 0.8, sigmas=5)


def test_sitl_endpoint_through_the_shim_answers_at_the_kept_rate():
    """PARAM_REQUEST_READs to the SITL's endpoint with 30 % loss each way:
    (0.7)² of them are answered."""
    from uam_drake.sitl.mavlink_endpoint import MavlinkVehicle
    from uam_drake.sitl.px4 import Px4Commander
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(0.5)
    commander = Px4Commander(now=time.monotonic())
    endpoint = MavlinkVehicle(
        commander, f"udpout:127.0.0.1:{client.getsockname()[1]}",
        link_faults=LinkFaults(loss=0.3, seed=4))
    n = 300
    encoder = mavlink.MAVLink(None, 255, 190)
    parser = mavlink.MAVLink(None)
    answers = 0
    try:
        endpoint.start()
        for k in range(n):
            client.sendto(encoder.param_request_read_encode(
                1, 1, b"COM_OF_LOSS_T", -1).pack(encoder),
                endpoint.local_address)
            if k % 20 == 19:
                time.sleep(0.01)      # (pacing, not a timing assertion)
        # (the telemetry streams on: stop 0.5 s after the last answer)
        end, quiet = time.monotonic() + 5.0, time.monotonic() + 0.5
        while time.monotonic() < min(end, quiet):
            try:
                data = client.recv(65535)
            except socket.timeout:
                break
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "PARAM_VALUE":
                    answers += 1
                    quiet = time.monotonic() + 0.5
    finally:
        endpoint.stop()
        client.close()
    shims = endpoint.links["offboard"]
    assert shims.faults_in.stats["pushed"] == n
    kept_in = n - shims.faults_in.stats["lost"]
    assert _within(kept_in, n, 0.7)
    assert _within(answers, kept_in, 0.7)


def test_sitl_link_flags():
    parser = argparse.ArgumentParser()
    AddSitlArguments(parser)
    assert SitlLinkFaults(parser.parse_args([])) is None
    faults = SitlLinkFaults(parser.parse_args(
        ["--link-loss", "0.2", "--link-delay", "50", "--link-jitter", "30",
         "--link-duplicate", "0.01", "--link-reorder", "0.02",
         "--link-seed", "9"]))
    assert (faults.loss, faults.delay, faults.jitter, faults.duplicate,
            faults.reorder, faults.seed) == (0.2, 0.05, 0.03, 0.01, 0.02, 9)
    for flag, value in (("--link-loss", "1"), ("--link-loss", "nan"),
                        ("--link-delay", "-5"), ("--link-jitter", "x"),
                        ("--link-reorder", "2")):
        with pytest.raises(SystemExit) as e:
            parser.parse_args([flag, value])
        assert e.value.code == 2
