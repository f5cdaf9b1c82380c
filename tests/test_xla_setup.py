"""``import difffun`` sets XLA:CPU's small-loop threshold (difffun/_xla_setup.py), only
when it can take effect, and says what it did. Each case runs in a fresh interpreter:
XLA reads ``XLA_FLAGS`` once per process."""

import json
import os
import subprocess
import sys

import pytest

import difffun as df

_PROBE = r"""
import json, os, sys, warnings
warnings.simplefilter("always")
if sys.argv[1] == "start_jax_first":
    import jax.numpy as jnp
    (jnp.zeros(2) + 1).block_until_ready()
with warnings.catch_warnings(record=True) as caught:
    import difffun as df
import jax, jax.numpy as jnp

def loop(n):  # 8 kB of state: above XLA's default threshold (1 kB), below difffun's
    return jax.lax.fori_loop(0, n, lambda i, x: x * 0.5 + 1.0, jnp.zeros(1000))

hlo = jax.jit(loop).lower(3).compile().as_text()
x2 = None
if len(sys.argv) > 2:  # also a run: car 2's final position, 24 s at rtol 1e-8
    p, v0 = df.paper_case("A")
    sol = df.simulate(p, v0, df.Cycloidal(12.0), dt_save=24.0)
    x2 = float(sol.car2_position[-1])
print(json.dumps({"setup": df.xla_setup().as_dict(),
                  "hoisted": "xla_cpu_small_call" in hlo,
                  "env": os.environ.get("XLA_FLAGS", ""), "x2": x2,
                  "warnings": [str(w.message) for w in caught]}))
"""


def _probe(mode="plain", run=False, **env):
    full = {k: v for k, v in os.environ.items()
            if k not in ("XLA_FLAGS", "DIFFFUN_XLA_SETUP")}
    full.update(env)
    full["JAX_PLATFORMS"] = "cpu"
    argv = [sys.executable, "-c", _PROBE, mode, *(["run"] if run else [])]
    out = subprocess.run(argv, env=full,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_applied_at_import_and_reaches_the_compiler():
    r = _probe()
    assert r["setup"]["status"] == "applied"
    assert r["setup"]["small_loop_bytes"] == df._xla_setup.SMALL_LOOP_BYTES
    assert "xla_cpu_small_while_loop_byte_threshold=100000" in r["setup"]["xla_flags"]
    assert r["hoisted"]  # XLA compiled the loop as one function
    assert r["warnings"] == []


def test_opt_out_leaves_xla_alone():
    r = _probe(DIFFFUN_XLA_SETUP="0")
    assert r["setup"]["status"] == "opted_out"
    assert r["setup"]["xla_flags"] == ""
    assert not r["hoisted"]
    assert r["warnings"] == []


def test_an_unrecognised_opt_out_value_warns_and_counts_as_unset():
    r = _probe(DIFFFUN_XLA_SETUP="fasle")
    assert r["setup"]["status"] == "applied" and r["hoisted"]
    (msg,) = r["warnings"]
    assert "DIFFFUN_XLA_SETUP='fasle' is not recognised" in msg and "opts out" in msg
    r = _probe(DIFFFUN_XLA_SETUP=" Yes ")
    assert r["setup"]["status"] == "applied" and r["warnings"] == []


def test_the_users_own_backend_options_are_kept():
    mine = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1"
    r = _probe(XLA_FLAGS=mine)
    assert r["setup"]["status"] == "user"
    assert r["setup"]["xla_flags"] == mine
    assert not r["hoisted"]  # the user's threshold (1 byte) rules


def test_other_xla_flags_are_kept_beside_it():
    mine = "--xla_force_host_platform_device_count=2"
    r = _probe(XLA_FLAGS=mine)
    assert r["setup"]["status"] == "applied"
    assert r["setup"]["xla_flags"].startswith(mine + " ")
    assert r["hoisted"]


def test_too_late_is_reported_and_warned_not_silently_ignored():
    r = _probe("start_jax_first")
    assert r["setup"]["status"] == "too_late"
    assert r["setup"]["small_loop_bytes"] is None
    assert not r["hoisted"]
    (msg,) = r["warnings"]
    assert "before `import difffun`" in msg and "DIFFFUN_XLA_SETUP=0" in msg


def test_this_test_process_has_it():
    # conftest imports difffun before any JAX computation, so the suite runs with the
    # setting every user gets, unless the run opted out
    want = ("opted_out",) if df._xla_setup._opted_out() else ("applied", "user")
    assert df.xla_setup().status in want


def test_a_child_process_inherits_it_and_says_so():
    flag = df._xla_setup._FLAG
    r = _probe(XLA_FLAGS=flag)
    assert r["setup"]["status"] == "applied" and r["env"] == flag and r["hoisted"]


def test_opting_out_removes_an_inherited_option():
    flag = df._xla_setup._FLAG
    r = _probe(XLA_FLAGS=f"--xla_force_host_platform_device_count=1 {flag}",
               DIFFFUN_XLA_SETUP="off")
    assert r["setup"]["status"] == "opted_out"
    assert r["env"] == "--xla_force_host_platform_device_count=1"
    assert not r["hoisted"]
    env = df._xla_setup.strip_from({"XLA_FLAGS": flag, "PATH": "/bin"})
    assert env == {"PATH": "/bin"}


def test_a_flag_file_is_left_alone(tmp_path):
    path = tmp_path / "xla.flags"
    path.write_text("--xla_force_host_platform_device_count=1\n")
    r = _probe(XLA_FLAGS=str(path))
    assert r["setup"]["status"] == "user" and r["env"] == str(path)
    assert not r["hoisted"]


def test_changing_xla_flags_after_import_is_reported(monkeypatch):
    if df.xla_setup().status != "applied":
        pytest.skip("the option is not difffun's in this process")
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    assert df.xla_setup().status == "removed"


def test_results_agree_with_xlas_default_to_the_tolerance():
    on, off = _probe(run=True), _probe(run=True, DIFFFUN_XLA_SETUP="0")
    assert on["hoisted"] and not off["hoisted"]
    # rtol = atol = 1e-8 on a -18 m position: the two programs differ in rounding
    # only, and the adaptive steps amplify that by at most a few tolerances
    assert abs(on["x2"] - off["x2"]) <= 1e-7 * abs(off["x2"])


@pytest.mark.parametrize("status", ["applied", "user", "opted_out", "too_late",
                                    "removed"])
def test_setup_record_is_plain_data(status):
    s = df.XlaSetup(status, None, "")
    assert json.loads(json.dumps(s.as_dict()))["status"] == status
