"""The three parts of issue 14 together: a rotor plant with drag in Dryden wind over lossy links.

Each part has its own tests (test_plant, test_wind, test_faults); this checks that they
compose: both backends agree to 1e-9 with every one of them on, the wind reaches the plant
through its drag (and only then), and the run is deterministic for its seeds.
"""

import numpy as np
import pytest

from flatform import simulate
from flatform.scenario import get_scenario

WINDY = {
    "team.vehicle.preset": "crazyflie",
    "plant.kind": "rotors",
    "wind.kind": "dryden",
    "wind.speed_6m": 7.7,
    "sim.duration": 2.0,
    "faults.packet_loss": 0.1,
    "faults.seed": 3,
}


@pytest.fixture(scope="module")
def windy_runs():
    sc = get_scenario("hover-circle").with_overrides(WINDY)
    return sc, simulate(sc), simulate(sc.with_overrides({"sim.backend": "numpy"}))


def test_numba_and_numpy_agree_with_rotors_wind_and_loss(windy_runs):
    _, a, b = windy_runs
    assert a.status == b.status
    np.testing.assert_allclose(a.dataset["states"].values, b.dataset["states"].values, rtol=0, atol=1e-9)
    assert a.metrics()["messages"]["lost"] == b.metrics()["messages"]["lost"] > 0


def test_the_wind_acts_through_the_drag_only(windy_runs):
    sc, a, _ = windy_runs
    calm = simulate(sc.with_overrides({"wind.kind": "none", "wind.speed_6m": None}))
    # with drag the wind moves the vehicles (a 7.7 m/s Dryden wind, mm at least over 2 s)
    assert np.nanmax(np.abs(a.dataset["states"].values - calm.dataset["states"].values)) > 1e-3
    nodrag = {"plant.rotor_drag": [0.0, 0.0, 0.0], "plant.parasitic_drag": [0.0, 0.0, 0.0]}
    w0 = simulate(sc.with_overrides(nodrag))
    c0 = simulate(sc.with_overrides({**nodrag, "wind.kind": "none", "wind.speed_6m": None}))
    np.testing.assert_array_equal(w0.dataset["states"].values, c0.dataset["states"].values)


def test_a_windy_faulted_run_is_deterministic_for_its_seeds(windy_runs):
    sc, a, _ = windy_runs
    again = simulate(sc)
    np.testing.assert_array_equal(a.dataset["states"].values, again.dataset["states"].values)
    other = simulate(sc.with_overrides({"wind.seed": 99}))
    assert not np.array_equal(a.dataset["states"].values, other.dataset["states"].values)
