"""The points of a sweep: swept names, grids and lists of parameter sets."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import jax
import numpy as np

from .._errors import DifffunInputError, did_you_mean
from .._plant.params import PARAM_UNITS, FunicularParams
from .._scenario import Scenario

# ------------------------------------------------------------------------------------
# Points: grids and lists of parameter sets


def sweep_names(base: Scenario) -> tuple[str, ...]:
    """The names a sweep over ``base`` accepts.

    Every :class:`~difffun.FunicularParams` field, ``initial_speed`` (m/s) and
    ``law.<field>`` for each scalar parameter of the base law (e.g. ``law.duration``
    for :class:`~difffun.Cycloidal`, ``law.deceleration`` for
    :class:`~difffun.ConstantDeceleration`).
    """
    return (*FunicularParams.field_names(), "initial_speed", *_law_fields(base.law))


def _law_fields(law) -> tuple[str, ...]:
    out = []
    for f in dataclasses.fields(law):
        value = getattr(law, f.name, None)
        if isinstance(value, jax.Array | np.ndarray) and np.ndim(value) == 0:
            out.append(f"law.{f.name}")
    return tuple(out)


def _unit(name: str) -> str:
    if name == "initial_speed":
        return "m/s"
    if name.startswith("law."):
        return "law units"
    return PARAM_UNITS.get(name, "-")


def _check_sweep_names(base: Scenario, names) -> None:
    known = sweep_names(base)
    for name in names:
        if name not in known:
            hint = did_you_mean(name, known)
            raise DifffunInputError(
                f"unknown sweep name {name!r}{hint} Sweepable: any parameter name, "
                f"initial_speed, or {', '.join(_law_fields(base.law)) or 'no law.*'}"
            )


def _as_values(name: str, values) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise DifffunInputError(
            f"{name}: sweep values must be numbers ({_unit(name)}); got {values!r}"
        ) from None
    if arr.ndim != 1 or arr.size == 0:
        raise DifffunInputError(f"{name}: give a non-empty 1-D sequence of values")
    if not np.all(np.isfinite(arr)):
        raise DifffunInputError(f"{name}: sweep values must be finite ({_unit(name)})")
    return arr


@dataclasses.dataclass(frozen=True)
class Grid:
    """The Cartesian product of 1-D axes (the first axis varies slowest).

    Attributes:
        axes: name -> 1-D values, in order.
    """

    axes: dict[str, np.ndarray]

    def __post_init__(self):
        if not self.axes:
            raise DifffunInputError("a sweep grid needs at least one axis")
        fixed = {k: _as_values(k, v) for k, v in self.axes.items()}
        object.__setattr__(self, "axes", fixed)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(v.size for v in self.axes.values())

    def points(self) -> dict[str, np.ndarray]:
        """The flattened points: name -> values, one entry per grid point."""
        mesh = np.meshgrid(*self.axes.values(), indexing="ij")
        return {k: m.ravel() for k, m in zip(self.axes, mesh, strict=True)}


def grid(axes: Mapping[str, Sequence[float]] | None = None, /, **more) -> Grid:
    """A :class:`Grid` from ``{name: values}`` and/or keyword axes.

    Example::

        grid({"law.duration": [8, 12, 16]}, passengers_1=np.linspace(0, 150, 16))
    """
    merged = dict(axes or {})
    merged.update(more)
    return Grid(merged)


def _points(
    points,
) -> tuple[dict[str, np.ndarray], tuple[int, ...] | None, dict | None]:
    """Normalise the ``points`` argument: (columns, grid shape or None, grid axes)."""
    if isinstance(points, Grid):
        return points.points(), points.shape, dict(points.axes)
    if isinstance(points, Mapping):
        cols = {k: _as_values(k, v) for k, v in points.items()}
        sizes = {v.size for v in cols.values()}
        if len(sizes) != 1:
            raise DifffunInputError(
                "a list of points needs equal-length columns (use difffun grid() for a "
                "Cartesian product); got lengths "
                + ", ".join(f"{k}={v.size}" for k, v in cols.items())
            )
        return cols, None, None
    if (
        isinstance(points, Sequence)
        and points
        and all(isinstance(p, Mapping) for p in points)
    ):
        names = list(points[0])
        for i, pt in enumerate(points):
            if list(pt) != names:
                raise DifffunInputError(
                    f"point {i} sets {sorted(pt)}; every point must set the same names "
                    f"{sorted(names)}"
                )
        return {k: _as_values(k, [pt[k] for pt in points]) for k in names}, None, None
    raise DifffunInputError(
        "points must be a difffun grid(...), a mapping name -> values, or a list of "
        "{name: value} dicts"
    )
