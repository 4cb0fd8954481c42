"""analysis.hold: the exact law's zero-order-hold nonlinearity along the reference (issue 13).

The linear chain holds X^(4) = v over a period; the exact law (14)-(15) holds thrust and torques,
so X^(4) drifts while the attitude turns. The tests check the defect's structure (zero where the
attitude does not turn, first order in T, the linear part equal to the team model's floor) and
its prediction against the nonlinear simulator, harmonic by harmonic.
"""

from __future__ import annotations

import numpy as np

from flatform import simulate
from flatform.analysis import analyze
from flatform.analysis.hold import chain_defects, fit_harmonics, predicted_steady_error
from flatform.estimation import team_frequency_response
from flatform.scenario import get_scenario

IDEAL = "aggressive-team/exact-ideal"  # every agent a leader: each flies on its own, exact feedforward


def _axes(sc):
    from flatform.analysis.model import axis_gains

    return {"x": (sc.estimator.config(sc.sim.control_period), axis_gains(sc, "x")[0])}


def _sim_harmonics(sc, start: float, agent: int = 0, omega: float = 1.5) -> dict[int, float]:
    r = simulate(sc)
    assert r.status == "completed"
    t = r.dataset["time"].values
    fe = r.dataset["formation_error"].values
    keep = t >= start
    e = fe[keep, agent, 0] + 1j * fe[keep, agent, 1]  # X + iY
    ms = np.arange(-4, 5)
    c, *_ = np.linalg.lstsq(np.exp(1j * np.outer(t[keep], ms * omega)), e, rcond=None)
    return {int(m): float(abs(v)) for m, v in zip(ms, c)}


def test_no_defect_at_hover():
    """At hover the vehicle is level and the held inputs are exact: both defects vanish (to the
    integrator's tolerance); on the circle they do not."""
    from flatform import Scenario

    base = get_scenario(IDEAL)
    sc = Scenario.model_validate({**base.model_dump(), "reference": {"kind": "hover"}})
    d = chain_defects(sc.build(), 10.0 + 0.02 * np.arange(20), 7)
    assert np.max(np.abs(d["nonlinear"])) < 1e-12 and np.max(np.abs(d["linear"])) < 1e-12
    d = chain_defects(base.build(), 10.0 + 0.02 * np.arange(20), 7)
    assert np.max(np.abs(d["nonlinear"] - d["linear"])) > 1e-4  # m/s^3, the jerk's defect


def test_the_linear_defect_is_the_team_models_floor():
    """The linear route of analysis.hold (the ZOH chain's one-period defect, its harmonics through
    A_cl) and the linear team model (estimation.team_frequency_response of a leader) agree."""
    sc = get_scenario(IDEAL)
    ps = predicted_steady_error(sc.build(), _axes(sc), 1.5, include_hold=False)
    cfg, gains = _axes(sc)["x"]
    floor = 2.0 * np.abs(team_frequency_response(sc.build().topology, cfg, gains, 1.5, sc.estimator.hold))
    assert np.allclose(ps["linear_per_agent_m"], floor, rtol=1e-6)
    assert 1.0e-4 < floor[0] < 1.1e-4  # 0.105 mm: the linear model's floor


def test_the_hold_nonlinearity_is_first_order_in_the_period():
    """Harmonics -1 and 3 of X + iY exist only through the hold nonlinearity: they halve with T
    (predicted and simulated: 0.196, 0.0986, 0.0494 mm at T = 20, 10, 5 ms, measured)."""
    amps = {}
    for T in (0.02, 0.01):
        sc = get_scenario(IDEAL).with_overrides({"sim.control_period": T})
        h = analyze(sc, bounds=False).to_dict()["predicted_formation_error_detail"]["hold_nonlinearity"]["harmonics_m"]
        amps[T] = (h["-1"], h["3"])
    for k in range(2):
        assert abs(amps[0.01][k] / amps[0.02][k] - 0.5) < 0.02, amps


def test_the_harmonics_match_the_simulator():
    """A single agent with the exact feedforward on the aggressive circle (2 m, 1.5 rad/s, 25 deg):
    the simulated error's harmonics (steady window t >= 14 s) against the prediction."""
    sc = get_scenario(IDEAL).with_overrides({"sim.duration": 24.0})
    a = analyze(sc, bounds=False).to_dict()["predicted_formation_error_detail"]
    pred = a["hold_nonlinearity"]["harmonics_m"]
    sim = _sim_harmonics(sc, 14.0)
    for m in (-1, 1, 3):  # 0.196, 0.212, 0.087 mm simulated
        assert abs(sim[m] / pred[str(m)] - 1.0) < 0.05, (m, sim, pred)
    for m in (-2, 0, 2):  # nothing there, in both
        assert sim[m] < 1e-6 and pred[str(m)] < 1e-6
    assert a["linear_per_agent_m"][0] < 0.4 * a["per_agent_m"][0]  # the linear model alone misses 2/3


def test_fit_harmonics_recovers_a_known_signal():
    t = np.linspace(0.0, 9.0, 500)
    y = 0.3 * np.cos(1.5 * t + 0.2) - 0.1 * np.sin(4.5 * t)
    c, res = fit_harmonics(t, y[:, None], 1.5, 4)
    assert res < 1e-12
    assert abs(abs(c[4 + 1, 0]) - 0.15) < 1e-12 and abs(abs(c[4 + 3, 0]) - 0.05) < 1e-12
