#!/usr/bin/env python3
"""Speed and accuracy of the synthetic MRI renderer (data_synthetic.mri).

Prints:
1. draw_tracers (tabulated blurred-disc profile, sparse patches) against what a user
   would write instead: rasterise the discs on a 4x / 8x oversampled grid, blur with
   scipy.ndimage.gaussian_filter and bin down -- time per 263 x 256 slice with 160
   tracers (one paper slice) and the centroid / pixel error of each against the exact
   (quadrature) profile;
2. the time to render and write a full-height 20-scan series of the open_y066 scene
   in each scan format (the issue asks for < 2 min with make_synthetic.py);
3. the renderer's statistics on 20 full-height scans: tracer centres per slice against
   the requested density, measured SNR against the request, truth displacement
   against D(y, z) * step.

Run: .venv/bin/python benchmarks/bench_render_mri.py [--quick]
Timings are wall-clock on the shared 2-core machine (other engineers' jobs running:
the machine was loaded; see the printed load average).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from data_synthetic.mri import blurred_disc_profile, draw_tracers, render_series, smooth_band_field  # noqa: E402


def naive(shape, rows, cols, radius, amp, sigma, over):
    """Oversampled disc raster + gaussian_filter + bin down (the obvious approach)."""
    from scipy import ndimage

    H, W = shape
    hi = np.zeros((H * over, W * over))
    yy = (np.arange(H * over) + 0.5) / over - 0.5
    xx = (np.arange(W * over) + 0.5) / over - 0.5
    for r, c, R, a in zip(rows, cols, radius, amp):
        r0, r1 = max(0, int((r - R - 1) * over)), min(H * over, int((r + R + 2) * over))
        c0, c1 = max(0, int((c - R - 1) * over)), min(W * over, int((c + R + 2) * over))
        sub = (yy[r0:r1, None] - r) ** 2 + (xx[None, c0:c1] - c) ** 2 < R * R
        hi[r0:r1, c0:c1] += a * sub
    hi = ndimage.gaussian_filter(hi, sigma * over, mode="constant")
    return hi.reshape(H, over, W, over).mean(axis=(1, 3)).astype(np.float32)


def bench_draw(repeats=5):
    rng = np.random.default_rng(0)
    shape, n, R, s = (263, 256), 160, 0.375 / 0.156, 0.1 / 0.156
    rows, cols = rng.uniform(5, 258, n), rng.uniform(5, 251, n)
    rad = np.full(n, R)
    amp = np.full(n, 1000.0)
    # exact reference for one isolated disc: pixel-centre samples of the blurred disc
    r0, c0 = 100.37, 80.81
    yy, xx = np.mgrid[90:111, 70:91]
    exact = 1000 * blurred_disc_profile(np.hypot(yy - r0, xx - c0).ravel(), R, s).reshape(yy.shape)

    def cen(img):
        w = img[90:111, 70:91].astype(float)
        return (w * yy).sum() / w.sum() - r0, (w * xx).sum() / w.sum() - c0

    print("1. one slice, 160 tracers of radius 2.40 px, PSF sigma 0.64 px (263 x 256 px)")
    print(f"{'method':38s} {'ms/slice':>9s} {'ratio':>7s} {'max |err| vs exact':>19s} {'centroid err px':>16s}")
    results = []
    for name, fn in [
        ("draw_tracers (tabulated, point sample)", lambda r, c, rr, a: draw_tracers(shape, r, c, rr, a, psf_sigma_px=s)),
        ("oversample 4x + gaussian_filter", lambda r, c, rr, a: naive(shape, r, c, rr, a, s, 4)),
        ("oversample 8x + gaussian_filter", lambda r, c, rr, a: naive(shape, r, c, rr, a, s, 8)),
    ]:
        fn(rows, cols, rad, amp)
        t = time.perf_counter()
        for _ in range(repeats):
            fn(rows, cols, rad, amp)
        dt = (time.perf_counter() - t) / repeats
        one = fn(np.array([r0]), np.array([c0]), np.array([R]), np.array([1000.0]))
        err = np.abs(one[90:111, 70:91] - exact).max()
        cy, cx = cen(one)
        results.append(dt)
        print(f"{name:38s} {dt * 1e3:9.1f} {dt / results[0]:7.1f} {err:19.3f} {max(abs(cy), abs(cx)):16.4f}")
    print("   (the oversampled versions average over the pixel area, so part of their 'error' is the")
    print("    box-detector model, not inaccuracy; the centroid error is the number that matters)")


def bench_series(quick):
    from model import load_scene

    from data_synthetic.mri import make_dataset

    scene = load_scene("open_y066")
    field = smooth_band_field(scene)
    n_scans = 4 if quick else 20
    t = time.perf_counter()
    rendered = render_series(field, scene, seed=0, n_scans=n_scans)
    series = rendered.series
    truth = rendered.truth
    dt = time.perf_counter() - t
    s0 = series.load(0)
    print(f"\n2. open_y066, full height: {n_scans} scans x {s0.shape[0]} slices x {s0.shape[1]} x {s0.shape[2]} px, "
          f"{series.meta['n_tracers']} tracers")
    print(f"   render_series (in memory): {dt:.1f} s  ({dt / n_scans:.2f} s per scan)")
    del series
    for fmt in ("npz", "nifti", "paravision", "tiff", "dicom"):
        with tempfile.TemporaryDirectory(dir="/tmp") as tmp:
            t = time.perf_counter()
            make_dataset(field, scene, Path(tmp) / "ds", format=fmt, seed=0, n_scans=n_scans, progress=False)
            dt = time.perf_counter() - t
            size = sum(f.stat().st_size for f in (Path(tmp) / "ds").rglob("*") if f.is_file()) / 1e6
        verdict = "quick run, not the 20-scan check" if quick else ("< 2 min" if dt < 120 else ">= 2 min")
        print(f"   make_dataset format={fmt:10s}: {dt:6.1f} s for {n_scans} scans "
              f"({verdict}), {size:7.1f} MB written")


def bench_stats(quick):
    from model import load_scene

    from data_synthetic.mri import Acquisition

    scene = load_scene("open_y066")
    field = smooth_band_field(scene)
    n_scans = 4 if quick else 20
    acq = Acquisition(n_scans=n_scans)
    rendered = render_series(field, scene, seed=11, n_scans=n_scans)
    series = rendered.series
    truth = rendered.truth
    r = acq.tracer_diameter / 2
    expect = acq.density * (series.load(0).shape[2] * acq.pixel_size) * (scene.width - 2 * r) * acq.slice_spacing
    counts = np.array([(np.abs(truth[truth.scan == k].z - zs) < acq.slice_spacing / 2).sum()
                       for k in range(n_scans) for zs in series.slice_z[1:-1]])
    print(f"\n3. statistics of {n_scans} full-height scans (seed 11)")
    n_sl = len(series.slice_z) - 2
    print(f"   tracer centres per slice: mean {counts.mean():.1f}, sd {counts.std():.1f}; requested density gives "
          f"{expect:.1f} (Poisson sd {np.sqrt(expect):.1f} per slice; the mean over all slices of a scan has "
          f"Poisson sd {np.sqrt(expect * n_sl) / n_sl:.1f}, and the scans share their tracers)")
    sig, peaks, bgs = acq.noise_sigma(), [], []
    for k in range(n_scans):
        sc = series.load(k)
        t = truth[truth.scan == k]
        for s, zs in enumerate(series.slice_z):
            img = sc.data[s].astype(float)
            near = t[np.abs(t.z - zs) < r + 0.5]
            mask = np.ones(img.shape, bool)
            for yy, xx in zip(near.y_px.astype(int), near.x_px.astype(int)):
                mask[max(0, yy - 6): yy + 7, max(0, xx - 6): xx + 7] = False
            mask[:, :4] = mask[:, -4:] = False  # tracers just outside the field of view have tails inside
            bgs.append(img[mask])
            c = t[(t.slice == s) & (t.signal > 0.6 * acq.peak_signal()) & (t.x_px > 3) & (t.x_px < img.shape[1] - 4)]
            peaks.append(img[np.rint(c.y_px).astype(int), np.rint(c.x_px).astype(int)] / (c.signal / acq.peak_signal()))
    bg = np.concatenate(bgs)
    s_meas = np.sqrt(np.mean(bg**2) / 2)
    snr = np.concatenate(peaks).mean() / s_meas
    print(f"   noise sigma: requested {sig:.2f}, measured {s_meas:.2f} ({100 * (s_meas / sig - 1):+.2f} %) "
          f"from {bg.size} background pixels")
    print(f"   SNR: requested {acq.snr:g}, measured {snr:.2f} ({100 * (snr / acq.snr - 1):+.2f} %) "
          f"from {np.concatenate(peaks).size} tracer centres")
    Dref = field["D"].interp(y=("p", truth.y.to_numpy()), z=("p", truth.z.to_numpy())).values
    print(f"   truth dx_true - D(y,z) * step: max |diff| {np.abs(truth.dx_true - 2.5 * Dref).max():.2e} mm "
          f"over {len(truth)} rows")


if __name__ == "__main__":
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores, shared machine)")
    bench_draw()
    bench_series("--quick" in sys.argv)
    bench_stats("--quick" in sys.argv)
