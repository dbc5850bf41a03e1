"""A series of experiments fitted as one: what ``pipelines/fit_series.py`` computes.

A series file (``SERIES.toml``, :func:`read_series`) lists measured fields with their
scenes; :func:`fit_series` measures each (:func:`model.fit.measure_experiment`), sets it
beside the Monte Carlo model of its scene (run once per scene and kept in a cache keyed
by the scene, the ensemble's settings and the code version, :func:`model_field`), estimates
the friction ratio mu_h / mu_l three ways (closed form, narrow-band path fit, the Monte
Carlo surrogate of :mod:`model.surrogate` where it is installed), finds where the series
switches branch (h_c, y_c) beside the closed forms, the narrow band's bisection and the
Monte Carlo fields, and takes the a/d calibration (run coarse, or reused from a
``report.json`` / ``calibration.json`` written before).

The report (HTML page, figures, ``summary.md``, ``report.json``) is written by
:mod:`model.series_report`.  Lengths in mm.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from model.fit import (Estimate, ExperimentMeasurement, ModelComparison, RatioFit, at_measured_cells, combine,
                       compare_experiment, fit_ratio_narrow_band, measure_experiment, ratio_from_angle,
                       switch_position)

__all__ = ["SeriesError", "ExperimentSpec", "CalibrationSpec", "ModelSettings", "SeriesSpec", "read_series",
           "model_field", "CachedField", "cache_key", "ExperimentFit", "CalibrationResult", "SeriesFit", "fit_series",
           "critical_geometries", "default_cache", "model_cache_file", "calibration_settings",
           "calibration_key", "calibration_record", "cached_json", "code_version", "provenance_warnings",
           "truth_mismatches", "truth_realizations"]

METHODS = ("mri", "excavation")


class SeriesError(ValueError):
    """A bad series file; the message names the file and the key."""


@dataclass(frozen=True)
class ExperimentSpec:
    """One ``[[experiment]]`` of a series file.

    Attributes
    ----------
    name : str
    field : pathlib.Path
        The measured field (``field.nc`` of ``analyze_mri.py`` / ``analyze_excavation.py``).
    scene : str
        The scene as given (a shipped name or a TOML path, resolved against the series file).
    method : {"mri", "excavation"}
    seed : int or None
        Recorded (the seed the synthetic data were rendered with).
    """

    name: str
    field: Path
    scene: str
    method: str
    seed: int | None = None


@dataclass(frozen=True)
class CalibrationSpec:
    """One ``[[calibration]]`` of a series file: either ``report`` (a ``report.json`` of
    ``fit_report.py --calibrate`` or a ``calibration.json`` of this report, reused) or
    ``field`` + ``scene`` (+ ``material``) to calibrate (:func:`model.montecarlo.calibrate.
    calibrate_a_over_d`).  The trials' ``n``, ``seed`` and mesh ``scale`` default to the
    series' ``[model]`` (None here), so the trials are made at the mesh scale of the data;
    each trial is ``groups`` sub-ensembles (default 10) of ``mesh_policy`` each (default
    ``"fixed"``, one mesh per sub-ensemble: :func:`model.montecarlo.calibrate.
    calibrate_a_over_d`'s defaults); ``grid`` (mm) to the measured field's y spacing;
    ``trials``: the a/d values tried (default 0.5, 1, 2 times the scene's)."""

    report: Path | None = None
    field: Path | None = None
    scene: str | None = None
    material: str | None = None
    n: int | None = None
    mesh_policy: str | None = None
    scale: float | None = None
    seed: int | None = None
    grid: float | None = None
    trials: tuple | None = None
    groups: int | None = None


@dataclass(frozen=True)
class ModelSettings:
    """The Monte Carlo model of every scene (``[model]`` of a series file): ``n``
    realizations, ``seed``, mesh ``scale``, output ``grid`` (mm) and ``mesh_policy``."""

    n: int = 300
    seed: int = 0
    scale: float = 3.0
    grid: float = 0.5
    mesh_policy: str = "pool:10"


@dataclass(frozen=True)
class SeriesSpec:
    """A parsed series file (:func:`read_series`)."""

    path: Path
    title: str
    experiments: tuple
    calibrations: tuple = ()
    model: ModelSettings = ModelSettings()
    surrogate: dict = field(default_factory=dict)


_TOP = {"title", "experiment", "calibration", "model", "surrogate"}
_EXP = {"name", "field", "scene", "method", "seed"}
_CAL = {"report", "field", "scene", "material", "n", "mesh_policy", "scale", "seed", "grid", "trials", "groups"}
_MODEL = {"n", "seed", "scale", "grid", "mesh_policy"}


def _unknown(d, allowed, where, path):
    extra = sorted(set(d) - allowed)
    if extra:
        raise SeriesError(f"{path}: unknown key {extra[0]!r} in {where} (allowed: {', '.join(sorted(allowed))})")


def _scene_arg(value, base):
    """A scene as written in a series file: a shipped name stays a name; a path (with
    ``.toml`` or a slash) is resolved against the series file's folder."""
    v = str(value)
    if v.endswith(".toml") or "/" in v:
        return str((base / v).resolve()) if not Path(v).is_absolute() else v
    return v


def read_series(path) -> SeriesSpec:
    """Read and check a series file.

    Raises
    ------
    FileNotFoundError
        No such file, or a listed field does not exist (naming the experiment).
    SeriesError
        Not TOML, an unknown or missing key, a bad method, a repeated name.
    """
    from granmri.report import read_document

    p = Path(path)
    d = read_document(p, "toml", SeriesError, "no such series file (SERIES.toml)")
    _unknown(d, _TOP, "the series file", p)
    base = p.resolve().parent
    exps = d.get("experiment")
    if not isinstance(exps, list) or not exps:
        raise SeriesError(f"{p}: needs at least one [[experiment]] (name, field, scene, method)")
    out, seen = [], set()
    for i, e in enumerate(exps):
        where = f"experiment {i + 1}"
        if not isinstance(e, dict):
            raise SeriesError(f"{p}: {where} is not a table")
        _unknown(e, _EXP, where, p)
        for key in ("name", "field", "scene", "method"):
            if key not in e:
                raise SeriesError(f"{p}: {where} has no {key!r}")
        name = str(e["name"])
        if name in seen:
            raise SeriesError(f"{p}: experiment name {name!r} repeats")
        seen.add(name)
        if e["method"] not in METHODS:
            raise SeriesError(f"{p}: experiment {name!r}: method must be one of {', '.join(METHODS)}, "
                              f"got {e['method']!r}")
        seed = e.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise SeriesError(f"{p}: experiment {name!r}: seed must be an integer, got {seed!r}")
        fpath = (base / str(e["field"])).resolve()
        if not fpath.is_file():
            raise FileNotFoundError(f"{p}: experiment {name!r}: no such field file {e['field']!r} ({fpath})")
        out.append(ExperimentSpec(name=name, field=fpath, scene=_scene_arg(e["scene"], base),
                                  method=str(e["method"]), seed=seed))
    cals = []
    for i, c in enumerate(d.get("calibration", []) or []):
        where = f"calibration {i + 1}"
        _unknown(c, _CAL, where, p)
        if ("report" in c) == ("field" in c):
            raise SeriesError(f"{p}: {where} needs either 'report' (a report.json to reuse) or 'field' + 'scene'")
        if "field" in c and "scene" not in c:
            raise SeriesError(f"{p}: {where} has a 'field' but no 'scene'")
        rp = (base / str(c["report"])).resolve() if "report" in c else None
        fp = (base / str(c["field"])).resolve() if "field" in c else None
        for q, key in ((rp, "report"), (fp, "field")):
            if q is not None and not q.is_file():
                raise FileNotFoundError(f"{p}: {where}: no such {key} file {c[key]!r} ({q})")
        n = c.get("n")
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 2):
            raise SeriesError(f"{p}: {where}: n must be an integer >= 2, got {n!r}")
        seed = c.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise SeriesError(f"{p}: {where}: seed must be an integer, got {seed!r}")
        groups = c.get("groups")
        if groups is not None and (isinstance(groups, bool) or not isinstance(groups, int) or groups < 2
                                   or (n is not None and n < groups)):
            raise SeriesError(f"{p}: {where}: groups (sub-ensembles per trial) must be an integer >= 2 and "
                              f"at most n, got {groups!r}")
        for key in ("scale", "grid"):
            v = c.get(key)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                      and v > 0):
                raise SeriesError(f"{p}: {where}: {key} must be a positive number, got {v!r}")
        tr = c.get("trials")
        if tr is not None and not (isinstance(tr, list) and len(tr) >= 2 and all(
                isinstance(t, (int, float)) and not isinstance(t, bool) and t > 0 for t in tr)):
            raise SeriesError(f"{p}: {where}: trials must be a list of at least two positive a/d values, got {tr!r}")
        cals.append(CalibrationSpec(report=rp, field=fp, scene=_scene_arg(c["scene"], base) if "scene" in c else None,
                                    material=c.get("material"), n=n,
                                    mesh_policy=str(c["mesh_policy"]) if "mesh_policy" in c else None,
                                    scale=None if c.get("scale") is None else float(c["scale"]), seed=seed,
                                    grid=None if c.get("grid") is None else float(c["grid"]),
                                    trials=None if tr is None else tuple(float(t) for t in tr), groups=groups))
    m = d.get("model", {}) or {}
    _unknown(m, _MODEL, "[model]", p)
    ms = ModelSettings(**{k: m[k] for k in _MODEL if k in m})
    if not (isinstance(ms.n, int) and ms.n >= 2):
        raise SeriesError(f"{p}: [model] n must be an integer >= 2, got {ms.n!r}")
    for key in ("scale", "grid"):
        v = getattr(ms, key)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise SeriesError(f"{p}: [model] {key} must be a positive number, got {v!r}")
    if not isinstance(d.get("surrogate", {}), dict):
        raise SeriesError(f"{p}: [surrogate] must be a table (options of model.surrogate.fit_friction_ratio_mc)")
    from model import surrogate as surrogate_module

    try:   # the one reader of [surrogate]: its options, its cache relative to the file
        sur = surrogate_module.series_settings(p)
    except ValueError as exc:
        raise SeriesError(str(exc)) from None
    if "cache_dir" in sur:
        sur["cache_dir"] = str(Path(sur["cache_dir"]).resolve())
    return SeriesSpec(path=p, title=str(d.get("title", p.stem)), experiments=tuple(out), calibrations=tuple(cals),
                      model=ms, surrogate=dict(sur))


# ------------------------------------------------------------------ the model, cached
def code_version():
    """granmri's version and a hash of the model's source files that make its fields and
    critical geometries: the scene (pressure), the narrow band, the closed forms and the
    Monte Carlo mesh, band and ensemble (not its calibration or checkpoints)."""
    import granmri

    here = Path(__file__).parent
    h = hashlib.sha256()
    mc = here / "montecarlo"
    for f in [here / "scene.py", here / "narrow_band.py", here / "analytic.py",
              mc / "mesh.py", mc / "band.py", mc / "_band_kernels.py", mc / "ensemble.py"]:
        h.update(f.read_bytes())
    return f"{granmri.__version__}+{h.hexdigest()[:12]}"


def cache_key(scene, settings: ModelSettings, what="field") -> str:
    """The cache key of a model result: the scene, the ensemble settings and the code
    version (:func:`code_version`), hashed."""
    doc = json.dumps({"what": what, "scene": scene.to_dict(), "settings": vars(settings), "code": code_version()},
                     sort_keys=True, default=str)
    return hashlib.sha256(doc.encode()).hexdigest()[:24]


def model_cache_file(cache, scene, settings: ModelSettings) -> Path:
    """The file of ``cache`` (a folder) that holds the Monte Carlo field of ``scene`` with
    ``settings``: ``field-NAME-KEY.nc.gz`` (:func:`cache_key`; gzip-compressed NetCDF,
    10-16 kB for a paper scene)."""
    return Path(cache) / f"field-{scene.name}-{cache_key(scene, settings)}.nc.gz"


def default_cache() -> Path:
    """``$XDG_CACHE_HOME/granmri`` (default ``~/.cache/granmri``): where model fields are kept."""
    import os

    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "granmri"


@dataclass(frozen=True, eq=False)
class CachedField:
    """A model field (:func:`model_field`): the ``field`` (xarray.Dataset), whether it came
    from the cache (``cache_hit``) and the seconds it took (``cost_s``)."""

    field: object
    cache_hit: bool
    cost_s: float


def model_field(scene, settings: ModelSettings, *, cache=None, progress=False) -> CachedField:
    """The Monte Carlo field of ``scene`` (:func:`model.montecarlo.ensemble.simulate`), read
    from ``cache`` (a folder, or None for none) when it was computed before with the same
    key (:func:`cache_key`), else computed and stored there (atomically)."""
    from granmri.fields import load_field, save_field
    from model.montecarlo.ensemble import simulate

    t0 = time.perf_counter()
    path = None
    if cache is not None:
        path = model_cache_file(cache, scene, settings)
        if path.is_file():
            try:
                return CachedField(load_field(path), True, time.perf_counter() - t0)
            except (ValueError, OSError):
                pass   # a broken cache file is recomputed
    ds = simulate(scene, settings.n, seed=settings.seed, scale=settings.scale, grid=settings.grid,
                  mesh_policy=settings.mesh_policy, progress=progress)
    if path is not None:
        save_field(ds, path)
    return CachedField(ds, False, time.perf_counter() - t0)


def cached_json(cache, key, compute):
    """``compute()`` (a JSON-able value) kept in ``cache`` (a folder, or None for none) as
    ``KEY.json``: read from there when present and readable, else computed and written
    (atomically).  Returns (value, whether it came from the cache)."""
    if cache is None:
        return compute(), False
    path = Path(cache) / f"{key}.json"
    if path.is_file():
        try:
            return json.loads(path.read_text()), True
        except ValueError:
            pass
    from granmri.report import write_json

    val = compute()
    write_json(path, val)
    return val, False


# ------------------------------------------------------------------ the series
@dataclass(frozen=True, eq=False)
class ExperimentFit:
    """One experiment of a series: its measurement, the model's (the Monte Carlo field of
    its scene averaged over this experiment's cells and kept at its cells with data,
    :func:`model.fit.at_measured_cells`: MRI and excavation of one scene see the one model
    field at their own resolutions), their comparison and the ratio estimates: ``ratio_angle`` (closed form, its error including the closed form's
    bias on the scene's geometry measured on the Monte Carlo field of the scene,
    :func:`_with_model_systematic`; ``ratio_angle_raw`` without it, ``ratio_angle_model`` the
    closed form on the model field), ``ratio_band`` (narrow-band path
    fit), ``ratio_band_model`` (the same fit on the Monte Carlo field of the scene, whose
    ratio is known), ``ratio_band_corrected`` (``ratio_band`` times scene ratio /
    ``ratio_band_model``: the narrow band's path is not the fluctuating zone's, and the
    model field measures by how much), ``ratio_mc`` (None where :mod:`model.surrogate` is
    not installed; ``mc_info`` its ``ratios``, ``cost_s``, ``cache_hit``).  ``systematic``:
    by estimator key (``angle``, ``band_corrected``, ``mc``), the part of its error shared
    by every experiment of the same scene (measured on the same model field or surrogate),
    which :func:`model.fit.combine` counts as correlated."""

    spec: ExperimentSpec
    measurement: ExperimentMeasurement
    model: ExperimentMeasurement
    comparison: ModelComparison
    ratio_angle: Estimate
    ratio_band: RatioFit
    ratio_band_model: RatioFit
    ratio_band_corrected: Estimate
    ratio_mc: Estimate | None
    mc_info: dict
    model_cache_hit: bool
    model_cost_s: float
    measure_cost_s: float
    ratio_angle_raw: Estimate | None = None
    ratio_angle_model: Estimate | None = None
    systematic: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """The a/d calibration shown in the report: ``material``, ``estimate`` (a/d with its
    error), the scene's value, the measured width, the trials table (a/d, width,
    width_err; None when reused from a file without it), where it came from and its
    cost (``cost_s`` this run; ``compute_s`` of the trials when they ran, kept in the
    cache; ``cache_hit``), the heights used (``z_range``, mm), the trials' part of the
    error (``error_trials``, None when reused from a file without it)."""

    material: str
    estimate: Estimate
    scene_value: float | None
    width_measured: float | None
    width_measured_err: float | None
    trials: list | None
    source: str
    cost_s: float
    exponent: float | None = None
    cache_hit: bool = False
    z_range: tuple | None = None
    compute_s: float | None = None
    error_trials: float | None = None


@dataclass(frozen=True, eq=False)
class SeriesFit:
    """Everything the series report shows (:func:`fit_series`).

    Attributes
    ----------
    spec : SeriesSpec
    experiments : tuple of ExperimentFit
    ratio : dict of str to Estimate
        ``angle``, ``band``, ``band_corrected``, ``mc`` (combined over the experiments)
        and ``scene`` (the scenes' own mu_h / mu_l, error 0).
    switch : dict
        ``closed`` and ``open``: dicts with ``measured``, ``model_mc`` (Estimate, from the
        Monte Carlo fields), ``closed_form`` and ``narrow_band`` (Estimate, missing when not
        applicable) and ``positions``.
    calibrations : tuple of CalibrationResult
    timings : dict
        Seconds per stage.
    surrogate : str
        ``"model.surrogate"`` or why it was not used.
    warnings : tuple of str
        What makes a number of the report suspect although it was computed, e.g. a
        synthetic truth made at another mesh scale than the model it is compared with
        (:func:`provenance_warnings`).
    """

    spec: SeriesSpec
    experiments: tuple
    ratio: dict
    switch: dict
    calibrations: tuple
    timings: dict
    surrogate: str
    warnings: tuple = ()


#: Meshes an ensemble must pool for its meshes' disorder not to bias D beyond its D_sem
#: (a fixed mesh's does; the series' [model] pools 10): two ensembles that both pool at
#: least this many are alike whatever their counts (the zone width grows by 0.2 % from 10
#: to 600 meshes, docs/calibration-bias.md, "Width against the meshes pooled").
ENOUGH_MESHES = 10


def _meshes(policy, groups, realizations):
    """Meshes an ensemble of mesh ``policy`` in ``groups`` independent sub-ensembles
    pools (``fresh``: one per realization; None when that count is unknown)."""
    from model.montecarlo.ensemble import parse_mesh_policy

    mp = parse_mesh_policy(policy)
    if mp.kind == "fresh":
        return None if realizations is None else int(realizations)
    return int(groups) * mp.k


def _meshes_agree(a, b):
    """Whether ensembles pooling ``a`` and ``b`` meshes (None: one per realization, many)
    are alike: the same count, or both at least :data:`ENOUGH_MESHES`."""
    a = float("inf") if a is None else a
    b = float("inf") if b is None else b
    return a == b or min(a, b) >= ENOUGH_MESHES


def truth_mismatches(field, settings, *, name, where) -> list:
    """How a synthetic field's truth was made otherwise than the model it is compared with.

    Parameters
    ----------
    field : str or Path
        A measured field; its folder's ``meta.json`` (``make_synthetic.py --series``)
        records under ``truth`` the mesh ``scale`` and ``mesh_policy`` of its synthetic
        truth.  No ``meta.json``, or an unreadable one, is no record (nothing to say).
    settings : dict
        The model's settings to compare, e.g. ``{"scale": 2.0, "mesh_policy": "pool:10"}``.
        A mesh policy is compared by the meshes it pools (a truth of ``groups``
        sub-ensembles pools groups x K with ``pool:K``): counts that differ where either
        is below :data:`ENOUGH_MESHES` (one fixed mesh against a pool, say) are named; a
        truth on 800 meshes against a model on 10 is not.
    name, where : str
        The experiment's name and where the settings come from (``"[model]"``), for the
        message.

    Returns
    -------
    list of str
        One line per setting that differs, naming both values.
    """
    meta = Path(field).parent / "meta.json"
    try:
        truth = json.loads(meta.read_text()).get("truth", {})
    except (OSError, ValueError, AttributeError):
        return []
    if not isinstance(truth, dict):
        return []
    out = []
    for key, value in settings.items():
        if key not in truth or value is None:
            continue
        made = truth[key]
        try:
            if key == "scale":
                same = math.isclose(float(made), float(value), rel_tol=1e-9)
            elif key == "mesh_policy":
                same = _meshes_agree(_meshes(made, truth.get("groups", 1), truth.get("realizations")),
                                     _meshes(value, 1, None))
            else:
                same = str(made) == str(value)
        except (TypeError, ValueError):
            same = False
        if not same:
            out.append(f"{name}: its truth was made with mesh {key} {made} ({meta}), the {where} uses {value}: "
                       f"the model's paths and widths differ between the two, so the ratios and a/d of this "
                       f"experiment are biased beyond their error bars")
    return out


def truth_realizations(field):
    """The number of realizations of a synthetic field's Monte Carlo truth, or None.

    Parameters
    ----------
    field : str or Path
        A measured field; its folder's ``meta.json`` (``make_synthetic.py --series``)
        records ``truth.realizations``.  No ``meta.json``, an unreadable one or no such
        record, a file not named ``field.nc`` or a ``meta.json`` naming another experiment
        than its folder: None (a measured experiment, no truth of its own; a real field
        put beside a synthetic one's meta.json must not get its noise).

    Returns
    -------
    int or None
        A positive count, or None.
    """
    field = Path(field)
    if field.name != "field.nc":
        return None   # make_synthetic writes field.nc: another file beside a meta.json is not its field
    try:
        meta = json.loads((field.parent / "meta.json").read_text())
        if meta.get("name", field.parent.name) != field.parent.name:
            return None   # the meta.json of another experiment
        n = meta.get("truth", {}).get("realizations")
        if isinstance(n, bool):
            return None
        n = int(n)
    except (OSError, ValueError, AttributeError, TypeError):
        return None
    return n if n > 0 else None


def provenance_warnings(spec: SeriesSpec) -> tuple:
    """Where a synthetic experiment's truth was made otherwise than the model it meets.

    A synthetic experiment (``make_synthetic.py --series``) records how its truth was
    made in ``meta.json`` beside its field (``truth``: ``scale``, ``mesh_policy``).  The
    Monte Carlo's zone paths and widths move with the mesh scale (``SCALE_BIAS`` of
    :mod:`model.solve`: scale 3 against 1 is -4 to -8 % in the friction ratio), so a
    series whose ``[model]`` or ``[surrogate]`` runs at another scale than its truth
    gives biased ratios and a/d with error bars that do not contain the bias.  Measured
    experiments have no such record, and give no warning (:func:`truth_mismatches`).

    Parameters
    ----------
    spec : SeriesSpec

    Returns
    -------
    tuple of str
        One line per experiment and setting that differs, naming both values.
    """
    model = {"scale": float(spec.model.scale), "mesh_policy": str(spec.model.mesh_policy)}
    out = []
    for e in spec.experiments:
        out += truth_mismatches(e.field, model, name=e.name, where="series' [model]")
        if spec.surrogate.get("scale") is not None:
            out += truth_mismatches(e.field, {"scale": spec.surrogate["scale"]}, name=e.name,
                                    where="series' [surrogate]")
    for c in spec.calibrations:   # the trials run at their own settings (calibration_settings); their
        if c.field is not None:   # sub-ensembles' mesh policy differs from the truth's by design
            out += truth_mismatches(c.field, {"scale": calibration_settings(c, spec.model)["scale"]},
                                    name=f"calibration {c.material or ''}".rstrip(), where="calibration's trials")
    return tuple(out)


def _surrogate():
    try:
        from model import surrogate
    except ImportError as exc:
        return None, f"model.surrogate is not installed ({exc})"
    if not hasattr(surrogate, "fit_friction_ratio_mc"):
        return None, "model.surrogate has no fit_friction_ratio_mc"
    return surrogate.fit_friction_ratio_mc, "model.surrogate.fit_friction_ratio_mc"


def _surrogate_options(fn, options, cache, progress):
    """The options of the series file's ``[surrogate]`` table, with ``cache_dir`` (the series
    cache's ``surrogate`` folder) and ``progress`` added where the function takes them and
    the file does not set them."""
    import inspect

    out = dict(options)
    params = inspect.signature(fn).parameters
    if "cache_dir" in params and "cache_dir" not in out and cache is not None:
        out["cache_dir"] = str(Path(cache) / "surrogate")
    if "progress" in params and "progress" not in out:
        out["progress"] = progress
    return out


def critical_geometries(scene, *, cache=None, resolution=1.0, tol=0.1) -> dict:
    """The closed form and the narrow band's bisection (:func:`model.narrow_band.critical_thickness`
    / ``critical_distance`` at grid ``resolution``, bracket ``tol`` mm) of the critical
    interface position of ``scene``'s geometry, cached like the model fields.

    Returns
    -------
    dict
        ``closed_form`` and ``narrow_band``: :class:`Estimate` (error: half the final
        bracket for the bisection, 0 for the formula; missing with the reason where there
        is no formula for the scene's pressure or no switch), ``cost_s``, ``cache_hit``.
    """
    from model.narrow_band import critical_distance, critical_thickness

    fn = critical_thickness if scene.cell == "closed" else critical_distance
    t0 = time.perf_counter()

    def compute():
        r = fn(scene, tol=tol, resolution=resolution)
        return {"value": r.value, "bracket": list(r.bracket), "closed_form": r.closed_form,
                "closed_form_name": r.closed_form_name, "switch": r.switch, "reason": r.reason}

    doc = json.dumps({"scene": scene.to_dict(), "resolution": resolution, "tol": tol,
                      "code": code_version()}, sort_keys=True)
    key = f"critical-{scene.name}-{hashlib.sha256(doc.encode()).hexdigest()[:24]}"
    r, hit = cached_json(cache, key, compute)
    what = "h_c" if scene.cell == "closed" else "y_c (from the split)"
    if r["closed_form"] is not None:
        cf = Estimate(float(r["closed_form"]), 0.0, r["closed_form_name"], "exact for its assumptions")
    elif scene.cell == "closed":
        from model.analytic import critical_thickness_closed

        lo, hi = sorted(scene.mu_values)
        cf = Estimate(critical_thickness_closed(scene.width, float(lo), float(hi)), 0.0,
                      "W/2 sqrt((mu_h-mu_l)/(mu_h+mu_l)) (uniform p)",
                      f"assumes uniform pressure; the scene's is {scene.pressure} (paper: about 13 mm)")
    else:
        cf = Estimate.missing("closed form", f"no formula for {what} with {scene.pressure} pressure")
    if r["switch"]:
        nb = Estimate(float(r["value"]), 0.5 * (r["bracket"][1] - r["bracket"][0]),
                      f"narrow band bisection, grid {resolution:g} mm", "error: half the final bracket")
    else:
        nb = Estimate.missing("narrow band bisection", r["reason"])
    return {"closed_form": cf, "narrow_band": nb, "cost_s": time.perf_counter() - t0, "cache_hit": hit}


def _skipped(note="not run (band_fit False, --no-band-fit)"):
    e = np.array([])
    return RatioFit(Estimate.missing("narrow-band path fit", note), e, e, 0, 0.0, float("nan"))


def _corrected(meas: Estimate, model: Estimate, ratio) -> Estimate:
    """``meas`` times ``ratio`` / ``model``: the estimator's bias measured on a model field
    of known ratio and divided out; relative errors added in quadrature."""
    method = "narrow-band path fit, corrected on the Monte Carlo model"
    if not meas.ok:
        return Estimate.missing(method, meas.note)
    if not model.ok:
        return Estimate.missing(method, f"the model field gives no narrow-band fit ({model.note})")
    v = meas.value * ratio / model.value
    e = v * math.hypot(meas.error / meas.value, model.error / model.value)
    return Estimate(v, e, method, f"model field fits {model.value:.4f} +- {model.error:.4f} at ratio {ratio:.4f}",
                    meas.n)


def _with_model_systematic(meas: Estimate, model: Estimate, ratio) -> tuple:
    """The closed form ``meas`` with its systematic error on this geometry added: the closed
    form applied to the Monte Carlo field of the same scene (ratio ``ratio`` known) gives
    ``model``; its relative bias b = model / ratio - 1, known to +- model.error / ratio,
    bounds the closed form's error for this geometry as sqrt(b^2 + sigma_b^2), relative.
    (A thin layer leaves no straight segment at the critical angle, and a coarse mesh
    bends the zone: both show on the model field.)  Where the model field gives no closed
    form, its accuracy on this geometry is unknown and the estimate is missing.

    Returns
    -------
    (Estimate, float)
        The estimate with error sqrt(stat^2 + sys^2), and sys.
    """
    if not meas.ok:
        return meas, 0.0
    if not model.ok:
        return Estimate.missing(meas.method, "the model field of the scene gives no closed form "
                                f"({model.note}): its accuracy on this geometry is unknown"), 0.0
    b = model.value / ratio - 1
    sb = model.error / ratio
    sys_ = abs(meas.value) * math.hypot(b, sb)
    note = (f"stat +- {meas.error:.3f}, systematic +- {sys_:.3f}: on the model field of the scene (ratio "
            f"{ratio:.4f}) the closed form gives {model.value:.4f} +- {model.error:.4f} (bias {100 * b:+.1f} %)")
    return Estimate(meas.value, math.hypot(meas.error, sys_), meas.method, note, meas.n), sys_


def _position(spec_scene, cell):
    """The series coordinate of a scene: h (closed) or the interface's distance from the split (open)."""
    from model.fit import interface_position

    x = interface_position(spec_scene)
    return x if cell == "closed" else x - spec_scene.split


def _calibrate(cs: CalibrationSpec, model: ModelSettings, cache, progress, trial_cache=None) -> CalibrationResult:
    from granmri.fields import load_field
    from granmri.report import read_document
    from model import load_scene

    t0 = time.perf_counter()
    if cs.report is not None:
        d = read_document(cs.report, "json", SeriesError, "no such calibration file")
        c = d.get("calibration", d)
        for key in ("material", "a_over_d", "a_over_d_err"):
            if key not in c:
                raise SeriesError(f"{cs.report}: no calibration {key!r} (a report.json of fit_report.py "
                                  "--calibrate or a calibration.json of fit_series.py)")
        return CalibrationResult(
            material=str(c["material"]),
            estimate=Estimate(float(c["a_over_d"]), float(c["a_over_d_err"]), "reused", str(cs.report)),
            scene_value=c.get("scene_a_over_d"), width_measured=c.get("width_measured_mm"),
            width_measured_err=c.get("width_measured_err_mm"), trials=c.get("trials"),
            source=f"reused from {cs.report}", cost_s=time.perf_counter() - t0, exponent=c.get("exponent"))
    from model.montecarlo.calibrate import calibration_material, material_z_range

    scene = load_scene(cs.scene)
    ds = load_field(cs.field)
    from granmri.compare import check_field_scene

    check_field_scene(ds, scene, name=str(cs.field))
    material = calibration_material(scene, cs.material)
    st = calibration_settings(cs, model)

    def compute():
        try:   # the rows whose width this material's a/d controls
            z_range = material_z_range(ds, scene, material)
        except ValueError as exc:
            raise SeriesError(f"{cs.field}: {exc}; calibrate {material!r} on an experiment whose zone runs "
                              "in it") from None
        return calibration_record(ds, scene, material, {**st, "z_range": list(z_range)}, progress, trial_cache)

    grid_text = "half the field's spacing, at most 0.25 mm" if st["grid"] is None else f"{st['grid']:g} mm"
    c, hit = cached_json(cache, calibration_key(cs.field, scene, material, st), compute)
    how = (f"{st['n']} realizations per trial in {st['groups']} sub-ensembles of mesh policy {st['mesh_policy']} "
           f"(seed {st['seed']}), mesh scale {st['scale']:g}, grid {grid_text}, read on its cells")
    return CalibrationResult(
        material=material, estimate=Estimate(float(c["a_over_d"]), float(c["a_over_d_err"]), "calibrate_a_over_d", how),
        scene_value=scene.material(material).a_over_d, width_measured=c["width_measured"],
        width_measured_err=c["width_measured_err"], trials=c["trials"],
        source=f"calibrated on {Path(cs.field).parent.name}/{Path(cs.field).name} ({scene.name}), {how}"
               + (" (from the cache)" if hit else ""),
        cost_s=time.perf_counter() - t0, exponent=c["exponent"], cache_hit=hit, z_range=tuple(c["z_range"]),
        compute_s=float(c.get("compute_s", float("nan"))), error_trials=c.get("a_over_d_err_trials"))


def calibration_settings(cs: CalibrationSpec, model: ModelSettings) -> dict:
    """The trial settings of a ``[[calibration]]``: its own where given, else the series'
    ``[model]`` (``n``, ``seed``, ``scale``); ``grid`` None (half the measured field's y
    spacing, at most 0.25 mm: the trials are averaged over its cells) unless given; ``trials``;
    ``groups`` and ``mesh_policy`` (of each sub-ensemble) else
    :func:`model.montecarlo.calibrate.calibrate_a_over_d`'s defaults (10, ``"fixed"``)."""
    import inspect

    from model.montecarlo.calibrate import calibrate_a_over_d

    dflt = inspect.signature(calibrate_a_over_d).parameters
    return {"n": cs.n if cs.n is not None else model.n, "seed": cs.seed if cs.seed is not None else model.seed,
            "scale": float(cs.scale if cs.scale is not None else model.scale),
            "grid": None if cs.grid is None else float(cs.grid),
            "mesh_policy": cs.mesh_policy if cs.mesh_policy is not None else dflt["mesh_policy"].default,
            "groups": int(cs.groups if cs.groups is not None else dflt["groups"].default),
            "trials": None if cs.trials is None else list(cs.trials)}


def calibration_key(field_path, scene, material, settings: dict) -> str:
    """The cache key of a calibration: the measured field's bytes, the scene, the material,
    the trial settings and the code (:func:`code_version` and the calibration's own
    module): ``calibration-SCENE-MATERIAL-HASH``."""
    from model.montecarlo import calibrate as cal_module

    h = hashlib.sha256(Path(field_path).read_bytes()).hexdigest()
    code = hashlib.sha256(Path(cal_module.__file__).read_bytes()).hexdigest()[:12]
    doc = json.dumps({"field": h, "scene": scene.to_dict(), "material": material, "settings": settings,
                      "code": code_version(), "calibrate": code}, sort_keys=True, default=str)
    return f"calibration-{scene.name}-{material}-{hashlib.sha256(doc.encode()).hexdigest()[:24]}"


def calibration_record(ds, scene, material, st, progress=False, trial_cache=None) -> dict:
    """The a/d calibration of ``material`` on the measured field ``ds`` of ``scene`` with the
    trial settings ``st`` (:func:`calibration_settings` and ``z_range``, mm) as the JSON
    record the cache keeps under :func:`calibration_key`: a/d, its error and the trials'
    part of it, the exponent, the measured width, the trials, the rows and the seconds
    the trials took (``compute_s``)."""
    from model.montecarlo.calibrate import calibrate_a_over_d

    t0 = time.perf_counter()
    cal = calibrate_a_over_d(ds, scene, material=material, trial_values=st["trials"], n=st["n"], seed=st["seed"],
                             grid=st["grid"], z_range=tuple(st["z_range"]), mesh_policy=st["mesh_policy"],
                             groups=st["groups"], scale=st["scale"], progress=progress, trial_cache=trial_cache)
    return {"material": cal.material, "a_over_d": cal.a_over_d, "a_over_d_err": cal.a_over_d_err,
            "a_over_d_err_trials": cal.a_over_d_err_trials, "groups": cal.groups,
            "exponent": cal.exponent, "width_measured": cal.width_measured,
            "width_measured_err": cal.width_measured_err, "trials": cal.trials.to_dict("records"),
            "z_range": list(cal.z_range), "compute_s": time.perf_counter() - t0}


def fit_series(spec: SeriesSpec, *, cache=None, critical=True, band_fit=True, progress=False) -> SeriesFit:
    """Fit every experiment of a series and the series as a whole.

    Parameters
    ----------
    spec : SeriesSpec
    cache : str or Path, optional
        Folder of the model cache (None: nothing kept).
    critical : bool
        Compute the narrow band's critical geometries (a bisection per cell kind, cached).
    band_fit : bool
        Fit the narrow band's path to the closed cells' centre lines (a few seconds per
        experiment and per scene's model field).
    progress : bool
        tqdm bars (default False).

    Raises
    ------
    ValueError
        A field of another cell than its scene (naming both), an unknown scene.

    Returns
    -------
    SeriesFit
    """
    from tqdm.auto import tqdm

    from granmri.fields import load_field
    from model import load_scene

    timings = {}
    t0 = time.perf_counter()
    loaded = []
    for e in spec.experiments:
        scene = load_scene(e.scene)
        ds = load_field(e.field)
        from granmri.compare import check_field_scene

        check_field_scene(ds, scene, name=f"experiment {e.name!r} ({e.field})")
        loaded.append((e, scene, ds))
    timings["load_s"] = time.perf_counter() - t0
    mc_fn, sur_note = _surrogate()
    models = {}
    exps = []
    t_model = t_meas = t_band = t_mc = 0.0
    for e, scene, ds in tqdm(loaded, desc="experiments", disable=not progress):
        key = json.dumps(scene.to_dict(), sort_keys=True)
        t = time.perf_counter()
        first = key not in models
        if first:
            models[key] = model_field(scene, spec.model, cache=cache, progress=progress)
        got = models[key]
        # the model measured as this experiment is: averaged over its cells, at its cells
        # with data (model.fit.at_measured_cells), so every model-measurement difference
        # and the model's (a) bias and (b) gap are those of the measurement's resolution
        mm = measure_experiment(at_measured_cells(got.field, ds), scene, name=f"model {scene.name}",
                                method="model")
        ra_m = ratio_from_angle(mm)
        ratio_scene = float(max(scene.mu_values) / min(scene.mu_values))
        t_model += time.perf_counter() - t
        t = time.perf_counter()
        meas = measure_experiment(ds, scene, name=e.name, method=e.method)
        # a synthetic field carries its truth's own Monte Carlo noise, n_model / n_truth
        # times the model's variance (model.fit.compare_experiment's own_noise)
        n_truth = truth_realizations(e.field)
        cmp = compare_experiment(meas, mm, own_noise=spec.model.n / n_truth if n_truth else 0.0)
        ra_raw = ratio_from_angle(meas)
        ra, sys_a = _with_model_systematic(ra_raw, ra_m, ratio_scene)
        dt_meas = time.perf_counter() - t
        t_meas += dt_meas
        t = time.perf_counter()
        rb = fit_ratio_narrow_band(meas, start=ra_raw.value if ra_raw.ok else None) if band_fit else _skipped()
        # the same fit on the model at this experiment's cells: its gap, where there is a fit to correct
        rb_model = (fit_ratio_narrow_band(mm, start=ra_m.value if ra_m.ok else None) if rb.estimate.ok else
                    _skipped(f"not run: the measured field gives no path fit ({rb.estimate.note})") if band_fit
                    else _skipped())
        t_band += time.perf_counter() - t
        rb_c = _corrected(rb.estimate, rb_model.estimate, ratio_scene)
        systematic = {"angle": sys_a,
                      "band_corrected": (rb_c.value * rb_model.estimate.error / rb_model.estimate.value
                                         if rb_c.ok else 0.0)}
        rmc, info = None, {}
        if mc_fn is not None:
            t = time.perf_counter()
            res = mc_fn(ds, scene, **_surrogate_options(mc_fn, spec.surrogate, cache, progress))
            t_mc += time.perf_counter() - t
            rmc = Estimate(float(res.value), float(res.error), "Monte Carlo surrogate",
                           f"{len(np.atleast_1d(res.ratios))} ratios", len(np.atleast_1d(res.ratios)))
            info = {"ratios": np.atleast_1d(res.ratios).tolist(), "cost_s": float(res.cost_s),
                    "cache_hit": bool(res.cache_hit)}
            systematic["mc"] = float(getattr(res, "error_mc", 0.0) or 0.0)
        exps.append(ExperimentFit(spec=e, measurement=meas, model=mm, comparison=cmp, ratio_angle=ra,
                                  ratio_band=rb, ratio_band_model=rb_model, ratio_band_corrected=rb_c, ratio_mc=rmc, mc_info=info, model_cache_hit=got.cache_hit,
                                  model_cost_s=got.cost_s if first else 0.0, measure_cost_s=dt_meas,
                                  ratio_angle_raw=ra_raw, ratio_angle_model=ra_m, systematic=systematic))
    timings.update(model_s=t_model, measure_s=t_meas, band_fit_s=t_band, surrogate_s=t_mc)
    scene_ratios = sorted({round(float(max(s.mu_values) / min(s.mu_values)), 6) for _, s, _ in loaded})
    groups = [x.measurement.scene.name for x in exps]

    def shared(key):   # the systematic part of each experiment's error, shared by its scene's
        return {"systematic": [x.systematic.get(key, 0.0) for x in exps], "groups": groups}

    ratio = {"angle": combine([x.ratio_angle for x in exps], "closed form 1/sin(beta), weighted mean",
                              **shared("angle")),
             "angle_raw": combine([x.ratio_angle_raw for x in exps],
                                  "closed form 1/sin(beta) without its systematic error, weighted mean"),
             "band": combine([x.ratio_band.estimate for x in exps], "narrow-band path fit, weighted mean"),
             "band_corrected": combine([x.ratio_band_corrected for x in exps],
                                       "narrow-band path fit corrected on the model, weighted mean",
                                       **shared("band_corrected")),
             "mc": (combine([x.ratio_mc for x in exps], "Monte Carlo surrogate, weighted mean", **shared("mc"))
                    if mc_fn else Estimate.missing("Monte Carlo surrogate", sur_note)),
             "scene": Estimate(scene_ratios[0], 0.0, "the scenes' mu_h / mu_l",
                               "" if len(scene_ratios) == 1 else f"scenes differ: {scene_ratios}")}
    t = time.perf_counter()
    switch = {}
    for cell in ("closed", "open"):
        sel = [x for x in exps if x.measurement.scene.cell == cell]
        if not sel:
            continue
        pos = [_position(x.measurement.scene, cell) for x in sel]
        what = "h" if cell == "closed" else "y"
        meas_sw = switch_position(pos, [x.measurement.fraction.value for x in sel],
                                  [x.measurement.fraction.error for x in sel], what=what)
        # the model: one point per scene
        seen = {}
        for p, x in zip(pos, sel):
            seen[p] = x.model.fraction
        ps = sorted(seen)
        mod_sw = switch_position(ps, [seen[p].value for p in ps], [seen[p].error for p in ps], what=what)
        entry = {"positions": pos, "measured": meas_sw, "model_mc": mod_sw}
        if critical:
            geo = critical_geometries(sel[0].measurement.scene, cache=cache)
            entry.update(closed_form=geo["closed_form"], narrow_band=geo["narrow_band"],
                         critical_cost_s=geo["cost_s"], critical_cache_hit=geo["cache_hit"])
        switch[cell] = entry
    timings["critical_s"] = time.perf_counter() - t
    t = time.perf_counter()
    trial_cache = {}   # the MRI and the excavation of one cell share their trials (same settings)
    cals = tuple(_calibrate(c, spec.model, cache, progress, trial_cache) for c in spec.calibrations)
    timings["calibration_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t0
    return SeriesFit(spec=spec, experiments=tuple(exps), ratio=ratio, switch=switch, calibrations=cals,
                     timings=timings, surrogate=sur_note, warnings=provenance_warnings(spec))
