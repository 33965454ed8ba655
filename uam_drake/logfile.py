"""Self-describing ``log.npz`` files, readable with numpy alone.

Every data array ``NAME`` in a log is stored beside a string array
``NAME.columns`` that names the entries of its axis 1 (units in brackets,
e.g. ``"x [m]"``); a 1-D array (one value per sample) has one column, the
quantity itself. An array with more than two axes names axis 1 in
``NAME.columns`` and describes all its axes in ``NAME.axes`` (e.g.
``"sample, point, (u, v) [px]"``). The key ``format`` holds
:data:`LOG_FORMAT`. Nothing needs pickling::

    log = np.load("log.npz")
    t = log["time"]
    names = list(log["camera_error.columns"])
    ex = log["camera_error"][:, names.index("x [m]")]
"""

from pathlib import Path

import numpy as np

LOG_FORMAT = "uam_drake log 1"
COLUMNS = ".columns"
AXES = ".axes"


def Columns(prefix: str, names) -> list[str]:
    """``[f"{prefix}{n}" for n in names]``: a helper for column lists."""
    return [f"{prefix}{n}" for n in names]


def LogArrays(arrays: dict, columns: dict, axes: dict = None) -> dict:
    """The npz entries of ``arrays`` with their ``.columns`` (and
    ``.axes``) arrays. Raises ValueError when an array has no column names
    or their count does not match its axis 1, so a log cannot be written
    undocumented."""
    axes = axes or {}
    out = {"format": np.array(LOG_FORMAT)}
    for name, value in arrays.items():
        value = np.asarray(value)
        if name not in columns:
            raise ValueError(f"log array '{name}' has no column names")
        names = [str(c) for c in columns[name]]
        width = 1 if value.ndim <= 1 else value.shape[1]
        if len(names) != width:
            raise ValueError(
                f"log array '{name}' of shape {value.shape} has "
                f"{len(names)} column names, axis 1 has {width}")
        if value.ndim > 2 and name not in axes:
            raise ValueError(f"log array '{name}' of shape {value.shape} "
                             "needs an axes description")
        out[name] = value
        out[name + COLUMNS] = np.array(names, dtype=str)
        if name in axes:
            out[name + AXES] = np.array(str(axes[name]))
    return out


def SaveLog(path, arrays: dict, columns: dict, axes: dict = None) -> Path:
    """Writes ``arrays`` (name → array) with their column names to the
    compressed npz ``path`` (see :func:`LogArrays`)."""
    path = Path(path)
    np.savez_compressed(path, **LogArrays(arrays, columns, axes))
    return path


def LoadLog(path) -> tuple[dict, dict]:
    """Reads a log written by :func:`SaveLog`: returns ``(arrays,
    columns)``, name → array and name → list of column names."""
    with np.load(path, allow_pickle=False) as data:
        keys = list(data.keys())
        arrays = {k: data[k] for k in keys
                  if not k.endswith((COLUMNS, AXES)) and k != "format"}
        columns = {k: list(data[k + COLUMNS]) for k in arrays
                   if k + COLUMNS in keys}
    return arrays, columns
