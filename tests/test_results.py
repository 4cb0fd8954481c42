"""Metrics on data whose answer is known; the Result's front (status, run dimension, frames); the NetCDF file."""

from __future__ import annotations

import numpy as np
import pytest

from flatform import Result, Scenario, simulate
from flatform.results import compute_metrics


def _base_result():
    sc = Scenario.model_validate(
        dict(
            team={"n_agents": 4, "vehicle": {"preset": "ardrone2"}},
            graph={"kind": "paper-ring"},
            formation={"shape": "paper"},
            reference={"kind": "circle", "radius": 2.0, "omega": 0.5},
            controller={"law": "exact", "gains": {"preset": "bandwidth", "bandwidth": 1.0}},
            feedforward={"mode": "none"},
            sim={"duration": 40.0, "settle_time": 10.0},
        )
    )
    return simulate(sc)


@pytest.fixture(scope="module")
def res():
    return _base_result()


def _with_positions(res: Result, pos: np.ndarray) -> Result:
    ds = res.dataset.copy(deep=True)
    ds["states"][..., 0:3] = pos
    ds["states"][..., 3:] = 0.0
    ds["formation_error"][:] = pos - ds["desired"].values
    return Result(ds)


def test_exact_formation_has_zero_errors(res):
    r = _with_positions(res, res.dataset["desired"].values)
    m = r.metrics()
    assert m["formation_error_rms_m"] == 0.0 and m["formation_error_max_m"] == 0.0
    assert m["inter_distance_error_max_m"] < 1e-12
    assert m["lag_s"] == 0.0 and m["max_tilt_deg"] == 0.0


def test_known_error_gives_known_rms_max_and_per_agent(res):
    t = res.time
    pos = res.dataset["desired"].values.copy()
    pos[:, 1, 0] += 0.3 * np.sin(t)  # agent 1: planar error 0.3 |sin t|
    pos[:, 2, 2] += 0.05  # agent 2: altitude error only
    m = _with_positions(res, pos).metrics(settle_time=10.0)
    after = t >= 10.0
    assert m["per_agent"]["1"]["formation_error_rms_after_settle_m"] == pytest.approx(np.sqrt(np.mean((0.3 * np.sin(t[after])) ** 2)), rel=1e-12)
    assert m["per_agent"]["0"]["formation_error_max_m"] == 0.0
    assert m["formation_error_max_m"] == pytest.approx(np.max(np.abs(0.3 * np.sin(t))), rel=1e-12)
    assert m["altitude_error_max_m"] == pytest.approx(0.05, rel=1e-12)
    assert m["per_agent"]["2"]["formation_error_rms_m"] == 0.0


def test_lag_of_a_delayed_formation(res):
    """Agents flying the desired path 1.5 s late: lag = 1.5 s."""
    ds = res.dataset
    from flatform.reference import reference_from_dict

    ref = reference_from_dict(res.scenario.reference.model_dump())
    t = res.time
    late = ref.evaluate(t - 1.5, order=0)[:, 0, :3][:, None, :] + ds["offsets"].values[None]
    m = _with_positions(res, late).metrics(settle_time=10.0)
    assert m["lag_s"] == pytest.approx(1.5, abs=0.021)
    # a lag of 1.5 s on a 2 m circle at 0.5 rad/s is a chord error of 2 R sin(omega tau / 2)
    assert m["formation_error_max_after_settle_m"] == pytest.approx(2 * 2.0 * np.sin(0.5 * 1.5 / 2), rel=1e-9)


def test_simulated_run_metrics_are_consistent(res):
    m = res.metrics()
    assert m["exit_status"] == "completed" and m["t_end_s"] == pytest.approx(40.0)
    assert m["formation_error_rms_after_settle_m"] <= m["formation_error_max_after_settle_m"]
    assert set(m["inter_distance"]) == {"0-1", "0-3", "1-2", "2-3"}
    assert m["inter_distance"]["0-1"]["desired_m"] == pytest.approx(2.0)
    assert compute_metrics(res.dataset) == m


def test_settle_time_of_a_known_decaying_error(res):
    """Agent 2 off by 0.3 exp(-t/2) m: below 5 % of the 2 m radius (0.1 m) from t = 2 ln 3 s on."""
    from flatform.results.metrics import SETTLE_FLOOR_M, SETTLE_FRACTION, settle_threshold

    t = res.time
    pos = res.dataset["desired"].values.copy()
    pos[:, 2, 1] += 0.3 * np.exp(-t / 2.0)
    pos[:, 0, 2] += 0.5  # altitude errors do not count (planar error of eq. 28)
    m = _with_positions(res, pos).metrics()
    assert m["formation_settle_threshold_m"] == pytest.approx(SETTLE_FRACTION * 2.0, rel=1e-3)
    assert m["formation_settle_time_s"] == pytest.approx(t[np.argmax(0.3 * np.exp(-t / 2.0) < 0.1)], abs=1e-12)
    assert 2 * np.log(3) < m["formation_settle_time_s"] < 2 * np.log(3) + 0.03
    # a bump above the threshold late in the run moves the settle time past it
    pos[(t >= 30.0) & (t < 31.0), 3, 0] += 0.2
    assert _with_positions(res, pos).metrics()["formation_settle_time_s"] == pytest.approx(t[np.argmax(t >= 31.0)], abs=1e-12)
    # an error still above the threshold at the end: never settles
    pos[-1, 1, 0] += 0.15
    assert _with_positions(res, pos).metrics()["formation_settle_time_s"] is None
    # in formation from the start: settled at t[0]; a hover reference gets the floor
    assert _with_positions(res, res.dataset["desired"].values).metrics()["formation_settle_time_s"] == t[0]
    assert settle_threshold(np.zeros((5, 2))) == SETTLE_FLOOR_M


def test_settle_time_of_simulated_runs(res):
    """On real runs the settle time is where the worst agent's planar error last leaves the threshold."""
    sc = res.scenario.with_overrides({"feedforward.mode": "distributed-reference", "sim.duration": 20.0})
    settled = simulate(sc)
    m = settled.metrics()
    e = np.max(np.linalg.norm(settled.dataset["formation_error"].values[..., :2], axis=-1), axis=1)
    thr, ts = m["formation_settle_threshold_m"], m["formation_settle_time_s"]
    assert e.max() > 10 * thr  # a transient of more than a metre (agents start at rest) ...
    assert ts is not None and 2.0 < ts < 15.0  # ... that settles
    k = int(np.searchsorted(settled.time, ts))
    assert settled.time[k] == ts and np.all(e[k:] < thr) and e[k - 1] >= thr
    # without feedforward the 1 m/s circle keeps metres of error: never settles
    m0 = res.metrics()
    assert m0["formation_settle_time_s"] is None
    assert np.max(np.linalg.norm(res.dataset["formation_error"].values[-1, :, :2], axis=-1)) > m0["formation_settle_threshold_m"]


# ---- the lag metric's cost: lattice + correlation path vs evaluating every pair ----------
def _lag_case(kind: str):
    from flatform.reference import reference_from_dict

    rng = np.random.default_rng(3)
    t = 10.0 + np.arange(1500) * 0.02
    refs = {
        "circle": {"kind": "circle", "radius": 2.0, "omega": 0.5},
        "lemniscate": {"kind": "lemniscate", "a": 1.5, "omega": 0.4},
        "hover": {"kind": "hover", "position": [1.0, 2.0, 1.0]},
        "ramped": {"kind": "ramped_circle", "radius": 1.5, "v_max": 0.8},
    }
    ref = reference_from_dict(refs[kind])
    true = ref.evaluate(t - 1.3, order=0)[:, 0, :2]
    p = np.stack([true + rng.normal(0, 0.01, true.shape), true * 1.05, ref.evaluate(t, order=0)[:, 0, :2]], axis=1)  # (nt, 3, 2)
    return ref, t, p


@pytest.mark.parametrize("kind", ["circle", "lemniscate", "hover", "ramped"])
def test_lag_cost_fast_path_equals_direct_evaluation(kind):
    from flatform.results import LAG_SHIFTS, lag_costs

    ref, t, p = _lag_case(kind)
    fast = lag_costs(ref, t, p, LAG_SHIFTS)
    direct = lag_costs(ref, t, p, LAG_SHIFTS, direct=True)
    assert fast.shape == direct.shape == (3, LAG_SHIFTS.size)
    scale = max(1e-12, float(np.max(np.abs(direct))))
    assert np.max(np.abs(fast - direct)) <= 1e-9 * scale


def test_lag_cost_takes_the_direct_path_for_irregular_samples():
    from flatform.results import LAG_SHIFTS, lag_costs

    ref, t, p = _lag_case("circle")
    t2 = t.copy()
    t2[-1] += 0.007  # an irregular last sample (a run that ended between records)
    a = lag_costs(ref, t2, p, LAG_SHIFTS)
    b = lag_costs(ref, t2, p, LAG_SHIFTS, direct=True)
    assert np.array_equal(a, b)
    t3 = t[::2].copy()
    t3[5] += 0.003  # irregular spacing of sparse records: the direct path too
    assert np.array_equal(lag_costs(ref, t3, p[::2], LAG_SHIFTS), lag_costs(ref, t3, p[::2], LAG_SHIFTS, direct=True))


@pytest.mark.parametrize("q", [2, 5])
@pytest.mark.parametrize("kind", ["circle", "lemniscate"])
def test_lag_cost_fast_path_for_sparse_records_equals_direct_evaluation(kind, q):
    """Records every q-th control period (h = q x the shift step): the lattice of the shift step."""
    from flatform.results import LAG_SHIFTS, lag_costs

    ref, t, p = _lag_case(kind)
    fast = lag_costs(ref, t[::q], p[::q], LAG_SHIFTS)
    direct = lag_costs(ref, t[::q], p[::q], LAG_SHIFTS, direct=True)
    scale = max(1e-12, float(np.max(np.abs(direct))))
    assert np.max(np.abs(fast - direct)) <= 1e-9 * scale


def test_lag_metric_unchanged_on_simulated_runs(res):
    """The metric's choice of shift is the same with either cost path on a simulated run."""
    import flatform.results.metrics as R

    m_fast = res.metrics()
    orig = R.lag_costs
    try:
        R.lag_costs = lambda *a, **k: orig(*a, direct=True)
        m_direct = res.metrics()
    finally:
        R.lag_costs = orig
    assert m_fast["lag_s"] == m_direct["lag_s"]
    assert [m_fast["per_agent"][k]["lag_s"] for k in m_fast["per_agent"]] == [m_direct["per_agent"][k]["lag_s"] for k in m_direct["per_agent"]]


# ---- the Result's front: status enum, the run dimension, data frames -----------------------
def _short(**over):
    base = dict(
        team={"n_agents": 4, "vehicle": {"preset": "ardrone2"}},
        graph={"kind": "paper-ring"},
        formation={"shape": "paper"},
        reference={"kind": "circle", "radius": 1.0, "omega": 0.3},
        controller={"law": "exact", "gains": {"preset": "bandwidth", "bandwidth": 1.0}},
        sim={"duration": 1.0},
    )
    return Scenario.model_validate(base).with_overrides(over) if over else Scenario.model_validate(base)


def test_status_is_the_exit_status_enum_and_reads_as_its_string(tmp_path):
    from flatform import ExitStatus, simulate_batch

    r = simulate(_short())
    assert r.status is ExitStatus.COMPLETED and r._ds is None  # answered without building the Dataset
    assert r.status == "completed" and f"{r.status:>10}" == " completed" and str(r.status) == "completed"
    assert r.statuses == (ExitStatus.COMPLETED,)
    r.dataset  # built: the same answers from the attributes
    assert r.status is ExitStatus.COMPLETED and r.completed
    back = Result.load(r.save(tmp_path / "r.nc"))
    assert back.status is ExitStatus.COMPLETED
    b = simulate_batch([_short(), _short(**{"sim.seed": 3})])
    assert b.statuses == (ExitStatus.COMPLETED, ExitStatus.COMPLETED) and b._ds is None
    b.dataset
    assert b.statuses == (ExitStatus.COMPLETED,) * 2 and all(type(s) is ExitStatus for s in b.statuses)
    assert b.run(1).status is ExitStatus.COMPLETED
    bad = r.dataset.copy()
    bad.attrs["exit_status"] = "exploded"
    with pytest.raises(ValueError, match="exit_status = 'exploded'"):
        Result(bad).status


def test_run_dimension_follows_the_call_not_the_number_of_runs():
    """simulate(sc): no run dimension; a batch (a Simulator given a sequence) has one, of its length."""
    from flatform import Simulator, simulate_batch

    sc, sc2 = _short(), _short(**{"sim.seed": 5})
    single = simulate(sc)
    assert not single.is_batch and "run" not in single.dataset.dims
    two = simulate_batch([sc, sc2])
    assert two.is_batch and two.dataset.sizes["run"] == 2
    sim = Simulator([sc])
    sim.batch = True  # what the simulator records when given a sequence (see the strict xfail below)
    one = sim.run()
    assert one.is_batch and one._ds is None
    ds = one.dataset
    assert one.is_batch and ds.sizes["run"] == 1 and list(ds["exit_status"].values) == ["completed"]
    assert ds["t_end"].values.tolist() == [pytest.approx(1.0)]
    # run 0 of the batch of one is the single run
    for var in single.dataset.data_vars:
        assert np.array_equal(one.run(0).dataset[var].values, single.dataset[var].values, equal_nan=True), var
    assert one.metrics()["runs"][0] == single.metrics() | {"t_end_s": pytest.approx(1.0)}
    assert np.array_equal(ds["states"].values[0], two.dataset["states"].values[0])


def test_simulate_batch_of_one_keeps_its_run_dimension():
    from flatform import simulate_batch

    assert simulate_batch([_short()]).dataset.sizes.get("run") == 1


def test_streamed_batch_of_one_writes_its_run_status(tmp_path):
    from flatform import Simulator

    sim = Simulator([_short()])
    sim.batch = True
    sim.stream_to = tmp_path / "one.nc"
    ds = sim.run().dataset
    assert (tmp_path / "one.nc").exists() and ds.sizes["run"] == 1 and list(ds["exit_status"].values) == ["completed"]
    assert ds["t_end"].values.tolist() == [pytest.approx(1.0)]


def test_to_dataframe_selects_variables_of_one_dimension_set():
    r = simulate(_short())
    ds = r.dataset
    df = r.to_dataframe(["desired", "formation_error"])
    assert list(df.columns) == ["desired", "formation_error"]
    assert df.index.names == ["time", "agent", "axis"] and len(df) == ds["desired"].size
    assert np.array_equal(df["formation_error"].to_numpy(), ds["formation_error"].values.reshape(-1))
    assert len(r.to_dataframe("offsets")) == 4 * 3
    with pytest.raises(ValueError, match="explode.*once per set"):
        r.to_dataframe(["states", "offsets"])
    with pytest.raises(ValueError, match=r"needs the variables.*\(time, agent, state\): states"):
        r.to_dataframe()
    with pytest.raises(ValueError, match=r"variables = \['nope'\]: no such data variable"):
        r.to_dataframe(["states", "nope"])


# ---- the NetCDF file: CF-style metadata, no fill value on coordinates, compression -----------
def _file_checks(path):
    """(variables without units/long_name, coordinates with a _FillValue, uncompressed data variables)."""
    import h5py

    from flatform.results.netcdf import COMPRESSION_LEVEL

    ds = Result.load(path).dataset
    missing = [n for n, v in ds.variables.items() if not v.attrs.get("units") or not v.attrs.get("long_name")]
    with h5py.File(path, "r") as f:
        filled = [n for n in ds.coords if "_FillValue" in f[n].attrs]
        raw = [n for n in ds.data_vars if ds[n].ndim and ds[n].dtype.kind == "f" and (f[n].compression != "gzip" or f[n].compression_opts != COMPRESSION_LEVEL)]
    return ds, missing, filled, raw


def test_every_variable_and_coordinate_has_units_and_long_name(tmp_path):
    from flatform import simulate_batch

    for res in (simulate(_short()), simulate_batch([_short(), _short(**{"sim.seed": 2})])):
        ds = res.dataset
        assert ds.attrs["Conventions"] == "CF-1.8"
        assert [n for n, v in ds.variables.items() if not v.attrs.get("units") or not v.attrs.get("long_name")] == []
        assert ds["time"].attrs["units"] == "s" and ds["formation_error"].attrs["units"] == "m"
        assert ds["states"].attrs["units"].split(", ")[:4] == ["m", "m", "m", "m s-1"]
        back, missing, _, _ = _file_checks(res.save(tmp_path / "r.nc"))
        assert missing == [] and back.attrs["Conventions"] == "CF-1.8"


def test_saved_file_is_compressed_without_fill_values_on_coordinates(tmp_path):
    import os

    res = simulate(_short(**{"sim.duration": 5.0}))
    path = res.save(tmp_path / "r.nc")
    back, _, filled, raw = _file_checks(path)
    assert filled == [] and raw == []
    res.dataset.to_netcdf(tmp_path / "plain.nc", engine="h5netcdf")
    assert os.path.getsize(path) < 0.8 * os.path.getsize(tmp_path / "plain.nc")
    for var in res.dataset.data_vars:  # lossless
        assert np.array_equal(back[var].values, res.dataset[var].values, equal_nan=True), var


def test_streamed_file_has_the_same_metadata_and_compression(tmp_path, monkeypatch):
    from flatform import Simulator
    from flatform.sim import engine

    monkeypatch.setattr(engine, "STREAM_CHUNK_BYTES", 4 * 4 * 8 * 46)  # a few records per write
    sim = Simulator(_short())
    sim.stream_to = tmp_path / "s.nc"
    streamed = sim.run().dataset
    _, missing, filled, raw = _file_checks(tmp_path / "s.nc")
    assert missing == [] and filled == [] and raw == [] and streamed.attrs["Conventions"] == "CF-1.8"


def _can_mount_tmpfs() -> bool:
    import os
    import shutil
    import subprocess

    if not shutil.which("unshare") or os.geteuid() != 0:
        return False
    return subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _can_mount_tmpfs(), reason="needs root and unshare to mount a small tmpfs (a full disk)")
def test_a_full_disk_is_an_error_not_a_crash_and_keeps_the_previous_file(tmp_path):
    """Issue 11: writing run.nc on a full disk segfaulted in h5netcdf's close (exit 139). Now the
    file is built in memory and written atomically: OSError (CLI: exit 2), the old file intact."""
    import subprocess
    import sys

    mnt = tmp_path / "mnt"
    mnt.mkdir()
    code = (
        "import flatform, os\n"
        "sc = flatform.get_scenario('hover-circle').with_overrides({'sim.duration': 5.0})\n"
        "r = flatform.simulate(sc)\n"
        f"open('{mnt}/run.nc', 'wb').write(b'previous')\n"
        "try:\n"
        f"    r.save('{mnt}/run.nc')\n"
        "    print('SAVED')\n"
        "except OSError as e:\n"
        "    print('OSERROR', e.errno, e.filename)\n"
        f"print('LEFT', sorted(os.listdir('{mnt}')), open('{mnt}/run.nc', 'rb').read())\n"
    )
    script = f'mount -t tmpfs -o size=64k tmpfs {mnt} && {sys.executable} -c "{code}"'
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "OSERROR 28" in r.stdout and "run.nc" in r.stdout, r.stdout
    assert "LEFT ['run.nc'] b'previous'" in r.stdout, r.stdout


# ---- streaming to a full disk (issue 11): checked up front and before every chunk -------------
def test_stream_size_estimate_is_an_upper_bound_and_names_its_numbers(tmp_path, monkeypatch):
    import errno

    from flatform import Simulator
    from flatform.results import stream
    from flatform.sim import engine

    monkeypatch.setattr(engine, "STREAM_CHUNK_BYTES", 4 * 4 * 8 * 46)  # several chunks
    sim = Simulator(_short())
    need, records, floats = stream.estimate_stream_bytes(sim)
    per_agent = 25 + (27 if sim.scenarios[0].sim.record_estimates else 0)
    assert floats == 4 * per_agent + 24 + 1 and records == (sim.n_steps - 1) // sim.scenarios[0].sim.record_every + 2
    sim.stream_to = tmp_path / "s.nc"
    sim.run()
    size = (tmp_path / "s.nc").stat().st_size
    assert size <= need  # uncompressed data plus the reserve (HDF5 metadata, chunk padding) bound the file
    monkeypatch.setattr(stream, "free_bytes", lambda folder: need - 1)
    sim2 = Simulator(_short())
    sim2.stream_to = tmp_path / "t.nc"
    with pytest.raises(
        OSError,
        match=rf"not enough free space for streaming {records} records x {floats} floats x 8 bytes "
        rf"\(uncompressed, plus 16 MiB reserve\): needs {need} bytes \(.* MiB\), {need - 1} bytes "
        r"\(.* MiB\) free on the file system of .*; free some space or write elsewhere",
    ) as ei:
        sim2.run()
    assert ei.value.errno == errno.ENOSPC and ei.value.filename == str(tmp_path / "t.nc")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.nc"]  # nothing of t.nc, no temporary file


def test_stream_stops_before_a_chunk_that_does_not_fit(tmp_path, monkeypatch):
    import errno

    from flatform import Simulator
    from flatform.results import RecordStream, stream

    sim = Simulator(_short())
    N = sim.n_runs * sim.n_agents
    rec = RecordStream(tmp_path / "r.nc", sim)

    def chunk(k0, m):
        return (np.arange(k0, k0 + m) * 0.02, np.zeros((m, N, 12)), np.zeros((m, N, 4)), np.zeros((m, N, 3)), None, None)

    rec.append(*chunk(0, 10))
    assert rec.tmp.exists()
    monkeypatch.setattr(stream, "free_bytes", lambda folder: stream.CLOSE_RESERVE_BYTES)
    with pytest.raises(OSError, match=r"not enough free space for 10 more records after 10 \(\d+ bytes uncompressed") as ei:
        rec.append(*chunk(10, 10))
    assert ei.value.errno == errno.ENOSPC
    assert list(tmp_path.iterdir()) == [] and rec._file is None  # closed and removed
    rec.abort()  # idempotent


@pytest.mark.skipif(not _can_mount_tmpfs(), reason="needs root and unshare to mount a small tmpfs (a full disk)")
@pytest.mark.parametrize("case", ["before", "during"])
def test_a_full_disk_while_streaming_is_an_error_not_a_crash(tmp_path, case):
    """Issue 11: the streaming writer wrote with h5netcdf straight to a full disk (a segfault in its
    close). Now: OSError ENOSPC before the run (estimate above the free space) or before the chunk
    that would not fit (here the disk is filled by another file during the stream), no temporary file."""
    import subprocess
    import sys

    mnt = tmp_path / "mnt"
    mnt.mkdir()
    size = "4m" if case == "before" else "40m"
    code = (
        "import os, numpy as np, flatform\n"
        "from flatform import Simulator\n"
        "from flatform.results import RecordStream\n"
        "sc = flatform.get_scenario('hover-circle').with_overrides({'sim.duration': 1.0})\n"
        "sim = Simulator(sc)\n"
        f"out = '{mnt}/run.nc'\n"
        "try:\n"
        "    if '" + case + "' == 'before':\n"
        "        sim.stream_to = out\n"
        "        sim.run()\n"
        "    else:\n"
        "        N = sim.n_runs * sim.n_agents\n"
        "        rec = RecordStream(out, sim)\n"
        "        ch = lambda k, m: (np.arange(k, k + m) * 0.02, np.zeros((m, N, 12)), np.zeros((m, N, 4)), np.zeros((m, N, 3)), None, None)\n"
        "        rec.append(*ch(0, 20))\n"
        "        st = os.statvfs(os.path.dirname(out))\n"
        f"        open('{mnt}/filler', 'wb').write(b'x' * (st.f_bavail * st.f_frsize - (2 << 20)))\n"
        "        rec.append(*ch(20, 20))\n"
        "    print('WRITTEN')\n"
        "except OSError as e:\n"
        "    print('OSERROR', e.errno, e.filename, e.strerror)\n"
        f"print('LEFT', sorted(os.listdir('{mnt}')))\n"
    )
    script = f'mount -t tmpfs -o size={size} tmpfs {mnt} && {sys.executable} -c "{code}"'
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"OSERROR 28 {mnt}/run.nc not enough free space for" in r.stdout, r.stdout
    left = "[]" if case == "before" else "['filler']"
    assert f"LEFT {left}" in r.stdout, r.stdout


def test_state_names_say_dot_not_desired():
    """``Xd`` read like the paper's X^d (desired X): the velocity and rate states are ``*_dot``."""
    from flatform.vehicle import STATE_NAMES

    assert STATE_NAMES == ("X", "Y", "Z", "X_dot", "Y_dot", "Z_dot", "phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot")
    ds = simulate(_short()).dataset
    assert list(ds["state"].values) == list(STATE_NAMES)
    assert "X_dot" in ds["state"].attrs["long_name"] and "Xd" not in ds["state"].attrs["long_name"].split()


def test_files_of_older_versions_load_with_todays_state_names(tmp_path):
    from flatform.results.netcdf import LEGACY_STATE_NAMES, load_dataset, open_dataset, save_dataset
    from flatform.vehicle import STATE_NAMES

    res = simulate(_short())
    back = {v: k for k, v in LEGACY_STATE_NAMES.items()}
    old_names = [back.get(s, s) for s in STATE_NAMES]
    assert old_names[3:6] == ["Xd", "Yd", "Zd"] and old_names[9:] == ["phid", "thetad", "psid"]
    old = res.dataset.assign_coords(state=("state", old_names, res.dataset["state"].attrs))
    path = save_dataset(old, tmp_path / "old.nc")
    lazy = open_dataset(path)
    try:
        for ds in (load_dataset(path), lazy, Result.load(path).dataset):
            assert list(ds["state"].values) == list(STATE_NAMES)
            np.testing.assert_array_equal(ds["states"].sel(state="psi_dot").values, res.dataset["states"].sel(state="psi_dot").values)
            assert "phi_dot" in ds["state"].attrs["long_name"]
    finally:
        lazy.close()
    # today's files load unchanged
    again = load_dataset(save_dataset(res.dataset, tmp_path / "new.nc"))
    assert list(again["state"].values) == list(STATE_NAMES)
