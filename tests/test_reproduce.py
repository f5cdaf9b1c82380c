"""The paper's cases A, B and C (model.md, "What the paper reports")."""

import numpy as np
import pytest
from helpers import paper_plan

import difffun as df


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
def test_torque_impulses_at_the_acceleration_steps(runs, case):
    """The capstan speed jumps where the imposed acceleration steps (t = 0 and 12 s).

    model.md, planner j = 1: RΘ̇ = ẋ1 + [T1,req − k1·e1]/σw with T1,req = m1·ẍ1 + (terms
    continuous in t), and e1 continuous, so a step Δa of ẍ1 makes RΘ̇ jump by
    m1·Δa/σw and the impulse is I·ΔΘ̇ = I·m1·Δa/(σw·R), with m1 the car-1 mass at the
    step (it carries half of its free wire: at the stop l1 = l01 − x1(12 s)) and
    I = I_c + ρ(l01 + l02)R²/2. No gearbox here.
    """
    sol = runs[case]
    np.testing.assert_allclose(np.asarray(sol.impulse_times), [0.0, 12.0])
    p, v0 = df.paper_case(case)
    rho, R = float(p.wire_mass_per_length), float(p.capstan_radius)
    sw = float(p.wire_damping)
    l01, l02 = float(p.wire_length_1), float(p.wire_length_2)
    inertia = float(p.capstan_inertia) + rho * (l01 + l02) * R**2 / 2
    a = -np.sign(v0) * 0.25  # the law's acceleration while it brakes
    x1_stop = np.sign(v0) * 18.0

    def m1(x1):
        m_load = float(p.car_mass + p.passengers_1 * p.passenger_mass)
        return m_load + rho * (l01 - x1) / 2

    expected = [
        inertia * m1(0.0) * a / (sw * R),
        inertia * m1(x1_stop) * (-a) / (sw * R),
    ]
    # Achieved: 5e-8..2.1e-6 relative (worst: case B at t = 0). The residue is not the
    # solver's (the same with rtol 1e-10): difffun takes I·(ṡ(b+ε) − ṡ(b−ε))/R with
    # ε = 1e-9 s at one state y(b), so the law's x1(b ± ε) shifts e1 by ∓v·ε and adds
    # k1·2ε·|v|/σw (2.1e-6 relative for case B's stiff 39 m wire 1), and at the stop
    # tanh(v1(b − ε)/v_ε) adds 1.3e-7. 5e-6 still rejects the t = 0 mass at the stop
    # (2.4e-3 off: ρ·18/2 over m1), the capstan inertia without
    # the wires' halves (I_c alone: 10x off) or the sign.
    np.testing.assert_allclose(
        np.asarray(sol.torque_impulses), expected, rtol=5e-6, atol=0
    )
