"""Property-based tests (hypothesis) for the two parsers users feed by hand and for
every motion law (issue 12, part D).

* Scenario TOML: any document of known tables and keys with valid values loads, with
  the values it gives; any single invalid value (wrong type, out of range, unknown
  key, a value where a table belongs, bytes that are not TOML) is refused with
  ``DifffunInputError`` naming the field, never another exception.
* CSV logs: any valid log round-trips through ``Log.to_csv`` / ``read_log`` to the
  printed precision (12 significant digits), in any column order and layout; any
  corruption is refused with ``DifffunInputError`` naming the row (and line) and/or
  the column.
* Motion laws: each stops exactly at its end time (and stays put), position, speed,
  acceleration and jerk are derivatives of each other (forward-mode autodiff of the
  lower field against the higher one, away from the breakpoints), and the law is odd
  in v0 (``InputShaped`` with a varying span: mirrored, with the opposite direction).

Two library bugs these tests found are fixed and guarded: Log.to_csv's 12 digits could
turn a valid log into one read_log refused (test_to_csv_keeps_every_valid_log_readable),
and a TOML integer too large for a float raised OverflowError
(test_huge_integer_is_refused_cleanly).

Only the public API is used. Examples are derandomised (reproducible in CI) and few:
JAX compiles once per law structure (every evaluation pads its times to one length),
so the whole file runs in under a minute on 2 cores.
"""

from __future__ import annotations

import copy
import datetime
import math
import re
import string
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import difffun as df

PARSER = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.large_base_example,
    ],
)
LAWS = settings(
    max_examples=15,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("properties")


# ======================================================================================
# 1. Scenario TOML
# ======================================================================================

# --- a tiny TOML writer --------------------------------------------------------------

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return (
        k if _BARE.match(k) else '"' + k.replace("\\", "\\\\").replace('"', '\\"') + '"'
    )


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return repr(v)  # 'inf', '-inf', '1e-05', '12.0': all TOML floats
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, datetime.date | datetime.time):
        return v.isoformat()
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return (
            "{" + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
        )
    raise TypeError(type(v))


def to_toml(doc: dict) -> str:
    """Top-level values first, then one ``[table]`` per dict (nested dicts inline)."""
    lines = [
        f"{_key(k)} = {toml_value(v)}"
        for k, v in doc.items()
        if not isinstance(v, dict)
    ]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_key(k)}]")
            lines += [f"{_key(kk)} = {toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _load(workdir, text: str | bytes):
    path = workdir / "s.toml"
    if isinstance(text, str):
        path.write_text(text, encoding="utf-8")
    else:
        path.write_bytes(text)
    return df.load_scenario(path)


# --- the schema, as documented (parse_scenario, law_from_table, FunicularParams) ------

#: FunicularParams fields that must be > 0 and >= 0 (slope_angle: |α| < π/2).
POSITIVE_PARAMS = (
    "car_mass",
    "wire_area",
    "wire_modulus",
    "wire_length_1",
    "wire_length_2",
    "capstan_radius",
    "capstan_inertia",
    "gravity",
    "friction_velocity_scale",
)
NONNEGATIVE_PARAMS = (
    "passenger_mass",
    "passengers_1",
    "passengers_2",
    "wire_mass_per_length",
    "rolling_friction",
    "car_damping",
    "wire_damping",
)
LONGEST_RUN = 99_999.99  # (10,000,000 - 1) samples at 0.01 s


def test_schema_of_this_file_covers_the_public_one():
    """The generators below know every parameter and every law kind."""
    assert set(df.PARAM_UNITS) == {*POSITIVE_PARAMS, *NONNEGATIVE_PARAMS, "slope_angle"}
    assert set(df.LAW_KINDS) == set(LAW_TABLES)


def _num(lo: float, hi: float, *, exclude_min=False):
    """A number in [lo, hi]: a TOML float or, sometimes, an integer."""
    # Normal floats only: XLA on CPU flushes subnormals (5e-324) to zero, so a
    # subnormal "positive" value is refused as <= 0 (harmless, and not a value anyone
    # means).
    floats = st.floats(
        lo, hi, exclude_min=exclude_min, allow_nan=False, allow_subnormal=False
    )
    ilo = math.floor(lo) + 1 if exclude_min else math.ceil(lo)
    ihi = math.floor(hi)
    if ilo <= ihi:
        return st.one_of(floats, st.integers(ilo, min(ihi, 10**9)))
    return floats


positive = _num(0.0, 1e12, exclude_min=True)
modest_positive = _num(0.0, 1e3, exclude_min=True)
nonnegative = _num(0.0, 1e12)
slope = st.floats(-1.5707, 1.5707)
coefficient = st.floats(-20.0, 20.0)


def _param_value(name):
    if name in POSITIVE_PARAMS:
        return positive
    if name in NONNEGATIVE_PARAMS:
        return nonnegative
    return slope


def _subdict(draw, options: dict) -> dict:
    """A random subset of ``options`` (key -> strategy), drawn."""
    keys = (
        draw(st.lists(st.sampled_from(sorted(options)), unique=True)) if options else []
    )
    return {k: draw(options[k]) for k in keys}


@st.composite
def fourier_coefficients(draw):
    pairs = draw(
        st.lists(st.lists(coefficient, min_size=2, max_size=2), min_size=1, max_size=4)
    )
    total = sum(a for a, _ in pairs)
    if not total > 0:  # keep the documented condition: the cosine terms sum to > 0
        pairs[0][0] = pairs[0][0] - total + draw(st.floats(0.1, 5.0))
    assume(sum(a for a, _ in pairs) > 0)
    return pairs


coefficients = st.lists(coefficient, min_size=1, max_size=8)

#: kind -> (required key strategies, optional key strategies), for a valid law table.
LAW_TABLES: dict[str, tuple[dict, dict]] = {
    "constant_deceleration": ({}, {"deceleration": modest_positive}),
    "cycloidal": ({}, {"duration": modest_positive}),
    "polynomial_345": ({}, {"duration": modest_positive}),
    "polynomial_4567": ({}, {"duration": modest_positive}),
    "s_curve": ({}, {"max_deceleration": modest_positive, "max_jerk": modest_positive}),
    "free_form": ({}, {"coefficients": coefficients, "duration": modest_positive}),
    "free_form_stop": ({}, {"coefficients": coefficients, "distance": modest_positive}),
    "fourier": (
        {},
        {"coefficients": fourier_coefficients(), "duration": modest_positive},
    ),
    "input_shaped": ({}, {}),  # built by input_shaped_table
}


@st.composite
def plain_law_table(draw, kinds=None):
    kind = draw(
        st.sampled_from(kinds or [k for k in LAW_TABLES if k != "input_shaped"])
    )
    required, optional = LAW_TABLES[kind]
    table = (
        {}
        if (kind == "constant_deceleration" and draw(st.booleans()))
        else {"kind": kind}
    )
    table.update({k: draw(s) for k, s in required.items()})
    table.update(_subdict(draw, optional))
    return table


@st.composite
def input_shaped_table(draw):
    table = {"kind": "input_shaped"}
    table.update(
        _subdict(
            draw,
            {
                "base": plain_law_table(),
                "shaper": st.sampled_from(["ZV", "ZVD", "EI"]),
                "tolerance": st.floats(0.0, 1.0, exclude_max=True),
            },
        )
    )
    if draw(st.booleans()):
        table["span"] = draw(st.sampled_from([1, 2, 1.0, 2.0]))
        table.update(_subdict(draw, {"vary": st.booleans()}))
    else:
        table.update(
            {k: draw(positive) for k in ("stiffness_length", "length", "mass")}
        )
        table.update(
            _subdict(
                draw,
                {
                    "mass_per_length": nonnegative,
                    "damping": nonnegative,
                    "direction": st.sampled_from([-1, 0, 1, -1.0, 0.0, 1.0]),
                },
            )
        )
    return table


law_table = st.one_of(plain_law_table(), input_shaped_table())


@st.composite
def track_table(draw):
    n = draw(st.integers(1, 6))
    start = draw(st.floats(0.0, 1e4))
    steps = draw(st.lists(st.floats(1e-2, 1e4), min_size=n - 1, max_size=n - 1))
    chainage = list(np.cumsum([start, *steps]).tolist())
    return {
        "chainage": chainage,
        "slope_angle": draw(st.lists(slope, min_size=n, max_size=n)),
    }


SIMPLE_TABLES = {
    "initial": {"speed": _num(-50.0, 50.0)},
    "run": {
        "duration": _num(0.0, LONGEST_RUN, exclude_min=True),
        "rtol": st.floats(0.0, 1.0, exclude_min=True, allow_subnormal=False),
        "atol": st.floats(0.0, 1.0, exclude_min=True, allow_subnormal=False),
        "max_steps": st.one_of(st.integers(1, 10**7), st.sampled_from([1e5, 4096.0])),
    },
    "wires": {"tension_only": st.booleans(), "slack_force_scale": positive},
    "gearbox": {
        "ratio": _num(0.0, 1e4, exclude_min=True),
        "efficiency": st.floats(0.0, 1.0, exclude_min=True, allow_subnormal=False),
        "motor_inertia": _num(0.0, 1e4),
        "gear_inertia": _num(0.0, 1e4),
        "wheel_inertia": _num(0.0, 1e4),
    },
}


def law_table_of(kind):
    if kind == "input_shaped":
        return input_shaped_table()
    return plain_law_table([kind])


@st.composite
def valid_doc(draw, law_kind=None):
    """A document of known tables and keys, all valid (``law_kind``: always a [law]
    of that kind)."""
    doc: dict = {}
    if draw(st.booleans()):
        doc["case"] = draw(st.sampled_from(["A", "B", "C"]))
    tables = draw(
        st.lists(
            st.sampled_from(
                ["params", "initial", "law", "run", "track", "wires", "gearbox"]
            ),
            unique=True,
        )
    )
    if law_kind is not None and "law" not in tables:
        tables.append("law")
    for name in tables:
        if name == "params":
            doc[name] = _subdict(draw, {k: _param_value(k) for k in df.PARAM_UNITS})
        elif name == "law":
            doc[name] = draw(law_table if law_kind is None else law_table_of(law_kind))
            if draw(st.booleans()):
                doc[name]["on"] = draw(st.sampled_from(["capstan", "car1", "car2"]))
        elif name == "track":
            doc[name] = draw(track_table())
        else:
            doc[name] = _subdict(draw, SIMPLE_TABLES[name])
    return doc


def _check_law(law, table: dict):
    kind = table.get("kind", "constant_deceleration")
    assert type(law) is df.LAW_KINDS[kind][0]
    if kind == "input_shaped":
        assert law.shaper == table.get("shaper", "ZV")
        np.testing.assert_array_equal(
            float(law.tolerance), float(table.get("tolerance", 0.05))
        )
        _check_law(law.base, table.get("base", {"kind": "constant_deceleration"}))
        if "span" not in table:
            for k in ("stiffness_length", "length", "mass"):
                assert float(getattr(law, k)) == float(table[k])
            for k in ("mass_per_length", "damping", "direction"):
                assert float(getattr(law, k)) == float(table.get(k, 0.0))
        else:
            expected = (
                0.0
                if not table.get("vary", True)
                else (-1.0 if table["span"] == 1 else 1.0)
            )
            assert float(law.direction) == expected
        return
    fields = df.LAW_KINDS[kind][1]
    for name, (_, default) in fields.items():
        np.testing.assert_array_equal(
            np.asarray(getattr(law, name), dtype=float),
            np.asarray(table.get(name, default), dtype=float),
        )


@pytest.mark.parametrize("law_kind", [None, *sorted(LAW_TABLES)])
def test_any_valid_scenario_loads_with_its_values(workdir, law_kind):
    @settings(PARSER, max_examples=20 if law_kind is None else 6)
    @given(doc=valid_doc(law_kind))
    def check(doc):
        _loads_with_its_values(workdir, doc)

    check()


def _loads_with_its_values(workdir, doc):
    text = to_toml(doc)
    assert tomllib.loads(text) == doc  # the writer itself is right
    sc = _load(workdir, text)
    assert isinstance(sc, df.Scenario)
    case = doc.get("case", "A")
    l1, l2, v0 = df.CASES[case]
    params = doc.get("params", {})
    for name in df.PARAM_UNITS:
        default = {"wire_length_1": l1, "wire_length_2": l2}.get(
            name, float(getattr(df.paper(), name))
        )
        assert float(getattr(sc.params, name)) == float(params.get(name, default)), name
    assert float(sc.initial_speed) == float(doc.get("initial", {}).get("speed", v0))
    run = doc.get("run", {})
    assert sc.duration == float(run.get("duration", 24.0))
    for k in ("rtol", "atol", "max_steps"):
        if k in run:
            assert getattr(sc.options, k) == run[k]
    law = doc.get("law", {})
    assert sc.on == law.get("on", "car1")
    _check_law(sc.law, {k: v for k, v in law.items() if k != "on"})
    if "track" in doc:
        np.testing.assert_array_equal(
            sc.params.track.chainage, doc["track"]["chainage"]
        )
        np.testing.assert_array_equal(
            sc.params.track.slope_angle, doc["track"]["slope_angle"]
        )
    else:
        assert sc.params.track is None
    wires = doc.get("wires", {})
    assert sc.params.tension_only == wires.get("tension_only", False)
    assert float(sc.params.slack_force_scale) == float(
        wires.get("slack_force_scale", 100.0)
    )
    if "gearbox" in doc:
        for k, v in doc["gearbox"].items():
            assert float(getattr(sc.params.gearbox, k)) == float(v)
    else:
        assert sc.params.gearbox is None


@pytest.mark.parametrize("kind", sorted(LAW_TABLES))
def test_law_tables_round_trip(kind):
    """law_from_table(law_to_table(law)) is the same law, also through TOML text."""

    @settings(PARSER, max_examples=5)
    @given(table=law_table_of(kind), on=st.sampled_from(["capstan", "car1", "car2"]))
    def check(table, on):
        _round_trips(table, on)

    check()


def _round_trips(table, on):
    params = df.paper()
    law, target = df.law_from_table({**table, "on": on}, params=params)
    assert target == on
    written = df.law_to_table(law, on)
    again, target2 = df.law_from_table(tomllib.loads(to_toml({"law": written}))["law"])
    assert target2 == on and type(again) is type(law)
    assert jax.tree_util.tree_structure(again) == jax.tree_util.tree_structure(law)
    for a, b in zip(
        jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(law), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert df.law_to_table(again, on) == written


# --- invalid documents ---------------------------------------------------------------

_letters = st.text(string.ascii_letters + string.digits + " _-.", max_size=12)
a_string = _letters
a_bool = st.booleans()
a_number = st.one_of(st.floats(-1e6, 1e6), st.integers(-(10**6), 10**6))
an_array = st.lists(st.floats(-10, 10), max_size=3)
a_table = st.dictionaries(
    st.sampled_from(["a", "b", "value"]), st.integers(0, 3), max_size=2
)
a_date = st.sampled_from(
    [
        datetime.date(1979, 5, 27),
        datetime.time(7, 32),
        datetime.datetime(2020, 1, 2, 3, 4),
    ]
)
NOT_A_NUMBER = st.one_of(a_string, a_bool, an_array, a_table, a_date)
NOT_A_FLAG = st.one_of(a_string, a_number, an_array, a_table, a_date)
NOT_AN_ARRAY = st.one_of(
    a_string,
    a_bool,
    a_number,
    a_table,
    a_date,
    st.just([]),
    st.lists(st.one_of(a_string, a_bool, a_table), min_size=1, max_size=2),
)
NOT_A_TABLE = st.one_of(a_string, a_bool, a_number, an_array, a_date)
NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])

#: (table, key) -> strategies of values out of range for that key.
OUT_OF_RANGE: dict[tuple[str, str], st.SearchStrategy] = {
    **{
        ("params", k): st.one_of(st.floats(-1e6, 0.0), NONFINITE)
        for k in POSITIVE_PARAMS
    },
    **{
        ("params", k): st.one_of(st.floats(-1e6, -1e-9), NONFINITE)
        for k in NONNEGATIVE_PARAMS
    },
    ("params", "slope_angle"): st.one_of(
        st.floats(1.5708, 1e3), st.floats(-1e3, -1.5708), NONFINITE
    ),
    ("initial", "speed"): NONFINITE,
    ("run", "duration"): st.one_of(
        st.floats(-1e3, 0.0), st.floats(LONGEST_RUN + 0.01, 1e300), NONFINITE
    ),
    ("run", "rtol"): st.one_of(st.floats(-1.0, 0.0), NONFINITE),
    ("run", "atol"): st.one_of(st.floats(-1.0, 0.0), NONFINITE),
    ("run", "max_steps"): st.one_of(
        st.integers(-1000, 0), st.sampled_from([0.5, 1.5, 1e5 + 0.5, -3.0]), NONFINITE
    ),
    ("wires", "slack_force_scale"): st.one_of(st.floats(-1e3, 0.0), NONFINITE),
    ("gearbox", "ratio"): st.one_of(st.floats(-1e3, 0.0), NONFINITE),
    ("gearbox", "efficiency"): st.one_of(
        st.floats(-1.0, 0.0), st.floats(1.0, 100.0, exclude_min=True), NONFINITE
    ),
    **{
        ("gearbox", k): st.one_of(st.floats(-1e3, -1e-9), NONFINITE)
        for k in ("motor_inertia", "gear_inertia", "wheel_inertia")
    },
}
#: (table, key) -> values of the wrong type.
WRONG_TYPE = {
    **{("params", k): NOT_A_NUMBER for k in df.PARAM_UNITS},
    ("initial", "speed"): NOT_A_NUMBER,
    **{("run", k): NOT_A_NUMBER for k in SIMPLE_TABLES["run"]},
    ("wires", "tension_only"): NOT_A_FLAG,
    ("wires", "slack_force_scale"): NOT_A_NUMBER,
    **{("gearbox", k): NOT_A_NUMBER for k in SIMPLE_TABLES["gearbox"]},
    ("track", "chainage"): NOT_AN_ARRAY,
    ("track", "slope_angle"): NOT_AN_ARRAY,
}
ALLOWED_KEYS = {
    "params": tuple(df.PARAM_UNITS),
    **{name: tuple(keys) for name, keys in SIMPLE_TABLES.items()},
    "track": ("chainage", "slope_angle"),
}
TOP_LEVEL = ("case", "params", "initial", "law", "run", "track", "wires", "gearbox")
name_like = st.from_regex(r"\A[a-z][a-z0-9_]{0,14}\Z")


BAD_LAW_FAMILIES = [
    "kind",
    "on",
    "parameter_type",
    "parameter_range",
    "unknown_key",
    "coefficients",
    "fourier_sum",
    "base",
    "shaper",
    "tolerance",
    "span",
    "span_and_explicit",
    "vary_without_span",
    "missing_explicit",
    "negative_explicit",
    "direction",
]


@st.composite
def bad_law_table(draw, what=None):
    """(a [law] table with exactly one thing wrong, a word the message must hold)."""
    what = what or draw(st.sampled_from(BAD_LAW_FAMILIES))
    if what == "kind":
        kind = draw(
            st.one_of(
                a_string.filter(lambda s: s not in df.LAW_KINDS),
                a_number,
                a_bool,
                an_array,
            )
        )
        return {"kind": kind}, "kind"
    if what == "on":
        on = draw(
            st.one_of(
                a_string.filter(lambda s: s not in ("capstan", "car1", "car2")),
                a_number,
                a_table,
            )
        )
        return {**draw(plain_law_table()), "on": on}, "on"
    if what in ("parameter_type", "parameter_range", "unknown_key"):
        kind = draw(
            st.sampled_from(sorted(k for k in df.LAW_KINDS if k != "input_shaped"))
        )
        table = {"kind": kind}
        fields = df.LAW_KINDS[kind][1]
        if what == "unknown_key":
            key = draw(name_like.filter(lambda s: s not in (*fields, "kind", "on")))
            table[key] = draw(a_number)
            return table, key
        key = draw(st.sampled_from(sorted(k for k in fields if k != "coefficients")))
        bad = (
            NOT_A_NUMBER
            if what == "parameter_type"
            else st.one_of(st.floats(-1e3, 0.0), NONFINITE)
        )
        table[key] = draw(bad)
        return table, key
    if what == "coefficients":
        kind = draw(st.sampled_from(["free_form", "free_form_stop", "fourier"]))
        bad = [
            NOT_AN_ARRAY,
            st.lists(
                st.lists(coefficient, min_size=1, max_size=3), min_size=1, max_size=2
            ).filter(lambda v: kind != "fourier" or any(len(p) != 2 for p in v)),
            st.just([1.0, math.nan] if kind != "fourier" else [[1.0, math.inf]]),
        ]
        return {"kind": kind, "coefficients": draw(st.one_of(*bad))}, "coefficients"
    if what == "fourier_sum":
        pairs = draw(
            st.lists(
                st.tuples(st.floats(-5.0, 0.0), coefficient), min_size=1, max_size=3
            )
        )
        return {"kind": "fourier", "coefficients": [list(p) for p in pairs]}, "cosine"
    shaped = {"kind": "input_shaped", "span": 2}
    if what == "base":
        bad = draw(st.one_of(NOT_A_TABLE, st.just("with_on"), bad_law_table()))
        if bad == "with_on":
            return {**shaped, "base": {**draw(plain_law_table()), "on": "car1"}}, "base"
        if isinstance(bad, tuple):
            inner, _ = bad
            if (
                not isinstance(inner.get("kind"), str)
                or inner.get("kind") == "input_shaped"
            ):
                inner = {"kind": "cycloidal", "duration": -1.0}
            inner.pop("on", None)
            return {**shaped, "base": inner}, "law.base"
        return {**shaped, "base": bad}, "base"
    if what == "shaper":
        shaper = draw(
            st.one_of(a_string.filter(lambda s: s not in ("ZV", "ZVD", "EI")), a_number)
        )
        return {**shaped, "shaper": shaper}, "shaper"
    if what == "tolerance":
        tol = draw(
            st.one_of(
                st.floats(1.0, 10.0), st.floats(-10.0, -1e-9), NONFINITE, NOT_A_NUMBER
            )
        )
        return {**shaped, "tolerance": tol}, "tolerance"
    if what == "span":
        span = draw(
            st.one_of(
                st.integers(-5, 5).filter(lambda s: s not in (1, 2)),
                st.just(1.5),
                a_bool,
                a_string,
            )
        )
        return {**shaped, "span": span}, "span"
    explicit = {"stiffness_length": 7.6e7, "length": 1283.0, "mass": 22500.0}
    if what == "span_and_explicit":
        key = draw(st.sampled_from(sorted(explicit)))
        return {**shaped, key: explicit[key]}, "span"
    if what == "vary_without_span":
        return {"kind": "input_shaped", **explicit, "vary": draw(a_bool)}, "vary"
    if what == "missing_explicit":
        key = draw(st.sampled_from(sorted(explicit)))
        return {
            "kind": "input_shaped",
            **{k: v for k, v in explicit.items() if k != key},
        }, key
    if what == "negative_explicit":
        key = draw(st.sampled_from([*explicit, "mass_per_length", "damping"]))
        return {
            "kind": "input_shaped",
            **explicit,
            key: draw(st.floats(-1e3, -1e-6)),
        }, key
    direction = draw(
        st.one_of(st.sampled_from([0.5, 2, -2, -0.5]), NONFINITE, NOT_A_NUMBER)
    )
    return {"kind": "input_shaped", **explicit, "direction": direction}, "direction"


@st.composite
def invalid_doc(draw, what, table=None, law_family=None):
    """(a valid document with exactly one thing of kind ``what`` made invalid, in
    ``table`` where that applies; a word the message must hold)."""
    doc = copy.deepcopy(draw(valid_doc()))
    if what in ("wrong_type", "out_of_range"):
        schema = WRONG_TYPE if what == "wrong_type" else OUT_OF_RANGE
        table, key = draw(st.sampled_from(sorted(k for k in schema if k[0] == table)))
        doc.setdefault(table, {})[key] = draw(
            (WRONG_TYPE if what == "wrong_type" else OUT_OF_RANGE)[(table, key)]
        )
        if table == "track":
            other = "slope_angle" if key == "chainage" else "chainage"
            doc[table].setdefault(other, [0.0])
        return doc, key
    if what == "law":
        doc["law"], word = draw(bad_law_table(law_family))
        return doc, word
    if what == "unknown_key":
        key = draw(name_like.filter(lambda s: s not in ALLOWED_KEYS[table]))
        doc.setdefault(table, {})[key] = draw(a_number)
        return doc, key
    if what == "unknown_top":
        key = draw(name_like.filter(lambda s: s not in TOP_LEVEL))
        doc[key] = draw(st.one_of(a_number, a_table))
        return doc, key
    if what == "not_a_table":
        name = draw(st.sampled_from(TOP_LEVEL[1:]))
        value = draw(
            NOT_A_TABLE
            if name != "law"
            else st.one_of(NOT_A_TABLE, st.sampled_from(sorted(df.LAW_KINDS)))
        )
        doc[name] = value
        return doc, name
    if what == "case":
        doc["case"] = draw(
            st.one_of(
                a_string.filter(lambda s: s.strip().upper() not in ("A", "B", "C")),
                a_number,
                a_bool,
                an_array,
            )
        )
        return doc, "case"
    # track: a profile that is not one
    bad = draw(st.sampled_from(["decreasing", "lengths", "missing", "slope"]))
    if bad == "decreasing":
        n = draw(st.integers(2, 5))
        chainage = draw(st.lists(st.floats(0.0, 1e3), min_size=n, max_size=n))
        assume(np.any(np.diff(chainage) <= 0))
        doc["track"] = {"chainage": chainage, "slope_angle": [0.1] * n}
        return doc, "chainage"
    if bad == "lengths":
        n, m = draw(
            st.tuples(st.integers(1, 4), st.integers(1, 4)).filter(
                lambda p: p[0] != p[1]
            )
        )
        doc["track"] = {
            "chainage": [float(i) for i in range(n)],
            "slope_angle": [0.1] * m,
        }
        return doc, "slope_angle"
    if bad == "missing":
        key = draw(st.sampled_from(["chainage", "slope_angle"]))
        doc["track"] = {key: [0.0, 1.0]}
        return doc, "chainage" if key == "slope_angle" else "slope_angle"
    doc["track"] = {
        "chainage": [0.0, 10.0],
        "slope_angle": [0.1, draw(st.floats(1.5708, 10.0))],
    }
    return doc, "slope_angle"


INVALID_FAMILIES = [
    *(("wrong_type", t, None) for t in sorted({t for t, _ in WRONG_TYPE})),
    *(("out_of_range", t, None) for t in sorted({t for t, _ in OUT_OF_RANGE})),
    *(("unknown_key", t, None) for t in sorted(ALLOWED_KEYS)),
    ("unknown_top", None, None),
    ("not_a_table", None, None),
    ("case", None, None),
    ("track", None, None),
    *(("law", None, f) for f in BAD_LAW_FAMILIES),
]


@pytest.mark.parametrize(
    "what,table,law_family",
    INVALID_FAMILIES,
    ids=["-".join(x for x in f if x) for f in INVALID_FAMILIES],
)
def test_any_invalid_scenario_is_refused_naming_the_field(
    workdir, what, table, law_family
):
    @settings(PARSER, max_examples=12)
    @given(case=invalid_doc(what, table, law_family))
    def check(case):
        _refused_naming(workdir, case)

    check()


def _refused_naming(workdir, case):
    doc, word = case
    text = to_toml(doc)
    with pytest.raises(df.DifffunInputError) as info:
        _load(workdir, text)
    message = str(info.value)
    assert word in message, (word, message, text)
    assert "\n" not in message  # the usual one-line error


@settings(PARSER, max_examples=60)
@given(
    doc=valid_doc(),
    edits=st.lists(
        st.tuples(
            st.floats(0.0, 1.0, exclude_max=True),
            st.sampled_from(["del", "dup", "ins"]),
            st.sampled_from(list("[]{}=,.\"'#\n -+e0x") + ["\x00", "\xff", "é"]),
        ),
        min_size=1,
        max_size=3,
    ),
)
def test_mangled_scenario_text_loads_or_is_refused_cleanly(workdir, doc, edits):
    """Characters deleted, repeated or inserted anywhere: a Scenario or a
    DifffunInputError, never another exception (a traceback)."""
    text = to_toml(doc)
    for where, op, char in edits:
        i = int(where * len(text))
        text = {
            "del": text[:i] + text[i + 1 :],
            "dup": text[:i] + text[i : i + 1] + text[i:],
            "ins": text[:i] + char + text[i:],
        }[op]
    try:
        assert isinstance(_load(workdir, text), df.Scenario)
    except df.DifffunInputError:
        pass


@settings(PARSER, max_examples=30)
@given(data=st.binary(max_size=64))
def test_binary_garbage_is_refused_cleanly(workdir, data):
    try:
        assert isinstance(_load(workdir, data), df.Scenario)
    except df.DifffunInputError:
        pass


@pytest.mark.parametrize(
    "text",
    [
        "[params]\ncar_mass = 1" + "0" * 400 + "\n",
        "[initial]\nspeed = -1" + "0" * 400 + "\n",
        '[law]\nkind = "free_form"\ncoefficients = [1' + "0" * 400 + "]\n",
    ],
    ids=["params", "initial_speed", "law_coefficients"],
)
def test_huge_integer_is_refused_cleanly(workdir, text):
    with pytest.raises(df.DifffunInputError):
        _load(workdir, text)


# ======================================================================================
# 2. CSV logs
# ======================================================================================

CHANNELS = tuple(c for c in df.COLUMNS if c != "t")


@st.composite
def valid_log(draw, max_rows=30, max_channels=5):
    n = draw(st.integers(10, max_rows))
    start = draw(st.floats(-1e4, 1e4))
    steps = draw(hnp.arrays(np.float64, n - 1, elements=st.floats(1e-4, 10.0)))
    t = start + np.concatenate([[0.0], np.cumsum(steps)])
    names = draw(
        st.lists(
            st.sampled_from(CHANNELS), min_size=1, max_size=max_channels, unique=True
        )
    )
    values = st.one_of(
        st.floats(-1e6, 1e6),
        st.floats(-1e-3, 1e-3),
        st.integers(-(10**6), 10**6).map(float),
    )
    data = draw(hnp.arrays(np.float64, (len(names), n), elements=values))
    return t, dict(zip(names, data, strict=True))


@settings(PARSER, max_examples=40)
@given(case=valid_log())
def test_any_valid_log_round_trips_through_csv(workdir, case):
    t, channels = case
    log = df.Log(t, channels, name="x")
    assert log.t[0] == 0.0
    np.testing.assert_array_equal(log.t, t - t[0])
    assert set(log.names) == set(channels)
    assert list(log.names) == [c for c in CHANNELS if c in channels]  # model.md order
    path = workdir / "x.csv"
    log.to_csv(path)
    back = df.read_log(path)
    assert back.name == "x" and back.names == log.names
    np.testing.assert_array_equal(back.t, log.t)  # exact: to_csv round-trips
    for c in log.names:
        np.testing.assert_array_equal(back[c], log[c], err_msg=c)


def _layout(draw, header, rows, *, quote=False):
    """CSV text of header + rows, with comments, blank lines, spaces and line ends
    drawn at random; returns (text, file line number of each data row)."""
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    filler = st.sampled_from(["", "# comment", "   ", ",,"])
    extra = dict(
        draw(st.lists(st.tuples(st.integers(0, len(rows)), filler), max_size=4))
    )
    pad = draw(st.booleans())
    lines, line_of = [], []
    if draw(st.booleans()):
        lines.append("# a logger's comment, t, 1, 2")
    lines.append(",".join(f" {h} " if pad else h for h in header))
    for i, row in enumerate(rows):
        if i in extra:
            lines.append(extra[i])
        cells = [f'"{c}"' if quote else c for c in row]
        lines.append(",".join(cells))
        line_of.append(len(lines))
    if len(rows) in extra:
        lines.append(extra[len(rows)])
    return eol.join(lines) + (eol if draw(st.booleans()) else ""), line_of


@settings(PARSER, max_examples=30)
@given(case=valid_log(), data=st.data())
def test_any_layout_of_a_valid_log_reads_the_same(workdir, case, data):
    """Columns in any order, any float formatting, comments, blank lines, CRLF, quoted
    cells (the row reader) or not (the vectorised reader): the same arrays."""
    t, channels = case
    header = ["t", *channels]
    order = data.draw(st.permutations(range(len(header))))
    fmt = data.draw(st.sampled_from(["{!r}", "{:.17g}", "{:.6e}", "{:.12g}"]))
    columns = [t, *channels.values()]
    rows = [[fmt.format(float(columns[j][i])) for j in order] for i in range(len(t))]
    expected = [np.array([float(x) for x in col]) for col in zip(*rows, strict=True)]
    assume(np.all(np.diff(expected[order.index(0)]) > 0))  # '%.6e' may merge times
    ref = None
    for quote in (False, True):
        text, _ = _layout(data.draw, [header[j] for j in order], rows, quote=quote)
        path = workdir / "layout.csv"
        path.write_bytes(text.encode())
        log = df.read_log(path)
        t_read = expected[order.index(0)]
        np.testing.assert_array_equal(log.t, t_read - t_read[0])
        for k, j in enumerate(order):
            if j:
                np.testing.assert_array_equal(log[header[j]], expected[k])
        if ref is None:
            ref = log
        else:  # both readers agree
            np.testing.assert_array_equal(log.t, ref.t)
            assert log.names == ref.names


NOT_NUMBERS = st.one_of(
    st.from_regex(r"\A[a-zA-Z][a-zA-Z_]{0,6}\Z").filter(
        lambda s: s.lower() not in ("nan", "inf", "infinity")
    ),
    st.sampled_from(["1.2.3", "0x10", "--1", "1e", "3 4", "+-2", "1d3"]),
)


@st.composite
def corrupt_log(draw, what):
    """(CSV text, regex the message must match) for a valid log with one corruption."""
    t, channels = draw(valid_log(max_rows=15, max_channels=3))
    header = ["t", *channels]
    columns = [t, *channels.values()]
    n = len(t)
    rows = [[repr(float(columns[j][i])) for j in range(len(header))] for i in range(n)]
    r = draw(st.integers(0, n - 1))
    c = draw(st.integers(0, len(header) - 1))
    col = re.escape(repr(header[c]))
    if what == "empty_file":
        text = draw(
            st.sampled_from(["", "\n", "\n\n  \n", "# only a comment\n", "\r\n"])
        )
        return text, r"empty"
    if what == "unknown_column":
        name = draw(name_like.filter(lambda s: s not in df.COLUMNS))
        header = [*header[:c], name, *header[c + 1 :]]
        text, _ = _layout(draw, header, rows)
        return text, rf"unknown column {re.escape(repr(name))}"
    if what == "duplicate_column":
        dup = header[draw(st.integers(1, len(header) - 1))] if len(header) > 1 else "t"
        header = [*header, dup]
        rows = [[*row, row[0]] for row in rows]
        text, _ = _layout(draw, header, rows)
        return text, rf"column {re.escape(repr(dup))} appears twice"
    if what == "no_t":
        text, _ = _layout(draw, header[1:], [row[1:] for row in rows])
        return text, r"no 't' column"
    if what == "not_a_number":
        rows[r][c] = draw(NOT_NUMBERS)
    elif what == "empty_cell":
        rows[r][c] = draw(st.sampled_from(["", " "]))
    elif what == "missing_cell":
        del rows[r][c]
    elif what == "extra_cell":
        rows[r].insert(c, repr(draw(st.floats(-10, 10))))
    elif what == "nonfinite":
        rows[r][c] = draw(st.sampled_from(["nan", "NaN", "inf", "-inf", "Infinity"]))
    elif what == "time_not_increasing":
        r = max(r, 1)
        rows[r][0] = repr(float(t[r - 1]) - draw(st.floats(0.0, 1e3)))
    elif what == "header_repeated":  # two logs concatenated
        rows.insert(r, list(header))
    text, line_of = _layout(draw, header, rows)
    row = rf"row {r + 1} \(line {line_of[r]}\)"
    cols = f"the header has {len(header)} columns"
    return text, {
        "not_a_number": rf"column {col} at {row} is not a number",
        "empty_cell": rf"column {col} at {row} is not a number",
        "missing_cell": rf"{row} has {len(header) - 1} values; {cols}",
        "extra_cell": rf"{row} has {len(header) + 1} values; {cols}",
        "nonfinite": rf"column {col} is NaN or inf at {row}",
        "time_not_increasing": rf"time is not strictly increasing at {row}",
        "header_repeated": rf"column 't' at {row} is not a number: 't'",
    }[what]


CORRUPTIONS = [
    "not_a_number",
    "missing_cell",
    "empty_cell",
    "extra_cell",
    "unknown_column",
    "time_not_increasing",
    "nonfinite",
    "empty_file",
    "duplicate_column",
    "header_repeated",
    "no_t",
]


@pytest.mark.parametrize("what", CORRUPTIONS)
def test_any_corrupt_log_is_refused_naming_row_and_column(workdir, what):
    @settings(PARSER, max_examples=10)
    @given(case=corrupt_log(what))
    def check(case):
        _refused_with(workdir, case)

    check()


def _refused_with(workdir, case):
    text, pattern = case
    path = workdir / "bad.csv"
    path.write_bytes(text.encode())
    with pytest.raises(df.DifffunInputError, match=pattern):
        df.read_log(path)


def test_to_csv_keeps_every_valid_log_readable(workdir):
    """Log.to_csv writes every value so that it reads back to the same float64: a log
    whose sample times differ only beyond the 12th digit (t = 1000 + 1e-10 s after
    1000 s) stays valid (with 12 digits it was written as a file read_log refused)."""
    t = np.r_[0.0, 1000.0, 1000.0 + 1e-10, 1000.0 + np.arange(1.0, 9.0)]
    x = np.linspace(0.0, 1.0, t.size) / 3.0
    log = df.Log(t, {"car1_position": x})
    log.to_csv(workdir / "fine.csv")
    back = df.read_log(workdir / "fine.csv")
    assert np.all(np.diff(back.t) > 0)
    np.testing.assert_array_equal(back.t, t)
    np.testing.assert_array_equal(back.channels["car1_position"], x)


# ======================================================================================
# 3. Motion laws
# ======================================================================================


@jax.jit
def _timing(law, v0):
    return law.end_time(v0), law.breakpoints(v0), law.travel(v0)


@jax.jit
def _evaluate_fixed(law, t, v0):
    def k(tt):
        return law.kinematics(tt, v0)

    return jax.jvp(k, (t,), (jnp.ones_like(t),))


_N_T = 24  # every evaluation uses this many times: one compilation per law structure


def _evaluate(law, t, v0):
    """Kinematics at t and their forward-mode derivatives in t (elementwise)."""
    t = np.asarray(t, dtype=float).ravel()
    assert t.size <= _N_T
    padded = np.concatenate([t, np.full(_N_T - t.size, t[0] if t.size else 0.0)])
    k, dk = _evaluate_fixed(law, jnp.asarray(padded), v0)
    cut = lambda kin: df.Kinematics(*(np.asarray(x)[: t.size] for x in kin))  # noqa: E731
    return cut(k), cut(dk)


speed0 = st.floats(0.05, 10.0).flatmap(lambda v: st.sampled_from([v, -v]))


def _plain_laws():
    duration = st.floats(0.5, 60.0)
    return {
        "ConstantDeceleration": st.builds(
            df.ConstantDeceleration, st.floats(0.02, 3.0)
        ),
        "Cycloidal": st.builds(df.Cycloidal, duration),
        "Polynomial345": st.builds(df.Polynomial345, duration),
        "Polynomial4567": st.builds(df.Polynomial4567, duration),
        "SCurve": st.builds(df.SCurve, st.floats(0.02, 3.0), st.floats(0.005, 5.0)),
        # Coefficient counts fixed per example family: one compilation each.
        "FreeFormDeceleration": st.builds(
            df.FreeFormDeceleration,
            st.sampled_from([1, 5]).flatmap(
                lambda n: st.lists(coefficient, min_size=n, max_size=n)
            ),
            duration,
        ),
        "FreeFormStop": st.builds(
            df.FreeFormStop,
            st.lists(coefficient, min_size=4, max_size=4),
            st.floats(0.5, 200.0),
        ),
        "FourierDeceleration": st.builds(
            df.FourierDeceleration,
            st.lists(
                st.tuples(st.floats(0.05, 5.0), st.floats(-2.0, 2.0)),
                min_size=3,
                max_size=3,
            ).map(lambda p: [list(x) for x in p]),
            duration,
        ),
    }


PLAIN_LAWS = _plain_laws()


@st.composite
def input_shaped(draw):
    # One base law per shaper: three compilations, every shaper and two kinds of base
    # (acceleration steps at the ends, and smooth ends).
    base_kind, shaper = draw(
        st.sampled_from(
            [
                ("ConstantDeceleration", "ZV"),
                ("Polynomial345", "ZVD"),
                ("ConstantDeceleration", "EI"),
            ]
        )
    )
    # Stops of at most 500 m (10 m/s at >= 0.1 m/s^2, or 60 s at 10 m/s / 2), so a span
    # longer than 600 m stays > 0 m long whichever way it changes.
    base = draw(
        st.builds(df.ConstantDeceleration, st.floats(0.1, 3.0))
        if base_kind == "ConstantDeceleration"
        else PLAIN_LAWS[base_kind]
    )
    length = draw(st.floats(30.0, 1500.0))
    return df.InputShaped(
        base,
        shaper,
        stiffness_length=draw(st.floats(1e7, 1e8)),
        length=length,
        mass=draw(st.floats(5e3, 3e4)),
        mass_per_length=draw(st.floats(0.0, 5.0)),
        damping=draw(st.floats(0.0, 5e3)),  # damping ratio < 0.45: underdamped
        direction=draw(st.sampled_from([-1.0, 0.0, 1.0] if length > 600 else [0.0])),
        tolerance=draw(st.floats(0.0, 0.3)),
    )


LAW_STRATEGIES = {**PLAIN_LAWS, "InputShaped": input_shaped()}


def test_every_public_law_is_covered():
    public = {
        n
        for n in dir(df)
        if isinstance(getattr(df, n), type)
        and issubclass(getattr(df, n), df.AbstractMotionLaw)
        and getattr(df, n) is not df.AbstractMotionLaw
    }
    # SmoothingSplineLaw is a log's input (tested with identify), not a stop.
    assert public - {"SmoothingSplineLaw"} == {*LAW_STRATEGIES, "TabulatedLaw"}


def _fractions(min_size=12):
    return st.lists(
        st.floats(0.0, 1.0, exclude_min=True, exclude_max=True, allow_subnormal=False),
        min_size=min_size,
        max_size=min_size,
    )


def _away_from(t, breaks, scale):
    """t with the points within 1e-9·scale of a breakpoint moved 1e-6·scale later."""
    t = np.array(t, dtype=float)
    breaks = np.asarray(breaks, dtype=float).ravel()
    if breaks.size == 0:
        return t
    near = np.min(np.abs(t[:, None] - breaks[None, :]), axis=1) <= 1e-9 * scale
    t[near] += 1e-6 * scale
    return t


def _check_derivatives(law, t, v0, end):
    """Each field is the t-derivative of the one before (forward-mode autodiff), to
    1e-7 of the field's largest value over the stop (a grid of 8 points sets it)."""
    grid = np.linspace(0.0, end, 10)[1:-1]
    t = np.asarray(t, dtype=float)
    k, dk = _evaluate(law, np.concatenate([t, grid]), v0)
    for name, higher, slope in (
        ("speed", k.speed, dk.position),
        ("acceleration", k.acceleration, dk.speed),
        ("jerk", k.jerk, dk.acceleration),
    ):
        scale = max(np.max(np.abs(higher)), np.max(np.abs(slope)), 1e-300)
        np.testing.assert_allclose(
            slope[: t.size],
            higher[: t.size],
            rtol=1e-7,
            atol=1e-7 * scale,
            err_msg=name,
        )
    return df.Kinematics(*(x[: t.size] for x in k))


def _check_stops(law, v0, end, extra):
    """At rest at the end time and after: v = a = j = 0 exactly, x constant, and the
    motion just before the end joins it continuously."""
    after = np.concatenate([[end], end + np.asarray(extra)])
    k, dk = _evaluate(law, after, v0)
    for name in ("speed", "acceleration", "jerk"):
        np.testing.assert_array_equal(np.asarray(getattr(k, name)), 0.0, err_msg=name)
    np.testing.assert_array_equal(np.asarray(k.position), float(k.position[0]))
    np.testing.assert_array_equal(np.asarray(dk.position), 0.0)
    delta = 1e-7 * end
    before, _ = _evaluate(law, [end - delta], v0)
    assert abs(float(before.speed[0])) <= 1e-5 * abs(v0)
    assert abs(float(before.position[0]) - float(k.position[0])) <= 2 * abs(v0) * delta
    return float(k.position[0])


def _assert_odd(law_plus, law_minus, t, v0):
    """law_minus at -v0 is the negative of law_plus at v0 (every field)."""
    kp, _ = _evaluate(law_plus, t, v0)
    km, _ = _evaluate(law_minus, t, -v0)
    for name in ("position", "speed", "acceleration", "jerk"):
        a, b = np.asarray(getattr(kp, name)), np.asarray(getattr(km, name))
        scale = max(np.max(np.abs(a)), 1e-300)
        np.testing.assert_allclose(b, -a, rtol=1e-12, atol=1e-12 * scale, err_msg=name)


def _documented_end_and_travel(law, v0):
    """(end time s, travel m) that the law's docstring gives, or None where it gives
    none in closed form."""
    V, s = abs(v0), math.copysign(1.0, v0)
    if isinstance(law, df.ConstantDeceleration):
        d = float(law.deceleration)
        return V / d, s * V * V / (2 * d)
    if isinstance(law, df.Cycloidal | df.Polynomial345 | df.Polynomial4567):
        T = float(law.duration)
        return T, v0 * T / 2
    if isinstance(law, df.SCurve):
        A, J = float(law.max_deceleration), float(law.max_jerk)
        T = V / A + A / J if V >= A * A / J else 2 * math.sqrt(V / J)
        return T, s * V * T / 2
    if isinstance(law, df.FourierDeceleration):
        T = float(law.duration)
        c = np.asarray(law.coefficients)
        w = 2 * np.pi * np.arange(1, c.shape[0] + 1)
        return T, v0 * T * (0.5 - np.sum(c[:, 1] / w) / np.sum(c[:, 0]))
    if isinstance(law, df.FreeFormStop):
        return None, s * float(law.distance)
    if isinstance(law, df.FreeFormDeceleration):
        return float(law.duration), None
    return None, None


@pytest.mark.parametrize("kind", sorted(LAW_STRATEGIES))
def test_law_properties(kind):
    @LAWS
    @given(
        law=LAW_STRATEGIES[kind],
        v0=speed0,
        u=_fractions(),
        extra=st.lists(st.floats(0.0, 100.0), min_size=3, max_size=3),
    )
    def check(law, v0, u, extra):
        end, breaks, law_travel = (np.asarray(x) for x in _timing(law, v0))
        end = float(end)
        assert np.isfinite(end) and end > 0
        assert np.all(np.diff(np.asarray(breaks)) >= 0)
        assert float(np.max(breaks)) <= end * (1 + 1e-12)
        doc_end, doc_travel = _documented_end_and_travel(law, v0)
        if doc_end is not None:
            np.testing.assert_allclose(end, doc_end, rtol=1e-12)
        # stops exactly at its end time, and the travel is the documented one
        travel = _check_stops(law, v0, end, extra)
        np.testing.assert_allclose(float(law_travel), travel, rtol=1e-14)
        if doc_travel is not None:
            np.testing.assert_allclose(travel, doc_travel, rtol=1e-9)
        # the stop goes forward in v0's direction: travel has v0's sign, speed never
        # reverses (every law here is documented to fall from v0 to 0)
        if not isinstance(law, df.FourierDeceleration):
            assert travel * v0 > 0
        # consistent by differentiation, away from the breakpoints (and before t = 0)
        t = _away_from(np.asarray(u) * end, breaks, end)
        k = _check_derivatives(
            law, np.concatenate([t, -np.asarray(u[:2]) * end]), v0, end
        )
        if not isinstance(law, df.FourierDeceleration):
            assert np.all(np.asarray(k.speed) * v0 >= -1e-12 * v0 * v0)
        # odd in v0 (InputShaped with a varying span: mirrored, opposite direction)
        tt = np.concatenate([np.asarray(u) * end, [end], end + np.asarray(extra)])
        if isinstance(law, df.InputShaped):
            mirrored = df.InputShaped(
                law.base,
                law.shaper,
                stiffness_length=law.stiffness_length,
                length=law.length,
                mass=law.mass,
                mass_per_length=law.mass_per_length,
                damping=law.damping,
                direction=-law.direction,
                tolerance=law.tolerance,
            )
            _assert_odd(law, mirrored, tt, v0)
        else:
            _assert_odd(law, law, tt, v0)

    check()


@pytest.mark.parametrize("kind", sorted(LAW_STRATEGIES))
def test_law_at_rest_from_zero_speed(kind):
    """v0 = 0: nothing to stop; the law stays at rest (finite zeros, no NaN)."""
    law = _FIXED_LAWS[kind]
    t = [0.0, 0.3, 1.0, 7.0, 100.0]
    k, dk = _evaluate(law, t, 0.0)
    for name in Kinematics_fields:
        np.testing.assert_array_equal(np.asarray(getattr(k, name)), 0.0, err_msg=name)
        np.testing.assert_array_equal(np.asarray(getattr(dk, name)), 0.0, err_msg=name)


Kinematics_fields = df.Kinematics._fields
_FIXED_LAWS = {
    "ConstantDeceleration": df.ConstantDeceleration(0.25),
    "Cycloidal": df.Cycloidal(12.0),
    "Polynomial345": df.Polynomial345(12.0),
    "Polynomial4567": df.Polynomial4567(12.0),
    "SCurve": df.SCurve(0.25, 0.1),
    "FreeFormDeceleration": df.FreeFormDeceleration(jnp.zeros(5), 12.0),
    "FreeFormStop": df.FreeFormStop(jnp.zeros(4), 18.0),
    "FourierDeceleration": df.FourierDeceleration(
        [[1.0, 0.0], [0.2, -0.1], [0.1, 0.1]], 12.0
    ),
    "InputShaped": df.InputShaped(
        df.ConstantDeceleration(0.25),
        "ZVD",
        stiffness_length=7.6e7,
        length=1283.0,
        mass=22500.0,
        mass_per_length=3.0,
        damping=12500.0,
        direction=-1.0,
    ),
}


# --- TabulatedLaw: a law from samples (v0 is ignored: the table has its own) -------


@st.composite
def table_samples(draw):
    """(t, position, speed) ending at rest, optionally with one speed jump."""
    n = 10
    steps = draw(st.lists(st.floats(0.01, 5.0), min_size=n - 1, max_size=n - 1))
    t = np.concatenate([[0.0], np.cumsum(steps)])
    position = np.array(draw(st.lists(st.floats(-50.0, 50.0), min_size=n, max_size=n)))
    speed = np.array(draw(st.lists(st.floats(-5.0, 5.0), min_size=n, max_size=n)))
    speed[-1] = 0.0
    if draw(st.booleans()):  # a repeated time: the left and right limits of a jump
        j = draw(st.integers(1, n - 2))
        t = np.insert(t, j, t[j])
        position = np.insert(position, j, position[j])
        speed = np.insert(speed, j, draw(st.floats(-5.0, 5.0)))
    return t, position, speed


@LAWS
@given(
    case=table_samples(),
    v0=speed0,
    u=_fractions(),
    extra=st.lists(st.floats(0.0, 100.0), min_size=3, max_size=3),
)
def test_tabulated_law_properties(case, v0, u, extra):
    ts, xs, vs = case
    law = df.TabulatedLaw(ts, xs, vs)
    end, breaks, _ = (np.asarray(x) for x in _timing(law, v0))
    assert float(end) == ts[-1]
    np.testing.assert_array_equal(breaks, ts[1:][np.diff(ts) == 0])
    # interpolates the samples (at a repeated time: the right limit, the later sample)
    k, _ = _evaluate(law, ts, v0)
    last = {t: i for i, t in enumerate(ts)}
    idx = np.array([last[t] for t in ts])
    np.testing.assert_allclose(np.asarray(k.position), xs[idx], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(k.speed), vs[idx], rtol=1e-12, atol=1e-12)
    # ends at rest at its last sample and stays there
    after = np.concatenate([[ts[-1]], ts[-1] + np.asarray(extra)])
    ka, _ = _evaluate(law, after, v0)
    np.testing.assert_array_equal(np.asarray(ka.speed), 0.0)
    np.testing.assert_array_equal(np.asarray(ka.acceleration), 0.0)
    np.testing.assert_array_equal(np.asarray(ka.position), xs[-1])
    # derivatives consistent inside every interval (the acceleration steps at each
    # sample: a cubic Hermite table is C1, so stay away from all sample times)
    t = _away_from(np.asarray(u) * ts[-1], ts, ts[-1])
    _check_derivatives(law, t, v0, ts[-1])
    # v0 is ignored for t >= 0 (documented)
    tt = np.concatenate([np.asarray(u) * ts[-1], after])
    kp, _ = _evaluate(law, tt, v0)
    km, _ = _evaluate(law, tt, -v0)
    for name in Kinematics_fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(kp, name)), np.asarray(getattr(km, name))
        )
