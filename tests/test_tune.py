"""Tuning: the gradient of the full objective, and that tuning improves a law."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import difffun as df
from difffun import min_peak_acceleration_problem, shortest_stop_problem, tune, tuning_objective


def _scenarios(cases="AC", loads=(0.0, 150.0)):
    return [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in cases for n in loads]


def test_gradient_of_the_full_tuning_objective_matches_finite_differences():
    """Augmented Lagrangian (worst case over 4 scenarios, 3 constraints, nonzero
    multipliers) through the vmapped planner: AD vs a central difference."""
    obj = tuning_objective(df.Cycloidal(13.0), _scenarios(), min_peak_acceleration_problem())
    lam = [jnp.full(obj.n_scenarios, 0.3) for _ in range(3)]
    (L, aux), grad = jax.jit(obj.value_and_grad)(obj.u0, lam, 10.0)
    f = jax.jit(lambda u: obj.lagrangian(u, lam, 10.0)[0])
    u = obj.u0[0]
    h = 1e-5  # a fixed step, in log(duration)
    fd = (f([u + h]) - f([u - h])) / (2 * h)
    assert float(grad[0]) == pytest.approx(float(fd), rel=1e-4)
    assert abs(float(fd)) > 1.0  # the objective really depends on the parameter


def test_tuning_shortens_the_stop_under_comfort_limits():
    """Formulation 2 with a one-parameter law: from a long, comfortable 16 s cycloidal
    stop, tuning shortens it while keeping the limits (peak acceleration 0.5 m/s²)."""
    start = df.Cycloidal(16.0)
    problem = shortest_stop_problem(max_acceleration=0.5, max_jerk=10.0)
    res = tune(start, _scenarios("C", (0.0,)), problem, steps=30, progress=False)
    assert res.feasible
    assert res.objective < 24.0 - 2.0  # 16 s cycloid from 3 m/s stops in 24 m
    assert res.constraints["peak_acceleration"] <= 0.5
    assert res.constraints["residual"] <= 5e-3  # the problem's residual limit
    assert len(res.history["objective"]) == 31


def test_fit_free_form_stop_fits_a_shape_and_keeps_its_distance():
    """The warm-start fit: a smooth plateau shape is reproduced by the B-spline, the
    law stops in exactly the distance asked for, and its duration is the shape's."""
    import numpy as np

    from difffun import fit_free_form_stop

    t = np.linspace(0.0, 12.5, 2501)

    def smoothstep(x):
        x = np.clip(x, 0, 1)
        return x**3 * (10 - 15 * x + 6 * x * x)

    y = smoothstep(t / 2.0) * (1 - smoothstep((t - 9.5) / 3.0))
    y = y * 3.0 / np.trapezoid(y, t)
    distance = float(np.trapezoid(t * y, t))  # the shape's own stop distance from 3 m/s
    law = fit_free_form_stop(t, y, 20, distance)
    assert law.coefficients.shape == (20,)
    assert float(law.travel(3.0)) == pytest.approx(distance, rel=1e-12)
    assert float(law.end_time(3.0)) == pytest.approx(12.5, rel=0.02)  # a fit, not exact
    stretch = float(law.end_time(3.0)) / 12.5
    a = -np.asarray(law.kinematics(jnp.asarray(t * stretch), 3.0).acceleration)
    assert np.max(np.abs(a - y)) < 0.05 * np.max(y)
    with pytest.raises(df.DifffunInputError, match="positive deceleration"):
        fit_free_form_stop(t, np.zeros_like(t), 8, 17.0)
    with pytest.raises(df.DifffunInputError, match="1-D samples"):
        fit_free_form_stop(t, y[:-1], 8, 17.0)


# ------------------------------------------------------------------------------ CLI


def _cli(argv, capsys):
    from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def designed_start_C():
    """The start `difffun tune --cases C --loads 0,150` uses (its default limits: 18 m,
    5 kN, 5 mm): the best designed stop and its measured worst metrics m0 (m0[0] is the
    peak car acceleration, m/s²). summary.json does not report them, so the test
    recomputes them with the same public call."""
    scen = [df.Scenario(*df.paper_case("C", passengers_1=n)) for n in (0.0, 150.0)]

    def feasible(m):
        return m[1] <= 18.0 and m[2] >= 5e3 and m[3] <= 5e-3

    law0, m0, _ = df.design_free_form_stop(scen, 30, distances=(18.0 - 0.1,),
                                           feasible=feasible)
    assert bool(m0[5]) and feasible(m0)
    return law0, [float(x) for x in m0]


def test_tune_cli_writes_the_summary_csvs_figures_and_a_law_simulate_runs(
        tmp_path, capsys, designed_start_C):
    """`difffun tune` for case C at two loads from the designed start, few steps: the
    files of the issue, the core metric names, tuned better than the paper's law in
    the worst case, and the tuned law's TOML runs in `difffun simulate` with the
    same result."""
    import json

    import numpy as np

    out = tmp_path / "tune"
    rc, stdout, err = _cli(["tune", "--cases", "C", "--loads", "0,150", "--on", "car1",
                            "--steps", "3", "--polish", "0", "--out", str(out)], capsys)
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["law"] == "free_form_stop" and summary["start"] == "designed"
    assert set(summary["parameters"]) == {"C"}
    assert summary["parameters"]["C"]["kind"] == "free_form_stop"
    assert len(summary["parameters"]["C"]["coefficients"]) == 30
    assert [(s["case"], s["passengers_1"]) for s in summary["scenarios"]] == [
        ("C", 0.0), ("C", 150.0)]
    for s in summary["scenarios"]:
        assert set(s["tuned"]) == set(df.METRIC_NAMES)
        for side in ("baseline", "tuned"):
            assert max(s[side]["car1_peak_acceleration"], s[side]["car2_peak_acceleration"]) > 0
        peak = lambda m: max(m["car1_peak_acceleration"], m["car2_peak_acceleration"])  # noqa: E731
        assert peak(s["tuned"]) < 0.35
        assert s["tuned"]["car1_stop_distance"] <= 18.0
        assert s["tuned"]["car2_stop_distance"] <= 18.0
    assert set(summary["worst"]) == {"baseline", "tuned"}
    w = summary["worst"]
    assert peak(w["tuned"]) < 0.35 < peak(w["baseline"])  # the paper's law: 0.438 m/s²
    # The optimiser improved on its start: the CLI keeps the design if tuning did not
    # (then chosen = "design"), and the design alone gives 0.3072 m/s², so "< 0.35"
    # passed with a broken optimiser. Three Adam steps reach 0.3030; a broken (no-op)
    # optimiser would give 0 improvement and chosen "tuned" with equal metrics.
    _, m0 = designed_start_C
    assert summary["chosen"] == {"C": "tuned"}
    assert peak(w["tuned"]) <= m0[0] - 1e-3, (peak(w["tuned"]), m0[0])
    assert summary["wall_time_s"] > 0
    for load in ("0", "150"):
        log = df.read_log(str(out / f"tuned_C_{load}.csv"))
        for col in ("capstan_angle", "capstan_speed", "capstan_acceleration",
                    "car1_position", "car2_acceleration", "wire2_tension", "motor_torque"):
            assert col in log.names, col
        assert (out / f"before_after_C_{load}.png").stat().st_size > 10_000
    assert (out / "convergence_C.png").stat().st_size > 10_000
    # The tuned law, as a [law] table, runs in `difffun simulate` and gives the same run.
    scen = df.load_scenario(str(out / "law_C.toml"))
    assert scen.on == "car1"
    rc, _, err = _cli(["simulate", str(out / "law_C.toml"), "--out", str(tmp_path / "sim")],
                      capsys)
    assert rc == 0, err
    sim = json.loads((tmp_path / "sim" / "summary.json").read_text())["cases"]["law_C"]
    default_load = float(df.paper_case("C")[0].passengers_1)  # the file has no [params]
    tuned = next(s["tuned"] for s in summary["scenarios"] if s["passengers_1"] == default_load)
    for k in ("car1_stop_distance", "car2_peak_acceleration", "wire2_min_tension"):
        np.testing.assert_allclose(sim[k], tuned[k], rtol=1e-6, err_msg=k)


def test_tune_cli_falls_back_to_the_design_and_the_polish_is_never_worse(
        tmp_path, capsys, designed_start_C):
    """Two paths in one run (each CLI run compiles the design search, Adam and the
    SLP): one Adam step of 0.5 (the coefficients are B-spline weights of order 1)
    spoils the designed stop, so the CLI keeps the design (chosen starts with
    "design"); then two minimax SLP iterations polish it, and a step is kept only if
    measured feasible and lower, so the written worst peak is at most the design's,
    lower when the polish took a step, and the design's own law and metrics when it
    did not."""
    import json

    import numpy as np

    law0, m0 = designed_start_C
    out = tmp_path / "tune"
    rc, _, err = _cli(["tune", "--cases", "C", "--loads", "0,150", "--on", "car1",
                       "--steps", "1", "--learning-rate", "0.5", "--polish", "2",
                       "--out", str(out)], capsys)
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["chosen"]["C"] in ("design", "design + SLP")
    assert summary["feasible"] == {"C": True}
    w = summary["worst"]["tuned"]
    peak = max(w["car1_peak_acceleration"], w["car2_peak_acceleration"])
    if summary["chosen"]["C"] == "design":
        # the same runs as the design's own evaluation (both 24 s at dt_save 0.01)
        assert peak == pytest.approx(m0[0], rel=1e-9)
        np.testing.assert_allclose(summary["parameters"]["C"]["coefficients"],
                                   np.asarray(law0.coefficients), rtol=1e-12)
    else:
        assert peak < m0[0] - 1e-4
    assert max(w["car1_stop_distance"], w["car2_stop_distance"]) <= 18.0
    assert min(w["wire1_min_tension"], w["wire2_min_tension"]) >= 5e3


@pytest.mark.parametrize("argv, field", [
    (["--cases", "D"], "--cases"),
    (["--loads", "0,-5"], "--loads"),
    (["--max-distance", "0"], "--max-distance"),
    (["--max-residual", "0"], "--max-residual"),
    (["--problem", "shortest-stop", "--max-residual", "-1"], "--max-residual"),
    (["--coefficients", "0"], "--coefficients"),
    (["--law", "bogus"], "--law"),
    (["--polish", "-1"], "--polish"),
    (["--problem", "shortest-stop", "--stop-durations", "12,x"], "--stop-durations"),
    (["--problem", "shortest-stop", "--stop-durations", "0"], "--stop-durations"),
    (["--problem", "shortest-stop", "--max-jerk", "0"], "--max-jerk"),
    (["--problem", "shortest-stop", "--sample-interval", "0"], "--sample-interval"),
    (["--problem", "shortest-stop", "--sample-interval", "nan"], "--sample-interval"),
    (["--problem", "shortest-stop", "--guard", "1"], "--guard"),
    (["--problem", "shortest-stop", "--guard", "-0.1"], "--guard"),
    (["--problem", "shortest-stop", "--sample-interval", "0.5"], "--sample-interval"),
    (["--guard", "0.01"], "--guard"),  # options of shortest-stop only
    (["--sample-interval", "0.005"], "--sample-interval"),
    (["--problem", "shortest-stop", "--law", "cycloidal"], "--law"),
    # An option the problem would ignore is refused, naming it and its problem.
    (["--problem", "shortest-stop", "--max-distance", "17"], "--max-distance"),
    (["--problem", "shortest-stop", "--no-design"], "--no-design"),
    (["--max-jerk", "2"], "--max-jerk"),
    # min-peak on the capstan: SLP stages, no Adam
    (["--on", "capstan", "--steps", "5"], "--steps"),
    (["--on", "capstan", "--learning-rate", "0.1"], "--learning-rate"),
    (["--on", "capstan", "--law", "free_from_stop"], "free_form_stop"),  # did you mean
    (["--on", "capstan", "--coefficients", "150,300", "--polish", "30,15,5"],
     "--polish"),
    (["--on", "capstan", "--no-design"], "--no-design"),
    (["--on", "capstan", "--law", "cycloidal"], "--law"),
    (["--on", "capstan", "--coefficients", "150,x"], "--coefficients"),
    (["--on", "capstan", "--coefficients", "150,3"], "--coefficients"),
    (["--on", "capstan", "--coefficients", "150", "--polish", "30,15"], "--polish"),
    (["--on", "capstan", "--polish", "30,-1"], "--polish"),
    (["--on", "car1", "--coefficients", "30,60"], "--coefficients"),
    (["--problem", "shortest-stop", "--polish", "30,15"], "--polish"),
])
def test_tune_cli_bad_input_is_one_line_exit_2(tmp_path, capsys, argv, field):
    out = tmp_path / "tune"
    # min-peak on car 1, one Adam step, were it to run
    steps = [] if "shortest-stop" in argv or "--on" in argv else [
        "--on", "car1", "--steps", "1"]
    rc, _, err = _cli(["tune", *argv, *steps, "--out", str(out)], capsys)
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and field in err
    assert not out.exists()


# ------------------------------------------------------------------- the shared loop


def _toy_descent(on_nonfinite="skip", stop_at=None):
    """f(u) = (u − 1)², SGD 0.25 from u = 3 (each applied step halves u − 1); the
    gradient is NaN at steps 2 and 3 (an argument set by ``update_args``)."""
    import optax

    from difffun._tune import loop  # the one loop behind every tuner (internal, on purpose)

    calls = []

    def value_and_grad(u, bad):
        calls.append(float(u))
        return (jnp.sum((u - 1.0) ** 2), None), jnp.where(bad, jnp.nan, 2 * (u - 1.0))

    def assess(value, aux, args, finite):
        reason = "asked to" if stop_at is not None and float(value) < stop_at else None
        return {"loss": float(value)}, -float(value), reason

    def update_args(k, args, row, aux):
        bad = k + 1 in (2, 3)
        return args if bad == bool(args[0]) else (jnp.asarray(bad),)

    run = loop.descend(value_and_grad, jnp.asarray(3.0), optax.sgd(0.25), 6, assess,
                       args=(jnp.asarray(False),), update_args=update_args,
                       evaluate_last=True, on_nonfinite=on_nonfinite, name="toy")
    return run, calls


def test_the_shared_loop_skips_a_non_finite_step_counts_it_and_keeps_the_best():
    with pytest.warns(df.NonFiniteGradientWarning, match="2 of 6 toy steps"):
        run, calls = _toy_descent()
    assert run.history["finite_gradient"] == [True, True, False, False, True, True, True]
    # not applied (not zeroed): u stays at 1.5 over the skipped steps
    assert calls == [3.0, 2.0, 1.5, 1.5, 1.25, 1.125]  # step 3 repeats step 2: reused
    assert run.history["loss"][2:4] == [0.25, 0.25] and len(run.history["loss"]) == 7
    assert run.skipped_steps == 2 and run.stopped is None
    assert run.best_step == 6 and float(run.best) == 1.125


def test_the_shared_loop_stops_on_a_non_finite_gradient_or_when_asked():
    with pytest.warns(df.NonFiniteGradientWarning, match="toy stopped at step 2"):
        run, _ = _toy_descent(on_nonfinite="stop")
    assert run.skipped_steps == 1 and len(run.history["step"]) == 3
    assert float(run.best) == 1.5  # the step-2 iterate, ranked before the stop
    with pytest.warns(df.DifffunWarning, match="toy stopped at step 1: asked to"):
        run, _ = _toy_descent(stop_at=2.0)
    assert run.history["step"] == [0, 1] and run.skipped_steps == 0
    assert run.best_step == 0  # a stopping step is not ranked


def test_log_split_keeps_positive_leaves_positive():
    from difffun._tune.loop import log_split  # internal, on purpose

    u, to_tree = log_split({"a": jnp.asarray(2.0), "b": jnp.asarray([-1.0, 3.0]), "n": 4})
    assert float(u[0]) == pytest.approx(math.log(2.0)) and float(u[1][0]) == -1.0
    back = to_tree([u[0] - 100.0, u[1]])  # any step keeps "a" positive
    assert float(back["a"]) > 0 and back["n"] == 4
    law = df.Cycloidal(12.0)
    u, to_law = log_split(law)
    assert type(to_law(u)) is df.Cycloidal
    assert float(to_law(u).duration) == pytest.approx(12.0, rel=1e-15)


def test_the_engine_does_not_import_the_tuner():
    """The dependency direction is engine ← tune: no module of difffun/_engine imports
    difffun._tune (tune_gains lives in difffun/_tune/gains.py)."""
    import ast
    import pathlib

    engine = pathlib.Path(df.__file__).parent / "_engine"
    for path in engine.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert "_tune" not in (node.module or ""), (path.name, node.module)


def test_gradient_mode_is_chosen_by_the_parameter_count():
    """difffun's tuners (tune, tune_gains, the crane's tune) take gradients forward for
    up to 32 parameters (diffrax.ForwardMode), reverse above, unless the caller's
    options name an adjoint; both modes give the same value, aux and gradient."""
    import diffrax

    from difffun._tune import loop  # the shared mode choice (internal, on purpose)

    mode, opts = loop.gradient_mode(5, df.SolverOptions(rtol=1e-8))
    assert mode == "forward" and isinstance(opts.adjoint, diffrax.ForwardMode)
    assert opts.rtol == 1e-8
    mode, opts = loop.gradient_mode(33, df.SolverOptions())
    assert mode == "reverse" and opts.adjoint is None
    mode, _ = loop.gradient_mode(
        5, df.SolverOptions(adjoint=diffrax.RecursiveCheckpointAdjoint()))
    assert mode == "reverse"

    def fn(u, scale):
        return scale * jnp.sum(jnp.sin(u[0]) * u[1]), {"first": u[0][0]}

    u = [jnp.array([0.3, -1.2, 2.0]), jnp.array(1.7)]
    (vf, af), gf = loop.value_and_grad(fn, "forward")(u, 2.0)
    (vr, ar), gr = loop.value_and_grad(fn, "reverse")(u, 2.0)
    assert float(vf) == float(vr) and float(af["first"]) == 0.3
    for a, b in zip(gf, gr, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-14)
    with pytest.raises(df.DifffunInputError, match="'sideways'"):
        loop.value_and_grad(fn, "sideways")
