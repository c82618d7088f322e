"""Derivations shipped inside the package: integrity-checked data that serves a cache miss.

The symbolic derivation of a model (``.sym``), its generated numeric source (``.num``), the
kernel of its input power (``.pow``), the sources of its symbolic laws (``.law``) and the
measurement functions of the shipped scenarios' sensor layouts (``.sensors``) are slow
to make (seconds to a minute of sympy) and the same for every user of one release. The
shipped ones live in ``appell/mechanics/shipped/``: one file per entry in the format of
:mod:`appell.mechanics.cache` (a JSON header with the payload's SHA-256, then the payload)
and ``manifest.json``, which lists every entry with the SHA-256 of its file and the model it
belongs to. They are written by ``python -m appell.cli.build_shipped`` and
``tests/mechanics/test_shipped.py`` checks that they match the sources.

An entry is keyed by a *portable* key: the model's name and the fingerprint of its sources,
without the library versions of the user's cache keys (a shipped derivation serves any
sympy). A file whose hash differs from both its header and the manifest is never used: the
caller derives again, as on any cache miss. ``APPELL_NO_SHIPPED=1`` sets them aside (every
miss derives). Nothing here is machine code: the payloads are
sympy expressions and Python source text, compiled in the user's process.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pickle
from pathlib import Path
from typing import Any

from appell._atomic import atomic_write_bytes, atomic_write_text

__all__ = ["SHIPPED_DIR", "load", "load_pickle", "manifest", "write"]

#: Directory of the shipped entries and their manifest.
SHIPPED_DIR = Path(__file__).resolve().parent / "shipped"

_FORMAT = 1
_MANIFEST = "manifest.json"


def manifest() -> dict[str, Any]:
    """The manifest (``{"format", "entries": {"<key>.<kind>": {"sha256", "model"}}}``); empty if absent."""
    return _manifest_of(SHIPPED_DIR)


@functools.cache
def _manifest_of(folder: Path) -> dict[str, Any]:
    try:
        data = json.loads((folder / _MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"format": _FORMAT, "entries": {}}
    if not isinstance(data, dict) or data.get("format") != _FORMAT or not isinstance(data.get("entries"), dict):
        return {"format": _FORMAT, "entries": {}}
    return data


def load(key: str, kind: str) -> bytes | None:
    """Payload of a shipped entry, or ``None`` when none is shipped or its file is damaged.

    Parameters
    ----------
    key : str
        The entry's portable key.
    kind : str
        The kind of entry (``"sym"``, ``"num"``, ``"law"``, ``"pow"``).
    """
    if os.environ.get("APPELL_NO_SHIPPED"):  # derive from the sources (build_shipped, cache tests)
        return None
    name = f"{key}.{kind}"
    listed = manifest()["entries"].get(name)
    if not isinstance(listed, dict):
        return None
    try:
        raw = (SHIPPED_DIR / name).read_bytes()
    except OSError:
        return None
    if hashlib.sha256(raw).hexdigest() != listed.get("sha256"):
        return None
    newline = raw.find(b"\n")
    try:
        header = json.loads(raw[:newline]) if newline > 0 else None
    except (ValueError, UnicodeDecodeError):
        return None
    payload = raw[newline + 1 :]
    if (
        not isinstance(header, dict)
        or header.get("key") != key
        or header.get("sha256") != hashlib.sha256(payload).hexdigest()
    ):
        return None
    return payload


def load_pickle(key: str, kind: str) -> Any | None:
    """Unpickled payload of a shipped entry, or ``None`` (missing, damaged or unreadable).

    Parameters
    ----------
    key : str
        The entry's portable key.
    kind : str
        The kind of entry.
    """
    payload = load(key, kind)
    if payload is None:
        return None
    try:
        return pickle.loads(payload)
    except Exception:  # e.g. written by a sympy this one cannot read: derive instead
        return None


def write(entries: dict[tuple[str, str], tuple[Any, str]], directory: Path | None = None) -> Path:
    """Replace the shipped entries with ``entries`` and write the manifest; its path.

    Parameters
    ----------
    entries : dict
        ``{(portable key, kind): (object to pickle, owning model's name)}``.
    directory : Path, optional
        Where to write (default :data:`SHIPPED_DIR`).
    """
    folder = SHIPPED_DIR if directory is None else Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    listed: dict[str, dict[str, str]] = {}
    for (key, kind), (obj, owner) in sorted(entries.items()):
        payload = pickle.dumps(obj, protocol=4)
        header = json.dumps({"format": _FORMAT, "key": key, "sha256": hashlib.sha256(payload).hexdigest()})
        raw = header.encode() + b"\n" + payload
        atomic_write_bytes(folder / f"{key}.{kind}", raw)
        listed[f"{key}.{kind}"] = {"sha256": hashlib.sha256(raw).hexdigest(), "model": owner}
    for old in folder.iterdir():  # entries of sources that changed are not shipped any more
        if old.name != _MANIFEST and old.name not in listed and old.suffix in (".sym", ".num", ".law", ".pow"):
            old.unlink()
    text = json.dumps({"format": _FORMAT, "entries": listed}, indent=1, sort_keys=True) + "\n"
    path = atomic_write_text(folder / _MANIFEST, text)
    _manifest_of.cache_clear()
    return path
