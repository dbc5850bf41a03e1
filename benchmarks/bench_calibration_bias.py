"""Is the a/d calibration biased?  The stand-in recovery over many seeds, the stand-in truth's own width spread, the width against the number of meshes pooled, and the series' glass truth against independent truths.

    python3 run.py bench benchmarks/bench_calibration_bias.py [--seeds 30] [--parts standin,truth,meshes,series]

Parts (all by default), each printed and written into docs/calibration-bias.md:

``standin``
    tests/model/montecarlo/test_calibrate.py's ``recovery_errors`` (``recovered_a_over_d``: a
    split_glass field made with a/d = 1.6 on 10 meshes, fitted back from trials 0.8, 1.6, 3.2
    of 5 one-mesh sub-ensembles) at ensemble seeds 0..N-1 (trial seeds 1000 + seed): the mean of
    a/d / 1.6 - 1 with its standard error, the median, and the pulls against the quoted error
    and against the error with the truth's own term (``error_with_truth_term``).
``truth``
    The stand-in truth alone at ensemble seeds 100..159 (not the benchmark's): its mean width
    and relative spread, the rows' error the calibration already holds and the rest, which is
    the test's ``TRUTH_WIDTH`` and ``TRUTH_WIDTH_SD``.
``meshes``
    600 one-mesh ensembles of 50 realizations at a/d 1.6: the width of M of them pooled
    (disjoint groups) for M = 1..600 - how much of the truth-against-trials difference the
    mesh count makes (the truth pools 10 meshes, a stand-in trial 5, a series trial 30).
``series``
    open_y030 truths made as the series made its glass truth before 2026-12-20 (1000
    realizations, mesh scale 2, pool:10, grid 0.25 mm; seed 30 was the series' own), read on
    the cells of the excavation's and the MRI's committed fields at their calibration rows
    (``granmri.fields.measured_cell_means``, as the calibration reads its trials), beside the
    measured fields' widths and the committed trials' width at a/d 0.42
    (data_synthetic/series/model_cache): how far one such truth strays from the mean of many,
    which is why the series' glass truth now pools 800 meshes.
``trials``
    A glass trial at a/d 0.42 at the series' former trial settings (mesh scale 2, 10
    sub-ensembles of 100 realizations on 3 meshes each, grid 0.25 mm, read on the excavation
    field's cells) at calibration seeds ``--trial-seeds``: the spread of one such trial set,
    against the truths' of ``series``.
``render``
    The measurement against its own truth: one open_y030 truth (1000 realizations, pool:10,
    seed 30) rendered as the series renders it (MRI: 8 scans, 20 mm along x; excavation: 18
    layers) at render seeds ``--render-seeds`` and analysed by the series' pipelines; each
    measured width against the truth read on that measurement's cells
    (``granmri.fields.measured_cell_means``, as the calibration now reads its trials) over
    the glass rows of the committed field: the measurement's own bias and spread, beside the
    width error it quotes (the rows' scatter, ``mean_zone_width``).

``sets``
    Independent 40000-realization ensembles of open_y030 made as the series makes its glass
    truth and trials (``model.montecarlo.calibrate.subensembles``: 100 sub-ensembles of 8
    meshes, mesh scale 2, grid 0.25 mm): truths at ensemble seeds 30, 31 (trial 0, the
    scene's a/d) and trial sets at a/d 0.42 with calibration seeds 1, 2, 3 (trial 1, as
    ``calibrate_a_over_d`` seeds them; seed 1 is the committed one), each read on the
    committed excavation and MRI fields' cells at their glass rows with its jackknife; their
    spread against the jackknife (chi-square), with and without seed 1.  About 15 min of
    CPU per ensemble (``--sets-n`` makes it smaller, for a quick look).

CPU (2026-12-20): standin 6.4 s per seed, truth 1.3 s per seed, meshes 35 s + 60 s of fits,
series 15 s per truth, trials 26 s per seed, render 11 s + 10 s per seed and method.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._doc import recorder, write_doc_section  # noqa: E402

DOC = ROOT / "docs" / "calibration-bias.md"
SERIES = ROOT / "data_synthetic" / "series"
PARTS = ("standin", "truth", "meshes", "series", "trials", "render", "sets")


def _field_like(proto, D):
    ds = proto.drop_vars([v for v in ("D_sem", "band_density") if v in proto]).copy()
    ds["D"] = (proto["D"].dims, D)
    return ds


def standin(seeds, print_):
    from tests.model.montecarlo.test_calibrate import recovery_errors

    e = [recovery_errors(s) for s in seeds]   # the measurement of the test's rows "a/d 1.6 recovered ..."
    rel, pq, pt, err, ex = (np.array([d[k] for d in e]) for k in ("rel", "pull_quoted", "pull", "err", "exponent"))
    n = len(rel)
    print_(f"stand-in a/d 1.6, ensemble seeds {seeds[0]}..{seeds[-1]} ({n}):")
    print_(f"  a/d / 1.6 - 1: mean {rel.mean():+.4f} +- {rel.std(ddof=1) / np.sqrt(n):.4f} (standard error), "
           f"median {np.median(rel):+.4f}, sd {rel.std(ddof=1):.4f}, {rel.min():+.3f}..{rel.max():+.3f}")
    print_(f"  log(a/d / 1.6): mean {np.mean(np.log1p(rel)):+.4f} +- {np.std(np.log1p(rel), ddof=1) / np.sqrt(n):.4f}")
    print_(f"  pull, quoted error:         mean {pq.mean():+.3f} sd {pq.std(ddof=1):.3f}, "
           f"{pq.min():+.2f}..{pq.max():+.2f}")
    print_(f"  pull, + the truth's term:   mean {pt.mean():+.3f} sd {pt.std(ddof=1):.3f}, "
           f"{pt.min():+.2f}..{pt.max():+.2f}")
    print_(f"  quoted error / 1.6: mean {err.mean():.4f} ({err.min():.3f}..{err.max():.3f}); "
           f"exponent {ex.mean():.3f} +- {ex.std(ddof=1):.3f}")


def truth(seeds, print_):
    from model.montecarlo.calibrate import mean_zone_width
    from model.montecarlo.ensemble import run
    from tests.model.montecarlo.test_calibrate import _glass

    out = np.array([[(zw := mean_zone_width(run(_glass(1.6), 400, seed=s, grid=0.5, mesh_policy="pool:10").field,
                                             (6.8, 27.2))).width, zw.sem] for s in seeds])
    w, e = out.T
    sd = w.std(ddof=1) / w.mean()
    rows = float(np.sqrt(np.mean((e / w) ** 2)))
    print_(f"stand-in truth (a/d 1.6, 400 realizations, 10 meshes), ensemble seeds {seeds[0]}..{seeds[-1]} "
           f"({len(w)}), z = 6.8-27.2 mm:")
    print_(f"  width {w.mean():.4f} +- {w.std(ddof=1) / np.sqrt(len(w)):.4f} mm, relative sd {sd:.4f} "
           f"+- {sd / np.sqrt(2 * (len(w) - 1)):.4f}; rows' error (rms) {rows:.4f}; "
           f"the rest sqrt(sd^2 - rows^2) {np.sqrt(max(sd ** 2 - rows ** 2, 0)):.4f}")


def meshes(print_, n_mesh=600, per_mesh=50):
    from model.montecarlo.calibrate import mean_zone_width, subensemble_seeds
    from model.montecarlo.ensemble import run
    from tests.model.montecarlo.test_calibrate import _glass

    fields = [run(_glass(1.6), per_mesh, seed=s, grid=0.5).field for s in subensemble_seeds(827, 16, n_mesh)]
    D = np.stack([f["D"].values for f in fields])
    print_(f"width of M one-mesh ensembles pooled (a/d 1.6, {per_mesh} realizations each, {n_mesh} meshes in "
           "disjoint groups), z = 6.8-27.2 mm:")
    print_("  M     groups  width (mm)  +- (se)   sd")
    for M in (1, 2, 3, 5, 10, 20, 30, 60, 120, 600):
        if M > n_mesh:
            continue
        ws = np.array([mean_zone_width(_field_like(fields[0], D[g * M:(g + 1) * M].mean(0)), (6.8, 27.2)).width
                       for g in range(n_mesh // M)])
        se = ws.std(ddof=1) / np.sqrt(len(ws)) if len(ws) > 1 else float("nan")
        sd = ws.std(ddof=1) if len(ws) > 1 else float("nan")
        print_(f"  {M:<5d} {len(ws):<7d} {ws.mean():.4f}      {se:.4f}    {sd:.4f}")
    print_("  (the groups share the bank, so the widths of different M are correlated: their differences are "
           "better known than the +- say)")


def series(seeds, print_):
    from granmri.fields import load_field, measured_cell_means
    from model import load_scene
    from model.montecarlo.calibrate import mean_zone_width
    from model.montecarlo.ensemble import run

    fields = {k: load_field(SERIES / f"open_y030_{k}" / "field.nc") for k in ("excavation", "mri")}
    cals = {}
    for f in sorted((SERIES / "model_cache").glob("calibration-open_y030-glass-*.json")):
        d = json.loads(f.read_text())
        for kind, fld in fields.items():   # the field it was calibrated on: the one of its measured width
            meas = mean_zone_width(fld, tuple(d["z_range"]))
            if abs(meas.width - d["width_measured"]) < 1e-9:
                cals[kind] = d
                t042 = next(t for t in d["trials"] if abs(t["a_over_d"] - 0.42) < 1e-9)
                print_(f"open_y030 {kind}, z = {d['z_range'][0]:.2f}-{d['z_range'][1]:.2f} mm: measured width "
                       f"{meas.width:.4f} +- {meas.sem:.4f} mm; committed trial a/d 0.42: {t042['width']:.4f} +- "
                       f"{t042['width_err']:.4f} mm; calibrated a/d {d['a_over_d']:.4f} +- {d['a_over_d_err']:.4f}")
    sc = load_scene("open_y030")
    ws = {k: [] for k in cals}
    for s in seeds:
        f = run(sc, 1000, seed=s, scale=2.0, mesh_policy="pool:10", grid=0.25).field
        line = []
        for kind, d in cals.items():
            ws[kind].append(mean_zone_width(measured_cell_means(f[["D"]], fields[kind]), tuple(d["z_range"])).width)
            line.append(f"{kind} rows {ws[kind][-1]:.4f}")
        tag = " (the series' own)" if s == 30 else ""
        print_(f"  truth seed {s}{tag}: " + ", ".join(line) + " mm")
    for kind, d in cals.items():
        w = np.array(ws[kind])
        meas = d["width_measured"]
        t042 = next(t for t in d["trials"] if abs(t["a_over_d"] - 0.42) < 1e-9)
        own = w[list(seeds).index(30)] if 30 in seeds else float("nan")
        k = d["exponent"]
        print_(f"  {kind}: truths {w.mean():.4f} +- {w.std(ddof=1) / np.sqrt(len(w)):.4f} mm (sd "
               f"{w.std(ddof=1) / w.mean():.4f} relative); in a/d at exponent {k:.3f}: measured / own truth "
               f"{(meas / own - 1) / k:+.3f}, own truth / truths' mean {(own / w.mean() - 1) / k:+.3f}, "
               f"truths' mean / trial 0.42 {(w.mean() / t042['width'] - 1) / k:+.3f} +- "
               f"{np.hypot(w.std(ddof=1) / np.sqrt(len(w)) / w.mean(), t042['width_err'] / t042['width']) / k:.3f}")


def trials(seeds, print_):
    from granmri.fields import load_field
    from model import load_scene
    from model.montecarlo.calibrate import pooled_zone_width, subensemble_seeds
    from model.montecarlo.ensemble import run

    meas = load_field(SERIES / "open_y030_excavation" / "field.nc")
    grid = 0.25
    d = next(json.loads(f.read_text()) for f in sorted((SERIES / "model_cache").glob("calibration-open_y030-glass-*.json"))
             if json.loads(f.read_text())["z_range"][0] < 12)   # the excavation's (its rows start lower than the MRI's)
    zr, sc = tuple(d["z_range"]), load_scene("open_y030")
    ws = []
    for seed in seeds:
        sizes = [100] * 10
        fields = [run(sc, m, seed=s, grid=grid, mesh_policy="pool:3", scale=2.0).field
                  for m, s in zip(sizes, subensemble_seeds(seed, 1, 10))]   # trial 1 of 3: a/d 0.42
        zw, _ = pooled_zone_width(fields, sizes, zr, like=meas)
        ws.append(zw.width)
        print_(f"  trial a/d 0.42, calibration seed {seed}: {zw.width:.4f} +- {zw.sem:.4f} mm (jackknife)")
    w = np.array(ws)
    print_(f"open_y030 glass trial a/d 0.42 (excavation rows z = {zr[0]:.2f}-{zr[1]:.2f} mm), seeds "
           f"{seeds[0]}..{seeds[-1]}: {w.mean():.4f} +- {w.std(ddof=1) / np.sqrt(len(w)):.4f} mm, sd "
           f"{w.std(ddof=1) / w.mean():.4f} relative")


def render(seeds, print_):
    import subprocess
    import tempfile

    from granmri.fields import load_field, measured_cell_means, save_field
    from model import load_scene
    from model.montecarlo.calibrate import material_z_range, mean_zone_width
    from model.montecarlo.ensemble import run

    sys.path.insert(0, str(ROOT / "pipelines"))
    import make_synthetic as ms   # the series' own acquisitions (SERIES_MRI, SERIES_EXCAVATION)

    sc = load_scene("open_y030")
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
        tmp = Path(tmp)
        truth = run(sc, 1000, seed=30, scale=2.0, mesh_policy="pool:10", grid=0.25).field
        save_field(truth, tmp / "truth.nc")
        for kind in ("mri", "excavation"):
            zr = material_z_range(load_field(SERIES / f"open_y030_{kind}" / "field.nc"), sc, "glass")
            rel, quoted = [], []
            for s in seeds:
                raw, an = tmp / f"{kind}{s}" / "raw", tmp / f"{kind}{s}" / "an"
                opts = ["--mri", *ms.SERIES_MRI] if kind == "mri" else ["--excavation", *ms.SERIES_EXCAVATION]
                subprocess.run([py, str(ROOT / "pipelines" / "make_synthetic.py"), "open_y030", *opts, "--field",
                                str(tmp / "truth.nc"), "--seed", str(s), "-o", str(raw)], check=True,
                               capture_output=True, cwd=ROOT)
                analyze = ([py, str(ROOT / "pipelines" / "analyze_mri.py"), str(raw), "-o", str(an), "--no-progress"]
                           if kind == "mri" else
                           [py, str(ROOT / "pipelines" / "analyze_excavation.py"), str(raw / "photos"),
                            str(raw / "layers.csv"), "-o", str(an), "-q", "--no-figures"])
                subprocess.run(analyze, check=True, capture_output=True, cwd=ROOT)
                ds = load_field(an / "field.nc")
                wm = mean_zone_width(ds, zr)
                wt = mean_zone_width(measured_cell_means(truth[["D"]], ds), zr).width
                rel.append(wm.width / wt - 1)
                quoted.append(wm.sem / wm.width)
                print_(f"  {kind} render seed {s}: measured {wm.width:.4f} +- {wm.sem:.4f} mm, truth on its cells "
                       f"{wt:.4f} mm: {rel[-1]:+.4f}")
            r = np.array(rel)
            print_(f"{kind}, z = {zr[0]:.2f}-{zr[1]:.2f} mm, {len(r)} render seeds: measured / truth - 1 = "
                   f"{r.mean():+.4f} +- {r.std(ddof=1) / np.sqrt(len(r)):.4f}, sd {r.std(ddof=1):.4f}; quoted "
                   f"relative error (rows' scatter) rms {np.sqrt(np.mean(np.square(quoted))):.4f}")


def sets(print_, n=40000, truth_seeds=(30, 31), trial_seeds=(1, 2, 3)):
    from granmri.fields import load_field
    from model import load_scene
    from model.montecarlo.calibrate import material_z_range, pooled_zone_width, subensembles

    sc = load_scene("open_y030")
    meas = {k: load_field(SERIES / f"open_y030_{k}" / "field.nc") for k in ("excavation", "mri")}
    zr = {k: material_z_range(f, sc, "glass") for k, f in meas.items()}
    mats = sc.to_dict()["materials"]
    mats["glass"]["a_over_d"] = 0.42
    trial_scene = sc.replace(materials=mats)
    runs = [(f"truth seed {s}", sc, s, 0) for s in truth_seeds] + [(f"trial 0.42 seed {s}", trial_scene, s, 1)
                                                                     for s in trial_seeds]
    res = {k: [] for k in meas}
    for name, scene, seed, trial in runs:
        fields, sizes = subensembles(scene, n, groups=100, seed=seed, trial=trial, mesh_policy="pool:8", grid=0.25,
                                     scale=2.0)
        line = []
        for k, f in meas.items():
            zw, _ = pooled_zone_width(fields, sizes, zr[k], like=f)
            res[k].append((name, zw.width, zw.sem))
            line.append(f"{k} cells {zw.width:.4f} +- {zw.sem:.4f}")
        print_(f"  {name}: " + ", ".join(line) + " mm")
    for k, rows in res.items():
        w = np.array([r[1] for r in rows])
        e = np.array([r[2] for r in rows])
        for label, keep in (("all", np.ones(len(w), bool)),
                            ("without trial seed 1", np.array([r[0] != "trial 0.42 seed 1" for r in rows]))):
            if keep.sum() < 2:
                continue
            wk, ek = w[keep], e[keep]
            m = np.sum(wk / ek**2) / np.sum(1 / ek**2)
            chi2 = float(np.sum(((wk - m) / ek) ** 2))
            print_(f"{k}, {label} ({keep.sum()} ensembles): mean {wk.mean():.4f} mm, sd {wk.std(ddof=1) / wk.mean():.4f} "
                   f"relative, rms jackknife {np.sqrt(np.mean(ek**2)) / wk.mean():.4f}; chi-square {chi2:.1f} for "
                   f"{keep.sum() - 1} degrees of freedom")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30, help="stand-in ensemble seeds 0..N-1 (default 30)")
    ap.add_argument("--series-seeds", default="30-37", help="open_y030 truth seeds, A-B (default 30-37)")
    ap.add_argument("--trial-seeds", default="1-15", help="calibration seeds of the trials part, A-B (default 1-15)")
    ap.add_argument("--render-seeds", default="101-106", help="render seeds of the render part, A-B (default 101-106)")
    ap.add_argument("--sets-n", type=int, default=40000, help="realizations per ensemble of the sets part (default 40000)")
    ap.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated among {', '.join(PARTS)}")
    args = ap.parse_args(argv)
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    if not parts or set(parts) - set(PARTS):
        ap.error(f"--parts: expected names among {', '.join(PARTS)}, got {args.parts!r}")
    try:
        a, b = (int(x) for x in args.series_seeds.split("-"))
        ta, tb = (int(x) for x in args.trial_seeds.split("-"))
        ra, rb = (int(x) for x in args.render_seeds.split("-"))
    except ValueError:
        ap.error(f"--series-seeds, --trial-seeds, --render-seeds: expected A-B, got {args.series_seeds!r}, "
                 f"{args.trial_seeds!r}, {args.render_seeds!r}")
    titles = {"standin": "The stand-in recovery over seeds", "truth": "The stand-in truth's own width spread",
              "meshes": "Width against the meshes pooled", "series": "The series' glass truth",
              "trials": "The series' glass trial at a/d 0.42 over seeds",
              "render": "The measurement against its own truth, on its cells",
              "sets": "Independent 40000-realization ensembles against their jackknife"}
    for p in parts:
        lines = []
        print_ = recorder(lines)
        t = time.process_time()
        if p == "standin":
            standin(list(range(args.seeds)), print_)
        elif p == "truth":
            truth(list(range(100, 160)), print_)
        elif p == "meshes":
            meshes(print_)
        elif p == "series":
            series(list(range(a, b + 1)), print_)
        elif p == "trials":
            trials(list(range(ta, tb + 1)), print_)
        elif p == "render":
            render(list(range(ra, rb + 1)), print_)
        else:
            sets(print_, n=args.sets_n)
        print_(f"({time.process_time() - t:.0f} s of CPU)")
        write_doc_section(DOC, titles[p], lines)
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
