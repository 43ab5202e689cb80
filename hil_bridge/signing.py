"""MAVLink 2 message signing: key files, incoming verification, SETUP_SIGNING (DESIGN §10).

A signed MAVLink 2 frame ends with a 13-byte block: ``link_id`` (1), a 48-bit timestamp
in units of 10 us since 2015-01-01 00:00 UTC (6, little endian) and the first 6 bytes of
``sha256(secret_key + frame_without_the_6_signature_bytes)``.

Outgoing frames are signed by pymavlink itself (``MAVLink.signing``). Incoming frames
are verified here rather than by pymavlink's decoder, for two reasons:

* pymavlink records a stream's timestamp *before* it checks the signature, so one
  forged frame with a far-future timestamp would make every genuine frame of that
  stream look like a replay; here a timestamp counts only once its signature is valid;
* the link counts each outcome separately (unsigned rejected, bad signature, replay),
  and a rejected frame is never decoded, let alone acted on.

ArduPilot accepts SETUP_SIGNING only while disarmed and sends no COMMAND_ACK for it; an
all-zero key disables signing.
"""
from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

#: Signing timestamps count 10 us ticks from 2015-01-01 00:00:00 UTC (MAVLink 2 spec).
EPOCH_2015 = 1420070400.0
#: A new stream may start at most one minute behind our own timestamp (as pymavlink and
#: ArduPilot accept), in 10 us ticks.
NEW_STREAM_WINDOW = 60 * 100_000
SIGNATURE_BLOCK = 13
KEY_BYTES = 32


class SigningError(ValueError):
    """A key file or signing setting is unusable; the message says why."""


def signing_timestamp(now: float | None = None) -> int:
    """Current signing timestamp: 10 us ticks since 2015-01-01 UTC (wall clock ``now`` in s)."""
    return int(((time.time() if now is None else now) - EPOCH_2015) * 100_000)


def load_key(path) -> bytes:
    """Read a 32-byte signing key from ``path``.

    The file holds either exactly 32 raw bytes or 64 hexadecimal digits (whitespace
    around them ignored). Anything else is refused with a message that says what the
    file holds, so that a passphrase or a truncated key is never used silently.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SigningError(f"cannot read signing key file {path}: {exc.strerror or exc}") from None
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningError(f"signing key file {path} must hold 32 raw bytes or 64 hex digits, "
                       f"it holds {len(data)} bytes")


def write_key(path, key: bytes | None = None) -> bytes:
    """Write ``key`` (default: 32 random bytes) to ``path`` as 64 hex digits, mode 0600."""
    key = os.urandom(KEY_BYTES) if key is None else bytes(key)
    if len(key) != KEY_BYTES:
        raise SigningError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(key.hex() + "\n")
    return key


def signature(key: bytes, frame_without_signature: bytes) -> bytes:
    """The 6-byte MAVLink 2 signature of a frame (everything up to the signature itself)."""
    return hashlib.sha256(key + frame_without_signature).digest()[:6]


@dataclass
class Signing:
    """Signing state of one link end: the key, our timestamp, the incoming streams.

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.
    link_id : int
        Our link id in outgoing signatures (0..255).
    allow_unsigned : frozenset of int
        Message ids accepted unsigned (default none: every unsigned frame is rejected).
    """

    key: bytes
    link_id: int = 0
    allow_unsigned: frozenset = frozenset()
    timestamp: int = field(default_factory=signing_timestamp)
    streams: dict = field(default_factory=dict)

    def __post_init__(self):
        if len(self.key) != KEY_BYTES:
            raise SigningError(f"a signing key has {KEY_BYTES} bytes, got {len(self.key)}")
        if not 0 <= self.link_id <= 255:
            raise SigningError(f"link_id must be in 0..255, got {self.link_id}")

    @property
    def enabled(self) -> bool:
        """An all-zero key means signing off (MAVLink 2 convention, SETUP_SIGNING)."""
        return any(self.key)

    def apply_outgoing(self, mav) -> None:
        """Make pymavlink sign everything ``mav`` packs from now on (or stop, key all zero)."""
        mav.signing.secret_key = self.key if self.enabled else None
        mav.signing.link_id = self.link_id
        mav.signing.sign_outgoing = self.enabled
        self.refresh(mav)

    def refresh(self, mav) -> None:
        """Advance the outgoing timestamp to the wall clock (pymavlink only adds 1 per frame)."""
        now = signing_timestamp()
        self.timestamp = max(self.timestamp, now, mav.signing.timestamp)
        mav.signing.timestamp = self.timestamp

    def verify(self, frame: bytes) -> str:
        """Classify an incoming frame: ``ok``, ``unsigned``, ``unsigned_allowed``,
        ``bad_signature`` or ``replay``. Only ``ok``/``unsigned_allowed`` may be decoded."""
        signed = frame[0] == 0xFD and (frame[2] & 0x01)
        if not signed:
            msgid = (frame[7] | (frame[8] << 8) | (frame[9] << 16)) if frame[0] == 0xFD else frame[5]
            return "unsigned_allowed" if msgid in self.allow_unsigned else "unsigned"
        if len(frame) < 12 + SIGNATURE_BLOCK:
            return "bad_signature"
        if signature(self.key, bytes(frame[:-6])) != bytes(frame[-6:]):
            return "bad_signature"
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, frame[5], frame[6])
        last = self.streams.get(stream)
        if last is not None:
            if ts <= last:
                return "replay"
        elif ts + NEW_STREAM_WINDOW < self.timestamp:
            return "replay"
        # Only a frame whose signature is valid moves the stream's timestamp.
        self.streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        return "ok"


def setup_signing_message(mav, target_system: int, target_component: int, key: bytes,
                          timestamp: int | None = None):
    """SETUP_SIGNING (id 256) that hands ``key`` to the vehicle (accepted only while disarmed)."""
    if len(key) != KEY_BYTES:
        raise SigningError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
    ts = signing_timestamp() if timestamp is None else int(timestamp)
    return mav.setup_signing_encode(target_system, target_component, list(key), ts)
