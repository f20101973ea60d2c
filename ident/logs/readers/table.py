"""Reader for tabular flight data (CSV or Parquet) through a column map.

A :class:`TableLayout` names the time column, its unit, and which columns are
which canonical signals (with a scale to SI and the canonical frame). The
NanoBench layout is a preset; users pass their own as a JSON or TOML file::

    [time]
    column = "t"
    unit = "s"            # s, ms, us or ns
    [signals]
    gyro_x = "gx"                             # canonical = column
    gyro_y = { column = "gy", scale = -1.0 }  # with a scale to SI / FRD

or as ``canonical=column[*scale]`` entries (``quadid ingest --map``).
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ident.errors import LogFormatError
from ident.modelio import file_sha256, read_json
from ident.logs.flightlog import FlightLog, LogIssue, LogMeta, make_stream, unique_name
from ident.logs.schema import NANOBENCH_SIGNALS, NANODRONE_SIGNALS, SignalSpec, parse_mapping_entry
from ident.logs.readers.csvtable import head_problem as csv_head_problem
from ident.logs.readers.csvtable import read_csv_table
from ident.logs.readers.timing import drop_out_of_order

#: File suffixes read as Parquet (anything else is CSV text).
PARQUET_SUFFIXES = (".parquet", ".pq")
#: Nanoseconds per unit of a time column.
TIME_UNITS: dict[str, int] = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}


@dataclass(frozen=True)
class TableLayout:
    """How to read a flight table.

    Attributes
    ----------
    time_column
        Name of the time column.
    time_unit
        Its unit, a key of :data:`TIME_UNITS`.
    signals
        Column name -> canonical signal; other columns are kept under their
        own names with unit ``""``.
    name
        Preset name (``"custom"`` for user maps).
    """

    time_column: str
    time_unit: str = "s"
    signals: Mapping[str, SignalSpec] = field(default_factory=dict)
    name: str = "custom"

    def __post_init__(self) -> None:
        if self.time_unit not in TIME_UNITS:
            raise ValueError(f"time unit {self.time_unit!r} is not one of {sorted(TIME_UNITS)}")


def _nanobench_layout() -> TableLayout:
    signals = dict(NANOBENCH_SIGNALS)
    ned = {"x": ("n", 1.0), "y": ("e", -1.0), "z": ("d", -1.0)}
    for axis, (ned_axis, sign) in ned.items():
        signals[f"p{axis}"] = SignalSpec(f"pos_{ned_axis}", sign)
        signals[f"v{axis}"] = SignalSpec(f"vel_{ned_axis}", sign)
    for axis, sign in {"w": 1.0, "x": 1.0, "y": -1.0, "z": -1.0}.items():
        signals[f"q{axis}"] = SignalSpec(f"quat_{axis}", sign)
    for angle, sign in {"roll": 1.0, "pitch": -1.0, "yaw": -1.0}.items():  # Vicon, rad, FLU/ENU
        signals[angle] = SignalSpec(angle, sign)
    return TableLayout("t", "s", signals, "nanobench")


#: Presets, detected by their characteristic columns.
PRESETS: dict[str, TableLayout] = {"nanobench": _nanobench_layout(),
                                   "nanodrone": TableLayout("t", "s", NANODRONE_SIGNALS, "nanodrone")}
_PRESET_MARKERS: dict[str, tuple[str, ...]] = {"nanobench": ("t", "imu_gyro_x", "motor_motor_m1"),
                                               "nanodrone": ("t", "wx", "m1_erpm", "qw")}
_TIME_GUESSES: tuple[tuple[str, str], ...] = (("t_ns", "ns"), ("t", "s"), ("time", "s"), ("timestamp", "s"))


def layout_from_entries(entries: Sequence[str], time_column: str, time_unit: str = "s") -> TableLayout:
    """A layout from ``canonical=column[*scale]`` entries (``--map`` options)."""
    try:
        signals = dict(parse_mapping_entry(e) for e in entries)
        return TableLayout(time_column, time_unit, signals)
    except ValueError as exc:
        raise LogFormatError("<--map>", str(exc)) from None


def load_layout(path: str | Path) -> TableLayout:
    """Read a user layout from a JSON or TOML file (see the module docstring)."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".toml":
            doc = tomllib.loads(path.read_text(encoding="utf-8"))
        else:
            doc = read_json(path, ValueError)
        time = doc.get("time", {})
        signals = {}
        for canonical, spec in doc.get("signals", {}).items():
            column, scale = (spec, 1.0) if isinstance(spec, str) else (spec["column"], float(spec.get("scale", 1.0)))
            col, sig = parse_mapping_entry(f"{canonical}={column}*{scale!r}")
            signals[col] = sig
        return TableLayout(time.get("column", "t"), time.get("unit", "s"), signals)
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError) as exc:
        raise LogFormatError(str(path), f"bad column map ({exc})") from None


def _guess_layout(columns: Sequence[str], path: str) -> TableLayout:
    for name, markers in _PRESET_MARKERS.items():
        if all(m in columns for m in markers):
            return PRESETS[name]
    for column, unit in _TIME_GUESSES:
        if column in columns:
            return TableLayout(column, unit)
    raise LogFormatError(path, f"no time column found (tried {[c for c, _ in _TIME_GUESSES]}); "
                               "give a column map", None)


_INT64_MAX = (1 << 63) - 1
_INT64_MAX_TEXT = str(_INT64_MAX)


def head_problem(head: bytes, path: object = None) -> tuple[str, int] | None:
    """Why ``head`` cannot start a table: a Parquet file without its magic, or a CSV that is not text."""
    if Path(str(path)).suffix.lower() in PARQUET_SUFFIXES:
        return None if head.startswith(b"PAR1") else ("not a Parquet file (no PAR1 magic)", 0)
    return csv_head_problem(head, path)


def _exact_ns(cells: pd.Series, unit: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decimal strings -> (int64 ns, valid mask, in-range mask), without going through float.

    A float64 cannot hold a Unix time in ns exactly (1.7e18 > 2**53), so the
    whole and fractional parts are parsed as integers. A time beyond the
    int64-ns range (about 292 years) is valid but out of range, never wrapped.
    """
    per_unit = TIME_UNITS[unit]
    digits = len(str(per_unit)) - 1          # fractional digits that are still >= 1 ns
    text = cells.astype(str).str.strip()
    valid = text.str.fullmatch(r"[+-]?(\d+\.?\d*|\.\d+)").fillna(False).to_numpy(dtype=bool)
    text = text.where(valid, "0")
    sign = np.where(text.str.startswith("-"), -1, 1)
    parts = text.str.lstrip("+-").str.partition(".")
    whole_text = parts[0].str.lstrip("0")
    # whole parts beyond int64 are out of range (digit strings of equal length compare as numbers)
    digits_n = whole_text.str.len()
    long = ((digits_n > 19) | ((digits_n == 19) & (whole_text > _INT64_MAX_TEXT))).to_numpy()
    whole_text = whole_text.where(~long & (whole_text != ""), "0")
    whole = whole_text.astype(np.int64).to_numpy()
    frac = parts[2].str.slice(0, digits).str.ljust(digits, "0") if digits else parts[2].str.slice(0, 0)
    frac_i = frac.where(frac != "", "0").astype(np.int64).to_numpy()
    in_range = ~long & (whole <= (_INT64_MAX - frac_i) // per_unit)
    whole = np.where(in_range, whole, 0)
    return sign * (whole * per_unit + np.where(in_range, frac_i, 0)), valid, in_range | ~valid


def parquet_frame(path: str, issues: list[LogIssue]) -> pd.DataFrame:
    """A Parquet file's columns; damaged pandas metadata is ignored and repeated names renamed (both listed in ``issues``)."""
    try:
        table = pq.ParquetFile(path).read()
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogFormatError(path, f"not a readable Parquet file ({exc})") from None
    names: list[str] = []
    for name in table.column_names:
        names.append(unique_name(str(name), set(names)))
    if names != table.column_names:
        issues.append(LogIssue("renamed_column", "repeated column names were renamed <name>#<k>"))
        table = table.rename_columns(names)
    try:
        return table.to_pandas()
    except (pa.ArrowException, ValueError, KeyError, TypeError, IndexError, RecursionError) as exc:
        issues.append(LogIssue("bad_metadata", f"the file's pandas metadata is damaged ({type(exc).__name__}); "
                                               "the columns were read without it"))
    try:
        return table.replace_schema_metadata(None).to_pandas(ignore_metadata=True)
    except (pa.ArrowException, ValueError, TypeError) as exc:
        raise LogFormatError(path, f"not a readable Parquet table ({exc})") from None


def _column_ns(values: pd.Series, unit: str, path: str, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A Parquet time column as (int64 ns, valid mask, in-range mask); numbers, timestamps or decimal text."""
    dtype = values.dtype
    if pd.api.types.is_datetime64_any_dtype(dtype):
        if getattr(dtype, "tz", None) is not None:
            values = values.dt.tz_convert("UTC").dt.tz_localize(None)
        try:
            stamps = values.to_numpy(dtype="datetime64[ns]")
        except (ValueError, OverflowError):
            raise LogFormatError(path, f"time column {name!r} holds timestamps beyond the int64-ns range") from None
        valid = ~np.isnat(stamps)
        return np.where(valid, stamps.astype(np.int64), 0), valid, np.ones(valid.shape, dtype=bool)
    if pd.api.types.is_bool_dtype(dtype):
        raise LogFormatError(path, f"time column {name!r} holds booleans, not times")
    if pd.api.types.is_numeric_dtype(dtype):
        t = values.to_numpy(dtype=np.float64, na_value=np.nan)
        valid = np.isfinite(t)
        if unit == "ns" and pd.api.types.is_integer_dtype(dtype):
            raw = values.to_numpy()
            in_range = raw <= np.uint64(_INT64_MAX) if raw.dtype.kind == "u" else np.ones(raw.shape, bool)
            return np.where(in_range, raw, 0).astype(np.int64), valid, in_range
        scaled = np.where(valid, t, 0.0) * TIME_UNITS[unit]
        in_range = np.abs(scaled) < 2.0**63
        return np.rint(np.where(in_range, scaled, 0.0)).astype(np.int64), valid, in_range | ~valid
    present = values.dropna()
    kinds = sorted({type(v).__name__ for v in present})
    if kinds in ([], ["str"]):
        return _exact_ns(values.fillna(""), unit)
    raise LogFormatError(path, f"time column {name!r} holds {', '.join(kinds)} values, not numbers, timestamps "
                               "or text")


def read(path: str | Path, *, layout: TableLayout | None = None, sha256: str | None = None) -> FlightLog:
    """Read a CSV or Parquet flight table into one stream named after the file.

    Parameters
    ----------
    path
        ``.csv`` or ``.parquet`` file.
    layout
        Column map; default: detect a preset by its columns, else guess the
        time column (``t_ns``, ``t``, ``time``, ``timestamp``) and keep
        every other column unmapped.

    Raises
    ------
    LogFormatError
        On an unreadable file, a missing time column or no valid rows.
    """
    path = str(path)
    issues: list[LogIssue] = []
    if Path(path).suffix.lower() in PARQUET_SUFFIXES:
        frame = parquet_frame(path, issues)
        layout = layout or _guess_layout([str(c) for c in frame.columns], path)
        if layout.time_column not in frame.columns:
            raise LogFormatError(path, f"no time column {layout.time_column!r}")
        t_ns, valid, in_range = _column_ns(frame[layout.time_column], layout.time_unit, path, layout.time_column)
        rows = np.arange(len(frame))
    else:
        with open(path, "rb") as fh:
            head = fh.read(65536)
        header = head.decode("utf-8-sig", errors="replace").splitlines()[:1]
        columns = [c.strip() for c in header[0].split(",")] if header else []
        layout = layout or _guess_layout(columns, path)
        if layout.time_column not in columns:
            raise LogFormatError(path, f"no time column {layout.time_column!r}", 1)
        table = read_csv_table(path, text_columns=(layout.time_column,))
        issues.extend(table.issues)
        frame = table.frame
        t_ns, valid, in_range = _exact_ns(frame[layout.time_column], layout.time_unit)
        rows = table.line_numbers
    bad_time = ~valid
    if bad_time.any():
        issues.append(LogIssue("bad_row", f"{int(bad_time.sum())} row(s) dropped: no valid time "
                                          f"(first at row {rows[bad_time][0]})", int(rows[bad_time][0])))
    beyond = valid & ~in_range
    if beyond.any():
        issues.append(LogIssue("bad_time", f"{int(beyond.sum())} row(s) dropped: time beyond the int64-ns range "
                                           f"(first at row {rows[beyond][0]})", int(rows[beyond][0])))
    good = valid & in_range
    frame, t_ns, rows = frame[good], t_ns[good].astype(np.int64), rows[good]
    keep, issue = drop_out_of_order(t_ns, rows)
    if issue is not None:
        issues.append(issue)
        frame, t_ns = frame[keep], t_ns[keep]
    if len(frame) == 0:
        raise LogFormatError(path, "no valid data rows")
    raw = {str(c): frame[c].to_numpy() for c in frame.columns if c != layout.time_column}
    stream = make_stream(Path(path).stem, t_ns, raw, layout.signals)
    if sha256 is None:
        sha256 = file_sha256(path)
    return FlightLog({stream.name: stream}, LogMeta(path, f"table-{layout.name}", sha256, tuple(issues)))
