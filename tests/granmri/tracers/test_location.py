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


@pytest.fixture(scope="module")
def snr10_images():
    rng = np.random.default_rng(10)
    out = []
    for _ in range(4):
        r, c = _isolated_spots(rng, 200)
        clean = draw_tracers((256, 256), r, c, 0.5 * PAPER_DIAMETER_PX, 1.0, psf_sigma_px=0.64)
        out.append((add_rician_noise(clean, 0.1, rng), clean, r, c))
    return out


def test_locate_snr10_rms_error_below_0p1_px(snr10_images):
    errs, found, total = [], 0, 0
    for img, _, r, c in snr10_images:
        df = locate(img, PAPER_DIAMETER_PX)
        m, rr, cc, ok = _match(df, r, c)
        errs.append(np.hypot(m["y_px"] - rr, m["x_px"] - cc))
        found += ok.sum()
        total += r.size
    e = np.concatenate(errs)
    rms = np.sqrt(np.mean(e ** 2))
    assert rms <= 0.1, rms  # radial RMS error, px (the bar)
    assert found >= 0.99 * total  # every isolated seed at SNR 10 is found
    # and no false detections far from any tracer
    assert sum(len(locate(img)) for img, *_ in snr10_images) <= total * 1.01


def test_locate_no_subpixel_bias(snr10_images):
    frac = []
    for img, _, r, c in snr10_images:
        m, rr, cc, _ = _match(locate(img), r, c)
        frac.append(np.r_[m["x_px"].to_numpy() % 1, m["y_px"].to_numpy() % 1])
    frac = np.concatenate(frac)
    counts = np.histogram(frac, bins=10, range=(0, 1))[0]
    # flat within Poisson error: chi-square test at the 1 % level
    assert chisquare(counts).pvalue > 0.01, counts
    # and the error does not depend on the true fractional position (no pull to pixel centres)
    errs, fr = [], []
    for img, _, r, c in snr10_images:
        m, rr, cc, _ = _match(locate(img), r, c)
        errs.append(m["x_px"].to_numpy() - cc)
        fr.append(cc % 1)
    errs, fr = np.concatenate(errs), np.concatenate(fr)
    lo, hi = errs[(fr > 0.1) & (fr < 0.4)].mean(), errs[(fr > 0.6) & (fr < 0.9)].mean()
    assert abs(lo) < 0.02 and abs(hi) < 0.02, (lo, hi)


def test_locate_pixel_size_and_columns(snr10_images):
    img, _, r, c = snr10_images[0]
    df = locate(img, pixel_size=PX)
    assert list(df.columns) == ["x_px", "y_px", "mass", "size", "signal", "x_image", "y_image"]
    np.testing.assert_allclose(df["x_image"], df["x_px"] * PX)
    np.testing.assert_allclose(df["y_image"], df["y_px"] * PX)
    # mass: the integrated disc brightness, ~ pi R^2 (amplitude 1) minus what the PSF spills
    R = 0.5 * PAPER_DIAMETER_PX
    assert 0.7 * np.pi * R ** 2 < df["mass"].median() < 1.15 * np.pi * R ** 2
    # size: radius of gyration of a disc is R / sqrt(2) (per axis R / 2)
    assert 0.35 * R < df["size"].median() < 0.75 * R


def test_locate_binarized_blob_centroids(snr10_images):
    _, clean, r, c = snr10_images[0]
    binary = (clean > 0.5).astype(np.float32)
    df = locate(binary)
    m, rr, cc, ok = _match(df, r, c)
    assert ok.mean() > 0.99 and len(df) == len(m)
    rms = np.sqrt(np.mean((m["y_px"] - rr) ** 2 + (m["x_px"] - cc) ** 2))
    assert rms < 0.2, rms  # pixel quantisation of a 5-px disc: ~0.1 px per axis
    np.testing.assert_array_equal(m["signal"], 1.0)


def test_locate_blank_and_saturated_slices():
    rng = np.random.default_rng(1)
    noise_only = add_rician_noise(np.zeros((128, 128)), 0.1, rng)
    assert len(locate(noise_only)) <= 1  # 5 sigma: ~0.02 false maxima per slice
    for img in (np.zeros((64, 64)), np.full((64, 64), 4095.0)):
        df = locate(img)
        assert len(df) == 0 and {"x_px", "y_px", "mass"} <= set(df.columns)
    with pytest.raises(ValueError, match="2-D"):
        locate(np.zeros((2, 3, 4)))


def test_locate_clipped_tracer_peaks(snr10_images):
    img, _, r, c = snr10_images[1]
    sat = np.minimum(img, 0.6)  # detector saturation: flat-topped spots
    m, rr, cc, ok = _match(locate(sat), r, c)
    assert ok.mean() > 0.98
    assert np.sqrt(np.mean((m["y_px"] - rr) ** 2 + (m["x_px"] - cc) ** 2)) < 0.15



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
    # and locate gives the same table with either engine
    for kernel in ("gauss", "ring"):
        a, b = locate(img, engine="numba", kernel=kernel), locate(img, engine="numpy", kernel=kernel)
        np.testing.assert_allclose(a.to_numpy(), b.to_numpy(), atol=1e-8)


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
