"""The paper's cases A, B and C (model.md, "What the paper reports")."""

import numpy as np
import pytest
from helpers import paper_plan


@pytest.fixture(scope="module")
def runs():
    return {c: paper_plan(c) for c in "ABC"}


def test_case_A_car2_peaks_5_to_6_and_wire2_goes_negative(runs):
    m = runs["A"].metrics()
    assert 5.0 <= m["car2_peak_acceleration"] <= 6.0
    assert m["wire2_min_tension"] < 0.0
    # the capstan lags car 1 until the stop (car 1 descends: RΘ above x1 means behind)
    sol = runs["A"]
    lag = np.asarray(sol.capstan_rim_position - sol.car1_position)
    t = np.asarray(sol.t)
    assert np.all(lag[(t > 0.5) & (t < 11.5)] > 0)


def test_case_B_car2_stays_under_0_4_and_tensions_positive(runs):
    m = runs["B"].metrics()
    assert m["car2_peak_acceleration"] < 0.4
    assert m["wire1_min_tension"] > 0 and m["wire2_min_tension"] > 0
    # stresses lower than in A
    ma = runs["A"].metrics()
    assert m["wire2_max_tension"] < ma["wire2_max_tension"]


def test_case_C_car2_peaks_0_4_to_0_5_and_tensions_positive(runs):
    m = runs["C"].metrics()
    assert 0.4 <= m["car2_peak_acceleration"] <= 0.5
    assert m["wire1_min_tension"] > 0 and m["wire2_min_tension"] > 0


@pytest.mark.parametrize("case", "ABC")
def test_imposed_law_is_followed_exactly(runs, case):
    sol = runs[case]
    m = sol.metrics()
    assert m["car1_peak_acceleration"] == pytest.approx(0.25, rel=1e-12)
    assert m["car1_stop_distance"] == pytest.approx(18.0, rel=1e-12)


@pytest.mark.parametrize("case", "ABC")
def test_torque_impulses_at_the_acceleration_steps(runs, case):
    """The capstan speed jumps where the imposed acceleration steps (t = 0 and 12 s)."""
    sol = runs[case]
    np.testing.assert_allclose(np.asarray(sol.impulse_times), [0.0, 12.0])
    imp = np.asarray(sol.torque_impulses)
    # I·ΔΘ̇ with ΔΘ̇ = m1·Δa/(σw R): equal and opposite at start and stop
    assert abs(imp[0]) > 100 and abs(imp[1]) > 100
    assert imp[0] == pytest.approx(-imp[1], rel=0.01)
