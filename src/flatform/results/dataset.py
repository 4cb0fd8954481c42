"""Building a run's xarray Dataset from the simulator's record arrays.

Dimensions: ``time`` (s), ``agent`` (0-based ids), ``run`` (batches only, see
:class:`~flatform.results.Result` for the rule), ``state`` (the 12 names of
:data:`flatform.vehicle.STATE_NAMES`), ``input``, ``axis`` (X, Y, Z), ``order`` (derivative
order), ``ref`` (X, Y, Z, psi), ``ff_order`` (1..4), ``est_order`` (0..4).

Variables: ``states``, ``inputs``, ``guidance`` (eq. 30), ``feedforward`` (orders 1..4 used by
the law), ``estimate`` (observer estimate, orders 0..4), ``reference`` (r(t) and its
derivatives 0..5), ``desired`` (r + d_i0), ``formation_error`` (eq. 28, X_i - r - d_i0),
``offsets`` (d_i0), and, when a run's reference is read from a CSV file,
``reference_csv`` (see :func:`csv_copies`).

The final sample (the state at the end time, after the last control period) has no control
update of its own: its ``guidance``, ``feedforward`` and ``estimate`` hold the values of the
last control update (the previous record), and its ``inputs`` row is the last applied input.

Every variable and coordinate carries CF-style ``units`` (a UDUNITS string, or, for the
variables whose components differ in unit, the components' units in order) and
``long_name`` attributes (:data:`METADATA`); the Dataset has ``Conventions = "CF-1.8"``.

A CSV reference (``reference.kind = "csv"`` with a ``path``) is stored with the result: the
variable ``reference_csv`` (dimension ``csv_byte``, uint8, gzip-compressed in the file) holds
the text of every distinct CSV file the run (a batch: its runs) read, UTF-8, concatenated; its
attribute ``files`` (JSON) lists each file's ``path``, ``sha256`` (:func:`flatform.reference.csv_sha256`),
``offset`` and ``bytes`` in that array. :func:`stored_reference` rebuilds the reference from
that copy, so the metrics of a saved result do not depend on the file (moved, deleted or
edited after the run).

Attributes: ``Conventions``, ``scenario`` (JSON), ``flatform_version``, ``seed``, ``exit_status``,
``exit_reason``, ``backend``, ``wall_time_s``, ``edges``, ``leaders``, ``dt_physics``,
``control_period``, ``thrust_max``, ``thrust_min``, ``torque_max``.

Batches: a run that diverges is frozen from its failing step on (its later records are
NaN) while the other runs go on to the end. Per run, on the ``run`` dimension: the string
coordinates ``exit_status`` ("completed" / "diverged", or "interrupted") and
``exit_reason`` (coordinates, not data variables, so that NaN-aware comparisons over the
data variables keep working), and the data variable ``t_end`` (s, the end of that run's
data; ``ds["exit_status"]`` reads like a data variable). The attribute
``exit_status`` of the batch is "completed" only if every run completed, and its
``exit_reason`` lists the diverged runs' reasons.
"""

from __future__ import annotations

import json
import os
import warnings
from types import SimpleNamespace
from typing import Any

import numpy as np
import xarray as xr

from ..errors import FlatformWarning, TrajectoryError
from ..reference import CsvReference, csv_sha256, read_csv_text, reference_from_dict
from ..vehicle import INPUT_NAMES, STATE_NAMES

__all__ = ["CONVENTIONS", "CSV_VARIABLE", "METADATA", "build_dataset", "csv_copies", "describe", "run_strings", "snapshot", "stored_reference", "version"]

#: name of the variable holding the CSV reference files' text (see :func:`csv_copies`)
CSV_VARIABLE = "reference_csv"

#: the ``Conventions`` attribute of every Dataset
CONVENTIONS = "CF-1.8"

#: (units, long_name) of every variable and coordinate a Dataset may have
METADATA: dict[str, tuple[str, str]] = {
    # coordinates
    "time": ("s", "time since the start of the run"),
    "run": ("1", "run index in the batch"),
    "agent": ("1", "agent id"),
    "state": ("1", "state component (X Y Z X_dot Y_dot Z_dot phi theta psi phi_dot theta_dot psi_dot, eq. 3)"),
    "input": ("1", "input component (thrust F_T, torques tau_phi tau_theta tau_psi)"),
    "axis": ("1", "inertial axis (X east, Y north, Z up)"),
    "order": ("1", "time-derivative order of the reference"),
    "ff_order": ("1", "time-derivative order of the feedforward"),
    "est_order": ("1", "time-derivative order of the observer estimate"),
    "ref": ("1", "reference component (position X Y Z, yaw psi)"),
    "exit_status": ("1", "how the run ended (completed, diverged, interrupted)"),
    "exit_reason": ("1", "why the run ended, when not completed"),
    # data variables
    "states": (
        "m, m, m, m s-1, m s-1, m s-1, rad, rad, rad, rad s-1, rad s-1, rad s-1 (by state)",
        "quadrotor state (position, velocity, Euler angles, Euler angle rates; eq. 3)",
    ),
    "inputs": ("N, N m, N m, N m (by input)", "applied input (thrust, body torques)"),
    "guidance": ("m", "guidance position (eq. 30)"),
    "feedforward": ("m s-k, k = ff_order", "feedforward derivatives used by the law (final sample: held from the last control update)"),
    "estimate": ("m s-k, k = est_order", "extended observer estimate (eqs. 20-22; final sample: held from the last control update)"),
    "reference": ("m s-k (X, Y, Z) and rad s-k (psi), k = order", "reference r(t) and its derivatives"),
    "desired": ("m", "desired position r + d_i0"),
    "formation_error": ("m", "formation error X_i - r - d_i0 (eq. 28)"),
    "offsets": ("m", "formation offset d_i0"),
    "t_end": ("s", "end time of the run's data"),
    "rotor_saturation_fraction": ("1", "fraction of control periods with a clipped rotor speed command (plant.kind = 'rotors')"),
    "reference_csv": ("1", "UTF-8 text of the CSV reference file(s) read by the run, concatenated (attribute files)"),
}


def version() -> str:
    """The installed flatform version.

    Returns
    -------
    str
        ``flatform.__version__`` (written into every Dataset's attributes).
    """
    from .. import __version__

    return __version__


def snapshot(sim: Any, batch: bool | None = None) -> SimpleNamespace:
    """What :func:`build_dataset` needs of a simulator, taken now (the simulator may change later).

    Parameters
    ----------
    sim : Simulator
        The simulator whose records are being turned into a Dataset (read: ``n_runs``,
        ``n_agents``, ``built``, ``scenarios``, ``backend``, ``dt``, ``dt_ctrl`` and, when it
        has one, the bool ``batch``).
    batch : bool, optional
        Whether the result keeps a ``run`` dimension. None: ``sim.batch`` when the simulator
        says, else ``sim.n_runs > 1``.

    Returns
    -------
    types.SimpleNamespace
        The fields above, plus ``batch`` (bool).
    """
    if batch is None:
        batch = getattr(sim, "batch", None)
    batch = bool(batch) or sim.n_runs > 1  # several runs always keep their run axis
    return SimpleNamespace(
        n_runs=sim.n_runs,
        n_agents=sim.n_agents,
        built=list(sim.built),
        scenarios=list(sim.scenarios),
        backend=sim.backend,
        dt=sim.dt,
        dt_ctrl=sim.dt_ctrl,
        batch=bool(batch),
        rotor_saturation=getattr(sim, "rotor_saturation", None),  # (R, n) or None (issue 14: the rotor plant)
    )


def build_dataset(
    sim: Any,
    times: np.ndarray,
    X: np.ndarray,
    U: np.ndarray,
    GP: np.ndarray,
    FF: np.ndarray | None,
    Z: np.ndarray | None,
    status: Any,
    reason: str,
    wall: float,
    runs: Any = None,
) -> xr.Dataset:
    """The Dataset of one run or one batch (see the module docstring for its contents).

    Parameters
    ----------
    sim : types.SimpleNamespace
        A :func:`snapshot` of the simulator; R = ``sim.n_runs`` runs of n = ``sim.n_agents``
        agents, N = R n.
    times : ndarray, shape (nt,)
        Record times, s.
    X : ndarray, shape (nt, N, 12)
        States (eq. 3 order of :data:`flatform.vehicle.STATE_NAMES`; m, m/s, rad, rad/s).
    U : ndarray, shape (nt, N, 4)
        Inputs: thrust (N) and the three torques (N m).
    GP : ndarray, shape (nt, N, 3)
        Guidance positions of eq. (30), m.
    FF : ndarray, shape (nt, N, 4, 3), or None
        Feedforward derivatives of orders 1..4 used by the law (m/s^k); None: not recorded.
    Z : ndarray, shape (nt, N, 3, 5), or None
        Observer estimates of orders 0..4 (m/s^k); None: not recorded.
    status : ExitStatus
        How the run (the batch: all of its runs) ended.
    reason : str
        Why, when not completed ("" otherwise).
    wall : float
        Wall-clock time of the run, s.
    runs : tuple of (sequence of ExitStatus, sequence of str, sequence of float), optional
        Per run of a batch: statuses, reasons and end times t_end (s). None: every run has
        ``status``, ``reason`` and ends at ``times[-1]``.

    Returns
    -------
    xarray.Dataset
        With a ``run`` dimension (length R) if ``sim.batch``, without one otherwise.
    """
    R, n = sim.n_runs, sim.n_agents
    nt = times.shape[0]
    batch = getattr(sim, "batch", R > 1)

    def split(a: np.ndarray) -> np.ndarray:  # (nt, R*n, ...) -> (R, nt, n, ...)
        return np.moveaxis(a.reshape((nt, R, n) + a.shape[2:]), 1, 0)

    ref = np.stack([b.reference.evaluate(times, order=5) for b in sim.built])  # (R, nt, 6, 4)
    offsets = np.stack([b.offsets for b in sim.built])  # (R, n, 3)
    desired = ref[:, :, None, 0, :3] + offsets[:, None, :, :]
    Xr = split(X)
    data_vars: dict[str, Any] = {
        "states": (("run", "time", "agent", "state"), Xr),
        "inputs": (("run", "time", "agent", "input"), split(U)),
        "guidance": (("run", "time", "agent", "axis"), split(GP)),
        "reference": (("run", "time", "order", "ref"), ref),
        "desired": (("run", "time", "agent", "axis"), desired),
        "formation_error": (("run", "time", "agent", "axis"), Xr[..., 0:3] - desired),  # eq. (28)
        "offsets": (("run", "agent", "axis"), offsets),
    }
    if FF is not None:
        data_vars["feedforward"] = (("run", "time", "agent", "ff_order", "axis"), split(FF))
    if Z is not None:
        data_vars["estimate"] = (("run", "time", "agent", "axis", "est_order"), split(Z))
    sat = getattr(sim, "rotor_saturation", None)
    if sat is not None:  # the rotor plant: fraction of control periods with a clipped rotor command
        data_vars["rotor_saturation_fraction"] = (("run", "agent"), np.asarray(sat, dtype=float))
    csv = csv_copies([b.reference for b in sim.built])
    if csv is not None:
        data_vars[CSV_VARIABLE] = csv
    if batch:
        if runs is None:
            runs = ([status] * R, [reason] * R, [float(times[-1])] * R)
        st, why, t_end = runs
        data_vars["t_end"] = (("run",), np.asarray(t_end, dtype=float))
    coords = {
        "run": np.arange(R),
        "time": times,
        "agent": np.arange(n),
        "state": list(STATE_NAMES),
        "input": list(INPUT_NAMES),
        "axis": ["X", "Y", "Z"],
        "order": np.arange(6),
        "ff_order": np.arange(1, 5),
        "est_order": np.arange(5),
        "ref": ["X", "Y", "Z", "psi"],
    }
    if batch:  # strings on the run axis: coordinates (NaN-aware comparisons of data variables fail on strings)
        coords["exit_status"] = ("run", np.array([getattr(v, "value", v) for v in st], dtype=str))
        coords["exit_reason"] = ("run", np.array(list(why), dtype=str))
    s0 = sim.scenarios[0]
    attrs = {
        "scenario": json.dumps(s0.model_dump(mode="json")),
        "scenarios": json.dumps([s.model_dump(mode="json") for s in sim.scenarios]) if batch else "",
        "flatform_version": version(),
        "seed": int(s0.sim.seed),
        "exit_status": getattr(status, "value", status),
        "exit_reason": reason,
        "backend": sim.backend,
        "wall_time_s": float(wall),
        "edges": json.dumps([list(e) for e in sim.built[0].topology.edges]),
        "leaders": json.dumps(list(sim.built[0].topology.leaders)),
        "dt_physics": float(sim.dt),
        "control_period": float(sim.dt_ctrl),
        "thrust_max": json.dumps([None if v.thrust_max is None else v.thrust_max for v in sim.built[0].vehicles]),
        "thrust_min": json.dumps([v.thrust_min for v in sim.built[0].vehicles]),
        "torque_max": json.dumps([None if v.torque_max is None else list(v.torque_max) for v in sim.built[0].vehicles]),
    }
    ds = describe(xr.Dataset(data_vars, coords=coords, attrs=attrs))
    if not batch:
        ds = ds.isel(run=0, drop=True)
    return ds


def csv_copies(references: list[Any]) -> tuple[tuple[str], np.ndarray, dict[str, str]] | None:
    """The ``reference_csv`` variable: a copy of every distinct CSV file among ``references``.

    Parameters
    ----------
    references : list of Reference
        The runs' built references (only :class:`~flatform.reference.CsvReference` objects
        read from a file count).

    Returns
    -------
    tuple or None
        ``(("csv_byte",), bytes, attrs)`` for an xarray data variable: ``bytes`` (uint8,
        shape (total,)) is the UTF-8 text of each distinct file (by path and SHA-256)
        concatenated, ``attrs["files"]`` the JSON list of ``{"path", "sha256", "offset",
        "bytes"}`` (offset and length in ``bytes``); None if no reference is a CSV file.
    """
    files: list[dict[str, Any]] = []
    parts: list[bytes] = []
    offset = 0
    for ref in references:
        if not isinstance(ref, CsvReference) or ref.text is None:
            continue
        sha = ref.sha256
        if any(f["path"] == ref.path and f["sha256"] == sha for f in files):
            continue
        raw = ref.text.encode("utf-8")
        files.append({"path": ref.path, "sha256": sha, "offset": offset, "bytes": len(raw)})
        parts.append(raw)
        offset += len(raw)
    if not files:
        return None
    data = np.frombuffer(parts[0] if len(parts) == 1 else b"".join(parts), dtype=np.uint8)
    return ("csv_byte",), data, {"files": json.dumps(files)}


def stored_reference(ds: xr.Dataset, d: dict[str, Any]) -> Any:
    """The reference described by ``d`` (a scenario's ``reference`` dict) as the run built it.

    A CSV reference given by ``path`` is rebuilt from the copy stored in ``ds`` (variable
    ``reference_csv``), never from the file: the numbers of a saved result do not change
    when the file is moved, deleted or edited. If the file still exists and its text differs
    from the copy, a :class:`~flatform.errors.FlatformWarning` says so (the copy is used).
    Any other reference (and a CSV file of a result saved before copies were stored) is
    rebuilt by :func:`flatform.reference.reference_from_dict`.

    Parameters
    ----------
    ds : xarray.Dataset
        A run's Dataset (saved or in memory).
    d : dict
        The run's ``reference`` section (JSON form of the scenario).

    Returns
    -------
    Reference
        The reference r(t).

    Raises
    ------
    TrajectoryError
        The stored copy does not match its recorded SHA-256 (a damaged file), or the
        reference cannot be rebuilt.
    """
    if not (isinstance(d, dict) and d.get("kind") == "csv" and isinstance(d.get("path"), str) and CSV_VARIABLE in ds.variables):
        return reference_from_dict(d)
    path = d["path"]
    var = ds[CSV_VARIABLE]
    entry = next((f for f in json.loads(var.attrs.get("files", "[]")) if f["path"] == path), None)
    if entry is None:
        return reference_from_dict(d)
    raw = np.asarray(var.values, dtype=np.uint8)[entry["offset"] : entry["offset"] + entry["bytes"]].tobytes()
    text = raw.decode("utf-8")
    if csv_sha256(text) != entry["sha256"]:
        raise TrajectoryError(
            f"reference.path = {path!r}: the copy stored in the result has SHA-256 {csv_sha256(text)}, "
            f"not the recorded {entry['sha256']}; the result file is damaged, run the scenario again"
        )
    if os.path.isfile(path):
        try:
            now = csv_sha256(read_csv_text(path))
        except TrajectoryError:
            now = "unreadable"
        if now != entry["sha256"]:
            warnings.warn(
                f"reference.path = {path!r} changed since the run (SHA-256 {entry['sha256'][:12]}... at the run, "
                f"{now[:12]}{'...' if now != 'unreadable' else ''} now); the copy stored in the result is used",
                FlatformWarning,
                stacklevel=3,
            )
    kw = {key: val for key, val in d.items() if key not in ("kind", "path")}
    unknown = sorted(set(kw) - {"smoothing", "outside"})
    if unknown:
        raise TrajectoryError(f"csv: key {unknown[0]!r} is unknown; allowed keys are ['outside', 'path', 'smoothing']")
    return CsvReference.from_text(text, path, **kw)


def describe(ds: xr.Dataset) -> xr.Dataset:
    """Give every variable and coordinate of ``ds`` named in :data:`METADATA` its ``units``
    and ``long_name``, and the Dataset its ``Conventions`` (in place).

    Parameters
    ----------
    ds : xarray.Dataset
        A run's Dataset.

    Returns
    -------
    xarray.Dataset
        ``ds`` (values unchanged).
    """
    for name in ds.variables:
        if name in METADATA:
            units, long_name = METADATA[str(name)]
            ds[name].attrs.update(units=units, long_name=long_name)
    ds.attrs = {"Conventions": CONVENTIONS, **ds.attrs}
    return ds


def run_strings(ds: xr.Dataset) -> xr.Dataset:
    """The per-run string variables as numpy unicode (NetCDF gives object arrays back).

    Parameters
    ----------
    ds : xarray.Dataset
        A run's Dataset, as read from a file.

    Returns
    -------
    xarray.Dataset
        ``ds`` with ``exit_status`` and ``exit_reason`` (if present) as ``str`` arrays.
    """
    for name in ("exit_status", "exit_reason"):
        if name in ds.variables:
            val = (ds[name].dims, np.asarray(ds[name].values).astype(str), ds[name].attrs)
            ds = ds.assign_coords({name: val}) if name in ds.coords else ds.assign({name: val})
    return ds
