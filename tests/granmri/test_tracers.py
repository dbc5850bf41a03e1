"""Tracer location and linking against synthetic truth (data_synthetic.mri building blocks)."""

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree
from scipy.special import erf
from scipy.stats import chisquare

from data_synthetic.mri import add_rician_noise, draw_tracers, place_tracers, slab_profile
from granmri.tracers import PAPER_DIAMETER_PX, link, locate, locate_scan, slab_mass_model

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
    assert list(df.columns) == ["x_px", "y_px", "mass", "size", "signal", "x", "y"]
    np.testing.assert_allclose(df["x"], df["x_px"] * PX)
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


def test_slab_mass_model_integrates_to_one():
    dz = np.linspace(-3, 3, 6001)
    # slices every 0.8 mm tile z: the fractions over all slices sum to 1
    for z0 in (0.0, 0.13, 0.4):
        tot = slab_mass_model(z0 - 0.8 * np.arange(-5, 6), 0.75, 0.8).sum()
        assert tot == pytest.approx(1.0, abs=1e-12)
    m = slab_mass_model(dz, 0.75, 0.8)
    assert m.max() == pytest.approx(1.0) and m[0] == 0.0
    assert np.all(np.diff(m[dz >= 0]) <= 1e-15)  # falls off the slice centre


def _render_scan(P, diam, slice_z, thickness, rng, *, shape=(128, 128), snr=15.0):
    """Compose one scan from the renderer's building blocks (slab profile, discs, noise)."""
    data = []
    for zs in slice_z:
        fill, rad = slab_profile(P[:, 2] - zs, 0.5 * diam, thickness)
        m = fill > 0
        img = draw_tracers(shape, P[m, 1] / PX, P[m, 0] / PX, rad[m] / PX, fill[m], psf_sigma_px=0.64)
        data.append(add_rician_noise(img, 1.0 / snr, rng))
    return SimpleNamespace(data=np.array(data), pixel_size=(PX, PX), slice_z=np.asarray(slice_z),
                           slice_thickness=thickness)


def test_locate_scan_heights_within_quarter_spacing():
    rng = np.random.default_rng(5)
    L = 128 * PX
    P = place_tracers(int(L * L * 6.4 / 8), [0.4, 0.4, 0.4], [L - 0.4, L - 0.4, 6.0], 0.85, rng)
    slice_z = 0.4 + 0.8 * np.arange(8)
    scan = _render_scan(P, 0.75, slice_z, 0.8, rng)
    df = locate_scan(scan)
    inner = P[(P[:, 2] > 1.2) & (P[:, 2] < 5.2) & (P[:, 0] > 0.8) & (P[:, 0] < L - 0.8)
              & (P[:, 1] > 0.8) & (P[:, 1] < L - 0.8)]
    d, i = cKDTree(df[["x", "y", "z"]].to_numpy()).query(inner)
    assert np.mean(d < 0.4) > 0.95  # nearly every seed found once, in 3-D (stacked seeds are hard)
    ok = d < 0.4
    dz = df["z"].to_numpy()[i[ok]] - inner[ok, 2]
    dxy = np.hypot(df["x"].to_numpy()[i[ok]] - inner[ok, 0], df["y"].to_numpy()[i[ok]] - inner[ok, 1])
    spacing = 0.8
    assert np.sqrt(np.mean(dz ** 2)) < 0.25 * spacing / 2, np.sqrt(np.mean(dz ** 2))
    assert np.mean(np.abs(dz) < 0.25 * spacing) > 0.95
    assert abs(np.mean(dz)) < 0.02  # no height bias
    assert np.median(dxy) / PX < 0.15
    # a plain mass-weighted centroid is worse than the partial-volume fit
    dfc = locate_scan(scan, z_method="centroid")
    dc, ic = cKDTree(dfc[["x", "y", "z"]].to_numpy()).query(inner)
    dzc = dfc["z"].to_numpy()[ic[dc < 0.4]] - inner[dc < 0.4, 2]
    assert np.sqrt(np.mean(dz ** 2)) < np.sqrt(np.mean(dzc ** 2))


def _tracks_truth(seed, *, n_frames=6, step=2.5, D=None, L=40.0, W=40.0, H=6.0, jitter=0.02,
                  loc_err=(0.02, 0.02, 0.08), skip=()):
    """Tracer positions (no images) moving by D(y, z) * step, seen in 0 <= x < L."""
    rng = np.random.default_rng(seed)
    if D is None:
        D = lambda y, z: 0.5 * (1 + erf((y - (20 + 0.5 * z)) / 1.5))  # noqa: E731
    travel = step * n_frames
    P = place_tracers(int((L + travel + 4) * W * H / 8), [-travel - 2, 0.4, 0.4], [L + 2, W - 0.4, H - 0.4],
                      0.85, rng)
    rows = []
    for f in range(n_frames):
        vis = (P[:, 0] >= 0) & (P[:, 0] < L)
        if f not in skip:
            q = P[vis] + rng.normal(0, loc_err, (int(vis.sum()), 3))
            rows.append(pd.DataFrame(dict(x=q[:, 0], y=q[:, 1], z=q[:, 2], frame=f, truth=np.nonzero(vis)[0])))
        P[:, 0] += D(P[:, 1], P[:, 2]) * step
        P += rng.normal(0, jitter, P.shape)
    return pd.concat(rows, ignore_index=True)


def _link_errors(out):
    o = out[out["particle"] >= 0].sort_values(["particle", "frame"])
    same = o["particle"].to_numpy()[1:] == o["particle"].to_numpy()[:-1]
    t = o["truth"].to_numpy()
    wrong = (t[1:] != t[:-1])[same]
    # links that should exist: the same truth id in successive present frames
    tt = out.sort_values(["truth", "frame"])
    frames = np.unique(out["frame"])
    nxt = {a: b for a, b in zip(frames[:-1], frames[1:])}
    tf = tt["frame"].to_numpy()
    tid = tt["truth"].to_numpy()
    possible = ((tid[1:] == tid[:-1]) & (np.array([nxt.get(f, -1) for f in tf[:-1]]) == tf[1:])).sum()
    return int(same.sum()), int(wrong.sum()), int(possible)


@pytest.fixture(scope="module")
def paper_density_tracks():
    return _tracks_truth(7)


def test_link_paper_density_16px_steps(paper_density_tracks):
    tr = paper_density_tracks
    out, rep = link(tr.drop(columns="truth"), step=2.5, return_report=True)
    out["truth"] = tr["truth"].to_numpy()
    n, wrong, possible = _link_errors(out)
    assert wrong <= 0.01 * n, (wrong, n)
    assert n >= 0.98 * possible  # and nearly every true link is made
    # the prediction recovers the field: moving side ~2.5 mm, fixed side ~0
    t = rep.table
    assert t.loc[(t.y < 12) & (t.n > 5), "dx"].abs().max() < 0.1
    assert (t.loc[(t.y > 30) & (t.n > 5), "dx"] - 2.5).abs().max() < 0.1
    # plain nearest neighbour (no prediction) fails at this density: why we predict
    two = tr[tr["frame"] < 2]
    nn = link(two.drop(columns="truth"), predict=None, step=2.5, search_range=2.0)
    nn["truth"] = two["truth"].to_numpy()
    n_nn, wrong_nn, _ = _link_errors(nn)
    assert wrong_nn > 0.05 * n_nn


def test_link_leaving_and_entering_tracers_never_linked_to_strangers(paper_density_tracks):
    tr = paper_density_tracks
    out = link(tr.drop(columns="truth"), step=2.5)
    out["truth"] = tr["truth"].to_numpy()
    present = set(zip(tr["truth"], tr["frame"]))
    o = out[out["particle"] >= 0].sort_values(["particle", "frame"])
    a, b = o.iloc[:-1], o.iloc[1:]
    same = a["particle"].to_numpy() == b["particle"].to_numpy()
    a, b = a[same], b[same]
    leaving = np.array([(t, f + 1) not in present for t, f in zip(a["truth"], a["frame"])])
    entering = np.array([(t, f - 1) not in present for t, f in zip(b["truth"], b["frame"])])
    assert leaving.sum() == 0 and entering.sum() == 0
    # there were tracers leaving and entering in the moving part
    assert (out.groupby("truth")["frame"].min() > 0).sum() > 100


def test_link_missing_scan_and_no_moving_tracers():
    tr = _tracks_truth(8, n_frames=6, skip=(3,))
    out = link(tr.drop(columns="truth"), step=2.5)
    out["truth"] = tr["truth"].to_numpy()
    n, wrong, possible = _link_errors(out)
    assert wrong <= 0.01 * n and n >= 0.97 * possible
    still = _tracks_truth(9, n_frames=4, D=lambda y, z: np.zeros_like(y))
    out = link(still.drop(columns="truth"), step=2.5)
    out["truth"] = still["truth"].to_numpy()
    n, wrong, possible = _link_errors(out)
    assert wrong <= 0.01 * n and n >= 0.98 * possible


def test_link_bad_input_and_degenerate_series():
    tr = _tracks_truth(3, n_frames=2, W=10.0, L=10.0)
    with pytest.raises(ValueError, match="frame"):
        link(tr.drop(columns="frame"))
    with pytest.raises(ValueError, match="search_range"):
        link(tr, search_range=0)
    with pytest.raises(ValueError, match="step"):
        link(tr, step=0.0)
    one = tr[tr["frame"] == 0]
    out = link(one.drop(columns="truth"), step=2.5)
    assert (out["particle"] == -1).all()
    # a callable prediction is used as given (the true field)
    out = link(tr.drop(columns="truth"), step=2.5,
               predict=lambda y, z: 2.5 * 0.5 * (1 + erf((y - (20 + 0.5 * z)) / 1.5)))
    out["truth"] = tr["truth"].to_numpy()
    n, wrong, possible = _link_errors(out)
    assert wrong == 0 and n >= 0.98 * possible


def test_numba_kernels_match_numpy_reference(snr10_images):
    from granmri import _tracers_kernels as K
    from granmri.tracers import _photometry_numpy, _weighted_centroid_numpy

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

    from granmri.tracers import _local_maxima_numpy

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


def test_height_fit_kernel_matches_numpy_reference():
    from granmri.tracers import _fit_heights

    rng = np.random.default_rng(4)
    slice_z = 0.4 + 0.8 * np.arange(10)
    z_true = rng.uniform(1.0, 7.0, 300)
    k_lo = np.clip(np.floor((z_true - 0.4) / 0.8).astype(int) - 1, -1, 9)
    w = 4
    ks = k_lo[:, None] + np.arange(w)[None, :]
    M = 1000 * slab_mass_model(z_true[:, None] - slice_z[np.clip(ks, 0, 9)], 0.75, 0.8)
    M += rng.normal(0, 20, M.shape)
    M[ks > 9] = np.nan
    a = _fit_heights(M, slice_z, k_lo, 0.75, 0.8, engine="numba")
    b = _fit_heights(M, slice_z, k_lo, 0.75, 0.8, engine="numpy")
    np.testing.assert_allclose(a, b, atol=1e-9)
    # 2 % mass noise; a seed near a slice centre has only tiny caps outside it, so its height
    # is least certain there (the cap volume grows with the square of the offset)
    assert np.sqrt(np.mean((a - z_true) ** 2)) < 0.08
