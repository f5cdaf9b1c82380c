"""The SLP routines of issue 14.5 (shortest_stop) and the CLI's shortest-stop problem
(split from test_tune.py so that the two files run on different workers; the min-peak
polish test stays there, with the designed start it shares)."""

import jax.numpy as jnp
import numpy as np
import pytest

import difffun as df


def _cli(argv, capsys):
    from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_shortest_stop_meets_its_limits_and_shortens_the_start():
    """df.shortest_stop on one scenario (case A, 150 passengers: v0 = -3 m/s, the other
    direction), few weights and SLP steps: a positive stop distance; its feasibility
    is what re-simulating says (here, at the same grid), and
    each kept step is better: shorter from a feasible start, less violating from an
    infeasible one (this start, with 8 weights, is infeasible and becomes feasible)."""
    scen = [df.Scenario(*df.paper_case("A", passengers_1=150.0))]
    assert float(scen[0].initial_speed) < 0
    res = df.shortest_stop(scen, coefficients=8, durations=(12.0,), iterations=3)
    assert isinstance(res.law, df.FreeFormStop) and res.duration == 12.0
    assert float(res.law.distance) > 0 and res.value > 0
    sol = df.run_batch(res.law, *df.stack_scenarios(scen), dt_save=0.01)
    m = df.metrics(sol)
    peak = float(jnp.max(jnp.maximum(m["car1_peak_acceleration"],
                                     m["car2_peak_acceleration"])))
    jerk = float(jnp.max(jnp.maximum(m["car1_peak_jerk"], m["car2_peak_jerk"])))
    tension = float(jnp.min(jnp.minimum(m["wire1_min_tension"],
                                        m["wire2_min_tension"])))
    residual = float(jnp.max(jnp.maximum(m["car1_residual_amplitude"],
                                         m["car2_residual_amplitude"])))
    # the SLP's peaks include those between the samples (each sampled peak's
    # parabolic vertex), never below the samples'
    from difffun._tune.polish import _peak_vertices

    def between(*signals):
        return max(_peak_vertices(np.stack([np.asarray(x) for x in signals]))[0])

    peak = max(peak, between(sol.car1_acceleration, sol.car2_acceleration))
    jerk = max(jerk, between(sol.car1_jerk, sol.car2_jerk))
    start, last = res.history[0], [h for h in res.history if h["accepted"]][-1]
    # the SLP's own jitted runs against this re-simulation: the same acceleration
    # peak to 1e-4; the jerk, a derivative of the state, to the accuracy of a jerk
    # at rtol 1e-7, 1e-3: on an AMD EPYC (2026-12-24) this re-simulation, the same
    # run jitted and the SLP's forward-mode program gave 0.53277, 0.53281 and
    # 0.53264 m/s³ where rtol 1e-10 gives 0.53302 (earlier machines: within 1.6e-5)
    assert last["peak_acceleration"] == pytest.approx(peak, rel=1e-4)
    assert last["peak_jerk"] == pytest.approx(jerk, rel=1e-3)
    tight = df.run_batch(res.law, *df.stack_scenarios(scen), dt_save=0.01,
                         options=df.SolverOptions(rtol=1e-10, atol=1e-10))
    truth = max(np.abs(np.stack([tight.car1_jerk, tight.car2_jerk])).max(),
                between(tight.car1_jerk, tight.car2_jerk))
    assert last["peak_jerk"] == pytest.approx(truth, rel=1e-3)
    g = 0.01  # the default guard: the limits the SLP holds the peaks to
    assert res.feasible == (peak <= 0.5 * (1 - g) and jerk <= 1.0 * (1 - g)
                            and tension >= 5e3 and residual <= 5e-3 * (1 - g))
    # the SLP's own jitted runs (rtol 1e-7, the law's run length) against
    # run_batch's defaults here, not jitted: the residual is a difference of two
    # positions of ~13 m, each good to rtol 1e-7 (1.3 µm), so the same to 2 µm (0.05
    # µm with the SLP before its vertex rows, 1.7 µm after: another law)
    assert last["residual"] == pytest.approx(residual, abs=2e-6)
    if start["violation"] <= 1.0:  # a feasible start: only shorter steps are kept
        assert res.value <= start["distance"] + 1e-12
    else:  # an infeasible start: only less violating steps are kept (the comfort
        # limits first, then the residual)

        def key(h):
            return (max(h["comfort_violation"], 1.0), h["residual_violation"])

        assert res.feasible or key(last) < key(start)
    assert last["violation"] == max(last["comfort_violation"],
                                    last["residual_violation"])
    assert len(res.history) == 4
    stop = float(jnp.max(jnp.maximum(m["car1_stop_distance"], m["car2_stop_distance"])))
    assert res.value == pytest.approx(stop, rel=1e-9)  # the worst of both cars' stops
    assert res.on == "car1"


def test_slp_routines_refuse_bad_input():
    scen = [df.Scenario(*df.paper_case("C")),
            df.Scenario(df.paper_case("C")[0], -2.0)]
    with pytest.raises(df.DifffunInputError, match="one initial speed"):
        df.shortest_stop(scen, iterations=0)
    with pytest.raises(df.DifffunInputError, match="polishes a FreeFormStop"):
        df.polish_min_peak(df.Cycloidal(12.0), scen[:1])
    with pytest.raises(df.DifffunInputError, match="durations must be > 0"):
        df.shortest_stop(scen[:1], durations=(0.0,))
    with pytest.raises(df.DifffunInputError, match="guard is a fraction"):
        df.shortest_stop(scen[:1], guard=1.0)
    with pytest.raises(df.DifffunInputError, match="max_residual must be > 0 m"):
        df.shortest_stop(scen[:1], max_residual=0.0)
    with pytest.raises(df.DifffunInputError, match="margins are four numbers"):
        df.shortest_stop(scen[:1], margins=(0.003, 0.01, 200.0))
    with pytest.raises(df.DifffunInputError, match="on must be one of"):
        df.shortest_stop(scen[:1], on="car2")
    with pytest.raises(df.DifffunInputError, match="on must be 'car1' or 'capstan'"):
        df.polish_min_peak(df.FreeFormStop(jnp.ones(6), 17.0), scen[:1], on="car2")


def test_tune_cli_shortest_stop_problem(tmp_path, capsys):
    """`difffun tune --problem shortest-stop --on capstan`: the summary schema of
    min-peak (with the problem named and the worst case under `worst`), the law on
    the capstan in the summary, the TOML and the written run (the library test above
    runs car 1)."""
    import json

    import numpy as np

    out = tmp_path / "short"
    rc, stdout, err = _cli(["tune", "--problem", "shortest-stop", "--cases", "C",
                            "--loads", "150", "--coefficients", "8", "--polish", "3",
                            "--stop-durations", "12", "--on", "capstan",
                            "--out", str(out)], capsys)
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["problem"] == "shortest-stop" and summary["start"] == "tail shape"
    assert summary["chosen"] == {"C": "SLP at T = 12 s"}
    w = summary["worst"]["tuned"]
    if summary["feasible"]["C"]:
        assert max(w["car1_peak_acceleration"], w["car2_peak_acceleration"]) <= 0.5
        assert max(w["car1_peak_jerk"], w["car2_peak_jerk"]) <= 1.0
        assert max(w["car1_residual_amplitude"], w["car2_residual_amplitude"]) <= 5e-3
    assert summary["limits"]["max_residual"] == 5e-3
    assert summary["limits"]["sample_interval"] == 0.01
    assert summary["limits"]["guard"] == 0.003  # the capstan's default
    assert summary["limits"]["warm_start"] is True
    assert "worst stop distance" in stdout and " mm; feasible" in stdout
    assert summary["parameters"]["C"]["on"] == "capstan"
    scen = df.load_scenario(str(out / "law_C.toml"))
    assert scen.on == "capstan"
    np.testing.assert_array_equal(np.asarray(scen.law.coefficients),
                                  summary["parameters"]["C"]["coefficients"])
    # the written run (on the capstan) is the one the summary measured
    log = df.read_log(str(out / "tuned_C_150.csv"))
    for car in (1, 2):
        x = np.asarray(log[f"car{car}_position"])
        assert abs(x[-1]) == pytest.approx(w[f"car{car}_stop_distance"], rel=1e-12)
    assert (out / "convergence_C.png").stat().st_size > 10_000


def test_tune_cli_shortest_stop_passes_its_sample_interval_and_guard(tmp_path, capsys,
                                                                     monkeypatch):
    """`--sample-interval`, `--guard` and `--warm-start` reach df.shortest_stop; the
    defaults: 10 ms, on the capstan a 0.3% guard and 30 steps at each of 12, 11, 10
    and 9.5 s with warm starts, on car 1 the library's 1% guard, 40 steps at 12 and
    13 s, without. The SLP itself is replaced by a
    stand-in that records its arguments and refuses, so nothing runs."""
    from difffun._cli import tune as cli_tune  # the module the CLI calls (on purpose)

    seen = []

    def stand_in(scen, **kwargs):
        seen.append(kwargs)
        raise df.DifffunInputError("stand-in: not run")

    monkeypatch.setattr(cli_tune, "shortest_stop", stand_in)
    base = ["tune", "--problem", "shortest-stop", "--one-law", "--cases", "C",
            "--loads", "150"]
    for extra in ([], ["--on", "car1"], ["--sample-interval", "0.005", "--guard",
                                          "0.002", "--no-warm-start"]):
        out = tmp_path / f"run{len(seen)}"
        rc, _, err = _cli([*base, *extra, "--out", str(out)], capsys)
        assert rc == 2 and "stand-in" in err and not out.exists()
    import inspect

    dt = inspect.signature(df.shortest_stop).parameters["dt_save"].default
    got = [(k["dt_save"], k["guard"], k["warm_start"], tuple(k["durations"]),
            k["iterations"], k["coefficients"]) for k in seen]
    lib = {on: (dt, d["guard"], d["warm_start"], tuple(d["durations"]), d["iterations"],
                d["coefficients"]) for on, d in
           ((on, df.stop_settings(on)) for on in ("capstan", "car1"))}
    # the CLI's defaults are the library's, for each place
    assert got == [lib["capstan"], lib["car1"],
                   (0.005, 0.002, False, *lib["capstan"][3:])]
    # and those are what the README and the help text say
    assert lib == {"capstan": (0.01, 0.003, True, (12.0, 11.0, 10.0, 9.5), 30, 150),
                   "car1": (0.01, 0.01, False, (12.0, 13.0), 40, 20)}
    from difffun._cli.main import _build_parser

    monkeypatch.setenv("COLUMNS", "1000")  # one line per option: no hyphen breaks
    with pytest.raises(SystemExit):
        _build_parser().parse_args(["tune", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for said in ("(default: 12,11,10,9.5 on the capstan, 12,13 on car 1)",
                 "(default: 0.003 on the capstan, 0.01 on car 1)",
                 "shortest-stop: 150 on the capstan, 20 on car 1)",
                 "(default: 30 on the capstan, 40 on car 1)",
                 "shorten the law from 12 s to 9.5 s; off on car 1)",
                 "one per SLP stage (default: 150,300; min-peak on car 1: 30;",
                 "--coefficients (default: 30,15); min-peak on car 1, the minimax "
                 "polish after Adam (default: 15; 0 for none)"):
        assert said in text, said
    assert "(default: None)" not in text


@pytest.mark.parametrize("seed,first,rounds,most", [
    (0, 500, 8, 32), (1, 500, 8, 32), (2, 500, 8, 32), (0, 5, 8, 32), (2, 5, 2, 32),
    (2, 5, 2, 3)])
def test_trust_lp_by_constraint_generation_reaches_the_full_lps_optimum(
        seed, first, rounds, most, monkeypatch):
    """The SLP's trust-region LP (tens of thousands of sample rows, few active) is
    solved by constraint generation: the same optimum as HiGHS given every row, a
    step inside the box with ΣΔw = 0, and no LP it solved had all the rows. The
    random LP has the SLP's form: rows on Δw with an elastic slack e, an epigraph
    variable z over the first 50 rows, a box |Δw| ≤ r·max w; the rows' bounds
    spread so that many hold everywhere in the box and a few are violated at
    Δw = 0. With 5 rows a round, many rounds run; with the cap doubling after 2
    rounds, rounds that add more than 5 rows; with 3 rounds at most, the fallback to
    every candidate row."""
    import scipy.optimize
    from scipy.optimize import linprog

    from difffun._tune import polish

    rng = np.random.default_rng(seed)
    n, m, r = 12, 6000, 0.2
    w = rng.uniform(0.5, 2.0, n)
    # rows of very different sizes: the rows nearest their bound at Δw = 0 are not
    # the ones that bind (one LP on them is not the answer)
    g = rng.normal(size=(m, n)) * np.exp(1.5 * rng.normal(size=(m, 1)))
    b = rng.uniform(-0.05, 6.0, m)
    rows = np.hstack([g, np.zeros((m, 1)), -np.ones((m, 1))])
    rows[:50, n], rows[:50, n + 1] = -1.0, 0.0  # z >= g·Δw - b, first 50 rows
    cost = np.concatenate([np.zeros(n), [1.0, 1e3]])
    lo = np.maximum(-r * w.max(), 1e-3 * w.max() - w)
    hi = np.full(n, r * w.max())
    bounds = [*zip(lo, hi, strict=True)] + [(0.0, None)] * 2
    full = linprog(cost, A_ub=rows, b_ub=b,
                   A_eq=np.concatenate([np.ones(n), np.zeros(2)])[None], b_eq=[0.0],
                   bounds=bounds, method="highs")
    solved = []

    def counting(c, A_ub, b_ub, **kw):
        solved.append(A_ub.shape[0])
        return linprog(c, A_ub=A_ub, b_ub=b_ub, **kw)

    monkeypatch.setattr(scipy.optimize, "linprog", counting)
    monkeypatch.setattr(polish, "_LP_FIRST_ROWS", first)
    monkeypatch.setattr(polish, "_LP_ROUNDS", rounds)
    monkeypatch.setattr(polish, "_LP_MAX_ROUNDS", most)
    step, status = polish._trust_lp(cost, rows, b, w, r, 2)
    assert status == 0 and full.status == 0
    excess = g @ step - b  # the least z and e that make every row hold at the step
    value = max(0.0, excess[:50].max()) + 1e3 * max(0.0, excess[50:].max())
    assert abs(value - full.fun) <= 1e-7 * (1.0 + abs(full.fun))
    assert np.all(step >= lo - 1e-9) and np.all(step <= hi + 1e-9)
    assert abs(step.sum()) <= 1e-9
    assert solved and max(solved) < m
    if first == 5:
        assert len(solved) > 2  # several rounds
    if rounds == 2 and most == 32:
        assert max(np.diff(solved)) > first  # the cap doubled
    if most == 3:  # three rounds, then every candidate, which holds every row
        assert len(solved) == most + 1


def test_trust_lp_keeps_rows_an_extra_variable_pushes_up_and_reports_infeasible():
    """A row with a positive coefficient on an extra variable is never dropped; an
    infeasible LP (hard rows that contradict inside the box) reports HiGHS's status
    2, as the full LP does; a non-finite row is refused."""
    from difffun._tune import polish

    n, w, r = 3, np.ones(3), 0.1
    cost = np.array([0.0, 0.0, 0.0, 1.0])
    # Δw0 - z <= -5 would need z >= 5 + Δw0; a +1 on z (z <= 1 - Δw0) caps it: the
    # two together are infeasible in the box
    rows = np.array([[1.0, 0.0, 0.0, -1.0], [1.0, 0.0, 0.0, 1.0]])
    step, status = polish._trust_lp(cost, rows, np.array([-5.0, 1.0]), w, r, 1)
    assert step is None and status == 2
    rows = np.array([[1.0, 0.0, 0.0, -1.0], [0.0, 0.0, 0.0, 1.0]])  # z <= 0.5
    step, status = polish._trust_lp(cost, rows, np.array([-0.4, 0.5]), w, r, 1)
    assert status == 0 and step[0] == pytest.approx(-0.1)  # z = 0.3 <= 0.5 at best
    with pytest.raises(ValueError, match="non-finite"):
        polish._trust_lp(cost, rows, np.array([np.nan, 0.5]), w, r, 1)


def test_trust_lp_solves_a_stalled_relaxation_again_by_the_interior_point_method(
        monkeypatch):
    """A relaxation whose dual simplex reaches its iteration cap (HiGHS's status 1: a
    stall, here simulated) is solved again by HiGHS's interior-point method, which
    gives the optimum; every simplex call gets a cap of 5 iterations per row and
    column."""
    import scipy.optimize
    from scipy.optimize import linprog

    from difffun._tune import polish

    calls = []

    def stalling(c, A_ub, b_ub, **kw):
        calls.append((kw["method"], kw.get("options")))
        if kw["method"] == "highs":
            return scipy.optimize.OptimizeResult(status=1, x=None)
        return linprog(c, A_ub=A_ub, b_ub=b_ub, **kw)

    monkeypatch.setattr(scipy.optimize, "linprog", stalling)
    cost = np.array([0.0, 0.0, 0.0, 1.0])
    rows = np.array([[1.0, 0.0, 0.0, -1.0], [0.0, 0.0, 0.0, 1.0]])  # z <= 0.5
    step, status = polish._trust_lp(cost, rows, np.array([-0.4, 0.5]), np.ones(3),
                                    0.1, 1)
    assert status == 0 and step[0] == pytest.approx(-0.1)
    assert [m for m, _ in calls] == ["highs", "highs-ipm"]
    assert calls[0][1] == {"maxiter": 5 * (2 + 4)}


def test_peak_vertices_find_the_peaks_between_samples_and_their_gradient_rows():
    """The SLP's peaks between samples (_peak_vertices): on smooth signals sampled
    every 10 ms the parabolic vertices reach the true peaks far closer than the samples
    do (error O(h³) against O(h²)); one vertex per local maximum of |y|, negative
    peaks included; their gradient rows are the vertex formula's chain rule (checked
    against central differences); at a kink the vertex exceeds the sample by at most
    an eighth of the two sides' drops."""
    from difffun._tune.polish import _peak_vertices

    t = np.arange(0.0, 3.0, 0.01) + 0.0037  # samples off the peaks

    def f(p):  # two signals of three parameters; peaks of ±1 and ±0.7
        return np.stack([np.sin(p[0] * t + p[1]), -0.7 * np.cos(p[2] * t)])

    p0 = np.array([7.3, 0.4, 5.1])
    y = f(p0)
    v, rows = _peak_vertices(y[:1])  # the sine: every peak of |y| is 1
    assert rows is None
    r = np.abs(y[0])
    at_peaks = r[1:-1][(r[1:-1] >= r[:-2]) & (r[1:-1] > r[2:])]
    assert v.size == at_peaks.size == 7
    sample_err = np.max(1.0 - at_peaks)
    assert sample_err > 1e-4  # the samples miss the peaks ...
    assert np.all(v <= 1.0 + 1e-12) and np.all(v >= at_peaks)
    assert np.max(1.0 - v) < 1e-2 * sample_err  # ... the vertices hit them
    v, rows = _peak_vertices(y)
    # one vertex per interior local maximum of |y| in each row: sin(7.3 t) has 7 on
    # [0, 3], cos(5.1 t) 4 (its fifth, at t = 0, is no interior sample)
    n_extrema = [np.sum((np.abs(r[1:-1]) >= np.abs(r[:-2]))
                        & (np.abs(r[1:-1]) > np.abs(r[2:]))) for r in y]
    assert v.size == sum(n_extrema) and n_extrema == [7, 4]
    assert np.all(v >= 0.69)  # the negative peaks come out as |y|'s
    eps = 1e-6
    g = np.stack([(f(p0 + eps * e) - f(p0 - eps * e)) / (2 * eps) for e in np.eye(3)],
                 axis=-1)
    v, rows = _peak_vertices(y, g)
    assert rows.shape == (v.size, 3)
    for k, e in enumerate(np.eye(3)):
        fd = (_peak_vertices(f(p0 + eps * e))[0]
              - _peak_vertices(f(p0 - eps * e))[0]) / (2 * eps)
        np.testing.assert_allclose(rows[:, k], fd, atol=1e-7)
    kink = np.array([[0.0, 0.5, 1.0, 0.2, 0.0]])  # a tent, not a parabola
    v, _ = _peak_vertices(kink)
    assert v.size == 1 and 1.0 <= v[0] <= 1.0 + (0.5 + 0.8) / 8


def test_resampled_cuts_or_extends_a_law_to_a_duration():
    """The warm start's seed (_resampled): the law's deceleration on [0, T], cut at a
    shorter T (then scaled to ∫a dt = |v0|) or extended with zero deceleration to a
    longer one (then unchanged), with its stop distance ∫t·a dt; for the law's own
    duration, the law's own stop distance."""
    from difffun._tune.polish import _resampled

    law = df.FreeFormStop(jnp.asarray([0.5, 1.5, 2.0, 1.0, 0.3, -1.0]), 16.0)
    end = float(law.end_time(3.0))
    t, a, d = _resampled(law, end, 3.0)
    assert t[-1] == end and d == pytest.approx(16.0, rel=1e-6)
    longer = _resampled(law, end + 3.0, 3.0)
    assert np.trapezoid(longer[1], longer[0]) == pytest.approx(3.0, rel=1e-12)
    assert np.all(longer[1][longer[0] > end] == 0.0)
    assert longer[2] == pytest.approx(d, rel=1e-6)
    t, a, d_cut = _resampled(law, 0.8 * end, 3.0)
    assert t[-1] == 0.8 * end and np.trapezoid(a, t) == pytest.approx(3.0, rel=1e-12)
    shape = -np.asarray(law.profile(jnp.asarray(t), 3.0).acceleration)
    assert np.all(shape >= 0.0) and shape[-1] > 0.0  # cut while still decelerating
    np.testing.assert_allclose(a, shape * a.max() / shape.max(), rtol=1e-9, atol=1e-12)
    assert d_cut == pytest.approx(np.trapezoid(t * a, t), rel=1e-12) and d_cut < d


def test_shortest_stop_warm_start_seeds_each_duration_with_the_one_before(
        monkeypatch):
    """df.shortest_stop(warm_start=True) wiring, with the SLP replaced by a stand-in:
    the first duration starts from the tail shape (no seed), each later one from the
    result before it (feasible or not), resampled to its duration; without
    warm_start none is seeded; the shortest feasible run is returned."""
    from difffun._tune import polish

    calls = []
    outcome = {12.0: (False, 13.5), 11.0: (True, 13.2), 10.0: (True, 13.4)}

    def stand_in(params, v0, speed, n, duration, **kw):
        feasible, value = outcome[duration]
        law = df.FreeFormStop(jnp.full(n, 1.0 + duration / 100), value)
        calls.append((duration, kw["seed"], law))
        res = polish.PolishResult(law, value, feasible, duration, law, [], "capstan")
        return res, 1.0

    monkeypatch.setattr(polish, "_stop_slp", stand_in)
    scen = [df.Scenario(*df.paper_case("C", passengers_1=150.0))]
    res = df.shortest_stop(scen, on="capstan", coefficients=8,
                           durations=(12.0, 11.0, 10.0), warm_start=True)
    assert [c[0] for c in calls] == [12.0, 11.0, 10.0] and calls[0][1] is None
    for (_, _, before), (T, seed, _) in zip(calls, calls[1:]):
        want = polish._resampled(before, T, 3.0)
        for got, w in zip(seed, want, strict=True):
            np.testing.assert_array_equal(got, w)
    assert res.duration == 11.0 and res.value == 13.2  # the shortest feasible
    calls.clear()
    df.shortest_stop(scen, on="capstan", coefficients=8, durations=(12.0, 11.0),
                     warm_start=False)
    assert [c[1] for c in calls] == [None, None]
    # left out, the place's defaults: on the capstan warm starts from 12 s down to
    # 9.5 s, 150 weights, 30 iterations, the limits tightened by 0.3%; on car 1
    # 12 and 13 s from the start shape, 20 weights, 40 iterations, 1%
    outcome[9.5], outcome[13.0] = (True, 13.0), (True, 13.9)
    seen = []

    def recorder(params, v0, speed, n, duration, **kw):
        seen.append((n, duration, kw["iterations"], kw["seed"] is not None,
                     kw["start"], kw["limits"]))
        return stand_in(params, v0, speed, n, duration, **kw)

    monkeypatch.setattr(polish, "_stop_slp", recorder)
    assert df.shortest_stop(scen, on="capstan").value == 13.0
    g = 1 - 0.003
    limits = pytest.approx((0.5 * g, 1.0 * g, 5e3, 5e-3 * g), rel=1e-15)
    assert seen == [(150, T, 30, T != 12.0, (3.5, 0.0, 8.5, 3), limits)
                    for T in (12.0, 11.0, 10.0, 9.5)]
    seen.clear()
    assert df.shortest_stop(scen).value == 13.9  # 12 s is infeasible here
    g = 1 - 0.01
    limits = pytest.approx((0.5 * g, 1.0 * g, 5e3, 5e-3 * g), rel=1e-15)
    assert seen == [(20, T, 40, False, (2.5, 0.5, 8.0, 3), limits)
                    for T in (12.0, 13.0)]


def test_shortest_stops_docstring_names_its_defaults():
    """The defaults shortest_stop's docstring spells out are stop_settings'."""
    import re

    text = " ".join(df.shortest_stop.__doc__.split())
    m = re.search(r"on car 1, (\d+) weights, T = ([\d., and]+) s each from the start "
                  r"shape, (\d+) iterations at each, a ([\d.]+)% guard; on the "
                  r"capstan, (\d+) weights, T = ([\d., and]+) s with warm starts, "
                  r"(\d+) iterations at each, a ([\d.]+)% guard", text)
    assert m, "shortest_stop's defaults sentence changed: update this test"
    for on, (n, durations, its, guard), warm in (
            ("car1", m.group(1, 2, 3, 4), False),
            ("capstan", m.group(5, 6, 7, 8), True)):
        got = df.stop_settings(on)
        assert got["coefficients"] == int(n) and got["iterations"] == int(its), on
        assert list(got["durations"]) == [
            float(x) for x in re.findall(r"\d+(?:\.\d+)?", durations)], on
        assert got["guard"] == pytest.approx(float(guard) / 100, rel=1e-12), on
        assert got["warm_start"] is warm, on
    with pytest.raises(df.DifffunInputError, match="unknown settings"):
        df.stop_settings("car1", weights=20)
    assert df.stop_settings("capstan", guard=0.01, iterations=0)["iterations"] == 0


def test_lowest_peak_runs_its_stages_on_refitted_laws_and_keeps_the_best(monkeypatch):
    """df.lowest_peak wiring, with the SLP replaced by a stand-in: the start is the
    tail shape fitted by the first stage's weights at 14 s (for 18 m from 3 m/s; 28 s
    for 36 m), each later stage starts from the stage before's result refitted by its
    own weights (same duration and distance), the SLP gets the guarded residual
    limit, the lowest feasible stage is returned (an infeasible later stage does not
    replace it) with every stage's history tagged."""
    from difffun._tune import polish

    calls = []
    outcome = iter([(False, 0.40), (True, 0.32), (False, 0.29), (True, 0.33)])

    def stand_in(law, scenarios, *, iterations, max_residual, on, **kw):
        feasible, value = next(outcome)
        calls.append((law, iterations, max_residual, on))
        # a result of the law's duration, 2% shorter (as the SLP moves the distance)
        out = df.FreeFormStop(law.coefficients, 0.98 * float(law.distance))
        return polish.PolishResult(out, value, feasible, float(law.end_time(3.0)),
                                   law, [{"iteration": 0, "accepted": True}], on)

    monkeypatch.setattr(polish, "polish_min_peak", stand_in)
    scen = [df.Scenario(*df.paper_case("C", passengers_1=150.0))]
    res = df.lowest_peak(scen, coefficients=(8, 12, 16, 20), iterations=(3, 2, 1, 0))
    assert [c[0].coefficients.shape[0] for c in calls] == [8, 12, 16, 20]
    assert [c[1] for c in calls] == [3, 2, 1, 0]
    assert all(c[2] == pytest.approx(5e-3 * 0.99) and c[3] == "capstan"
               for c in calls)
    # (an 8-weight fit of the shape ends within 1% of the shape's 14 s)
    assert float(calls[0][0].end_time(3.0)) == pytest.approx(14.0, rel=1e-2)
    for before, after in zip(calls, calls[1:]):  # refitted: same distance, duration
        assert float(after[0].distance) == pytest.approx(
            0.98 * float(before[0].distance), rel=1e-12)
        assert float(after[0].end_time(3.0)) == pytest.approx(  # the result's
            0.98 * float(before[0].end_time(3.0)), rel=1e-2)
    assert res.value == 0.32 and res.feasible  # stage 1; stage 3 is feasible, higher
    assert res.start is calls[0][0]
    assert [h["stage"] for h in res.history] == [0, 1, 2, 3]
    assert [h["coefficients"] for h in res.history] == [8, 12, 16, 20]
    outcome = iter([(False, 0.40)])
    res = df.lowest_peak(scen, coefficients=(8,), iterations=(1,), max_distance=36.0)
    assert float(calls[-1][0].end_time(3.0)) == pytest.approx(28.0, rel=1e-2)
    assert not res.feasible and res.value == 0.40
    with pytest.raises(df.DifffunInputError, match="one number per stage"):
        df.lowest_peak(scen, coefficients=(8, 12), iterations=(1,))


def test_tune_cli_min_peak_runs_lowest_peak_on_the_capstan(tmp_path, capsys,
                                                          monkeypatch):
    """`difffun tune` (min-peak) with a free_form_stop runs df.lowest_peak on the
    capstan by default, with the CLI's stages, and writes what it ran (on, start,
    the stages and the winning stage, the law on the capstan); a violation of None
    (a car that has not stopped) is plotted as NaN, not as 0. The stand-in returns a
    plain law, so the run is the CLI's own re-simulation and writing only."""
    import json

    from difffun._cli import tune as cli_tune
    from difffun._tune import polish

    seen = {}

    def stand_in(scen, **kw):
        seen.update(kw, n=len(scen))
        law = df.FreeFormStop(jnp.zeros(12), 17.5)
        hist = [{"iteration": 0, "peak_acceleration": 0.4, "violation": None,
                 "accepted": True, "stage": 0, "coefficients": 12},
                {"iteration": 1, "peak_acceleration": 0.3, "violation": -0.01,
                 "accepted": True, "stage": 1, "coefficients": 12}]
        return polish.PolishResult(law, 0.3, True, 14.0, law, hist, "capstan")

    monkeypatch.setattr(cli_tune, "lowest_peak", stand_in)
    plotted = {}
    monkeypatch.setattr(cli_tune, "plot_convergence",
                        lambda h, path, title="": plotted.update(h))
    out = tmp_path / "o"
    rc, stdout, err = _cli(["tune", "--cases", "C", "--loads", "150", "--one-law",
                            "--polish", "7", "--out", str(out)], capsys)
    assert rc == 0, err
    assert seen["coefficients"] == [150, 300] and seen["iterations"] == [7, 7]
    assert seen["max_distance"] == 18.0 and seen["n"] == 1
    assert seen["progress"] is None  # a bar when stderr is a terminal (-q: False)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["on"] == "capstan" and summary["start"] == "tail shape"
    assert summary["chosen"] == {"all": "SLP stages of 150, 300 weights (the 12-weight "
                                        "stage's law) at T = 14.000 s"}
    assert summary["parameters"]["on"] == "capstan"
    assert np.isnan(plotted["max_violation"][0])
    assert plotted["max_violation"][1] == -0.01
    # another law kind stays on car 1 (Adam); one --coefficients number is one stage
    from difffun._cli.main import _build_parser

    args = _build_parser().parse_args(["tune", "--law", "cycloidal"])
    cli_tune._check_options(args)
    assert args.on == "car1"
    args = _build_parser().parse_args(["tune", "--coefficients", "200"])
    cli_tune._check_options(args)
    assert (args.on, args.coefficients, args.polish) == ("capstan", [200], [30])


def test_trust_region_reuses_the_jacobian_after_a_rejected_step():
    """The SLP linearises again only after an accepted step (the weights moved): three
    iterations of which the first is rejected need two linearisations, at the
    weights each LP then gets."""
    from difffun._tune import polish

    jac_at, lp_at = [], []

    def jac(w):
        jac_at.append(np.asarray(w).copy())
        return np.asarray(w) * 0.0

    def step_of(y, G, w, r):
        lp_at.append(np.asarray(w).copy())
        return np.full(w.size, 0.1), 0

    verdicts = iter([False, True, True])
    w, y, cur, hist = polish._trust_region(
        np.ones(3), None, 0, iterations=3, radius=0.1, jac=jac, step_of=step_of,
        measure=lambda w: (None, 0), better=lambda cur, new: next(verdicts),
        grows=lambda new: False, record=lambda *a: a[2], early_stop=False)
    assert len(jac_at) == 2 and len(lp_at) == 3
    np.testing.assert_array_equal(jac_at[0], np.ones(3))
    np.testing.assert_array_equal(jac_at[1], np.full(3, 1.1))  # after the acceptance
    assert hist == [True, False, True, True]
    np.testing.assert_allclose(w, np.full(3, 1.2))


def test_trust_region_progress_bar_ticks_once_per_iteration(capsys):
    """The SLP's progress bar (stderr): its name, one tick per iteration, the current
    state's text and the radius; nothing with progress=False; an early stop leaves
    the bar where the loop stopped."""
    from difffun._tune import polish

    def run(progress, iterations=3, early_stop=False):
        return polish._trust_region(
            np.ones(3), None, 0.5, iterations=iterations, radius=0.1,
            jac=lambda w: None, step_of=lambda y, G, w, r: (np.zeros(w.size), 0),
            measure=lambda w: (None, 0.25), better=lambda cur, new: False,
            grows=lambda new: False, record=lambda *a: a[2], early_stop=early_stop,
            progress=progress, name="SLP test", describe=lambda c: f"value {c}")

    run(False)
    assert capsys.readouterr().err == ""
    run(True)
    err = capsys.readouterr().err
    assert "SLP test" in err and "3/3" in err and "value 0.5, radius 0.0125" in err
    run(True, iterations=20, early_stop=True)  # 0.1 halved 7 times < 1e-3: stop
    err = capsys.readouterr().err
    assert "7/20" in err and "8/20" not in err


@pytest.mark.parametrize("flag", [["--guard", "0.01"], ["--warm-start"],
                                  ["--no-warm-start"]])
def test_tune_cli_min_peak_refuses_the_shortest_stop_options(tmp_path, capsys, flag):
    """An option of the other problem is an error (exit 2, one line, nothing
    written), not silently ignored."""
    out = tmp_path / "o"
    rc, _, err = _cli(["tune", "--problem", "min-peak", *flag, "--out", str(out)],
                      capsys)
    name = "--[no-]warm-start" if "warm" in flag[0] else flag[0]
    assert rc == 2 and f"{name} is an option of --problem shortest-stop" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
