"""Sweeps at scale on Dask: stability maps, basins of attraction and robustness, resumable.

* :func:`load_sweep` / :class:`SweepSpec` — a sweep file (TOML): a base scenario, axes over
  any numeric scenario field (grids or seeded random draws) and the metrics to record.
* :func:`run_sweep` — run it on a local or remote Dask cluster in chunks of runs, each with
  the batched compiled solver; results go to a Parquet dataset (one file per chunk) and a
  manifest, and an interrupted sweep resumes where it stopped.
* :func:`load` — the results as a pandas DataFrame, one row per run.
* the studies built on sweeps belong to a paper: :mod:`appell.papers.cao2024.studies`
  (stability map, basin, robustness of the seed paper; the alias ``appell.sweep.studies`` is gone:
  it made the sweep layer import the paper packages above it), and the lane-change study of
  the maneuver layer is :mod:`appell.sweep.lane_change`.
"""

from __future__ import annotations

from appell.sweep.rows import actuator_row, batch_actuator_columns, evaluate, metrics_from_solution
from appell.sweep.run import SweepResult, local_cluster, run_sweep
from appell.sweep.spec import Axis, SweepError, SweepSpec, load_sweep, shipped_sweeps, spec_from_dict
from appell.sweep.store import check_chunks, chunk_path, completed_chunks, load, quarantine, read_manifest

__all__ = [
    "Axis",
    "SweepError",
    "SweepResult",
    "SweepSpec",
    "actuator_row",
    "batch_actuator_columns",
    "check_chunks",
    "chunk_path",
    "completed_chunks",
    "evaluate",
    "load",
    "load_sweep",
    "local_cluster",
    "metrics_from_solution",
    "quarantine",
    "read_manifest",
    "run_sweep",
    "shipped_sweeps",
    "spec_from_dict",
]
