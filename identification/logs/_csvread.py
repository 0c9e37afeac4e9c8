"""Reading a DAQ's CSV export: decoding, finding the header and the delimiter, the data rows.

``_decode`` picks the encoding, ``_find_header`` the header line and the delimiter (the first line
holding every mapped column name), ``_read_rows`` the data rows below it as float64 in the source
units, skipping (and recording) units rows, comments, blanks, repeated headers and a footer;
``_reading_report`` says what was detected and skipped.  Every refusal is a ``LogError`` naming the
line and column.
"""

from __future__ import annotations

import csv
import dataclasses
import re
from pathlib import Path
from typing import Any

import numpy as np

from ._csvmapping import CsvMapping
from ._logio import _INF_TEXT, _NAN_TEXT, NUMBER, LogError, nearest, sha256_hex

HEADER_SEARCH_LINES = 200  # how far the header is looked for
_COMMENT = ("#", "%", "//", "!")


def _decode(path: Path, data: bytes) -> tuple[str, str]:
    """(text, encoding): UTF-8 (BOM dropped), UTF-16 with its BOM, else Latin-1 (reported)."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        return data.decode("utf-16"), "UTF-16"
    if b"\x00" in data:
        raise LogError(
            path,
            "the file contains NUL bytes (binary data, or UTF-16 without a byte-order mark?)",
            "export the data as text CSV (UTF-8)",
            line=data.count(b"\n", 0, data.index(b"\x00")) + 1,
        )
    try:
        return data.decode("utf-8-sig"), "UTF-8"
    except UnicodeDecodeError:
        return data.decode("latin-1"), "Latin-1 (not UTF-8)"


def _split(line: str, delim: str) -> list[str]:
    if delim == " ":
        return line.split()
    try:
        return [c.strip() for c in next(csv.reader([line], delimiter=delim))]
    except (csv.Error, StopIteration):
        return [c.strip() for c in line.split(delim)]


def _find_header(path: Path, lines: list[str], m: CsvMapping) -> tuple[int, str, list[str]]:
    """(0-based header line, delimiter, header cells): the first line holding every mapped column name."""
    wanted = [c[0] for c in m.columns.values()]
    delims = [m.delimiter] if m.delimiter else [",", ";", "\t", "|", " "]
    rows = (
        range(m.skip_rows, m.skip_rows + 1) if m.skip_rows is not None else range(min(len(lines), HEADER_SEARCH_LINES))
    )
    best = (-1, 0, ",", [])  # (matches, line, delimiter, cells)
    for i in rows:
        if i >= len(lines):
            break
        for d in delims:
            cells = _split(lines[i], d)
            hits = sum(1 for n in wanted if n in cells)
            if hits == len(wanted):
                return i, d, cells
            if hits > best[0] or (hits == best[0] and len(cells) > len(best[3])):
                best = (hits, i, d, cells)
    hits, i, d, cells = best
    missing = [n for n in wanted if n not in cells]
    shown = [
        f"{n!r}" + (f" (nearest in the line: {nearest(n, cells)!r})" if nearest(n, cells) else "") for n in missing
    ]
    where = (
        f"line {m.skip_rows + 1} (after --skip-rows {m.skip_rows})"
        if m.skip_rows is not None
        else f"the first {min(len(lines), HEADER_SEARCH_LINES)} lines"
    )
    if not lines:
        raise LogError(path, "the file is empty", "export the data again")
    raise LogError(
        path,
        f"no header row holding every mapped column was found in {where}; missing: "
        + ", ".join(shown)
        + (f"; the best candidate, line {i + 1}, holds {', '.join(repr(c) for c in cells[:12])}" if cells else ""),
        "map the columns by their exact header names (case-sensitive, e.g. --time 'Time [ms]:ms'), "
        "give --delimiter if it is unusual, or --skip-rows N when the header is line N+1",
        line=i + 1 if cells else None,
    )


@dataclasses.dataclass
class _Rows:
    values: dict[str, np.ndarray]  # signal -> raw float64 values (source unit)
    cells: dict[str, list[str]]
    lines: np.ndarray  # 1-based file line of each data row
    skipped: dict[str, list[int]]  # kind -> file lines


def _is_number(s: str, dec: str) -> bool:
    return NUMBER.fullmatch(s.replace(",", ".") if dec == "," else s) is not None


def _cell_error(path: Path, line: int, column: str, cell: str, dec: str) -> LogError:
    s = cell.strip().lower()
    if s in _NAN_TEXT or not s:
        what = "empty cell" if not s else f"missing value (NaN): the cell reads {cell!r}"
        return LogError(
            path,
            what,
            "fill the value in; or delete the row and import with --split-gaps (the rows on either side "
            "become separate logs: the format needs a uniform sample period)",
            line=line,
            column=column,
        )
    if s in _INF_TEXT:
        return LogError(
            path,
            f"infinite value: the cell reads {cell!r}",
            "fix the value (a sensor overflow?)",
            line=line,
            column=column,
        )
    if dec == "." and re.fullmatch(r"\s*[+-]?\d+,\d+\s*", cell):
        return LogError(
            path,
            f"not a number: the cell reads {cell!r}, a decimal comma?",
            "pass --decimal , (and --delimiter ';' or the one the file uses)",
            line=line,
            column=column,
        )
    return LogError(
        path,
        f"not a number: the cell reads {cell!r}",
        "clean the cell (plain decimal numbers, no units or thousands separators), or check that the "
        "mapping names the right column",
        line=line,
        column=column,
    )


def _read_rows(path: Path, lines: list[str], h: int, delim: str, header: list[str], m: CsvMapping) -> _Rows:
    """The data rows after the header; skips (and records) units rows, comments, blanks, repeated headers, a footer."""
    idx: dict[str, int] = {}
    for sig, (col, *_rest) in m.columns.items():
        where = [k for k, c in enumerate(header) if c == col]
        if len(where) > 1:
            raise LogError(
                path,
                f"the header has {len(where)} columns named {col!r} (cells {', '.join(str(k + 1) for k in where)})",
                "rename the columns in the export so that each is unique, then map the one you mean",
                line=h + 1,
                column=col,
            )
        idx[sig] = where[0]
    need = max(idx.values()) + 1
    dec = m.decimal
    skipped: dict[str, list[int]] = {"units-row": [], "comment": [], "blank": [], "repeated-header": [], "footer": []}
    rows: list[tuple[int, list[str]]] = []
    pending_text: list[tuple[int, str]] = []  # text rows not yet classified (units row, footer)
    for j in range(h + 1, len(lines)):
        line_no = j + 1
        raw = lines[j]
        s = raw.strip()
        if not s or all(not c for c in _split(raw, delim)):
            skipped["blank"].append(line_no)
            continue
        if s.startswith(_COMMENT) and not _is_number(_split(raw, delim)[0], dec):
            skipped["comment"].append(line_no)
            continue
        cells = _split(raw, delim)
        if cells == header:
            skipped["repeated-header"].append(line_no)
            continue
        mapped = [cells[k] for k in idx.values() if k < len(cells)]
        text_row = not any(_is_number(c, dec) for c in cells) and any(c and c.lower() not in _NAN_TEXT for c in cells)
        if text_row:  # a units row, a footer, or (refused below) text between data rows
            pending_text.append((line_no, raw))
            continue
        if len(cells) < need or (len(cells) > len(header) and any(cells[len(header) :])):
            raise LogError(
                path,
                f"the row has {len(cells)} cells but the header (line {h + 1}) has {len(header)}",
                f"give every row one value per header column, separated by {delim!r}",
                line=line_no,
            )
        missing = [c.lower() in _NAN_TEXT or not c for c in mapped]
        if not any(_is_number(c, dec) for c in mapped) and not all(missing):  # text in the mapped columns
            pending_text.append((line_no, raw))
            continue
        if pending_text:
            if rows:  # text rows between data rows: refuse on the first of them
                ln, text = pending_text[0]
                raise LogError(
                    path,
                    f"a line of text between data rows: {text.strip()[:80]!r}",
                    "delete the line, or mark it as a comment by starting it with '#' (it is then skipped)",
                    line=ln,
                )
            skipped["units-row"].extend(ln for ln, _ in pending_text)
            pending_text = []
        rows.append((line_no, cells))
    skipped["footer"].extend(ln for ln, _ in pending_text)
    if not rows:
        raise LogError(path, "no data rows below the header", "export the samples too", line=h + 2)
    values: dict[str, np.ndarray] = {}
    cells_out: dict[str, list[str]] = {}
    line_arr = np.asarray([ln for ln, _ in rows], dtype=np.int64)
    for sig, k in idx.items():
        col = [cs[k] for _, cs in rows]
        for i, c in enumerate(col):
            if not _is_number(c, dec):
                raise _cell_error(path, int(line_arr[i]), m.columns[sig][0], c, dec)
        text = [c.replace(",", ".") for c in col] if dec == "," else col
        arr = np.array(text, dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise LogError(
                path,
                f"the number {col[i]!r} overflows to infinity",
                "write a finite value",
                line=int(line_arr[i]),
                column=m.columns[sig][0],
            )
        values[sig], cells_out[sig] = arr, col
    return _Rows(values, cells_out, line_arr, {k: v for k, v in skipped.items() if v})


def _reading_report(
    path: Path,
    data: bytes,
    encoding: str,
    lines: list[str],
    h: int,
    delim: str,
    header: list[str],
    rows: _Rows,
    m: CsvMapping,
    said: list[str],
) -> dict[str, Any]:
    """The import report's first entries (the source, its SHA-256, the encoding, delimiter, decimal
    mark and header line; the lines skipped and the columns ignored), its sentences appended to
    ``said``."""
    report: dict[str, Any] = dict(
        source=str(path),
        source_sha256=sha256_hex(data),
        encoding=encoding,
        delimiter=delim,
        delimiter_detected=m.delimiter is None,
        decimal=m.decimal,
        header_line=h + 1,
        lines_before_header=h,
    )
    if encoding != "UTF-8":
        said.append(f"read the file as {encoding}")
    if h:
        junk = [ln for ln in lines[:h] if ln.strip()]
        report["skipped_before_header"] = junk[:10]
        said.append(f"skipped {h} line{'s' if h > 1 else ''} before the header (line {h + 1})")
    said.append(
        f"delimiter {delim!r}" + (" (detected)" if m.delimiter is None else "") + f", decimal mark {m.decimal!r}"
    )
    if rows.skipped:
        report["skipped_lines"] = rows.skipped
        for kind, ls in rows.skipped.items():
            said.append(f"skipped {len(ls)} {kind} line{'s' if len(ls) > 1 else ''} (the first: line {ls[0]})")
    used = {c[0] for c in m.columns.values()}
    ignored = [c for c in header if c and c not in used]
    if ignored:
        report["ignored_columns"] = ignored
        said.append(f"ignored the columns {', '.join(repr(c) for c in ignored)}")
    return report
