"""Scenario sweeps: engine vs simulate(), vmap vs loop, sharding, failures, fixed steps,
the CLI.

The default tests share one compiled chunk (same plan, 4 points per call) so that they
fit in well under a minute on 2 cores; the slow ones are marked.
"""

import json
import os
import subprocess
import sys
import textwrap

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import difffun as df
from difffun import fixed_step_deviation, grid, sweep
from difffun._batch import batch as _batch  # the engine's internals, on purpose
from difffun._batch import dispatch as _dispatch  # its compile caches, on purpose
from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

TOL = df.SolverOptions(rtol=1e-9, atol=1e-9, max_steps=20_000)
CHUNK = 4  # every default test runs chunks of 4 points: one compile for all of them
AXES = {"wire_length_1": [300.0, 1283.0], "passengers_1": [0.0, 150.0]}


@pytest.fixture(scope="module")
def base():
    params, v0 = df.paper_case("A")
    return df.Scenario(params, v0, df.Cycloidal(12.0), on="capstan", options=TOL)


@pytest.fixture(scope="module")
def table(base):
    return sweep(base, grid(AXES), chunk_size=CHUNK)


def _point_params(base, table, i):
    return base.params.replace(
        **{
            k: float(table[k][i])
            for k in ("wire_length_1", "wire_length_2", "passengers_1")
        }
    )


def test_grid_table_and_kept_total_length(base, table):
    assert table.shape == (2, 2) and len(table) == 4
    assert table.parameters == ("wire_length_1", "passengers_1", "wire_length_2")
    total = float(base.params.wire_length_1 + base.params.wire_length_2)
    np.testing.assert_allclose(table["wire_length_1"] + table["wire_length_2"], total)
    np.testing.assert_array_equal(table["passengers_1"], [0.0, 150.0, 0.0, 150.0])
    assert table.ok.all() and list(table["status"]) == ["ok"] * 4
    assert table.as_grid("car2_peak_acceleration").shape == (2, 2)
    assert set(table.metrics) == set(df.METRIC_NAMES)


def test_peaks_along_the_steps_are_closer_to_1ms_sampling_than_10ms_sampling(
    base, table
):
    """The default sweep takes its peaks along the fast engine's steps (issue 14.1).
    Against df.simulate sampled every 1 ms (same tolerance, 1e-9), every peak is at
    least as close as 10 ms sampling is (or within 1e-8 relative where both are
    exact); a refined maximum (the jerks: exact values at points of the dense output)
    is never below the 1 ms samples, whereas an estimated one (every other signal:
    the step's cubic Hermite extremum) may lie on either side of them; stop distances
    are the simulate run's."""
    assert table.info["peaks"] == "steps" and table.info["dt_save"] is None
    i = 3
    p = _point_params(base, table, i)
    fine, coarse = (
        df.simulate(p, base.initial_speed, base.law, options=TOL, dt_save=dt).metrics()
        for dt in (0.001, 0.01)
    )
    for name, ref in fine.items():
        got, ref, ten = float(table[name][i]), float(ref), float(coarse[name])
        if name.endswith("_stop_distance"):
            np.testing.assert_allclose(got, ref, rtol=2e-6, err_msg=name)
            continue
        floor = 1e-8 * abs(ref)
        assert abs(got - ref) <= max(abs(ten - ref), floor), (name, got, ref, ten)
        if name.endswith("_peak_jerk"):
            assert got >= ref - floor, (name, got, ref)


def test_sampled_sweep_equals_simulate_metrics(base):
    """With dt_save the fast engine samples as simulate does and reproduces
    df.metrics(df.simulate(..., dt_save=0.01)) (the CLI's --dt-save 0.01)."""
    out = sweep(base, {"passengers_1": [150.0]}, dt_save=0.01, chunk_size=CHUNK)
    assert out.info["peaks"] == "samples" and out.info["dt_save"] == 0.01
    sol = df.simulate(base.params.replace(passengers_1=150.0), base.initial_speed,
                      base.law, options=TOL, dt_save=0.01)
    for name, value in sol.metrics().items():
        # positions to ~1e-9 m; forces, accelerations, jerks to ~1e-6 relative
        np.testing.assert_allclose(out[name][0], value, rtol=2e-6, atol=1e-8,
                                   err_msg=name)


def test_vmapped_chunk_equals_a_loop_of_single_points(base, table):
    cols = {k: table[k] for k in ("wire_length_1", "passengers_1")}
    for i in range(len(table)):
        one = sweep(base, {k: [v[i]] for k, v in cols.items()}, chunk_size=CHUNK)
        for name in table.metrics:
            assert one[name][0] == table[name][i], name  # bitwise: same lane program
        assert one["num_steps"][0] == table["num_steps"][i]


def test_new_values_do_not_retrace(base, table):
    before = _dispatch._TRACES["count"]
    shifted = {"wire_length_1": [400.0, 900.0], "passengers_1": [10.0, 75.0]}
    again = sweep(base, grid(shifted), chunk_size=CHUNK)
    assert _dispatch._TRACES["count"] == before
    assert again.info["compile_s"] == 0.0
    assert not np.array_equal(
        again["car1_peak_acceleration"], table["car1_peak_acceleration"]
    )


def test_failing_and_infeasible_points_do_not_poison_the_batch(base, table):
    # 18.002 m of wire 2 for car 2's 18.005 m stop: the free wire shrinks to nothing,
    # its stiffness EA/l diverges and the solver gives up (max_steps); 10 m is
    # shorter than the law's travel: infeasible before anything runs.
    bad = {
        "wire_length_1": [300.0, 1303.998, 1312.0, 1283.0],
        "passengers_1": [0.0, 0.0, 0.0, 150.0],
    }
    out = sweep(base, bad, chunk_size=CHUNK)
    assert out.ok.tolist() == [True, False, False, True]
    assert out["status"][1] == "max_steps_reached"
    assert out["status"][2] == "invalid:wire_2_too_short"
    assert (
        "wire_length_2 (m) is shorter"
        in out.info["invalid"]["wire_2_too_short"]["message"]
    )
    assert np.isnan(out["car2_peak_acceleration"][1:3]).all()
    for j, i in ((0, 0), (3, 3)):  # the good points are exactly as in a clean batch
        for name in table.metrics:
            assert out[name][j] == table[name][i], name


def test_infeasible_status_is_the_member_check_scenario_reports(base):
    """One list of checks: a point's status is the df.RESULTS member that
    check_scenario raises for it (``.result`` of its error), with its message."""
    pts = {
        "wire_length_2": [39.0, 10.0, 39.0, 39.0],
        "slope_angle": [0.12, 0.12, 0.0005, 0.12],
        "law.duration": [12.0, 12.0, 12.0, -1.0],
    }
    plan = _batch._make_plan(
        base, dict(pts), _batch._check_metrics(None), 0.01, base.options, "auto", 16
    )
    values = {k: np.asarray(v) for k, v in pts.items()}
    tree = (base.params, base.initial_speed, base.law)
    codes, info = _batch._feasibility(plan, tree, values)  # the sweep's own first step
    status = [_batch._status_name(int(c)) for c in codes]
    assert status == [
        "ok",
        "invalid:wire_2_too_short",
        "invalid:slack_wire_1",
        "invalid:law_end_time",
    ]
    for i, s in enumerate(status):
        p = base.params.replace(wire_length_2=pts["wire_length_2"][i],
                                slope_angle=pts["slope_angle"][i])
        law = eqx.tree_at(lambda lw: lw.duration, base.law,
                          jnp.asarray(pts["law.duration"][i]))
        drive = df.CapstanKinematics(law)
        if s == "ok":
            df.check_scenario(p, base.initial_speed, drive, base.duration)
            continue
        with pytest.raises(df.DifffunInputError) as err:
            df.check_scenario(p, base.initial_speed, drive, base.duration)
        name = s.removeprefix("invalid:")
        assert bool(err.value.result == getattr(df.RESULTS, name)), (s, err.value)
        assert str(err.value) == df.RESULTS[err.value.result]
        assert info[name]["message"] == str(err.value)
        assert info[name]["first_index"] == i and info[name]["count"] == 1


def test_input_errors(base):
    with pytest.raises(df.DifffunInputError, match="unknown sweep name 'pasengers_1'"):
        sweep(base, {"pasengers_1": [1.0]})
    with pytest.raises(df.DifffunInputError, match="unknown metric"):
        sweep(base, {"passengers_1": [1.0]}, metrics=["peak"])
    with pytest.raises(df.DifffunInputError, match="car_mass must be > 0 kg"):
        sweep(base, {"car_mass": [1e4, -1.0]})
    with pytest.raises(df.DifffunInputError, match="finite"):
        sweep(base, {"passengers_1": [np.nan]})
    with pytest.raises(df.DifffunInputError, match="equal-length"):
        sweep(base, {"passengers_1": [1.0, 2.0], "car_mass": [1e4]})
    with pytest.raises(df.DifffunInputError, match="leaves wire_length_2"):
        sweep(base, {"wire_length_1": [1400.0]})
    with pytest.raises(df.DifffunInputError, match="keep_total_length needs exactly"):
        sweep(base, {"passengers_1": [1.0]}, keep_total_length=True)
    with pytest.raises(df.DifffunInputError, match="every point of the sweep"):
        sweep(base, {"wire_length_2": [5.0, 10.0]})
    with pytest.raises(df.DifffunInputError, match="dispatch must be one of"):
        sweep(base, {"passengers_1": [1.0]}, dispatch="shard_map")


def test_fixed_step_accuracy_check(base):
    """Fixed steps of 0.05 s against the adaptive solve, over the same points."""
    pts = {
        "wire_length_1": [300.0, 1283.0, 300.0, 1283.0],
        "passengers_1": [0.0, 0.0, 150.0, 150.0],
    }
    dev = fixed_step_deviation(base, pts, 0.05, chunk_size=CHUNK)
    assert dev["ok_mismatch"] == 0 and dev["fixed_steps"] == 480
    # README: 0.05 s steps are within 1.4e-4 of the adaptive solve on bench_batch's
    # 16 x 4 grid (here, 4 points, peaks along the steps).
    # Limits ~4x and ~20x that: a lower-order or mis-staged step fails them.
    assert dev["max_rel"] < 5e-4, dev["metrics"]
    assert dev["metrics"]["car1_stop_distance"]["max_rel"] < 1e-10


def _cli(argv):
    return main(argv)


SCENARIO = """\
case = "A"
[law]
kind = "cycloidal"
duration = 12.0
on = "capstan"
[run]
duration = 24.0
rtol = 1e-9
atol = 1e-9
max_steps = 20000
"""


def test_cli_sweep_writes_csv_summary_and_heatmaps(tmp_path, table):
    scen = tmp_path / "a.toml"
    scen.write_text(SCENARIO)
    out = tmp_path / "out"
    rc = _cli(
        [
            "sweep",
            str(scen),
            "--grid",
            "wire_length_1=300:1283:2",
            "--grid",
            "passengers_1=0,150",
            "--chunk-size",
            str(CHUNK),
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    lines = (out / "sweep.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:4] == ["wire_length_1", "passengers_1", "wire_length_2", "ok"]
    assert len(lines) == 5
    row = dict(zip(header, lines[4].split(","), strict=True))
    np.testing.assert_allclose(
        float(row["car2_peak_acceleration"]),
        table["car2_peak_acceleration"][3],
        rtol=1e-11,
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["points"] == 4 and summary["ok"] == 4
    assert summary["devices_used"] >= 1 and summary["sims_per_s"] > 0
    assert summary["dispatch"] == "per_device" and summary["executables"] >= 1
    assert summary["shape"] == [2, 2] and summary["keep_total_length"] is True
    assert summary["peaks"] == "steps" and summary["dt_save"] is None
    worst = summary["worst"]["wire2_min_tension"]
    assert worst["value"] == pytest.approx(float(np.min(table["wire2_min_tension"])))
    assert (out / "heatmap.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "grid_args, message",
    [
        (["--grid", "wire_lenght_1=39:1283:64"], "unknown sweep name 'wire_lenght_1'"),
        (["--grid", "passengers_1=0:150:0"], "N must be >= 1"),
        (["--grid", "passengers_1=0:150"], "a range is START:STOP:N"),
        (["--grid", "passengers_1=0:150:x"], "N must be a whole number"),
        (["--grid", "passengers_1=a,b"], "is not a number"),
        (["--grid", "passengers_1=1", "--grid", "passengers_1=2"], "given twice"),
        (["--grid", "passengers_1=-5:150:4"], "passengers_1 must be >= 0"),
        ([], "give at least one --grid"),
    ],
)
def test_cli_errors_are_one_line_exit_2(tmp_path, capsys, grid_args, message):
    scen = tmp_path / "a.toml"
    scen.write_text(SCENARIO)
    rc = _cli(["sweep", str(scen), *grid_args, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "o").exists()


SHARDING = textwrap.dedent(
    """
    import json, sys
    import jax, numpy as np
    import difffun as df
    from difffun._batch import dispatch as _dispatch  # its compile cache, on purpose
    from difffun import sweep

    assert len(jax.devices()) == 4, jax.devices()
    params, v0 = df.paper_case("A")
    base = df.Scenario(params, v0, df.Cycloidal(12.0), on="capstan",
                       options=df.SolverOptions(rtol=1e-6, atol=1e-6))
    pts = {"passengers_1": np.linspace(0, 150, 13)}
    metrics = df.METRIC_NAMES
    # 4 devices x 4 points per call, by both dispatches; the unsharded reference runs
    # 4-point chunks on one device, compiled afresh (the executables' cache emptied).
    # Metrics sampled every 10 ms: the SPMD agreement below was measured so, and the
    # per-device identity is the dispatch's (the same program on every device),
    # whatever the program; its sampled form compiles 2x faster than the one with
    # the peaks along the steps.
    kw = dict(metrics=metrics, dt_save=0.01)
    spmd = sweep(base, pts, chunk_size=16, dispatch="spmd", **kw)
    sharded = sweep(base, pts, chunk_size=16, **kw)
    _dispatch._COMPILED.clear()
    single = sweep(base, pts, chunk_size=4, devices=jax.devices()[:1], **kw)
    keys = ("dispatch", "executables", "points_per_device", "chunks", "padded_points")
    print(json.dumps({
        "identical": {k: bool(np.array_equal(sharded[k], single[k]))
                      for k in (*metrics, "num_steps", "ok", "status")},
        "reference_compiled": single.info["compile_s"] > 0,
        "info": {k: sharded.info[k] for k in keys},
        "spmd_info": {k: spmd.info[k] for k in keys},
        "reference_info": {k: single.info[k] for k in keys},
        "ok": int(sharded.ok.sum()),
        "single": {k: single[k].tolist() for k in (*metrics, "num_steps", "status")},
        "spmd": {k: spmd[k].tolist() for k in (*metrics, "num_steps", "status")},
    }))
    """
)


@pytest.fixture(scope="module")
def four_devices():
    """One subprocess with 4 CPU devices: both dispatches and the 1-device sweep."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    proc = subprocess.run(
        [sys.executable, "-c", SHARDING],
        env=env,
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _split_4_ways(info):
    # Where each share's result lives, i.e. where it ran.
    per_device = info["points_per_device"]
    assert len(per_device) == 4 and sorted(per_device.values()) == [4, 4, 4, 4]
    assert set(per_device) in (
        {f"TFRT_CPU_{i}" for i in range(4)},
        {f"cpu:{i}" for i in range(4)},
    )
    assert info["chunks"] == 1 and info["padded_points"] == 3  # 13 points -> 16


def test_sharded_sweep_equals_unsharded_and_is_split_across_4_devices(four_devices):
    res = four_devices
    # Bit for bit: every device runs the single-device program (see _chunk_function),
    # so a point's result does not depend on the number of devices.
    assert res["identical"] == dict.fromkeys(res["identical"], True), res["identical"]
    assert set(res["identical"]) >= set(df.METRIC_NAMES) | {"num_steps", "status"}
    assert res["ok"] == 13 and res["reference_compiled"]
    assert res["info"]["dispatch"] == "per_device"
    assert res["info"]["executables"] == 4  # one per device, of the same module
    _split_4_ways(res["info"])
    ref = res["reference_info"]
    assert list(ref["points_per_device"].values()) == [4]
    assert ref["executables"] == 1


# The SPMD dispatch's tolerance against the 1-device sweep (metrics sampled every
# 10 ms; with the default peaks along the steps, in their earlier all-refined design,
# the same points measured: peaks
# within 2.1e-11, jerks 5.2e-10, car 2's stop distance 1.6e-10 relative, its 0.8 um
# residual amplitude within 1.4e-8 m). Not bit-identical: XLA's
# SPMD partitioner pipeline runs its clean-up passes before the algebraic simplifier,
# whose re-associations then land elsewhere than in the single-device compile, so the
# last bits differ. Measured (13 points, rtol = atol = 1e-6, 4 devices; 2 alike):
# peaks, tensions, torque, stop distances within 1.4e-11 relative; jerks (derivatives
# along the flow of differences of large tensions) within 3.8e-10; residual amplitudes
# (half the peak-to-peak of a car position of metres) within 3e-14 m absolute, a few
# ulp of the position, which is 6e-8 of car 2's 0.5 um amplitude.
SPMD_RTOL = {"car1_peak_jerk": 2e-9, "car2_peak_jerk": 2e-9}
SPMD_ATOL = {"car1_residual_amplitude": 1e-12, "car2_residual_amplitude": 1e-12}


def test_spmd_sweep_is_split_across_4_devices_and_agrees_to_1e_10(four_devices):
    res = four_devices
    info = res["spmd_info"]
    assert info["dispatch"] == "spmd" and info["executables"] == 1  # one SPMD program
    _split_4_ways(info)
    spmd, single = res["spmd"], res["single"]
    assert spmd["status"] == single["status"] == ["ok"] * 13
    assert spmd["num_steps"] == single["num_steps"]
    for m in df.METRIC_NAMES:
        np.testing.assert_allclose(
            spmd[m],
            single[m],
            rtol=SPMD_RTOL.get(m, 1e-10),
            atol=SPMD_ATOL.get(m, 0.0),
            err_msg=m,
        )


def test_planner_sweep_equals_plan_at_one_point():
    """The default-run version of the test below (issue 12 B): the batch engine in
    planner mode (law on car 1, a swept law parameter and load) gives plan()'s
    metrics."""
    params, v0 = df.paper_case("C")
    sc = df.Scenario(params, v0, df.ConstantDeceleration(0.25), on="car1", options=TOL,
                     duration=14.0)
    out = sweep(sc, {"law.deceleration": [0.3], "passengers_1": [150.0]},
                dt_save=0.01)
    sol = df.plan(params.replace(passengers_1=150.0), v0, df.ConstantDeceleration(0.3),
                  options=TOL, duration=14.0, dt_save=0.01)
    for name, value in sol.metrics().items():
        np.testing.assert_allclose(out[name][0], value, rtol=2e-6, atol=1e-8,
                                   err_msg=name)


@pytest.mark.slow
def test_planner_sweep_equals_plan(base):
    params, v0 = df.paper_case("C")
    sc = df.Scenario(params, v0, df.ConstantDeceleration(0.25), on="car1", options=TOL)
    pts = {"law.deceleration": [0.2, 0.3], "passengers_1": [0.0, 150.0]}
    out = sweep(sc, pts, dt_save=0.01)
    for i in range(2):
        sol = df.plan(
            params.replace(passengers_1=pts["passengers_1"][i]),
            v0,
            df.ConstantDeceleration(pts["law.deceleration"][i]),
            options=TOL,
        )
        for name, value in sol.metrics().items():
            np.testing.assert_allclose(
                out[name][i], value, rtol=2e-6, atol=1e-8, err_msg=name
            )


@pytest.mark.slow
def test_core_engine_equals_a_loop_of_simulate(base):
    pts = {"passengers_1": [0.0, 150.0]}
    metrics = ("car2_peak_acceleration", "motor_peak_torque", "car1_residual_amplitude")
    out = sweep(base, pts, metrics=metrics, engine="core")
    for i, n1 in enumerate(pts["passengers_1"]):
        sol = df.simulate(
            base.params.replace(passengers_1=n1),
            base.initial_speed,
            base.law,
            options=TOL,
        )
        for name in metrics:
            np.testing.assert_allclose(out[name][i], sol.metrics()[name], rtol=1e-10)


@pytest.mark.slow
def test_too_large_fixed_step_shows_in_the_deviation(base):
    pts = {"passengers_1": [0.0, 150.0]}
    dev = fixed_step_deviation(base, pts, 0.3, metrics=("car2_peak_acceleration",))
    assert dev["ok_mismatch"] > 0 or dev["max_rel"] > 1e-2


@pytest.mark.slow
def test_cli_64_by_16_sweep_with_heatmaps(tmp_path):
    """The issue's 64 x 16 sweep from the CLI in a fresh process. Its time goal
    (<= 60 s) is measured by experiments/bench_cli.py, not here."""
    scen = tmp_path / "a.toml"
    scen.write_text(SCENARIO.replace("1e-9", "1e-6").replace("20000", "100000"))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "difffun",
            "sweep",
            str(scen),
            "--grid",
            "wire_length_1=39:1283:64",
            "--grid",
            "passengers_1=0:150:16",
            "--out",
            str(tmp_path / "out"),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["points"] == 1024 and summary["ok"] == 1024
    assert (tmp_path / "out" / "heatmap.png").exists()


MULTIHOST = textwrap.dedent(
    """
    import json, os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    import jax
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=sys.argv[2], num_processes=2,
                               process_id=int(sys.argv[1]))
    import numpy as np
    import difffun as df
    from difffun import sweep
    params, v0 = df.paper_case("A")
    base = df.Scenario(params, v0, df.Cycloidal(12.0), on="capstan",
                       options=df.SolverOptions(rtol=1e-6, atol=1e-6))
    pts = {"passengers_1": np.linspace(0, 150, 10)}
    metrics = ("car2_peak_acceleration", "car1_stop_distance")
    tab = sweep(base, pts, metrics=metrics)
    spmd = sweep(base, pts, metrics=metrics, dispatch="spmd")
    print(json.dumps({"devices": len(jax.devices()),
                      "local": tab.info["points_per_device"],
                      "x": tab["car1_stop_distance"].tolist(),
                      "a": tab["car2_peak_acceleration"].tolist(),
                      "ok": int(tab.ok.sum()),
                      "spmd_local": spmd.info["points_per_device"],
                      "spmd_a": spmd["car2_peak_acceleration"].tolist(),
                      "spmd_ok": int(spmd.ok.sum())}))
    """
)


@pytest.mark.slow
def test_two_process_sweep_with_jax_distributed(tmp_path):
    """jax.distributed on localhost: 2 processes x 2 CPU devices = one 4-device mesh,
    with either dispatch."""
    import socket

    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        address = f"localhost:{sock.getsockname()[1]}"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", MULTIHOST, str(i), address],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
    res = [json.loads(o.strip().splitlines()[-1]) for o, _ in outs]
    assert all(r["devices"] == 4 and r["ok"] == 10 for r in res)
    assert res[0]["x"] == res[1]["x"]  # every process gets the whole table
    assert all(list(r["local"].values()) == [4, 4] for r in res)  # its own 2 shards
    # The SPMD dispatch across the two processes: one program over the 4-device mesh.
    assert all(r["spmd_ok"] == 10 for r in res)
    assert all(list(r["spmd_local"].values()) == [4, 4] for r in res)
    assert res[0]["spmd_a"] == res[1]["spmd_a"]
    np.testing.assert_allclose(res[0]["spmd_a"], res[0]["a"], rtol=1e-10)


def test_sweep_figures_draw_one_metric_into_a_given_axes(tmp_path, base, table):
    """plotting.plot_sweep_metric draws one panel (ax= honoured; 2-D: a heatmap with
    the worst point marked); plot_sweep is the CLI's figure; formats by extension."""
    import matplotlib.pyplot as plt

    from difffun import plotting

    # dt_save and CHUNK as in test_sampled_sweep_equals_simulate_metrics: the same
    # compiled program (the figures do not depend on how peaks are taken).
    sub = sweep(base, grid({"passengers_1": [0.0, 50.0, 100.0, 150.0]}),
                chunk_size=CHUNK, dt_save=0.01)
    fig, axes = plt.subplots(1, 2)
    assert plotting.plot_sweep_metric(sub, "car1_stop_distance", ax=axes[1]) is fig
    assert len(axes[1].lines) == 1 and len(axes[0].lines) == 0
    np.testing.assert_array_equal(axes[1].lines[0].get_ydata(),
                                  sub["car1_stop_distance"])
    plt.close(fig)
    assert len(table.axes) == 2
    f2 = plotting.plot_sweep_metric(table, table.metrics[0], path=tmp_path / "m.svg")
    assert (tmp_path / "m.svg").read_bytes().startswith(b"<?xml")
    assert len(f2.axes) == 2  # the panel and its colour bar
    f3 = plotting.plot_sweep(sub, path=tmp_path / "all.pdf")
    assert (tmp_path / "all.pdf").read_bytes().startswith(b"%PDF")
    assert sum(a.axison for a in f3.axes) == len(sub.metrics)
    with pytest.raises(ValueError, match="'car1_stop' is not a metric"):
        plotting.plot_sweep_metric(sub, "car1_stop")


def test_clear_caches_forgets_the_compiled_sweeps(base, table):
    """df.clear_caches() empties the executables and chunk functions that sweep keeps
    (last but one of this file: the others share the compiled chunk)."""
    assert len(_dispatch._COMPILED) > 0
    assert _dispatch._chunk_function.cache_info().currsize > 0
    df.clear_caches()
    assert len(_dispatch._COMPILED) == 0
    for f in (_dispatch._chunk_function, _dispatch._spmd_chunk_function,
              _dispatch._problem_function):
        assert f.cache_info().currsize == 0
    assert set(df.SWEEP_DISPATCHES) == {"per_device", "spmd"}


def test_materialised_rates_leave_the_peaks_unchanged(base, monkeypatch):
    """The fast engine divides each signal's rate by a per-point 1.0 (the column
    plan._ONE) so that XLA computes it once; without it, the same peaks up to
    rounding (the kernels group the operations differently)."""
    from difffun._batch import plan as _plan

    names = ("wire1_min_tension", "motor_peak_torque")
    points = grid(AXES)
    seen = []
    once = _plan._Lane.materialise

    def spy(self, x):
        seen.append(self.one)
        return once(self, x)

    # Each run traces afresh (the file's last test: the others' caches are gone).
    df.clear_caches()
    monkeypatch.setattr(_plan._Lane, "materialise", spy)
    got = sweep(base, points, metrics=names, chunk_size=CHUNK)
    # It ran, dividing by the swept column (a traced array), not by a constant.
    assert seen and all(isinstance(one, jax.core.Tracer) for one in seen)
    df.clear_caches()
    monkeypatch.setattr(_plan._Lane, "materialise", lambda self, x: x)
    plain = sweep(base, points, metrics=names, chunk_size=CHUNK)
    df.clear_caches()
    for n in names:
        np.testing.assert_allclose(got[n], plain[n], rtol=1e-13, atol=0)
