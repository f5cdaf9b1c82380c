"""The one progress bar (issue 13): tqdm on stderr, shown when asked (True), never
(False), or only when stderr is a terminal (None: quiet in logs and pipes)."""

import jax.numpy as jnp
import numpy as np
import optax
import pytest

import difffun as df
from difffun._tune import loop  # the one loop behind every tuner (internal, on purpose)


def _descend(progress):
    def value_and_grad(u):
        return (jnp.sum((u - 1.0) ** 2), None), 2 * (u - 1.0)

    def assess(value, aux, args, finite):
        return {"loss": float(value)}, -float(value), None

    return loop.descend(value_and_grad, jnp.asarray(3.0), optax.sgd(0.25), 4, assess,
                        progress=progress, describe=lambda r: f"loss {r['loss']:.3g}")


@pytest.mark.parametrize("progress, shown", [(True, True), (False, False), (None, False)])
def test_tuning_loop_bar_follows_the_flag(capsys, progress, shown):
    res = _descend(progress)
    err = capsys.readouterr().err
    assert res.best is not None
    if shown:  # tqdm's bar: the name, the count and the describe() text
        assert "tuning" in err and "4/4" in err and "loss" in err
    else:  # None: stderr is captured here, not a terminal
        assert err == ""


def test_sweep_bar_counts_points(capsys):
    p, v0 = df.paper_case("C")
    base = df.Scenario(p, v0, df.Cycloidal(12.0), on="capstan", duration=14.0)
    table = df.sweep(base, {"passengers_1": np.linspace(0.0, 150.0, 4)},
                     metrics=("car2_stop_distance",), progress=True)
    err = capsys.readouterr().err
    assert bool(np.all(table.ok))
    assert "sweep" in err and "4/4" in err and "chunk 1/1" in err
