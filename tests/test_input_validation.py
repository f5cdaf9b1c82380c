"""Issue 12, part C items 4-6: malformed input is refused with a one-line error.

C.4: a malformed scenario file (binary garbage, a value where a table belongs, a string
where a table belongs, a boolean where an integer belongs, ...) is a DifffunInputError
naming the field, so ``difffun simulate`` prints one line and exits 2.
C.5: a FunicularParams field or a law parameter of the wrong shape is a
DifffunInputError naming the field and the expected shape, not JAX's "Cannot stack
arrays"; batched fields under jax.vmap still work.
C.6: a run too long to hold (``[run] duration = 1e7``) is refused up front, naming the
field and the limit, instead of trying to allocate gigabytes.
"""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import difffun as df
from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

# ------------------------------------------------------------------ C.4, the CLI

#: (file contents, a regex the one-line message must match: the field it names).
MALFORMED = [
    pytest.param(b"\xff\xbb\x00\x13garbage\x9c\x00" * 8, r"not UTF-8", id="binary"),
    pytest.param(
        b"initial = 5\n",
        r"initial must be a table.*\[initial\] speed",
        id="initial-number",
    ),
    pytest.param(
        b'law = "cycloidal"\n',
        r"law must be a table.*kind = \"cycloidal\"",
        id="law-string",
    ),
    pytest.param(
        b"[run]\nmax_steps = true\n",
        r"\[run\] max_steps must be a positive integer.*true",
        id="bool-int",
    ),
    pytest.param(
        b"[run]\nmax_steps = 1.5\n",
        r"\[run\] max_steps must be a positive integer.*whole number",
        id="float-int",
    ),
    pytest.param(
        b'[run]\nduration = "24"\n',
        r"\[run\] duration must be a number in s.*string",
        id="string-number",
    ),
    pytest.param(
        b"[run]\nduration = [24.0, 30.0]\n",
        r"\[run\] duration must be a number in s.*array",
        id="array-scalar",
    ),
    pytest.param(
        b"[initial]\nspeed = true\n",
        r"\[initial\] speed must be a number",
        id="bool-number",
    ),
    pytest.param(
        b"[params]\ncar_mass = [12000.0]\n",
        r"\[params\] car_mass must be a number in kg.*array",
        id="param-array",
    ),
    pytest.param(
        b"[runn]\nduration = 24.0\n",
        r"unknown table or key 'runn'.*'run'",
        id="unknown-table",
    ),
    pytest.param(
        b"speed = 3.0\n", r"'speed'.*belongs in \[initial\]", id="key-outside-table"
    ),
    pytest.param(
        b'[law]\nkind = "cycloidal"\nduraton = 10.0\n',
        r"unknown key 'duraton' in \[law\]; did you mean 'duration'",
        id="unknown-law-key",
    ),
    pytest.param(
        b'[law]\nkind = ["cycloidal"]\n', r"\[law\] kind", id="law-kind-array"
    ),
    pytest.param(
        b'[law]\nkind = "cycloidal"\nduration = "12 s"\n',
        r"\[law\] duration must be a number in s",
        id="law-string-number",
    ),
    pytest.param(
        b'[law]\nkind = "free_form"\ncoefficients = [1.0, "a"]\n',
        r"\[law\] coefficients\[1\] must be a number",
        id="coefficient-string",
    ),
    pytest.param(
        b'[law]\nkind = "input_shaped"\nspan = 2\nvary = "yes"\n',
        r"\[law\] vary must be true or false",
        id="vary-string",
    ),
    pytest.param(
        b"[wires]\ntension_only = 1\n",
        r"\[wires\] tension_only must be true or false",
        id="flag-number",
    ),
    pytest.param(
        b'[gearbox]\nratio = "30"\n',
        r"\[gearbox\] ratio must be a number",
        id="gearbox-string",
    ),
    pytest.param(
        b"[track]\nchainage = 5.0\nslope_angle = [0.1]\n",
        r"\[track\] chainage must be an array of numbers",
        id="track-scalar",
    ),
    pytest.param(
        b"case = 3\n", r"case must be \"A\", \"B\" or \"C\"", id="case-number"
    ),
    pytest.param(b"params = 3\n", r"params must be a table", id="params-number"),
]


def _check_cli_refuses(tmp_path, capsys, argv_tail, match):
    out_dir = tmp_path / "out"
    out_dir.mkdir(exist_ok=True)
    (out_dir / "summary.json").write_text('{"keep": true}')
    code = main([*argv_tail, "--out", str(out_dir)])
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Traceback" not in out
    assert lines[0].startswith("difffun: error: ")
    import re

    assert re.search(match, lines[0]), lines[0]
    # Nothing in the output folder was touched.
    assert sorted(os.listdir(out_dir)) == ["summary.json"]
    assert json.loads((out_dir / "summary.json").read_text()) == {"keep": True}
    return lines[0]


@pytest.mark.parametrize("content,match", MALFORMED)
def test_cli_malformed_scenario_exit_2_one_line(tmp_path, capsys, content, match):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    _check_cli_refuses(tmp_path, capsys, ["simulate", str(path)], match)


@pytest.mark.parametrize("content,match", MALFORMED)
def test_api_malformed_scenario_is_an_input_error(tmp_path, content, match):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(df.DifffunInputError, match=match):
        df.load_scenario(path)


def test_scenario_path_that_is_a_directory(tmp_path):
    with pytest.raises(df.DifffunInputError, match="is a directory"):
        df.load_scenario(tmp_path)


def test_law_table_of_the_wrong_type_api():
    with pytest.raises(df.DifffunInputError, match="law must be a table"):
        df.law_from_table("cycloidal")
    with pytest.raises(df.DifffunInputError, match=r"\[law\] on"):
        df.law_from_table({"on": ["car1"]})
    with pytest.raises(df.DifffunInputError, match=r"\[law\] shaper"):
        df.law_from_table(
            {
                "kind": "input_shaped",
                "shaper": ["ZV"],
                "stiffness_length": 1e8,
                "length": 40.0,
                "mass": 1e4,
            }
        )


def test_solver_options_refuse_wrong_types():
    with pytest.raises(
        df.DifffunInputError, match="max_steps must be a positive integer"
    ):
        df.SolverOptions(max_steps=True)
    with pytest.raises(
        df.DifffunInputError, match="max_steps must be a positive integer"
    ):
        df.SolverOptions(max_steps=1.5)
    with pytest.raises(df.DifffunInputError, match="rtol must be a number > 0"):
        df.SolverOptions(rtol=-1.0)


VALID = """
case = "B"
[params]
passengers_1 = 80
[initial]
speed = 2.5
[law]
kind = "s_curve"
on = "capstan"
max_deceleration = 0.3
max_jerk = 0.2
[run]
duration = 1.2e1
rtol = 1e-7
max_steps = 2e4
[wires]
tension_only = false
"""


def test_valid_scenario_still_loads(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(VALID)
    sc = df.load_scenario(path)
    assert sc.duration == 12.0 and sc.on == "capstan"
    assert sc.options.max_steps == 20_000 and isinstance(sc.options.max_steps, int)
    assert sc.options.rtol == 1e-7
    assert float(sc.initial_speed) == 2.5 and float(sc.params.passengers_1) == 80.0
    assert isinstance(sc.law, df.SCurve)


# ------------------------------------------------------------------ C.6, run length


def test_cli_absurd_duration_is_refused_up_front(tmp_path, capsys):
    path = tmp_path / "long.toml"
    path.write_text("[run]\nduration = 1e7\n")
    line = _check_cli_refuses(
        tmp_path, capsys, ["simulate", str(path)], r"\[run\] duration = 1e\+07 s"
    )
    assert "10,000,000 samples" in line and "GB" in line


def test_longest_allowed_scenario_duration_loads():
    sc = df.parse_scenario({"run": {"duration": 9.9e4}})
    assert sc.duration == 9.9e4
    with pytest.raises(df.DifffunInputError, match=r"\[run\] duration"):
        df.parse_scenario({"run": {"duration": 1.0001e5}})


def test_api_absurd_duration_names_duration_and_the_limit():
    params, v0 = df.paper_case("A")
    law = df.Cycloidal(12.0)
    with pytest.raises(df.DifffunInputError, match=r"duration.*10,000,000 samples"):
        df.simulate(params, v0, law, duration=1e7)
    with pytest.raises(df.DifffunInputError, match=r"duration.*dt_save"):
        df.plan(params, v0, law, duration=1e7)
    with pytest.raises(df.DifffunInputError, match=r"duration.*10,000,000 samples"):
        jax.jit(lambda p: df.simulate(p, v0, law, duration=1e7).car2_speed[-1])(params)
    # The limit is an option: a small one refuses a normal run with the same message.
    with pytest.raises(df.DifffunInputError, match=r"limit of 100 samples"):
        df.simulate(
            params,
            v0,
            law,
            duration=2.0,
            dt_save=0.01,
            options=df.SolverOptions(max_samples=100),
        )


# ------------------------------------------------------------------ C.5, shapes

PARAMS, V0 = df.paper_case("A")


@pytest.mark.parametrize(
    "law,match",
    [
        (
            lambda: df.Cycloidal([10.0, 12.0]),
            r"Cycloidal: duration \(s\) must be a scalar",
        ),
        (
            lambda: df.ConstantDeceleration([0.25]),
            r"ConstantDeceleration: deceleration \(m/s\^2\) must be a scalar",
        ),
        (lambda: df.Polynomial345(jnp.array([10.0, 12.0])), r"duration \(s\)"),
        (lambda: df.SCurve(0.25, [0.1, 0.2]), r"SCurve: max_jerk"),
        (
            lambda: df.FreeFormStop(jnp.zeros(4), [18.0, 17.0]),
            r"FreeFormStop: distance",
        ),
    ],
)
def test_law_parameter_of_the_wrong_shape(law, match):
    with pytest.raises(df.DifffunInputError, match=match):
        df.plan(PARAMS, V0, law())
    with pytest.raises(df.DifffunInputError, match=match):
        df.simulate(PARAMS, V0, law())
    with pytest.raises(df.DifffunInputError, match=match):
        jax.jit(lambda lw: df.plan(PARAMS, V0, lw).car2_speed[-1])(law())


def test_batched_laws_still_work_under_vmap():
    ds = jnp.array([10.0, 12.0])
    built_inside = jax.vmap(
        lambda d: df.simulate(
            PARAMS, V0, df.Cycloidal(d), duration=14.0, dt_save=0.1
        ).car2_speed[-1]
    )(ds)
    mapped_law = jax.vmap(
        lambda lw: df.simulate(PARAMS, V0, lw, duration=14.0, dt_save=0.1).car2_speed[
            -1
        ]
    )(df.Cycloidal(ds))
    assert jnp.allclose(built_inside, mapped_law)
    # A batched law left out of in_axes is refused, naming the field.
    with pytest.raises(df.DifffunInputError, match="Cycloidal: duration"):
        jax.vmap(
            lambda lw, v: df.simulate(PARAMS, v, lw, duration=14.0).car2_speed[-1],
            in_axes=(None, 0),
        )(df.Cycloidal(ds), jnp.array([-3.0, -2.0]))
    # grad through a traced scalar law parameter is unaffected.
    g = jax.grad(
        lambda d: df.simulate(
            PARAMS, V0, df.Cycloidal(d), duration=14.0, dt_save=0.1
        ).car2_position[-1]
    )(12.0)
    assert jnp.isfinite(g)


def test_params_check_scalar_names_the_field():
    with pytest.raises(
        df.DifffunInputError, match=r"car_mass must be a scalar .*\(3, 2\)"
    ):
        PARAMS.replace(car_mass=jnp.full((3, 2), 12_000.0)).validate(scalar=True)
    with pytest.raises(df.DifffunInputError, match=r"wire_length_1 .*batch_axes"):
        PARAMS.replace(wire_length_1=jnp.array([1283.0, 1000.0])).check_scalar()
    # Without scalar=True a batch is checked elementwise (what sweeps rely on).
    PARAMS.replace(wire_length_1=jnp.array([1283.0, 1000.0])).validate()


@pytest.mark.parametrize(
    "change,match",
    [
        (
            {"car_mass": jnp.full((3, 2), 12_000.0)},
            r"car_mass must be a scalar.*\(3, 2\)",
        ),
        (
            {"wire_length_1": jnp.array([1283.0, 1000.0])},
            r"wire_length_1 must be a scalar.*\(2,\)",
        ),
    ],
)
def test_simulate_refuses_a_param_of_the_wrong_shape(change, match):
    params = PARAMS.replace(**change)
    with pytest.raises(df.DifffunInputError, match=match):
        df.plan(params, V0, df.ConstantDeceleration(0.25))
    with pytest.raises(df.DifffunInputError, match=match):
        df.simulate(params, V0, df.Cycloidal(12.0))
    with pytest.raises(df.DifffunInputError, match=match):
        jax.jit(lambda p: df.plan(p, V0, df.Cycloidal(12.0)).car2_speed[-1])(params)


def test_vmap_with_a_batched_field_missing_from_in_axes():
    batch = PARAMS.replace(
        passengers_1=jnp.array([0.0, 150.0]), wire_length_1=jnp.array([1283.0, 1000.0])
    )

    def run(p):
        return df.plan(
            p, V0, df.Cycloidal(12.0), duration=14.0, throw=False
        ).car2_speed[-1]

    with pytest.raises(df.DifffunInputError, match=r"wire_length_1 must be a scalar"):
        jax.vmap(run, in_axes=(df.batch_axes(batch, "passengers_1"),))(batch)


def test_vmap_with_every_batched_field_in_in_axes_still_works():
    batch = PARAMS.replace(
        passengers_1=jnp.array([0.0, 150.0]), wire_length_1=jnp.array([1283.0, 1000.0])
    )

    def run(p):
        return df.plan(
            p, V0, df.Cycloidal(12.0), duration=14.0, dt_save=0.1, throw=False
        ).car2_speed[-1]

    got = jax.vmap(
        run, in_axes=(df.batch_axes(batch, "passengers_1", "wire_length_1"),)
    )(batch)
    assert got.shape == (2,) and bool(jnp.all(jnp.isfinite(got)))


def test_initial_speed_of_the_wrong_shape_is_named():
    with pytest.raises(df.DifffunInputError, match="initial_speed"):
        df.plan(PARAMS, [3.0, 2.0], df.ConstantDeceleration(0.25))
    speeds = jnp.asarray([-3.0, -2.5])  # mapped, it is a scalar again
    out = jax.vmap(lambda v: df.plan(PARAMS, v, df.ConstantDeceleration(0.25),
                                     duration=14.0, dt_save=0.1).car1_speed[0])(speeds)
    np.testing.assert_allclose(np.asarray(out), np.asarray(speeds), rtol=1e-12)
