"""Honesty of the a/d calibration's error bar: the seed-to-seed spread of the calibrated a/d against its quoted error.

    python3 run.py bench benchmarks/bench_calibration_spread.py [--seeds 1,2,3,4,5,6] [--decompose 16]

The corundum a/d of the synthetic series is calibrated on ``split_corundum_excavation``
(data_synthetic/series/series.toml's third [[calibration]]: trials at a/d = 0.5, 1, 2 x
0.11, mesh scale 2, each trial ``groups`` independent sub-ensembles with their own
meshes, its width error their jackknife, ``model.montecarlo.calibrate``).  This benchmark
runs that calibration, with the series' settings read from series.toml, at several
seeds (seed 1 is the series' own, read from the committed model cache; the others are
kept in ``--cache``, so a rerun computes only new seeds) on the one measured field, and prints per seed the
a/d, its quoted error and the trials' part of it (what another seed changes), then the
seed-to-seed SD of a/d against the RMS quoted trials' part, and per trial a/d the SD of
the trial width against its RMS jackknife error and the rows' error of the pooled field
(the error the calibration quoted before the sub-ensembles).

``--decompose G`` instead splits the width's variance of a trial into a mesh and a
realization part: G fixed meshes (seeds 1000 + g), on each 30 realizations and the next
30 (the differences of the two halves are the realizations' noise alone).

Both write their tables into docs/fit-estimators.md ("The corundum calibration's trial
spread", "The trial width's variance: meshes and realizations").  A calibration costs
about 400 s of CPU at the series' settings (1000 realizations and 30 meshes per trial; the
0.055 trial, whose mesh has 4 times the nodes, three quarters of it), 65-90 s with
``--trials 0.11,0.22``; the decomposition 4.5 s per mesh.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._doc import recorder, write_doc_section  # noqa: E402

SERIES = ROOT / "data_synthetic" / "series" / "series.toml"
DOC = ROOT / "docs" / "fit-estimators.md"


def _corundum_spec():
    from model.series_fit import read_series

    spec = read_series(SERIES)
    cs = next(c for c in spec.calibrations if c.material == "corundum")
    return spec, cs


def calibrations(seeds, print_, cache, trials=None):
    """The corundum calibration of the series at each seed (the series' own from the
    committed model cache when it is there, the others from / into ``cache``); returns the
    records (:func:`model.series_fit.calibration_record`)."""
    import json

    from granmri.fields import load_field
    from model import load_scene
    from model.montecarlo.calibrate import calibration_material, material_z_range
    from model.series_fit import cached_json, calibration_key, calibration_record, calibration_settings

    spec, cs = _corundum_spec()
    scene = load_scene(cs.scene)
    ds = load_field(cs.field)
    material = calibration_material(scene, cs.material)
    st = calibration_settings(cs, spec.model)
    if trials is not None:
        st["trials"] = [float(t) for t in trials]
    z_range = material_z_range(ds, scene, material)
    print_(f"{Path(cs.field).parent.name}, {material}: trials at a/d = "
           f"{'0.5, 1, 2 x the scene' if st['trials'] is None else ', '.join(f'{t:g}' for t in st['trials'])}, "
           f"{st['n']} realizations per trial in {st['groups']} "
           f"sub-ensembles of {st['mesh_policy']}, mesh scale {st['scale']:g}, z = {z_range[0]:.2f}-{z_range[1]:.2f} mm")
    print_("")
    print_("| seed | a/d | quoted error | trials' part | widths (mm) +- jackknife | trials' CPU (s) |")
    print_("|---|---|---|---|---|---|")
    out = []
    for s in seeds:
        st_s = {**st, "seed": int(s)}
        key = calibration_key(cs.field, scene, material, st_s)
        committed = SERIES.parent / "model_cache" / f"{key}.json"

        def compute():
            c0 = time.process_time()
            rec = calibration_record(ds, scene, material, {**st_s, "z_range": list(z_range)})
            return {**rec, "cpu_s": time.process_time() - c0}

        rec = json.loads(committed.read_text()) if committed.is_file() else cached_json(cache, key, compute)[0]
        t = rec["trials"]
        ws = ", ".join(f"{r['width']:.3f} +- {r['width_err']:.3f}" for r in t)
        cpu = rec.get("cpu_s")
        print_(f"| {s} | {rec['a_over_d']:.4f} | {rec['a_over_d_err']:.4f} | {rec['a_over_d_err_trials']:.4f} | {ws} | "
               + (f"{cpu:.0f}" if cpu is not None else f"(series cache; {rec['compute_s']:.0f} s wall)") + " |")
        out.append(rec)
    ad = np.array([c["a_over_d"] for c in out])
    q = np.sqrt(np.mean([c["a_over_d_err_trials"] ** 2 for c in out]))
    qt = np.sqrt(np.mean([c["a_over_d_err"] ** 2 for c in out]))
    sd = ad.std(ddof=1)
    rel = 1 / np.sqrt(2 * (len(ad) - 1))
    print_("")
    print_(f"a/d over {len(ad)} seeds: mean {ad.mean():.4f}, SD {sd:.4f} ({100 * sd / ad.mean():.1f} %, itself "
           f"+- {100 * rel:.0f} %); RMS quoted trials' part {q:.4f}: spread / quoted = {sd / q:.2f}; RMS quoted "
           f"error {qt:.4f} (with the measured width's {out[0]['width_measured']:.3f} +- "
           f"{out[0]['width_measured_err']:.3f} mm, the same for every seed)")
    print_("")
    print_("| trial a/d | width mean (mm) | SD over seeds (mm) | RMS jackknife error (mm) | SD / jackknife "
           "| RMS rows' error (mm) | SD / rows' |")
    print_("|---|---|---|---|---|---|---|")
    for i, r0 in enumerate(out[0]["trials"]):
        w = np.array([c["trials"][i]["width"] for c in out])
        jk = np.sqrt(np.mean([c["trials"][i]["width_err"] ** 2 for c in out]))
        rw = np.sqrt(np.mean([c["trials"][i]["width_err_rows"] ** 2 for c in out]))
        print_(f"| {r0['a_over_d']:g} | {w.mean():.3f} | {w.std(ddof=1):.3f} | {jk:.3f} | {w.std(ddof=1) / jk:.2f} | "
               f"{rw:.3f} | {w.std(ddof=1) / rw:.1f} |")
    return out


def decompose(n_meshes, print_):
    """The width's variance of one trial (split_corundum, a/d 0.11) per mesh and per realization."""
    from model import load_scene
    from model.montecarlo.calibrate import mean_zone_width, material_z_range
    from granmri.fields import load_field
    from model.montecarlo.ensemble import run

    spec, cs = _corundum_spec()
    scene = load_scene(cs.scene)
    z_range = material_z_range(load_field(cs.field), scene, "corundum")
    c0 = time.process_time()
    half = []
    for g in range(n_meshes):
        r1 = run(scene, 30, seed=1000 + g, grid=0.5, mesh_policy="fixed", scale=2.0).field
        r2 = run(scene, 60, seed=1000 + g, grid=0.5, mesh_policy="fixed", scale=2.0).field
        second = r2.copy()
        second["D"] = 2 * r2["D"] - r1["D"]          # realizations 30..59 of the same mesh
        half.append((mean_zone_width(r1, z_range).width, mean_zone_width(second, z_range).width))
    a = np.array(half)
    m = a.mean()
    var_r = np.var(a[:, 0] - a[:, 1], ddof=1) / 2       # 30 realizations' noise on one mesh
    var_all = np.var(a.ravel(), ddof=1)                 # mesh + 30 realizations
    var_m = max(var_all - var_r, 0.0)
    sm, sr = 100 * np.sqrt(var_m) / m, 100 * np.sqrt(30 * var_r) / m
    print_(f"split_corundum, a/d 0.11, mesh scale 2, {n_meshes} fixed meshes x 2 x 30 realizations, "
           f"z = {z_range[0]:.2f}-{z_range[1]:.2f} mm ({time.process_time() - c0:.0f} s CPU):")
    print_(f"- mean width {m:.3f} mm; SD of one mesh's 30 realizations {100 * np.sqrt(var_all) / m:.1f} %, of "
           f"which the realizations' {100 * np.sqrt(var_r) / m:.1f} % (from the halves' differences)")
    print_(f"- per mesh sigma_m = {sm:.1f} %, per realization sigma_r = {sr:.0f} % of the width: an ensemble of M "
           f"meshes and N realizations has SD sqrt(sigma_m^2 / M + sigma_r^2 / N)")
    for M, N in ((10, 300), (10, 1000), (30, 1000), (100, 1000)):
        print_(f"  - M = {M}, N = {N}: {np.sqrt(sm ** 2 / M + sr ** 2 / N):.1f} %")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3,4,5,6", help="calibration seeds, comma separated (1: the series')")
    ap.add_argument("--decompose", type=int, metavar="G", help="the mesh / realization decomposition over G meshes "
                    "instead of the calibrations")
    ap.add_argument("--trials", default=None, help="a/d of the trials, comma separated (default: the series', 0.5, "
                    "1, 2 x 0.11; e.g. 0.11,0.22 for a cheaper check of the same estimator: the 0.055 trial's "
                    "mesh has 4 times the nodes and costs 3/4 of a calibration)")
    ap.add_argument("--cache", default=None, help="folder that keeps the calibrations of the other seeds (default: "
                    "model.series_fit.default_cache(); the series' own seed is read from the committed model cache)")
    ap.add_argument("--no-doc", action="store_true", help="do not write docs/fit-estimators.md")
    args = ap.parse_args(argv)
    lines = []
    print_ = recorder(lines)
    if args.decompose:
        decompose(args.decompose, print_)
        section = "The trial width's variance: meshes and realizations"
    else:
        from model.series_fit import default_cache

        trials = None if args.trials is None else [float(t) for t in args.trials.split(",")]
        calibrations([int(s) for s in args.seeds.split(",")], print_, args.cache or default_cache(), trials)
        section = ("The corundum calibration's trial spread" if trials is None
                   else f"A cheaper check of the corundum calibration (trials {args.trials})")
    if not args.no_doc:
        write_doc_section(DOC, section, lines, verbatim=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
