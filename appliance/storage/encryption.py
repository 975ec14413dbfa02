"""Encryption at rest of stored files: AES-256-GCM with a key read from a file.

Each file becomes ``MAGIC | nonce (12 bytes) | ciphertext+tag``; the file's path inside
its capture is the associated data, so a file swapped for another one does not decrypt.
"""

from __future__ import annotations

import os
from pathlib import Path

from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives.ciphers.aead import AESGCM

from appliance.errors import ConfigError
from appliance.validation import read_limited

MAGIC = b"APPENC1\n"
NONCE_BYTES = 12
KEY_BYTES = 32
# 64 hex digits and some whitespace at most.
KEY_FILE_BYTES = 256


def read_key(path: Path) -> bytes:
    """A 32-byte key from ``path``: raw bytes, or 64 hex digits (with optional whitespace)."""
    try:
        data = read_limited(path, limit=KEY_FILE_BYTES)
    except OSError as exc:
        raise ConfigError(f"cannot read encryption key {path}: {exc.strerror}") from None
    if len(data) == KEY_BYTES:
        return data
    try:
        key = bytes.fromhex(data.decode("ascii").strip())
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_BYTES:
        raise ConfigError(f"encryption key {path} must hold 32 raw bytes or 64 hex digits")
    return key


class FileCipher:
    """Encrypts and decrypts whole files of the store."""

    def __init__(self, key: bytes) -> None:
        self._aead = AESGCM(key)

    def encrypt(self, plaintext: bytes, name: str) -> bytes:
        nonce = os.urandom(NONCE_BYTES)
        return MAGIC + nonce + self._aead.encrypt(nonce, plaintext, name.encode())

    def decrypt(self, data: bytes, name: str) -> bytes:
        if not data.startswith(MAGIC):
            raise ValueError(f"{name} is not encrypted with this store's format")
        nonce = data[len(MAGIC): len(MAGIC) + NONCE_BYTES]
        try:
            return self._aead.decrypt(nonce, data[len(MAGIC) + NONCE_BYTES:], name.encode())
        except InvalidTag:
            raise ValueError(f"{name} does not decrypt with the configured key") from None

    def encrypt_tree(self, root: Path) -> None:
        """Encrypt every file under ``root`` in place (the not-yet-visible temporary folder)."""
        for path in sorted(root.rglob("*")):
            if path.is_file():
                name = path.relative_to(root).as_posix()
                path.write_bytes(self.encrypt(path.read_bytes(), name))
