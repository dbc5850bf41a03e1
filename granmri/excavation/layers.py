"""The layer table of an excavation (photo file, height ``z_mm``, shear ``S_mm``), read
and checked by :func:`read_layers`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from granmri.excavation.rig import ExcavationError

__all__ = ["read_layers"]


def read_layers(layers_csv, photo_dir=None) -> pd.DataFrame:
    """Read and check the layer table.

    Parameters
    ----------
    layers_csv : str or Path
        CSV with columns ``photo`` (file name, relative to ``photo_dir``), ``z_mm``
        (layer height above the cell bottom, mm) and optionally ``S_mm`` (total shear,
        mm; empty means: estimate it from the part that moved fully).
    photo_dir : str or Path, optional
        Folder of the photos (default: the CSV's folder).

    Returns
    -------
    pandas.DataFrame
        Columns ``photo``, ``z_mm``, ``S_mm``, ``path``, ``line`` in file order.

    Raises
    ------
    FileNotFoundError
        The table or a listed photo is missing (the message names the line).
    ExcavationError
        A column is missing, a height is not a number, repeated, or out of order (the
        heights must strictly decrease, the excavation order, or strictly increase), or a
        photo beside the listed ones (same folder and file type) is not listed.
    """
    p = Path(layers_csv)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such layer table")
    photo_dir = Path(photo_dir) if photo_dir is not None else p.parent
    try:
        df = pd.read_csv(p, dtype={"photo": str})
    except Exception as exc:  # pandas raises many kinds
        raise ExcavationError(f"{p}: not a CSV table ({exc})") from None
    for col in ("photo", "z_mm"):
        if col not in df.columns:
            raise ExcavationError(f"{p}: missing column {col!r} (need photo, z_mm[, S_mm])")
    if len(df) < 1:
        raise ExcavationError(f"{p}: no layers")
    z = pd.to_numeric(df["z_mm"], errors="coerce").to_numpy(float)
    S = (pd.to_numeric(df["S_mm"], errors="coerce").to_numpy(float) if "S_mm" in df.columns
         else np.full(len(df), np.nan))
    lines = np.arange(len(df)) + 2
    for i in range(len(df)):
        if not np.isfinite(z[i]):
            raw = df["z_mm"].iloc[i]
            what = "is empty" if pd.isna(raw) else f"= {str(raw)!r} is not a number"
            raise ExcavationError(f"{p} line {lines[i]}: z_mm {what}; expected the layer height in mm")
        if np.isfinite(S[i]) and S[i] <= 0:
            raise ExcavationError(f"{p} line {lines[i]}: S_mm = {S[i]} must be > 0")
    seen = {}
    for i in range(len(df)):
        if z[i] in seen:
            raise ExcavationError(f"{p} line {lines[i]}: z_mm = {z[i]:g} repeats line {seen[z[i]]}")
        seen[z[i]] = lines[i]
    if len(df) > 2:
        sign = np.sign(z[1] - z[0])
        for i in range(2, len(df)):
            if np.sign(z[i] - z[i - 1]) != sign:
                order = "decrease" if sign < 0 else "increase"
                raise ExcavationError(
                    f"{p} line {lines[i]}: z_mm = {z[i]:g} is out of order (after {z[i - 1]:g}; "
                    f"the heights must strictly {order} down the table)")
    paths = []
    for i, name in enumerate(df["photo"].astype(str)):
        q = photo_dir / name
        if not q.is_file():
            raise FileNotFoundError(f"{p} line {lines[i]}: photo {q} is listed but missing")
        paths.append(q)
    _check_unlisted(p, paths)
    return pd.DataFrame({"photo": df["photo"].astype(str).to_numpy(), "z_mm": z, "S_mm": S,
                         "path": paths, "line": lines})


def _check_unlisted(table, paths):
    """Refuse photos beside the listed ones (same folder, same file type) that the table
    does not list: a forgotten layer would silently be left out of D(y, z)."""
    listed = {q.resolve() for q in paths}
    unlisted = []
    for folder in sorted({q.parent for q in paths}):
        kinds = {q.suffix.lower() for q in paths if q.parent == folder}
        unlisted += [f for f in sorted(folder.iterdir())
                     if f.is_file() and f.suffix.lower() in kinds and not f.name.startswith(".")
                     and f.resolve() not in listed]
    if unlisted:
        more = f" and {len(unlisted) - 3} more" if len(unlisted) > 3 else ""
        raise ExcavationError(f"{table}: photos in {unlisted[0].parent} are not listed: "
                              f"{', '.join(f.name for f in unlisted[:3])}{more}; add a line per photo "
                              "(photo, z_mm[, S_mm]) or move the photo out of the folder")
