"""`flatform design` and `flatform analyze --json` from the command line."""

from __future__ import annotations

import json

from flatform.analysis import analyze
from flatform.cli import main
from flatform.scenario import load_scenario


def test_design_writes_a_stable_scenario(tmp_path, capsys):
    out = tmp_path / "designed.toml"
    rc = main(
        [
            "design",
            "paper-simulation/with-feedforward",
            "--controller-bandwidths",
            "0.3,0.45,2.0",
            "--observer-bandwidths",
            "10,50",
            "--top",
            "3",
            "--write",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "stable configurations" in text and "observer" in text
    sc = load_scenario(out)
    assert sc.controller.gains.bandwidth == 0.45 and sc.observer.bandwidth == 50.0 and sc.feedforward.mode == "observer"
    a = analyze(sc)
    assert a.stable and a.network["stable"] and a.network["spectral_radius"] < 1.0
    # no feedforward on the same grid: predicted error about the circle's radius
    assert a.predicted_formation_error_sampled < 0.05


def test_design_json_and_bad_grid(capsys):
    assert main(["design", "paper-simulation/with-feedforward", "--controller-bandwidths", "0.45", "--observer-bandwidths", "50", "--json"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    modes = {d["ff_mode"] for d in data["configurations"]}
    assert modes == {"none", "observer"}
    rows = {d["ff_mode"]: d for d in data["configurations"]}
    assert rows["observer"]["predicted_formation_error_sampled"] < rows["none"]["predicted_formation_error_sampled"] / 100
    assert main(["design", "paper-simulation", "--controller-bandwidths", "fast"]) == 2
    assert "comma-separated" in capsys.readouterr().err


def test_analyze_json_is_one_object(capsys):
    assert main(["analyze", "paper-simulation/without-feedforward", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    net = data["network"]
    assert net["stable"] is False and abs(net["max_real_part"] - 0.22754) < 1e-4  # Table 2 on the ring
    for key in ("agent_poles", "observer_poles", "gbar_eigenvalues", "network", "bounds"):
        assert key in data


def test_design_chooses_saturation_bounds_by_simulation(tmp_path, capsys):
    """The linear analysis cannot rank bounds (saturation inactive); the simulation can: with the
    observer starting from zero, unbounded feedforward tips the vehicles over in the first
    steps (Remark 5) while the paper's bounds (33)-(34) keep the run and reach ~1 cm."""
    out = tmp_path / "b.toml"
    rc = main(
        [
            "design",
            "paper-simulation/with-feedforward",
            "--controller-bandwidths",
            "0.45",
            "--observer-bandwidths",
            "50",
            "--bounds",
            "inf,3.5e-3,3.5e-4,3.5e-5;inf,inf,inf,inf",
            "--simulate-top",
            "1",
            "--write",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    lines = [ln for ln in text.splitlines() if "observer" in ln and ("completed" in ln or "diverged" in ln)]
    assert "completed" in lines[0] and "0.0035" in lines[0] and "diverged" in lines[1]
    rms = float(lines[0].split()[-1])
    assert rms < 0.02
    sc = load_scenario(out)
    assert sc.feedforward.mode == "observer-saturated" and sc.feedforward.bounds[1] == 3.5e-3


def test_design_says_when_nothing_tracks_and_writes_nothing(tmp_path, capsys):
    """Issue 12: `--write` wrote a 'best' whose predicted error was the size of the reference.
    The ramped circle of sec. 5.3 (2 m at 1.3 m/s) is too fast for every stable design here."""
    out = tmp_path / "x.toml"
    rc = main(["design", "paper-experiment/with-feedforward", "--controller-bandwidths", "0.3,0.45", "--observer-bandwidths", "50", "--write", str(out)])
    assert rc == 2 and not out.exists()
    cap = capsys.readouterr()
    assert "0 track (predicted error within 10 % of the reference's amplitude 2 m)" in cap.out
    assert "nothing in the grid tracks" in cap.out
    assert "--write: nothing written: no configuration in the grid tracks" in cap.err
    lines = cap.out.splitlines()
    base = [ln for ln in lines if ln.split()[:1] == ["base"]]
    assert len(base) == 1 and "unstable" in base[0] and "paper" in base[0]  # Table 2 and (38) as given
    ranked = [ln for ln in lines if ln.split()[:1] and ln.split()[0].isdigit()]
    assert ranked and all(ln.split()[-1] == "no" for ln in ranked)


def test_design_baseline_row_and_tracking_flag_in_json(capsys):
    from flatform.design import TRACKING_FRACTION

    assert main(["design", "paper-simulation/with-feedforward", "--controller-bandwidths", "0.45", "--observer-bandwidths", "50", "--json"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert data["tracking_fraction"] == TRACKING_FRACTION == 0.1
    base = data["baseline"]
    assert base["rank"] == "base" and base["overrides"] == {} and base["stable"] is False and base["tracks"] is False
    assert base["predicted_formation_error"] is None and base["spectral_radius"] > 1.0
    rows = {d["ff_mode"]: d for d in data["configurations"]}
    assert rows["observer"]["tracks"] is True and rows["observer"]["reference_amplitude_m"] == 3.0
    assert rows["none"]["stable"] is True and rows["none"]["tracks"] is False  # stable, error about the radius


def test_design_help_says_what_write_does_when_nothing_tracks(capsys):
    assert main(["design", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "best-ranked configuration that tracks" in text and "nothing is written and the exit status is 2" in text


# ---- issue 13: the design search over the distributed reference estimator's fields -------------
LINE8 = [
    "aggressive-team/exact-distributed",
    "--set",
    "team.n_agents=8",
    "--set",
    "graph.kind=line",
    "--set",
    "formation.shape=line",
    "--set",
    "estimator.delay_periods=3",
]


def test_design_searches_the_estimator_where_the_default_is_not_optimal(tmp_path, capsys):
    """A line of 8 agents (depth 7) with messages 3 periods late: the default estimator (gain 1,
    7 orders) lags the 25-degree circle by 22.8 mm (predicted and simulated); the search over
    gain x orders x prediction x hold finds gain 1.5 and 9 orders at 0.447 mm, writes it, and
    the written file loads, validates and flies as predicted (measured 0.453 mm, 1.4 %)."""
    import numpy as np

    from flatform import simulate

    out = tmp_path / "designed.toml"
    rc = main(["design", *LINE8, "--controller-bandwidths", "2", "--top", "5", "--json", "--write", str(out)])
    assert rc == 0
    lines = capsys.readouterr().out.strip().splitlines()
    data = json.loads(next(ln for ln in lines if ln.startswith("{")))
    base, best = data["baseline"], data["configurations"][0]
    assert {d["ff_mode"] for d in data["configurations"]} == {"distributed-reference"}
    assert base["estimator"]["gain"] == 1.0 and base["estimator"]["orders"] == 7
    assert 0.02 < base["predicted_formation_error_sampled"] < 0.025  # 22.8 mm
    assert best["stable"] and best["tracks"] and best["estimator"]["spectral_radius"] < 1.0
    assert (best["estimator"]["gain"], best["estimator"]["orders"], best["estimator"]["prediction"], best["estimator"]["hold"]) == (1.5, 9, True, "mean")
    assert best["predicted_formation_error_sampled"] < base["predicted_formation_error_sampled"] / 40  # 0.447 mm
    assert best["overrides"]["estimator.orders"] == 9
    sc = load_scenario(out)  # loads and validates
    assert (sc.estimator.gain, sc.estimator.orders, sc.estimator.delay_periods, sc.feedforward.mode) == (1.5, 9, 3, "distributed-reference")
    assert main(["check", str(out)]) == 0
    capsys.readouterr()
    run = sc.with_overrides({"sim.duration": 24.0, "sim.settle_time": 14.0})  # after the deepest agent's transient
    m = simulate(run).metrics()
    sim = max(m["per_agent"][str(i)]["formation_error_rms_after_settle_m"] for i in range(8))
    pred = analyze(run, bounds=False).predicted_formation_error
    assert abs(sim / pred - 1.0) < 0.05, (sim, pred)
    assert np.isclose(pred, best["predicted_formation_error_sampled"], rtol=1e-6)


def test_design_estimator_grid_bad_input_exits_2_naming_it(capsys):
    for args, frag in (
        (["--estimator", "gamma=1"], "'gamma' is not an estimator field"),
        (["--estimator", "gain"], "expected FIELD=V1,V2"),
        (["--estimator", "gain=3"], "estimator.gain"),
        (["--estimator", "orders=13"], "estimator.orders"),
        (["--estimator", "hold=zoh"], "estimator.hold"),
    ):
        rc = main(["design", "aggressive-team/exact-distributed", "--controller-bandwidths", "2", *args])
        err = capsys.readouterr().err
        assert rc == 2, args
        lines = [ln for ln in err.splitlines() if not ln.startswith("flatform: warning:")]
        assert len(lines) == 1 and frag in lines[0] and "Traceback" not in err, (args, err)


def test_design_search_api_takes_an_estimator_grid():
    """The upstream relay on the paper ring: every gain and order >= 7 sits at the hold floor;
    ties within 1 % go to fewer orders, then to the faster estimator (gain 1: deadbeat)."""
    from flatform.design import design_search
    from flatform.errors import ParameterError
    from flatform.scenario import get_scenario

    sc = get_scenario("aggressive-team/exact-distributed")
    rows = design_search(sc, [2.0], [50.0], ff_modes=["distributed-reference"], estimator_grid={"gain": [0.5, 1.0], "orders": [7, 9]}, rank_by="sampled")
    assert len(rows) == 4
    assert (rows[0]["estimator"]["gain"], rows[0]["estimator"]["orders"], rows[0]["estimator"]["spectral_radius"]) == (1.0, 7, 0.0)
    assert abs(rows[0]["predicted_formation_error_sampled"] - 2.976e-4) < 2e-6
    from flatform.design import refine_by_simulation

    sim = refine_by_simulation(sc, rows[:1], [(float("inf"),) * 4])  # one run: the estimator's fields applied
    assert len(sim) == 1 and sim[0]["exit_status"] == "completed" and sim[0]["overrides"]["estimator.orders"] == 7
    assert abs(sim[0]["simulated_rms_after_settle_m"] / rows[0]["predicted_formation_error_sampled"] - 1.0) < 0.05  # 0.288 vs 0.298 mm
    import pytest

    with pytest.raises(ParameterError, match="estimator_grid"):
        design_search(sc, [2.0], [50.0], ff_modes=["distributed-reference"], estimator_grid={"delay": [1]})
