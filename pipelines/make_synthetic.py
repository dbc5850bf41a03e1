#!/usr/bin/env python3
"""Render a synthetic dataset of known truth (MRI scans or excavation photos) from a model field.

    make_synthetic.py SCENE --mri [--field FIELD.nc] [--format nifti|dicom|paravision|tiff|npz] -o DIR/
    make_synthetic.py SCENE --mri --transient K [--transient-start FIELD.nc | --transient-widen MM] -o DIR/
    make_synthetic.py SCENE --excavation [--field FIELD.nc] -o DIR/
    make_synthetic.py --series [--only PATTERN] [--surrogate] -o data_synthetic/series/

Without ``--field`` the Monte Carlo model is run for the scene first
(``--realizations`` bands, ``--seed``); a given field must be of the scene's cell.
``--mri`` writes one scan per slider step, ``experiment.toml``, the truth table and
``field.nc``; ``--excavation`` writes ``photos/``, ``layers.csv``, ``rig.json`` and
``truth/``; ``--csv`` also writes the field as CSV.  DIR/ is written as a whole at the end: an interrupted run leaves the
previous output or none.

``--series`` makes the synthetic series of the paper's scenes (closed cells h = 5, 8, 10,
11, 12.5, 14 mm; open cells y = 3.0, 6.6, 9.4 mm), each as MRI and as excavation: per
scene the Monte Carlo truth (``--realizations``, ``--scale``, the scene's seed), then per
method the raw data rendered by this program and analysed by ``analyze_mri.py`` or
``analyze_excavation.py``; DIR/NAME/ gets the measured ``field.nc`` (float32, on a grid
spanning the cell) and ``meta.json`` (seeds, commands, versions, times), DIR/series.toml
lists the experiments and the a/d calibrations (``split_corundum_excavation``: the split
corundum cell as excavation, made for the corundum's calibration alone).  The raw data
are regenerated from the seeds (``--keep-raw WORK/``
keeps them).  ``--only`` picks experiments by name (shell patterns, comma separated:
``'*_mri'``); ``--surrogate`` also writes the Monte Carlo surrogate's cache of every
scene into DIR/surrogate_cache/ (``model.surrogate``; ``--surrogate-only``: that alone).  Each DIR/NAME/ is replaced as a
whole when it is complete.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import (InputError, check_output, command_line, help_text, output_folder,  # noqa: E402
                         require_int, require_positive, run_cli)

MRI_ONLY = ("format", "scans", "z_range", "fov_x", "binarize", "compact")


def parse(argv):
    from model.scene import list_scenes

    ap = argparse.ArgumentParser(prog="make_synthetic.py", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="shipped scenes: " + ", ".join(list_scenes()))
    ap.add_argument("scene", nargs="?", default=None,
                    help="scene TOML file or the name of a shipped scene (listed below); not with --series")
    kind = ap.add_mutually_exclusive_group(required=True)
    kind.add_argument("--mri", action="store_true", help="render an MRI scan series")
    kind.add_argument("--excavation", action="store_true", help="render excavation layer photos")
    kind.add_argument("--series", action="store_true",
                      help="the synthetic series of the paper's scenes, MRI and excavation, measured (see above)")
    ap.add_argument("--only", default=None, metavar="PATTERN",
                    help="--series: experiments to make, shell patterns on their names, comma separated "
                         "(default all 18)")
    ap.add_argument("--keep-raw", default=None, metavar="WORK",
                    help="--series: keep the truth fields, raw data and analyses in this folder (default: a "
                         "temporary folder, removed)")
    ap.add_argument("--surrogate", action="store_true",
                    help="--series: also write the Monte Carlo surrogate cache of each scene into "
                         "OUT/surrogate_cache/")
    ap.add_argument("--surrogate-only", action="store_true",
                    help="--series: only the surrogate cache (no experiments; series.toml rewritten from the folder)")
    ap.add_argument("--surrogate-n", type=int, default=SERIES_SURROGATE_N,
                    help=f"--series --surrogate: realizations per grid ratio (default {SERIES_SURROGATE_N})")
    ap.add_argument("--scale", type=float, default=None,
                    help="mesh scale of the model run (default 1; --series: 2)")
    ap.add_argument("--field", help="displacement field (.nc) of the scene's cell to render; default: run the model")
    ap.add_argument("--format", default=None, choices=["nifti", "dicom", "paravision", "tiff", "npz"],
                    help="MRI: scan file format (default npz)")
    ap.add_argument("--seed", type=int, default=0,
                    help="random seed of the model run and the rendering; the same seed gives the same "
                         "dataset (default 0)")
    ap.add_argument("--realizations", type=int, default=None,
                    help="Monte Carlo realizations when no --field is given (default 400; --series: 1000)")
    ap.add_argument("--scans", type=int, default=None, help="MRI: number of scans, >= 2 (default 20)")
    ap.add_argument("--layers", type=int, default=None, help="excavation: number of layers, >= 1 (default 22)")
    ap.add_argument("--z-range", type=float, nargs=2, default=None, metavar=("ZMIN", "ZMAX"),
                    help="MRI: heights of the first and last slice centre, mm (default: full height)")
    ap.add_argument("--fov-x", type=float, default=None, help="MRI: field of view along x, mm (default 40)")
    ap.add_argument("--binarize", type=float, default=None, metavar="FRACTION",
                    help="MRI: threshold the images at FRACTION (0..1.5) of the peak tracer signal "
                         "(0/1 images, paper Fig. 3c)")
    ap.add_argument("--compact", action="store_true",
                    help="MRI (npz): store images as uint8 in steps of half the noise sigma and truth.csv.gz")
    ap.add_argument("--transient", type=int, default=None, metavar="K",
                    help="MRI: the field moves from a start field to the stationary one over the first K steps "
                         "(field.nc then holds the truth of every step; default: none, a stationary field)")
    ap.add_argument("--transient-start", default=None, metavar="FIELD.nc",
                    help="MRI with --transient: the start field (for example another scene's field; default: "
                         "the stationary field widened by --transient-widen)")
    ap.add_argument("--transient-widen", type=float, default=1.5, metavar="MM",
                    help="MRI with --transient and no --transient-start: start from the zone widened by a "
                         "Gaussian of MM along y (default 1.5)")
    ap.add_argument("--csv", action="store_true",
                    help="also write the rendered field as CSV (y, z, D, D_sem, count): field.csv (MRI) or "
                         "truth/field.csv (excavation)")
    ap.add_argument("-o", "--out", required=True,
                    help="output dataset folder (new, or one written by a granmri program before: it is replaced)")
    args = ap.parse_args(argv)
    if args.series:
        return parse_series(args)
    if args.scene is None:
        raise InputError("give a SCENE (or --series)")
    for k in ("only", "keep_raw"):
        if getattr(args, k) is not None:
            raise InputError(f"--{k.replace('_', '-')} applies to --series only")
    if args.surrogate or args.surrogate_only:
        raise InputError("--surrogate and --surrogate-only apply to --series only")
    args.scale = 1.0 if args.scale is None else args.scale
    require_positive("--scale", args.scale, "a positive mesh scale")
    if args.excavation:
        for k in MRI_ONLY:
            if getattr(args, k) not in (None, False):
                raise InputError(f"--{k.replace('_', '-')} applies to --mri only")
    elif args.layers is not None:
        raise InputError("--layers applies to --excavation only")
    args.format = args.format or "npz"
    if args.field is not None and args.realizations is not None:
        raise InputError("--realizations applies only without --field (the model is not run)")
    args.realizations = 400 if args.realizations is None else args.realizations
    require_int("--realizations", args.realizations, 1)
    require_int("--scans", args.scans, 2)
    require_int("--layers", args.layers, 1)
    if args.fov_x is not None:
        require_positive("--fov-x", args.fov_x)
    if args.binarize is not None and not (0 < args.binarize < 1.5):
        raise InputError(f"--binarize must be a fraction of the peak signal in (0, 1.5), got {args.binarize}")
    if args.z_range is not None:
        z0, z1 = args.z_range
        if not (math.isfinite(z0) and math.isfinite(z1)) or z0 >= z1:
            raise InputError(f"--z-range ZMIN ZMAX must be two heights with ZMIN < ZMAX, got {z0:g} {z1:g}")
    if args.compact and args.format != "npz":
        raise InputError("--compact needs --format npz")
    if (args.transient is not None or args.transient_start) and not args.mri:
        raise InputError("--transient and --transient-start render MRI series: give --mri")
    if args.transient_start and args.transient is None:
        raise InputError("--transient-start needs --transient K")
    if args.transient is not None:
        n_steps = (20 if args.scans is None else args.scans) - 1
        if not 0 <= args.transient < n_steps:
            raise InputError(f"--transient must be a number of steps from 0 to {n_steps - 1} "
                             f"(the series has {n_steps} steps), got {args.transient}")
        if args.transient_start is None:
            require_positive("--transient-widen", args.transient_widen)
    check_output(args.out, inputs=[args.field, args.transient_start])
    return args


def model_field(scene, args):
    """The field to render: ``--field`` if given (checked against the scene), else a Monte
    Carlo ensemble."""
    from granmri.compare import check_field_scene
    from granmri.fields import load_field

    if args.field:
        field = load_field(args.field)
        check_field_scene(field, scene, name=args.field)
        return field
    from model.montecarlo.ensemble import simulate

    return simulate(scene, args.realizations, seed=args.seed, scale=args.scale, progress=True)


def transient_truth(field, args, n_scans):
    """The truth of a series with an initial transient of ``--transient`` steps."""
    from data_synthetic.mri import transient_field, widened_field
    from granmri.fields import load_field

    if args.transient_start:
        start = load_field(args.transient_start)
    else:
        start = widened_field(field, args.transient_widen)
    return transient_field(field, start, steps=args.transient, n_steps=n_scans - 1)


def main(argv):
    args = parse(argv)
    if args.series:
        return make_series(args, argv)
    from model import load_scene

    scene = load_scene(args.scene)
    if args.z_range is not None:
        z0, z1 = args.z_range
        if z0 < 0 or z1 > scene.height:
            raise InputError(f"--z-range {z0:g} {z1:g} must lie inside the cell height 0..{scene.height:g} mm "
                             f"of scene {scene.name!r}")
    # a given field is read and checked against the scene before any file is written
    field = model_field(scene, args) if args.field else None
    note = command_line("make_synthetic.py", argv)
    with output_folder(args.out, inputs=[args.field, args.transient_start], note=note) as tmp:
        if field is None:
            field = model_field(scene, args)
        if args.mri:
            from data_synthetic.mri import make_dataset

            kw = {} if args.scans is None else {"n_scans": args.scans}
            if args.z_range is not None:
                kw["z_range"] = tuple(args.z_range)
            if args.fov_x is not None:
                kw["fov_x"] = args.fov_x
            if args.binarize is not None:
                kw["binarize"] = args.binarize
            if args.transient is not None:
                field = transient_truth(field, args, kw.get("n_scans", 20))
            if args.compact:
                kw.update(npz_dtype="uint8", npz_quantum=0.5, truth_name="truth.csv.gz")
            info = make_dataset(field, scene, tmp, format=args.format, seed=args.seed, progress=True, **kw)
        else:
            from data_synthetic.excavation import make_dataset

            kw = {} if args.layers is None else {"n_layers": args.layers}
            info = make_dataset(field, scene, tmp, seed=args.seed, progress=True, **kw)
        if args.csv:
            from granmri.fields import save_field_csv

            save_field_csv(field, tmp / ("field.csv" if args.mri else "truth/field.csv"))
    print(f"make_synthetic.py: wrote {Path(args.out)}/ ({info})")
    return 0


# --------------------------------------------------------------------------- the series
#: The series of the paper's scenes: (scene, seed).  The seed seeds the scene's Monte
#: Carlo truth and the rendering of both methods.
SERIES = (("closed_h05", 5), ("closed_h08", 8), ("closed_h10", 10), ("closed_h11", 11), ("closed_h125", 125),
          ("closed_h14", 14), ("open_y030", 30), ("open_y066", 66), ("open_y094", 94))
#: Experiments made only for an a/d calibration (scene, seed, method): the paper's own
#: calibration geometry of a/d, the single-material split cell (paper Fig. 4), measured by
#: excavation; not an [[experiment]] of series.toml (a one-material cell has no friction
#: ratio), only a [[calibration]].
SERIES_CALIBRATION_SCENES = (("split_corundum", 40, "excavation"),)
#: Scenes whose truth is an a/d calibration's reference: its zone width must be the mean
#: ensemble's to a fraction of the 3 % a/d bar (issue 14), while one 1000-realization,
#: 10-mesh ensemble is off it by 2-3 % in width (7-9 % in a/d at the exponent 0.31;
#: docs/calibration-bias.md).  These truths pool independent sub-ensembles
#: (model.montecarlo.calibrate.subensembles, seeded by the scene's seed, trial 0):
#: 40000 realizations on 100 x 8 = 800 meshes, about 0.3 % in width (the realizations'
#: 41 % / sqrt(40000) and the meshes' 4-8 % / sqrt(800), docs/fit-estimators.md), about
#: 10 min of CPU at mesh scale 2.  --realizations does not change them.
SERIES_PRECISE_TRUTHS = {"open_y030": {"n": 40000, "groups": 100, "mesh_policy": "pool:8"}}
#: The [[calibration]] entries of series.toml: (experiment, scene, material, own trial
#: settings).  Glass on open_y030 (its zone runs in the glass above z = 11-13 mm), corundum
#: on the split cell (open_y094's zone stays in the corundum as one step over only ~10 rows:
#: its width, hence a/d, is 2-3x less precise there).  A trial is run as independent
#: sub-ensembles with their own meshes (the width's error is their jackknife,
#: model.montecarlo.calibrate; docs/fit-estimators.md) and read on the measured field's
#: cells.  Glass: 40000 realizations in 100 sub-ensembles of 8 meshes each, as precise as
#: its truth (SERIES_PRECISE_TRUTHS; the MRI and the excavation share the trials, about
#: 35 min of CPU for the three); corundum: 1000 in 10 of 3 meshes (its mesh is 5x finer,
#: and its truth is one 10-mesh ensemble).
SERIES_CALIBRATION_TRIALS = {"n": 1000, "groups": 10, "mesh_policy": "pool:3"}
SERIES_GLASS_TRIALS = SERIES_PRECISE_TRUTHS["open_y030"]   # the trials as precise as the truth
SERIES_CALIBRATIONS = (("open_y030_excavation", "open_y030", "glass", SERIES_GLASS_TRIALS),
                       ("open_y030_mri", "open_y030", "glass", SERIES_GLASS_TRIALS),
                       ("split_corundum_excavation", "split_corundum", "corundum", SERIES_CALIBRATION_TRIALS))
SERIES_TITLE = "Closed and open cells, paper scenes"
#: The compact acquisitions of the series (options of this program): 8 MRI scans of a
#: 20 mm field of view along x, closed cells up to z = 24.4 mm (the zone stays below
#: about 20 mm; the glass above does not move), open cells over the full height; 18
#: excavation layers.
SERIES_MRI = ("--scans", "8", "--fov-x", "20", "--compact")
SERIES_MRI_CLOSED_Z = ("--z-range", "0.4", "24.4")
SERIES_EXCAVATION = ("--layers", "18")
SERIES_REALIZATIONS = 1000
SERIES_SCALE = 2.0
#: The truth averages over 10 meshes (a fixed mesh's disorder biases D beyond its D_sem).
SERIES_MESH_POLICY = "pool:10"
SERIES_SURROGATE_SEED = 0
SERIES_SURROGATE_N = 200
#: Sub-ensembles of the surrogate: its Monte Carlo error is a jackknife over them, with splits - 1
#: degrees of freedom (with 4 it came out 4-6x too small in 2 of 10 seeds, model.surrogate.DEFAULT_SPLITS).
SERIES_SURROGATE_SPLITS = 20
SERIES_FORBIDDEN = ("field", "format", "scans", "layers", "z_range", "fov_x", "binarize", "compact", "transient",
                    "transient_start", "csv")


def series_plan():
    """The series' experiments in order: a list of dicts name, scene, method, seed,
    calibration_only (an experiment made only for an a/d calibration,
    ``SERIES_CALIBRATION_SCENES``)."""
    return ([{"name": f"{scene}_{method}", "scene": scene, "method": method, "seed": seed, "calibration_only": False}
             for scene, seed in SERIES for method in ("mri", "excavation")]
            + [{"name": f"{scene}_{method}", "scene": scene, "method": method, "seed": seed, "calibration_only": True}
               for scene, seed, method in SERIES_CALIBRATION_SCENES])


def parse_series(args):
    """Check the options of ``--series``."""
    import fnmatch

    if args.scene is not None:
        raise InputError("--series makes the series' own scenes; give no SCENE")
    for k in SERIES_FORBIDDEN:
        if getattr(args, k) not in (None, False):
            raise InputError(f"--{k.replace('_', '-')} does not apply to --series (its acquisitions are fixed)")
    if args.seed != 0:
        raise InputError("--seed does not apply to --series (each scene has its seed, in series.toml)")
    args.realizations = SERIES_REALIZATIONS if args.realizations is None else args.realizations
    require_int("--realizations", args.realizations, 1)
    require_int("--surrogate-n", args.surrogate_n, 1)
    if args.surrogate_n % SERIES_SURROGATE_SPLITS:
        raise InputError(f"--surrogate-n must be a multiple of {SERIES_SURROGATE_SPLITS} (the surrogate's "
                         f"sub-ensembles), got {args.surrogate_n}")
    args.surrogate = args.surrogate or args.surrogate_only
    args.scale = SERIES_SCALE if args.scale is None else args.scale
    require_positive("--scale", args.scale, "a positive mesh scale")
    plan = series_plan()
    if args.only:
        pats = [p.strip() for p in args.only.split(",") if p.strip()]
        plan = [e for e in plan if any(fnmatch.fnmatchcase(e["name"], p) for p in pats)]
        if not plan:
            names = ", ".join(e["name"] for e in series_plan())
            raise InputError(f"--only {args.only}: matches no experiment of the series ({names})")
    args.plan = plan
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"-o {out}: is a file; expected the series folder")
    for e in ([] if args.surrogate_only else plan):
        check_output(out / e["name"])
    if args.keep_raw is not None:
        kr = Path(args.keep_raw).resolve()
        if kr == out.resolve() or out.resolve() in kr.parents:
            raise InputError(f"--keep-raw {args.keep_raw}: inside the series folder -o {out}; name another folder")
    return args


def _versions():
    import platform
    import subprocess

    import numba
    import numpy
    import scipy
    import xarray

    import granmri

    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parents[1],
                                capture_output=True, text=True, timeout=10).stdout.strip()
    except OSError:
        commit = ""
    return {"granmri": granmri.__version__, "git_commit": commit, "python": platform.python_version(),
            "numpy": numpy.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
            "xarray": xarray.__version__}


def _truth_noise(field):
    """Largest D_sem of a Monte Carlo field and its median in the zone (0.05 < D < 0.95)."""
    import numpy as np

    D, S = field["D"].values, field["D_sem"].values
    zone = (D > 0.05) & (D < 0.95)
    return {"D_sem_max": round(float(np.nanmax(S)), 5),
            "D_sem_median_zone": round(float(np.nanmedian(S[zone])), 5) if zone.any() else None}


def compact_field(field, scene, *, history=""):
    """A measured field stored compactly, the scene attached, the grid extended with empty
    rows and columns (no data) so that it spans the scene's cell
    (``granmri.compare.check_field_scene``).

    Kept: D, D_sem (float32), count (int32); the part of each cell that tracer centres
    reach (the coordinates ``granmri.fields.REACH_COORDS``, mm, where ``field`` has them;
    an added cell: its whole extent, ``granmri.fields.cell_edges``, it has no data); the
    zone fits to the tracers per profile (``granmri.profiles.ZONE_VARS`` and the attribute
    ``zone_along``, where ``field`` has them; float32, an added profile: NaN, its counts and
    flags 0).  Not kept: the per-tracer points (``granmri.profiles.POINT_VARS``, ~330 kB a
    field) and every other variable."""
    import numpy as np

    from granmri.fields import REACH_COORDS, cell_edges, make_field
    from granmri.profiles import ZONE_VARS

    def span(v, top):
        v = np.asarray(v, float)
        step = float(np.median(np.diff(v))) if v.size > 1 else top
        lo = int(max(0, np.ceil((v[0] - step) / step - 1e-9)))
        hi = int(max(0, np.ceil((top - step - v[-1]) / step - 1e-9)))
        return np.concatenate([v[0] - step * np.arange(lo, 0, -1), v, v[-1] + step * np.arange(1, hi + 1)]), lo

    y, iy = span(field["y"].values, scene.width)
    z, iz = span(field["z"].values, scene.height)
    shape = (z.size, y.size)
    at = {"y": (y, iy, field["y"].size), "z": (z, iz, field["z"].size)}
    out = {}
    for var, fill in (("D", np.nan), ("D_sem", np.nan), ("count", 0)):
        a = np.full(shape, fill, dtype=float)
        v = field[var].transpose("z", "y").values
        a[iz:iz + v.shape[0], iy:iy + v.shape[1]] = v
        out[var] = a
    hist = "; ".join(h for h in (field.attrs.get("history", ""), history) if h)
    f = make_field(y, z, out["D"], out["D_sem"], out["count"], source=field.attrs.get("source", ""),
                   history=hist, scene=scene)
    f["D"] = f["D"].astype(np.float32)
    f["D_sem"] = f["D_sem"].astype(np.float32)
    for c, names in REACH_COORDS.items():
        if not all(n in field.coords for n in names):
            continue
        full, i0, n = at[c]
        e = cell_edges(full)
        for n_, bound in zip(names, (e[:-1].copy(), e[1:].copy())):
            bound[i0:i0 + n] = np.asarray(field[n_].values, float)
            f = f.assign_coords({n_: (c, bound)})
            f[n_].attrs.update(field[n_].attrs)
    along = field.attrs.get("zone_along")
    if along in ("y", "z") and all(v in field.data_vars for v in ZONE_VARS):
        other = "z" if along == "y" else "y"
        full, i0, n = at[other]
        for var in ZONE_VARS:
            v = np.asarray(field[var].values)
            integer = np.issubdtype(v.dtype, np.integer) or v.dtype == bool
            a = np.zeros(full.size, np.int32) if integer else np.full(full.size, np.nan, np.float32)
            a[i0:i0 + n] = v
            f[var] = ((other,), a)
            f[var].attrs.update(field[var].attrs)
        f.attrs["zone_along"] = along
    f["y"] = f["y"].astype(np.float32)
    f["z"] = f["z"].astype(np.float32)
    return f


def _write_series_toml(out, args):
    import json

    from granmri.report import write_text
    from model.surrogate import DEFAULT_RATIOS

    lines = [f'title = "{SERIES_TITLE}"', "",
             "# The settings of the committed Monte Carlo surrogate cache: model.surrogate.fit_friction_ratio_mc(",
             "#   field, scene, **model.surrogate.series_settings(this file)) reads it instead of running the",
             "# Monte Carlo.  scale is the mesh scale of the truth fields (each experiment's meta.json).",
             "[surrogate]", 'cache = "surrogate_cache"', f"n = {int(args.surrogate_n)}",
             f"seed = {SERIES_SURROGATE_SEED}", f"scale = {float(args.scale)!r}", "grid = 0.5", f"splits = {SERIES_SURROGATE_SPLITS}",
             "ratios = [" + ", ".join(repr(float(r)) for r in DEFAULT_RATIOS) + "]", "",
             "# The Monte Carlo model each experiment is compared with (model.series_fit): the truth's mesh",
             "# scale and mesh policy, fewer realizations.",
             "[model]", "n = 300", "seed = 1", f"scale = {float(args.scale)!r}", "grid = 0.5",
             f'mesh_policy = "{SERIES_MESH_POLICY}"', ""]
    lines += ["# The a/d calibrations (model.series_fit, model.montecarlo.calibrate): the zone width of an",
              "# experiment matched by Monte Carlo trials at a/d = 0.5, 1 and 2 times the scene's (mesh",
              "# scale 2 = the truth's, seed 1 of [model]), each run as independent sub-ensembles with their",
              "# own seeds and meshes (the width's error is their jackknife, which sees the meshes'",
              "# disorder) on a 0.25 mm grid and read on the measured field's cells, on the rows where the",
              "# zone runs inside that material as one step (model.montecarlo.calibrate.material_z_range).",
              "# Glass: open_y030 (excavation and MRI, which share the trials), whose zone runs in the",
              "# glass above z = 11-13 mm, 40000 realizations per trial in 100 sub-ensembles of 8 meshes",
              "# (about 0.3 % in width, as precise as the open_y030 truth); corundum:",
              "# split_corundum_excavation, the paper's calibration cell of a/d (Fig. 4, corundum only),",
              "# made for it alone (not an [[experiment]]), 1000 realizations in 10 sub-ensembles of 3",
              "# meshes: open_y094's zone stays in the corundum as one step over only ~10 rows (z = 7-12",
              "# mm), a/d -5.7 +- 5.5 % there.  Kept in model_cache/."]
    for name, scene, material, own in SERIES_CALIBRATIONS:
        if (out / name / "field.nc").is_file():
            lines += ["[[calibration]]", f'field = "{name}/field.nc"', f'scene = "{scene}"',
                      f'material = "{material}"', *(f"{k} = {v!r}" for k, v in own.items()), ""]
    for e in series_plan():
        if e["calibration_only"]:
            continue
        meta = out / e["name"] / "meta.json"
        if not (out / e["name"] / "field.nc").is_file() or not meta.is_file():
            continue
        m = json.loads(meta.read_text())
        lines += ["[[experiment]]", f'name = "{e["name"]}"', f'field = "{e["name"]}/field.nc"',
                  f'scene = "{e["scene"]}"', f'method = "{e["method"]}"', f'seed = {int(m["seed"])}', ""]
    write_text(out / "series.toml", "\n".join(lines))


def _run(cmd, cwd):
    """Run a pipeline program; an error is a RuntimeError with its last line."""
    import subprocess

    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["no message"])[-1]
        raise RuntimeError(f"{' '.join(map(str, cmd[1:3]))}: failed ({last})")
    return (res.stdout.strip().splitlines() or [""])[-1]


def make_series(args, argv):
    """Make the series' experiments (:func:`parse_series`): truth, raw data, analysis,
    compact measured field and meta.json per experiment; series.toml; the surrogate
    cache with ``--surrogate``."""
    import shlex
    import tempfile
    import time

    from granmri.fields import field_rms_difference, load_field, save_field
    from granmri.report import write_json
    from model import load_scene
    from model.montecarlo import simulate

    root = Path(__file__).resolve().parents[1]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    versions = _versions()
    py = sys.executable
    rel = lambda p: str(Path(p).resolve().relative_to(root)) if root in Path(p).resolve().parents else str(p)  # noqa: E731
    tmp_ctx = tempfile.TemporaryDirectory(prefix="granmri_series_") if args.keep_raw is None else None
    work = Path(tmp_ctx.name if tmp_ctx else args.keep_raw)
    work.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    try:
        truths = {}
        for e in ([] if args.surrogate_only else args.plan):
            t0 = time.perf_counter()
            scene = load_scene(e["scene"])
            seed = e["seed"]
            wdir = work / e["name"]
            tfile = work / f"truth_{e['scene']}.nc"
            if e["scene"] not in truths:
                t = time.perf_counter()
                precise = SERIES_PRECISE_TRUTHS.get(e["scene"])
                if precise is None:
                    truth = simulate(scene, args.realizations, seed=seed, scale=args.scale,
                                     mesh_policy=SERIES_MESH_POLICY, progress=True)
                    how = {"realizations": args.realizations, "seed": seed, "scale": args.scale,
                           "mesh_policy": SERIES_MESH_POLICY}
                    call = (f"model.montecarlo.simulate(load_scene({e['scene']!r}), {args.realizations}, seed={seed}, "
                            f"scale={args.scale:g}, mesh_policy={SERIES_MESH_POLICY!r})")
                else:
                    from model.montecarlo.calibrate import pool_fields, subensembles

                    truth = pool_fields(*subensembles(scene, precise["n"], groups=precise["groups"], seed=seed,
                                                      mesh_policy=precise["mesh_policy"], grid=0.25, scale=args.scale,
                                                      progress=True))
                    how = {"realizations": precise["n"], "seed": seed, "scale": args.scale,
                           "mesh_policy": precise["mesh_policy"], "groups": precise["groups"]}
                    call = (f"model.montecarlo.calibrate.pool_fields(*subensembles(load_scene({e['scene']!r}), "
                            f"{precise['n']}, groups={precise['groups']}, seed={seed}, "
                            f"mesh_policy={precise['mesh_policy']!r}, grid=0.25, scale={args.scale:g}))")
                save_field(truth, tfile)
                truths[e["scene"]] = {**how, "grid_mm": 0.25, **_truth_noise(truth),
                                      "time_s": round(time.perf_counter() - t, 1), "command": call}
            raw, an = wdir / "raw", wdir / "analysis"
            if e["method"] == "mri":
                acq = list(SERIES_MRI) + (list(SERIES_MRI_CLOSED_Z) if scene.cell == "closed" else [])
                render = ["make_synthetic.py", e["scene"], "--mri", "--field", str(tfile), "--seed", str(seed),
                          *acq, "-o", str(raw)]
                analyze = [py, str(root / "pipelines" / "analyze_mri.py"), str(raw), "-o", str(an), "--no-progress"]
            else:
                render = ["make_synthetic.py", e["scene"], "--excavation", "--field", str(tfile), "--seed",
                          str(seed), *SERIES_EXCAVATION, "-o", str(raw)]
                analyze = [py, str(root / "pipelines" / "analyze_excavation.py"), str(raw / "photos"),
                           str(raw / "layers.csv"), "-o", str(an), "-q", "--no-figures"]
            t = time.perf_counter()
            render_line = _run([py, str(root / "pipelines" / "make_synthetic.py"), *render[1:]], root)
            t_render = time.perf_counter() - t
            t = time.perf_counter()
            analyze_line = _run(analyze, root)
            t_analyze = time.perf_counter() - t
            measured = load_field(an / "field.nc")
            truth = load_field(tfile)
            diff = field_rms_difference(measured, truth)
            field = compact_field(measured, scene, history=f"series {e['name']}: float32, grid spanning the cell")
            meta = {"name": e["name"], "scene": e["scene"], "method": e["method"], "seed": seed,
                    **({"used_for": "the a/d calibration of series.toml only (not an [[experiment]])"}
                       if e["calibration_only"] else {}),
                    "truth": truths[e["scene"]],
                    "render": {"command": shlex.join(["pipelines/" + render[0], *render[1:]]).replace(str(work), "WORK"),
                               "output": render_line.replace(str(work), "WORK"), "time_s": round(t_render, 1)},
                    "analysis": {"command": shlex.join(["pipelines/" + Path(analyze[1]).name, *analyze[2:]]).replace(
                                     str(work), "WORK"),
                                 "output": analyze_line.replace(str(work), "WORK"), "time_s": round(t_analyze, 1)},
                    "measured_vs_truth": {"rms_D": round(diff.rms, 5), "n_cells": diff.n_cells},
                    "series_command": shlex.join(["pipelines/make_synthetic.py", *argv]),
                    "versions": versions, "time_s": round(time.perf_counter() - t0, 1)}
            with output_folder(out / e["name"], note=command_line("make_synthetic.py", argv)) as tmp:
                save_field(field, tmp / "field.nc")
                write_json(tmp / "meta.json", meta)
            print(f"make_synthetic.py: {e['name']}: D RMS {diff.rms:.4f} against the truth over {diff.n_cells} "
                  f"cells ({meta['time_s']:.0f} s: render {t_render:.0f} s, analysis {t_analyze:.0f} s)", flush=True)
        _write_series_toml(out, args)
        if args.surrogate:
            from model.surrogate import DEFAULT_RATIOS, surrogate

            for scene_name in dict.fromkeys(e["scene"] for e in args.plan if not e["calibration_only"]):
                sur = surrogate(load_scene(scene_name), DEFAULT_RATIOS, n=args.surrogate_n, seed=SERIES_SURROGATE_SEED,
                                scale=args.scale, grid=0.5, splits=SERIES_SURROGATE_SPLITS, cache_dir=out / "surrogate_cache",
                                progress=True)
                for old in (out / "surrogate_cache").glob(f"{scene_name}-*.nc"):
                    if old.name != Path(sur.cache_file).name:
                        old.unlink()
                print(f"make_synthetic.py: surrogate {scene_name}: {len(sur.ratios)} ratios x {sur.n} realizations "
                      f"({'cached' if sur.cache_hit else f'{sur.cost_s:.0f} s'}) -> {rel(sur.cache_file)}", flush=True)
    finally:
        if tmp_ctx is not None:
            tmp_ctx.cleanup()
    done = "the surrogate cache" if args.surrogate_only else f"{len(args.plan)} experiments"
    print(f"make_synthetic.py: wrote {done} into {out}/ in {time.perf_counter() - t_all:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="make_synthetic.py"))
