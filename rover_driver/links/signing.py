"""MAVLink 2 message signing keys: read from a file that only its owner may read.

The file holds the 32-byte secret as 64 hexadecimal characters, or a passphrase whose
SHA-256 is the secret (MAVProxy's ``signing setup PASSPHRASE`` convention, so the same
passphrase works on both ends). A file readable or writable by group or others is refused,
as ssh refuses such a private key. The key itself is never logged or recorded: the config
and the logs only ever hold the file's path.
"""

from __future__ import annotations

import hashlib
import stat
from pathlib import Path

from rover_driver.errors import ConfigError

KEY_BYTES = 32


def load_signing_key(path: Path | str) -> bytes:
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the MAVLink signing key: {exc}") from exc
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(
            f"{path}: the MAVLink signing key is accessible by group or others "
            f"(mode {stat.filemode(mode)}); chmod 600 it"
        )
    if not text:
        raise ConfigError(f"{path}: the MAVLink signing key file is empty")
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass  # not hex: a passphrase of 64 characters
    return hashlib.sha256(text.encode("utf-8")).digest()
