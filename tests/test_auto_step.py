"""sim.dt_physics = "auto" (flatform.sim.auto_step): the chosen step keeps the formation
metrics within the tolerance of a reference run (RK4 at 0.1 ms), checked independently here."""

from __future__ import annotations

import pytest

from flatform import simulate, simulate_batch
from flatform.errors import FlatformError, ScenarioError
from flatform.scenario import Scenario, get_scenario
from flatform.sim.auto_step import candidate_steps, resolve_dt_physics

METRICS = ("formation_error_rms_after_settle_m", "formation_error_max_m", "formation_error_max_after_settle_m")


def _short(name="aggressive-team/geometric-ideal", **ov):
    sc = get_scenario(name)
    return sc.with_overrides({"sim.duration": 6.0, "sim.settle_time": 3.0, **ov})


def test_candidates_divide_the_control_period():
    c = candidate_steps(0.02)
    assert c[0] == 0.02 and c[-1] >= 1e-4 * (1 - 1e-9) and c[-1] / 2 < 1e-4
    for h in c:
        assert abs(0.02 / h - round(0.02 / h)) < 1e-9


def test_auto_is_validated_and_has_no_step_before_the_simulator():
    sc = Scenario().with_overrides({"sim.dt_physics": "auto"})
    assert sc.sim.dt_physics == "auto" and sc.sim.dt_physics_tolerance == 1e-4
    with pytest.raises(FlatformError, match="auto"):
        sc.sim.n_sub
    with pytest.raises(ScenarioError, match=r"^sim\.dt_physics: must be > 0 \(an RK4 step in seconds.* or 'auto'"):
        Scenario().with_overrides({"sim.dt_physics": "fast"})
    with pytest.raises(ScenarioError, match=r"^sim\.dt_physics_tolerance"):
        Scenario().with_overrides({"sim.dt_physics_tolerance": 0.0})


@pytest.mark.parametrize("tol", [1e-4, 1e-9])
def test_the_chosen_step_keeps_the_metric_error_below_the_tolerance(tol):
    sc = _short(**{"sim.dt_physics": "auto", "sim.dt_physics_tolerance": tol})
    dt, trail = resolve_dt_physics(sc, simulate)
    assert trail[-1][0] == dt and trail[-1][1] <= tol
    run = simulate(sc)
    assert run.dataset.attrs["dt_physics"] == pytest.approx(dt)
    ref = simulate(sc.with_overrides({"sim.dt_physics": 1e-4}))
    m, mref = run.metrics(), ref.metrics()
    for k in METRICS:
        assert abs(m[k] - mref[k]) <= tol, k
    if tol == 1e-4:
        assert dt == 0.02  # the ideal plant is accurate at the control period (benchmarks/README.md)
    else:
        assert dt < 0.02
        # the next larger step is not good enough by the estimate, and truly worse than the tolerance allows for margin
        bigger = simulate(sc.with_overrides({"sim.dt_physics": 2 * dt})).metrics()
        assert max(abs(bigger[k] - mref[k]) for k in METRICS) > max(abs(m[k] - mref[k]) for k in METRICS)


def test_a_batch_of_auto_runs_shares_the_smallest_step():
    a = _short(**{"sim.dt_physics": "auto", "sim.dt_physics_tolerance": 1e-9})
    b = _short(**{"sim.dt_physics": "auto"})
    res = simulate_batch([a, b])
    assert res.dataset.attrs["dt_physics"] == pytest.approx(resolve_dt_physics(a, simulate)[0])


def test_auto_sees_a_fast_motor_where_rk4_at_the_control_period_goes_unstable():
    # first-order motors (tau_m = 5 ms): RK4 on w' = -w / tau_m is stable only for h < 2.785 tau_m
    # = 13.9 ms, so 20 ms diverges and auto must take 10 ms; with the crazyflie's own 72 ms, 20 ms
    from flatform import Simulator

    rotors = {"plant.kind": "rotors", "team.vehicle.preset": "crazyflie", "sim.duration": 10.0, "sim.settle_time": 5.0}
    fast = get_scenario("hover-circle").with_overrides({**rotors, "plant.motor_time_constant": 0.005})
    at20 = simulate(fast.with_overrides({"sim.dt_physics": 0.02}))
    ref = simulate(fast.with_overrides({"sim.dt_physics": 1e-4}))
    assert not (abs(at20.metrics()["formation_error_max_m"] - ref.metrics()["formation_error_max_m"]) < 1e-4)
    assert Simulator(fast.with_overrides({"sim.dt_physics": "auto"})).dt == pytest.approx(0.01)
    at10 = simulate(fast.with_overrides({"sim.dt_physics": 0.01}))
    assert abs(at10.metrics()["formation_error_max_m"] - ref.metrics()["formation_error_max_m"]) < 1e-4
    slow = get_scenario("hover-circle").with_overrides(rotors)  # the preset's tau_m = 72 ms
    assert Simulator(slow.with_overrides({"sim.dt_physics": "auto"})).dt == pytest.approx(0.02)
