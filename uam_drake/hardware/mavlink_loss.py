"""The autopilot's message loss, measured from MAVLink's 8-bit sequence
number: :class:`SequenceLoss` (pure; the caller gives the times). Every
message a sender emits on a link advances its sequence number by one, so
a step of k between two messages received in a row means k − 1 were lost
on the way — QGroundControl measures a link's loss the same way
(mavlink/qgroundcontrol src/Comms/MAVLinkProtocol.cc,
``MAVLinkProtocol::receiveBytes``: ``lastIndex`` per system and component,
``totalLossCounter``). The link uses the fraction to stretch the heartbeat
timeout on a lossy radio
(:func:`uam_drake.hardware.mavlink_modes.heartbeat_limit`)."""

import collections

# [s] of the link's clock over which the loss fraction is counted: at the
# requested 100 + 50 Hz streams about 1500 messages, enough for a loss of
# 20 % to be known to ±1 % (one standard deviation).
LOSS_WINDOW = 10.0
# A step of the sequence number this far forward (mod 256) or more is a
# message arriving late (overtaken by newer ones: it fills a gap counted
# before): no link that is up (ATTITUDE fresher than 0.25 s at 100 Hz)
# loses 128 in a row.
LATE_STEP = 128


class SequenceLoss:
    """Messages received and lost (from the sequence number) of one sender,
    over the last :data:`LOSS_WINDOW` of the caller's clock and in total.

    ``add(seq, now)`` for every message of the sender (duplicates already
    dropped); ``loss(now)`` is the fraction lost in the window (0 before
    anything is known); ``received`` and ``lost`` count the whole run."""

    def __init__(self, window: float = LOSS_WINDOW):
        self._window = float(window)
        self._newest = None
        self._events = collections.deque()     # (time, lost: +k or −1)
        self._in_window = 0                    # messages received in it
        self._lost_in_window = 0
        self.received = 0
        self.lost = 0

    def add(self, seq: int, now: float):
        seq = int(seq) & 0xFF
        lost = 0
        if self._newest is not None:
            step = (seq - self._newest) % 256
            if step == 0:
                return      # the newest one's number again: no new message
            if step < LATE_STEP:
                lost = step - 1
                self._newest = seq
            else:
                lost = -1   # a late one: one of the gap counted before
        else:
            self._newest = seq
        self.received += 1
        self.lost = max(0, self.lost + lost)
        self._events.append((float(now), lost))
        self._in_window += 1
        self._lost_in_window += lost
        self._expire(now)

    def _expire(self, now: float):
        while self._events and self._events[0][0] < now - self._window:
            _, lost = self._events.popleft()
            self._in_window -= 1
            self._lost_in_window -= lost

    def loss(self, now: float) -> float:
        """The fraction of the sender's messages lost in the window ending
        at ``now`` (0 when none arrived in it)."""
        self._expire(now)
        lost = max(0, self._lost_in_window)
        sent = self._in_window + lost
        return lost / sent if sent > 0 else 0.0

    @property
    def total_loss(self) -> float:
        """The fraction lost over the whole run (0 before any message)."""
        sent = self.received + self.lost
        return self.lost / sent if sent > 0 else 0.0
