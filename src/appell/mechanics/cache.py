"""A small content-addressed disk cache with integrity checks.

Each entry is one file ``<key>.<kind>`` holding a JSON header line (format version,
key, SHA-256 of the payload) followed by the payload bytes. A header that does not
parse, a key that does not match the file name, or a payload whose hash differs is
reported as a miss, so the caller rebuilds the entry and writes it again: a
corrupted or stale entry is never used.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from pathlib import Path
from typing import Any

from appell._atomic import atomic_write_bytes

__all__ = ["cache_dir", "digest", "load", "load_pickle", "store", "store_pickle"]

_FORMAT = 1


def cache_dir() -> Path:
    """Directory of appell's caches.

    ``$APPELL_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/appell`` or ``~/.cache/appell``.
    """
    env = os.environ.get("APPELL_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "appell"


def digest(*parts: str | bytes) -> str:
    """SHA-256 hex digest of the given parts (each length-prefixed, so order matters)."""
    h = hashlib.sha256()
    for part in parts:
        data = part.encode() if isinstance(part, str) else part
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def _path(key: str, kind: str) -> Path:
    return cache_dir() / f"{key}.{kind}"


def load(key: str, kind: str) -> bytes | None:
    """Payload of the entry, or ``None`` when it is missing, corrupted or stale.

    Parameters
    ----------
    key : str
        The entry's key (a hex digest, :func:`digest`).
    kind : str
        The kind of entry (a file-name suffix, e.g. ``"sym"``).
    """
    path = _path(key, kind)
    try:
        raw = path.read_bytes()
    except OSError:
        return None
    newline = raw.find(b"\n")
    if newline < 0:
        return None
    try:
        header = json.loads(raw[:newline])
    except (ValueError, UnicodeDecodeError):
        return None
    payload = raw[newline + 1 :]
    if (
        not isinstance(header, dict)
        or header.get("format") != _FORMAT
        or header.get("key") != key
        or header.get("sha256") != hashlib.sha256(payload).hexdigest()
    ):
        return None
    return payload


def store(key: str, kind: str, payload: bytes) -> Path:
    """Write an entry atomically (temporary file + rename) and return its path.

    Parameters
    ----------
    key : str
        The entry's key (a hex digest, :func:`digest`).
    kind : str
        The kind of entry (a file-name suffix).
    payload : bytes
        The bytes to store.
    """
    directory = cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    header = json.dumps({"format": _FORMAT, "key": key, "sha256": hashlib.sha256(payload).hexdigest()}).encode()
    # private to the user (as mkstemp made it): the entries are unpickled
    return atomic_write_bytes(_path(key, kind), header + b"\n" + payload, permissions=0o600)


def load_pickle(key: str, kind: str) -> Any | None:
    """Unpickled payload, or ``None`` if missing, corrupted, stale or unreadable.

    Parameters
    ----------
    key : str
        The entry's key (a hex digest, :func:`digest`).
    kind : str
        The kind of entry (a file-name suffix).
    """
    payload = load(key, kind)
    if payload is None:
        return None
    try:
        return pickle.loads(payload)
    except Exception:  # a payload that passed the hash but does not unpickle is stale
        return None


def store_pickle(key: str, kind: str, obj: Any) -> Path:
    """Pickle ``obj`` and store it.

    Parameters
    ----------
    key : str
        The entry's key (a hex digest, :func:`digest`).
    kind : str
        The kind of entry (a file-name suffix).
    obj : object
        Any picklable object.
    """
    return store(key, kind, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))
