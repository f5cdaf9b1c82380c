"""The one file writer of difffun: atomic files, and sets of files written together.

Every output (CSV, JSON, TOML, figures) goes through :func:`atomic_write`: the bytes
go to a temporary file in the target's folder, which is renamed over the target only
once it is complete, so a reader never sees a half-written file. A command that writes
several files collects them in an :class:`OutputSet`: every path is checked first,
every file is rendered to its temporary, and only then are they all renamed into
place. A failure anywhere before the renames (a path under a file, a figure that
cannot be drawn) leaves every earlier result untouched. Files get the permissions the
user's umask gives a new file (not the 0600 of a temporary file).
"""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from collections.abc import Callable

import numpy as np

from ._errors import DifffunInputError

__all__ = [
    "OutputSet",
    "atomic_write",
    "jsonable",
    "write_csv",
    "write_json",
    "write_text",
]


def jsonable(obj):
    """Plain Python types for JSON: arrays to lists/floats, NaN/inf to None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "shape") or isinstance(obj, np.generic):
        arr = np.asarray(obj)
        if arr.ndim == 0:
            return jsonable(arr.item())
        return [jsonable(v) for v in arr.tolist()]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _check_path(path: str, label: str) -> None:
    """Refuse a path that cannot be written, before anything is written."""
    name = f"{label}: " if label else ""
    if os.path.isdir(path):
        raise DifffunInputError(
            f"{name}{path} is a folder; give a file path"
        )
    parent = os.path.dirname(os.path.abspath(path))
    probe = parent
    while not os.path.exists(probe):
        up = os.path.dirname(probe)
        if up == probe:
            break
        probe = up
    if not os.path.isdir(probe):
        raise DifffunInputError(
            f"{name}cannot write {path}: {probe} is a file, not a folder; choose "
            "another path"
        )
    if not os.access(probe, os.W_OK | os.X_OK):
        raise DifffunInputError(
            f"{name}cannot write {path}: the folder {probe} is not writable"
        )


class OutputSet:
    """Files that are written together or not at all.

    ``add(path, render)`` registers a file: ``render(tmp_path)`` writes its content to
    the path it is given (the temporary file, with the target's extension).
    :meth:`write` checks every path, renders every file, and only then renames them
    all into place; if anything fails before the renames, nothing is changed.
    """

    def __init__(self):
        self._items: list[tuple[str, Callable[[str], object], str]] = []

    def add(self, path, render: Callable[[str], object], label: str = "") -> OutputSet:
        """Register ``path`` (rendered by ``render(tmp_path)``); ``label`` names the
        option or field the path came from, for the error message."""
        self._items.append((os.fspath(path), render, label))
        return self

    def json(self, path, data, label: str = "") -> OutputSet:
        """Register a JSON file (arrays to lists, NaN/inf to null)."""
        return self.add(path, lambda tmp: _render_json(tmp, data), label)

    def table(self, path, columns: dict, units: dict, label: str = "") -> OutputSet:
        """Register a trajectory or log file of named columns (``columns``: name ->
        1-D array; ``units``: name -> unit), in the format of the path's extension
        (:func:`table_format`). A CSV gets its units file :func:`units_sidecar`
        beside it; ``.mat`` and ``.parquet`` files hold their units themselves."""
        fmt = table_format(path)
        if fmt == "parquet":
            pyarrow_parquet()  # say now, not after the run, that pyarrow is missing
        cols = {k: np.asarray(v, dtype=float) for k, v in columns.items()}
        used = {k: units[k] for k in cols}
        self.add(path, lambda tmp: _TABLE_WRITERS[fmt](tmp, cols, used), label)
        if fmt == "csv":
            self.json(units_sidecar(path), used, label)
        return self

    def csv(self, path, header, data, label: str = "") -> OutputSet:
        """Register a CSV of a 2-D numeric array with a header row."""
        return self.add(path, lambda tmp: _render_csv(tmp, header, data), label)

    def text(self, path, text: str, label: str = "") -> OutputSet:
        """Register a text file."""
        return self.add(path, lambda tmp: _render_text(tmp, text), label)

    def check(self) -> None:
        """Raise :class:`DifffunInputError` for any path that cannot be written."""
        seen = set()
        for path, _, label in self._items:
            key = os.path.abspath(path)
            if key in seen:
                raise DifffunInputError(
                    f"{label + ': ' if label else ''}{path} is written twice by this "
                    "command; choose another path"
                )
            seen.add(key)
            _check_path(path, label)

    def write(self) -> list[str]:
        """Check, render, then rename every file into place; return the paths."""
        self.check()
        temps: list[tuple[str, str]] = []
        made: list[str] = []
        mode = 0o666 & ~_umask()
        try:
            for path, render, _ in self._items:
                directory = os.path.dirname(os.path.abspath(path))
                made.extend(_makedirs(directory))
                suffix = os.path.splitext(path)[1]
                fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=suffix)
                os.close(fd)
                temps.append((tmp, path))
                render(tmp)
                os.chmod(tmp, mode)
        except BaseException:
            for tmp, _ in temps:
                if os.path.exists(tmp):
                    os.unlink(tmp)
            for d in reversed(made):
                try:
                    os.rmdir(d)
                except OSError:
                    pass
            raise
        for tmp, path in temps:
            os.replace(tmp, path)
        return [path for _, path in temps]


def _makedirs(directory: str) -> list[str]:
    """Create ``directory`` and its missing parents; return those created."""
    missing = []
    d = directory
    while not os.path.exists(d):
        missing.append(d)
        d = os.path.dirname(d)
    for d in reversed(missing):
        os.mkdir(d)
    return list(reversed(missing))


#: The table formats by file extension; any other extension is CSV.
TABLE_EXTENSIONS = {".mat": "mat", ".parquet": "parquet", ".pq": "parquet"}


def table_format(path) -> str:
    """``"mat"``, ``"parquet"`` or ``"csv"``: the format of a trajectory or log file,
    from its extension (the one rule every table writer and the log reader follow)."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    return TABLE_EXTENSIONS.get(ext, "csv")


def pyarrow_parquet():
    """``pyarrow.parquet``, or a :class:`DifffunInputError` saying how to get it
    (Parquet is an optional extra)."""
    try:
        import pyarrow.parquet as pq  # optional dependency: the parquet extra
    except ImportError:
        raise DifffunInputError(
            "Parquet files need pyarrow: pip install 'difffun[parquet]' (or use a "
            ".csv or .mat path)") from None
    return pq


def units_sidecar(path) -> str:
    """The units file that travels with a CSV trajectory or log: ``X.units.json``
    beside ``X.csv`` (``{"t": "s", "car1_position": "m", ...}``)."""
    return os.path.splitext(os.fspath(path))[0] + ".units.json"


def atomic_write(path, render: Callable[[str], object], label: str = "") -> None:
    """Write one file atomically: ``render(tmp_path)``, then rename onto ``path``."""
    OutputSet().add(path, render, label).write()


def _render_json(tmp, data) -> None:
    with open(tmp, "w") as f:
        json.dump(jsonable(data), f, indent=2)
        f.write("\n")


def _render_csv(tmp, header, data) -> None:
    # Every value as the shortest text that reads back to the same float64 (Python's
    # repr): a written file round-trips exactly (sample times 1e-10 s apart stay
    # apart), and 0.1 stays "0.1".
    rows = np.asarray(data, dtype=float)
    with open(tmp, "w", newline="") as f:
        f.write(",".join(header) + "\n")
        f.writelines(",".join(map(repr, row)) + "\n" for row in rows.tolist())


def _render_text(tmp, text: str) -> None:
    with open(tmp, "w") as f:
        f.write(text)


def write_json(path, data) -> None:
    """Write JSON atomically (arrays to lists, NaN/inf to null)."""
    atomic_write(path, lambda tmp: _render_json(tmp, data))


def write_csv(path, header, data) -> None:
    """Write a CSV of a 2-D numeric array with a header row, atomically."""
    atomic_write(path, lambda tmp: _render_csv(tmp, header, data))


def _render_columns_csv(tmp, columns: dict, units: dict) -> None:
    _render_csv(tmp, list(columns), np.column_stack(list(columns.values())))


def _render_mat(tmp, columns: dict, units: dict) -> None:
    from scipy.io import savemat  # SciPy arrives with jax; imported only for .mat

    text = ";".join(f"{k}={units[k]}" for k in columns)
    with open(tmp, "wb") as f:
        savemat(f, {**columns, "units": text}, oned_as="column")


def _render_parquet(tmp, columns: dict, units: dict) -> None:
    pq = pyarrow_parquet()
    import pyarrow as pa  # present: pyarrow_parquet() imported it

    fields = [pa.field(k, pa.float64(), metadata={"unit": units[k]}) for k in columns]
    schema = pa.schema(fields, metadata={"difffun.units": json.dumps(units)})
    table = pa.table(list(columns.values()), schema=schema)
    pq.write_table(table, tmp)


_TABLE_WRITERS = {"csv": _render_columns_csv, "mat": _render_mat,
                  "parquet": _render_parquet}


def write_table(path, columns: dict, units: dict) -> None:
    """Write named columns atomically in the format of the path's extension
    (:func:`table_format`): CSV with a header row and its units file beside it,
    MATLAB ``.mat`` (one variable per column and a ``units`` text ``name=unit;...``),
    or Parquet (one float64 column each, its unit in the field's metadata)."""
    OutputSet().table(path, columns, units).write()


def write_text(path, text: str) -> None:
    """Write a text file atomically."""
    atomic_write(path, lambda tmp: _render_text(tmp, text))


def write_rows(path, header, rows) -> None:
    """Write a CSV of mixed cells (``rows`` of already formatted values), atomically."""

    def render(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            for row in rows:
                w.writerow(row)

    atomic_write(path, render)
