"""Measured logs: CSV input and output, validation, synthetic logs, and the inputs
rebuilt from a log (smoothing splines) that drive the model in :func:`identify`.

A log is a table with model.md's column names (SI units): ``t`` and any subset of the
other columns, at any sample rate (the samples need not even be evenly spaced). Its
time axis is shifted so that the first sample is t = 0, the instant at which the model
starts from steady motion.

Inputs are rebuilt from noisy samples without differentiating the noise: a cubic
smoothing spline (:func:`smoothing_spline`, smoothing parameter by generalised
cross-validation) is fitted to the logged capstan speed and integrated exactly for the
angle (:class:`SmoothingSplineLaw`), or fitted to the logged motor torque
(:class:`SmoothedTorque`). Both carry an optional *input correction* on coarse cubic
B-splines (:func:`correction_basis`) that :func:`difffun.identify` fits together with
the parameters (errors in variables).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._engine.solution import COLUMN_UNITS, COLUMNS
from .._errors import DifffunInputError, did_you_mean
from .._io import pyarrow_parquet, table_format, units_sidecar, write_table
from .._laws import AbstractMotionLaw, Kinematics

__all__ = [
    "Log",
    "read_log",
    "parse_columns",
    "synthetic_log",
    "parse_noise",
    "noise_estimate",
    "smoothing_spline",
    "SplineFit",
    "SmoothingSplineLaw",
    "SmoothedTorque",
    "correction_basis",
    "MIN_SAMPLES",
    "CHANNELS",
]

#: The fewest samples a log may have (a smoothing spline needs at least 5, the fit
#: needs more samples than parameters).
MIN_SAMPLES = 10

#: The columns a log may carry besides ``t``.
CHANNELS: tuple[str, ...] = tuple(c for c in COLUMNS if c != "t")


# --------------------------------------------------------------------------------------
# The log itself
# --------------------------------------------------------------------------------------


def _fail(source: str, msg: str):
    raise DifffunInputError(f"{source}: {msg}")


def _check_names(names, source: str) -> None:
    seen = set()
    for name in names:
        if name == "":
            _fail(source, "the header has an empty column name")
        if name in seen:
            _fail(source, f"column {name!r} appears twice in the header")
        seen.add(name)
        if name not in COLUMNS:
            hint = did_you_mean(name, COLUMNS, " (did you mean {!r}?)")
            _fail(
                source,
                f"unknown column {name!r}{hint}; a log's columns are the model's: "
                + ", ".join(COLUMNS) + " (map a logger's own names with columns= or "
                "--columns logger_name=model_name)",
            )
    if "t" not in seen:
        _fail(source, "no 't' column: a log needs the sample times t in s")


def _check_values(t, channels, source: str, line_of=None) -> None:
    """Finite values, strictly increasing time, enough samples."""

    def where(i):
        row = f"row {i + 1}"
        if line_of is not None:
            row += f" (line {line_of(i)})"
        return row

    for name, arr in (("t", t), *channels.items()):
        bad = ~np.isfinite(arr)
        if np.any(bad):
            i = int(np.argmax(bad))
            _fail(source, f"column {name!r} is NaN or inf at {where(i)}")
    n = t.shape[0]
    if n < MIN_SAMPLES:
        _fail(
            source,
            f"too few samples: {n}; a log needs at least {MIN_SAMPLES} rows of data",
        )
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0)) + 1
        _fail(
            source,
            f"time is not strictly increasing at {where(i)}: t = {t[i]:.9g} s after "
            f"{t[i - 1]:.9g} s",
        )
    if not channels:
        _fail(source, "the log has no column besides t: nothing was measured")


@dataclasses.dataclass(frozen=True, eq=False)
class Log:
    """A measured (or synthetic) run: sample times and some of model.md's columns.

    Attributes:
        t: sample times, s, strictly increasing and starting at 0 (a log that starts
            later is shifted on construction).
        channels: column name -> samples (SI units), in model.md's column order.
        name: a label for reports (the file stem when read from a file).

    Raises:
        DifffunInputError: unknown or repeated column names, a missing ``t``, NaN or
            inf values, non-increasing time, fewer than :data:`MIN_SAMPLES` samples,
            or no column besides ``t``.
    """

    t: np.ndarray
    channels: dict
    name: str = "log"

    def __post_init__(self):
        source = f"log {self.name!r}"
        channels = dict(self.channels)
        _check_names(["t", *channels], source)
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1:
            _fail(source, "t must be 1-D (one time per sample)")
        arrays = {}
        for name in COLUMNS[1:]:
            if name in channels:
                arr = np.asarray(channels[name], dtype=float)
                if arr.shape != t.shape:
                    _fail(
                        source,
                        f"column {name!r} has {arr.size} samples, t has {t.size}",
                    )
                arrays[name] = arr
        _check_values(t, arrays, source)
        object.__setattr__(self, "t", t - t[0])
        object.__setattr__(self, "channels", arrays)

    @classmethod
    def from_arrays(cls, t, name: str = "log", **channels) -> Log:
        """A log from arrays: ``Log.from_arrays(t, car1_speed=v1, wire1_tension=T1)``
        (times in s, every channel named as a model column, SI units). The way in for
        any format difffun does not read itself."""
        return cls(t, channels, name=name)

    @property
    def units(self) -> dict[str, str]:
        """Column -> unit of ``t`` and every logged column (SI)."""
        return {k: COLUMN_UNITS[k] for k in ("t", *self.channels)}

    @property
    def names(self) -> tuple[str, ...]:
        """The logged columns besides ``t``, in file order."""
        return tuple(self.channels)

    def __contains__(self, name) -> bool:
        return name in self.channels

    def __getitem__(self, name) -> np.ndarray:
        if name == "t":
            return self.t
        return self.channels[name]

    @property
    def duration(self) -> float:
        """Time of the last sample, s."""
        return float(self.t[-1])

    def columns(self) -> dict[str, np.ndarray]:
        """``t`` and every logged column, in file order."""
        return {"t": self.t, **self.channels}

    def to_csv(self, path) -> None:
        """Write the log atomically in the format of the extension: CSV (header
        ``t,<columns>``, and its units file ``X.units.json`` beside it), MATLAB
        ``.mat`` (one variable per column, plus ``units``) or ``.parquet`` (optional
        ``pyarrow``)."""
        write_table(path, self.columns(), COLUMN_UNITS)


def read_log(path, *, name: str | None = None, columns=None) -> Log:
    """Read a log file: CSV, MATLAB ``.mat`` or Parquet (chosen by the extension).

    CSV: a header of model.md's column names, then one row per sample. Blank lines and
    lines starting with ``#`` are skipped. The columns may come in any order; ``t`` is
    required, the others are any subset of :data:`difffun.COLUMNS`. Plain files
    (numbers separated by commas, no quotes) are parsed in one vectorised call
    (``np.loadtxt``); anything else, and every file with an error, goes through the
    row-by-row checker, so that the accepted files, the values and the error messages
    (file, row, line, column) are those of the row reader.

    ``.mat`` (MATLAB 5 to 7.2, as ``scipy.io.savemat`` writes a dict of arrays): one
    variable per column, named as the CSV columns, each a vector of the same length.

    ``.parquet`` / ``.pq`` (needs the optional ``pyarrow``): one numeric column per
    model column, named as the CSV columns; a unit in a field's metadata (``unit``,
    as difffun writes it) is checked like the CSV's units file.

    Args:
        path: the log file.
        name: label for reports; default the file name without extension.
        columns: the logger's names for model columns, ``{"logger_name":
            "model_name", ...}`` (or ``"a=b,c=d"``): renamed before any check.

    Returns:
        A :class:`Log`.

    Raises:
        DifffunInputError: a missing or unreadable file, a row of the wrong length, a
            value that is not a number, and everything :class:`Log` checks; the message
            names the file, the column and the row.
    """
    path = os.fspath(path)
    source = f"log {path!r}"
    label = name or os.path.splitext(os.path.basename(path))[0]
    rename = parse_columns(columns)
    fmt = table_format(path)
    if fmt == "mat":
        cols, line_of = _read_mat(path, source, rename), None
    elif fmt == "parquet":
        cols, line_of = _read_parquet(path, source, rename), None
    else:
        cols, line_numbers = _read_csv(path, source, rename)
        line_of = lambda i: int(line_numbers[i])  # noqa: E731
    t = cols.pop("t")  # present: _check_names requires it
    channels = {k: cols[k] for k in COLUMNS[1:] if k in cols}
    _check_values(t, channels, source, line_of=line_of)
    return Log(t, channels, name=label)


def _read_csv(path, source, rename) -> tuple[dict, np.ndarray]:
    """The columns of a CSV log (names checked, units checked against its units file
    when there is one) and each data row's line number."""
    try:
        with open(path, newline="") as f:
            text = f.read()
    except FileNotFoundError:
        raise DifffunInputError(f"{source} not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DifffunInputError(f"{source} cannot be read as CSV: {e}") from None
    units = _csv_units(path, source)
    fast = _parse_fast(text, rename)
    if fast is None:  # anything unusual, or an error to report: the row checker
        header, data, line_numbers = _parse_rows(text, source, rename)
    else:
        header, data, line_numbers = fast
        _check_names(header, source)
    cols = {h: data[:, i] for i, h in enumerate(header)}
    _check_units(units, cols, rename, source)
    return cols, line_numbers


def _check_units(units: dict, present, rename: dict, source: str) -> None:
    for key, unit in units.items():
        name = rename.get(key, key)
        if name in present and unit != COLUMN_UNITS[name]:
            _fail(source, f"column {key!r} is in {unit!r} (its units entry); difffun "
                  f"reads {name} in {COLUMN_UNITS[name]!r}: convert it first")


def _csv_units(path, source) -> dict:
    side = units_sidecar(path)
    if not os.path.exists(side):
        return {}
    try:
        with open(side) as f:
            units = json.load(f)
    except (OSError, ValueError) as e:
        raise DifffunInputError(f"{source}: its units file {side!r} cannot be read: "
                                f"{e}") from None
    if not isinstance(units, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in units.items()):
        raise DifffunInputError(f"{source}: its units file {side!r} must map column "
                                "names to unit strings")
    return units


def parse_columns(columns) -> dict:
    """The column mapping of :func:`read_log`: a dict, ``"a=b,c=d"`` or None; every
    target must be a model column."""
    if columns is None:
        return {}
    if isinstance(columns, str):
        pairs = {}
        for item in (x.strip() for x in columns.split(",") if x.strip()):
            if item.count("=") != 1 or not all(p.strip() for p in item.split("=")):
                raise DifffunInputError(
                    f"--columns: give logger_name=model_name pairs like "
                    f"speed_1=car1_speed; got {item!r}")
            a, b = (p.strip() for p in item.split("="))
            pairs[a] = b
        columns = pairs
    for target in columns.values():
        if target not in COLUMNS:
            raise DifffunInputError(
                f"--columns: {target!r} is not a model column"
                f"{did_you_mean(target, COLUMNS)}; the columns: {', '.join(COLUMNS)}")
    return dict(columns)


def _mat_units(value, source) -> dict:
    """The ``units`` text of a .mat log (``"name=unit;..."``, as difffun writes it)."""
    if value is None:
        return {}
    arr = np.asarray(value)
    if arr.dtype.kind != "U":
        _fail(source, "variable 'units' must be text like 't=s;car1_speed=m/s'")
    text = "".join(str(x) for x in arr.ravel())
    units = {}
    for item in (x.strip() for x in text.split(";") if x.strip()):
        if "=" not in item:
            _fail(source, f"units entry {item!r} is not name=unit")
        k, u = item.split("=", 1)
        units[k.strip()] = u.strip()
    return units


def _read_mat(path, source, rename) -> dict:
    from scipy.io import loadmat  # SciPy arrives with jax; imported only for .mat

    try:
        raw = loadmat(path)
    except FileNotFoundError:
        raise DifffunInputError(f"{source} not found") from None
    except Exception as e:  # noqa: BLE001 - scipy raises many types for a bad file
        raise DifffunInputError(f"{source} cannot be read as a .mat file: {e}") from None
    units = _mat_units(raw.pop("units", None), source)
    return _named_vectors({k: v for k, v in raw.items() if not k.startswith("__")},
                          units, source, rename, "variable")


def _read_parquet(path, source, rename) -> dict:
    pq = pyarrow_parquet()
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise DifffunInputError(f"{source} not found") from None
    except Exception as e:  # noqa: BLE001 - pyarrow raises many types for a bad file
        raise DifffunInputError(f"{source} cannot be read as Parquet: {e}") from None
    units = {}
    for field in table.schema:
        meta = field.metadata or {}
        if b"unit" in meta:
            units[field.name] = meta[b"unit"].decode()
    raw = {}
    for name in table.column_names:
        if name.startswith("__"):  # a writer's own columns (pandas' __index_level_0__)
            continue
        col = table.column(name)
        if col.null_count:
            _fail(source, f"column {name!r} has {col.null_count} missing values; "
                  "every sample needs a number")
        try:
            raw[name] = col.to_numpy()
        except Exception:  # noqa: BLE001 - nested or other non-vector types
            raw[name] = np.asarray(col.to_pylist(), dtype=object)
    return _named_vectors(raw, units, source, rename, "column")


def _named_vectors(raw: dict, units: dict, source, rename, kind: str) -> dict:
    """The shared tail of the .mat and Parquet readers: every entry a numeric vector
    of one length, model names after ``rename``, units checked."""
    cols = {}
    for key, value in raw.items():
        arr = np.asarray(value)
        if arr.dtype.kind not in "iuf" or arr.ndim > 2 or (arr.ndim == 2 and min(
                arr.shape) != 1):
            _fail(source, f"{kind} {key!r} must be a numeric vector (one value per "
                  f"sample); got {arr.dtype} of shape {arr.shape}")
        cols[rename.get(key, key)] = arr.astype(float).ravel()
    _check_names(list(cols), source)
    _check_units(units, cols, rename, source)
    lengths = {k: v.size for k, v in cols.items()}
    if len(set(lengths.values())) > 1:
        _fail(source, f"{kind}s of different lengths: {lengths}")
    return cols


def _parse_fast(text: str, rename=None):
    """The vectorised reader: ``(header, data, line numbers)``, or ``None`` whenever
    the text is anything but plain comma-separated numbers (quotes, a ``#`` inside a
    line, a row of the wrong length, a value NumPy does not parse), so that
    :func:`_parse_rows` decides, with its row and column messages. Where both accept
    a file they give the same arrays (NumPy and ``float`` both round correctly)."""
    if '"' in text:
        return None
    text = text.replace("\r\n", "\n")
    if "\r" in text:  # old Mac line ends: leave them to the csv module
        return None
    lines = text.split("\n")
    keep = [
        i
        for i, ln in enumerate(lines)
        if ln.replace(",", "").strip() and not ln.lstrip().startswith("#")
    ]
    if len(keep) < 2:
        return None
    header = [(rename or {}).get(c.strip(), c.strip())
              for c in lines[keep[0]].split(",")]
    body = [lines[i] for i in keep[1:]]
    if any("#" in ln for ln in body):
        return None
    try:
        data = np.loadtxt(body, delimiter=",", comments=None, ndmin=2, dtype=float)
    except ValueError:
        return None
    if data.shape != (len(body), len(header)):
        return None
    return header, data, np.asarray(keep[1:]) + 1


def _parse_rows(text: str, source: str, rename=None):
    """The row-by-row reader (``csv`` module): every check, with the row, line and
    column of the first problem."""
    try:
        lines = [
            (i + 1, row)
            for i, row in enumerate(csv.reader(io.StringIO(text, newline="")))
            if row
            and any(c.strip() for c in row)
            and not row[0].lstrip().startswith("#")
        ]
    except csv.Error as e:
        raise DifffunInputError(f"{source} cannot be read as CSV: {e}") from None
    if not lines:
        _fail(source, "the file is empty; a log needs a header row and data rows")
    header = [(rename or {}).get(c.strip(), c.strip()) for c in lines[0][1]]
    _check_names(header, source)
    body = lines[1:]
    data = np.empty((len(body), len(header)))
    for r, (line, row) in enumerate(body):
        if len(row) != len(header):
            _fail(
                source,
                f"row {r + 1} (line {line}) has {len(row)} values; the header has "
                f"{len(header)} columns",
            )
        for c, text_value in enumerate(row):
            try:
                data[r, c] = float(text_value)
            except ValueError:
                _fail(
                    source,
                    f"column {header[c]!r} at row {r + 1} (line {line}) is not a "
                    f"number: {text_value.strip()!r}",
                )
    return header, data, [line for line, _ in body]


def parse_noise(text: str) -> dict[str, float]:
    """``"channel=sigma,channel=sigma"`` -> ``{channel: sigma}`` (SI units, sigma ≥ 0).

    Raises:
        DifffunInputError: a malformed item, an unknown channel, a sigma that is not a
            finite number ≥ 0, or a channel named twice.
    """
    out: dict[str, float] = {}
    for item in (s.strip() for s in str(text).split(",")):
        if not item:
            continue
        if "=" not in item:
            raise DifffunInputError(
                f"noise: {item!r} is not channel=sigma (e.g. car1_acceleration=0.02)"
            )
        name, value = (s.strip() for s in item.split("=", 1))
        if name not in CHANNELS:
            hint = did_you_mean(name, CHANNELS, " (did you mean {!r}?)")
            raise DifffunInputError(
                f"noise: unknown channel {name!r}{hint}; use one of "
                + ", ".join(CHANNELS)
            )
        try:
            sigma = float(value)
        except ValueError:
            sigma = math.nan
        if not (math.isfinite(sigma) and sigma >= 0):
            raise DifffunInputError(
                f"noise: {name} must be a finite standard deviation >= 0 in "
                f"{COLUMN_UNITS[name]}; got {value!r}"
            )
        if name in out:
            raise DifffunInputError(f"noise: channel {name!r} is given twice")
        out[name] = sigma
    if not out:
        raise DifffunInputError("noise: give at least one channel=sigma")
    return out


def synthetic_log(
    solution,
    noise: dict[str, float] | None = None,
    *,
    channels=None,
    seed: int = 0,
    name: str = "synthetic",
) -> Log:
    """A log from a simulated run, with white Gaussian noise added per channel.

    Args:
        solution: a single (not batched) :class:`~difffun.Solution`.
        noise: channel -> standard deviation (SI units); channels not named are exact.
        channels: the columns to log besides ``t``; default the channels of ``noise``,
            or every column if ``noise`` is empty.
        seed: seed of NumPy's default generator (the same seed gives the same log).
        name: the log's label.
    """
    noise = dict(noise or {})
    for key in noise:
        if key not in CHANNELS:
            raise DifffunInputError(f"unknown channel {key!r} in noise")
    if channels is None:
        channels = [c for c in CHANNELS if c in noise] if noise else list(CHANNELS)
    cols = solution.columns()
    if cols["t"].ndim != 1:
        raise DifffunInputError("synthetic_log needs a single run, not a batch")
    rng = np.random.default_rng(seed)
    data = {}
    for c in CHANNELS:  # fixed order: the draws do not depend on the order given
        if c in channels:
            y = np.array(cols[c], dtype=float)
            sigma = float(noise.get(c, 0.0))
            data[c] = y + sigma * rng.standard_normal(y.shape) if sigma > 0 else y
    return Log(cols["t"], data, name=name)


def noise_estimate(t, y) -> float:
    """Model-free estimate of the std of white measurement noise in ``y(t)``.

    The second divided differences of y, normalised so that white noise of std s
    gives std s (for even sampling, y[i-1] − 2y[i] + y[i+1] over √6), then their
    robust spread (1.4826 × the median absolute deviation). A smooth signal sampled
    fast contributes almost nothing.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    h = np.diff(t)
    # Divided-difference form, normalised so that white noise of std s gives std s
    # for any spacing (weights of y[i-1], y[i], y[i+1]).
    w0 = 1.0 / (h[:-1] * (h[:-1] + h[1:]))
    w2 = 1.0 / (h[1:] * (h[:-1] + h[1:]))
    w1 = -(w0 + w2)
    d = w0 * y[:-2] + w1 * y[1:-1] + w2 * y[2:]
    d = d / np.sqrt(w0**2 + w1**2 + w2**2)
    mad = np.median(np.abs(d - np.median(d)))
    return float(1.4826 * mad)


# --------------------------------------------------------------------------------------
# Cubic smoothing spline (Reinsch), smoothing parameter by generalised cross-validation
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SplineFit:
    """A natural cubic smoothing spline through knots ``x``.

    Attributes:
        x: the knots (the sample times), s.
        values: f at the knots.
        second: f'' at the knots (0 at both ends: a natural spline).
        lam: the smoothing parameter λ (units s³: the penalty is λ∫f''² dt against
            the plain sum of squared residuals).
        residual_rms: RMS of f − y at the samples.
        effective_dof: trace of the smoother ("hat") matrix.
    """

    x: np.ndarray
    values: np.ndarray
    second: np.ndarray
    lam: float
    residual_rms: float
    effective_dof: float

    def coefficients(self) -> np.ndarray:
        """Local power-basis coefficients, shape (n-1, 4): f = Σ c_k (t - x_i)^k."""
        h = np.diff(self.x)
        f, g = self.values, self.second
        c0 = f[:-1]
        c1 = (f[1:] - f[:-1]) / h - h * (2 * g[:-1] + g[1:]) / 6
        c2 = g[:-1] / 2
        c3 = (g[1:] - g[:-1]) / (6 * h)
        return np.stack([c0, c1, c2, c3], axis=1)

    def integral_coefficients(self) -> np.ndarray:
        """Coefficients (n-1, 5) of the exact antiderivative F with F(x_0) = 0."""
        c = self.coefficients()
        h = np.diff(self.x)
        k = np.arange(1, 5)
        inner = c / k  # F_i(u) = F(x_i) + Σ c_k u^(k+1)/(k+1)
        incr = np.sum(inner * h[:, None] ** k, axis=1)
        start = np.concatenate([[0.0], np.cumsum(incr)[:-1]])
        return np.concatenate([start[:, None], inner], axis=1)

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        """Evaluate f (or its ``nu``-th derivative) with NumPy, inside the knots."""
        c = self.coefficients()
        return _eval_np(self.x, c, np.asarray(t, dtype=float), nu)


def _eval_np(x, c, t, nu):
    """NumPy piecewise polynomial: coefficients c (m, d) or (m, d, K), at times t."""
    x = np.asarray(x)
    c = np.asarray(c)
    i = np.clip(np.searchsorted(x, t, side="right") - 1, 0, len(x) - 2)
    u = t - x[i]
    if c.ndim == 3:
        u = u[:, None]
    out = np.zeros(u.shape if c.ndim == 2 else (u.shape[0], c.shape[2]))
    for k in range(c.shape[1] - 1, nu - 1, -1):
        out = out * u + c[i, k] * (math.factorial(k) / math.factorial(k - nu))
    return out


def _reinsch_matrices(x):
    """Q^T Q (pentadiagonal) and R (tridiagonal) of Reinsch's algorithm, as bands.

    Returns the lower-band storage (3, n-2) of R and of M = Q^T Q, and Q's bands.
    """
    h = np.diff(x)
    r = 1.0 / h
    # Q is n x (n-2): column j (interior knot j+1) has r_j, -(r_j + r_{j+1}), r_{j+1}.
    q0 = r[:-1]
    q1 = -(r[:-1] + r[1:])
    q2 = r[1:]
    m = len(x) - 2
    big_r = np.zeros((3, m))
    big_r[0] = (h[:-1] + h[1:]) / 3
    big_r[1, :-1] = h[1:-1] / 6
    qtq = np.zeros((3, m))
    qtq[0] = q0**2 + q1**2 + q2**2
    # Columns j and j+1 of Q overlap in rows j+1 and j+2:
    # q1_j q0_{j+1} + q2_j q1_{j+1}.
    qtq[1, :-1] = q1[:-1] * q0[1:] + q2[:-1] * q1[1:]
    # Columns j and j+2 overlap in row j+2: q2_j q0_{j+2}.
    qtq[2, :-2] = q2[:-2] * q0[2:]
    return big_r, qtq, (q0, q1, q2)


def _banded_inverse_trace(chol, qtq):
    """tr(B^{-1} M) for B = C C^T (lower banded Cholesky, bandwidth 2) and
    pentadiagonal M, from the five central bands of B^{-1} (Hutchinson & de Hoog 1985).
    """
    d = chol[0]
    l1 = chol[1, :-1] / d[:-1]  # L[i+1, i]
    l2 = chol[2, :-2] / d[:-2]  # L[i+2, i]
    dinv = 1.0 / d**2
    m = d.shape[0]
    s0 = [0.0] * m  # Σ[i, i]
    s1 = [0.0] * m  # Σ[i+1, i]
    s2 = [0.0] * m  # Σ[i+2, i]
    l1l = l1.tolist() + [0.0, 0.0]
    l2l = l2.tolist() + [0.0, 0.0, 0.0]
    dl = dinv.tolist()
    for i in range(m - 1, -1, -1):
        a, b = l1l[i], l2l[i]
        s11 = s0[i + 1] if i + 1 < m else 0.0
        s22 = s0[i + 2] if i + 2 < m else 0.0
        s21 = s1[i + 1] if i + 1 < m else 0.0
        x2 = -a * s21 - b * s22
        x1 = -a * s11 - b * s21
        s0[i] = dl[i] - a * x1 - b * x2
        s1[i] = x1
        s2[i] = x2
    s0 = np.asarray(s0)
    s1 = np.asarray(s1)
    s2 = np.asarray(s2)
    return float(
        np.sum(s0 * qtq[0])
        + 2 * np.sum(s1[:-1] * qtq[1, :-1])
        + 2 * np.sum(s2[:-2] * qtq[2, :-2])
    )


def _solve_spline(x, y, lam, mats, want_trace):
    from scipy.linalg import cho_solve_banded, cholesky_banded

    big_r, qtq, (q0, q1, q2) = mats
    band = big_r + lam * qtq
    chol = cholesky_banded(band, lower=True)
    qty = q0 * y[:-2] + q1 * y[1:-1] + q2 * y[2:]
    gamma = cho_solve_banded((chol, True), qty)
    qg = np.zeros_like(y)
    qg[:-2] += q0 * gamma
    qg[1:-1] += q1 * gamma
    qg[2:] += q2 * gamma
    f = y - lam * qg
    tr = None
    if want_trace:
        tr = len(y) - lam * _banded_inverse_trace(chol, qtq)
    return f, gamma, tr


#: Bounds of the GCV search, u in λ = h³·10^u (h the mean spacing). Below -2 the
#: spline interpolates (cut-off above the Nyquist frequency); above 4·log10(n) it is a
#: straight line through the whole record (cut-off below one cycle per record), so
#: nothing changes beyond either end. The top is also capped at 14: for λ·‖QᵀQ‖/‖R‖
#: beyond ~1e15 the banded factorisation of R + λQᵀQ loses positive definiteness in
#: float64 (the issue's 29,500-row failure was at u = 16).
_GCV_U_MIN = -2.0
_GCV_U_CAP = 14.0


def _gcv_bounds(n: int) -> tuple[float, float]:
    return _GCV_U_MIN, min(_GCV_U_CAP, max(4.0 * math.log10(max(n, 10)), 2.0))


def smoothing_spline(
    t, y, smoothing: float | None = None, *, label: str = "smoothing_spline"
) -> SplineFit:
    """The natural cubic smoothing spline of samples ``y(t)``.

    It minimises Σ (y_i − f(t_i))² + λ ∫ f''(t)² dt (Reinsch 1967), the same criterion
    as ``scipy.interpolate.make_smoothing_spline``. With ``smoothing=None``, λ minimises
    the generalised cross-validation score GCV(λ) = n·RSS / (n − tr A)² (Craven &
    Wahba 1979), with the exact trace of the smoother A from the central bands of a
    banded inverse (Hutchinson & de Hoog 1985): O(n) per λ, searched over λ = h³·10^u
    (h the mean spacing) on a grid then refined.

    The search is bounded: u from −2 (interpolation) to min(14, 4·log10 n) (a straight
    line; higher λ only loses precision). A λ whose banded Cholesky factorisation
    fails (R + λQᵀQ not numerically positive definite), or whose fit or trace is not
    finite, scores GCV = ∞ and is skipped. If every λ of the grid fails, a
    :class:`DifffunInputError` names ``label`` and asks for a fixed λ.

    For evenly spaced samples the spline acts as a low-pass filter with transfer
    1/(1 + λ·h·ω⁴), a half-power angular frequency ω_c = (λ·h)^(-1/4): GCV puts it
    where the signal gives way to the noise.

    Args:
        t: sample times, strictly increasing (at least 5).
        y: samples.
        smoothing: λ in s³ (for the criterion above), or ``None`` for GCV.
        label: what the samples are (a log column), for error messages.

    Returns:
        A :class:`SplineFit`.

    Raises:
        DifffunInputError: fewer than 5 samples, a bad ``smoothing``, no λ of the GCV
            search that can be factorised, or a given λ that cannot.
    """
    from scipy.optimize import minimize_scalar

    x = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = x.shape[0]
    if n < 5 or y.shape != x.shape:
        raise DifffunInputError("smoothing_spline needs at least 5 samples of t and y")
    mats = _reinsch_matrices(x)
    h = (x[-1] - x[0]) / (n - 1)

    if smoothing is None:
        u_lo, u_hi = _gcv_bounds(n)

        def gcv(u):
            lam = h**3 * 10.0**u
            try:
                f, _, tr = _solve_spline(x, y, lam, mats, True)
            except np.linalg.LinAlgError:
                return math.inf
            rss = float(np.sum((y - f) ** 2))
            if not (math.isfinite(rss) and math.isfinite(tr) and 0.0 < tr <= n):
                return math.inf
            return n * rss / max(n - tr, 1e-12) ** 2

        grid = np.arange(u_lo, u_hi + 1e-9, 1.0)  # the old unit grid, capped
        if grid[-1] < u_hi - 1e-9:
            grid = np.append(grid, u_hi)
        scores = np.array([gcv(u) for u in grid])
        if not np.any(np.isfinite(scores)):
            raise DifffunInputError(
                f"{label}: the smoothing spline's GCV search failed for every λ in "
                f"[{h**3 * 10**u_lo:.3g}, {h**3 * 10**u_hi:.3g}] s^3 (the banded "
                "factorisation of R + λQᵀQ is not positive definite at these "
                f"{n} samples); give a fixed smoothing λ (identify(smoothing=...), "
                "difffun identify --smoothing)"
            )
        k = int(np.argmin(scores))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        res = minimize_scalar(
            gcv, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3}
        )
        u = float(res.x) if res.fun <= scores[k] else float(grid[k])
        lam = h**3 * 10.0**u
    else:
        lam = float(smoothing)
        if not (math.isfinite(lam) and lam >= 0):
            raise DifffunInputError(
                f"smoothing (λ, s^3) must be >= 0; got {smoothing!r}"
            )
    try:
        f, gamma, tr = _solve_spline(x, y, lam, mats, True)
    except np.linalg.LinAlgError:
        raise DifffunInputError(
            f"{label}: the smoothing λ = {lam:.3g} s^3 is too large for {n} samples "
            "(R + λQᵀQ is not positive definite in float64); give a smaller λ"
        ) from None
    second = np.concatenate([[0.0], gamma, [0.0]])
    return SplineFit(
        x=x,
        values=f,
        second=second,
        lam=lam,
        residual_rms=float(np.sqrt(np.mean((y - f) ** 2))),
        effective_dof=float(tr),
    )


# --------------------------------------------------------------------------------------
# JAX-side piecewise polynomials: the rebuilt inputs
# --------------------------------------------------------------------------------------


def _horner(c, u, nu: int):
    """Σ_k c[..., k] d^nu/du^nu u^k, for local coefficients c (..., K)."""
    out = jnp.zeros_like(u)
    for k in range(c.shape[-1] - 1, nu - 1, -1):
        out = out * u + c[..., k] * (math.factorial(k) // math.factorial(k - nu))
    return out


def _locate(breaks, t):
    # "compare_all": one vectorised comparison, far cheaper to trace and compile than
    # the default binary-search loop, and fast enough for a few thousand knots.
    i = jnp.searchsorted(breaks, t, side="right", method="compare_all") - 1
    i = jnp.clip(i, 0, breaks.shape[0] - 2)
    return i, t - breaks[i]


def correction_basis(t_end: float, spacing: float, *, integrate: bool):
    """Cubic B-splines on uniform knots over [0, t_end], as local polynomials.

    Returns ``(breaks, basis)`` with basis of shape (M, 4, K) (or (M, 5, K) with
    ``integrate``: the antiderivatives from t = 0): on interval j the k-th function is
    Σ_m basis[j, m, k]·(t − breaks[j])^m. M = round(t_end/spacing) intervals, K = M + 3
    functions (clamped ends, so the basis spans every cubic spline on these knots).
    """
    from scipy.interpolate import BSpline

    m = max(1, int(round(t_end / spacing)))
    tau = np.linspace(0.0, t_end, m + 1)
    knots = np.r_[[0.0] * 3, tau, [t_end] * 3]
    k_count = m + 3
    basis = np.zeros((m, 5 if integrate else 4, k_count))
    for k in range(k_count):
        e = np.zeros(k_count)
        e[k] = 1.0
        b = BSpline(knots, e, 3)
        ders = [b(tau[:-1], nu=j) for j in range(4)]
        if integrate:
            ib = b.antiderivative()
            basis[:, 0, k] = ib(tau[:-1]) - ib(0.0)
            for j in range(4):
                basis[:, j + 1, k] = ders[j] / math.factorial(j + 1)
        else:
            for j in range(4):
                basis[:, j, k] = ders[j] / math.factorial(j)
    return tau, basis


def _no_correction(integrate: bool):
    return np.array([0.0, 1.0]), np.zeros((1, 5 if integrate else 4, 0))


def _poly_at(breaks, coefs_of, t, nu):
    """Piecewise polynomial (coefficients of interval i: coefs_of(i)) at t, clamped."""
    # where(), not clip(): clip splits the time derivative 50/50 at the ends.
    t = jnp.where(t < breaks[0], breaks[0], jnp.where(t > breaks[-1], breaks[-1], t))
    i, u = _locate(breaks, t)
    return _horner(coefs_of(i), u, nu)


class SmoothingSplineLaw(AbstractMotionLaw):
    """Capstan rim motion RΘ(t) rebuilt from a log, for prescribed capstan kinematics.

    The angle Θ is a piecewise quartic: the exact integral of a cubic smoothing spline
    of the logged capstan speed (:meth:`from_speed`), or a cubic smoothing spline of the
    logged angle (:meth:`from_angle`). Speed, acceleration and jerk are the spline's
    exact derivatives, so the noise is filtered once and never differentiated.

    On top of it the law carries an optional *input correction*: a speed correction
    δΘ̇(t) = Σ_k corr_k·B_k(t) on coarse cubic B-splines (integrated exactly for the
    angle). :func:`identify` fits ``corr`` together with the physical parameters, so
    the error that the smoothed speed keeps at low frequencies (its integral, the
    angle, wanders like a random walk) is estimated from every logged channel instead
    of being taken as exact (errors in variables).

    The rim is ``radius·Θ``; :func:`identify` sets ``radius`` to the (possibly fitted)
    ``capstan_radius``. Before t = 0 the base class continues at the initial speed
    ``v0``; after the last sample the law continues at its last speed.

    Attributes:
        breaks: the sample times (knots), s, starting at 0.
        coefs: local power-basis coefficients of Θ per interval, shape (n-1, 5), rad.
        radius: R, m.
        corr_breaks: knots of the correction, s.
        corr_basis: (M, 5, K) local coefficients of the integrated B-splines.
        corr: (K,) correction coefficients, rad/s.
    """

    breaks: Array
    coefs: Array
    radius: Array
    corr_breaks: Array
    corr_basis: Array
    corr: Array

    def __init__(self, breaks, coefs, radius, correction: float | None = None):
        self.breaks = jnp.asarray(breaks, dtype=float)
        self.coefs = jnp.asarray(coefs, dtype=float)
        self.radius = jnp.asarray(radius, dtype=float)
        end = float(np.asarray(breaks)[-1])
        if correction is None:
            cb, basis = _no_correction(True)
        else:
            if not (correction > 0):
                raise DifffunInputError("input correction knot spacing must be > 0 s")
            cb, basis = correction_basis(end, float(correction), integrate=True)
        self.corr_breaks = jnp.asarray(cb)
        self.corr_basis = jnp.asarray(basis)
        self.corr = jnp.zeros(basis.shape[2])

    @classmethod
    def from_speed(cls, t, omega, radius, smoothing=None, correction=None):
        """Smooth the capstan speed Θ̇ (rad/s) and integrate it exactly (Θ(0) = 0).

        ``correction``: knot spacing (s) of the input correction, or ``None``.
        Returns ``(law, SplineFit)``.
        """
        fit = smoothing_spline(t, omega, smoothing, label="capstan_speed")
        return cls(fit.x, fit.integral_coefficients(), radius, correction), fit

    @classmethod
    def from_angle(cls, t, theta, radius, smoothing=None, correction=None):
        """Smooth the capstan angle Θ (rad); shifted so that Θ(0) = 0."""
        fit = smoothing_spline(t, theta, smoothing, label="capstan_angle")
        c = fit.coefficients()
        c = np.concatenate([c, np.zeros((c.shape[0], 1))], axis=1)
        c[:, 0] -= fit.values[0]
        return cls(fit.x, c, radius, correction), fit

    @property
    def n_correction(self) -> int:
        """Number of input-correction coefficients K."""
        return int(self.corr.shape[0])

    def samples(self, ts):
        """Θ, Θ̇, Θ̈ at times ``ts`` inside the log, with NumPy: the smoothed part (3, n)
        and the correction's basis functions (3, n, K), so that the law's values are
        ``base + corr_samples @ corr``. (The fit observes the model at the log times
        from these, without evaluating the spline in the compiled graph.)"""
        ts = np.asarray(ts, dtype=float)
        base = np.stack([_eval_np(self.breaks, self.coefs, ts, nu) for nu in range(3)])
        corr = np.stack(
            [_eval_np(self.corr_breaks, self.corr_basis, ts, nu) for nu in range(3)]
        )
        return base, corr

    def _inside(self, t, nu):
        base = _poly_at(self.breaks, lambda i: self.coefs[i], t, nu)
        corr = _poly_at(
            self.corr_breaks, lambda i: self.corr_basis[i] @ self.corr, t, nu
        )
        return base + corr

    def angle(self, t, nu: int = 0):
        """Θ or its ``nu``-th time derivative at t ≥ 0 (last speed held after)."""
        t = jnp.asarray(t, dtype=float)
        end = self.breaks[-1]
        inside = self._inside(jnp.where(t > end, end, t), nu)
        if nu == 0:
            after = self._inside(end, 0) + self._inside(end, 1) * (t - end)
        elif nu == 1:
            after = self._inside(end, 1) + 0.0 * t
        else:
            after = 0.0 * t
        return jnp.where(t > end, after, inside)

    def profile(self, t, v0) -> Kinematics:
        r = self.radius
        return Kinematics(
            position=r * self.angle(t, 0),
            speed=r * self.angle(t, 1),
            acceleration=r * self.angle(t, 2),
            jerk=r * self.angle(t, 3),
        )

    def end_time(self, v0):
        return self.breaks[-1] + 0.0 * jnp.asarray(v0, dtype=float)

    def breakpoints(self, v0):
        # The angle is C³ inside (a natural cubic spline of the speed, integrated):
        # nothing for the solver to step onto.
        return jnp.zeros((0,)) + 0.0 * jnp.asarray(v0, dtype=float)


class SmoothedTorque(eqx.Module):
    """The motor torque M(t) (N m) rebuilt from a log by a cubic smoothing spline, as a
    torque function ``f(t, state, params)`` for :class:`~difffun.MotorTorque`, plus an
    optional input correction Σ_k corr_k·B_k(t) on coarse cubic B-splines (fitted by
    :func:`identify`). Held at its end values outside the log.

    Attributes:
        breaks: the sample times, s. coefs: (n-1, 4) local coefficients, N m.
        corr_breaks, corr_basis (M, 4, K), corr (K,): the correction, N m.
    """

    breaks: Array
    coefs: Array
    corr_breaks: Array
    corr_basis: Array
    corr: Array

    def __init__(self, breaks, coefs, correction: float | None = None):
        self.breaks = jnp.asarray(breaks, dtype=float)
        self.coefs = jnp.asarray(coefs, dtype=float)
        end = float(np.asarray(breaks)[-1])
        if correction is None:
            cb, basis = _no_correction(False)
        else:
            if not (correction > 0):
                raise DifffunInputError("input correction knot spacing must be > 0 s")
            cb, basis = correction_basis(end, float(correction), integrate=False)
        self.corr_breaks = jnp.asarray(cb)
        self.corr_basis = jnp.asarray(basis)
        self.corr = jnp.zeros(basis.shape[2])

    @classmethod
    def from_samples(cls, t, torque, smoothing=None, correction=None):
        """Smooth torque samples (N m); returns ``(SmoothedTorque, SplineFit)``."""
        fit = smoothing_spline(t, torque, smoothing, label="motor_torque")
        return cls(fit.x, fit.coefficients(), correction), fit

    @property
    def n_correction(self) -> int:
        return int(self.corr.shape[0])

    def samples(self, ts):
        """M at ``ts`` (NumPy): smoothed part (1, n), correction basis (1, n, K)."""
        ts = np.asarray(ts, dtype=float)
        base = _eval_np(self.breaks, self.coefs, ts, 0)[None]
        corr = _eval_np(self.corr_breaks, self.corr_basis, ts, 0)[None]
        return base, corr

    def __call__(self, t, state=None, params=None):
        t = jnp.asarray(t, dtype=float)
        base = _poly_at(self.breaks, lambda i: self.coefs[i], t, 0)
        corr = _poly_at(
            self.corr_breaks, lambda i: self.corr_basis[i] @ self.corr, t, 0
        )
        return base + corr
