"""Issue 7: drive train, audit, track profile, tension-only wires, closed-loop drives."""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import difffun as df
from difffun import model  # the public model functions

SMOOTH = df.Polynomial4567(12.0)


@pytest.fixture
def run_cli(capsys):
    from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

    def run(argv):
        rc = main(argv)
        out, err = capsys.readouterr()
        return rc, out, err

    return run
COLS = ("capstan_angle", "capstan_speed", "car1_position", "car2_position",
        "wire1_tension", "wire2_tension", "motor_torque")


# ----------------------------------------------------------------------------- gearbox


def test_gearbox_with_unit_efficiency_and_no_inertia_reproduces_the_core_exactly():
    p, v0 = df.paper_case("A")
    base = df.plan(p, v0, df.ConstantDeceleration(0.25))
    geared = df.plan(p.replace(gearbox=df.Gearbox(ratio=37.0)), v0,
                     df.ConstantDeceleration(0.25))
    for c in COLS:
        np.testing.assert_array_equal(np.asarray(getattr(geared, c)),
                                      np.asarray(getattr(base, c)))


@pytest.mark.slow  # 16 s; the gear loss closes the power balance in the default run
def test_gear_efficiency_raises_the_energy_drawn_by_the_expected_loss():
    p, v0 = df.paper_case("C")
    eta = 0.9
    ideal = df.plan(p, v0, SMOOTH, audit=True)
    lossy = df.plan(p.replace(gearbox=df.Gearbox(ratio=40.0, efficiency=eta)), v0, SMOOTH,
                    audit=True)
    e1, e2 = ideal.energy, lossy.energy
    drawn, regen = float(e1["motor_drawn"][-1]), float(e1["motor_regenerated"][-1])
    assert drawn > 0 and regen > 0  # the stop both draws and regenerates
    np.testing.assert_allclose(float(e2["motor_drawn"][-1]), drawn / eta, rtol=1e-6)
    np.testing.assert_allclose(float(e2["motor_regenerated"][-1]), regen * eta, rtol=1e-6)
    np.testing.assert_allclose(float(e2["gear_loss"][-1]),
                               drawn * (1 / eta - 1) + regen * (1 - eta), rtol=1e-6)
    a = df.audit(lossy)
    assert a.summary["energy_drawn"] > df.audit(ideal).summary["energy_drawn"]
    assert np.all(np.asarray(a.powers["gear_loss"]) >= -1e-9)


def test_motor_inertia_is_reflected_by_the_ratio_squared():
    """i²·(J_m + J_gear) + J_wheel adds to the capstan inertia: with the capstan's
    kinematics prescribed, the torque grows by exactly that times Θ̈ (a short run:
    the claim holds at every sample)."""
    p, v0 = df.paper_case("C")
    gb = df.Gearbox(ratio=30.0, motor_inertia=1.5, gear_inertia=0.5, wheel_inertia=100.0)
    assert float(gb.reflected_inertia) == pytest.approx(900 * 2.0 + 100.0)
    kw = dict(duration=13.0, dt_save=0.1)
    a = df.simulate(p, v0, SMOOTH, **kw)
    b = df.simulate(p.replace(gearbox=gb), v0, SMOOTH, **kw)  # kinematics prescribed
    extra = np.asarray(b.motor_torque - a.motor_torque)
    np.testing.assert_allclose(extra, 1900.0 * np.asarray(a.capstan_acceleration), atol=1e-6)


def test_mesh_forces_and_motor_limits():
    mesh = df.GearMesh(module=0.02, teeth=80, pressure_angle=math.radians(20),
                       helix_angle=math.radians(15))
    ft, fr, fa = df.mesh_forces(mesh, 8000.0)
    assert float(ft) == pytest.approx(8000.0 / 0.8)
    assert float(fr) == pytest.approx(float(ft) * math.tan(math.radians(20)))
    assert float(fa) == pytest.approx(float(ft) * math.tan(math.radians(15)))
    lim = df.MotorLimits(max_torque=1000.0, max_power=50e3)
    m = jnp.linspace(-5000, 5000, 201)
    for w in (0.0, 20.0, 100.0):
        sat = lim.saturate(m, w)
        cap = min(1000.0, 50e3 / w) if w else 1000.0
        assert float(jnp.max(jnp.abs(sat))) <= cap * (1 + 1e-12)
        assert bool(jnp.all(jnp.diff(sat) > 0))  # monotone
    small = lim.saturate(jnp.array(400.0), 0.0)
    assert abs(float(small) - 400.0) / 400.0 < 5e-4
    g = jax.grad(lambda x: lim.saturate(x, 10.0))(900.0)
    assert 0 < float(g) < 1
    with pytest.raises(df.DifffunInputError, match="efficiency"):
        df.Gearbox(ratio=10.0, efficiency=95.0)


# --------------------------------------------------------------------- power balance


# Limits ~10x what is achieved (2026-12-16: 2.4e-8 with rho = 0, 2.5e-7 with rho = 6,
# the ideal law's run being the worst of the three): the balance is exact up to the
# solver's tolerance, so a missing or wrong power term fails by orders of magnitude.
@pytest.mark.parametrize("rho,limit", [(0.0, 2.5e-7), (6.0, 2.5e-6)])
def test_power_balance_closes_for_the_ideal_law_and_the_closed_loops(rho, limit):
    p, v0 = df.paper_case("B", wire_mass_per_length=rho,
                          gearbox=df.Gearbox(ratio=40.0, efficiency=0.93, motor_inertia=1.0))
    ideal = df.plan(p, v0, SMOOTH, audit=True)
    pi = df.simulate(p, v0, df.ClosedLoop(df.SpeedPI(ideal.capstan_law())), audit=True)
    stop = df.simulate(p, v0, df.ClosedLoop(df.EnergyShapingStop(target=18.0)),
                       duration=30.0, audit=True)
    for sol in (ideal, pi, stop):
        bal = df.power_balance(sol)
        assert float(bal["relative_residual"]) <= limit
        # The instantaneous balance of the audit holds at every sample, too.
        a = df.audit(sol)
        r = np.asarray(a.powers["residual"])[1:-1]
        assert np.max(np.abs(r)) <= 1e-8 * np.max(np.abs(np.asarray(a.powers["input"])))
    if rho == 0.0:
        assert float(jnp.max(jnp.abs(ideal.energy["mass_transfer"]))) == 0.0


# ----------------------------------------------------------------------------- track


def test_constant_gradient_profile_reproduces_the_constant_slope_model():
    for case in "AB":
        p, v0 = df.paper_case(case)
        a = df.plan(p, v0, df.ConstantDeceleration(0.25))
        track = df.TrackProfile(jnp.array([0.0, 400.0, 1400.0]), jnp.full(3, p.slope_angle))
        b = df.plan(p.replace(track=track), v0, df.ConstantDeceleration(0.25))
        for c in ("car1_position", "car2_position", "capstan_angle"):
            assert float(jnp.max(jnp.abs(getattr(a, c) - getattr(b, c)))) <= 1e-9
        for c in ("wire1_tension", "wire2_tension"):
            ref = float(jnp.max(jnp.abs(getattr(a, c))))
            assert float(jnp.max(jnp.abs(getattr(a, c) - getattr(b, c)))) <= 1e-9 * ref


def test_two_gradient_track_changes_static_tensions_by_m_g_delta_sin_alpha():
    p, v0 = df.paper_case("C", rolling_friction=0.0)  # cars at chainage 661 m
    a1, a2 = 0.15, 0.09
    # Car 1 (chainage 661) on the upper gradient a1: compare with a uniform a2 track.
    two = df.TrackProfile.two_gradient(a1, a2, change_at=900.0, transition=10.0)
    flat = df.TrackProfile.constant(a2, 1400.0)
    s_two = df.initial_statics(p.replace(track=two), v0)
    s_flat = df.initial_statics(p.replace(track=flat), v0)
    m1, m2 = model.car_masses(p, 0.0, 0.0)
    np.testing.assert_allclose(float(s_two.tension1 - s_flat.tension1),
                               float(m1 * p.gravity * (math.sin(a1) - math.sin(a2))),
                               rtol=1e-12)
    np.testing.assert_allclose(float(s_two.tension2 - s_flat.tension2),
                               float(m2 * p.gravity * (math.sin(a1) - math.sin(a2))),
                               rtol=1e-12)
    # Heights follow the profile exactly: depth is the integral of sin(alpha).
    d = jnp.linspace(0, 1400, 9)
    num = jax.vmap(lambda x: jnp.trapezoid(jnp.sin(two.slope(jnp.linspace(0, x, 20001))),
                                           jnp.linspace(0, x, 20001)))(d)
    np.testing.assert_allclose(np.asarray(two.depth(d)), np.asarray(num), atol=1e-6)


@pytest.mark.slow  # 17 s; the power balance with the gearbox stays in the default run
def test_power_balance_with_a_varying_gradient_and_cars_crossing_it():
    p, v0 = df.paper_case("C", wire_mass_per_length=0.0)
    track = df.TrackProfile(jnp.array([0.0, 650.0, 670.0, 1400.0]),
                            jnp.array([0.16, 0.16, 0.10, 0.10]))
    sol = df.plan(p.replace(track=track), v0, SMOOTH, audit=True)
    assert float(df.power_balance(sol)["relative_residual"]) <= 1e-6
    flat = df.plan(p, v0, SMOOTH)
    assert float(jnp.max(jnp.abs(sol.wire1_tension - flat.wire1_tension))) > 100.0


# ------------------------------------------------------------------ tension-only wires


def test_tension_only_case_A_reports_slack_intervals_and_never_pushes():
    p, v0 = df.paper_case("A")
    linear = df.plan(p, v0, df.ConstantDeceleration(0.25))
    assert float(linear.wire2_tension.min()) < -40e3  # the paper's "negative" wire
    p1 = p.replace(tension_only=True)
    sol = df.plan(p1, v0, df.ConstantDeceleration(0.25), audit=True)
    assert float(sol.wire1_tension.min()) > 0 and float(sol.wire2_tension.min()) >= 0
    slack = sol.slack
    assert bool(slack.complete)
    assert int(slack.count[0]) == 0 and int(slack.count[1]) >= 5
    # Every sampled sign change of the linear tension lies next to an event.
    st = df.initial_statics(p1, v0)
    R = p.capstan_radius
    lin = model.linear_tensions(p1, st, sol.capstan_angle * R, sol.capstan_speed * R,
                                sol.car1_position, sol.car1_speed, sol.car2_position,
                                sol.car2_speed)[1]
    neg = np.asarray(lin) < 0
    t = np.asarray(sol.t)
    flips = t[np.flatnonzero(np.diff(neg.astype(int)))]
    n = int(slack.count[1])
    events = np.concatenate([np.asarray(slack.start[1, :n]), np.asarray(slack.end[1, :n])])
    events = events[events < t[-1]]
    assert len(events) == len(flips)
    for f in flips:
        assert np.min(np.abs(events - f - 0.005)) <= 0.0051
    # The energy still balances with the tension-only law (the events themselves are
    # checked in the two tests below).
    assert float(df.power_balance(sol)["relative_residual"]) <= 1e-6
    assert float(slack.total_time()[1]) > 1.0


@pytest.fixture(scope="module")
def slack_run():
    """Case A with tension-only wires, sampled every 1 ms at tight tolerances, with the
    linear tension of wire 2 at every sample and the reported slack starts and ends."""
    p, v0 = df.paper_case("A")
    p1 = p.replace(tension_only=True)
    tight = df.SolverOptions(rtol=1e-10, atol=1e-10)
    sol = df.plan(p1, v0, df.ConstantDeceleration(0.25), dt_save=0.001, options=tight)
    st = df.initial_statics(p1, v0)
    R = p.capstan_radius
    lin = model.linear_tensions(p1, st, sol.capstan_angle * R, sol.capstan_speed * R,
                                sol.car1_position, sol.car1_speed, sol.car2_position,
                                sol.car2_speed)
    t = np.asarray(sol.t)
    n = [int(c) for c in sol.slack.count]
    events = [np.concatenate([np.asarray(sol.slack.start[i, :n[i]]),
                              np.asarray(sol.slack.end[i, :n[i]])]) for i in range(2)]
    # an interval still open ends at the run's end
    events = [e[e < t[-1]] for e in events]
    assert n[0] == 0 and len(events[1]) >= 10
    return t, np.asarray(lin[1]), events[1], np.asarray(sol.impulse_times)


def _value_at(t, y, te):
    """y at te from a degree-5 fit to the 6 nearest samples (1 ms apart)."""
    i = np.argsort(np.abs(t - te))[:6]
    return float(np.polyfit(t[i] - te, y[i], 5)[-1])


# Events this close to a jump of the linear tension across zero are checked by the
# second test (the last real root before case A's jump at 12 s is 11.6 ms earlier).
WINDOW = 0.008


def _jumps_across_zero(t, lin, breaks):
    """The law's breakpoints inside the run where the linear tension jumps across 0
    (the sample at a breakpoint is the right limit, the one before it the left)."""
    out = []
    for b in breaks:
        if 0 < b < t[-1]:
            k = int(np.searchsorted(t, b))
            if lin[k - 1] * lin[k] < 0:
                out.append(float(b))
    return np.array(out)


def test_tension_only_slack_events_are_roots_of_the_linear_tension(slack_run):
    """At every reported slack start and end, except next to a breakpoint where the
    linear tension of model.md (k·e + σw·ė) jumps across zero, that tension is zero."""
    t, lin, events, breaks = slack_run
    jumps = _jumps_across_zero(t, lin, breaks)
    roots = [te for te in events
             if jumps.size == 0 or np.min(np.abs(te - jumps)) > WINDOW]
    assert len(roots) >= 10
    worst = max(abs(_value_at(t, lin, te)) for te in roots)
    # Achieved 0.03 N (7e-9 s of the tension's 3.7e6 N/s slope: the event's root
    # finding and the degree-5 interpolation) on a 2e5 N signal; 0.3 N is 10x that. A
    # wire-1 tension reported as wire 2's, or events shifted by one 1 ms sample, are
    # thousands of N off.
    assert worst <= 0.3, worst


def test_tension_only_slack_end_at_a_tension_jump_is_the_breakpoint(slack_run):
    """A slack interval that ends (or starts) by a jump of the linear tension across
    zero (the planner's capstan speed jumps where the law's acceleration steps) ends
    (starts) at the breakpoint itself, and no event is reported just before it."""
    t, lin, events, breaks = slack_run
    jumps = _jumps_across_zero(t, lin, breaks)
    assert jumps.size == 1 and jumps[0] == 12.0  # the stop of case A's law
    for b in jumps:
        near = events[np.abs(events - b) <= WINDOW]
        assert near.size == 1 and abs(near[0] - b) <= 1e-9, (near, b)


# ------------------------------------------------------------------ closed-loop drives


def test_pi_drive_tracks_the_ideal_law_under_a_torque_limit():
    """Within 1% speed error (achieved 0.16-0.17%) and 3% of the ideal peaks, with the motor limited to 1.2×
    the ideal law's peak torque (here: a smooth 4-5-6-7 stop on car 1; the tuned laws
    of the tuning study are checked by experiments/drive_study.py)."""
    for case in "AB":
        p, v0 = df.paper_case(case, gearbox=df.Gearbox(ratio=40.0, efficiency=0.95))
        ideal = df.plan(p, v0, SMOOTH)
        peak_motor = float(jnp.max(jnp.abs(p.gearbox.motor_torque(ideal.motor_torque,
                                                                  ideal.capstan_speed))))
        limits = df.MotorLimits(max_torque=1.2 * peak_motor)
        sol = df.simulate(p, v0, df.ClosedLoop(df.SpeedPI(ideal.capstan_law()), limits))
        err = jnp.max(jnp.abs(sol.capstan_speed - ideal.capstan_speed))
        assert float(err / jnp.max(jnp.abs(ideal.capstan_speed))) <= 0.01
        mi, mc = ideal.metrics(), sol.metrics()
        for k in ("car1_peak_acceleration", "car2_peak_acceleration"):
            # achieved 0.28-0.45% (2026-12-16); 3% keeps it within ~10x
            assert abs(mc[k] - mi[k]) <= 0.03 * mi[k]
        motor = p.gearbox.motor_torque(sol.motor_torque, sol.capstan_speed)
        assert float(jnp.max(jnp.abs(motor))) <= 1.2 * peak_motor


@pytest.mark.slow
def test_pi_anti_windup_keeps_the_torque_within_a_binding_limit():
    p, v0 = df.paper_case("C")
    ideal = df.plan(p, v0, SMOOTH)
    peak = float(jnp.max(jnp.abs(ideal.motor_torque)))
    limits = df.MotorLimits(max_torque=0.8 * peak)
    sol = df.simulate(p, v0, df.ClosedLoop(df.SpeedPI(ideal.capstan_law()), limits))
    assert sol.ok
    assert float(jnp.max(jnp.abs(sol.motor_torque))) <= 0.8 * peak
    # It recovers: at the end the capstan is at rest like the reference.
    assert abs(float(sol.capstan_speed[-1])) < 1e-3


def test_energy_shaping_stop_reaches_the_target_within_2_cm_without_slack():
    scen = [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in "ABC" for n in (0.0, 150.0)]
    from difffun import stack_scenarios

    params, v0 = stack_scenarios(scen)

    def run(p, v):
        ctrl = df.EnergyShapingStop(target=jnp.sign(v) * 18.0)
        sol = df.simulate(p, v, df.ClosedLoop(ctrl), duration=30.0, dt_save=0.02,
                          options=df.SolverOptions(rtol=1e-7, atol=1e-7), throw=False)
        st = df.initial_statics(p, v)
        return sol, st

    sols, st = jax.jit(jax.vmap(run))(params, v0)
    assert bool(jnp.all(sols.ok))
    err = sols.car1_position[:, -1] - jnp.sign(v0) * 18.0
    assert float(jnp.max(jnp.abs(err))) <= 0.02
    # Settled, not passing through: within 2 cm over the last 3 s of the run.
    late = sols.car1_position[:, -151:] - jnp.sign(v0)[:, None] * 18.0
    assert float(jnp.max(jnp.abs(late))) <= 0.02
    assert float(jnp.min(sols.wire1_tension)) > 5e3
    assert float(jnp.min(sols.wire2_tension)) > 5e3
    assert float(jnp.max(jnp.abs(sols.car1_speed[:, -1]))) < 5e-3


@pytest.mark.slow
def test_gain_tuning_through_the_closed_loop_lowers_the_loss():
    p, v0 = df.paper_case("C")
    ideal = df.plan(p, v0, SMOOTH)
    ref = ideal.capstan_law()
    scen = [df.Scenario(*df.paper_case("C", passengers_1=n)) for n in (0.0, 150.0)]

    def drive_of(g):
        return df.ClosedLoop(df.SpeedPI(ref, kp=g["kp"], ki=g["ki"]))

    def loss(sols):
        return jnp.max(jnp.abs(sols.capstan_speed - ideal.capstan_speed[::2][None, :]))

    gains, hist = df.tune_gains(drive_of, {"kp": 2e5, "ki": 4e5}, scen, loss, steps=8,
                                dt_save=0.02)
    assert hist[-1] < 0.7 * hist[0]
    assert gains["kp"] > 2e5


# -------------------------------------------------------------------------------- CLI


def test_drive_cli_writes_summary_and_figures(tmp_path, run_cli):
    toml = tmp_path / "c.toml"
    toml.write_text(
        'case = "C"\n[law]\nkind = "polynomial_4567"\nduration = 12.0\n'
        "[gearbox]\nratio = 40.0\nefficiency = 0.95\nmotor_inertia = 2.0\n"
        "[mesh]\nmodule = 0.02\nteeth = 80\nhelix_angle = 0.2\n"
    )
    out = tmp_path / "out"
    rc, _, err = run_cli(["drive", str(toml), "--controller", "pi", "--out", str(out)])
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    gearbox = summary["plant_options"]["gearbox"]
    assert gearbox["kind"] == "Gearbox" and gearbox["ratio"] == 40.0
    assert summary["plant_options"]["friction_model"] == "tanh"
    d = summary["drive"]
    for key in ("motor_peak_torque", "motor_rms_torque", "peak_power", "energy_drawn",
                "energy_regenerated", "mesh_peak_tangential_force", "mesh_peak_axial_force",
                "min_tension", "min_tension_margin", "safety_factor"):
        assert d[key] is not None
    assert d["gear_loss"] > 0
    assert summary["speed_error"] <= 0.01
    assert "car2_peak_acceleration" in summary["metrics"]
    for f in ("drive.csv", "audit.png", "drive.png"):
        assert (out / f).stat().st_size > 0


def test_drive_cli_bad_input_is_one_line_exit_2(tmp_path, run_cli):
    toml = tmp_path / "bad.toml"
    toml.write_text('case = "C"\n[gearbox]\nratio = 40.0\nefficiency = 95\n')
    out = tmp_path / "out"
    rc, _, err = run_cli(["drive", str(toml), "--out", str(out)])
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "efficiency" in err
    assert not out.exists()
    toml.write_text('case = "C"\n[track]\nchainage = [0.0, 500.0]\n')
    rc, _, err = run_cli(["drive", str(toml), "--out", str(out)])
    assert rc == 2 and "slope_angle" in err


@pytest.mark.parametrize("tables,controller,match", [
    ("[motor]\nmax_torque = -1.0\n", "pi", r"\[motor\] max_torque must be > 0 N m"),
    ("[motor]\nmax_power = \"9\"\n", "pi", r"\[motor\] max_power must be a number in W"),
    ("[mesh]\nshaft = \"gear\"\n", "ideal", "shaft must be"),
    ("[mesh]\nmodul = 0.02\n", "ideal", "did you mean 'module'"),
    ("[wire]\nbreaking_load = 0\n", "ideal", r"breaking_load must be > 0 N"),
    ("[controller]\nkp = 1.0\n", "energy", "unknown key 'kp' in \\[controller\\]"),
    ("", "fuzzy", "controller 'fuzzy' is unknown"),
])
def test_drive_tables_are_checked_before_any_run(tables, controller, match):
    """The drive tables are read and checked by difffun (not by the CLI) before
    anything runs: each bad value names its table, key and unit."""
    import tomllib

    doc = tomllib.loads('case = "C"\n' + tables)
    with pytest.raises(df.DifffunInputError, match=match):
        df.parse_drive_tables(doc, controller)


def test_run_drive_refuses_an_unknown_controller_before_running():
    with pytest.raises(df.DifffunInputError, match="controller 'fuzzy' is unknown"):
        df.run_drive(df.paper_scenario("C"), "fuzzy")


def test_run_drive_defaults_come_from_the_library():
    """The closed loop's default motor limit is MOTOR_MARGIN x the ideal run's peak
    torque, decided in df.run_drive (the CLI only parses and writes)."""
    doc, setup = df.parse_drive_tables({"case": "C", "law": {
        "kind": "polynomial_4567", "duration": 12.0}, "run": {"duration": 14.0}}, "pi")
    run = df.run_drive(df.parse_scenario(doc), "pi", setup)
    peak = float(run.ideal_audit.summary["motor_peak_torque"])
    assert float(run.limits.max_torque) == pytest.approx(1.2 * peak, rel=1e-12)
    assert run.tracking()["speed_error"] < 0.01
    assert run.solution.ok


def test_closed_loop_gradient_matches_finite_differences():
    p, v0 = df.paper_case("C")
    opts = df.SolverOptions(rtol=1e-10, atol=1e-10)

    def loss(log_gains):
        ctrl = df.EnergyShapingStop(target=6.0, shaped_acceleration=jnp.exp(log_gains[0]),
                                    braking=jnp.exp(log_gains[1]))
        sol = df.simulate(p, v0, df.ClosedLoop(ctrl, df.MotorLimits(max_torque=6e4)),
                          duration=6.0, dt_save=0.05, options=opts)
        return jnp.sum(sol.car2_acceleration**2) * 0.05 + sol.car1_position[-1]

    u = jnp.log(jnp.array([0.15, 0.8]))
    g = jax.jit(jax.grad(loss))(u)
    f = jax.jit(loss)
    h = 1e-4
    for i in range(2):
        e = jnp.zeros(2).at[i].set(h)
        fd = (f(u + e) - f(u - e)) / (2 * h)
        np.testing.assert_allclose(float(g[i]), float(fd), rtol=1e-4)


def test_plant_options_bad_input_and_scenario_tables(tmp_path):
    p, v0 = df.paper_case("B")
    with pytest.raises(df.DifffunInputError, match="max_torque"):
        df.MotorLimits(max_torque=-5.0)
    with pytest.raises(df.DifffunInputError, match="strictly increasing"):
        df.TrackProfile(jnp.array([0.0, 10.0, 5.0]), jnp.full(3, 0.1))
    with pytest.raises(df.DifffunInputError, match="radians"):
        df.TrackProfile(jnp.array([0.0, 10.0]), jnp.array([7.0, 7.0]))
    with pytest.raises(df.DifffunInputError, match="wire_length_1"):
        df.simulate(p, v0, df.ClosedLoop(df.EnergyShapingStop(target=50.0)))
    with pytest.raises(df.DifffunInputError, match="slack_force_scale"):
        df.simulate(p.replace(tension_only=True, slack_force_scale=-1.0), v0, SMOOTH)
    doc = {
        "case": "C",
        "track": {"chainage": [0.0, 600.0, 700.0, 1400.0],
                  "slope_angle": [0.14, 0.14, 0.10, 0.10]},
        "wires": {"tension_only": True, "slack_force_scale": 50.0},
        "gearbox": {"ratio": 30.0, "efficiency": 0.96, "motor_inertia": 1.2},
    }
    sc = df.parse_scenario(doc)
    assert sc.params.tension_only and float(sc.params.slack_force_scale) == 50.0
    assert float(sc.params.gearbox.ratio) == 30.0
    assert float(sc.params.track.slope(650.0)) == pytest.approx(0.12)
    with pytest.raises(df.DifffunInputError, match=r"\[gearbox\]"):
        df.parse_scenario({"gearbox": {"ration": 30.0}})
    with pytest.raises(df.DifffunInputError, match="tension_only"):
        df.parse_scenario({"wires": {"tension_only": "yes"}})


@pytest.mark.slow
def test_sweeps_honour_the_plant_options():
    p, v0 = df.paper_case("C")
    track = df.TrackProfile(jnp.array([0.0, 650.0, 670.0, 1400.0]),
                            jnp.array([0.16, 0.16, 0.10, 0.10]))
    for opt in ({"track": track}, {"tension_only": True},
                {"gearbox": df.Gearbox(ratio=30.0, motor_inertia=3.0)}):
        base = df.Scenario(p.replace(**opt), v0, SMOOTH, on="capstan")
        table = df.sweep(base, df.grid(passengers_1=[0.0, 150.0]),
                         metrics=("car2_peak_acceleration", "motor_peak_torque"),
                         engine="core")
        for i, n in enumerate((0.0, 150.0)):
            ref = df.simulate(base.params.replace(passengers_1=n), v0, SMOOTH).metrics()
            for k in ("car2_peak_acceleration", "motor_peak_torque"):
                np.testing.assert_allclose(table[k][i], ref[k], rtol=1e-9)
