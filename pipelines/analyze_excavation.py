#!/usr/bin/env python3
"""Analyse excavation layer photos into a displacement field D(y, z).

    analyze_excavation.py PHOTO_DIR LAYERS.csv -o OUT/ [--rig RIG.json] [--x0 MM] [--res MM]
                          [--truth FIELD.nc]

LAYERS.csv lists ``photo`` (file in PHOTO_DIR), ``z_mm`` (layer height) and ``S_mm``
(total shear; empty: estimated).  RIG.json (default: beside LAYERS.csv, else in
PHOTO_DIR) gives the markers on the cell rim and the calibrated camera.

Writes into OUT/: ``field.nc`` (stitched D(y, z)), ``profiles/layer_NN.csv`` (per image
row: y, x_b, x_b_err, D, D_err, valid_frac, flag), ``summary.json`` (per layer: height,
marker residual, rows read, zone centre(s) and width(s) from erf fits; x0, S, palette),
and the figures ``montage.png`` (rectified layers with the detected boundaries),
``field.png`` (the D(y, z) map) and ``profiles.png`` (D(y) per layer with erf fits).
With ``--truth`` the errors against a known field are printed and stored too.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from granmri.cli import require_positive, run_cli  # noqa: E402


def parse(argv):
    ap = argparse.ArgumentParser(prog="analyze_excavation.py", description=__doc__.splitlines()[1])
    ap.add_argument("photo_dir", help="folder of the layer photos")
    ap.add_argument("layers", help="layer table CSV: photo, z_mm, S_mm")
    ap.add_argument("-o", "--out", required=True, help="output folder")
    ap.add_argument("--rig", help="rig JSON (markers + camera); default rig.json beside LAYERS.csv or in PHOTO_DIR")
    ap.add_argument("--x0", type=float, help="stripe boundary before shear, mm (default: from the unmoved part)")
    ap.add_argument("--res", type=float, default=0.1, help="rectified pixel size, mm (default 0.1)")
    ap.add_argument("--dy", type=float, default=0.5, help="output grid spacing in y, mm (default 0.5)")
    ap.add_argument("--dz", type=float, default=0.5, help="output grid spacing in z, mm (default 0.5)")
    ap.add_argument("--workers", type=int, default=2, help="threads (default 2)")
    ap.add_argument("--truth", help="true field (.nc) to score the result against")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    for k in ("res", "dy", "dz"):
        require_positive(f"--{k}", getattr(a, k))
    return a


def summary_dict(res, args_dict):
    layers = []
    for i, row in res.layers.reset_index(drop=True).iterrows():
        zones = [dict(z) for z in res.zones[i].to_dict("records")]
        layers.append({k: v for k, v in row.items() if k != "line"} | {"zones": zones,
                                                                                 "profile": f"profiles/layer_{i + 1:02d}.csv"})
    return {"x0_mm": res.x0, "rig": res.rig.to_dict(), "palette": res.palette.to_dict(),
            "options": args_dict, "layers": layers,
            "field": {"y_mm": [float(res.field.y.min()), float(res.field.y.max())],
                      "z_mm": [float(res.field.z.min()), float(res.field.z.max())],
                      "finite_cells": int(np.isfinite(res.field.D.values).sum())}}


def figures(res, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field
    from granmri.profiles import erf_step
    from granmri.report import save_figure

    def save(fig, name):
        save_figure(fig, out / name)

    n = len(res.rectified)
    nc = 4 if n > 8 else 2
    nr = int(math.ceil(n / nc))
    fig, axs = plt.subplots(nr, nc, figsize=(4.2 * nc, 1.9 * nr + 0.4), squeeze=False)
    for k, ax in enumerate(axs.ravel()):
        if k >= n:
            ax.set_axis_off()
            continue
        r = res.rectified[k]
        img = r.image[..., ::-1].copy()
        img[~r.visible] = (img[~r.visible] * 0.35).astype(np.uint8)
        ext = (r.x[0] - r.res / 2, r.x[-1] + r.res / 2, r.y[0] - r.res / 2, r.y[-1] + r.res / 2)
        ax.imshow(img, origin="lower", extent=ext, interpolation="nearest")
        p = res.profiles[k]
        ax.plot(p["x_b"], p["y"], "r-", lw=0.8)
        ax.axvline(res.x0, color="yellow", lw=0.6, ls="--")
        ax.set_title(f"z = {r.z:.2f} mm  ({Path(r.name).name})", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.suptitle("rectified layers (top view, dimmed: hidden behind a wall); red: boundary x_b(y); "
                 "yellow: x0", fontsize=8)
    fig.tight_layout()
    save(fig, "montage.png")

    fig, ax = plt.subplots(figsize=(6, 5))
    plot_field(res.field, ax=ax, title="D(y, z) from excavation")
    for zz in res.layers["z_mm"]:
        ax.axhline(zz, color="w", lw=0.3, alpha=0.6)
    fig.tight_layout()
    save(fig, "field.png")

    nc = 5 if n > 10 else 3
    nr = int(math.ceil(n / nc))
    fig, axs = plt.subplots(nr, nc, figsize=(2.6 * nc, 1.9 * nr + 0.4), squeeze=False, sharex=True, sharey=True)
    order = np.argsort(res.layers["z_mm"].to_numpy())[::-1]
    for k, ax in enumerate(axs.ravel()):
        if k >= n:
            ax.set_axis_off()
            continue
        i = order[k]
        b = res.binned[i]
        ax.errorbar(b["y"], b["D"], yerr=b["D_sem"], fmt=".", ms=2, lw=0.5, color="k")
        W = res.rig.width
        for _, zf in res.zones[i].iterrows():
            if not zf["ok"]:
                continue
            yy = np.linspace(0, W / 2, 100) if zf["part"] == "left" else (
                np.linspace(W / 2, W, 100) if zf["part"] == "right" else np.linspace(0, W, 200))
            ax.plot(yy, erf_step(yy, zf["center"], zf["width"], zf["low"], zf["high"]), "r-", lw=0.8)
            ax.axvline(zf["center"], color="r", lw=0.4, ls=":")
        ax.set_title(f"z = {res.layers['z_mm'].iloc[i]:.2f} mm", fontsize=7)
        ax.set_ylim(-0.1, 1.1)
        ax.tick_params(labelsize=6)
    for ax in axs[-1]:
        ax.set_xlabel("y (mm)", fontsize=7)
    fig.suptitle("D(y) per layer (0.5 mm bins) with erf fits (red; closed-cell humps: halves fitted separately)",
                 fontsize=8)
    fig.tight_layout()
    save(fig, "profiles.png")


def main(argv):
    args = parse(argv)
    from granmri.excavation import analyze
    from granmri.compare import compare_fields
    from granmri.fields import load_field, save_field
    from granmri.report import atomic_write, write_json

    out = Path(args.out)
    truth = load_field(args.truth) if args.truth else None
    res = analyze(args.photo_dir, args.layers, rig=args.rig, res=args.res, x0=args.x0, dy=args.dy, dz=args.dz,
                  workers=args.workers, progress=not args.quiet)
    save_field(res.field, out / "field.nc")
    for i, p in enumerate(res.profiles):
        atomic_write(out / "profiles" / f"layer_{i + 1:02d}.csv",
                     lambda tmp, p=p: p.to_csv(tmp, index=False, float_format="%.5g"))
    opts = {k: v for k, v in vars(args).items() if k not in ("out",)}
    summ = summary_dict(res, opts)
    if truth is not None:
        cmp = compare_fields(res.field, truth)
        summ["truth"] = {"file": str(args.truth), "field_rms": cmp["rms"], "cells": cmp["n_cells"], **cmp}
    write_json(out / "summary.json", summ)
    if not args.no_figures:
        figures(res, out)
    L = res.layers
    print(f"analyze_excavation.py: {len(L)} layers z = {L['z_mm'].min():.2f}..{L['z_mm'].max():.2f} mm, "
          f"x0 = {res.x0:.2f} mm, marker residual max {L['marker_max_mm'].max():.3f} mm, "
          f"rows read {L['rows_ok'].sum()}/{sum(len(p) for p in res.profiles)} -> {out}/")
    if truth is not None:
        t = summ["truth"]
        print(f"analyze_excavation.py: stitched D(y,z) vs {args.truth}: RMS {t['rms']:.4f} over {t['n_cells']} "
              f"cells, zone centre (along {t['along']}) max |diff| {t['zone_center_max_abs_diff']:.3f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="analyze_excavation.py"))
