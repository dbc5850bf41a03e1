#!/usr/bin/env python3
"""Excavation benchmark: speed on camera-sized photos and accuracy against the truth.

    python3 run.py bench benchmarks/bench_excavation.py [--quick] [--layers 25] [--seed 0]
                         [--lens] [--speed24] [--doc docs/excavation-lens.md]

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

5. ``--lens`` (issue 17): real lenses.  For the reference rig's long lens (f = 2000 px,
   1200 x 800 px) with a barrel distortion k1 = -0.1 and -0.25 (k2 = 0.02), and for a
   phone's wide lens (:meth:`Camera.phone`, 8 MP, k1 = -0.18, k2 = 0.05, auto exposure and
   white balance, EXIF tags): 12 board photos of the same camera are rendered and
   calibrated (:func:`granmri.excavation.calibrate_camera`, chessboard, k3 fixed), the
   22 layer photos analysed with the calibrated rig and, as the user who skipped it
   would, with the pinhole rig; the undistorted reference is the same camera without
   distortion (same seed).  Printed: the reprojection error (issue: <= 0.3 px), D(y) RMS
   per layer (<= 0.02), stitched D(y,z) RMS and the largest marker residual against the
   reference (ratio <= 1.2), whether the lens warning fires without calibration.
6. ``--speed24``: 25 layers of 24-megapixel phone photos (5656 x 4240, wide lens with its
   true calibration; rendered at 6 MP and enlarged 2x, since rendering 24 MP takes a
   minute a photo) analysed with 2 threads (issue: <= 60 s on 2 cores).

``--doc FILE`` writes what sections 5 and 6 print into ``FILE`` (a section per run).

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

from data_synthetic.excavation import (Camera, demo_field, read_truth, render_board_photos,  # noqa: E402
                                       render_layers, score)
from granmri.excavation import (analyze, apply_calibration, calibrate_camera, classify,  # noqa: E402
                                layer_profile, learn_palette, rectify, save_rig)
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


def _analyse(d, rig):
    t0 = time.perf_counter()
    res = analyze(d / "photos", d / "layers.csv", rig=rig, workers=2, progress=False)
    return res, time.perf_counter() - t0


def lens(args, out):
    from dataclasses import replace

    out("5. real lenses: calibrated from 12 board photos vs the undistorted reference and vs no calibration")
    out(f"   closed_h10 analytic field, seed {args.seed + 7}; {load_note()}")
    scene = load_scene("closed_h10")
    field = demo_field(scene)
    cases = [("reference lens k1 = -0.10", Camera(distortion=(-0.10, 0.02, 0.0, 0.0, 0.0)), "chessboard:9x6:10", 22),
             ("reference lens k1 = -0.25", Camera(distortion=(-0.25, 0.02, 0.0, 0.0, 0.0)), "chessboard:9x6:10", 22),
             ("phone wide lens, 8 MP", Camera.phone(8, orientations=(1, 6, 8)), "chessboard:9x6:15", 14)]
    rows = []
    for label, cam, spec, n_layers in cases:
        t0 = time.perf_counter()
        rb = render_board_photos(cam, spec, seed=args.seed + 100, n=12)
        with tempfile.TemporaryDirectory(prefix="bench_cal_") as tmp:
            for n, p in zip(rb.names, rb.photos):
                (Path(tmp) / n).write_bytes(p)
            cal = calibrate_camera(tmp, spec)
        ref_cam = replace(cam, distortion=())
        per = {}
        for kind, c in (("distorted", cam), ("reference", ref_cam)):
            r = render_layers(field, scene, seed=args.seed + 7, n_layers=n_layers, camera=c)
            per[kind] = r
        t_render = time.perf_counter() - t0
        K = cam.matrix()
        out(f"  {label}: {n_layers} layers, {cam.image_size[0]}x{cam.image_size[1]} px, true f = {K[0, 0]:.1f} px, "
            f"distortion {list(cam.distortion)} (rendering {t_render:.0f} s, not counted)")
        out(f"    calibration ({spec}, 12 photos, {len(cal.per_photo_px)} used): reprojection RMS "
            f"{cal.rms_px:.3f} px (issue: <= 0.3), f = {cal.camera[0]:.1f} +- {cal.std['fx']:.1f} px, "
            f"c = ({cal.camera[2]:.1f}, {cal.camera[3]:.1f}), k1 = {cal.distortion[0]:.4f} +- {cal.std['k1']:.4f}, "
            f"k2 = {cal.distortion[1]:.4f} +- {cal.std['k2']:.4f}")
        res_scores = {}
        with tempfile.TemporaryDirectory(prefix="bench_lens_") as tmp:
            for kind, r in per.items():
                d = Path(tmp) / kind
                write(d, r.photos, r.layers, r.truth)
                if kind == "reference":
                    res, dt = _analyse(d, r.truth.rig)
                    res_scores["reference"] = (res, score(res, r.truth), dt)
                else:
                    calrig = apply_calibration(replace(r.truth.rig, distortion=()), cal)
                    res, dt = _analyse(d, calrig)
                    res_scores["calibrated"] = (res, score(res, replace(r.truth, rig=calrig)), dt)
                    pin = replace(r.truth.rig, distortion=())
                    res, dt = _analyse(d, pin)
                    res_scores["uncalibrated"] = (res, score(res, replace(r.truth, rig=pin)), dt)
        ref = res_scores["reference"][1]
        for kind in ("reference", "calibrated", "uncalibrated"):
            res, s, dt = res_scores[kind]
            L = res.lens
            mk = float(res.layers["marker_max_mm"].max())
            out(f"    {kind:>12}: D(y) RMS per layer max {s.D_rms_max:.4f} mean {s.D_rms_mean:.4f}; stitched RMS "
                f"{s.field_rms:.4f} ({s.field_rms / ref.field_rms:.2f}x ref); marker residual max {mk:.3f} mm "
                f"({mk / float(res_scores['reference'][0].layers['marker_max_mm'].max()):.2f}x ref), true-corner "
                f"error max {s.marker_err_max_mm:.3f} mm; zone centre max err {s.zone_err_max_mm:.3f} mm; "
                f"lens check: k1 extra {L.k1_extra:+.4f} ({L.marker_z:.0f} sigma, {L.effect_mm:.3f} mm), rim bow "
                f"{L.rim_bow_mm:+.4f} mm ({L.rim_z:.0f} sigma) -> {'WARNING' if res.warnings else 'no warning'}; "
                f"{dt:.1f} s")
            rows.append({"case": label, "kind": kind, "rms_px": cal.rms_px, "D_rms_max": s.D_rms_max,
                         "field_rms": s.field_rms, "field_ratio": s.field_rms / ref.field_rms, "marker_max_mm": mk,
                         "warning": bool(res.warnings)})
    df = pd.DataFrame(rows)
    c = df[df["kind"] == "calibrated"]
    u = df[df["kind"] == "uncalibrated"]
    refm = df[df["kind"] == "reference"].set_index("case")["marker_max_mm"]
    ok = ((c["rms_px"] <= 0.3).all() and (c["D_rms_max"] <= 0.02).all() and (c["field_ratio"] <= 1.2).all()
          and (c.set_index("case")["marker_max_mm"] <= 1.2 * refm).all() and u["warning"].all()
          and not df[df["kind"] != "uncalibrated"]["warning"].any())
    out(f"  issue 17 item 4 (reprojection <= 0.3 px, D(y) RMS <= 0.02, stitched RMS and marker residual within "
        f"1.2x of the reference, the warning fires without calibration and only then): {'PASS' if ok else 'FAIL'}")
    return df


def speed24(args, out):
    from dataclasses import replace

    scene = load_scene("closed_h10")
    field = demo_field(scene)
    cam = Camera.phone(6)
    big = (2 * cam.image_size[0], 2 * cam.image_size[1])
    out(f"6. speed: 25 layers of {big[0]}x{big[1]} px ({big[0] * big[1] / 1e6:.1f} MP) phone photos, wide lens "
        f"with its true calibration, JPEG q{cam.jpeg_quality}, seed {args.seed}; rendered at "
        f"{cam.image_size[0]}x{cam.image_size[1]} and enlarged 2x (bicubic) to keep the rendering time down: the "
        f"analysis reads, detects and resamples full 24 MP photos (the rig's matrix scales to them)")
    with tempfile.TemporaryDirectory(prefix="bench_exc24_") as tmp:
        d = Path(tmp)
        t0 = time.perf_counter()
        r = render_layers(field, scene, seed=args.seed, n_layers=25, camera=cam)
        (d / "photos").mkdir(parents=True)
        mb = 0.0
        for n, p in zip(r.layers["photo"], r.photos):
            img = cv2.imdecode(np.frombuffer(p, np.uint8), cv2.IMREAD_COLOR)
            img = cv2.resize(img, big, interpolation=cv2.INTER_CUBIC)
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, cam.jpeg_quality])
            (d / "photos" / n).write_bytes(buf.tobytes())
            mb += len(buf) / 1e6
        r.layers.to_csv(d / "layers.csv", index=False)
        m = r.truth.markers.copy()
        m["u_px"], m["v_px"] = (m["u_px"] + 0.5) * 2 - 0.5, (m["v_px"] + 0.5) * 2 - 0.5
        truth = replace(r.truth, markers=m)
        del r
        out(f"  rendered in {time.perf_counter() - t0:.0f} s ({mb:.0f} MB of JPEG; not counted)")
        out(f"  {load_note()}")
        c0 = time.process_time()
        res, dt = _analyse(d, truth.rig)
        cpu = time.process_time() - c0
        out(f"  analyze(workers=2): {dt:.1f} s for 25 photos = {dt / 25:.2f} s/photo; target 60 s -> ratio "
            f"{dt / 60.0:.2f} (<= 1 passes){'' if os.getloadavg()[0] <= 2 else ' (machine shared: pessimistic)'}")
        out(f"  CPU time of the analysis (all threads): {cpu:.1f} s, i.e. at least {cpu / 2:.1f} s on 2 idle cores; "
            f"{load_note()}")
        s = score(res, truth)
        out(f"  accuracy: D(y) RMS per layer max {s.D_rms_max:.4f}, stitched RMS {s.field_rms:.4f}, "
            f"true-corner error max {s.marker_err_max_mm:.3f} mm, warnings: {len(res.warnings)}")
    return dt


def main(argv=None):
    ap = argparse.ArgumentParser(description="excavation speed and accuracy benchmark")
    ap.add_argument("--layers", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="skip the 12 MP speed run")
    ap.add_argument("--lens", action="store_true", help="only section 5 (lens distortion and calibration)")
    ap.add_argument("--speed24", action="store_true", help="only section 6 (25 photos of 24 MP)")
    ap.add_argument("--doc", help="write what sections 5 and 6 print into this markdown file")
    args = ap.parse_args(argv)
    print(f"bench_excavation.py  ({load_note()})")
    if args.lens or args.speed24:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from _doc import write_doc_section

        if args.lens:
            lines = []
            lens(args, lambda t: (lines.append(t), print(t, flush=True)))
            if args.doc:
                write_doc_section(args.doc, "Lens distortion and calibration (benchmarks/bench_excavation.py --lens)",
                                  lines)
        if args.speed24:
            lines = []
            speed24(args, lambda t: (lines.append(t), print(t, flush=True)))
            if args.doc:
                write_doc_section(args.doc, "24-megapixel photos (benchmarks/bench_excavation.py --speed24)", lines)
        return 0
    if not args.quick:
        speed(args)
    data = accuracy(args)
    depth_correction(data)
    reference()
    return 0


if __name__ == "__main__":
    sys.exit(main())
