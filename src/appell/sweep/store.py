"""The output folder of a sweep: chunk files, the manifest, checks, quarantine and loading.

Layout of an output folder ``DIR``::

    DIR/manifest.json                 spec hash, chunk size, chunk ids, total runs, the spec
    DIR/runs/chunk-000000.parquet     one file per completed chunk (run_id, axes, metrics)
    DIR/runs/chunk-000001.parquet
    ...

A chunk file is written to a temporary file and moved into place (:mod:`appell._atomic`),
so it is either complete or absent; each carries its identity (spec hash, chunk id) in its
Parquet metadata. :func:`check_chunks` tells the valid files from the damaged or foreign
ones, which :func:`quarantine` moves aside; :func:`load` reads the dataset. A client that
runs a sweep locks the folder (``DIR/.lock``, :mod:`appell.sweep.run`).
"""

from __future__ import annotations

import json
import os
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_path, atomic_write_bytes
from appell.sweep.spec import (
    SweepError,
    SweepSpec,
)

__all__ = [
    "LOCK_NAME",
    "MANIFEST_NAME",
    "QUARANTINE_DIR",
    "RUNS_DIR",
    "check_chunks",
    "chunk_path",
    "completed_chunks",
    "load",
    "quarantine",
    "read_manifest",
]

MANIFEST_NAME = "manifest.json"
RUNS_DIR = "runs"
_FORMAT = 1


def chunk_path(out: str | Path, chunk: int) -> Path:
    """Path of the Parquet file of one chunk.

    Parameters
    ----------
    out : str or Path
        The sweep's folder.
    chunk : int
        The chunk id.
    """
    return Path(out) / RUNS_DIR / f"chunk-{chunk:06d}.parquet"


#: Keys of the identity every chunk file carries in its Parquet metadata.
META_SPEC_HASH = b"appell.spec_hash"
META_CHUNK = b"appell.chunk"
META_VERSION = b"appell.version"
QUARANTINE_DIR = "quarantine"
LOCK_NAME = ".lock"


def _write_chunk(out: Path, chunk: int, df: Any, spec_hash: str) -> Path:
    """Write one chunk atomically, with its identity (spec hash, chunk id) in the Parquet metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from appell import __version__

    path = chunk_path(out, chunk)
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta.update(
        {META_SPEC_HASH: spec_hash.encode(), META_CHUNK: str(chunk).encode(), META_VERSION: __version__.encode()}
    )
    table = table.replace_schema_metadata(meta)
    with atomic_path(path, fsync=True) as tmp:
        pq.write_table(table, tmp)
    return path


def _manifest(spec: SweepSpec) -> dict[str, Any]:
    from appell import __version__

    return {
        "format": _FORMAT,
        "name": spec.name,
        "spec_hash": spec.spec_hash(),
        "chunk_size": spec.chunk_size,
        "n_chunks": spec.n_chunks,
        "chunk_ids": list(range(spec.n_chunks)),
        "total_runs": spec.n_runs,
        "kind": spec.kind,
        "axes": list(spec.axis_names),
        "metrics": list(spec.metric_columns),
        "appell_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "spec": json.loads(spec.model_dump_json()),
    }


def read_manifest(out: str | Path) -> dict[str, Any]:
    """The manifest of a sweep folder.

    Raises
    ------
    SweepError
        If the folder has no readable manifest.
    """
    path = Path(out) / MANIFEST_NAME
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise SweepError(f"{out}: not a sweep folder (no {MANIFEST_NAME})") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise SweepError(f"{path}: unreadable manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != _FORMAT or "spec_hash" not in data:
        raise SweepError(f"{path}: not a manifest of appell sweep format {_FORMAT}")
    return data


def _prepare(out: Path, spec: SweepSpec) -> list[str]:
    """Create the folder and manifest, or check that an existing one is for this spec.

    Returns the notes for the user (a manifest written by another appell version).
    """
    from appell import __version__

    if out.exists() and not out.is_dir():
        raise SweepError(f"{out} is a file; --out must be a folder")
    path = out / MANIFEST_NAME
    notes: list[str] = []
    if path.exists():
        m = read_manifest(out)
        if m["spec_hash"] != spec.spec_hash():
            raise SweepError(
                f"{out} holds the results of a different sweep ({m.get('name')!r}, spec hash "
                f"{m['spec_hash'][:12]} != {spec.spec_hash()[:12]}); choose another --out or remove the folder"
            )
        if m["chunk_size"] != spec.chunk_size or m["total_runs"] != spec.n_runs:
            raise SweepError(
                f"{out} was started with chunk_size = {m['chunk_size']} ({m['total_runs']} runs); "
                f"resume with the same chunk size (got {spec.chunk_size})"
            )
        if m.get("appell_version") != __version__:
            notes.append(
                f"{out} was started by appell {m.get('appell_version', '?')}, this is appell {__version__}; the spec "
                "hash matches, so the chunks are resumed (each chunk file records the version that wrote it)"
            )
        (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
        return notes
    if (out / RUNS_DIR).exists() and any((out / RUNS_DIR).iterdir()):
        raise SweepError(f"{out}/{RUNS_DIR} has files but no {MANIFEST_NAME}; choose another --out")
    (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(_manifest(spec), indent=2) + "\n").encode(), fsync=True)
    return notes


def _chunk_problem(path: Path, chunk: int, size: int, spec_hash: str) -> str | None:
    """Why the file of ``chunk`` is not a valid part of the sweep (None when it is)."""
    import pyarrow.parquet as pq

    try:
        meta = pq.read_metadata(path)
        kv = meta.metadata or {}
        if meta.num_rows != size:
            return f"{meta.num_rows} rows instead of {size}"
        got_hash = kv.get(META_SPEC_HASH)
        if got_hash is None:
            return "no spec hash in its metadata (written by another program or an older appell)"
        if got_hash.decode() != spec_hash:
            return f"spec hash {got_hash.decode()[:12]} (another sweep) instead of {spec_hash[:12]}"
        got_chunk = kv.get(META_CHUNK)
        if got_chunk is None or got_chunk.decode() != str(chunk):
            return f"chunk id {got_chunk.decode() if got_chunk else '?'} instead of {chunk}"
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as exc:
        return f"unreadable ({type(exc).__name__})"
    return None


def _expected(out: Path, spec: SweepSpec | None) -> tuple[dict[int, range], str]:
    if spec is None:
        m = read_manifest(out)
        size = m["chunk_size"]
        ranges = {k: range(k * size, min((k + 1) * size, m["total_runs"])) for k in m["chunk_ids"]}
        return ranges, m["spec_hash"]
    return {k: spec.chunk_range(k) for k in range(spec.n_chunks)}, spec.spec_hash()


def check_chunks(out: str | Path, spec: SweepSpec | None = None) -> tuple[set[int], dict[int, str]]:
    """The valid chunk files of a sweep folder, and why the others present are not valid.

    A chunk is valid when its Parquet file holds the chunk's number of rows, carries the
    sweep's spec hash and its own chunk id in its metadata, and its run ids are those of the
    chunk.

    Parameters
    ----------
    out : str or Path
        The sweep's folder.
    spec : SweepSpec, optional
        The sweep; ``None`` reads it from the folder's manifest.

    Returns
    -------
    done : set of int
    rejected : dict
        Chunk id to the reason its file does not belong (absent files are not listed).
    """
    import pyarrow.parquet as pq

    out = Path(out)
    ranges, spec_hash = _expected(out, spec)
    done: set[int] = set()
    rejected: dict[int, str] = {}
    for k, rng in ranges.items():
        path = chunk_path(out, k)
        if not path.exists():
            continue
        problem = _chunk_problem(path, k, len(rng), spec_hash)
        if problem is None:
            try:
                ids = pq.read_table(path, columns=["run_id"]).column("run_id").to_numpy()
            except (OSError, ValueError, KeyError) as exc:
                problem = f"unreadable ({type(exc).__name__})"
            else:
                if not np.array_equal(np.sort(ids), np.arange(rng.start, rng.stop)):
                    problem = f"the run ids of another chunk (expected {rng.start}..{rng.stop - 1})"
        if problem is None:
            done.add(k)
        else:
            rejected[k] = problem
    return done, rejected


def completed_chunks(out: str | Path, spec: SweepSpec | None = None) -> set[int]:
    """Chunk ids whose Parquet file is present and valid (see :func:`check_chunks`).

    Parameters
    ----------
    out : str or Path
        The sweep's folder.
    spec : SweepSpec, optional
        The sweep; ``None`` reads it from the folder's manifest.
    """
    return check_chunks(out, spec)[0]


def quarantine(out: str | Path, chunks: Sequence[int]) -> list[Path]:
    """Move the files of ``chunks`` aside into ``out/quarantine/`` (kept for inspection, never read).

    Parameters
    ----------
    out : str or Path
        The sweep's folder.
    chunks : sequence of int
        The chunk ids whose files are moved.
    """
    out = Path(out)
    qdir = out / QUARANTINE_DIR
    moved = []
    stamp = time.strftime("%Y%m%dT%H%M%S")
    for k in chunks:
        src = chunk_path(out, k)
        if not src.exists():
            continue
        qdir.mkdir(exist_ok=True)
        dst = qdir / f"{src.stem}.{stamp}.{uuid.uuid4().hex[:6]}{src.suffix}"
        os.replace(src, dst)
        moved.append(dst)
    return moved


def load(out: str | Path, *, require_complete: bool = False) -> Any:
    """The results of a sweep folder: one row per run, sorted by ``run_id``.

    Parameters
    ----------
    out : str or Path
        Folder written by :func:`run_sweep` (or ``appell sweep``), or the folder of a study
        (``appell study NAME --out DIR``), whose sub-folders are sweeps.
    require_complete : bool
        Raise when chunks are missing (default: return the completed runs).

    Returns
    -------
    pandas.DataFrame or dict of str to pandas.DataFrame
        ``run_id``, the axis values (columns named by their paths) and the metrics.
        ``df.attrs`` holds ``spec_hash``, ``total_runs``, ``complete`` and ``rejected``
        (chunk id to the reason a file present does not belong to the sweep; such chunks
        count as missing and are recomputed by the next run). For a study folder, a dict
        of such frames keyed by the sub-folder (map) name.

    Raises
    ------
    SweepError
        No manifest (and no sweep sub-folders), missing chunks with ``require_complete``.
    """
    import pandas as pd

    out = Path(out)
    if not (out / MANIFEST_NAME).exists() and out.is_dir():
        subs = sorted(p for p in out.iterdir() if p.is_dir() and (p / MANIFEST_NAME).exists())
        if subs:
            return {p.name: load(p, require_complete=require_complete) for p in subs}
    m = read_manifest(out)
    done, rejected = check_chunks(out)
    missing = sorted(set(m["chunk_ids"]) - done)
    if require_complete and missing:
        why = f" ({len(rejected)} rejected: chunk {min(rejected)}: {rejected[min(rejected)]})" if rejected else ""
        raise SweepError(f"{out}: {len(missing)} of {m['n_chunks']} chunks are missing{why}; run the sweep again")
    frames = [pd.read_parquet(chunk_path(out, k)) for k in sorted(done)]
    if frames:
        df = pd.concat(frames, ignore_index=True).sort_values("run_id", kind="stable").reset_index(drop=True)
    else:
        df = pd.DataFrame({"run_id": pd.Series([], dtype="int64")})
    df.attrs.update(
        {"spec_hash": m["spec_hash"], "total_runs": m["total_runs"], "complete": not missing, "rejected": rejected}
    )
    return df
