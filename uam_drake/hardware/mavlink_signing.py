"""MAVLink 2 message signing: the secret key from a file, outgoing
signatures, and the incoming check with its counters. Used by the
autopilot link (:mod:`uam_drake.hardware.mavlink_link`) and by the SITL's
links (:mod:`uam_drake.sitl.vehicle`).

A signed frame carries 13 more bytes after its CRC: the link id (1 byte),
a 48-bit timestamp in 10 µs units since 2015-01-01 00:00 UTC, and the
first 6 bytes of SHA-256(secret key ‖ header ‖ payload ‖ CRC ‖ link id ‖
timestamp); incompat flag 0x01 marks it. Outgoing frames are signed by
pymavlink's codec (``MAVLink.signing``, the same bytes as the C library's
``mavlink_sign_packet``); :meth:`Signing.stamp` first moves its timestamp
up to the wall clock, as ArduPilot does from its RTC
(``GCS_MAVLINK::update_signing_timestamp`` in ArduPilot's
libraries/GCS_MAVLink/GCS_Signing.cpp), so it never falls behind real
time by more than the send rate allows.

The incoming check (:meth:`Signing.check`) follows the C library's
``mavlink_signature_check`` (generator/C/include_v2.0/mavlink_helpers.h of
pymavlink), not pymavlink's Python ``check_signature``: the signature is
verified *before* the timestamp is looked at, so a forged frame (wrong
key) cannot move a stream's timestamp forward and lock the real sender
out. Then, per stream (link id, system id, component id; at most
:data:`MAX_STREAMS`, the C library's ``MAVLINK_MAX_SIGNING_STREAMS``):
a known stream needs a timestamp above its last one (else *replayed*); a
new stream is accepted only if its timestamp is at most one minute
(:data:`NEW_STREAM_SLACK`) behind ours (else *stale*). Our timestamp
follows the newest accepted one. A frame that fails (or is unsigned) is
still accepted when its message id is in ``unsigned_ids`` (the
autopilot's own list, e.g. RADIO_STATUS) or when ``accept_unsigned`` is
set — and counted as such.

Counters (:attr:`Signing.counts`): ``signed`` (accepted with a good
signature), ``bad_signature``, ``replayed``, ``stale``, ``streams_full``,
``unsigned_rejected`` (dropped), ``unsigned_accepted`` (let through
unsigned or mis-signed by the rules above).
"""

import hashlib
import hmac
import os
import stat
import struct
import threading
import time

from uam_drake.errors import ScenarioError

KEY_LENGTH = 32
SIGNATURE_LENGTH = 13
IFLAG_SIGNED = 0x01
EPOCH_2015 = 1420070400          # [unix s] the signing timestamp's origin
UNITS_PER_SECOND = 100_000       # 10 µs units
# A new stream's timestamp may be this far behind ours [10 µs] (1 min).
NEW_STREAM_SLACK = 6000 * 1000
MAX_STREAMS = 16
MAX_TIMESTAMP = (1 << 48) - 1

# Why a frame was dropped (the keys of Signing.counts besides "signed" and
# "unsigned_accepted").
REJECTIONS = ("bad_signature", "replayed", "stale", "streams_full",
              "unsigned_rejected")
COUNTS = ("signed", "unsigned_accepted") + REJECTIONS


def LoadSigningKey(path, what: str = "hardware.mavlink.signing.key_file"
                   ) -> bytes:
    """The 32-byte secret key of a key file: 32 raw bytes, or 64 hex digits
    (surrounding white space ignored). The file must be a regular file
    that only its owner may read or write (mode 0600 or 0400): anything
    else raises ScenarioError naming the file (as ``what``), never showing
    its content."""
    path = os.path.expanduser(str(path))
    where = f"{what} '{path}'"
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError as e:
        raise ScenarioError(f"{where}: cannot open the key file "
                            f"({e.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ScenarioError(f"{where}: not a regular file")
        mode = stat.S_IMODE(info.st_mode)
        if mode & 0o077:
            raise ScenarioError(
                f"{where}: the key file is accessible by group or others "
                f"(mode {mode:04o}); restrict it to its owner: chmod 600 "
                f"{path}")
        data = os.read(fd, 4 * KEY_LENGTH + 64)
    finally:
        os.close(fd)
    if len(data) == KEY_LENGTH:
        return bytes(data)
    text = data.strip()
    if len(text) == 2 * KEY_LENGTH:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ScenarioError(
        f"{where}: expected a {KEY_LENGTH}-byte key (32 raw bytes or 64 hex "
        f"digits), got {len(data)} bytes")


def WriteSigningKey(path, key: bytes = None) -> bytes:
    """Writes a key file (64 hex digits, mode 0600; a random key by
    default) and returns the key. For the SITL and tests; a real key is
    made once and shared with the autopilot (SETUP_SIGNING)."""
    key = os.urandom(KEY_LENGTH) if key is None else bytes(key)
    if len(key) != KEY_LENGTH:
        raise ValueError(f"a signing key has {KEY_LENGTH} bytes")
    path = os.path.expanduser(str(path))
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, key.hex().encode("ascii") + b"\n")
    finally:
        os.close(fd)
    return key


def TimestampNow(wall_clock=time.time) -> int:
    """The signing timestamp of now [10 µs since 2015-01-01]."""
    return max(0, int((wall_clock() - EPOCH_2015) * UNITS_PER_SECOND))


def Signature(key: bytes, frame_without_signature: bytes, link_id: int,
              timestamp: int) -> bytes:
    """The 13-byte signature block of an (incompat-flag-0x01) frame."""
    block = struct.pack("<BQ", link_id, timestamp)[:7]
    digest = hashlib.sha256(key + bytes(frame_without_signature) + block)
    return block + digest.digest()[:6]


def SignFrame(key: bytes, frame: bytes, link_id: int, timestamp: int
              ) -> bytes:
    """An unsigned MAVLink 2 frame (its CRC over its header as sent) signed:
    the caller must have set incompat flag 0x01 before the CRC (pymavlink
    does when ``signing.sign_outgoing``). For tests and forging."""
    return bytes(frame) + Signature(key, frame, link_id, timestamp)


class Signing:
    """One side's signing state (see the module docstring). Thread-safe.

    Args:
        key: the 32-byte secret key (never logged: ``repr`` hides it).
        link_id: ours, in the outgoing signatures.
        accept_unsigned: accept every unsigned (or badly signed) frame
            (counted as ``unsigned_accepted``).
        unsigned_ids: message ids accepted unsigned anyway (the
            autopilot's list).
        wall_clock: the epoch clock of our timestamp.
    """

    def __init__(self, key: bytes, link_id: int = 0, *,
                 accept_unsigned: bool = False, unsigned_ids=(),
                 wall_clock=time.time):
        key = bytes(key)
        if len(key) != KEY_LENGTH:
            raise ValueError(f"a signing key has {KEY_LENGTH} bytes")
        if not 0 <= int(link_id) <= 255:
            raise ValueError("the link id must be in [0, 255]")
        self._key = key
        self.link_id = int(link_id)
        self.accept_unsigned = bool(accept_unsigned)
        self.unsigned_ids = frozenset(int(i) for i in unsigned_ids)
        self._wall_clock = wall_clock
        self.timestamp = TimestampNow(wall_clock)
        self.streams = {}       # (link id, system, component) → timestamp
        self.counts = dict.fromkeys(COUNTS, 0)
        self._lock = threading.Lock()

    def __repr__(self):
        return (f"Signing(link_id={self.link_id}, accept_unsigned="
                f"{self.accept_unsigned}, key=<hidden>)")

    # --- outgoing --------------------------------------------------------

    def attach(self, mav, link_id: int = None):
        """Makes pymavlink encoder ``mav`` sign what it packs (with
        ``link_id``, default ours)."""
        mav.signing.secret_key = self._key
        mav.signing.link_id = self.link_id if link_id is None else int(
            link_id)
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = self.timestamp

    def stamp(self, mav):
        """Before ``mav`` packs a frame: its timestamp moved up to the wall
        clock and to the newest one we accepted (never back)."""
        with self._lock:
            ts = max(mav.signing.timestamp, self.timestamp,
                     TimestampNow(self._wall_clock))
            mav.signing.timestamp = self.timestamp = min(ts, MAX_TIMESTAMP)

    # --- incoming --------------------------------------------------------

    def check(self, frame: bytes, message_id: int, system: int,
              component: int, incompat_flags: int) -> str:
        """"" when the frame is accepted, else the counter it went to (one
        of :data:`REJECTIONS`). ``frame``: its bytes as received (CRC
        already good)."""
        frame = bytes(frame)
        allowed = (self.accept_unsigned
                   or int(message_id) in self.unsigned_ids)
        if not incompat_flags & IFLAG_SIGNED:
            return self._count("unsigned_accepted" if allowed
                               else "unsigned_rejected")
        if len(frame) < SIGNATURE_LENGTH + 12:
            return self._count("unsigned_accepted" if allowed
                               else "bad_signature")
        block = frame[-SIGNATURE_LENGTH:]
        expected = hashlib.sha256(
            self._key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, block[7:]):
            return self._count("unsigned_accepted" if allowed
                               else "bad_signature")
        link_id = block[0]
        timestamp = int.from_bytes(block[1:7], "little")
        key = (link_id, int(system), int(component))
        with self._lock:
            last = self.streams.get(key)
            why = ""
            if last is None:
                if len(self.streams) >= MAX_STREAMS:
                    why = "streams_full"
                elif timestamp + NEW_STREAM_SLACK < self.timestamp:
                    why = "stale"
            elif timestamp <= last:
                why = "replayed"
            if not why:
                self.streams[key] = timestamp
                self.timestamp = max(self.timestamp, timestamp)
        if why:
            return self._count("unsigned_accepted" if allowed else why)
        self._count("signed")
        return ""

    def _count(self, name: str) -> str:
        with self._lock:
            self.counts[name] += 1
        return "" if name in ("signed", "unsigned_accepted") else name

    def snapshot(self) -> dict:
        with self._lock:
            return dict(self.counts)


def CheckMessage(signing: Signing, m) -> str:
    """:meth:`Signing.check` of a message decoded by pymavlink (with its
    own signing off: it parses signed frames without checking them)."""
    return signing.check(m.get_msgbuf(), m.get_msgId(), m.get_srcSystem(),
                         m.get_srcComponent(), m._header.incompat_flags)
