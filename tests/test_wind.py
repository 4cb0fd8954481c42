"""Wind fields (flatform.wind): Dryden PSD and variance vs MIL-F-8785C, gust shape, constant,
chunking, seeding, RotorPy's filters where they share the form, and the scenario section."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal as ss

from flatform.errors import ScenarioError
from flatform.scenario import Scenario, WindModel
from flatform.scenario.wind_model import wind_warnings
from flatform.wind import FT, WindField, dryden_discrete, dryden_filters, dryden_scales, gust_profile


def _dryden(**kw):
    return WindModel(kind="dryden", **{"speed_6m": 7.7, "altitude": 5.0, "mean": (4.0, 3.0, 0.0), **kw})


def test_scales_are_the_handbook_formulas():
    # MIL-F-8785C 3.7.2.3 at h = 100 ft, W20 = 30 kt: L_w = 100 ft, L_u = 100/(0.177+0.0823)^1.2 ft
    L, s = dryden_scales(100 * FT, 30 * 0.514444)
    base = 0.177 + 0.000823 * 100
    assert L[2] == pytest.approx(100 * FT, rel=1e-12)
    assert L[0] == L[1] == pytest.approx(100 / base**1.2 * FT, rel=1e-12)
    assert L[0] / FT == pytest.approx(504.7, rel=2e-3)  # ~505 ft, the handbook's figure at 100 ft
    assert s[2] == pytest.approx(0.1 * 30 * 0.514444, rel=1e-12)
    assert s[0] / s[2] == pytest.approx(1 / base**0.4, rel=1e-12)
    # below 10 ft the 10 ft values
    assert np.array_equal(dryden_scales(1.0, 5.0)[0], dryden_scales(10 * FT, 5.0)[0])


def _psd_welch(x, fs):
    f, p = ss.welch(x, fs=fs, nperseg=4096, axis=0)
    return f, p.mean(axis=1)  # mean over agents


def test_dryden_psd_and_variance_match_the_model():
    dt = 0.02
    m = WindModel(kind="dryden", sigma=(1.0, 0.8, 0.5), length_scale=(40.0, 40.0, 5.0), airspeed=10.0)
    n_agents, n_steps = 64, 2**15
    f = WindField(m, n_agents, dt, seed=7)
    w = f.samples(0, n_steps)  # no mean wind: u along X, v along Y, w along Z
    fr, _ = ss.welch(w[:, 0, 0], fs=1 / dt, nperseg=4096)
    # the analytic one-sided PSD per Hz, written out here: Phi(om) 2 pi (MIL-F-8785C)
    V = 10.0
    om = 2 * np.pi * fr

    def phi_u(L, s):
        return s**2 * 2 * L / (np.pi * V) / (1 + (L * om / V) ** 2) * 2 * np.pi

    def phi_v(L, s):
        x2 = (L * om / V) ** 2
        return s**2 * L / (np.pi * V) * (1 + 3 * x2) / (1 + x2) ** 2 * 2 * np.pi

    expect = [phi_u(40.0, 1.0), phi_v(40.0, 0.8), phi_v(5.0, 0.5)]
    for c, (L, sig) in enumerate([(40.0, 1.0), (40.0, 0.8), (5.0, 0.5)]):
        _, p = _psd_welch(w[:, :, c], 1 / dt)
        corner = V / L / (2 * np.pi)  # Hz
        # the band that holds most of the variance: a third of the corner to 20 corners (<= 5 Hz,
        # where aliasing of the sampled process is below 2 %), averaged over third-octave bands
        lo, hi = corner / 3, min(20 * corner, 5.0)
        edges = np.geomspace(lo, hi, 12)
        worst = 0.0
        for a, b in zip(edges[:-1], edges[1:]):
            sel = (fr >= a) & (fr < b)
            if sel.sum() < 2:
                continue
            ratio = p[sel].mean() / expect[c][sel].mean()
            worst = max(worst, abs(ratio - 1))
            assert abs(ratio - 1) < 0.10, (c, a, b, ratio)
        # variance vs sigma^2 (64 x 2^15 samples, correlated over L / V: a few % spread)
        assert np.var(w[:, :, c]) == pytest.approx(sig**2, rel=0.05)


def test_dryden_lag_one_correlation_is_exact():
    # u is first order: R(T) / R(0) = exp(-V T / L) for the continuous process (independent of the filter code)
    m = WindModel(kind="dryden", sigma=(1.0, 1.0, 1.0), length_scale=(2.0, 30.0, 30.0), airspeed=5.0)
    w = WindField(m, 2000, 0.02, seed=3).samples(0, 400)[:, :, 0]
    r1 = np.mean(w[1:] * w[:-1]) / np.mean(w * w)
    assert r1 == pytest.approx(math.exp(-5.0 * 0.02 / 2.0), abs=0.004)
    # and the model's covariance: C Ad P C' / C P C' is that number to 1e-12
    d = dryden_discrete((2.0, 30.0, 30.0), (1.0, 1.0, 1.0), 5.0, 0.02)
    c = d.C[0]
    assert c @ d.Ad @ d.P @ c / (c @ d.P @ c) == pytest.approx(math.exp(-0.05), rel=1e-12)
    assert np.allclose(d.C @ d.P @ d.C.T, np.eye(3), atol=1e-12)  # stationary variance = sigma^2


def test_samples_do_not_depend_on_the_chunking_and_are_seeded():
    m = _dryden()
    a = WindField(m, 5, 0.02, seed=11).samples(0, 300)
    f = WindField(m, 5, 0.02, seed=11)
    b = np.concatenate([f.samples(0, 1), f.samples(1, 120), f.samples(121, 179)])
    assert np.array_equal(a, b)
    c = WindField(m, 5, 0.02, seed=12).samples(0, 300)
    assert not np.allclose(a, c)
    # independent agents: the cross-correlation of two agents' streams is ~0
    w = WindField(m, 2, 0.02, seed=1).samples(0, 20000)
    u0, u1 = w[:, 0, 0] - 4.0, w[:, 1, 0] - 3.0
    assert abs(np.corrcoef(w[:, 0, 2], w[:, 1, 2])[0, 1]) < 0.1
    assert np.isfinite(u0).all() and np.isfinite(u1).all()
    with pytest.raises(Exception, match="k0 = 5"):
        WindField(m, 5, 0.02).samples(5, 10)


def test_turbulence_axes_follow_the_mean_wind():
    m = WindModel(kind="dryden", sigma=(1.0, 0.0, 0.0), length_scale=(10.0, 10.0, 10.0), mean=(3.0, 4.0, 0.0))
    w = WindField(m, 3, 0.02, seed=0).samples(0, 200) - np.array([3.0, 4.0, 0.0])
    # only u: along (0.6, 0.8, 0)
    assert np.allclose(w[..., 0] * 0.8, w[..., 1] * 0.6, atol=1e-12)
    assert np.allclose(w[..., 2], 0.0)


def test_gust_is_the_one_minus_cosine_formula_and_constant_is_exact():
    dt = 0.02
    m = WindModel(kind="gust", mean=(1.0, 0.0, 0.0), gust_start=0.5, gust_duration=1.0, gust_amplitude=(2.0, -1.0, 0.5))
    w = WindField(m, 3, dt).samples(0, 100)
    t = np.arange(100) * dt
    for k, tk in enumerate(t):
        s = (tk - 0.5) / 1.0
        shape = 0.5 * (1 - math.cos(2 * math.pi * s)) if 0 <= s <= 1 else 0.0
        assert np.allclose(w[k], np.array([1.0, 0.0, 0.0]) + shape * np.array([2.0, -1.0, 0.5]), atol=1e-15)
    assert np.allclose(w[int(round(1.0 / dt))], [3.0, -1.0, 0.5])  # the peak at t0 + D/2
    assert np.array_equal(gust_profile([0.4, 1.6], 0.5, 1.0, (1.0, 1.0, 1.0)), np.zeros((2, 3)))
    c = WindField(WindModel(kind="constant", mean=(1.5, -2.0, 0.25)), 4, dt).samples(0, 7)
    assert c.shape == (7, 4, 3) and np.all(c == np.array([1.5, -2.0, 0.25]))
    z = WindField(None, 2, dt).samples(0, 3)
    assert not WindField(None, 2, dt).active and np.all(z == 0)


def test_filters_match_rotorpy_where_they_share_the_form(monkeypatch):
    import sys
    import types

    pytest.importorskip("rotorpy")
    if "torch" not in sys.modules:  # dryden_utils imports torch for its batched classes only
        try:
            import torch  # noqa: F401
        except ImportError:
            monkeypatch.setitem(sys.modules, "torch", types.ModuleType("torch"))
    from rotorpy.wind.dryden_utils import GustModelBase

    V, L, sig, dt = 3.0, 12.0, 0.7, 0.01
    # RotorPy writes the MIL-HDBK-1797 form with 2 L: its GustModelBase(V, L/2, sigma) is our H_v(L)
    g = GustModelBase(V, L / 2, sig)
    num, den = dryden_filters((L, L, L), (sig, sig, sig), V)[1]
    # ours: g (sqrt3 tc s + 1) / (tc^2 s^2 + 2 tc s + 1); RotorPy: (alpha + beta s) / (1 + delta s + gamma s^2)
    assert num[1] == pytest.approx(g.alpha, rel=1e-12) and num[0] == pytest.approx(g.beta, rel=1e-12)
    assert den[1] == pytest.approx(g.delta, rel=1e-12) and den[0] == pytest.approx(g.gamma, rel=1e-12)
    # its difference equation is the Tustin (bilinear) discretization of that filter
    bz, az = ss.cont2discrete((num, den), dt, method="bilinear")[:2]
    C1 = 1.0 + 2 * g.delta / dt + 4 * g.gamma / dt / dt
    C2 = 2.0 - 8 * g.gamma / dt / dt
    C3 = 1.0 - 2 * g.delta / dt + 4 * g.gamma / dt / dt
    C4, C5, C6 = g.alpha + 2 * g.beta / dt, 2 * g.alpha, g.alpha - 2 * g.beta / dt
    assert np.allclose(np.ravel(bz), [C4 / C1, C5 / C1, C6 / C1], rtol=1e-10)
    assert np.allclose(az, [1.0, C2 / C1, C3 / C1], rtol=1e-10)
    # where they differ: RotorPy's u filter has that second-order form too, ours is first order
    assert len(dryden_filters((L, L, L), (sig, sig, sig), V)[0][1]) == 2


def test_wind_section_validation_and_warning():
    sc = Scenario()
    assert sc.wind.kind == "none" and wind_warnings(sc) == []
    with pytest.raises(ScenarioError, match=r"^wind\.speed_6m: kind = 'dryden' needs speed_6m"):
        sc.with_overrides({"wind.kind": "dryden"})
    with pytest.raises(ScenarioError, match=r"^wind\.gust_amplitude: applies only to kind = 'gust'"):
        sc.with_overrides({"wind.kind": "constant", "wind.gust_amplitude": [1.0, 0.0, 0.0]})
    with pytest.raises(ScenarioError, match=r"^wind\.altitude"):
        sc.with_overrides({"wind.kind": "dryden", "wind.speed_6m": 5.0, "wind.altitude": 400.0})
    with pytest.raises(ScenarioError, match=r"^wind\.airspeed"):
        sc.with_overrides({"wind.kind": "dryden", "wind.speed_6m": 0.0})
    w = sc.with_overrides({"wind.kind": "constant", "wind.mean": [1.0, 0.0, 0.0]})
    (msg,) = wind_warnings(w)
    assert msg.startswith("wind.kind: 'constant' has no effect on this plant") and "\n" not in msg
    # switching the kind resets the previous kind's fields
    d = sc.with_overrides({"wind.kind": "dryden", "wind.speed_6m": 5.0})
    assert d.with_overrides({"wind.kind": "constant"}).wind.speed_6m is None


def test_setup_makes_the_batch_wind_chunks():
    from flatform.sim.setup import wind_chunk, wind_fields

    a = Scenario().with_overrides({"wind.kind": "constant", "wind.mean": [1.0, 2.0, 3.0]}).build()
    b = Scenario().with_overrides({"wind.kind": "dryden", "wind.speed_6m": 5.0, "sim.seed": 4}).build()
    assert wind_fields([Scenario().build()], 0.02) is None
    assert wind_chunk(None, 0, 5, 8).shape == (0, 8, 3)
    fs = wind_fields([a, b], 0.02)
    W = np.concatenate([wind_chunk(fs, 0, 10, 8), wind_chunk(fs, 10, 5, 8)])
    assert W.shape == (15, 8, 3) and np.all(W[:, :4] == [1.0, 2.0, 3.0])
    alone = WindField(b.scenario.wind, 4, 0.02, seed=4).samples(0, 15)  # the run's sim.seed
    assert np.array_equal(W[:, 4:], alone)


def test_a_run_with_wind_feeds_its_chunks_to_the_rotor_plant_and_the_ideal_plant_feels_nothing(monkeypatch):
    from flatform import simulate
    from flatform.sim import numba_backend

    sc = Scenario().with_overrides({"sim.duration": 2.0, "sim.record_estimates": False})
    windy = sc.with_overrides({"wind.kind": "dryden", "wind.speed_6m": 7.7})
    seen = []
    real = numba_backend.wind_chunk

    def spy(fields, k0, m, n_total):
        out = real(fields, k0, m, n_total)
        seen.append(out.shape)
        return out

    monkeypatch.setattr(numba_backend, "wind_chunk", spy)
    # the ideal plant (eq. 3) has no drag: a warning, no wind chunk, the same states
    assert wind_warnings(windy)
    a, b = simulate(sc), simulate(windy)
    assert all(s[0] == 0 for s in seen)
    assert np.array_equal(a.dataset["states"].values, b.dataset["states"].values)
    # the rotor plant with the crazyflie's drag feels it: chunks of every period, other states
    rotors = {"team.vehicle.preset": "crazyflie", "plant.kind": "rotors"}
    calm, gusty = sc.with_overrides(rotors), windy.with_overrides(rotors)
    assert not wind_warnings(gusty)
    seen.clear()
    c = simulate(calm)
    assert all(s[0] == 0 for s in seen)
    seen.clear()
    d = simulate(gusty)
    assert all(s[1:] == (4, 3) for s in seen) and sum(s[0] for s in seen) == sc.sim.n_steps
    assert not np.array_equal(c.dataset["states"].values, d.dataset["states"].values)


def test_wind_seed_overrides_the_run_seed():
    from flatform.sim.setup import wind_fields

    base = {"wind.kind": "dryden", "wind.speed_6m": 5.0, "sim.seed": 4}
    own = Scenario().with_overrides({**base, "wind.seed": 9}).build()
    run = Scenario().with_overrides(base).build()
    w9 = wind_fields([own], 0.02)[0].samples(0, 50)
    w4 = wind_fields([run], 0.02)[0].samples(0, 50)
    assert np.array_equal(w9, WindField(own.scenario.wind, 4, 0.02, seed=9).samples(0, 50))
    assert not np.allclose(w9, w4)
