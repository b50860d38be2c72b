"""MAVLink 2 message signing, as ArduPilot does it: the key, the timestamps, what unsigned is let in.

The framing and the SHA-256 signature are pymavlink's (``MAVLinkSigning``, ``sign_packet``,
``check_signature``); this module only sets that state up the way ArduPilot and MAVProxy do, for
a mavutil connection's ``mav`` and for a bare ``MAVLink`` codec (sitl_mock) alike, and corrects one
ordering detail of pymavlink's check (see ``_check_signature_first``).

The key is 32 bytes. MAVProxy's ``signing setup PASSPHRASE`` derives it as SHA-256 of the
passphrase; here it is given as 64 hexadecimal characters, in a file or in an
environment variable, so no passphrase is needed on the command line. The key value is never
put in a message, a repr or a log: ``SigningKey`` says only where it came from.
"""

from __future__ import annotations

import hashlib
import os
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

SIGNING_EPOCH_UNIX_S = 1420070400
"""Signing timestamps count 10 microsecond ticks from 2015-01-01 00:00 UTC (the MAVLink spec)."""
TICKS_PER_S = 100_000

ACCEPT_UNSIGNED = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS, mavlink2.MAVLINK_MSG_ID_RADIO})
"""What ArduPilot (GCS_Signing.cpp ``accept_list``) and MAVProxy let in unsigned on a signed link:
only the telemetry radio's own status, which the radio cannot sign. Nothing else, not even HEARTBEAT."""

KEY_HEX_CHARS = 64
_HEX = re.compile(r"[0-9a-fA-F]*")


class SigningKeyError(ValueError):
    """A signing key that cannot be read; the message says where and why, never the key itself."""


@dataclass(frozen=True)
class SigningKey:
    """A 32-byte MAVLink 2 secret key and where it came from (for messages: the value is never shown)."""

    secret: bytes = field(repr=False)
    source: str = "a key given in code"
    """Where the key came from ("file /path", "environment variable NAME"): safe to print."""

    def __post_init__(self) -> None:
        if len(self.secret) != 32:
            raise SigningKeyError(f"{self.source}: a signing key is 32 bytes, got {len(self.secret)}")

    def __str__(self) -> str:
        return f"signing key from {self.source}"

    @classmethod
    def from_passphrase(cls, passphrase: str, source: str = "a passphrase") -> SigningKey:
        """The key MAVProxy's ``signing setup PASSPHRASE`` derives: SHA-256 of the passphrase."""
        return cls(hashlib.sha256(passphrase.encode("utf-8")).digest(), source)

    @classmethod
    def from_hex(cls, text: str, source: str) -> SigningKey:
        """64 hexadecimal characters, whitespace around them ignored (the key file and variable format)."""
        digits = text.strip()
        if len(digits) != KEY_HEX_CHARS or not _HEX.fullmatch(digits):
            found = f"{len(digits)} characters" if len(digits) != KEY_HEX_CHARS else "a non-hex character"
            raise SigningKeyError(
                f"{source}: not a signing key: expected {KEY_HEX_CHARS} hexadecimal characters "
                f"(the 32-byte key), found {found}"
            )
        return cls(bytes.fromhex(digits), source)


def read_key(
    key_file: str | Path | None, key_env: str | None, environ: Mapping[str, str] | None = None
) -> SigningKey | None:
    """The key named by a variable (when it is set and not empty) or else a file; None when neither is named.

    The variable wins so that a deployment can override a key file kept beside the mission.
    """
    environ = os.environ if environ is None else environ
    if key_env is not None:
        value = environ.get(key_env)
        if value:
            return SigningKey.from_hex(value, f"environment variable {key_env}")
        if key_file is None:
            raise SigningKeyError(f"environment variable {key_env} (the signing key) is not set")
    if key_file is None:
        return None
    path = Path(key_file)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise SigningKeyError(f"signing key file {path}: no such file") from None
    except UnicodeDecodeError:
        raise SigningKeyError(
            f"signing key file {path}: not a signing key: expected {KEY_HEX_CHARS} hexadecimal "
            "characters (the 32-byte key), found binary data"
        ) from None
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path}: cannot read it ({exc.strerror})") from None
    except ValueError as exc:  # a NUL byte in the path
        raise SigningKeyError(f"signing key file {str(path)!r}: not a usable path ({exc})") from None
    return SigningKey.from_hex(text, f"file {path}")


def signing_time(wall_s: float) -> int:
    """A Unix time as a signing timestamp (10 us ticks since 2015-01-01)."""
    return max(0, int((wall_s - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S))


def enable(mav: mavlink2.MAVLink, key: SigningKey, link_id: int, wall_s: float | None = None) -> None:
    """Sign everything ``mav`` packs and accept only correctly signed frames (plus ``ACCEPT_UNSIGNED``).

    What ``mavutil.setup_signing`` does, for a bare codec too; the timestamp starts at the wall
    clock (ArduPilot takes it from GPS time) and never goes back.
    """
    if not 0 <= link_id <= 255:
        raise ValueError(f"a signing link id is 0..255, got {link_id}")
    s = mav.signing
    s.secret_key = key.secret
    s.link_id = link_id
    s.sign_outgoing = True
    s.allow_unsigned_callback = _accept_unsigned
    s.timestamp = max(s.timestamp, signing_time(time.time() if wall_s is None else wall_s))
    _check_signature_first(mav)


def share(mav: mavlink2.MAVLink, source: mavlink2.MAVLink) -> None:
    """``mav`` uses ``source``'s signing state: one key, one clock and one replay table per vehicle,
    for both directions and every connection, as ArduPilot keeps it."""
    mav.signing = source.signing
    if source.signing.secret_key is not None:
        _check_signature_first(mav)


def advance(mav: mavlink2.MAVLink, wall_s: float | None = None) -> None:
    """Bring the signing clock up to the wall clock before sending (ArduPilot does it from GPS time).

    pymavlink adds one tick per signed frame; this keeps the timestamps near real time, so that a
    receiver's "no older than a minute for a new stream" rule holds, and never moves them back.
    """
    s = mav.signing
    if s.sign_outgoing:
        s.timestamp = max(s.timestamp, signing_time(time.time() if wall_s is None else wall_s))


def rejected(mav: mavlink2.MAVLink) -> int:
    """Frames refused so far: unsigned (and not on the accept list), wrongly signed, or replayed."""
    return mav.signing.reject_count if mav.signing.secret_key is not None else 0


def _accept_unsigned(mav: mavlink2.MAVLink, msg_id: int) -> bool:
    return msg_id in ACCEPT_UNSIGNED


def _check_signature_first(mav: mavlink2.MAVLink) -> None:
    """pymavlink's check, but a frame whose signature is wrong leaves the replay table untouched.

    pymavlink records a stream's timestamp before it compares signatures, so one forged frame with
    a timestamp far ahead would lock the real sender's stream out; the MAVLink C library that
    ArduPilot uses compares the signature first. Restoring the entry on failure does the same.
    """
    check = type(mav).check_signature

    def checked(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        streams = mav.signing.stream_timestamps
        stream = (msgbuf[-13], src_system, src_component)
        before = streams.get(stream)
        if check(mav, msgbuf, src_system, src_component):
            return True
        if before is None:
            streams.pop(stream, None)
        else:
            streams[stream] = before
        return False

    mav.check_signature = checked  # type: ignore[method-assign]
