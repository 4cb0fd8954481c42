"""`flatform reproduce robustness` (flatform.report.robustness), end to end on --quick."""

from __future__ import annotations

import csv
import json

import pytest

from flatform.cli import main
from flatform.report import robustness as rb
from flatform.scenario.wind_model import _has_drag


def test_field_exists_follows_the_schema():
    assert rb.field_exists("sensors.position_noise_std")
    assert rb.field_exists("wind.speed_6m")
    assert rb.field_exists("estimator.delay_periods")
    assert not rb.field_exists("sensors.nope")
    assert not rb.field_exists("nosection.field")


def test_scenarios_of_a_point_differ_only_in_the_axis_field_and_seed():
    runs = rb.robustness_scenarios(quick=True, axes=(rb.AXES[0],), methods=("distributed",), say=lambda s: None)
    assert [(p["value"], p["seed"]) for p, _ in runs] == [(0.0, 0), (0.0, 1), (0.02, 0), (0.02, 1)]
    (_, a), (_, b) = runs[0], runs[2]
    assert a.sensors.position_noise_std == 0.0 and b.sensors.position_noise_std == 0.02
    assert a.team.initial.position_error_std == rb.INITIAL_ERROR_STD_M and a.sim.duration == rb.QUICK["duration"]
    assert a.feedforward.mode == "distributed-reference"


def test_quick_run_end_to_end(tmp_path, capsys):
    out = tmp_path / "rob"
    assert main(["reproduce", "robustness", "--quick", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    skipped = [ax.name for ax in rb.AXES if not any(rb.field_exists(f) for f in ax.fields)]
    for name in skipped:
        assert f"robustness: axis {name!r} skipped" in err
    rows = list(csv.DictReader(open(out / "robustness.csv")))
    active = [ax for ax in rb.AXES if ax.name not in skipped]
    assert len(rows) == sum(len(ax.quick) for ax in active) * len(rb.METHODS)
    for ax in active:
        assert (out / f"robustness_{ax.name}.png").stat().st_size > 1000
    assert "<table>" in (out / "report.html").read_text() and "data:image/png;base64" in (out / "report.html").read_text()
    data = json.loads((out / "robustness.json").read_text())
    assert data["settings"]["quick"] is True and len(data["points"]) == len(rows)

    def cell(axis, value, method, col="mean_m"):
        (r,) = [r for r in rows if r["axis"] == axis and float(r["value"]) == value and r["method"] == method]
        return float(r[col])

    for r in rows:
        assert int(r["completed"]) == 2 and float(r["min_m"]) <= float(r["mean_m"]) <= float(r["max_m"])
    # sensor noise raises the error of the methods that track tightly
    for m in ("distributed", "cascaded", "geometric"):
        assert cell("noise", 0.02, m) > cell("noise", 0.0, m)
    # the estimator's delay is read by the distributed-reference feedforward only
    if "delay" in [ax.name for ax in active] and rows[0] and any(r["field"] == "estimator.delay_periods" for r in rows):
        for m in ("observer", "none"):
            assert cell("delay", 4, m) == cell("delay", 1, m)
        assert cell("delay", 4, "distributed") > cell("delay", 1, "distributed")
    # a wind on a plant without drag changes nothing (until the plant's drag is merged)
    sc = rb.robustness_scenarios(quick=True, axes=(rb.AXES[3],), methods=("none",), seeds=1, say=lambda s: None)[0][1]
    if not _has_drag(sc):
        assert "has no effect on this plant" in err
        for m in rb.METHODS:
            assert cell("wind", 15.4, m) == pytest.approx(cell("noise", 0.0, m), rel=0, abs=0)
