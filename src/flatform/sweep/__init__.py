"""Sweeps and Monte Carlo: many variants of a scenario, one command, one resumable Zarr store.

Modules, leaf first: :mod:`.spec` (the TOML spec: base, ``[set]``, axes, seeds, sampling,
constraints), :mod:`.plan` (sampled points, resolved and hashed runs, same-shape batches),
:mod:`._worker` (one batch through the compiled batch engine, then the metrics),
:mod:`.store` (the Zarr layout, region writes, resume checks), :mod:`.runner` (local process
pool or Dask), :mod:`.analysis` (``--analyze``: the linear analysis only) and :mod:`.report`
(``flatform sweep-report``: table, figures, report.html).

Typical use::

    from flatform.sweep import load_spec, run_sweep
    summary = run_sweep(load_spec("sweep.toml"), "sweep.zarr")
    ds = xarray.open_zarr("sweep.zarr")      # run dimension, one coordinate per axis field
"""

from __future__ import annotations

from .analysis import ANALYSIS_VARIABLES, analyze_sweep
from .plan import Batch, Run, SweepPlan, plan_sweep, run_key, sample_points
from .runner import SweepSummary, default_workers, run_sweep
from .spec import Axis, SweepSpec, SweepSpecError, load_spec, parse_spec
from .store import STORE_FORMAT, SweepStoreError

__all__ = [
    "ANALYSIS_VARIABLES",
    "Axis",
    "Batch",
    "Run",
    "STORE_FORMAT",
    "SweepPlan",
    "SweepSpec",
    "SweepSpecError",
    "SweepStoreError",
    "SweepSummary",
    "analyze_sweep",
    "default_workers",
    "load_spec",
    "parse_spec",
    "plan_sweep",
    "run_key",
    "run_sweep",
    "sample_points",
]
