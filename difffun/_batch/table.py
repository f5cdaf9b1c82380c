"""A sweep's result table, and the deviation of one table from another."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .._errors import DifffunInputError
from .._io import write_rows
from .plan import WORST_IS_MIN

# ------------------------------------------------------------------------------------
# The table


@dataclasses.dataclass
class SweepTable:
    """The result of :func:`sweep`: one row per point.

    Attributes:
        columns: name -> NumPy array, in order: the swept values (plus a derived
            ``wire_length_2``/``wire_length_1`` when the total length is kept), ``ok``
            (bool), the metrics (NaN where not ok), ``num_steps`` (accepted solver
            steps) and ``status`` (``"ok"``, a solver failure such as
            ``"max_steps_reached"``, or ``"invalid:<reason>"`` for an infeasible input).
        parameters: the parameter column names (swept and derived).
        metrics: the metric column names.
        shape: the grid's shape (None for a list of points); rows are in C order.
        axes: the grid's axes (None for a list of points).
        info: how it ran: engine, devices, chunk size, wall and compile time, sims/s,
            the messages of infeasible points.
    """

    columns: dict[str, np.ndarray]
    parameters: tuple[str, ...]
    metrics: tuple[str, ...]
    shape: tuple[int, ...] | None = None
    axes: dict[str, np.ndarray] | None = None
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.columns["ok"].size)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def ok(self) -> np.ndarray:
        return self.columns["ok"]

    def as_grid(self, name: str) -> np.ndarray:
        """A column reshaped to the grid (``shape``)."""
        if self.shape is None:
            raise ValueError("as_grid needs a sweep over a grid, not a list of points")
        return np.asarray(self.columns[name]).reshape(self.shape)

    def worst(self) -> dict[str, dict]:
        """The worst ok point of each metric: ``{metric: {"value", "index", params}}``.

        Worst is the minimum for :data:`WORST_IS_MIN`, the maximum otherwise.
        """
        out = {}
        ok = self.columns["ok"]
        for name in self.metrics:
            vals = np.where(ok, self.columns[name], np.nan)
            if not np.any(np.isfinite(vals)):
                out[name] = None
                continue
            i = int(np.nanargmin(vals) if name in WORST_IS_MIN else np.nanargmax(vals))
            out[name] = {
                "value": float(vals[i]),
                "index": i,
                **{p: float(self.columns[p][i]) for p in self.parameters},
            }
        return out

    def to_csv(self, path) -> None:
        """Write one row per point (header: the column names; SI units), atomically."""
        names = list(self.columns)
        cols = [self.columns[n] for n in names]
        rows = ([_cell(v) for v in row] for row in zip(*cols, strict=True))
        write_rows(path, names, rows)


def _cell(v) -> str:
    if isinstance(v, str | np.str_):
        return str(v)
    if isinstance(v, bool | np.bool_):
        return "1" if v else "0"
    if isinstance(v, int | np.integer):
        return str(int(v))
    return f"{float(v):.12g}"



# ------------------------------------------------------------------------------------
# Accuracy of fixed steps


def compare_tables(test: SweepTable, reference: SweepTable) -> dict:
    """Metric-by-metric deviation of one sweep from another over the same points.

    Returns:
        ``{"points", "ok_mismatch", "metrics": {name: {"max_abs", "max_rel",
        "index"}}, "max_rel"}``: ``max_rel`` is ``|test − reference| /
        max(|reference|, scale)`` with ``scale`` = 1e-6 × the metric's largest
        magnitude, over the points ok in both; ``ok_mismatch`` counts points ok in
        only one of them.
    """
    if len(test) != len(reference):
        raise DifffunInputError("compare_tables needs two sweeps over the same points")
    both = test.ok & reference.ok
    out = {
        "points": len(test),
        "ok_mismatch": int(np.sum(test.ok != reference.ok)),
        "metrics": {},
    }
    worst = 0.0
    for m in test.metrics:
        if m not in reference.columns:
            continue
        x, y = reference[m][both], test[m][both]
        if x.size == 0:
            out["metrics"][m] = None
            continue
        d = np.abs(y - x)
        scale = max(1e-6 * float(np.max(np.abs(x))), 1e-300)
        rel = d / np.maximum(np.abs(x), scale)
        i = int(np.argmax(rel))
        out["metrics"][m] = {
            "max_abs": float(d.max()),
            "max_rel": float(rel[i]),
            "index": int(np.flatnonzero(both)[i]),
        }
        worst = max(worst, float(rel[i]))
    out["max_rel"] = worst
    return out
