#!/usr/bin/env python3
"""Time-resolved MRI (granmri.transient): the initial transient on synthetic series of known truth.

Scene open_y066 and its committed Monte Carlo field (data_synthetic/reference/mri_open_y066/
field.nc), the demo's acquisition (20 scans, 2.5 mm steps, 20 slices z = 0.4 ... 15.6 mm,
25 mm field of view, one seed per 8 mm^3, SNR 15).  Prints and writes into
docs/mri-transient.md:

1. transient series (K = 4 of the 19 steps of 20 scans; the zone starts widened by a Gaussian
   of 1.5 mm, data_synthetic.mri.widened_field / transient_field): the detected end of the
   transient against the truth (4), its bootstrap uncertainty and the amplitude, per seed;
2. stationary series: the false-alarm rate (detected end > 0) at alpha = 0.05 over 20 seeds;
3. per-step D RMS against the truth of each step (cells with data) and the coverage;
4. the time of the per-step analysis against today's analysis (granmri.mri.analyze);
5. MRI beside excavation: the excavation field of the same scene over the same shear (the
   truth's integral, what data_synthetic.excavation would be rendered from), the RMS of
   excavation - stationary MRI, of the part the transient explains and of the rest.

Run: .venv/bin/python benchmarks/bench_transient.py [--quick]  (about 8 min on 2 cores;
--quick: 3 transient and 6 stationary seeds, nothing written)
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._doc import recorder, write_doc_section  # noqa: E402
from data_synthetic.mri import render_series, transient_field, widened_field  # noqa: E402
from granmri.fields import load_field  # noqa: E402
from granmri.mri import analyze  # noqa: E402
from granmri.transient import analyze_per_step, excavation_comparison  # noqa: E402
from model import load_scene  # noqa: E402

ACQ = dict(n_scans=20, z_range=(0.4, 15.6), fov_x=25.0)
K = 4
WIDEN = 1.5


def one(field, scene, seed):
    rendered = render_series(field, scene, seed=seed, **ACQ)
    series = rendered.series
    t0 = time.perf_counter()
    res = analyze(series)
    t1 = time.perf_counter()
    ps = analyze_per_step(res, seed=seed)
    t2 = time.perf_counter()
    return res, ps, t1 - t0, t2 - t1


def main(argv):
    quick = "--quick" in argv
    lines = []
    print_ = recorder(lines)
    scene = load_scene("open_y066")
    f = load_field(ROOT / "data_synthetic/reference/mri_open_y066/field.nc")
    n_steps = ACQ["n_scans"] - 1
    tf = transient_field(f, widened_field(f, WIDEN), steps=K, n_steps=n_steps)
    tr_seeds = range(3 if quick else 5)
    st_seeds = range(100, 106 if quick else 120)
    print_(f"scene open_y066, its Monte Carlo field; {ACQ['n_scans']} scans of 2.5 mm, slices z = 0.4 ... 15.6 mm, "
           f"field of view 25 mm, default density and SNR; load average {os.getloadavg()[0]:.1f}")
    print_("")
    print_(f"1. transient of K = {K} of {n_steps} steps (start: zone widened by a Gaussian of {WIDEN} mm); "
           f"alpha = 0.05")
    print_("   seed  end  |end-K|  end_err  16-84%   p       amp centre  amp width  amp D   noise D  "
           "D RMS/step  coverage  t_analyze  t_per_step  ratio")
    within, rms_all, ratios, exc_rows = [], [], [], []
    truth = None
    for seed in tr_seeds:
        res, ps, ta, tp = one(tf, scene, seed)
        st = ps.stationarity
        if truth is None:
            truth = tf.interp(y=ps.field.y, z=ps.field.z)
        d = ps.field["D_step"].values - truth["D_step"].values[: ps.field["step"].size]
        ok = np.isfinite(d)
        rms = float(np.sqrt(np.mean(d[ok] ** 2)))
        rms_all.append(rms)
        within.append(abs(st.end - K) <= 1)
        ratios.append((ta + tp) / ta)
        print_(f"   {seed:4d}  {st.end:3d}  {abs(st.end - K):6d}  {st.end_err:7.2f}  {st.end_interval[0]:3d}-"
               f"{st.end_interval[1]:<3d}  {st.p_value:6.3f}  {st.amplitude_center:8.3f}  {st.amplitude_width:9.3f}"
               f"  {st.amplitude_D:6.3f}  {st.noise_D:7.3f}  {rms:10.4f}  {ok.mean():8.2f}  {ta:8.1f} s"
               f"  {tp:8.1f} s  {(ta + tp) / ta:5.2f}")
        exc_rows.append(_excavation_row(ps, tf, f, K))
    print_(f"   end within one step of K = {K}: {sum(within)} of {len(within)}; per-step D RMS "
           f"{min(rms_all):.4f} ... {max(rms_all):.4f} (bar 0.05); (analysis + per step) / analysis "
           f"{min(ratios):.2f} ... {max(ratios):.2f} (bar 2)")
    print_("   (amp centre / width: RMS over heights of the first step's zone centre / width minus the stationary "
           "mean, mm; amp D: RMS of the first step's D minus the stationary field, noise D: the same for a "
           "stationary step)")
    print_("")
    _print_excavation(print_, exc_rows, f"K = {K}, widened by {WIDEN} mm")
    if not quick:  # a transient that weighs more in the integral
        K2, W2 = 8, 3.0
        tf2 = transient_field(f, widened_field(f, W2), steps=K2, n_steps=n_steps)
        rows = []
        for seed in range(2):
            _, ps, _, _ = one(tf2, scene, seed)
            rows.append(_excavation_row(ps, tf2, f, K2))
        _print_excavation(print_, rows, f"K = {K2}, widened by {W2} mm")
    print_("")
    print_("2. stationary series, alpha = 0.05")
    print_("   seed  end  p       D RMS/step  t_analyze  t_per_step")
    alarms = []
    for seed in st_seeds:
        res, ps, ta, tp = one(f, scene, seed)
        st = ps.stationarity
        d = ps.field["D_step"].values - f["D"].interp(y=ps.field.y, z=ps.field.z).values[None]
        ok = np.isfinite(d)
        alarms.append(st.end > 0)
        ratios.append((ta + tp) / ta)
        print_(f"   {seed:4d}  {st.end:3d}  {st.p_value:6.3f}  {np.sqrt(np.mean(d[ok] ** 2)):10.4f}  {ta:8.1f} s"
               f"  {tp:8.1f} s")
    n = len(alarms)
    k = int(sum(alarms))
    print_(f"   false alarms: {k} of {n} = {100 * k / n:.0f} % (bar 5 %; binomial 95 % upper limit "
           f"{100 * _upper(k, n):.0f} %)")
    print_(f"   (analysis + per step) / analysis over all series: {min(ratios):.2f} ... {max(ratios):.2f} "
           f"(median {np.median(ratios):.2f})")
    if not quick:
        write_doc_section(ROOT / "docs/mri-transient.md", "The initial transient: detection, false alarms, "
                          "per-step accuracy and cost (bench_transient.py)", lines)
    return 0


def _excavation_row(ps, tf, f, K):
    """MRI beside the excavation of the same scene and shear (the truth's integral)."""
    c = excavation_comparison(ps, tf, step=2.5)
    m = c.maps
    true_tr = (tf["D"] - f["D"]).interp(y=m.y, z=m.z).values
    true_st = f["D"].interp(y=m.y, z=m.z).values
    ok = np.isfinite(m["transient"].values) & np.isfinite(true_tr) & np.isfinite(m["difference"].values)
    r = lambda a: float(np.sqrt(np.mean(a[ok] ** 2)))  # noqa: E731
    return (ps.stationarity.end, c.rms_difference, r(true_tr), c.rms_transient, r(m["transient"].values - true_tr),
            r(m["stationary"].values - true_st), c.rms_residual, c.explained)


def _print_excavation(print_, rows, what):
    print_(f"   MRI beside excavation ({what}; excavation = the truth's integral over the 47.5 mm of the series):")
    print_("   end  RMS(exc - MRI stat)  true transient part  measured  its error  MRI stat error  RMS rest  explained")
    for e, d, tt, mt, te, se, rr, ex in rows:
        print_(f"   {e:3d}  {d:19.4f}  {tt:19.4f}  {mt:8.4f}  {te:9.4f}  {se:14.4f}  {rr:8.4f}  {ex:9.2f}")
    print_("   (the rest is the stationary MRI field's own error: the transient part is resolved when its RMS "
           "exceeds its error)")


def _upper(k, n, conf=0.95):
    """One-sided Clopper-Pearson upper limit of a binomial rate."""
    from scipy.stats import beta

    return 1.0 if k >= n else float(beta.ppf(conf, k + 1, n - k))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
