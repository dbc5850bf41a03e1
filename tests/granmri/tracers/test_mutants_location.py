"""Tests that kill the surviving mutants of granmri/tracers/location.py (issue 18 item 6;
docs/mutation-testing.md, "What became of the survivors").  Small noise-free or
few-spot images: each test well under a second."""

import numpy as np
import pytest

from granmri.tracers import locate
from granmri.tracers.location import (
    SpotProfile,
    _background_surface,
    _quadratic_surface,
    _surface_values,
    _window_integrals,
    measure_profile,
)


def _gauss_image(shape, points, amplitudes, sigma=1.0):
    """Sum of Gaussian spots of rms ``sigma`` px sampled at the pixel centres."""
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    img = np.zeros(shape)
    for (y, x), a in zip(points, amplitudes):
        img += a * np.exp(-((yy - y) ** 2 + (xx - x) ** 2) / (2.0 * sigma * sigma))
    return img


def _lattice_image(seed, lo, hi, *, shape=(128, 128), spacing=8.0, rician=False):
    """Gaussian spots (rms 1 px) on a jittered lattice, amplitudes uniform in [lo, hi],
    in unit Gaussian noise (or, ``rician``, the magnitude of the two channels: a
    Rayleigh floor).  Returns (image, true (row, col) centres)."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(8, shape[0] - 7, spacing), np.arange(8, shape[1] - 7, spacing),
                             indexing="ij"), -1).reshape(-1, 2)
    g = g + rng.uniform(-0.5, 0.5, g.shape)
    amp = rng.uniform(lo, hi, len(g))
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    img = np.zeros(shape)
    for (y, x), a in zip(g, amp):
        sl = (slice(int(y) - 5, int(y) + 6), slice(int(x) - 5, int(x) + 6))
        img[sl] += a * np.exp(-((yy[sl] - y) ** 2 + (xx[sl] - x) ** 2) / 2.0)
    if rician:
        return np.hypot(img + rng.normal(0, 1, shape), rng.normal(0, 1, shape)), g
    return img + rng.normal(0, 1, shape), g


def _unmatched(df, truth, tol=1.5):
    """Detections farther than ``tol`` px from every true centre."""
    from scipy.spatial import cKDTree

    d = cKDTree(truth).query(np.column_stack([df["y_px"], df["x_px"]]))[0]
    return int((d > tol).sum())


@pytest.mark.parametrize("sigma", [0.8, 1.0, 1.5])
def test_window_integrals_of_a_gaussian_match_their_closed_forms(sigma):
    """For a Gaussian template of rms s the tilt coefficient is s^2 (kills 758: the
    template's midpoint values tripled, which tripled kappa alone) and lam = 1 / (2 s^2);
    the taper of the window (its outer radius 3-4 s) changes them by < 0.1 % and < 5 %.
    (Mutant 770 was in the filter's skewness factor, an integral nothing used: removed
    2026-12-20.)"""
    w = _window_integrals(SpotProfile(0.0, sigma))
    assert w["kappa"] == pytest.approx(sigma ** 2, rel=0.01)
    assert w["lam"] == pytest.approx(0.5 / sigma ** 2, rel=0.05)


def test_background_surface_sees_a_gradient_of_half_a_noise_sigma():
    """36 blocks (>= 12: the quadratic-surface test): a linear background rising by 0.5
    noise sigma across the image is subtracted (its fitted range exceeds the bar 0.4
    sigma; found for noise seeds 0-9, range 0.36-0.58).  Kills 455 (>= 12 ->
    <= 12: many blocks judged by the medians' raw range, below one sigma here)."""
    e = gradient_surface_errors(3)
    assert e["surface"]
    # the recovered surface follows the ramp (block medians of 256 pixels: se ~0.08); rows
    # "background surface of a 0.5-sigma ramp ..." of docs/test-tolerances.md
    # (the range's 4-sigma bound over seeds 0-29, 0.268: 0.499 +- 0.067, 0.36 .. 0.65; was 0.15,
    # 2 sd of the measured spread, then 0.30 from seeds 0-9)
    assert e["ptp"] == pytest.approx(0.5, abs=0.268)
    assert e["corr"] > 0.95


def gradient_surface_errors(seed):
    """The background surface of a 192 x 192 image of unit normal noise (seed ``seed``) on a
    linear ramp rising by 0.5 across the columns: dict of surface (a surface, not a
    constant, was fitted), ptp (range of its column profile) and corr (correlation of
    that profile with the ramp).  Also used by benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    H = W = 192
    ramp = 0.5 * np.arange(W) / (W - 1)
    img = 10.0 + ramp[None, :] + rng.normal(0.0, 1.0, (H, W))
    surf = _background_surface(img, float(np.median(img)), 1.0, 32)
    if np.isscalar(surf):
        return dict(surface=0.0, ptp=0.0, corr=0.0)
    prof = np.asarray(surf).mean(axis=0)
    return dict(surface=1.0, ptp=float(np.ptp(prof)), corr=float(np.corrcoef(prof, ramp)[0, 1]))


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_surface_values_reproduce_an_exact_quadratic(engine):
    """The fitted surface's values at the spots equal an exact quadratic in (row, col)
    (kills 825: the x and y terms joined by % instead of +).  The scaled coordinates'
    offset (line 790, r - centre -> r + centre) is equivalent: the quadratic basis in
    (x, y + 2) spans the same space, so the values are the same."""
    rng = np.random.default_rng(5)
    r, c = rng.uniform(0, 99, 60), rng.uniform(0, 149, 60)
    v = 3.0 + 0.02 * c - 0.03 * r + 1e-4 * c * c + 2e-4 * r * c - 1.5e-4 * r * r
    fit = _quadratic_surface(r, c, v, np.ones(60, bool), (100, 150), engine=engine)
    assert fit is not None
    np.testing.assert_allclose(_surface_values(fit), v, rtol=0, atol=1e-8)


def test_profile_ignores_spots_cut_by_the_right_border():
    """Two bright spots centred on the last column (half of each outside the image)
    must not be stacked: the profile of the six whole spots is the true Gaussian of
    1 px (1.0006).  Kills 605 (both: the right-border bound W - 1 - h -> W & 1 - h or
    W - 1 // h, so the cut spots, first in brightness order, enter the stack and their
    missing half makes the profile 8 % narrow)."""
    pts = [(12.2, 12.4), (12.7, 32.1), (32.3, 12.6), (32.1, 32.8), (52.4, 12.3), (52.6, 32.5),
           (22.3, 63.0), (44.6, 63.0)]
    amps = [10.0] * 6 + [30.0, 30.0]
    sig = _gauss_image((64, 64), pts, amps)
    r, c = np.array(pts).T
    p = measure_profile(sig, r, c, 1.0, order=np.argsort(-np.array(amps), kind="stable"))
    assert p is not None and p.n_spots == 6
    assert p.rms_px == pytest.approx(1.0006, abs=0.005)  # noise-free: pinned (was 1.0 +- 0.02)


def test_centroid_window_stops_at_three_weight_sigmas():
    """``kernel="gauss"`` with a weight of 4 px: a spot 10 times brighter 16 px away
    (outside the window of 3 weight sigmas = 12 px) must not pull the centroid
    (error 0.0056 +- 0.0039 px over noise seeds 0-9: the window's truncation of the spot's own tail).  Kills 1165
    (3.0 * ws -> 3.0 ** ws: a window of 81 px, the neighbour pulls by 0.1 px)."""
    # row "centroid window ..." of docs/test-tolerances.md
    assert centroid_window_error(CENTROID_SEED) < 0.0173  # 4-sigma bound of seeds 0-29 (was 0.03, 0.021)


CENTROID_SEED = 0  # the noise seed of the test above; the benchmark varies it over 0..9


def centroid_window_error(seed):
    """Largest |error| (px, x or y) of the faint spot's gauss-kernel centroid beside a spot
    10 times brighter 16 px away, in normal noise of 1e-3 (seed ``seed``).  Also used by
    benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    img = _gauss_image((64, 64), [(32.3, 30.4), (32.3, 46.4)], [1.0, 10.0]) + rng.normal(0, 1e-3, (64, 64))
    df = locate(img, 4.0, kernel="gauss", weight_sigma_px=4.0, threshold=0.05, minmass=0.0)
    faint = df.iloc[int(np.argmin(df["x_px"]))]
    return float(max(abs(faint["x_px"] - 30.4), abs(faint["y_px"] - 32.3)))


@pytest.fixture(scope="module")
def faint_lattice():
    return _lattice_image(1, 2.2, 3.2)


def test_bar_drops_where_many_faint_spots_outnumber_the_noise_maxima(faint_lattice):
    """225 spots of matched-filter SNR 3.9-5.7 in 128 x 128 px of Gaussian noise: the
    expected noise maxima above 3.8-3.9 (pixels outside the candidates) are below 0.5 %
    of the spots above it, so the bar drops from 4.5 to 3.8-3.95 (seeds 0-9) and 1.44-1.81
    times the spots above 4.5 are found (121-178 of them, 72-117 at 4.5), with at most 2
    detections away from a true spot over seeds 0-9 (bar 2).  Kills 1259 (& -> |, >= -> ==, >= -> is not: the spots above
    each bar miscounted, the bar stays 4.5)."""
    e = lattice_detections(*faint_lattice)  # rows "faint lattice ..." of docs/test-tolerances.md
    assert e["min_snr"] <= 4.0
    # the spots found beyond those above the cap 4.5 (a count >= 135 failed noise seeds 3, 8)
    assert e["found"] > FAINT_GAIN_BAR * len(locate(faint_lattice[0], min_snr=4.5))
    assert e["unmatched"] <= 2


FAINT_GAIN_BAR = 1.17  # 4-sigma bound of detections / detections at the bar 4.5 (1.61 +- 0.11)


def lattice_detections(img, truth):
    """locate on a lattice image: dict of min_snr (the adaptive bar), found (detections)
    and unmatched (detections farther than 1.5 px from every true centre).  With
    _lattice_image also used by benchmarks/bench_test_tolerances.py."""
    df = locate(img)
    return dict(min_snr=float(df.attrs["min_snr"]), found=len(df), unmatched=_unmatched(df, truth))


def test_bar_stays_at_its_cap_when_lowering_adds_no_spot():
    """105 bright spots (SNR ~14) 10 px apart, nothing near the bar: no lower bar adds a
    spot, so the bar is the cap 4.5 itself (the last grid point, always acceptable;
    seeds 0-9), every spot is found and at most one detection (seed 9) is away from a true
    spot.  Kills 1263 (good[-1] -> good[-2]: the bar one grid step below the cap, 4.45).
    The spots are 10 px apart so that pixels outside the candidates' windows remain
    whatever the fitted profile (at 8 px none did for some profiles, and the skewness of
    the whole image, spots included, then raised the cap to 5)."""
    e = cap_lattice_detections(CAP_SEED)  # rows "bright lattice at the cap ..." of docs/test-tolerances.md (tolC)
    assert e["min_snr"] == pytest.approx(4.5, abs=1e-9)
    assert e["missed"] == 0 and e["unmatched"] <= 1


CAP_SEED = 0  # the noise seed of the test above; the benchmark varies it over 0..9


def cap_lattice_detections(seed):
    """locate on 105 bright spots (SNR ~14) 10 px apart (_lattice_image, noise seed
    ``seed``): the bar min_snr, the true spots not matched (len(truth) - matched
    detections) and the detections away from a true spot.  Also used by
    benchmarks/bench_test_tolerances.py."""
    img, truth = _lattice_image(seed, 8.0, 8.0, shape=(80, 160), spacing=10.0)
    df = locate(img)
    un = _unmatched(df, truth)
    return dict(min_snr=float(df.attrs["min_snr"]), missed=len(truth) - (len(df) - un), unmatched=un)


def test_bar_on_a_rayleigh_floor_counts_its_skewed_noise():
    """The same lattice as a magnitude image (Rayleigh floor, skewness ~0.6 > 0.3): the
    expected noise maxima of the Rayleigh floor's heavier tail (the saddlepoint model)
    keep the bar high, 4.72 +- 0.17 over seeds 0..29 (4.33-5.01; about 97 of 225 spots
    found, 0.70 +- 0.84 detections away from a true spot, at most 3: 0.7 %; with the
    Cornish-Fisher model before, 5.0, 74 spots, 0.4).  Bars: the 30-seed 4-sigma bounds,
    4.0 (4.05) and 4.
    Kills 1261 (skew > 0.3 -> skew < 0.3: the floor taken for Gaussian noise, the bar
    falls to 3.65-3.8 with 4-10 false detections)."""
    e = lattice_detections(*_lattice_image(2, 2.4, 3.6, rician=True))  # rows "Rayleigh lattice ..."
    assert e["min_snr"] >= 4.0
    assert e["unmatched"] <= 4


def test_profile_radius_beyond_twice_the_stacking_radius_is_refused():
    """Noise-free blurred discs (edge blur 2 px) stacked with a first rms estimate of
    0.5 px (stacking radius 3.5 px): the fit recovers a 6.5 px disc (6.54 px, blur 2.01)
    and refuses a 7.25 px one (fitted at 7.32 px), beyond the bound 6 rms + 4 = 7 px, twice
    the stacking radius.  Kills 626 (the bound 6.0 rms + 4 -> 7.0 rms + 4 = 7.5 px)."""
    from granmri.tracers.location import disc_profile

    yy, xx = np.mgrid[:64, :64]
    pts = [(16.2, 16.4), (16.6, 46.3), (46.1, 16.7), (46.4, 46.2)]
    r, c = np.array(pts).T

    def stack(radius):
        sig = sum(disc_profile(np.hypot(yy - y, xx - x), radius, 2.0) for y, x in pts)
        return measure_profile(sig, r, c, 0.5)

    p = stack(6.5)
    assert p is not None
    assert p.radius_px == pytest.approx(6.5, abs=0.1) and p.sigma_px == pytest.approx(2.0, abs=0.05)
    assert stack(7.25) is None


@pytest.mark.parametrize("seed", [0, 1])
def test_a_wrong_autocorrelation_scale_is_remeasured_from_the_profile(seed):
    """Where the autocorrelation's spot scale is far off (here made 2.5x too large, as a
    correlated background or clustered spots make it), the profile fitted to the brightest
    spots re-measures it and detection runs again at the measured scale: every spot of a
    6-px lattice is found, none twice (kills 1192: ``prof.rms_px / rms0 - 1.0`` ->
    ``// 1.0`` re-detects only when the profile is wider, never when it is narrower; at
    the too-wide scale the detection merges neighbours and finds 304-318 of 361 over
    seeds 0-5, the code 361 of 361 on each)."""
    e = wrong_scale_detections(seed)  # rows "wrong autocorrelation scale ..." of docs/test-tolerances.md
    # 361 of 361 on each of seeds 0-9: at most 3 misses (was 0.98: 7, tolC)
    assert e["found"] >= 0.99
    assert e["unmatched"] == 0


def wrong_scale_detections(seed):
    """locate on a 6-px lattice of 361 bright spots (seed ``seed``) with the autocorrelation's
    spot scale made 2.5 times too large: dict of found (detections / spots) and unmatched.
    Also used by benchmarks/bench_test_tolerances.py."""
    import granmri.tracers.location as loc

    img, truth = _lattice_image(seed, 15, 25, shape=(128, 128), spacing=6.0)
    orig = loc._autocorrelation_rms
    loc._autocorrelation_rms = lambda sig, max_lag=40, engine="numba": 2.5 * np.asarray(orig(sig, max_lag, engine))
    try:
        df = locate(img)
    finally:
        loc._autocorrelation_rms = orig
    return dict(found=len(df) / len(truth), unmatched=float(_unmatched(df, truth)))


def _moment_rms(R, s):
    """Per-axis rms radius of the template disc_profile(R, s) (its second moment, by
    quadrature: sqrt(R^2 / 4 + s^2) is that of a 2-D disc blurred by s, not of this
    template, whose rms is sqrt(s^2 + R^2 / 3) for R << s)."""
    from granmri.tracers.location import disc_profile

    r = np.linspace(0.0, R + 10.0 * s, 8001)
    p = disc_profile(r, R, s)
    return float(np.sqrt(0.5 * np.trapezoid(p * r ** 3, r) / np.trapezoid(p * r, r)))


def undersampled_errors(seed, sigma=0.6, amplitude=100.0, **locate_kw):
    """``locate`` on 225 Gaussian spots of rms ``sigma`` px sampled at the pixel centres
    (a lattice 12 px apart jittered by +-0.5 px, 192 x 192 px, peak ``amplitude`` in unit
    Gaussian noise, seed ``seed``): the relative error of the measured profile's rms (its
    template's second moment), the slope of the position errors against the true
    offsets from the nearest pixel centre (pixel locking: negative) and the RMS radial
    error (px), over the spots found within 0.5 px of a true one."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(10.0, 183.0, 12.0), np.arange(10.0, 183.0, 12.0), indexing="ij"),
                 -1).reshape(-1, 2)
    g = g + rng.uniform(-0.5, 0.5, g.shape)
    yy, xx = np.mgrid[-5:6, -5:6]
    img = np.zeros((192, 192))
    for y, x in g:
        yi, xi = int(round(y)), int(round(x))
        img[yi - 5:yi + 6, xi - 5:xi + 6] += amplitude * np.exp(
            -((yy + yi - y) ** 2 + (xx + xi - x) ** 2) / (2.0 * sigma * sigma))
    img += rng.normal(0.0, 1.0, img.shape)
    df = locate(img, **locate_kw)
    d, i = cKDTree(g).query(np.column_stack([df["y_px"], df["x_px"]]))
    ok = d < 0.5
    t = g[i[ok]]
    err = np.r_[df["y_px"].to_numpy()[ok] - t[:, 0], df["x_px"].to_numpy()[ok] - t[:, 1]]
    off = np.r_[t[:, 0] - np.round(t[:, 0]), t[:, 1] - np.round(t[:, 1])]
    width = _moment_rms(df.attrs["profile_radius_px"], df.attrs["profile_sigma_px"]) / sigma - 1.0
    return {"width": width, "lock_slope": float(np.polyfit(off, err, 1)[0]),
            "rms": float(np.sqrt(np.mean(d[ok] ** 2))), "found": ok.sum() / len(g)}


@pytest.mark.parametrize("seed", [0, 1])
def test_undersampled_spots_profile_and_positions_are_not_pixel_locked(seed):
    """Spots of 0.6 px rms (undersampled) at SNR 100: the measured profile's rms is the
    spots' within 1.2 %, the position errors do not follow the offset from the pixel
    centre (slope within +-0.012) and their RMS is below 0.014 px.  docs/test-tolerances.md
    rows "undersampled spots ...": over seeds 0-9 the width error is -0.0007 +- 0.0029,
    the slope -0.0020 +- 0.0025, the RMS 0.0125 +- 0.0004 px; bars |mean| + 4 sd.  The
    centroid start of weight max(rms, 0.7) px pulls these spots to their pixel centres,
    and the profile stacked about those starts alone (the code before the re-stacking
    about the fitted centres; 1181 of the evening's mutation run changed that weight)
    reads 4.6 +- 0.5 % narrow and flat-topped, and its fit locks the centres: slope
    -0.045 +- 0.005, RMS 0.025 +- 0.002 px; it fails each of the three bars for each of
    the seeds 0-9."""
    e = undersampled_errors(seed)
    assert e["found"] >= 0.985  # 225 of 225 on each of seeds 0-9: at most 3 misses (was 0.98: 4, tolC)
    assert abs(e["width"]) < 0.012
    assert abs(e["lock_slope"]) < 0.012
    assert e["rms"] < 0.014


def test_undersampled_profile_same_with_the_numpy_reference():
    """The re-stacking of undersampled spots' profile (fit, radius bins, profile fit) gives
    the same profile and centres with the numpy references as with the numba kernels."""
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(np.arange(8.0, 57.0, 12.0), np.arange(8.0, 57.0, 12.0), indexing="ij"),
                 -1).reshape(-1, 2) + rng.uniform(-0.5, 0.5, (25, 2))
    img = _gauss_image((64, 64), g, [30.0] * len(g), sigma=0.6) + rng.normal(0.0, 1.0, (64, 64))
    a, b = locate(img), locate(img, engine="numpy")
    for key in ("profile_radius_px", "profile_sigma_px"):
        assert a.attrs[key] == pytest.approx(b.attrs[key], rel=1e-6, abs=1e-9)
    np.testing.assert_allclose(a[["x_px", "y_px"]].to_numpy(), b[["x_px", "y_px"]].to_numpy(), atol=1e-6)


def test_profile_needs_three_whole_spots():
    """Three isolated whole spots are enough for a profile (the true Gaussian of 1 px);
    two are not (None).  Kills 626 of the 2026-12-20 lines (``iso.size >= 3`` -> ``!= 3``:
    exactly three refused, fewer stacked)."""
    pts = [(16.3, 16.2), (16.6, 46.4), (46.2, 30.7)]
    sig = _gauss_image((64, 64), pts, [10.0, 10.0, 10.0])
    r, c = np.array(pts).T
    p = measure_profile(sig, r, c, 1.0)
    assert p is not None and p.n_spots == 3
    assert p.rms_px == pytest.approx(1.0, abs=0.02)
    cut = [(16.3, 16.2), (16.6, 46.4), (46.2, 63.0)]  # the third cut by the right border
    r, c = np.array(cut).T
    assert measure_profile(_gauss_image((64, 64), cut, [10.0] * 3), r, c, 1.0) is None


@pytest.mark.parametrize("s, w, rel", [(0.6, 0.7, 0.05), (0.8, 0.8, 0.01), (0.7, 1.0, 0.01), (1.0, 1.0, 0.01)])
def test_start_locking_predicts_the_centroid_pull(s, w, rel):
    """``_start_locking`` (the gate of the profile's re-stacking) is the size of the pull of
    the Gaussian-weighted centroid start to the pixel centres: on a noise-free Gaussian spot
    of rms s sampled at the pixel centres, a quarter pixel off, the centroid of weight w
    (iterated to its fixed point) is off by -4 pi q^2 (s^2 + w^2) / w^2 L (q^-2 = s^-2 +
    w^-2; Poisson summation to first order in L): measured within 0.3 % (w >= 0.8) and 2.5 %
    (0.6, 0.7: second order in L = 0.017).  Kills the mutants of its formula."""
    from granmri.tracers._kernels import weighted_centroid
    from granmri.tracers.location import _start_locking

    yy, xx = np.mgrid[:32, :32]
    img = np.exp(-((yy - 16.0) ** 2 + (xx - 16.25) ** 2) / (2.0 * s * s))
    _, c = weighted_centroid(img, np.array([16]), np.array([16]), w, int(np.ceil(4 * w)), 500, 1e-12, 0.0)
    q2 = s * s * w * w / (s * s + w * w)
    want = -4.0 * np.pi * q2 * (s * s + w * w) / (w * w) * _start_locking(s, w)
    assert c[0] - 16.25 == pytest.approx(want, rel=rel)


def test_restacking_drops_spots_whose_fit_leaves_the_stackable_area():
    """Spots whose starts lie on the stack's border (h px from the image edge) but whose
    fitted centres lie 0.8 px beyond it would have their squares read outside the image:
    the re-stacking drops them, so the profile is that of the three interior spots alone,
    to the last bit; with two interior spots it stops and returns the first profile (a
    stack needs three).  Kills the mutants of the border conditions (any one off lets a
    spot in; 44 rows: H - 1 = 43 has no bit of h = 4, so H - 1 ^ h != H - 1 - h) and of
    the count guard (``< 3`` -> ``== 3``, ``< 4``, ``< 2``)."""
    from granmri.tracers.location import _self_consistent_profile

    h = 4  # ceil(3 * 0.522 + 2), the stacking half-width of the first profile below
    H, W = 44, 48
    inner = [(14.3, 14.2), (14.6, 33.4), (31.2, 24.7)]
    edge_true = [(h - 0.8, 24.3), (H - 1 - h + 0.8, 12.4), (28.4, h - 0.8), (12.6, W - 1 - h + 0.8)]
    edge_start = [(h, 24.3), (H - 1 - h, 12.4), (28.4, h), (12.6, W - 1 - h)]
    prof = SpotProfile(0.3, 0.5, 3)

    def restack(spots, starts):
        sig = _gauss_image((H, W), spots, [100.0] * len(spots), sigma=0.6)
        r, c = np.array(starts).T
        return _self_consistent_profile(sig, r, c, prof, None)

    got = restack(inner + edge_true, inner + edge_start)
    want = restack(inner, inner)
    assert want != prof and want.n_spots == 3
    assert (got.radius_px, got.sigma_px, got.n_spots) == (want.radius_px, want.sigma_px, want.n_spots)
    assert restack(inner[:2] + edge_true, inner[:2] + edge_start) == prof


def test_restacking_runs_only_where_starts_lock_and_stops_when_converged(monkeypatch):
    """Spots of 1 px (start lock 5e-5) are not re-stacked (one profile fit: the first
    stack); at 0.6 px and SNR 100 the re-stacked rms changes by less than 0.5 % after
    four passes and stops there, at the first pass that changes it by less, before the
    at most six (5 profile fits in all, seed 0).  Kills the mutants of the gate (always
    re-stacking) and of the stopping rule (never stopping: 7 fits; stopping at the first
    pass whose rms is smaller, ``ratio // 1``)."""
    import granmri.tracers.location as loc

    fits = []
    orig = loc._fit_binned_profile

    def spy(*a, **k):
        out = orig(*a, **k)
        fits.append(SpotProfile(*out).rms_px)
        return out

    monkeypatch.setattr(loc, "_fit_binned_profile", spy)
    undersampled_errors(0, sigma=1.0, amplitude=100.0)
    assert len(fits) == 1
    fits.clear()
    undersampled_errors(0)
    change = np.abs(np.diff(fits) / np.array(fits[:-1]))
    assert 2 <= len(fits) <= 6  # the first stack and 1-5 passes, not the 6 allowed
    assert np.all(change[:-1] >= 0.005) and change[-1] < 0.005  # stopped at the first small change
