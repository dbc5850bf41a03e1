#!/usr/bin/env python3
"""Is the MRI field's D_sem honest?  Pulls (D - truth) / D_sem over cells and seeds.

``granmri.mri`` gives each cell a standard error D_sem from the spread between its
tracers, pooled with the cells of like gradient where a cell has few tracers, plus the
propagated error of the gradient correction.  This benchmark measures whether it is the
error of D: the pull p = (D - truth) / D_sem, truth the model's mean over the part of
the cell tracer centres reach (``granmri.fields.cell_means``), and its RMS (1 for an
honest error bar; the RMS of Student-t pulls from a variance estimated with few degrees
of freedom is above 1), with its standard error from a jackknife over the seeds, for
three kinds of cells:

- bottom-row step cells: the lowest row, where the model's reach mean is 0.05 .. 0.95
  (the split-bottom step is sharper than the 1 mm cells and 3-5 tracers sample it);
- single-tracer cells: every link from one tracer;
- the rest, split into zone cells (0.05 .. 0.95) and plateau cells.

Series:

1. the full-height 20-scan series of the open_y066 cell with the realistic seeds
   (``data_synthetic.mri.true_tracks``: true positions and links, so the error is the
   sampling by the seeds and the binning, as in bench_mri_series.py's ``--sampling``
   study), on ``data_synthetic.mri.smooth_band_field`` and on the Monte Carlo field
   ``data_synthetic/reference/mri_open_y066/field.nc``, seeds 1000 .. 1000 + N - 1;
2. rendered series (tests/granmri/test_mri.py's toy erf field, 6 scans, 5 slices, 25 mm
   field of view; located and linked by ``granmri.mri.analyze``), render seeds 0 .. N - 1.

Writes docs/mri-dsem.md.  Run: python3 run.py bench benchmarks/bench_mri_sem.py
[--seeds N] [--rendered N] [--library DIR] (``--library``: import granmri from another
checkout, e.g. an older commit's worktree, for a before/after comparison; written to a
section of its own, titled with that checkout's commit).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "mri-dsem.md"
KINDS = ("bottom step", "single tracer", "zone", "plateau")


def classify(fld, truth, bottom_row=True):
    """Masks of the four kinds of cells of ``fld`` (with a D and a D_sem), ``truth`` (z, y);
    ``bottom_row``: the field's lowest row is the cell's bottom (else no bottom-step cells)."""
    D, S, T = fld["D"].values, fld["D_sem"].values, fld["n_tracks"].values
    fin = np.isfinite(D) & np.isfinite(S) & (S > 0) & np.isfinite(truth)
    step = (truth > 0.05) & (truth < 0.95)
    bottom = np.zeros_like(fin)
    bottom[0] = bottom_row
    one = T == 1
    return {"bottom step": fin & bottom & step, "single tracer": fin & one & ~(bottom & step),
            "zone": fin & step & ~bottom & ~one, "plateau": fin & ~step & ~one & ~(bottom & step)}


def pulls_of(fld, truth, bottom_row=True):
    """Pulls per kind of cell: dict kind -> 1-D array."""
    p = (fld["D"].values - truth) / fld["D_sem"].values
    return {k: p[m] for k, m in classify(fld, truth, bottom_row).items()}


def summarize(per_seed):
    """Per kind: cells, pooled pull RMS, its jackknife standard error over the seeds, median
    |pull| (0.674 for Gaussian pulls), and the share beyond 3."""
    out = {}
    for k in KINDS:
        parts = [d[k] for d in per_seed]
        a = np.concatenate(parts)
        if a.size == 0:
            out[k] = dict(n=0, rms=np.nan, se=np.nan, median=np.nan, beyond3=np.nan)
            continue
        ss = np.array([np.sum(x ** 2) for x in parts])
        nn = np.array([x.size for x in parts])
        rms = float(np.sqrt(ss.sum() / nn.sum()))
        G = len(parts)
        loo = np.array([np.sqrt((ss.sum() - ss[i]) / max(nn.sum() - nn[i], 1)) for i in range(G)])
        se = float(np.sqrt((G - 1) / G * np.sum((loo - loo.mean()) ** 2)))
        out[k] = dict(n=int(a.size), rms=rms, se=se, median=float(np.median(np.abs(a))),
                      beyond3=float(np.mean(np.abs(a) > 3)))
    return out


def full_height(field, seeds, progress):
    from data_synthetic.mri import Acquisition, true_tracks
    from granmri.fields import cell_means
    from granmri.mri import displacement_field
    from model import load_scene

    scene = load_scene("open_y066")
    acq = Acquisition(n_scans=20)
    per = []
    for s in progress(seeds):
        tr = true_tracks(field, scene, seed=int(s), acquisition=acq)
        sz = _slice_z(scene, acq)
        fld = displacement_field(tr, step=acq.step, cell_width=float(scene.width), slice_z=sz, scene=scene.to_dict())
        per.append(pulls_of(fld, cell_means(field["D"], fld).transpose("z", "y").values))
    return summarize(per)


def _slice_z(scene, acq):
    """The slice heights of the full-height series: ``render_series`` without a ``z_range``
    places them every ``slice_spacing`` from half a spacing above the bottom to half a
    spacing below the top (checked against a rendered series' ``slice_z`` in
    bench_mri_series.py's rows, 42 slices 0.4 .. 33.2 mm for open_y066)."""
    sp, H = float(acq.slice_spacing), float(scene.height)
    return 0.5 * sp + sp * np.arange(int(np.floor((H - sp) / sp + 1e-9)) + 1)


def rendered(seeds, progress):
    sys.path.insert(0, str(ROOT))
    from tests.granmri.test_mri import SCENE, Z_RANGE, toy_field

    from data_synthetic.mri import render_series
    from granmri.fields import cell_means
    from granmri.mri import analyze

    field = toy_field()
    per = []
    for s in progress(seeds):
        r = render_series(field, SCENE, seed=int(s), n_scans=6, z_range=Z_RANGE, fov_x=25.0)
        fld = analyze(r.series).field
        per.append(pulls_of(fld, cell_means(field["D"], fld).transpose("z", "y").values, bottom_row=False))
    return summarize(per)


def table(name, summ):
    lines = [f"**{name}**", "", "| cells | n | pull RMS | +- (jackknife over seeds) | median \\|pull\\| | beyond 3 |",
             "|---|---|---|---|---|---|"]
    for k in KINDS:
        d = summ[k]
        lines.append(f"| {k} | {d['n']} | {d['rms']:.3f} | {d['se']:.3f} | {d['median']:.3f} | "
                     f"{100 * d['beyond3']:.1f} % |")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds of each full-height study (default 20)")
    ap.add_argument("--rendered", type=int, default=10, help="render seeds of the rendered study (default 10)")
    ap.add_argument("--library", default=None, help="import granmri from this checkout instead (written as its own doc section)")
    args = ap.parse_args(argv)
    if args.seeds < 2 or args.rendered < 0:
        print("bench_mri_sem.py: --seeds must be >= 2 and --rendered >= 0")
        return 2
    sys.path.insert(0, str(ROOT))
    if args.library:
        sys.path.insert(0, str(Path(args.library).resolve()))
    from tqdm import tqdm

    from data_synthetic.mri import smooth_band_field
    from granmri.fields import load_field
    from model import load_scene

    import granmri

    progress = lambda it: tqdm(list(it), leave=False)  # noqa: E731
    lib = Path(granmri.__file__).resolve().parents[1]
    t0, c0 = time.perf_counter(), time.process_time()
    scene = load_scene("open_y066")
    mc = ROOT / "data_synthetic" / "reference" / "mri_open_y066" / "field.nc"
    seeds = range(1000, 1000 + args.seeds)
    results = [("Full-height series, true tracks, smooth_band_field(open_y066), seeds "
                f"{seeds[0]}..{seeds[-1]}", full_height(smooth_band_field(scene), seeds, progress)),
               (f"Full-height series, true tracks, the Monte Carlo field {mc.relative_to(ROOT)}, seeds "
                f"{seeds[0]}..{seeds[-1]}", full_height(load_field(mc), seeds, progress))]
    if args.rendered:
        results.append((f"Rendered series (test_mri.py's toy field, 6 scans, 5 slices), render seeds "
                        f"0..{args.rendered - 1}", rendered(range(args.rendered), progress)))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    lines = []
    for name, summ in results:
        lines += table(name, summ) + [""]
    head = (f"granmri from {lib}; {wall:.0f} s wall, {cpu:.0f} s CPU, load average {os.getloadavg()[0]:.1f}")
    print(head)
    print("\n".join(lines))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from _doc import write_doc_section

    title = "pulls"
    if args.library:
        import subprocess

        rev = subprocess.run(["git", "-C", str(lib), "log", "-1", "--format=%h %s"], capture_output=True,
                             text=True).stdout.strip()
        title = f"pulls of another checkout's granmri ({rev[:60]})"
    write_doc_section(DOC, title, verbatim=True, lines=([
        "Written by `python3 run.py bench benchmarks/bench_mri_sem.py` "
        f"(--seeds {args.seeds} --rendered {args.rendered}); " + head.split("; ", 1)[1] + ".", "",
        "Pull = (D - truth) / D_sem per cell, truth the model's mean over the part of the cell tracer "
        "centres reach. An honest D_sem gives RMS 1 and median |pull| 0.674 (Gaussian); a variance "
        "estimated from a few tracers gives Student-t pulls, RMS above 1.", ""] + lines))
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
