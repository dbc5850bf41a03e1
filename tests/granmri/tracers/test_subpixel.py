"""Sub-pixel positions of faint spots (issue 12 item 2: the fractional-position histogram
is flat; the reference dataset's faint per-slice detections showed ~7 % excess near
integer positions, a pull toward the integer start of faint fits if it were locate's).

The spots are drawn here, independently of ``locate``'s template: Gaussians of rms
1-1.5 px averaged over each pixel (4 x 4 sub-samples), at random positions."""

import numpy as np
from scipy.spatial import cKDTree

from granmri.tracers import locate


def faint_spots_image(rng, shape=(256, 256), spacing=14.0, peak=(3.0, 8.0)):
    """Gaussian spots (rms uniform in 1-1.5 px, peak uniform in ``peak`` noise sigma) on a
    lattice ``spacing`` px apart shifted and jittered at random (every sub-pixel position
    equally likely), background 10, unit Gaussian noise.  Returns (image, (n, 2) truth)."""
    g = np.stack(np.meshgrid(np.arange(10.0, shape[0] - 9, spacing), np.arange(10.0, shape[1] - 9, spacing),
                             indexing="ij"), -1).reshape(-1, 2)
    g = g + rng.uniform(-0.5, 0.5, g.shape) + rng.uniform(0.0, 1.0, 2)
    sig = rng.uniform(1.0, 1.5, len(g))
    amp = rng.uniform(peak[0], peak[1], len(g))
    f = (np.arange(4) + 0.5) / 4 - 0.5
    offs = np.arange(-6, 7)
    img = np.zeros(shape)
    for (y, x), s, a in zip(g, sig, amp):
        yi, xi = int(round(y)), int(round(x))
        ys = (yi + offs[:, None] + f[None, :]).ravel() - y
        xs = (xi + offs[:, None] + f[None, :]).ravel() - x
        v = np.exp(-(ys[:, None] ** 2 + xs[None, :] ** 2) / (2.0 * s * s)).reshape(13, 4, 13, 4).mean(axis=(1, 3))
        img[yi - 6:yi + 7, xi - 6:xi + 7] += a * v
    return 10.0 + img + rng.normal(0.0, 1.0, shape), g


def faint_fraction_errors(seed, n_images=6, peak=(3.0, 8.0)):
    """``locate`` on ``n_images`` faint-spot images (:func:`faint_spots_image`, seed
    ``seed``): the excess of measured positions (x and y) in the half pixel around an
    integer, ``P(|f - round(f)| < 1/4) / (1/2) - 1`` (0 for a flat histogram; binomial
    standard error 1 / sqrt(n)), the slope of the position errors against the true offset
    from the nearest integer (a pull toward the integers: negative), the found fraction
    and the number of coordinates."""
    rng = np.random.default_rng(seed)
    meas, err, off = [], [], []
    found = total = 0
    for _ in range(n_images):
        img, g = faint_spots_image(rng, peak=peak)
        df = locate(img)
        d, i = cKDTree(g).query(np.column_stack([df["y_px"], df["x_px"]]))
        ok = d < 2.0
        t = g[i[ok]]
        p = np.column_stack([df["y_px"].to_numpy()[ok], df["x_px"].to_numpy()[ok]])
        meas.append(p.ravel())
        err.append((p - t).ravel())
        off.append((t - np.round(t)).ravel())
        found += np.unique(i[ok]).size
        total += len(g)
    meas, err, off = map(np.concatenate, (meas, err, off))
    near = np.abs(meas - np.round(meas)) < 0.25
    return {"excess": float(near.mean() / 0.5 - 1.0), "lock_slope": float(np.polyfit(off, err, 1)[0]),
            "found": found / total, "n": int(meas.size)}


FAINT_SEED = 0  # the image seed of the test below; the benchmark varies it over 0..9


def test_faint_spots_fractional_positions_are_flat():
    """Faint Gaussian spots (rms 1-1.5 px, peak SNR 3-8): the measured positions fill the
    pixel evenly and the errors do not follow the offset from the pixel centre.
    docs/test-tolerances.md rows "faint spots ...": over seeds 0-9 (6 images, ~3300
    coordinates each) the half-pixel excess is -0.005 +- 0.017 (binomial 0.017),
    the slope +0.001 +- 0.005, found 0.997 +- 0.001; bars |mean| + 4 sd (found: mean - 4 sd).  A 7 % excess in the tenth of a
    pixel around the integers, as the reference dataset's faint detections showed, is a
    slope of about -0.07 (the slope bar); the excess bar, at 1 / sqrt(3300) per test,
    catches only a pull of over ~7 % in the half pixel.  Before and after the re-stacking
    of undersampled spots' profile these are the same (it does not run at 1 px)."""
    e = faint_fraction_errors(FAINT_SEED)
    assert e["found"] > 0.993  # 4-sigma bound 0.9921 (re-measured 0.9926) rounded towards the mean (was 0.992, tolC)
    assert abs(e["excess"]) < 0.073
    assert abs(e["lock_slope"]) < 0.022



def faint_refit_errors(seed):
    """``locate`` with and without ``smooth_faint`` on one image of sharp discs (R 2 px,
    edge blur 0.45 px, drawn by ``draw_tracers``; every other one faint, peak SNR 4-7,
    the rest at 30) on a 14 px lattice jittered at random (seed ``seed``): the RMS error
    of the faint spots (below ``_FAINT_SNR``) refitted over their first fit
    (``rms_ratio``), the largest move of the brighter spots (``bright_moved``, px), the
    fraction of faint spots moved by over 1e-4 px, their number, the two tables and the
    measured edge blur."""
    from data_synthetic.mri import draw_tracers

    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(12.0, 245, 14), np.arange(12.0, 245, 14), indexing="ij"), -1).reshape(-1, 2)
    g = g + rng.uniform(-0.5, 0.5, g.shape)
    amp = np.where(np.arange(len(g)) % 2 == 0, rng.uniform(4.0, 7.0, len(g)), 30.0)
    clean = draw_tracers((256, 256), g[:, 0], g[:, 1], 2.0, amp, psf_sigma_px=0.45)
    img = 10.0 + clean + rng.normal(0.0, 1.0, clean.shape)
    on, off = locate(img, smooth_faint=True), locate(img)
    if len(on) != len(off):
        raise AssertionError(f"smooth_faint changed the detections: {len(on)} against {len(off)}")
    moved = np.hypot(on["x_px"] - off["x_px"], on["y_px"] - off["y_px"]).to_numpy()
    faint = on["signal"].to_numpy() < 8.0 * on.attrs["noise"]
    e2 = []
    for df in (on, off):
        d, _ = cKDTree(g).query(np.column_stack([df["y_px"], df["x_px"]]))
        e2.append(d[faint] ** 2)
    return {"rms_ratio": float(np.sqrt(e2[0].mean() / e2[1].mean())),
            "bright_moved": float(moved[~faint].max()), "faint_moved": float((moved[faint] > 1e-4).mean()),
            "n_faint": int(faint.sum()), "sigma_px": float(on.attrs["profile_sigma_px"]), "img": img,
            "on": on}


REFIT_SEED = 3  # the image seed of the test below; the benchmarks vary it over 0..9


def test_faint_centres_are_refitted_with_a_smoother_template():
    """Faint sharp discs (:func:`faint_refit_errors`) with ``smooth_faint=True``: their
    centres are refitted with the smoother template (``_faint_profile``: blur at least
    0.8 px for a disc, 1.0 px for a Gaussian), the numba and numpy engines agree on the
    refitted table, and the brighter spots keep their first fit (to the tilt
    correction's surface, fitted at all the centres: < 1e-4 px; measured <= 7.3e-6).
    The price where the sharp template is the spots' own (these discs are drawn with
    it): the faint spots' RMS error rises by 7.4 +- 3.2 % (paired ratio 1.074, sd 0.032
    over seeds 0-9, one-step refit; docs/test-tolerances.md row "faint sharp discs
    refitted ..."); bar mean + 4 sd = 1.20.  On the reference dataset's faint detections
    (benchmarks/bench_tracers.py --subpixel-study) the RMS is unchanged and the excess
    within a tenth of a pixel of the integers falls from +4.7 to +1.8 +- 1.2 % (their
    truth +1.3 %)."""
    from granmri.tracers import SpotProfile
    from granmri.tracers.location import _faint_profile

    assert _faint_profile(SpotProfile(1.92, 0.55)) == SpotProfile(1.92, 0.8)
    assert _faint_profile(SpotProfile(0.0, 0.8)) == SpotProfile(0.0, 1.0)
    p = SpotProfile(1.92, 0.9)
    assert _faint_profile(p) is p
    e = faint_refit_errors(REFIT_SEED)
    b = locate(e["img"], smooth_faint=True, engine="numpy")
    np.testing.assert_allclose(e["on"].to_numpy(), b.to_numpy(), atol=1e-6)
    assert e["sigma_px"] < 0.8  # the measured template is sharp: the refit runs
    assert e["n_faint"] > 50 and e["faint_moved"] > 0.9 and e["bright_moved"] < 1e-4
    assert e["rms_ratio"] < 1.20
