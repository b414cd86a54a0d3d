"""Loading the MAVLink 2 signing key: a private file, never echoed anywhere."""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.config.loader import ConfigError
from usv_companion.mavlink.codec import Signing

KEY_BYTES = 32
KEY_HEX_CHARS = 2 * KEY_BYTES


def read_key(path: str | Path, key: str = "signing.key_file") -> bytes:
    """32-byte key from a file: raw bytes, 64 hex characters, or a passphrase (SHA-256,
    as MAVProxy's `signing setup` does). Group- or world-readable files are refused."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise ConfigError(key, f"cannot read key file: {exc.strerror or exc}") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(key, f"key file {p} is group/world accessible (chmod 600 it)")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(key, f"key file {p} is not a regular file")
    data = p.read_bytes()
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == KEY_HEX_CHARS:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if not text:
        raise ConfigError(key, "key file is empty")
    return hashlib.sha256(text).digest()


def signing_from_settings(
    key_file: str, link_id: int, accept_unsigned: tuple[str, ...]
) -> Signing | None:
    if not key_file:
        return None
    ids = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in accept_unsigned)
    return Signing(read_key(key_file), link_id, ids)


def write_key(path: str | Path, key: bytes) -> None:
    """Create a key file readable by its owner only (for tests and `signing` setup)."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(key.hex())
