#!/usr/bin/env python3
"""Excavation benchmark: speed on camera-sized photos and accuracy against the truth.

    python3 run.py bench benchmarks/bench_excavation.py [--quick] [--layers 25] [--seed 0]

1. Speed (issue 6: 25 layers of 12-megapixel photos analysed in <= 60 s on 2 cores):
   renders a 25-layer closed-cell dataset at 4240 x 2832 px (12.0 MP) from a seed into a
   temporary folder (rendering time is reported but not counted), then times
   :func:`granmri.excavation.analyze` with 2 threads, and scores the result.
2. Accuracy on smaller photos (the committed reference dataset's size, 1200 x 800) for a
   closed and an open cell (analytic fields), each scored against its truth.
3. The depth correction against what a user might do instead: apply the homography of
   the rim markers to the layer as if it lay in the rim plane (no pose, no layer height).
   Reported as the D(y) error of both, and their ratio.
4. The committed reference dataset ``data_synthetic/reference/excavation_closed_h10/``
   (Monte Carlo field) analysed and scored against its ``truth/`` folder: the figures
   quoted in ``data_synthetic/reference/README.md``.

Every figure printed is measured in this run; the machine's load is printed alongside
(the timings were taken on a machine shared with other jobs when the load is > 2).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from data_synthetic.excavation import Camera, demo_field, read_truth, render_layers, score  # noqa: E402
from granmri.excavation import (analyze, classify, layer_profile, learn_palette,  # noqa: E402
                                rectify, save_rig)
from model import load_scene  # noqa: E402


def write(d, photos, layers, truth):
    (d / "photos").mkdir(parents=True, exist_ok=True)
    for n, p in zip(layers["photo"], photos):
        (d / "photos" / n).write_bytes(p)
    layers.to_csv(d / "layers.csv", index=False)
    save_rig(truth.rig, d / "rig.json")


def report(label, s):
    print(f"  {label}:")
    print(f"    rectification error at the markers (true corners, max over photos): "
          f"{s.marker_err_max_mm:.4f} mm   (issue: <= 0.1 mm)")
    print(f"    D(y) per layer, RMS vs truth (0.5 mm bins): max {s.D_rms_max:.4f}, "
          f"mean {s.D_rms_mean:.4f}   (issue: <= 0.02)")
    print(f"    stitched D(y,z) RMS vs true field between first and last layer: {s.field_rms:.4f} "
          f"over {s.field_cells} cells   (issue: <= 0.03)")
    print(f"    zone centre per layer, max |error|: {s.zone_err_max_mm:.3f} mm over "
          f"{s.zones_scored} steps seen on both sides ({s.zones_at_wall} steps against a wall "
          f"not scored)   (issue: <= 0.3 mm)")


def load_note():
    la = os.getloadavg()
    busy = " -- machine shared with other jobs, timings pessimistic" if la[0] > 2 else ""
    return f"load average {la[0]:.1f} {la[1]:.1f} {la[2]:.1f} on {os.cpu_count()} cores{busy}"


def speed(args):
    scene = load_scene("closed_h10")
    field = demo_field(scene)
    cam = Camera(image_size=(4240, 2832))
    print(f"1. speed: {args.layers} layers of {cam.image_size[0]}x{cam.image_size[1]} px "
          f"({cam.image_size[0] * cam.image_size[1] / 1e6:.1f} MP) JPEG q85, closed_h10 analytic field, seed {args.seed}")
    with tempfile.TemporaryDirectory(prefix="bench_exc_") as tmp:
        d = Path(tmp)
        t0 = time.perf_counter()
        rendered = render_layers(field, scene, seed=args.seed, n_layers=args.layers, camera=cam, progress=True)
        photos, layers, truth = rendered.photos, rendered.layers, rendered.truth
        write(d, photos, layers, truth)
        mb = sum(len(p) for p in photos) / 1e6
        del photos
        t_render = time.perf_counter() - t0
        print(f"  rendered in {t_render:.1f} s ({mb:.0f} MB of JPEG; not counted)")
        print(f"  {load_note()}")
        t0 = time.perf_counter()
        res = analyze(d / "photos", d / "layers.csv", workers=2, progress=False)
        t_an = time.perf_counter() - t0
        print(f"  analyze(workers=2): {t_an:.1f} s for {args.layers} photos = {t_an / args.layers:.2f} s/photo; "
              f"target 60 s -> ratio {t_an / 60.0:.2f} (<= 1 passes)")
        s = score(res, truth)
        report("accuracy at 12 MP", s)
        return t_an, s


def accuracy(args):
    print("2. accuracy on 1200 x 800 px photos (the reference dataset's size), 22 layers:")
    out = {}
    for name in ("closed_h10", "open_y066"):
        scene = load_scene(name)
        field = demo_field(scene)
        rendered = render_layers(field, scene, seed=args.seed + 1, n_layers=22, camera=Camera())
        photos, layers, truth = rendered.photos, rendered.layers, rendered.truth
        with tempfile.TemporaryDirectory(prefix="bench_exc_") as tmp:
            d = Path(tmp)
            write(d, photos, layers, truth)
            t0 = time.perf_counter()
            res = analyze(d / "photos", d / "layers.csv", workers=2, progress=False)
            dt = time.perf_counter() - t0
        s = score(res, truth)
        report(f"{name} (analytic field), analysed in {dt:.1f} s", s)
        out[name] = (photos, layers, truth, s)
    return out


def depth_correction(data):
    print("3. depth correction vs the rim homography applied to the layer (what one gets without the")
    print("   camera calibration and layer height), closed_h10, 1200 x 800 px, x0 = 30 mm given:")
    photos, layers, truth, _ = data["closed_h10"]
    rig = truth.rig
    tb = truth.boundaries
    rows = []
    rects_ok, rects_rim = [], []
    for i, b in enumerate(photos):
        img = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)
        z = float(layers["z_mm"][i])
        rects_ok.append(rectify(img, rig, z))
        rects_rim.append(rectify(img, rig, rig.rim_z - 1e-9))
    pal = learn_palette(rects_ok)
    for i in range(len(photos)):
        t = tb[tb["photo"] == layers["photo"][i]]
        e = []
        for r in (rects_ok[i], rects_rim[i]):
            p = layer_profile(classify(r, pal), r.x, r.y, x0=30.0, S=truth.S)
            d = p["D"] - np.interp(p["y"], t["y_mm"], t["D"])
            e.append(float(np.sqrt(np.nanmean(d ** 2))))
        rows.append({"z_mm": float(layers["z_mm"][i]), "depth_mm": rig.rim_z - float(layers["z_mm"][i]),
                     "D_rms_pose": e[0], "D_rms_rim_homography": e[1]})
    df = pd.DataFrame(rows)
    deep = df[df["depth_mm"] > 20]
    print(df.iloc[::3].to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    print(f"  layers deeper than 20 mm: D RMS {deep['D_rms_pose'].mean():.4f} (pose + layer plane) vs "
          f"{deep['D_rms_rim_homography'].mean():.4f} (rim homography) -> ratio "
          f"{deep['D_rms_rim_homography'].mean() / deep['D_rms_pose'].mean():.1f}x")


def reference():
    d = ROOT / "data_synthetic" / "reference" / "excavation_closed_h10"
    print(f"4. the committed reference dataset {d.relative_to(ROOT)}/ against its truth/:")
    truth = read_truth(d)
    t0 = time.perf_counter()
    res = analyze(d / "photos", d / "layers.csv", workers=2, progress=False)
    dt = time.perf_counter() - t0
    s = score(res, truth)
    report(f"{len(s.per_layer)} layers, analysed in {dt:.1f} s, x0 = {res.x0:.2f} mm found (true {truth.x0:.2f} mm)",
           s)
    return s


def main(argv=None):
    ap = argparse.ArgumentParser(description="excavation speed and accuracy benchmark")
    ap.add_argument("--layers", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="skip the 12 MP speed run")
    args = ap.parse_args(argv)
    print(f"bench_excavation.py  ({load_note()})")
    if not args.quick:
        speed(args)
    data = accuracy(args)
    depth_correction(data)
    reference()
    return 0


if __name__ == "__main__":
    sys.exit(main())
