"""Tests of the synthetic MRI renderer (data_synthetic.mri)."""

import numpy as np
import pytest

from data_synthetic.mri import add_rician_noise, blurred_disc_profile, draw_tracers, slab_profile


# ---------------------------------------------------------------- low-level rendering

def test_draw_tracers_matches_quadrature_reference():
    r0, c0, R, s = 30.3, 20.7, 2.4, 0.6
    img = draw_tracers((64, 64), [r0], [c0], R, 100.0, psf_sigma_px=s)
    yy, xx = np.mgrid[25:36, 15:26]
    ref = 100.0 * blurred_disc_profile(np.hypot(yy - r0, xx - c0).ravel(), R, s).reshape(yy.shape)
    # tabulated + bilinear interpolation on a 0.01 px grid: error << 1e-3 of the amplitude
    assert np.abs(img[25:36, 15:26] - ref).max() < 2e-3 * 100.0
    # centre value of a blurred disc: 1 - exp(-R^2 / 2 s^2)
    assert blurred_disc_profile([0.0], R, s)[0] == pytest.approx(1 - np.exp(-R**2 / (2 * s**2)), rel=1e-6)


@pytest.mark.parametrize("sigma, over", [(0.6, 1), (0.0, 8), (1.0, 3)])
def test_draw_tracers_integral_and_centroid(sigma, over):
    r0, c0, R, A = 31.27, 18.61, 2.4, 50.0
    img = draw_tracers((64, 64), [r0], [c0], R, A, psf_sigma_px=sigma, oversample=over)
    yy, xx = np.mgrid[:64, :64]
    tot = img.sum()
    # integral = A * disc area (PSF has unit integral); sharp disc: coverage error ~ perimeter / over^2
    tol = 2e-4 if sigma > 0 else 0.02
    assert tot == pytest.approx(A * np.pi * R**2, rel=tol)
    cy, cx = (img * yy).sum() / tot, (img * xx).sum() / tot
    ctol = 2e-3 if sigma > 0 else 0.03
    assert abs(cy - r0) < ctol and abs(cx - c0) < ctol


def test_draw_tracers_additive_and_clipped_at_edges():
    a = draw_tracers((40, 50), [10.2, 25.0], [12.0, 30.5], [2.0, 1.5], [1.0, 2.0])
    b = draw_tracers((40, 50), [10.2], [12.0], 2.0, 1.0)
    draw_tracers((40, 50), [25.0], [30.5], 1.5, 2.0, out=b)
    assert np.allclose(a, b, atol=1e-6)
    # a disc half outside the image keeps the inside half
    e = draw_tracers((40, 50), [20.0], [0.0], 2.0, 1.0)
    assert e.sum() == pytest.approx(0.5 * np.pi * 4.0 + e[:, 0].sum() * 0.5, rel=0.02)
    assert draw_tracers((8, 8), [], [], 2.0, 1.0).sum() == 0
    with pytest.raises(ValueError, match="radius_px"):
        draw_tracers((8, 8), [1], [1], -1.0, 1.0)


def rician_samples(seed, sigma=3.0):
    """(background, bright) of 400 x 400 pixels of Rician noise ``sigma`` on 0 and on 60."""
    rng = np.random.default_rng(seed)
    return add_rician_noise(np.zeros((400, 400)), sigma, rng), add_rician_noise(np.full((400, 400), 60.0), sigma, rng)


def test_rician_noise_statistics():
    """docs/test-tolerances.md rows "Rician noise ..." (seeds 0..9)."""
    sigma = 3.0
    bg, hi = rician_samples(1, sigma)
    assert bg.dtype == np.float32
    # Rayleigh background: mean sigma sqrt(pi/2) (relative sd 0.523 / sqrt(n) = 0.13 % for
    # n = 160000: the bar is 4 of them), mean of squares 2 sigma^2 (relative sd 1 / sqrt(n))
    assert bg.mean() == pytest.approx(sigma * np.sqrt(np.pi / 2), rel=0.0053)
    assert np.mean(bg.astype(float) ** 2) == pytest.approx(2 * sigma**2, rel=0.01)
    # at high SNR, Rician ~ Gaussian(A + sigma^2/(2A), sigma): mean to 4 sigma / sqrt(n),
    # sd to 4 / sqrt(2 n) relative
    assert hi.mean() == pytest.approx(60.0 + sigma**2 / 120.0, abs=0.03)
    assert hi.std() == pytest.approx(sigma, rel=0.0071)


def test_slab_profile_partial_volume():
    r, t = 0.375, 0.8
    dz = np.linspace(0.0, 1.2, 121)
    fill, rad = slab_profile(dz, 2 * r, t)
    # centred sphere inside the slab fills 2r/t, radius r
    assert fill[0] == pytest.approx(2 * r / t) and rad[0] == pytest.approx(r)
    assert np.all(np.diff(fill) <= 1e-12) and np.all(np.diff(rad) <= 1e-12)
    # strictly decreasing once the sphere sticks out of the slab (|dz| > t/2 - r) until it misses it
    part = (dz > t / 2 - r) & (dz < t / 2 + r)
    assert np.all(np.diff(fill[part]) < 0)
    assert np.all(fill[dz >= t / 2 + r] == 0) and np.all(rad[dz >= t / 2 + r] == 0)
    # half-way out: the slab edge through the centre -> fill r/t, radius r
    f, q = slab_profile(t / 2, 2 * r, t)
    assert f == pytest.approx(r / t) and q == pytest.approx(r)


# ---------------------------------------------------------------- series rendering

from granmri.fields import make_field  # noqa: E402
from granmri.profiles import erf_step  # noqa: E402
from data_synthetic import mri  # noqa: E402


@pytest.fixture(scope="module")
def scene():
    from model import load_scene

    return load_scene("open_y066")


@pytest.fixture(scope="module")
def erf_field(scene):
    return open_erf_field(scene)


def open_erf_field(scene):
    """An open-cell-like field: erf step in y whose centre moves out with height."""
    y = np.linspace(0, scene.width, 81)
    z = np.linspace(0, scene.height, 69)
    yc = 20 + 6.0 * z / scene.height
    w = 0.8 + 0.08 * z
    return make_field(y, z, erf_step(y[None, :], yc[:, None], w[:, None]), source="test erf", scene=scene)


SERIES_SEED = 3  # render seed of small_series; benchmarks/bench_test_tolerances.py varies it over 0..9


def render_small_series(erf_field, scene, seed=SERIES_SEED):
    """(series, truth, acquisition) of 4 scans, 6 slices, 20 mm field of view, jitter 0.02 mm."""
    kw = dict(n_scans=4, z_range=(8.0, 12.0), fov_x=20.0, jitter=0.02)
    rendered = mri.render_series(erf_field, scene, seed=seed, **kw)
    return rendered.series, rendered.truth, mri.Acquisition(**kw)


@pytest.fixture(scope="module")
def small_series(erf_field, scene):
    return render_small_series(erf_field, scene)


def tracer_count_pulls(small_series, scene):
    """Largest |n - expected| / sqrt(expected) over the slices, and over the scans (all slices
    of one scan), of the tracers whose centres lie within half a spacing of a slice."""
    per_slice, per_scan = signed_count_pulls(small_series, scene)
    return float(np.abs(per_slice).max()), float(np.abs(per_scan).max())


def signed_count_pulls(small_series, scene):
    """(n - expected) / sqrt(expected) per slice and scan (array of scans x slices) and per
    scan (all its slices together) of :func:`tracer_count_pulls`."""
    series, truth, acq = small_series
    r = acq.tracer_diameter / 2
    vol_per_slice = acq.density * 20.0 * (scene.width - 2 * r) * acq.slice_spacing
    per_slice, per_scan = [], []
    for k in range(len(series)):
        t = truth[truth.scan == k]
        ns = np.array([int((np.abs(t.z - zs) < acq.slice_spacing / 2).sum()) for zs in series.slice_z])
        per_slice.append((ns - vol_per_slice) / np.sqrt(vol_per_slice))
        exp_all = vol_per_slice * len(series.slice_z)
        per_scan.append((ns.sum() - exp_all) / np.sqrt(exp_all))
    return np.array(per_slice), np.array(per_scan)


def jitter_residuals(truth):
    """Scan 1 -> 2 motion minus the intended one (mm) of the tracers seen in both."""
    a = truth[truth.scan == 1].set_index("particle")
    b = truth[truth.scan == 2].set_index("particle")
    both = a.index.intersection(b.index)
    return (b.x[both] - a.x[both]) - a.dx_true[both]


def test_series_geometry(small_series, scene):
    series, truth, acq = small_series
    assert len(series) == 4 and series.step == 2.5 and series.x_axis == "cols"
    s0 = series.load(0)
    assert s0.data.dtype == np.float32
    assert s0.shape == (6, int(np.ceil((scene.width + 1.0) / 0.156)), round(20.0 / 0.156))
    assert np.allclose(series.slice_z, 8.0 + 0.8 * np.arange(6)) and s0.slice_thickness == 0.8
    assert s0.pixel_size == (0.156, 0.156)
    w0, w1 = series.walls_px
    assert (w1 - w0) * 0.156 == pytest.approx(scene.width)
    # pixel coordinates of the truth follow the documented mapping
    assert np.allclose(truth.y_px, w0 + truth.y / 0.156) and np.allclose(truth.x_px, truth.x / 0.156)
    # tracers leave and enter the field of view
    ids0 = set(truth.particle[truth.scan == 0])
    ids3 = set(truth.particle[truth.scan == 3])
    assert len(ids0 - ids3) > 20 and len(ids3 - ids0) > 20


def test_true_tracks_are_the_rendered_truth(small_series, erf_field, scene):
    """true_tracks gives render_series' truth (same seed and parameters) without the scans."""
    series, truth, acq = small_series
    t = mri.true_tracks(erf_field, scene, seed=3, acquisition=acq)
    assert len(t) == len(truth)
    for c in ("x", "y", "z", "frame", "particle", "D_true"):
        np.testing.assert_array_equal(t[c].to_numpy(), truth[c].to_numpy())


def test_tracer_count_per_slice_matches_density(small_series, scene):
    """docs/test-tolerances.md rows "small series ..." (render seeds 0..9)."""
    slice_pull, scan_pull = tracer_count_pulls(small_series, scene)
    # hard-core placement is sub-Poisson (the per-slice pulls of one render spread by 0.66 +- 0.13,
    # row "small series: sd of the 24 signed per-slice count pulls ..."): the largest of 24 within
    # its 4-sigma bound 2.93 (was 3.5 Poisson sigmas); all slices of one scan together within 3
    # Poisson sigmas (scan 0's pull spreads by 1.0 over render seeds 0..9; scans share their
    # tracers, so each scan is tested)
    assert slice_pull < 2.93 and scan_pull < 3, (slice_pull, scan_pull)


def test_truth_displacement_is_field_times_step(small_series, erf_field):
    series, truth, acq = small_series
    Dref = erf_field["D"].interp(y=("p", truth.y.to_numpy()), z=("p", truth.z.to_numpy())).values
    assert np.allclose(truth.D_true, Dref, atol=1e-9)
    assert np.allclose(truth.dx_true, Dref * 2.5, atol=1e-9)
    # the actual motion is the intended one plus the jitter (sd 0.02 mm per axis); docs/test-tolerances.md
    # rows "small series ..."
    resid = jitter_residuals(truth)
    assert abs(resid.mean()) < 4 * 0.02 / np.sqrt(len(resid))
    assert resid.std() == pytest.approx(0.02, rel=0.1)
    a = truth[truth.scan == 1]
    assert (a.dx_true.max() > 2.4) and (a.dx_true.min() < 0.1)  # moving and fixed parts both present


def test_measured_snr_matches_request(small_series):
    """docs/test-tolerances.md rows "small series ..."."""
    n, sigma_rel, snr_rel = measured_noise_and_snr(small_series)
    assert n > 100
    # ~1e5 background pixels: 0.2 % statistical error; over render seeds 0..9 the noise is
    # +0.0003 +- 0.0008 and the SNR +0.0029 +- 0.0016 relative (the plateau of a 2.4 px disc
    # blurred by 0.64 px is flat); bars |mean| + 4 sd, 0.0035997 and 0.0091085, rounded toward the
    # mean (they were 0.0037 and 0.0092; before that 0.02 and 0.04)
    assert abs(sigma_rel) < 0.00359, sigma_rel
    assert abs(snr_rel) < 0.00910, snr_rel


def measured_noise_and_snr(small_series):
    """(bright tracers used, measured / requested noise sigma - 1, measured / requested SNR - 1)."""
    series, truth, acq = small_series
    sigma = acq.noise_sigma()
    vals, bgs = [], []
    r = acq.tracer_diameter / 2
    for k in range(len(series)):
        scan = series.load(k)
        t = truth[truth.scan == k]
        for s, zs in enumerate(series.slice_z):
            img = scan.data[s].astype(float)
            near = t[np.abs(t.z - zs) < r + 0.4]
            mask = np.ones(img.shape, bool)
            for _, row in near.iterrows():
                mask[max(0, int(row.y_px) - 6): int(row.y_px) + 7, max(0, int(row.x_px) - 6): int(row.x_px) + 7] = False
            mask[:, :4] = mask[:, -4:] = False  # tails of tracers just outside the field of view
            bgs.append(img[mask])
            # bright tracers away from the image edges; normalise by their noise-free peak
            # relative to that of a centred mean-size tracer (the SNR definition)
            c = t[(t.slice == s) & (t.signal > 0.6 * acq.peak_signal()) & (t.x_px > 3) & (t.x_px < img.shape[1] - 4)]
            vals.append(img[np.rint(c.y_px).astype(int), np.rint(c.x_px).astype(int)] / (c.signal / acq.peak_signal()))
    bg = np.concatenate(bgs)
    sigma_meas = np.sqrt(np.mean(bg**2) / 2)  # Rayleigh background: E[M^2] = 2 sigma^2
    peak_meas = np.concatenate(vals).mean()
    return len(np.concatenate(vals)), sigma_meas / sigma - 1, peak_meas / sigma_meas / acq.snr - 1


def test_brightness_falls_as_slice_moves_off_tracer():
    """Partial volume: the image mass of a tilted ellipsoid is its volume inside the slab
    (slab_mass_model with the seed's vertical extent as the diameter), and both mass and
    peak fall monotonically as the slab moves off the seed."""
    from granmri.tracers import slab_mass_model

    seeds = mri.seed_shapes(1, np.random.default_rng(4), diameter_sd=0.0, aspect_max=1.5, signal_sd=0.0)
    seeds = mri.SeedShapes(seeds.diameter, np.array([[0.45, 0.375, 0.3]]), seeds.rotation, seeds.amplitude)
    hz = seeds.half_extent[0, 2]
    dzs = np.linspace(0.0, hz + 0.45, 35)
    peaks, masses = [], []
    for dz in dzs:
        img = mri.draw_seeds((41, 41), [20.3], [20.6], [dz], seeds, pixel_size=0.156, thickness=0.8)
        peaks.append(img.max())
        masses.append(img.astype(float).sum())
    peaks, masses = np.array(peaks), np.array(masses)
    expect = 1000.0 * seeds.volume[0] * slab_mass_model(dzs, 2 * hz, 0.8) / (0.8 * 0.156**2)
    # exact to the fine grid's sampling of the seed (3 points per pixel: ~1 % of the mass)
    np.testing.assert_allclose(masses, expect, rtol=0.015, atol=0.002 * expect[0])
    part = (dzs > 0.4 - hz + 1e-9) & (dzs < 0.4 + hz - 0.02)
    assert np.all(np.diff(masses[part]) < 0) and np.all(np.diff(peaks[part]) < 0)
    assert masses[dzs >= 0.4 + hz].max() == 0.0


def test_binarized_and_transposed(erf_field, scene):
    kw = dict(n_scans=2, z_range=(10.0, 10.8), fov_x=10.0)
    rendered = mri.render_series(erf_field, scene, seed=5, **kw)
    s_grey = rendered.series
    tr = rendered.truth
    rendered = mri.render_series(erf_field, scene, seed=5, binarize=0.5, **kw)
    s_bin = rendered.series
    tr_b = rendered.truth
    rendered = mri.render_series(erf_field, scene, seed=5, x_axis="rows", **kw)
    s_rows = rendered.series
    g, b = s_grey.load(0).data, s_bin.load(0).data
    assert set(np.unique(b)) <= {0.0, 1.0}
    peak = mri.Acquisition(**kw).peak_signal()
    assert np.array_equal(b, (g > 0.5 * peak).astype(np.float32))  # same seed -> same noise
    assert np.array_equal(s_rows.load(0).data, np.swapaxes(g, 1, 2)) and s_rows.x_axis == "rows"
    assert tr.equals(tr_b)


def test_bad_parameters(erf_field, scene):
    with pytest.raises(ValueError, match="snr"):
        mri.render_series(erf_field, scene, seed=0, snr=0)
    with pytest.raises(ValueError, match="z_range"):
        mri.render_series(erf_field, scene, seed=0, z_range=(0, 99))
    with pytest.raises(TypeError):
        mri.render_series(erf_field, scene, seed=0, no_such_parameter=1)


# ---------------------------------------------------------------- the committed reference dataset

def test_reference_dataset_is_consistent():
    from pathlib import Path

    import pandas as pd

    from granmri.fields import load_field
    from granmri.io import read_series

    ref = Path(__file__).resolve().parents[2] / "data_synthetic" / "reference" / "mri_open_y066"
    size = sum(f.stat().st_size for f in ref.iterdir())
    assert size < 10e6
    ser = read_series(ref)
    assert len(ser) == 20 and ser.step == 2.5 and ser.slice_z.size == 20 and ser.meta["seed"] == 0
    sigma = ser.meta["noise_sigma"]
    truth = pd.read_csv(ref / "truth.csv.gz")
    field = load_field(ref / "field.nc")
    # truth displacement = D(y, z) * step of the stored field
    Dref = field["D"].interp(y=("p", truth.y.to_numpy()), z=("p", truth.z.to_numpy())).values
    # (y, z are stored to 0.1 um; on the steepest part of the zone that moves D * step by < 5e-4 mm)
    assert np.allclose(truth.dx_true, 2.5 * Dref, atol=5e-4)
    scan = ser.load(19)
    t = truth[(truth.scan == 19) & (truth.signal > 0.7 * ser.meta["peak_signal"])]
    vals = scan.data[t.slice, np.rint(t.y_px).astype(int), np.rint(t.x_px).clip(0, 159).astype(int)]
    assert np.median(vals / t.signal) == pytest.approx(1.0, abs=0.05)
    # background noise survives the uint8 storage: Rayleigh E[M^2] = 2 sigma^2 (+ quantum^2/12)
    bg = scan.data[:, 20:40, :][scan.data[:, 20:40, :] < 4 * sigma]
    assert np.sqrt(np.mean(bg.astype(float) ** 2) / 2) == pytest.approx(sigma, rel=0.08)


# ---------------------------------------------------------------- helpers and extremes

def test_place_tracers_hard_core_and_count():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    lo, hi = [0, 0, 0], [20, 20, 10]
    pts = mri.place_tracers(500, lo, hi, 0.85, rng)  # 1 per 8 mm^3
    assert pts.shape == (500, 3) and np.all(pts >= lo) and np.all(pts <= hi)
    d, _ = cKDTree(pts).query(pts, k=2)
    assert d[:, 1].min() >= 0.85
    with pytest.raises(ValueError, match="too dense"):
        mri.place_tracers(20000, lo, hi, 0.85, rng)
    assert mri.place_tracers(0, lo, hi, 0.85, rng).shape == (0, 3)


def test_field_sampler_fills_nan_and_clamps(scene):
    y = np.array([0.0, 10.0, 20.0])
    z = np.array([0.0, 5.0, 10.0])
    D = np.array([[0.0, 0.5, 1.0], [0.5, 0.5, 1.0], [np.nan, 0.5, 1.0]])
    f = mri.field_sampler(make_field(y, z, D))
    assert f(5.0, 0.0) == pytest.approx(0.25)  # bilinear
    assert f(0.0, 10.0) == pytest.approx(0.5)  # a NaN cell takes its nearest neighbours' value
    assert f(-3.0, 0.0) == pytest.approx(0.0) and f(99.0, 99.0) == pytest.approx(1.0)  # clamped
    with pytest.raises(ValueError, match="no finite D"):
        mri.field_sampler(make_field(y, z, np.full((3, 3), np.nan)))


EMPTY_SEED = 1  # render seed of empty_cell_sigma; benchmarks/bench_test_tolerances.py varies it over 0..9


def empty_cell_sigma(erf_field, scene, seed=EMPTY_SEED):
    """(tracers rendered, measured / requested noise sigma - 1, pixels) of one scan of an
    empty cell (density 1e-7, one slice, 5 mm field of view): the Rayleigh background's
    sqrt(E[M^2] / 2).  Also used by benchmarks/bench_test_tolerances.py."""
    rendered = mri.render_series(erf_field, scene, seed=seed, n_scans=2, z_range=(5.0, 5.0), fov_x=5.0,
                                 density=1e-7)
    img = rendered.series.load(0).data.astype(float)
    sigma = mri.Acquisition().noise_sigma()
    return len(rendered.truth), np.sqrt(np.mean(img**2) / 2) / sigma - 1, img.size


def test_empty_cell_renders_pure_noise(erf_field, scene):
    """docs/test-tolerances.md row "empty cell: measured / requested noise sigma - 1"
    (render seeds 0..9): M^2 of a Rayleigh pixel is exponential, so sqrt(mean M^2 / 2) of
    n = 8416 pixels has relative sd 1 / (2 sqrt(n)) = 0.55 %; the bar is 4 of them (was 3 %)."""
    n_tracers, rel, n_px = empty_cell_sigma(erf_field, scene)
    assert n_tracers == 0
    assert abs(rel) < 4 / (2 * np.sqrt(n_px)), (rel, n_px)
