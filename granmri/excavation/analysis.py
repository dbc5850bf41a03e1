"""The whole excavation analysis: a folder of layer photos and its layer table into
D(y, z) (:func:`analyze`, its result :class:`ExcavationResult`)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from granmri.excavation.calibration import LensCheck, lens_check
from granmri.excavation.colours import Palette, classify, learn_palette
from granmri.excavation.layers import read_layers
from granmri.excavation.photos import read_photo
from granmri.excavation.profiles import bin_profile, estimate_shear, estimate_x0, layer_profile, layer_zones
from granmri.excavation.rectify import Rectified, rectify
from granmri.excavation.rig import ExcavationError, Rig, load_rig
from granmri.excavation.stitch import stitch
from granmri.fields import Grid

__all__ = ["ExcavationResult", "analyze"]


@dataclass(frozen=True, eq=False)
class ExcavationResult:
    """Everything :func:`analyze` found.

    Attributes
    ----------
    layers : pandas.DataFrame
        The layer table plus ``x0_mm``, ``S_used_mm``, ``marker_rms_mm``,
        ``marker_max_mm``, ``n_markers``, ``rows_ok``, ``rows_hidden``,
        ``rows_beyond``, ``unknown_fraction``.
    profiles : list of pandas.DataFrame
        Per-row profiles (:func:`layer_profile`), table order.
    binned : list of pandas.DataFrame
        Profiles in y bins (:func:`bin_profile`).
    zones : list of pandas.DataFrame
        Erf fits per layer (:func:`layer_zones`).
    field : xarray.Dataset
        Stitched D(y, z).
    rectified : list of Rectified
        Thumbnails (every ``thumb``-th pixel) of the rectified layers, for figures.
    palette : Palette
    x0 : float
    rig : Rig
    lens : LensCheck
        The lens check of the photo set (:func:`lens_check`).
    warnings : tuple of str
        What the analysis warns about (a lens distortion the rig does not describe).
    """

    layers: pd.DataFrame
    profiles: list[pd.DataFrame]
    binned: list[pd.DataFrame]
    zones: list[pd.DataFrame]
    field: xr.Dataset
    rectified: list[Rectified]
    palette: Palette
    x0: float
    rig: Rig
    lens: LensCheck | None = None
    warnings: tuple[str, ...] = ()


def analyze(photo_dir, layers_csv, *, rig=None, pixel_size=0.1, x0=None, S=None, grid=0.5, window=4.0,
            palette=None, workers=2, progress=False, thumb=2) -> ExcavationResult:
    """Analyse a folder of excavation photos into D(y, z).

    Parameters
    ----------
    photo_dir : str or Path
        Folder of the photos named in the layer table.
    layers_csv : str or Path
        Layer table (:func:`read_layers`).
    rig : Rig or path, optional
        Marker layout and camera; default ``rig.json`` beside the layer table, else in
        ``photo_dir``.
    pixel_size : float
        Rectified pixel size, mm.
    x0 : float, optional
        Stripe boundary before shear, mm; default estimated from the material that did
        not move (:func:`estimate_x0`, over all layers).
    S : float, optional
        Total shear, mm, overriding the table; where neither gives it, estimated from
        the part that moved fully.
    grid : granmri.fields.Grid or float
        Output grid (:func:`stitch`; a float ``g`` is ``Grid(dy=g, dz=g)``); its y cells
        are also the bins of :attr:`ExcavationResult.binned`.  Default y range: 0..W of
        the rig.
    window : float
        Boundary integration window, mm (:func:`layer_profile`).
    palette : Palette, optional
        Default: learned from all layers.
    workers : int
        Threads reading and rectifying photos.
    progress : bool
        Show a progress bar.
    thumb : int
        Keep every ``thumb``-th pixel of the rectified layers in the result.

    Returns
    -------
    ExcavationResult
    """
    grid = Grid.of(grid)
    layers_csv = Path(layers_csv)
    photo_dir = Path(photo_dir)
    if not photo_dir.is_dir():
        raise FileNotFoundError(f"{photo_dir}: no such photo folder")
    table = read_layers(layers_csv, photo_dir)
    if len(table) < 2:
        raise ExcavationError(f"{layers_csv}: need at least 2 layers to stitch, got {len(table)}")
    if rig is None:
        for cand in (layers_csv.parent / "rig.json", photo_dir / "rig.json"):
            if cand.is_file():
                rig = cand
                break
        else:
            raise FileNotFoundError(f"no rig.json beside {layers_csv} or in {photo_dir}: the rig file "
                                    "(marker layout and camera calibration) is needed; name it with --rig "
                                    "(analyze_excavation.py) or rig= (granmri.excavation.analyze)")
    if not isinstance(rig, Rig):
        rig = load_rig(rig)

    def one(i):
        row = table.iloc[i]
        # the sensor's frame (EXIF orientation not applied) is the calibration's frame; a
        # photo rotated by software with a tag that turns it back is read as displayed
        img = read_photo(row["path"], sensor_frame=True)
        if not rig.fits(img.shape):
            shown = read_photo(row["path"])
            img = shown if rig.fits(shown.shape) else img
        return rectify(img, rig, float(row["z_mm"]), pixel_size=pixel_size, name=str(row["path"]))

    from tqdm import tqdm

    rects = [None] * len(table)
    bar = tqdm(total=len(table), desc="rectifying layers", unit="photo", disable=not progress)
    with ThreadPoolExecutor(max_workers=max(1, int(workers))) as ex:
        futs = {ex.submit(one, i): i for i in range(len(table))}
        try:
            for f in as_completed(futs):
                rects[futs[f]] = f.result()
                bar.update(1)
        except BaseException:
            for f in futs:
                f.cancel()
            raise
        finally:
            bar.close()
    lens = lens_check(rects, rig)
    if palette is None:
        palette = learn_palette(rects)
    classes = [classify(r, palette) for r in rects]
    # first pass without x0 to get boundary positions
    raw = [layer_profile(c, r.x, r.y, x0=0.0, S=1.0, window=window) for c, r in zip(classes, rects)]
    all_xb = np.concatenate([p["x_b"].to_numpy() for p in raw])
    x0v = float(x0) if x0 is not None else estimate_x0(all_xb)
    Sv = table["S_mm"].to_numpy(float).copy()
    if S is not None:
        Sv[:] = float(S)
    if not np.all(np.isfinite(Sv)):
        Sest = estimate_shear(all_xb, x0v)
        Sv = np.where(np.isfinite(Sv), Sv, Sest)
    profiles, binned, zones = [], [], []
    edges = grid.edges("y", (0.0, rig.width))
    for p, s in zip(raw, Sv):
        q = p.copy()
        q["D"] = (q["x_b"] - x0v) / s
        q["D_err"] = q["x_b_err"] / s
        profiles.append(q)
        b = bin_profile(q, edges)
        binned.append(b)
        zones.append(layer_zones(b, width=rig.width))
    fld = stitch(profiles, table, grid=grid, width=rig.width, source="granmri.excavation.analyze")
    out = table.drop(columns=["path"]).copy()
    out["x0_mm"] = x0v
    out["S_used_mm"] = Sv
    out["marker_rms_mm"] = [r.marker_rms_mm for r in rects]
    out["marker_max_mm"] = [r.marker_max_mm for r in rects]
    out["n_markers"] = [len(r.markers_found) for r in rects]
    out["rows_ok"] = [int((p["flag"] == "ok").sum()) for p in profiles]
    out["rows_hidden"] = [int((p["flag"] == "hidden").sum()) for p in profiles]
    out["rows_beyond"] = [int(p["flag"].str.startswith("beyond").sum()) for p in profiles]
    out["unknown_fraction"] = [c.unknown_fraction for c in classes]
    thumbs = [replace(r, image=r.image[::thumb, ::thumb].copy(), visible=r.visible[::thumb, ::thumb].copy(),
                      x=r.x[::thumb], y=r.y[::thumb], pixel_size=r.pixel_size * thumb) for r in rects]
    return ExcavationResult(layers=out, profiles=profiles, binned=binned, zones=zones, field=fld,
                            rectified=thumbs, palette=palette, x0=x0v, rig=rig, lens=lens,
                            warnings=tuple(w for w in (lens.warning,) if w))
