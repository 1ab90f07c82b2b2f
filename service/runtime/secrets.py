"""Callback secrets at rest: sealed with Fernet (AES-128-CBC and HMAC-SHA256, from
``cryptography``) before they reach the job store, opened only to sign a webhook.

The key is ``NAHACO_SECRETS_KEY`` (a Fernet key: ``python -c "from cryptography.fernet
import Fernet; print(Fernet.generate_key().decode())"``). Several replicas on PostgreSQL
must share it, so there it is required for callbacks with their own secret; a SQLite
store (one replica) makes its own key file beside the database on first use.

To rotate the key, give several, comma-separated, the new one first: new secrets are
sealed with it, and the others still open what they sealed.
"""

from __future__ import annotations

import os
from pathlib import Path

from cryptography.fernet import Fernet, InvalidToken, MultiFernet

_PREFIX = "fernet:"


class SecretBox:
    def __init__(self, keys: bytes | str):
        text = keys.decode() if isinstance(keys, bytes) else keys
        self._fernet = MultiFernet([Fernet(k.strip()) for k in text.split(",") if k.strip()])

    def seal(self, secret: str) -> str:
        return _PREFIX + self._fernet.encrypt(secret.encode()).decode()

    def open(self, stored: str) -> str | None:
        """The secret; None if it was sealed under another key. A value without the prefix
        is a secret stored before sealing existed, read as it is."""
        if not stored.startswith(_PREFIX):
            return stored
        try:
            return self._fernet.decrypt(stored.removeprefix(_PREFIX).encode()).decode()
        except InvalidToken:
            return None


def key_file(path: Path) -> bytes:
    """The key in ``path``, made (readable by this user only) if there is none."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return path.read_bytes().strip()
    key = Fernet.generate_key()
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    return key
