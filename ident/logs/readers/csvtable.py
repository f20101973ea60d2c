"""Parsing of numeric CSV tables with row-level recovery, shared by the CSV readers.

What a damaged CSV loses is its damaged rows only, each kind listed once in
the issues with its line numbers:

* a row with the wrong number of fields, or a non-numeric cell in a numeric
  column (``bad_row``);
* a row holding bytes that are not UTF-8 (``bad_encoding``);
* the last row when the file does not end with a line end: the file was cut
  inside it, so its last cell may be cut too (``truncated``);
* a header with empty or repeated names keeps every column, renamed
  ``<name>#<k>`` (``renamed_column``).
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ident.errors import LogFormatError
from ident.logs.flightlog import LogIssue, unique_name

#: A character decoded from a byte that is not UTF-8 (``surrogateescape``).
_UNDECODABLE = re.compile("[\udc80-\udcff]")


@dataclass(frozen=True)
class CsvTable:
    """A parsed CSV table and what was dropped while parsing it.

    Attributes
    ----------
    frame
        One column per header name; numeric columns as float64 or int64,
        columns listed in ``text_columns`` as strings.
    line_numbers
        The 1-based line in the file of each kept row (the header is line 1).
    issues
        One issue per kind of dropped row, with the first offending line.
    """

    frame: pd.DataFrame
    line_numbers: np.ndarray
    issues: tuple[LogIssue, ...]


def head_problem(head: bytes, path: object = None) -> tuple[str, int] | None:
    """Why ``head`` (the first bytes of a file) cannot start a text CSV file, or ``None``."""
    if not head:
        return "empty file or no header line", 0
    nul = head.find(b"\x00")
    return None if nul < 0 else ("not a text (UTF-8) CSV file (NUL byte)", nul)


def _summarise(kind: str, what: str, lines: Sequence[int]) -> LogIssue:
    shown = ", ".join(str(n) for n in lines[:5]) + (", ..." if len(lines) > 5 else "")
    return LogIssue(kind, f"{len(lines)} row(s) dropped: {what} (lines {shown})", int(lines[0]))


def _header(line: str) -> tuple[list[str], list[LogIssue]]:
    """The header's names, empty and repeated ones renamed (and listed)."""
    names: list[str] = []
    taken: set[str] = set()
    renamed = []
    for i, raw in enumerate(h.strip() for h in line.split(",")):
        name = unique_name(raw or f"column{i + 1}", taken)
        if name != raw:
            renamed.append(f"{raw!r} -> {name!r}")
        names.append(name)
        taken.add(name)
    issues = []
    if renamed:
        issues.append(LogIssue("renamed_column", f"header names empty or repeated were renamed: "
                                                 f"{', '.join(renamed[:5])}{', ...' if len(renamed) > 5 else ''}", 1))
    return names, issues


def read_csv_table(path: str | Path, text_columns: Sequence[str] = ()) -> CsvTable:
    """Read a CSV file whose first line is a header, keeping every valid row.

    Rows with the wrong number of fields, rows with a non-numeric cell in a
    numeric column (an empty cell counts as missing, kept as NaN), rows that
    are not UTF-8 and a last row without its line end are dropped and
    reported with their line numbers (see the module docstring).

    Raises
    ------
    LogFormatError
        If the file is empty, not text, or has no header or no data rows.
    """
    path = str(path)
    data = Path(path).read_bytes()
    problem = head_problem(data[:4096])
    if problem is not None:
        raise LogFormatError(path, *problem)
    try:
        text = data.decode("utf-8-sig")
        undecodable = False
    except UnicodeDecodeError:
        text = data.decode("utf-8-sig", errors="surrogateescape")
        undecodable = True
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise LogFormatError(path, "empty file or no header line", 0)
    if undecodable and _UNDECODABLE.search(lines[0]):
        raise LogFormatError(path, "the header line is not UTF-8 text", 1)
    header, issues = _header(lines[0])
    width = len(header)
    numbers = np.arange(2, len(lines) + 1)
    body_lines = lines[1:]
    counts = np.array([line.count(",") + 1 for line in body_lines], dtype=np.int64)
    blank = np.array([not line.strip() for line in body_lines], dtype=bool)
    bad_width = (counts != width) & ~blank
    bad_text = np.zeros(len(body_lines), dtype=bool)
    if undecodable:
        bad_text = np.array([bool(_UNDECODABLE.search(line)) for line in body_lines], dtype=bool)
    cut = np.zeros(len(body_lines), dtype=bool)
    if body_lines and not text.endswith(("\n", "\r")):
        cut[-1] = not blank[-1]
    keep = ~bad_width & ~blank & ~bad_text & ~cut
    if bad_width.any():
        issues.append(_summarise("bad_row", f"expected {width} fields", numbers[bad_width].tolist()))
    if bad_text.any():
        issues.append(_summarise("bad_encoding", "bytes that are not UTF-8", numbers[bad_text].tolist()))
    if cut.any():
        issues.append(LogIssue("truncated", f"the file ends inside line {numbers[-1]} (no line end): "
                                            "its row, which may be cut, was dropped", int(numbers[-1])))
    body = "\n".join(line for line, k in zip(body_lines, keep) if k)
    numbers = numbers[keep]
    raw = pd.read_csv(io.StringIO(body), header=None, names=header, dtype=str, keep_default_na=False,
                      quoting=csv.QUOTE_NONE, skip_blank_lines=False)
    if len(raw) != numbers.size:
        raise LogFormatError(path, f"{numbers.size} rows split into {len(raw)} (an unusual line end?)")
    frame = {}
    bad_cell = np.zeros(len(raw), dtype=bool)
    for name in header:
        cells = raw[name].str.strip()
        if name in text_columns:
            frame[name] = cells
            continue
        values = pd.to_numeric(cells, errors="coerce")
        bad_cell |= (values.isna() & (cells != "")).to_numpy()
        frame[name] = values
    if bad_cell.any():
        issues.append(_summarise("bad_row", "non-numeric cell", numbers[bad_cell].tolist()))
    table = pd.DataFrame(frame)[~bad_cell].reset_index(drop=True)
    if table.empty:
        raise LogFormatError(path, "no valid data rows", 2)
    return CsvTable(table, numbers[~bad_cell], tuple(issues))
