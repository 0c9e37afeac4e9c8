"""The core shared by both log formats ("sgcmg-log/1" and "axis-log/1"): errors, files, CSV cells.

A log of either format is ``NAME.csv`` (UTF-8; one header row of unit-carrying column names, then
one row of plain decimal numbers per sample) plus a JSON sidecar ``NAME.json`` next to it
(docs/log_format.md).  This module holds what the formats share and nothing format-specific:

* the error types :class:`LogError` and :class:`LogWarning`;
* files: the (csv, json) pair of a path, reading bytes, SHA-256, the overwrite guard, atomic writes;
* the CSV table: strict header and row syntax, number cells (one plain finite decimal number each);
* nearest-name hints for misspelt columns (from the schema layer, ``_schema``).

The sidecar (strict JSON and its declarative schema) is ``_sidecar``.

Nothing here imports a format module: both formats build on this one (no import circle).  Reading
needs only NumPy and the standard library; writing imports ``sgcmg_jax.atomic_write_text`` lazily.
"""

from __future__ import annotations

import csv
import hashlib
import io
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple, overload

import numpy as np

from .._schema import NUMBER, is_finite_number, is_number, nearest

__all__ = [
    "LogError",
    "LogWarning",
    "Table",
    "file_sha256",
    "sha256_hex",
    "resolve",
    "read_bytes",
    "NUMBER",
    "bad_cell",
    "read_table",
    "is_number",
    "is_finite_number",
    "nearest",
    "first",
    "fmt",
    "readonly",
    "float_cells",
    "csv_text",
    "refuse_overwrite",
    "checked_before_writing",
    "write_pair",
]


# --------------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------------


class LogError(ValueError):
    """A log file is malformed.  ``str(err)`` is ``PATH[, line N][, column NAME]: problem\\n  Fix: ...``.

    Args:
        path: the file (stored as str).
        problem: what is wrong.
        fix: what to do about it.
        line: 1-based line in the file (header = 1), or None.
        column: column name; for a sidecar JSON syntax error the character column; or None.

    Attributes:
        path: the file (str).
        line: 1-based line in the file (header = 1), or None.
        column: column name; for a sidecar JSON syntax error the character column; or None.
        problem: what is wrong.
        fix: what to do about it.
    """

    def __init__(self, path, problem: str, fix: str, *, line: int | None = None, column=None):
        self.path = os.fspath(path)
        self.line = line
        self.column = column
        self.problem = problem
        self.fix = fix
        where = [self.path]
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column}")
        super().__init__(f"{', '.join(where)}: {problem}\n  Fix: {fix}")

    def __reduce__(self):  # picklable (multiprocessing) despite the keyword-only fields
        return (_rebuild_log_error, (self.path, self.problem, self.fix, self.line, self.column))


def _rebuild_log_error(path, problem, fix, line, column):
    return LogError(path, problem, fix, line=line, column=column)


class LogWarning(UserWarning):
    """A log is loadable but something in it looks suspicious (for instance rad/s labelled rpm)."""


# --------------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------------


def first(mask: np.ndarray) -> int | None:
    """Index of the first True, or None."""
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def fmt(x: float) -> str:
    return f"{x:.6g}"


@overload
def readonly(a: np.ndarray) -> np.ndarray: ...
@overload
def readonly(a: None) -> None: ...
def readonly(a: np.ndarray | None) -> np.ndarray | None:
    """Mark an array read-only (a loaded log is immutable); None passes through."""
    if a is not None:
        a.setflags(write=False)
    return a


def _line_of_offset(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, offset) + 1


def _decode(path: Path, data: bytes, what: str, fix_bytes: str, fix_empty: str, *, empty: str | None = None) -> str:
    """``data`` as text (UTF-8, a BOM dropped); a clear error for undecodable bytes or no content."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise LogError(
            path,
            f"{what} is not UTF-8 text (undecodable byte at offset {e.start})",
            fix_bytes,
            line=_line_of_offset(data, e.start),
        ) from None
    if not text.strip():
        raise LogError(path, empty or f"{what} is empty", fix_empty)
    return text


# --------------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------------


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes.

    Args:
        path: the file.

    Returns:
        The 64-character lowercase hex digest.
    """
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def sha256_hex(data: bytes) -> str:
    """Hex SHA-256 of bytes already read (a loaded log records the bytes it parsed)."""
    return hashlib.sha256(data).hexdigest()


def resolve(path) -> tuple[Path, Path]:
    """(csv, json) paths for a .csv path, a .json path or a stem."""
    p = Path(os.fspath(path))
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return p, p.with_suffix(".json")
    if suffix == ".json":
        return p.with_suffix(".csv"), p
    return Path(str(p) + ".csv"), Path(str(p) + ".json")


def read_bytes(path: Path, what: str, fix: str) -> bytes:
    """The whole file; a folder, a missing file or an unreadable one raises :class:`LogError`."""
    if path.is_dir():
        raise LogError(path, f"{what} is a folder, not a file", "pass the log's .csv file (or use load_logs(folder))")
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except FileNotFoundError:
        raise LogError(path, f"{what} not found", fix) from None
    except OSError as e:
        raise LogError(
            path, f"cannot read {what}: {e.strerror or e}", "check the path and the file's permissions"
        ) from None


def refuse_overwrite(paths: Iterable[Path], overwrite: bool, writer: str) -> None:
    """``FileExistsError`` when a file exists and ``overwrite`` is false: a log is never replaced silently."""
    if overwrite:
        return
    for p in paths:
        if os.path.lexists(p):
            raise FileExistsError(
                f"{p} already exists; {writer} does not overwrite logs. Fix: choose "
                "another name, delete the old files, or pass overwrite=True"
            )


def checked_before_writing(parse: Callable[[], Any], writer: str):
    """Run a format's loader on the bytes about to be written; its LogError says nothing was written."""
    try:
        return parse()
    except LogError as e:
        fix = e.fix + f" ({writer} checks the data before writing; nothing was written)"
        raise LogError(e.path, e.problem, fix, line=e.line, column=e.column) from None


def write_pair(cpath: Path, csv_content: str, jpath: Path, json_content: str) -> None:
    """Write the CSV, then the sidecar, each atomically (a log file is either absent or complete)."""
    from sgcmg_jax import atomic_write_text  # lazy: reading logs needs only NumPy

    atomic_write_text(cpath, csv_content)
    atomic_write_text(jpath, json_content)


# --------------------------------------------------------------------------------------------------
# CSV: the table of numbers
# --------------------------------------------------------------------------------------------------

_NAN_TEXT = {"nan", "+nan", "-nan", "na", "n/a", "null", "none"}
_INF_TEXT = {"inf", "+inf", "-inf", "infinity", "+infinity", "-infinity"}


def bad_cell(cpath: Path, line: int, column: str, cell: str) -> LogError:
    """The error for a cell that is not a plain number (NaN, inf, empty, text), naming what it reads."""
    s = cell.strip().lower()
    if s in _NAN_TEXT:
        return LogError(
            cpath,
            f"missing value (NaN): the cell reads {cell!r}",
            "every cell must hold a finite number: drop the row (the time step must stay "
            "uniform, so re-record or cut the log there) or fill the value in",
            line=line,
            column=column,
        )
    if s in _INF_TEXT:
        return LogError(
            cpath,
            f"infinite value: the cell reads {cell!r}",
            "every cell must hold a finite number: fix the value (a sensor overflow?)",
            line=line,
            column=column,
        )
    if not s:
        return LogError(
            cpath, "empty cell", "every cell must hold a number: fill it in or remove the row", line=line, column=column
        )
    extra = ""
    if "," in cell or ";" in cell:
        extra = " (decimal comma or wrong delimiter?)"
    return LogError(
        cpath,
        f"not a number: the cell reads {cell!r}{extra}",
        "write plain decimal numbers with a '.' decimal point (e.g. 0.0125 or 1.25e-2), "
        "no units, quotes or thousands separators",
        line=line,
        column=column,
    )


class Table(NamedTuple):
    """A parsed CSV: header ``names``, float64 ``values`` and raw ``cells`` per column, file ``lines``."""

    names: list[str]
    values: dict[str, np.ndarray]
    cells: dict[str, list[str]]
    lines: np.ndarray  # the 1-based file line of each row (int64): messages name the true line


def read_table(cpath: Path, data: bytes, *, example: str, check_names: Callable[[list[str]], None]) -> Table:
    """Parse a log's CSV bytes strictly; every problem raises :class:`LogError` with line and column.

    ``example``: a header row of the format, quoted in fixes.  ``check_names(names)``: the format's
    own header rules (allowed and required columns), called after the generic ones (a header row,
    comma-separated, no empty or repeated names).  Rows: one cell per column, no empty line between
    rows (trailing empty lines are allowed), every cell a plain finite decimal number.
    """
    text = _decode(
        cpath,
        data,
        "the file",
        "save the log as plain UTF-8 (or ASCII) CSV",
        f"write a header row (e.g. {example}) and the data rows",
    )
    if "\x00" in text:
        raise LogError(
            cpath,
            "the file contains NUL bytes (binary data?)",
            "export the log as plain text CSV",
            line=text.count("\n", 0, text.index("\x00")) + 1,
        )

    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        header = next(reader)
    except csv.Error as e:
        raise _csv_syntax(cpath, e, 1) from None
    names = [c.strip() for c in header]
    _check_header_syntax(cpath, names, example)
    check_names(names)
    cells, lines = _read_rows(cpath, reader, names)
    if not lines:
        raise LogError(
            cpath, "the file has a header but no data rows", "add the logged samples below the header", line=2
        )
    values = _numbers(cpath, names, cells, lines)
    return Table(names, values, {n: cells[j] for j, n in enumerate(names)}, np.asarray(lines, dtype=np.int64))


def _csv_syntax(cpath: Path, e: csv.Error, line: int) -> LogError:
    return LogError(
        cpath, f"CSV syntax error: {e}", "check the quoting on that line (plain numbers need no quotes)", line=line
    )


def _check_header_syntax(cpath: Path, names: list[str], example: str) -> None:
    header_fix = f"the first line must be the header, e.g. {example}"
    if not names:
        raise LogError(cpath, "the first line is empty", f"remove the empty line(s) at the top: {header_fix}", line=1)
    if len(names) == 1 and any(d in names[0] for d in (";", "\t", "|")):
        raise LogError(cpath, f"the header {names[0]!r} is not comma-separated", "use ',' as the delimiter", line=1)
    if all(NUMBER.fullmatch(n) for n in names):
        raise LogError(
            cpath,
            "the first line looks like data, not a header row of column names",
            f"insert a header row: {header_fix}",
            line=1,
        )
    for k, n in enumerate(names):
        if not n:
            raise LogError(
                cpath,
                f"header cell {k + 1} is empty (a column without a name)",
                "name the column or remove it (and a trailing comma, if any)",
                line=1,
            )
    seen: dict[str, int] = {}
    for k, n in enumerate(names):
        if n in seen:
            raise LogError(
                cpath,
                f"duplicate column name: {n!r} is both header cell {seen[n] + 1} and {k + 1}",
                "keep one of the two columns (each quantity once)",
                line=1,
                column=n,
            )
        seen[n] = k


def _read_rows(cpath: Path, reader, names: list[str]) -> tuple[list[list[str]], list[int]]:
    ncol = len(names)
    cells: list[list[str]] = [[] for _ in names]
    lines: list[int] = []
    blank_line = None
    prev_line = reader.line_num
    rows = iter(reader)
    while True:
        try:
            row = next(rows)
        except StopIteration:
            break
        except csv.Error as e:  # the failing row starts on the line after the last row read
            raise _csv_syntax(cpath, e, prev_line + 1) from None
        line = prev_line + 1
        prev_line = reader.line_num
        if not row:
            if blank_line is None:
                blank_line = line
            continue
        if blank_line is not None:
            raise LogError(
                cpath,
                "empty line in the middle of the data",
                "remove the empty line (only trailing empty lines are allowed)",
                line=blank_line,
            )
        if len(row) != ncol:
            hint = " (a trailing comma?)" if len(row) > ncol and row[-1].strip() == "" else ""
            raise LogError(
                cpath,
                f"the row has {len(row)} cells but the header has {ncol} columns ({', '.join(names)}){hint}",
                "give every row exactly one value per header column, separated by commas",
                line=line,
            )
        for j, c in enumerate(row):
            cells[j].append(c)
        lines.append(line)
    return cells, lines


def _numbers(cpath: Path, names: list[str], cells: list[list[str]], lines: list[int]) -> dict[str, np.ndarray]:
    # Strict syntax first (so that '1_0', 'nan', '' are reported with their text; float() would take
    # some of them), the first bad cell in file order; then finite (1e999 parses but overflows).
    first_bad = None  # (row index, column index)
    for j, col in enumerate(cells):
        match = NUMBER.fullmatch
        for i, c in enumerate(col):
            if first_bad is not None and i >= first_bad[0]:
                break
            if match(c) is None:
                first_bad = (i, j)
                break
    if first_bad is not None:
        i, j = first_bad
        raise bad_cell(cpath, lines[i], names[j], cells[j][i])
    values: dict[str, np.ndarray] = {}
    first_inf = None
    for j, name in enumerate(names):
        arr = np.array(cells[j], dtype=np.float64)
        k = first(~np.isfinite(arr))
        if k is not None and (first_inf is None or k < first_inf[0]):
            first_inf = (k, j)
        values[name] = arr
    if first_inf is not None:
        i, j = first_inf
        raise LogError(
            cpath,
            f"the number {cells[j][i].strip()!r} overflows to infinity",
            "write a finite float64 value (|x| < 1.8e308)",
            line=lines[i],
            column=names[j],
        )
    return values


def float_cells(a) -> list[str]:
    """Cells for a float column: ``repr`` is the shortest text that reads back to the same float64."""
    return [repr(float(x)) for x in np.asarray(a, dtype=np.float64).reshape(-1).tolist()]


def csv_text(columns: Mapping[str, Sequence[str]]) -> str:
    """The CSV text of columns of cells: the header row, then one row per sample, ``\\n`` line ends."""
    return ",".join(columns) + "\n" + "".join(",".join(r) + "\n" for r in zip(*columns.values()))
