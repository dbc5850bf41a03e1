"""2-D tracer location (granmri.tracers.locate) against synthetic truth (data_synthetic.mri building blocks)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.stats import chisquare

from data_synthetic.mri import add_rician_noise, draw_tracers
from granmri.tracers import PAPER_DIAMETER_PX, locate

PX = 0.156



def _isolated_spots(rng, n, shape=(256, 256), sep=9.0, margin=8.0):
    cand = rng.uniform(margin, np.array(shape) - margin, (4 * n, 2))
    keep = []
    for i, p in enumerate(cand):  # random sequential addition in 2-D
        if all((p[0] - cand[j, 0]) ** 2 + (p[1] - cand[j, 1]) ** 2 > sep * sep for j in keep):
            keep.append(i)
        if len(keep) == n:
            break
    pts = cand[keep]
    return pts[:, 0], pts[:, 1]


def _match(df, rows, cols, tol=1.5):
    d, i = cKDTree(np.column_stack([rows, cols])).query(df[["y_px", "x_px"]].to_numpy())
    ok = d < tol
    return df[ok], rows[i[ok]], cols[i[ok]], ok


SNR10_SEED = 10  # the image seed of the snr10_images tests; the benchmark varies it over 0..9


def snr10_image_set(seed):
    """Four 256 x 256 SNR-10 images of 200 isolated paper seeds: (image, clean, rows, cols)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(4):
        r, c = _isolated_spots(rng, 200)
        clean = draw_tracers((256, 256), r, c, 0.5 * PAPER_DIAMETER_PX, 1.0, psf_sigma_px=0.64)
        out.append((add_rician_noise(clean, 0.1, rng), clean, r, c))
    return out


@pytest.fixture(scope="module")
def snr10_images():
    return snr10_image_set(SNR10_SEED)


def snr10_stats(images):
    """What the SNR-10 tests measure on ``images`` (snr10_image_set): radial RMS (px) and
    found fraction of locate(img, PAPER_DIAMETER_PX), detections / spots without a
    diameter, the chi-square p-value of the fractional positions, the mean x error for true
    fractional x in (0.1, 0.4) and (0.6, 0.9).  docs/test-tolerances.md rows "SNR-10
    images ..."."""
    errs, found, total, n_det, frac, ex, fr = [], 0, 0, 0, [], [], []
    for img, _, r, c in images:
        m, rr, cc, ok = _match(locate(img, PAPER_DIAMETER_PX), r, c)
        errs.append(np.hypot(m["y_px"] - rr, m["x_px"] - cc))
        found += ok.sum()
        total += r.size
        df = locate(img)
        n_det += len(df)
        m, rr, cc, _ = _match(df, r, c)
        frac.append(np.r_[m["x_px"].to_numpy() % 1, m["y_px"].to_numpy() % 1])
        ex.append(m["x_px"].to_numpy() - cc)
        fr.append(cc % 1)
    e = np.concatenate(errs)
    counts = np.histogram(np.concatenate(frac), bins=10, range=(0, 1))[0]
    ex, fr = np.concatenate(ex), np.concatenate(fr)
    return dict(rms=float(np.sqrt(np.mean(e ** 2))), found=found / total, detections=n_det / total,
                p_frac=float(chisquare(counts).pvalue), counts=counts,
                lo=float(ex[(fr > 0.1) & (fr < 0.4)].mean()), hi=float(ex[(fr > 0.6) & (fr < 0.9)].mean()))


def test_locate_snr10_rms_error_below_0p1_px(snr10_images):
    """docs/test-tolerances.md rows "SNR-10 images ...": RMS 0.0858 +- 0.0018 px over seeds
    0..9, bar mean + 4 sd = 0.093 (the issue's bar: 0.1)."""
    e = snr10_stats(snr10_images)
    assert e["rms"] <= 0.093, e  # radial RMS error, px
    # every isolated seed at SNR 10 is found: none missed of 8000 over seeds 0..9; the bar
    # allows 3 of 800, the 4th fails (p 0.0003 at the rate's 95 % bound; was 0.99, tolC)
    assert e["found"] >= 0.996
    # and no false detections far from any tracer
    assert e["detections"] <= 1.005  # 4-sigma bound 1.006 (was 1.01, tolC)


def test_locate_no_subpixel_bias(snr10_images):
    """docs/test-tolerances.md rows "SNR-10 images ..."."""
    e = snr10_stats(snr10_images)
    # flat within Poisson error: chi-square test at the 1 % level
    assert e["p_frac"] > 0.01, e["counts"]
    # and the error does not depend on the true fractional position (no pull to pixel centres):
    # -0.0041 +- 0.0033 and 0.0037 +- 0.0027 px over seeds 0..9, bars |mean| + 4 sd
    # (the second was 0.015 against its bound 0.01461, tolC)
    assert abs(e["lo"]) < 0.017 and abs(e["hi"]) < 0.0146, e


def snr10_shape_stats(images):
    """Median mass / (pi R^2) and size / R of locate on the first image; found fraction,
    detections / matched and radial RMS (px) on its binarized clean image, and on the second
    image clipped at 0.6 (found fraction, RMS).  docs/test-tolerances.md rows "SNR-10
    images ..."."""
    R = 0.5 * PAPER_DIAMETER_PX
    img, clean, r, c = images[0]
    df = locate(img, pixel_size=PX)
    binary = (clean > 0.5).astype(np.float32)
    db = locate(binary)
    mb, rr, cc, okb = _match(db, r, c)
    img1, _, r1, c1 = images[1]
    mc, rr1, cc1, okc = _match(locate(np.minimum(img1, 0.6)), r1, c1)  # detector saturation: flat tops
    return dict(df=df, mass=float(df["mass"].median() / (np.pi * R ** 2)), size=float(df["size"].median() / R),
                bin_found=float(okb.mean()), bin_extra=len(db) - len(mb), bin_signal=mb["signal"].to_numpy(),
                bin_rms=float(np.sqrt(np.mean((mb["y_px"] - rr) ** 2 + (mb["x_px"] - cc) ** 2))),
                clip_found=float(okc.mean()),
                clip_rms=float(np.sqrt(np.mean((mc["y_px"] - rr1) ** 2 + (mc["x_px"] - cc1) ** 2))))


def test_locate_pixel_size_and_columns(snr10_images):
    """docs/test-tolerances.md rows "SNR-10 images: median mass ..." and "... size ..."."""
    e = snr10_shape_stats(snr10_images)
    df = e["df"]
    assert list(df.columns) == ["x_px", "y_px", "mass", "size", "signal", "x_image", "y_image"]
    np.testing.assert_allclose(df["x_image"], df["x_px"] * PX)
    np.testing.assert_allclose(df["y_image"], df["y_px"] * PX)
    # mass: the integrated disc brightness, ~ pi R^2 (amplitude 1) minus what the PSF spills
    assert 0.7 < e["mass"] < 1.15, e["mass"]
    # size: radius of gyration of a disc is R / sqrt(2) (per axis R / 2)
    assert 0.35 < e["size"] < 0.75, e["size"]


def test_locate_binarized_blob_centroids(snr10_images):
    """docs/test-tolerances.md rows "SNR-10 images: binarized ..."."""
    e = snr10_shape_stats(snr10_images)
    assert e["bin_found"] > 0.99 and e["bin_extra"] == 0
    # pixel quantisation of a 5-px disc: 0.1146 +- 0.0033 px over seeds 0..9, bar mean + 4 sd
    # (0.1276; was 0.128, tolC)
    assert e["bin_rms"] < 0.127, e["bin_rms"]
    np.testing.assert_array_equal(e["bin_signal"], 1.0)


BLANK_SEED = 1  # the noise seed of the blank slice below; the benchmark varies it over 0..9


def blank_false_maxima(seed):
    """Detections of locate on a 128 x 128 slice of Rician noise of sigma 0.1 alone (rng
    seed ``seed``).  Also used by benchmarks/bench_test_tolerances.py."""
    return len(locate(add_rician_noise(np.zeros((128, 128)), 0.1, np.random.default_rng(seed))))


def test_locate_blank_and_saturated_slices():
    """docs/test-tolerances.md rows "blank slice ...": on a slice of Rician noise alone the
    detections at the cap of 5 sigma are mostly noise (their expected number, the Rayleigh
    floor's tail of the matched filter, above 0.9 % of them), so the bar rises above the
    cap until the detections above it outnumber their noise maxima that much, here to
    none: 0.015 +- 0.12 detections per 128 x 128 slice over seeds 0..199 (3 slices with
    one), 0.027 per slice over the 300 of seeds 100..399 (0.015-0.02 on Gaussian noise of
    the same sigma and on 256 x 256 slices; before, at the cap, 1.1 +- 1.6, 0-5).  Bar:
    at most one (a rate of 0.027 per slice gives two with p 4e-4; the 4-sigma bound of
    the 0..29 seeds, 0, fails every slice with one)."""
    assert blank_false_maxima(BLANK_SEED) <= 1
    for img in (np.zeros((64, 64)), np.full((64, 64), 4095.0)):
        df = locate(img)
        assert len(df) == 0 and {"x_px", "y_px", "mass"} <= set(df.columns)
    with pytest.raises(ValueError, match="2-D"):
        locate(np.zeros((2, 3, 4)))


def few_spot_slice(seed, n_spots, snr, shape=(128, 128)):
    """locate on a slice of ``n_spots`` paper seeds (at least 12 px apart, 15 px from the
    border) in Rician noise, peak / sigma = ``snr`` (rng seed ``seed``): (true spots found
    within 2 px, other detections)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(15, shape[0] - 15, (n_spots, 2))
    while n_spots > 1 and cKDTree(pts).query(pts, 2)[0][:, 1].min() < 12:
        pts = rng.uniform(15, shape[0] - 15, (n_spots, 2))
    psf = 0.1 / PX
    clean = draw_tracers(shape, pts[:, 0], pts[:, 1], 0.5 * PAPER_DIAMETER_PX, 1.0, psf_sigma_px=psf)
    peak = 1.0 - np.exp(-(0.5 * PAPER_DIAMETER_PX) ** 2 / (2 * psf ** 2))
    df = locate(add_rician_noise(clean, peak / snr, rng))
    if len(df) == 0:
        return 0, 0
    d, i = cKDTree(pts).query(df[["y_px", "x_px"]].to_numpy())
    return int(np.unique(i[d < 2.0]).size), int((d >= 2.0).sum())


def test_a_slice_with_a_few_spots_keeps_them():
    """A slice with a few real spots is not taken for a blank one: their matched-filter
    SNR (about 13 at peak SNR 4, 19 at 5) is far above the noise's, so the bar that
    rises above the cap stops below them.  Over seeds 1000..1039: 2 seeds at SNR 4 all
    found on 39 slices of 40, 3 at SNR 5 on 40 (the same spots as before the bar could
    rise: the one miss, seed 1037, was missed then too), with 0.10 and 0.05 other
    detections per slice, at most one (before: 0.48 and 0.15, up to 3).  Bars: every
    spot, at most one other (two have p 0.005 at 0.1 per slice)."""
    for n, snr in ((2, 4.0), (3, 5.0)):
        found, extra = few_spot_slice(FEW_SEED, n, snr)
        assert found == n and extra <= 1, (n, found, extra)


FEW_SEED = 1000  # the slice seed of the test above; the benchmark varies it over 1000..1009


def test_locate_clipped_tracer_peaks(snr10_images):
    """docs/test-tolerances.md rows "SNR-10 images: clipped ..."."""
    e = snr10_shape_stats(snr10_images)
    # found 0.9995 +- 0.0016 (one miss of 200 on one seed of 0..9), RMS 0.1041 +- 0.0047 px:
    # bars at their 4-sigma bounds 0.9932 and 0.1229 (were 0.98 and 0.123, tolC).  Over seeds
    # 0..29 the misses are 0.13 per 800 on average and seed 21 misses 2 of 200 (0.990): a
    # count of rare misses, so the bar is binomial: at most 2 misses of 200 (P(>= 3) = 4e-4)
    assert e["clip_found"] > 0.989
    assert e["clip_rms"] < 0.122, e["clip_rms"]



def test_numba_kernels_match_numpy_reference(snr10_images):
    from granmri.tracers import _kernels as K
    from granmri.tracers.location import _photometry_numpy, _weighted_centroid_numpy

    img, _, r, c = snr10_images[2]
    sig = img.astype(np.float64) - np.median(img)
    r0 = np.rint(r).astype(np.int64)
    c0 = np.rint(c).astype(np.int64)
    r0[:3] = [0, 255, 3]  # spots at the image edge: outside pixels count as zero in both
    for args in ((1.7, 6, 20, 1e-3, 0.0), (1.2, 4, 1, 1e-3, 0.0), (2.0, 7, 50, 1e-6, 0.0), (0.8, 5, 20, 1e-3, 2.4)):
        a = K.weighted_centroid(sig, r0, c0, *args)
        b = _weighted_centroid_numpy(sig, r0, c0, *args)
        np.testing.assert_allclose(a, b, atol=1e-9)
    # float starting points (the ring polish starts from the Gaussian result)
    a = K.weighted_centroid(sig, r0 + 0.3, c0 - 0.4, 0.8, 5, 20, 1e-3, 2.4)
    b = _weighted_centroid_numpy(sig, r0 + 0.3, c0 - 0.4, 0.8, 5, 20, 1e-3, 2.4)
    np.testing.assert_allclose(a, b, atol=1e-9)
    rf, cf = r + 0.3, c - 0.2
    for rad in (1.5, 2.9, 3.0):
        np.testing.assert_allclose(K.photometry(sig, rf, cf, rad), _photometry_numpy(sig, rf, cf, rad), atol=1e-8)
    from scipy import ndimage

    from granmri.tracers.location import _local_maxima_numpy

    sm = ndimage.gaussian_filter(sig, 1.0).astype(np.float32)
    sm[10:13, 20:23] = sm.max()  # a plateau: every pixel of it is a (tied) maximum in both
    for half in (1, 2, 3):
        a = K.local_maxima(sm, np.float32(0.05), half)
        b = _local_maxima_numpy(sm, 0.05, half)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    # and locate gives the same table with either engine (to the float32 rounding of the
    # detection smoothing, whose peak height is the mean-shift kernels' signal column)
    for kernel in ("gauss", "ring", "fit"):
        a, b = locate(img, engine="numba", kernel=kernel), locate(img, engine="numpy", kernel=kernel)
        np.testing.assert_allclose(a.to_numpy(), b.to_numpy(), atol=1e-6)


def ring_polish_gain(seed, n_images=4):
    """RMS radial error (px) of the Gaussian centroid and of the ring-polished one on the
    same SNR-10 images (200 isolated paper seeds per 256 x 256 image), and their ratio.
    Also used by benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    imgs = []
    for _ in range(n_images):
        r, c = _isolated_spots(rng, 200)
        clean = draw_tracers((256, 256), r, c, 0.5 * PAPER_DIAMETER_PX, 1.0, psf_sigma_px=0.64)
        imgs.append((add_rician_noise(clean, 0.1, rng), r, c))
    rms = {}
    for kernel in ("gauss", "ring"):
        e = []
        for img, r, c in imgs:
            m, rr, cc, _ = _match(locate(img, PAPER_DIAMETER_PX, kernel=kernel), r, c)
            e.append(np.hypot(m["y_px"] - rr, m["x_px"] - cc))
        rms[kernel] = float(np.sqrt(np.mean(np.concatenate(e) ** 2)))
    return rms["gauss"], rms["ring"], rms["ring"] / rms["gauss"]


@pytest.mark.parametrize("seed", [21])
def test_ring_polish_gains_what_it_claims(seed):
    """The ring (matched-filter) polish lowers the error of the Gaussian centroid on the
    same images: ratio 0.926 +- 0.010 over 10 seeds (docs/test-tolerances.md row "ring
    polish gain"), bar at mean + 4 sigma = 0.967; with the polish dropped the ratio is 1.
    The ring RMS itself: 0.0866 +- 0.0020 px, bar 0.095 px (the Gaussian alone: 0.0936)."""
    gauss, ring, ratio = ring_polish_gain(seed)
    assert ratio < 0.967, (gauss, ring)
    assert ring < 0.095


# --- issue 12 items 2 and 3: spots of every family, measured by locate -------------------
# An independent generator: Gaussian spots integrated exactly over each pixel (erf), discs
# and ellipses drawn as anti-aliased sharp shapes on a 5x finer grid, blurred there by the
# PSF and averaged over each pixel; optional +-30 % coil sensitivity and dark-on-bright.

from scipy import ndimage as _ndi  # noqa: E402
from scipy.special import erf as _erf  # noqa: E402

FAMILIES = {  # name: (kind, size px, psf px, varying background, invert)
    "gauss1": ("gauss", 1.0, 0.0, False, False),
    "gauss3": ("gauss", 3.0, 0.0, False, False),
    "disc3": ("disc", 3.0, 0.64, False, False),
    "disc15": ("disc", 15.0, 0.64, False, False),
    "ellipse": ("ellipse", 6.0, 0.64, False, False),
    "ellipse_bg_invert": ("ellipse", 6.0, 0.64, True, True),
}


def _spread_points(rng, n, shape, sep, margin):
    pts = np.empty((0, 2))
    for p in rng.uniform(margin, np.array(shape) - margin, (40 * n, 2)):
        if len(pts) == 0 or np.min(np.sum((pts - p) ** 2, axis=1)) > sep * sep:
            pts = np.vstack([pts, p])
        if len(pts) == n:
            break
    return pts


def family_image(rng, family, snr, shape=(192, 192), n=200):
    """(image, rows, cols) of one family; SNR = the drawn peak contrast over the Gaussian noise."""
    kind, size, psf, varying, invert = FAMILIES[family]
    ext = 3.0 * size if kind == "gauss" else 0.5 * size * 1.25 + 3.0 * psf
    pts = _spread_points(rng, n, shape, max(12.0, 2 * ext + 4), ext + 5)
    H, W = shape
    img = np.zeros(shape)
    if kind == "gauss":
        s2 = np.sqrt(2.0) * size
        yy, xx = np.arange(H), np.arange(W)
        for py, px in pts:  # exact pixel integrals of a Gaussian of peak 1
            gy = 0.5 * (_erf((yy + 0.5 - py) / s2) - _erf((yy - 0.5 - py) / s2)) * np.sqrt(2 * np.pi) * size
            gx = 0.5 * (_erf((xx + 0.5 - px) / s2) - _erf((xx - 0.5 - px) / s2)) * np.sqrt(2 * np.pi) * size
            img += np.outer(gy, gx)
    else:
        k = 5
        fine = np.zeros((H * k, W * k))
        f = (np.arange(k) + 0.5) / k - 0.5
        box = int(np.ceil(ext + 2))
        for py, px in pts:
            rb, cb = int(round(py)), int(round(px))
            Y, X = np.meshgrid(((rb + np.arange(-box, box + 1))[:, None] + f).ravel() - py,
                               ((cb + np.arange(-box, box + 1))[:, None] + f).ravel() - px, indexing="ij")
            asp = rng.uniform(1.0, 1.5) if kind == "ellipse" else 1.0
            th = rng.uniform(0, np.pi)
            a, b = 0.5 * size * np.sqrt(asp), 0.5 * size / np.sqrt(asp)
            u, w = np.cos(th) * X + np.sin(th) * Y, -np.sin(th) * X + np.cos(th) * Y
            q = np.hypot(u / a, w / b)
            grad = np.hypot(u / a ** 2, w / b ** 2) / np.maximum(q, 1e-9)
            fine[(rb - box) * k:(rb + box + 1) * k, (cb - box) * k:(cb + box + 1) * k] += \
                np.clip(0.5 - (q - 1) / np.maximum(grad, 1e-9) * k, 0, 1)
        img = _ndi.gaussian_filter(fine, psf * k, mode="constant").reshape(H, k, W, k).mean(axis=(1, 3))
    sens = 1.0
    if varying:
        yy, xx = np.mgrid[0:H, 0:W]
        sens = 1.0 + 0.3 * np.sin(2 * np.pi * xx / (1.3 * W) + 0.7) * np.cos(2 * np.pi * yy / (1.7 * H) + 0.3)
    img = sens * ((2.0 - img) if invert else (0.3 + img))
    return img + rng.normal(0, 1.0 / snr, shape), pts[:, 0], pts[:, 1]


def family_errors(seed, family, snr=10.0):
    """locate with no setting on one image of ``family``: dict of rms (radial, px), found,
    false, mean error (y, x) and its standard error, and the mean x error for true
    fractional x positions in (0.1, 0.4) and (0.6, 0.9) with their standard errors.
    Also used to measure the seed spread behind the tolerances below."""
    rng = np.random.default_rng(seed)
    img, r, c = family_image(rng, family, snr)
    df = locate(img, invert=FAMILIES[family][4])
    m, rr, cc, ok = _match(df, r, c, tol=2.0)
    ey, ex = m["y_px"].to_numpy() - rr, m["x_px"].to_numpy() - cc
    n = ey.size
    fr = cc % 1
    lo, hi = (fr > 0.1) & (fr < 0.4), (fr > 0.6) & (fr < 0.9)
    return dict(rms=float(np.sqrt(np.mean(ey ** 2 + ex ** 2))), found=np.unique(np.c_[rr, cc], axis=0).shape[0] / r.size,
                false=int((~ok).sum()), n=r.size, bias=(ey.mean(), ex.mean()), se=(ey.std() / np.sqrt(n), ex.std() / np.sqrt(n)),
                frac=(ex[lo].mean(), ex[lo].std() / np.sqrt(lo.sum()), ex[hi].mean(), ex[hi].std() / np.sqrt(hi.sum())),
                profile=(df.attrs["profile_radius_px"], df.attrs["profile_sigma_px"]))


# RMS bars (px) at SNR 10: mean + 4 sd of the radial RMS over seeds 0..9 (measured with
# family_errors; mean +- sd, largest): gauss1 0.1234 +- 0.0057 (0.1345), gauss3 0.1118 +-
# 0.0082 (0.1231), disc3 0.1172 +- 0.0045 (0.1233), disc15 0.0469 +- 0.0040 (0.0545),
# ellipse 0.0769 +- 0.0049 (0.0828), ellipse_bg_invert 0.0828 +- 0.0052 (0.0900).  Every
# seed found every spot; at most 1 false detection (disc3, ellipse_bg_invert); the largest
# |mean error| / standard error over the seeds 2.2, in a half of the pixel 2.5.
# Re-derived after the measured detection bar and the faster kernels (evening session of
# 2026-12-19): every mean and sd within 0.0002 px of these, every spot found, at most 1
# false detection; the bars stand.
# gauss1 0.146 and disc15 0.063 were wider than their bounds 0.1456, 0.06284 (tolC).
RMS_BAR = {"gauss1": 0.145, "gauss3": 0.144, "disc3": 0.135, "disc15": 0.0628, "ellipse": 0.096,
           "ellipse_bg_invert": 0.103}


FAMILY_SEED = 3  # the image seed of the test below; the benchmark varies it over 0..9


@pytest.mark.parametrize("family", list(FAMILIES))
def test_locate_measures_every_spot_family_without_bias(family):
    """No setting given: Gaussian spots (sigma 1, 3 px), discs of 3 and 15 px through a PSF,
    ellipses of aspect 1-1.5 at random orientation, and dark ellipses on a +-30 % bright
    background (invert=True): every spot found, no false one, the RMS within its measured
    bar, and no bias: the mean error and the mean error at fractional positions in either
    half of the pixel are within 4 standard errors of 0 (no pull to pixel centres).
    docs/test-tolerances.md rows "spot family <family> at SNR 10 ..."."""
    e = family_errors(FAMILY_SEED, family)
    assert e["found"] >= 0.99 and e["false"] <= max(1, 0.01 * e["n"]), e
    assert e["rms"] < RMS_BAR[family], e
    for b, se in zip(e["bias"], e["se"]):
        assert abs(b) < 4 * se, e
    lo, se_lo, hi, se_hi = e["frac"]
    assert abs(lo) < 4 * se_lo and abs(hi) < 4 * se_hi, e


# Detection at SNR 3 of the smallest spots (issue 12 item 3), three images pooled: over
# seeds 0..29 (images 3 s, 3 s + 1, 3 s + 2) gauss1 finds 0.948 +- 0.014 (lowest 0.918)
# with 0.77 +- 0.44 % false detections, disc3 0.987 +- 0.005 (lowest 0.975) with 0.45 +-
# 0.34 % (locdet: noise maxima counted where a detection can be one, the bar at 0.9 %
# expected noise maxima, the hard core of the confident spots; before, over seeds 0..9:
# 0.898 +- 0.024 with 0.72 % and 0.970 +- 0.013 with 0.78 %; trackpy at its best over 80
# of the benchmark's images: 0.909 and 0.977 at <= 1 % false, granmri there 0.954 and
# 0.987 at 0.72 and 0.51 %).  Bars: found at least mean - 4 sd, false at most mean + 4 sd
# (gauss1's false bound 0.0254 is about its former bar 0.0255, kept).
SNR3_BARS = {"gauss1": (0.892, 0.0255), "disc3": (0.966, 0.0182)}


@pytest.mark.parametrize("family", list(SNR3_BARS))
def test_locate_detects_faint_small_spots(family, seed=1):
    """At SNR 3 the detection bar is measured from the image (background and noise outside
    the candidates, expected noise maxima at most 0.9 % of the detections): most of the
    faint 1-px spots found, few false ones.  docs/test-tolerances.md rows "spot family
    <family> at SNR 3 ..." (seeds 0..9)."""
    es = [family_errors(3 * seed + k, family, snr=3.0) for k in range(3)]
    found = np.mean([e["found"] for e in es])
    false = sum(e["false"] for e in es) / sum(e["n"] for e in es)
    bar_found, bar_false = SNR3_BARS[family]
    assert found >= bar_found and false <= bar_false, (found, false)


def test_measure_profile_retries_at_half_a_scale_that_isolates_no_spot():
    """A scale 2.5x too large (rms 2.5 px for spots of 1 px on an 8-px lattice: stacking
    radius 9.5 px, beyond the spacing) isolates no spot: None without ``retry``; with it
    the profile is stacked at half the scale (radius 5.75 px), says so
    (``stack_rms_px`` 1.25) and measures the spots' rms (1 px; noise-free, the
    neighbours' tails within the radius: 0.956)."""
    from granmri.tracers import measure_profile

    yy, xx = np.mgrid[:64, :64]
    g = np.arange(8, 57, 8.0) + 0.3
    pts = [(y, x) for y in g for x in g]
    sig = sum(10.0 * np.exp(-((yy - y) ** 2 + (xx - x) ** 2) / 2.0) for y, x in pts)
    r, c = np.array(pts).T
    assert measure_profile(sig, r, c, 2.5) is None
    p = measure_profile(sig, r, c, 2.5, retry=True)
    assert p is not None and p.stack_rms_px == 1.25 and p.n_spots == 49
    assert p.rms_px == pytest.approx(1.0, abs=0.06)
    assert measure_profile(sig, r, c, 1.0).stack_rms_px == 1.0  # isolated at the first scale: no retry


def test_an_unmeasured_profile_is_the_scales_gaussian_and_warns_only_for_a_dense_field():
    """Where no profile is measured locate uses a Gaussian of the scale it has (the
    autocorrelation's or the diameter's), n_spots 0.  Candidates of which none is
    isolated at the scales tried (a 3-px lattice at rms 1 and 0.5 px: stacking radii 5
    and 3.5 px) give a RuntimeWarning naming them (a field denser than the scales
    resolve); fewer than 3 candidates (a sparse slice), isolated ones, or a few crowded
    about one spot among sparse ones (noise candidates converged on it), none."""
    import warnings

    from granmri.tracers.location import _unmeasured_profile

    g = np.arange(8.0, 57.0, 3.0)
    r, c = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    with pytest.warns(RuntimeWarning, match=r"no 3 of the 289 candidates .* \(rms 1 px and 0.5 px\)"):
        p = _unmeasured_profile(r, c, 1.0, (64, 64), True)
    assert (p.radius_px, p.sigma_px, p.n_spots) == (0.0, 1.0, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _unmeasured_profile(r[:2], c[:2], 1.2, (64, 64), True).sigma_px == 1.2
        iso_r, iso_c = np.array([12.0, 12.0, 50.0]), np.array([12.0, 50.0, 30.0])  # isolated: the fit failed
        assert _unmeasured_profile(iso_r, iso_c, 1.0, (64, 64), True).n_spots == 0
        few_r, few_c = np.r_[iso_r, 30.0, 30.2, 30.1, 45.0], np.r_[iso_c, 30.0, 30.1, 29.9, 10.0]
        assert _unmeasured_profile(few_r, few_c, 1.0, (64, 64), True).n_spots == 0


def test_locate_measures_the_profile():
    """The fitted profile names the spot: a Gaussian of sigma 3 px has a per-axis rms radius
    of 3 px (the disc part at most the blur), a disc of 15 px through a 0.64 px PSF a
    radius of 7.5 px and an edge blur of about the PSF plus the pixel (sqrt(0.64^2 + 1/12)).
    Rows "spot family gauss3 at SNR 10: profile ..." and "spot family disc15 at SNR 10:
    profile ..." of docs/test-tolerances.md (profile_errors, seeds 0-9)."""
    R, s, rms = profile_errors(1, "gauss3")
    assert abs(rms - 3.0) < PROFILE_BARS["gauss3_rms"] and R < s, (R, s)
    R, s, rms = profile_errors(1, "disc15")
    assert abs(R - 7.5) < PROFILE_BARS["disc15_R"] and 0.68 < s < 0.75, (R, s)


PROFILE_BARS = {"gauss3_rms": 0.15, "disc15_R": 0.05}  # 4-sigma bounds (were 0.15, 0.2; blur 0.55-0.95)


def profile_errors(seed, family):
    """(disc radius px, edge blur px, per-axis rms radius px) of the profile locate fits
    on one SNR-10 image of ``family`` (family_errors' image, rng seed ``seed``).  Also
    used by benchmarks/bench_test_tolerances.py."""
    from granmri.tracers import SpotProfile

    R, s = family_errors(seed, family)["profile"]
    return float(R), float(s), float(SpotProfile(R, s).rms_px)


def test_invert_locates_dark_spots_as_their_bright_twins():
    """invert=True on the negated image gives the bright image's table."""
    rng = np.random.default_rng(4)
    img, r, c = family_image(rng, "disc3", 10.0)
    a = locate(img)
    b = locate(5.0 - img, invert=True)
    np.testing.assert_allclose(a[["x_px", "y_px"]].to_numpy(), b[["x_px", "y_px"]].to_numpy(), atol=1e-9)


def artificial_style_image(rng, noise, n=120, shape=(256, 256), size=1.6, sep=14.0, bitdepth=12):
    """Spots as trackpy.artificial.draw_spots draws them, written here independently:
    max_value exp(-d^2 / size^2) evaluated at pixel centres in a box of 4 size around each
    centre, truncated to integers, on uniform integer noise 0..noise, clipped to the bit
    depth.  Noise-free it is pixel-identical to draw_spots on the same points (seeds 0-2;
    printed by ``benchmarks/bench_tracers.py``, where trackpy is installed)."""
    pts = _spread_points(rng, n, shape, sep, 8.0)
    top = 2 ** bitdepth - 1
    img = rng.integers(0, noise + 1, shape).astype(np.int64)
    m = 4 * size
    for py, px in pts:
        ys = np.arange(max(int(np.floor(py - m / 2)), 0), min(int(np.ceil(py + m / 2 + 1)), shape[0]))
        xs = np.arange(max(int(np.floor(px - m / 2)), 0), min(int(np.ceil(px + m / 2 + 1)), shape[1]))
        d2 = ((ys[:, None] - py) ** 2 + (xs[None, :] - px) ** 2) / size ** 2
        img[np.ix_(ys, xs)] += (top * np.exp(-d2)).astype(np.int64)
    return np.clip(img, 0, top).astype(np.uint16), pts[:, 0], pts[:, 1]


TRACKPY_SEED = 0  # the image seed offset of the test below; the benchmark varies it over 0..9


def test_locate_on_trackpy_artificial_style_spots():
    """The peer's synthetic spots (issue 12: locate(img, 7) gave 0.54/0.46/0.61 px RMS and
    found 84 % at noise 2400, where trackpy.locate(img, 7) gives 0.038/0.104/0.238 px and
    finds all): now at or below trackpy's RMS, every spot found, no false detection.
    Over seeds 0..9 of artificial_style_errors (both diameters; docs/test-tolerances.md rows
    "trackpy-style spots ..."): RMS 0.0318 +- 0.0012 px (noise 400), 0.0996 +- 0.0045
    (1200), 0.2236 +- 0.014 (2400; seed 9: 0.2529, the RMS of 120 spots scatters by
    RMS / sqrt(240) = 0.014); bars mean + 4 sd, the smaller of the two diameters' bounds
    (0.036, 0.117, 0.273; were 0.118 and 0.278 against bounds 0.1176 and 0.2735, tolC).
    Over seeds 0..29 the noise-400 bar 0.036 failed (0.0363, seed 19): the bars are now the
    30-seed bounds 0.038, 0.116, 0.264 (RMS 0.0320 +- 0.0016, 0.1003 +- 0.0039, 0.2210 +-
    0.011).  The mean stays below trackpy's at 1200 and 2400."""
    bars = {400: 0.038, 1200: 0.116, 2400: 0.264}
    for (noise, d), (rms, found, false) in artificial_style_errors(TRACKPY_SEED).items():
        assert rms < bars[noise], (noise, d, rms)
        assert found >= 0.99 and false <= 1, (noise, d, found, false)


def artificial_style_errors(seed):
    """{(noise, diameter): (radial RMS px, found fraction, false detections)} of locate on
    artificial_style_image at noise 400, 1200, 2400 (image rng seed noise + seed), diameter
    None and 7."""
    out = {}
    for noise in (400, 1200, 2400):
        img, r, c = artificial_style_image(np.random.default_rng(noise + seed), noise)
        for d in (None, 7):
            df = locate(img, d)
            m, rr, cc, ok = _match(df, r, c, tol=2.0)
            rms = float(np.sqrt(np.mean((m["y_px"] - rr) ** 2 + (m["x_px"] - cc) ** 2)))
            out[(noise, d)] = (rms, ok.sum() / r.size, int((~ok).sum()))
    return out


def test_fit_kernels_match_numpy_reference():
    """The spot fit and the profile fit: numba kernels against their numpy references."""
    from granmri.tracers import _spot_kernels as K
    from granmri.tracers.location import SpotProfile, _fit_disc_profile, _fit_spots_numpy, _template_tables

    rng = np.random.default_rng(6)
    img, r, c = family_image(rng, "ellipse", 10.0, shape=(96, 96), n=30)
    sig = img - 0.3
    r0, c0 = r + rng.uniform(-0.5, 0.5, r.size), c + rng.uniform(-0.5, 0.5, r.size)
    r0[:2], c0[:2] = [1.0, 94.6], [50.0, 2.2]  # windows cut by the image border
    for prof, fit_size, it in ((SpotProfile(2.9, 0.8), True, 10), (SpotProfile(0.0, 1.6), False, 3),
                               (SpotProfile(2.9, 0.8), True, 1)):
        tabs = _template_tables(prof)
        a = K.fit_spots(sig, r0, c0, *tabs, fit_size, 0.5, 2.0, it, 1e-4, 1.0)
        b = _fit_spots_numpy(sig, r0, c0, *tabs, fit_size, 0.5, 2.0, it, 1e-4, 1.0)
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)  # the border start diverges (n_iter -1)
    # the starting-significance cut: skipped spots (iterations -2) in both
    tabs = _template_tables(SpotProfile(2.9, 0.8))
    a = K.fit_spots(sig, r0, c0, *tabs, True, 0.5, 2.0, 10, 1e-4, 1.0, 2.0)
    b = _fit_spots_numpy(sig, r0, c0, *tabs, True, 0.5, 2.0, 10, 1e-4, 1.0, 2.0)
    fitted = a[:, 6] >= 0
    assert 0 < (a[:, 6] == -2).sum() < r.size, a[:, 6]
    np.testing.assert_array_equal(a[:, 6] == -2, b[:, 6] == -2)
    np.testing.assert_allclose(a[fitted], b[fitted], rtol=1e-5, atol=1e-6)
    # a skipped spot's matched filter and free significance: the start's window sums (reused)
    skipped = a[:, 6] == -2
    np.testing.assert_allclose(a[skipped], b[skipped], rtol=1e-9, atol=1e-12)
    # the radial bins of the profile measurement, the axis autocorrelation, the smoothing
    from granmri.tracers.location import _axis_autocorrelation_numpy, _radial_bins_numpy

    for got, want in zip(K.radial_bins(sig, r[5:15], c[5:15], 6, 5.7, 0.2),
                         _radial_bins_numpy(sig, r[5:15], c[5:15], 6, 5.7, 0.2)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    s32 = (sig - sig.mean()).astype(np.float32)
    lags = np.array([0, 1, 2, 7, 31], dtype=np.int64)
    np.testing.assert_allclose(K.axis_autocorrelation(s32, lags), _axis_autocorrelation_numpy(s32, lags),
                               rtol=1e-5, atol=1e-7 * float((s32 ** 2).mean()))
    for sd in (0.7, 1.0, 2.6):  # scipy is the reference; float32 sums
        np.testing.assert_allclose(K.gaussian_smooth(s32[:, :90], sd, 3.0),
                                   _ndi.gaussian_filter(s32[:, :90], sd, mode="nearest", truncate=3.0), atol=1e-6)
    a, b = profile_fit_kernels(rng)
    np.testing.assert_allclose(a, b, rtol=1e-5)
    # row "profile fit kernel (40 bins, noise 0.01) ..." of docs/test-tolerances.md
    assert abs(a[0] - 3.0) < 0.026 and abs(a[1] - 0.7) < 0.024  # 4-sigma bounds (were 0.05)


def profile_fit_kernels(rng):
    """The disc-profile fit (numba kernel, numpy reference) of a noisy radial profile (radius
    3 px, edge 0.7 px, noise 0.01 in 40 bins, random weights): the two fitted parameter
    arrays (radius, edge, ...)."""
    from granmri.tracers import _spot_kernels as K
    from granmri.tracers.location import _fit_disc_profile, disc_profile

    rb = np.linspace(0.05, 8, 40)
    v = 0.1 + 2.0 * disc_profile(rb, 3.0, 0.7) + rng.normal(0, 0.01, rb.size)
    w = rng.uniform(1, 3, rb.size)
    return K.fit_profile(rb, v, w * w, 2.0, 1.0, 20), _fit_disc_profile(rb, v, w, 2.0, 1.0, iterations=20)


def test_outside_pixels_kernel_matches_numpy_reference():
    """The background pixels outside the candidates' windows: numba kernel against numpy."""
    from granmri.tracers import _spot_kernels as K
    from granmri.tracers.location import _outside_pixels_numpy

    rng = np.random.default_rng(3)
    sig = rng.normal(size=(61, 47))
    r, c = rng.uniform(-2, 62, 25), rng.uniform(-2, 48, 25)  # some centres off the image
    for radius, step in ((3.5, 2), (6.2, 1), (0.5, 3)):
        a, na = K.outside_pixels(sig, r, c, radius, step)
        b, nb = _outside_pixels_numpy(sig, r, c, radius, step)
        assert na == nb
        np.testing.assert_array_equal(a, b)


def test_surface_and_robust_stats_kernels_match_numpy_reference():
    """The robust quadratic surface (background and sensitivity) and the robust
    background statistics: numba kernels against their numpy references."""
    from granmri.tracers import _spot_kernels as K
    from granmri.tracers.location import _quadratic_surface_numpy, _robust_stats_numpy

    rng = np.random.default_rng(8)
    x, y, v, ok = surface_points(rng)
    a, ga = K.quadratic_surface(x, y, v, ok, 30)
    b, gb = _quadratic_surface_numpy(x, y, v, ok, 30)
    assert ga and gb
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    # row "robust quadratic surface (80 points, noise 0.01) ..." of docs/test-tolerances.md
    np.testing.assert_allclose(a[[0, 1, 5]], [0.3, 0.2, -0.1], atol=0.013)  # 4-sigma bound (was 0.02)
    assert not K.quadratic_surface(x, y, v, ok, 90)[1] and not _quadratic_surface_numpy(x, y, v, ok, 90)[1]
    sub = np.concatenate([rng.rayleigh(1.0, 5000), rng.uniform(5, 9, 300)])  # a Rayleigh floor and spots
    probe = sub[::4]
    np.testing.assert_allclose(K.robust_stats(sub, probe), _robust_stats_numpy(sub, probe), rtol=1e-9)


def surface_points(rng):
    """80 points (x, y in -1..1) of the surface 0.3 + 0.2 x - 0.1 y^2 with noise 0.01, four of
    them outliers (+1), about 10 % masked: (x, y, v, ok)."""
    x, y = rng.uniform(-1, 1, 80), rng.uniform(-1, 1, 80)
    v = 0.3 + 0.2 * x - 0.1 * y * y + rng.normal(0, 0.01, 80)
    v[:4] += 1.0  # outliers, dropped by the second fit
    ok = rng.uniform(size=80) > 0.1
    return x, y, v, ok


def surface_fit_error(seed):
    """Largest |coefficient - truth| of the constant, x and y^2 terms of the robust quadratic
    surface (numba kernel) fitted to surface_points(rng seed ``seed``).  Also used by
    benchmarks/bench_test_tolerances.py."""
    from granmri.tracers import _spot_kernels as K

    a, _ = K.quadratic_surface(*surface_points(np.random.default_rng(seed)), 30)
    return float(np.max(np.abs(a[[0, 1, 5]] - [0.3, 0.2, -0.1])))


def profile_fit_error(seed):
    """(|radius - 3|, |edge - 0.7|) px of the disc-profile fit kernel on profile_fit_kernels'
    noisy profile (rng seed ``seed``).  Also used by benchmarks/bench_test_tolerances.py."""
    a, _ = profile_fit_kernels(np.random.default_rng(seed))
    return float(abs(a[0] - 3.0)), float(abs(a[1] - 0.7))


def test_expected_noise_detections_match_noise_images():
    """The adaptive bar's model of false detections (the Euler-characteristic density of
    the matched filter's Gaussian field) against locate on images of pure Gaussian noise
    at a fixed bar: 2.9 and 0.95 detections per 256 x 256 image at bars 4.0 and 4.3 for a
    Gaussian template of 1 px (model 2.76, 0.85); the count within 4 Poisson sigma plus
    20 % (the model's error) of the model.  docs/test-tolerances.md rows "noise
    detections ..." (tolC, seeds 0..9): n / e is 1.10 +- 0.11 at 4.0 and 1.18 +- 0.13 at
    4.3 (the Euler characteristic counts maxima minus saddles, fewer than the maxima at
    these bars), so the model reads 10-18 % low, more than the 10 % this bar allowed; the
    Poisson pulls (n - e) / sqrt(e) scatter by 0.98 and 0.64."""
    for u, (n, e) in noise_detection_counts(NOISE_SEED).items():
        assert abs(n - e) < 4 * np.sqrt(e) + 0.2 * e, (u, n, e)


def test_rayleigh_tail_of_the_matched_filter():
    """The saddlepoint tail of a matched filter on the Rayleigh floor of a magnitude image
    (the adaptive bar's noise model there): one pixel against the closed form
    exp(-(mu + sd y)^2 / 2) within 1 % at y = 3-5 (the approximation's error: 0.4-0.7 %),
    five pixels against 4e5 Monte Carlo sums at y = 3 within 4 binomial sigma (5.4 % of
    its 0.0034); the level and noise robust_background measures on a unit Rayleigh floor
    (4e6 pixels: standard errors 3e-4) are the constants the model takes (1.24788,
    0.64520, below the true 1.2533 and 0.6551); the numba kernel matches this numpy
    reference."""
    from granmri.tracers.location import (_RAYLEIGH_MEAN, _RAYLEIGH_ROBUST_LEVEL, _RAYLEIGH_ROBUST_SD,
                                          _RAYLEIGH_SD, _rayleigh_sum_tail, _robust_stats)

    y = np.array([3.0, 4.0, 5.0])
    exact = np.exp(-0.5 * (_RAYLEIGH_MEAN + _RAYLEIGH_SD * y) ** 2)
    np.testing.assert_allclose(_rayleigh_sum_tail(np.array([1.0]), y), exact, rtol=0.01)
    rng = np.random.default_rng(0)
    k = np.array([1.0, 0.6, 0.6, 0.6, 0.6])
    k /= np.sqrt((k * k).sum())
    sums = ((np.sqrt(-2.0 * np.log(rng.random((400_000, 5)))) - _RAYLEIGH_MEAN) / _RAYLEIGH_SD) @ k
    p_mc = (sums > 3.0).mean()
    assert abs(_rayleigh_sum_tail(k, 3.0)[0] - p_mc) < 4.0 * np.sqrt(p_mc / 4e5), p_mc
    from granmri.tracers._kernels import rayleigh_sum_tail  # the numba kernel against this reference

    kk, nn, yy = np.array([0.5, 0.3, 0.1]), np.array([1.0, 4.0, 8.0]), np.array([3.0, 4.5, 6.0, 9.0])
    kk /= np.sqrt((nn * kk * kk).sum())
    np.testing.assert_allclose(rayleigh_sum_tail(kk, nn, yy, _RAYLEIGH_MEAN, _RAYLEIGH_SD, 30),
                               _rayleigh_sum_tail(kk, yy, nn), rtol=1e-6)
    level, noise, _ = _robust_stats(np.sqrt(-2.0 * np.log(rng.random(4_000_000))))
    assert abs(level - _RAYLEIGH_ROBUST_LEVEL) < 1.2e-3 and abs(noise - _RAYLEIGH_ROBUST_SD) < 1.2e-3


def test_expected_noise_detections_on_a_rayleigh_floor():
    """The noise model on the Rayleigh floor of a magnitude image (blank Rician slices,
    Gaussian template of 1 px, fixed bar 4.5): the matched filter's tail there is far
    heavier than a Gaussian's (the Gaussian model expects 0.37 per 256 x 256 image, locate
    finds 4.5), and the saddlepoint model (3.78) reads low, as the Gaussian model does on
    Gaussian noise (it counts maxima minus saddles): n / e = 1.24 +- 0.14 over seeds 0..29
    of ten images (0.93-1.56; 1.16, 1.31, 1.10 at bars 4, 4.5, 5 on 30 images; the
    Gaussian model's n / e is 12.6).  Bar: n / e within its 4-sigma bounds, 0.67-1.81."""
    n, e, e_gauss = rayleigh_noise_counts(RAYLEIGH_SEED)
    assert 0.67 < n / e < 1.81, (n, e)
    assert n > 5.0 * e_gauss  # not the Gaussian model's count


RAYLEIGH_SEED = 3  # the noise seed of the test above; the benchmark varies it over 0..9


def rayleigh_noise_counts(seed, n_img=10):
    """(detections, the Rayleigh model's expected count, the Gaussian model's) of locate on
    ``n_img`` blank 256 x 256 Rician slices (rng seed ``seed``) at the fixed bar 4.5, a
    Gaussian template of 1 px, inside the edge margin (2 px).  Also used by
    benchmarks/bench_test_tolerances.py (rows "Rayleigh-floor noise detections ...")."""
    from granmri.tracers import SpotProfile
    from granmri.tracers.location import _false_detections, _pixel_kernel, _template_tables, _window_integrals

    p = SpotProfile(0.0, 1.0)
    tabs = _template_tables(p)
    kern = _pixel_kernel(tabs[0], tabs[2], tabs[3], tabs[4])
    rng = np.random.default_rng(seed)
    n = sum(len(locate(add_rician_noise(np.zeros((256, 256)), 0.1, rng), profile=p, min_snr=4.5))
            for _ in range(n_img))
    integrals = _window_integrals(p, tabs)
    return n, n_img * _false_detections(integrals, 4.5, 252 * 252, kern), \
        n_img * _false_detections(integrals, 4.5, 252 * 252)


def test_hard_core_of_spaced_spots_drops_the_fainter_neighbour():
    """Spots that keep a spacing (a jittered 12-px lattice of 400 confident spots, the
    separation 4 px) have a hard core of 0.75 times the 5 % quantile of their
    nearest-neighbour distances (the jitter +-1 px: 10-12 px, so 7.5-9 px), within which
    a fainter candidate (a noise maximum 6 px from a spot) is dropped and one 21 px from
    the nearest kept; random spots (Poisson, 400 in 256 x 256: neighbours down to 1 px) keep the
    separation and every candidate.  The nearest-distance kernel matches its k-d tree
    reference."""
    from granmri.tracers.location import _drop_within, _hard_core, _nearest_distances

    rng = np.random.default_rng(0)
    g = np.arange(10.0, 250.0, 12.0)
    r, c = (a.ravel() + rng.uniform(-1.0, 1.0, a.size) for a in np.meshgrid(g, g, indexing="ij"))
    r, c = np.r_[r, r[50] + 6.0, 253.0], np.r_[c, c[50], 253.0]  # a faint one 6 px from a spot, one 21 px
    snr = np.r_[np.full(r.size - 2, 8.0), 4.2, 4.2]
    core = _hard_core(r, c, snr >= 4.5, 4.0)
    kept = _drop_within(r, c, snr, np.ones(r.size, bool), core)
    assert 7.5 <= core <= 9.0 and not kept[-2] and kept[-1] and kept[:-2].all()
    rr, cc = rng.uniform(0, 256, 400), rng.uniform(0, 256, 400)
    assert _hard_core(rr, cc, np.ones(400, bool), 4.0) == 4.0
    np.testing.assert_allclose(_nearest_distances(rr, cc), _nearest_distances(rr, cc, "numpy"))
    assert np.isinf(_nearest_distances(rr[:1], cc[:1])).all()


NOISE_SEED = 5  # the noise seed of the test above; the benchmark varies it over 0..9


def noise_detection_counts(seed, n_img=30):
    """{bar u: (detections, expected)} of locate on ``n_img`` 256 x 256 images of unit normal
    noise (rng seed ``seed``) at the fixed bars 4.0 and 4.3, Gaussian template of 1 px, and
    the model's expected count (_false_detections inside the edge margin, d / 2 = 2 px).
    Also used by benchmarks/bench_test_tolerances.py (rows "noise detections ...")."""
    from granmri.tracers import SpotProfile
    from granmri.tracers.location import _false_detections, _window_integrals

    p = SpotProfile(0.0, 1.0)
    rng = np.random.default_rng(seed)
    imgs = [rng.normal(0, 1, (256, 256)) for _ in range(n_img)]
    return {u: (sum(len(locate(im, 4.0, profile=p, min_snr=u)) for im in imgs),
                n_img * _false_detections(_window_integrals(p), u, 252 * 252)) for u in (4.0, 4.3)}


def test_drop_close_kernel_matches_numpy_reference():
    """Close pairs (plateaus, two starts on one spot): the numba kernel against the k-d tree
    reference, with ties in the scores."""
    from granmri.tracers import _spot_kernels as K
    from granmri.tracers.location import _drop_close_numpy

    rng = np.random.default_rng(2)
    r, c = rng.uniform(0, 60, 300), rng.uniform(0, 60, 300)
    score = np.round(rng.uniform(0, 5, 300))  # many ties
    for sep in (0.5, 2.0, 4.5):
        a = K.drop_close(r, c, score, sep)
        b = _drop_close_numpy(r, c, score, sep)
        assert 0 < a.sum() < r.size
        np.testing.assert_array_equal(a, b)


def test_background_surface_interpolation_kernel_matches_numpy_reference():
    """The background surface's block medians and bilinear interpolation: numba kernels
    against numpy, and a smooth background recovered by the surface of block medians."""
    from granmri.tracers import _spot_kernels as K
    from granmri.tracers.location import _background_surface, _bilinear_numpy, _linear_index

    rng = np.random.default_rng(9)
    grid = rng.normal(size=(7, 9))
    iy, fy = _linear_index(np.linspace(-0.3, 6.4, 40), 7)
    ix, fx = _linear_index(np.linspace(0.0, 8.0, 33), 9)
    np.testing.assert_allclose(K.bilinear_rows_cols(grid, iy, fy, ix, fx), _bilinear_numpy(grid, iy, fy, ix, fx),
                               rtol=1e-12, atol=1e-12)
    smooth, img = smooth_background_image(rng)
    from granmri.tracers.location import _block_medians_numpy

    for shape, nb, bs in (((256, 256), (8, 8), (32, 32)), ((61, 47), (3, 2), (19, 23))):  # odd block sizes too
        x = rng.normal(size=shape)
        np.testing.assert_array_equal(K.block_medians(x, nb[0], bs[0], nb[1], bs[1]),
                                      _block_medians_numpy(x, nb[0], bs[0], nb[1], bs[1]))
    a = _background_surface(img, 0.0, 0.1, 32, "numba")
    b = _background_surface(img, 0.0, 0.1, 32, "numpy")
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    # row "background surface of block medians (256 x 256, noise 0.1) ..." of docs/test-tolerances.md
    assert _inner_rms(a - smooth) < 0.0136  # 4-sigma bound (was 0.03)
    assert np.isscalar(_background_surface(rng.normal(0, 0.1, (256, 256)), 0.0, 0.1, 32))  # flat: no surface


def smooth_background_image(rng):
    """A smooth background 0.5 sin(x / 70) + 0.3 cos(y / 90) on 256 x 256 pixels and the same
    with normal noise of sd 0.1: (smooth, noisy)."""
    yy, xx = np.mgrid[0:256, 0:256]
    smooth = 0.5 * np.sin(xx / 70.0) + 0.3 * np.cos(yy / 90.0)
    return smooth, smooth + rng.normal(0, 0.1, smooth.shape)


def _inner_rms(d):
    return float(np.sqrt(np.mean(d[16:-16, 16:-16] ** 2)))  # bilinear between block centres


def background_surface_rms(seed):
    """RMS (in the inner part, between block centres) of the background surface of 32-px
    block medians minus the smooth background of smooth_background_image (rng seed
    ``seed``).  Also used by benchmarks/bench_test_tolerances.py."""
    from granmri.tracers.location import _background_surface

    smooth, img = smooth_background_image(np.random.default_rng(seed))
    return _inner_rms(_background_surface(img, 0.0, 0.1, 32, "numba") - smooth)
