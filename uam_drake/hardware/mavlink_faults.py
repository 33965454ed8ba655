"""Link faults for the autopilot link, seeded: datagrams lost, delayed
(with jitter), duplicated and reordered, and blackouts — for tests and for
``uam-drake sitl --link-loss P --link-delay MS --link-jitter MS
--link-duplicate P --link-reorder P --link-seed N``.

- :class:`LinkFaults` — what to inject (its ``check`` names a bad value);
- :class:`FaultShim` — one direction of a link: :meth:`FaultShim.push`
  decides each datagram's fate from the seeded generator and
  :meth:`FaultShim.due` hands out those whose time has come, in delivery
  order, on an injected clock;
- :class:`FaultyTransport` — a transport of
  :mod:`uam_drake.hardware.mavlink_transport` behind a shim each way.

A datagram is lost with probability ``loss`` (and always within a
blackout); a kept one is delivered after ``delay`` plus a uniform draw in
±``jitter`` (never before it was sent), once more (at its own delay draw)
with probability ``duplicate``, and with probability ``reorder`` it is
held back until the next kept datagram has been delivered (at most
``REORDER_HOLD`` longer), so the two arrive swapped.
"""

import heapq
import math
import random
import threading
import time
from dataclasses import dataclass, field

# The longest a reordered datagram waits for a successor to overtake it [s].
REORDER_HOLD = 0.1


@dataclass
class LinkFaults:
    """The faults of one link (both directions draw from their own streams
    of one seed)."""

    # Probability that a datagram is lost [0, 1).
    loss: float = 0.0
    # Mean one-way delay [s].
    delay: float = 0.0
    # Half-width of the uniform delay jitter [s] (a delay drawn under zero
    # is zero: a datagram never arrives before it was sent).
    jitter: float = 0.0
    # Probability that a datagram is delivered twice [0, 1].
    duplicate: float = 0.0
    # Probability that a datagram is held back behind the next [0, 1].
    reorder: float = 0.0
    # Seed of the draws.
    seed: int = 0
    # Blackouts: (start, end) on the shim's clock [s]; everything sent in
    # one is lost.
    blackouts: list = field(default_factory=list)

    def active(self) -> bool:
        return bool(self.loss or self.delay or self.jitter or self.duplicate
                    or self.reorder or self.blackouts)

    def check(self, names: dict = None):
        """Raises ValueError naming the setting (``names``: field → the
        name to show, e.g. the CLI flag) of a value out of range."""
        names = names or {}
        for key, top in (("loss", 1.0), ("duplicate", 1.0),
                         ("reorder", 1.0)):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and 0.0 <= value <= top) or (key == "loss"
                                                 and value >= 1.0):
                bound = "[0, 1)" if key == "loss" else "[0, 1]"
                raise ValueError(f"{names.get(key, key)} must be a "
                                 f"probability in {bound}, got {value!r}")
        for key in ("delay", "jitter"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and 0.0 <= value <= 60.0):
                raise ValueError(f"{names.get(key, key)} must be a time "
                                 f"in [0, 60 s], got {value!r}")
        for start, end in self.blackouts:
            if not (math.isfinite(start) and math.isfinite(end)
                    and end >= start):
                raise ValueError(f"{names.get('blackouts', 'blackouts')}: "
                                 f"({start!r}, {end!r}) is not an interval")


class FaultShim:
    """One direction of a faulty link (see the module docstring). Not
    thread-safe by itself: :class:`FaultyTransport` locks around it.

    Attributes: ``stats`` — pushed, lost (drawn), blacked_out, duplicated,
    reordered, delivered."""

    def __init__(self, faults: LinkFaults, clock=time.monotonic,
                 stream: int = 0):
        faults.check()
        self.faults = faults
        self.clock = clock
        self._rng = random.Random((int(faults.seed) << 8) + int(stream))
        self._heap = []          # [due, order, item, live]
        self._order = 0
        self._held = None        # the reordered entry waiting to be passed
        self.stats = dict(pushed=0, lost=0, blacked_out=0, duplicated=0,
                          reordered=0, delivered=0)

    def _delay(self) -> float:
        f = self.faults
        d = f.delay + (self._rng.uniform(-f.jitter, f.jitter) if f.jitter
                       else 0.0)
        return max(d, 0.0)

    def _enqueue(self, due, item) -> list:
        entry = [due, self._order, item, True]
        self._order += 1
        heapq.heappush(self._heap, entry)
        return entry

    def push(self, item, now: float = None):
        """A datagram sent at ``now`` (default: the clock)."""
        now = self.clock() if now is None else now
        f = self.faults
        self.stats["pushed"] += 1
        # Every draw is made for every datagram, so one fault's rate does
        # not change the others' draws.
        lost = self._rng.random() < f.loss
        duplicate = self._rng.random() < f.duplicate
        reorder = self._rng.random() < f.reorder
        delays = (self._delay(), self._delay())
        if any(start <= now < end for start, end in f.blackouts):
            self.stats["blacked_out"] += 1
            return
        if lost:
            self.stats["lost"] += 1
            return
        due = now + delays[0]
        if self._held is not None:
            # This one overtakes the held one, which follows it at once.
            held, held_due = self._held
            self._held = None
            held[3] = False
            self._enqueue(due, item)
            self._enqueue(max(held_due, due), held[2])
        elif reorder:
            self.stats["reordered"] += 1
            self._held = (self._enqueue(due + REORDER_HOLD, item), due)
        else:
            self._enqueue(due, item)
        if duplicate:
            self.stats["duplicated"] += 1
            self._enqueue(now + delays[1], item)

    def next_due(self):
        """The next delivery time, or None."""
        while self._heap and not self._heap[0][3]:
            heapq.heappop(self._heap)
        return self._heap[0][0] if self._heap else None

    def due(self, now: float = None) -> list:
        """The datagrams due by ``now``, in delivery order."""
        now = self.clock() if now is None else now
        out = []
        while self._heap and (self._heap[0][0] <= now
                              or not self._heap[0][3]):
            entry = heapq.heappop(self._heap)
            if not entry[3]:
                continue
            if self._held is not None and entry is self._held[0]:
                self._held = None       # nothing overtook it in time
            out.append(entry[2])
        self.stats["delivered"] += len(out)
        return out


class FaultyTransport:
    """A transport (``UdpTransport``, ``TcpTransport``, …) behind a
    :class:`FaultShim` each way: what is sent goes out when due (a thread
    delivers it), what is received is handed out when due. The rest of the
    transport's interface passes through."""

    def __init__(self, transport, faults: LinkFaults, clock=time.monotonic):
        self._transport = transport
        self.datagrams = transport.datagrams
        self._out = FaultShim(faults, clock, stream=1)
        self._in = FaultShim(faults, clock, stream=2)
        self._clock = clock
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._deliver,
                                        name="link-faults", daemon=True)
        self._thread.start()

    @property
    def stats(self) -> dict:
        with self._lock:
            return dict(sent=dict(self._out.stats),
                        received=dict(self._in.stats))

    def __getattr__(self, name):
        return getattr(self._transport, name)

    def send(self, data: bytes) -> bool:
        with self._lock:
            self._out.push(bytes(data))
        self._wake.set()
        return True

    def _deliver(self):
        while not self._stop.is_set():
            with self._lock:
                items = self._out.due()
                due = self._out.next_due()
            for data in items:
                self._transport.send(data)
            wait = 0.05 if due is None else min(max(due - self._clock(),
                                                    0.0), 0.05)
            self._wake.wait(wait)
            self._wake.clear()

    def receive(self, timeout: float) -> list:
        end = self._clock() + timeout
        while True:
            with self._lock:
                ready = self._in.due()
                due = self._in.next_due()
            if ready:
                return ready
            left = end - self._clock()
            if due is not None:
                left = min(left, max(due - self._clock(), 0.0))
            got = self._transport.receive(max(left, 0.0))
            if got:
                with self._lock:
                    for item in got:
                        self._in.push(item)
            elif self._clock() >= end:
                with self._lock:
                    return self._in.due()

    def close(self):
        self._stop.set()
        self._wake.set()
        self._thread.join(1.0)
        self._transport.close()
