"""Streaming a run's records to a NetCDF file in chunks, so memory is bounded by the chunk.

Used by the simulator when it is made with ``stream_to`` (``Simulator(sc, stream_to="run.nc")``). Each chunk of
records is turned into a dataset with :func:`flatform.results.dataset.build_dataset` (so the
variables, derived ones included, are exactly those of an in-memory run) and appended along
the unlimited ``time`` dimension of the file with h5netcdf. The file is written under a temporary name in the same folder and renamed
when the run ends (also after a divergence or an interrupt, with the data so far). The
returned :class:`~flatform.results.Result` opens the file lazily: variables are read from
disk when used.

A full disk ends the stream with an ``OSError`` (errno ``ENOSPC``) naming the numbers, never a
crash inside HDF5: the free space of the target's file system is checked against
:func:`estimate_stream_bytes` (the uncompressed size, an upper bound) before the run starts,
and before every chunk against that chunk's uncompressed size plus :data:`CLOSE_RESERVE_BYTES`
(room for HDF5 to flush its caches and close); when it does not fit, the file is closed while
there is still room and the temporary file removed.
"""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .dataset import METADATA, build_dataset, snapshot
from .netcdf import encoding, open_dataset
from .result import ExitStatus, Result

__all__ = ["CLOSE_RESERVE_BYTES", "RecordStream", "estimate_stream_bytes", "free_bytes"]

#: HDF5 chunks of about this many bytes per variable (whole records along ``time``)
_H5_CHUNK_BYTES = 1 << 20

#: free space kept beyond a chunk's data, bytes (HDF5's chunk caches, metadata and close): 16 MiB
CLOSE_RESERVE_BYTES = 16 << 20

#: floats per record and agent in the file: states 12, inputs 4, guidance 3, desired 3, formation_error 3
_AGENT_FLOATS = 12 + 4 + 3 + 3 + 3
#: ... with record_estimates: feedforward 4 x 3, estimate 3 x 5
_ESTIMATE_FLOATS = 12 + 15
#: floats per record and run: the reference, orders 0..5 x (X, Y, Z, psi)
_RUN_FLOATS = 6 * 4


def free_bytes(folder: str | os.PathLike) -> int:
    """Free space of the file system holding ``folder``, available to this user.

    Parameters
    ----------
    folder : str or os.PathLike
        An existing folder.

    Returns
    -------
    int
        ``f_bavail * f_frsize`` of :func:`os.statvfs`, bytes.
    """
    st = os.statvfs(folder)
    return int(st.f_bavail) * int(st.f_frsize)


def estimate_stream_bytes(sim: Any) -> tuple[int, int, int]:
    """Upper bound of the size of a streamed run's file (uncompressed data plus a reserve).

    Parameters
    ----------
    sim : Simulator
        Read: ``n_steps``, ``n_runs``, ``n_agents``, ``built`` and the first scenario's
        ``sim.record_every`` and ``sim.record_estimates``.

    Returns
    -------
    total : int
        ``records * floats * 8 + copies + CLOSE_RESERVE_BYTES``, bytes.
    records : int
        Records of the run (every ``record_every`` control steps, plus the final state).
    floats : int
        Floats per record: per agent 25 (27 more with ``record_estimates``), per run 24
        (the reference), 1 (the time).
    """
    s0 = sim.scenarios[0].sim
    records = (int(sim.n_steps) - 1) // int(s0.record_every) + 2
    per_agent = _AGENT_FLOATS + (_ESTIMATE_FLOATS if s0.record_estimates else 0)
    floats = int(sim.n_runs) * (int(sim.n_agents) * per_agent + _RUN_FLOATS) + 1
    copies = sum(len(getattr(b.reference, "text", None) or "") for b in sim.built)  # CSV copies (dataset.csv_copies)
    return records * floats * 8 + copies + CLOSE_RESERVE_BYTES, records, floats


def _no_space(path: Path, what: str, need: int, free: int) -> OSError:
    return OSError(
        errno.ENOSPC,
        f"not enough free space for {what}: needs {need} bytes ({need / 2**20:.1f} MiB), "
        f"{free} bytes ({free / 2**20:.1f} MiB) free on the file system of {str(path.parent)!r}; "
        "free some space or write elsewhere",
        str(path),
    )


class RecordStream:
    """Append-only writer of a run's records (see the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        Destination NetCDF file; its folder is created. An existing file is replaced.
    sim : Simulator
        The simulator (its run layout and scenarios; see :func:`~flatform.results.make_result`).

    Raises
    ------
    OSError
        ``errno.ENOSPC`` when the target's file system has less free space than
        :func:`estimate_stream_bytes` (the message names the records, floats per record,
        the bytes needed and free); nothing is written then.
    """

    def __init__(self, path: str | os.PathLike, sim: Any) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        need, records, floats = estimate_stream_bytes(sim)
        free = free_bytes(self.path.parent)
        if free < need:
            raise _no_space(
                self.path,
                f"streaming {records} records x {floats} floats x 8 bytes (uncompressed, plus {CLOSE_RESERVE_BYTES // 2**20} MiB reserve)",
                need,
                free,
            )
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        os.unlink(tmp)
        self.tmp = Path(tmp)
        self.sim = sim
        self.n_written = 0
        self._file = None  # h5netcdf.File once the first chunk is written

    def append(self, times: np.ndarray, X: np.ndarray, U: np.ndarray, GP: np.ndarray, FF: np.ndarray | None, Z: np.ndarray | None) -> None:
        """Append records taken at ``times``.

        Parameters
        ----------
        times : ndarray, shape (n_rec,)
            Record times, s.
        X, U, GP : ndarray, shapes (n_rec, N, 12), (n_rec, N, 4), (n_rec, N, 3)
            States, inputs and guidance positions, as in :func:`~flatform.results.make_result`.
        FF, Z : ndarray, shapes (n_rec, N, 4, 3) and (n_rec, N, 3, 5), or None
            Feedforwards and observer estimates (None: not recorded).

        Returns
        -------
        None

        Raises
        ------
        OSError
            ``errno.ENOSPC`` when the free space is less than this chunk's uncompressed
            size plus :data:`CLOSE_RESERVE_BYTES` (checked before writing; the stream is
            then aborted: the file closed while there is room, the temporary file removed).
            Any error while writing also aborts the stream before it propagates.
        """
        if times.shape[0] == 0:
            return
        ds = build_dataset(snapshot(self.sim), times, X, U, GP, FF, Z, ExitStatus.INTERRUPTED, "run in progress", 0.0)
        try:
            size = sum(int(v.nbytes) for v in ds.variables.values() if self._file is None or "time" in v.dims)
            need = size + CLOSE_RESERVE_BYTES
            free = free_bytes(self.path.parent)
            if free < need:
                raise _no_space(
                    self.path,
                    f"{times.shape[0]} more records after {self.n_written} ({size} bytes uncompressed, plus {CLOSE_RESERVE_BYTES // 2**20} MiB reserve)",
                    need,
                    free,
                )
            if self._file is None:
                self._create(ds)
            else:
                self._extend(ds)
        except BaseException:
            self.abort()
            raise
        self.n_written += times.shape[0]

    def _create(self, ds: Any) -> None:
        import h5netcdf

        chunks = {}
        for name, var in ds.variables.items():
            if "time" in var.dims and var.ndim > 1:
                per_record = var.dtype.itemsize * int(np.prod([s for d, s in zip(var.dims, var.shape) if d != "time"]))
                chunks[name] = tuple(max(1, _H5_CHUNK_BYTES // max(per_record, 1)) if d == "time" else s for d, s in zip(var.dims, var.shape))
        ds.to_netcdf(self.tmp, engine="h5netcdf", unlimited_dims=["time"], encoding=encoding(ds, chunks))
        self._file = h5netcdf.File(self.tmp, "a")

    def _extend(self, ds: Any) -> None:
        f = self._file
        n0 = f.dimensions["time"].size
        n1 = n0 + ds.sizes["time"]
        f.resize_dimension("time", n1)
        for name, var in ds.variables.items():
            if "time" not in var.dims:
                continue
            ax = var.dims.index("time")
            idx = tuple(slice(n0, n1) if a == ax else slice(None) for a in range(var.ndim))
            f.variables[name][idx] = var.values

    def finish(self, status: Any, reason: str, wall: float, runs: Any = None, attrs: dict[str, str] | None = None) -> Any:
        """Write the exit status, close and rename the file; return a lazily-read Result.

        Parameters
        ----------
        status : ExitStatus
            How the run (a batch: all of its runs) ended.
        reason : str
            Why, when not completed.
        wall : float
            Wall-clock time, s.
        runs : tuple of (sequence of ExitStatus, sequence of str, sequence of float), optional
            Per run of a batch: statuses, reasons and end times (s), written as the variables
            ``exit_status``, ``exit_reason`` (strings) and ``t_end`` on the ``run`` dimension.
        attrs : dict of str to str, optional
            More global attributes (the fault events and message counts of :mod:`flatform.faults`).

        Returns
        -------
        Result
            Reading the renamed file lazily.

        Raises
        ------
        RuntimeError
            If no record was appended.
        OSError
            Writing, closing or renaming failed (the temporary file is removed).
        """
        import h5py

        f = self._file
        if f is None:
            raise RuntimeError("RecordStream.finish before any record was written")
        try:
            f.attrs["exit_status"] = status.value
            f.attrs["exit_reason"] = reason
            f.attrs["wall_time_s"] = float(wall)
            for key, val in (attrs or {}).items():  # e.g. the fault events and message counts (issue 14)
                f.attrs[key] = val
            if runs is None and "t_end" in f.variables:  # a batch of one run: its placeholders
                n_runs = f.dimensions["run"].size
                runs = ([status] * n_runs, [reason] * n_runs, [float(f.variables["time"][-1])] * n_runs)
            if runs is not None:
                st, why, t_end = runs
                sdt = h5py.string_dtype()
                for name, dt, data in (
                    ("exit_status", sdt, np.array([s.value for s in st], dtype=object)),
                    ("exit_reason", sdt, np.array(list(why), dtype=object)),
                    ("t_end", float, np.asarray(t_end, dtype=float)),
                ):
                    if name in f.variables:  # written with the first chunk as placeholders
                        f.variables[name][...] = data
                    else:
                        v = f.create_variable(name, ("run",), dtype=dt, data=data)
                        v.attrs["units"], v.attrs["long_name"] = METADATA[name]
            self._file = None  # closed below (a failing close is not retried)
            f.close()
            os.replace(self.tmp, self.path)
        except BaseException:
            self.abort()  # closes the file if still open, removes the temporary file
            raise
        return Result(open_dataset(self.path))

    def abort(self) -> None:
        """Close and remove the temporary file (an error before any data was useful).

        Returns
        -------
        None
            Idempotent: a second call does nothing.
        """
        f, self._file = self._file, None
        try:
            if f is not None:
                f.close()
        finally:
            if self.tmp.exists():
                self.tmp.unlink()
