"""Reading a study folder written by `diffeoflow sweep`."""
from __future__ import annotations

import csv
import os
import stat
from typing import List


# Columns that are text even when they look like numbers (a point's hash).
_TEXT_COLUMNS = {"study", "point", "status"}


def _value(key: str, text: str):
    if key in _TEXT_COLUMNS:
        return text
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read(folder, frame: bool = False):
    """The study's table (folder/table.csv) as one dict per point, numbers
    parsed; a pandas DataFrame when frame is true (pandas must be installed)."""
    path = os.path.join(os.fspath(folder), "table.csv")
    try:
        mode = os.stat(path).st_mode
    except OSError as error:
        raise FileNotFoundError(f"{path}: no study table ({error.strerror})") from None
    if not stat.S_ISREG(mode):
        raise ValueError(f"{path}: not a regular file")
    with open(path, newline="", encoding="utf-8") as handle:
        rows: List[dict] = [{key: _value(key, value) for key, value in row.items()}
                            for row in csv.DictReader(handle)]
    if frame:
        try:
            import pandas
        except ImportError:
            raise ImportError("sweep.read(frame=True) needs pandas; without it, rows are dicts") from None
        return pandas.DataFrame(rows)
    return rows
