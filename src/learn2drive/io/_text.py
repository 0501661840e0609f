"""Small CSV tables with a header line, parsed strictly: errors name the file, line and column.

The phone-log and González readers share this. Tables are a few thousand rows, so clarity of the
error message matters more than parsing speed.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from learn2drive.errors import DataFormatError


def header_line(path: Path) -> list[str]:
    """The column names of a CSV file from its first line only (cheap: for ``detect``)."""
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as f:
            first = f.readline(4096)
    except OSError:
        return []
    return [name.strip() for name in first.strip().split(",")]


def read_table(path: Path, required: Sequence[str]) -> dict[str, np.ndarray]:
    """Read a comma-separated table with a header into ``{column: float64 array}``.

    Columns are found by header name (any order, extra columns ignored); every ``required`` column
    must be present. Blank lines are skipped. A row with the wrong number of fields, or a cell that
    is not a number, raises :class:`DataFormatError` naming the file, line (1-based) and column.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError(path, f"not a text file ({exc.reason} at byte {exc.start})") from None
    lines = [line.removesuffix("\r") for line in text.split("\n")]  # only \n counts as a line break
    if not lines or not lines[0].strip():
        raise DataFormatError(path, "empty file: expected a header line", where="line 1")
    header = [name.strip() for name in lines[0].split(",")]
    missing = [name for name in required if name not in header]
    if missing:
        raise DataFormatError(path, f"missing column(s) {missing}; the header has {header}", where="line 1")
    rows, numbers = [], []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(header):
            raise DataFormatError(path, f"expected {len(header)} fields ({','.join(header)}), got {len(cells)}",
                                  where=f"line {number}")
        rows.append(cells)
        numbers.append(number)
    if not rows:
        raise DataFormatError(path, "no data rows after the header")
    cols = [header.index(name) for name in required]
    cells = np.array(rows, dtype=object)[:, cols]
    try:
        values = cells.astype(np.float64)
    except ValueError as exc:
        raise _bad_cell(path, cells, numbers, required, exc) from None
    return {name: values[:, j] for j, name in enumerate(required)}


def _bad_cell(path: Path, cells: np.ndarray, numbers: list[int], names: Sequence[str],
              exc: ValueError) -> DataFormatError:
    """The error for the first cell that is not a number."""
    for i, row in enumerate(cells):
        for j, cell in enumerate(row):
            try:
                float(cell)
            except ValueError:
                return DataFormatError(path, f"column {names[j]!r} is not a number: {cell.strip()!r}",
                                       where=f"line {numbers[i]}")
    return DataFormatError(path, f"not a numeric table: {exc}")
