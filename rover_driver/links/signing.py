"""MAVLink 2 message signing keys: read from a file that only its owner may read.

The file holds the 32-byte secret as 64 hexadecimal characters (optionally
``0x``-prefixed), or a passphrase whose SHA-256 is the secret (MAVProxy's ``signing setup
PASSPHRASE`` convention, so the same passphrase works on both ends). A file readable or
writable by group or others is refused, as ssh refuses such a private key. The key itself
is never logged, recorded or quoted in an error: the config, the logs and the messages only
ever hold the file's path.
"""

from __future__ import annotations

import hashlib
import stat
from pathlib import Path

from rover_driver.errors import ConfigError

KEY_BYTES = 32


def load_signing_key(path: Path | str) -> bytes:
    """The 32-byte secret in ``path``; ConfigError (naming only the file) when it is
    missing, readable by others, empty or not text."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(
            f"{path}: cannot read the MAVLink signing key: {exc.strerror or type(exc).__name__}"
        ) from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(
            f"{path}: the MAVLink signing key is accessible by group or others "
            f"(mode {stat.filemode(mode)}); chmod 600 it"
        )
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise ConfigError(
            f"{path}: the MAVLink signing key file is not text; it must hold 64 hexadecimal "
            "characters or a passphrase"
        ) from None  # the decode error would quote a byte of the key
    if not text:
        raise ConfigError(f"{path}: the MAVLink signing key file is empty")
    digits = text[2:] if text[:2] in ("0x", "0X") else text
    if len(digits) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(digits)
        except ValueError:
            pass  # not hex: a passphrase of 64 characters
    if digits is not text:
        raise ConfigError(
            f"{path}: the MAVLink signing key starts with 0x but is not 64 hexadecimal digits"
        )
    return hashlib.sha256(text.encode("utf-8")).digest()
