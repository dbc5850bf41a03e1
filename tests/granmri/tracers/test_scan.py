"""3-D location within one scan (granmri.tracers.scan) against synthetic truth."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from data_synthetic.mri import add_rician_noise, draw_tracers, place_tracers, slab_profile
from granmri.tracers import locate_scan, slab_mass_model

PX = 0.156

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
        fill, rad = slab_profile(P[:, 2] - zs, diam, thickness)
        m = fill > 0
        img = draw_tracers(shape, P[m, 1] / PX, P[m, 0] / PX, rad[m] / PX, fill[m], psf_sigma_px=0.64)
        data.append(add_rician_noise(img, 1.0 / snr, rng))
    return SimpleNamespace(data=np.array(data), pixel_size=(PX, PX), slice_z=np.asarray(slice_z),
                           slice_thickness=thickness)


def scan_height_errors(seed):
    """locate_scan on one 128 x 128 x 8-slice scan (0.8 mm slices every 0.8 mm, SNR 15,
    paper seeds at the paper's density), against the truth for the seeds away from the
    first and last slices and the edges: found fraction, height RMS, fraction within a
    quarter spacing, height bias (mm), median in-plane error (px), and the height RMS of
    the plain mass-weighted centroid.  Also used by benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    L = 128 * PX
    P = place_tracers(int(L * L * 6.4 / 8), [0.4, 0.4, 0.4], [L - 0.4, L - 0.4, 6.0], 0.85, rng)
    slice_z = 0.4 + 0.8 * np.arange(8)
    scan = _render_scan(P, 0.75, slice_z, 0.8, rng)
    df = locate_scan(scan)
    inner = P[(P[:, 2] > 1.2) & (P[:, 2] < 5.2) & (P[:, 0] > 0.8) & (P[:, 0] < L - 0.8)
              & (P[:, 1] > 0.8) & (P[:, 1] < L - 0.8)]
    d, i = cKDTree(df[["x_image", "y_image", "z"]].to_numpy()).query(inner)
    ok = d < 0.4
    dz = df["z"].to_numpy()[i[ok]] - inner[ok, 2]
    dxy = np.hypot(df["x_image"].to_numpy()[i[ok]] - inner[ok, 0], df["y_image"].to_numpy()[i[ok]] - inner[ok, 1])
    dfc = locate_scan(scan, z_method="centroid")
    dc, ic = cKDTree(dfc[["x_image", "y_image", "z"]].to_numpy()).query(inner)
    dzc = dfc["z"].to_numpy()[ic[dc < 0.4]] - inner[dc < 0.4, 2]
    return dict(found=float(np.mean(ok)), rms=float(np.sqrt(np.mean(dz ** 2))),
                quarter=float(np.mean(np.abs(dz) < 0.2)), bias=float(np.mean(dz)),
                xy_median_px=float(np.median(dxy) / PX), centroid_rms=float(np.sqrt(np.mean(dzc ** 2))))


@pytest.mark.parametrize("seed", [5])
def test_locate_scan_heights_within_quarter_spacing(seed):
    """Bars from the spread over seeds 0..9 (docs/test-tolerances.md rows "tracer
    heights, thickness = spacing 0.8 mm ..."), at 4 sigma: found 0.953 +- 0.015 (stacked
    seeds are hard), height RMS 0.090 +- 0.013 mm, within a quarter spacing 0.937 +-
    0.023, bias -0.000 +- 0.005 mm, median in-plane error 0.069 +- 0.004 px (with the
    effective-diameter fit and the measuring locate of issue 12); the partial-volume fit
    beats the plain centroid (0.117 +- 0.005 mm) on the same scan.
    The former bars (found > 0.95, RMS < 0.1, quarter > 0.95) passed for this seed and
    failed for most others; found > 0.88 and |bias| < 0.022 were wider than their 4-sigma
    bounds (0.8943, 0.0211) and were set to them (tolC); re-measured 2026-12-20 the bounds
    are 0.8914 and 0.0209, so found > 0.895 is now slightly inside its bound (every seed
    0..29 passes it)."""
    e = scan_height_errors(seed)
    assert e["found"] > 0.895, e
    assert e["rms"] < 0.135, e
    assert e["quarter"] > 0.85, e
    assert abs(e["bias"]) < 0.0209, e
    assert e["xy_median_px"] < 0.085, e
    assert e["rms"] < e["centroid_rms"], e


def test_height_fit_kernel_matches_numpy_reference():
    from granmri.tracers.scan import _fit_heights

    z_true, M, slice_z, k_lo = height_fit_masses(4)
    a = _fit_heights(M, slice_z, k_lo, 0.75, 0.8, engine="numba")
    b = _fit_heights(M, slice_z, k_lo, 0.75, 0.8, engine="numpy")
    np.testing.assert_allclose(a, b, atol=1e-9)
    # 2 % mass noise; a seed near a slice centre has only tiny caps outside it, so its height
    # is least certain there (the cap volume grows with the square of the offset).  Row
    # "height fit kernel (300 seeds, 2 % mass noise): RMS (mm)" of docs/test-tolerances.md
    assert np.sqrt(np.mean((a - z_true) ** 2)) < HEIGHT_KERNEL_BAR


HEIGHT_KERNEL_BAR = 0.065  # 4-sigma bound (was 0.08)


def height_fit_masses(seed):
    """Slab masses of 300 seeds (diameter 0.75 mm, heights 1-7 mm) in 10 slices 0.8 mm thick
    every 0.8 mm, with 2 % normal mass noise (rng seed ``seed``), NaN past the last slice:
    (z_true, masses (300, 4), slice_z, k_lo)."""
    rng = np.random.default_rng(seed)
    slice_z = 0.4 + 0.8 * np.arange(10)
    z_true = rng.uniform(1.0, 7.0, 300)
    k_lo = np.clip(np.floor((z_true - 0.4) / 0.8).astype(int) - 1, -1, 9)
    ks = k_lo[:, None] + np.arange(4)[None, :]
    M = 1000 * slab_mass_model(z_true[:, None] - slice_z[np.clip(ks, 0, 9)], 0.75, 0.8)
    M += rng.normal(0, 20, M.shape)
    M[ks > 9] = np.nan
    return z_true, M, slice_z, k_lo


def height_kernel_rms(seed):
    """RMS (mm) of the height fit (numba kernel) on height_fit_masses(seed).  Also used by
    benchmarks/bench_test_tolerances.py."""
    from granmri.tracers.scan import _fit_heights

    z_true, M, slice_z, k_lo = height_fit_masses(seed)
    return float(np.sqrt(np.mean((_fit_heights(M, slice_z, k_lo, 0.75, 0.8, engine="numba") - z_true) ** 2)))


def test_unknown_thickness_is_an_error_not_the_spacing():
    """A scan whose file gave no slice thickness (None) is refused by the height fit with
    a message naming the thickness and the file; the spacing is not taken instead."""
    from granmri.io import Scan, ScanError

    data = np.zeros((3, 16, 16), np.float32)
    scan = Scan(data=data, pixel_size=(0.156, 0.156), slice_z=np.array([0.0, 0.8, 1.6]),
                slice_thickness=None, meta={"source": "slices.dcm"})
    with pytest.raises(ScanError, match=r"slices\.dcm: slice thickness unknown.*locate_scan"):
        locate_scan(scan, 0.75)
    view = SimpleNamespace(data=data, pixel_size=(0.156, 0.156), slice_z=[0.0, 0.8, 1.6], slice_thickness=None)
    with pytest.raises(ValueError, match="slice thickness is unknown"):
        locate_scan(view, 0.75)


def thick_slice_height_errors(seed, thickness=1.2, spacing=0.8, n_slices=8, *, paired=False):
    """Height errors (mm) of locate_scan on a scan whose slices are ``thickness`` thick every
    ``spacing`` mm (overlapping slabs, thickness != spacing as in real scans), for the seeds
    between the second and the last-but-one slice centre.  Returns (found fraction, RMS
    of z - z_true); with ``paired``, also the RMS of the same scan located as if its slices
    were ``spacing`` thick (what a height fit that takes the spacing for the thickness
    gives).  Also used by benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    L = 128 * PX
    P = place_tracers(int(L * L * n_slices * spacing / 8), [0.4, 0.4, 0.0], [L - 0.4, L - 0.4, n_slices * spacing],
                      0.85, rng)
    slice_z = 0.4 + spacing * np.arange(n_slices)
    scan = _render_scan(P, 0.75, slice_z, thickness, rng)
    inner = P[(P[:, 2] > slice_z[1]) & (P[:, 2] < slice_z[-2]) & (P[:, 0] > 0.8) & (P[:, 0] < L - 0.8)
              & (P[:, 1] > 0.8) & (P[:, 1] < L - 0.8)]

    def errors(df):
        d, i = cKDTree(df[["x_image", "y_image", "z"]].to_numpy()).query(inner)
        ok = d < 0.5
        dz = df["z"].to_numpy()[i[ok]] - inner[ok, 2]
        return float(ok.mean()), float(np.sqrt(np.mean(dz ** 2)))

    if not paired:
        return errors(locate_scan(scan))
    wrong = SimpleNamespace(**{**vars(scan), "slice_thickness": spacing})
    return errors(locate_scan(scan)) + errors(locate_scan(wrong))[1:]


@pytest.mark.parametrize("seed", [3])
def test_heights_use_the_slice_thickness_not_the_spacing(seed):
    """1.2 mm slabs every 0.8 mm: the partial-volume fit with the right thickness gives a
    height RMS of 0.099 +- 0.013 mm over seeds 0..29 (0.067 .. 0.133); the same scan
    located as if its slabs were 0.8 mm thick (what a fit that takes the spacing for the
    thickness computes) gives 0.128 +- 0.008 mm.  The two overlap across seeds (the old
    bar 0.116 "between the two", set from seeds 0..9, failed seeds 10, 11, 22, 27 and 29),
    so the check is paired on one scan: the right thickness fits better in each of seeds
    0..29 (by 0.029 +- 0.011 mm, at least 0.006), and the difference is exactly 0 if the
    fit uses the spacing.  RMS and found fraction at their 30-seed 4-sigma bounds (0.153 mm,
    0.905; found 0.966 +- 0.015).  docs/test-tolerances.md rows "tracer heights, thickness
    1.2 mm, spacing 0.8 mm ..." (seeds 0..29)."""
    found, rms, rms_wrong = thick_slice_height_errors(seed, paired=True)
    assert found > 0.905
    assert rms < 0.153, rms
    assert rms_wrong - rms > 0.0, (rms, rms_wrong)


def realistic_height_errors(seed, thickness=1.2, spacing=0.8, z_method="fit"):
    """Height errors of locate_scan on one scan of the realistic renderer (issue 12: tilted
    ellipsoidal seeds of aspect 1 .. 1.5, size and oil spread, coil profile, k-space
    truncation, Rician noise; 8 slices ``thickness`` thick every ``spacing`` mm, 20 mm
    field of view) for the seeds between the second and the last-but-one slice centre:
    (found fraction, height RMS in mm, height bias in mm).  Also used by
    benchmarks/bench_test_tolerances.py."""
    from data_synthetic.mri import render_series
    from granmri.fields import make_field
    from model import load_scene

    scene = load_scene("open_y066")
    still = make_field(np.linspace(0, 40, 3), np.linspace(0, 34, 3), np.zeros((3, 3)), source="no motion")
    z0 = 6.0
    r = render_series(still, scene, seed=seed, n_scans=2, z_range=(z0, z0 + 7 * spacing), slice_spacing=spacing,
                      slice_thickness=thickness, fov_x=20.0)
    scan = r.series.load(0)
    t = r.truth[r.truth.scan == 0]
    sz = r.series.slice_z
    t = t[(t.z > sz[1]) & (t.z < sz[-2]) & (t.x_px > 5) & (t.x_px < scan.data.shape[2] - 6)]
    df = locate_scan(scan, z_method=z_method)
    P = np.column_stack([t.x_px * PX, t.y_px * PX, t.z])
    d, i = cKDTree(df[["x_image", "y_image", "z"]].to_numpy()).query(P)
    ok = d < 0.5
    dz = df["z"].to_numpy()[i[ok]] - t.z.to_numpy()[ok]
    return float(ok.mean()), float(np.sqrt(np.mean(dz ** 2))), float(dz.mean())


REALISTIC_SEED = 2  # the render seed of the realistic-seed test; the benchmark varies it over 0..9


@pytest.mark.parametrize("thickness", [1.2, 0.6])
def test_realistic_seed_heights_within_a_quarter_spacing(thickness):
    """Issue 12: on the realistic renderer (non-spherical seeds at random tilts), slices
    1.2 mm (overlapping) or 0.6 mm (with gaps) thick every 0.8 mm, the height fit with an
    effective diameter per seed places the seeds within a quarter of the spacing (RMS).
    Seeds 0..9 (docs/test-tolerances.md rows "realistic seeds, thickness ..."): 1.2 mm:
    height RMS 0.0657 +- 0.0087 mm, found 0.9704 +- 0.0078, bias -0.0023 +- 0.0038 mm;
    0.6 mm: 0.1702 +- 0.0063 mm (gaps: a seed inside one slab has no profile), found
    0.957 +- 0.015, bias -0.006 +- 0.008 mm.  Bars at 4 sigma (and below a quarter
    spacing, 0.2 mm), rounded towards the mean: re-measured 2026-12-20 (tolC), 1.2 mm: RMS
    0.0653 +- 0.0086, found 0.9723 +- 0.0083, bias -0.0024 +- 0.0036; 0.6 mm: RMS 0.1706 +-
    0.0068, bias -0.0069 +- 0.0070 (bars were 0.103, 0.935, 0.017 and 0.196, 0.040)."""
    found, rms, bias = realistic_height_errors(REALISTIC_SEED, thickness)
    bars = {1.2: (0.0997, 0.939, 0.0166), 0.6: (0.197, 0.90, 0.0349)}[thickness]
    assert rms < bars[0] <= 0.2, rms
    assert found > bars[1], found
    assert abs(bias) < bars[2], bias


def bottom_height_errors(seed, bottom):
    """locate_scan on one 128 x 128 x 3-slice scan whose lowest 0.8 mm slab starts at the
    cell bottom (z = 0), paper seeds (0.75 mm) from 0.375 mm up: for the seeds centred in the
    lowest slab, (height RMS mm, height bias mm, fraction placed below 0.2 mm, lowest height
    mm)."""
    rng = np.random.default_rng(seed)
    L = 128 * PX
    P = place_tracers(159, [0.4, 0.4, 0.375], [L - 0.4, L - 0.4, 2.0], 0.85, rng)
    scan = _render_scan(P, 0.75, 0.4 + 0.8 * np.arange(3), 0.8, rng)
    df = locate_scan(scan, bottom=bottom)
    low = P[(P[:, 2] < 0.8) & (P[:, 0] > 0.8) & (P[:, 0] < L - 0.8) & (P[:, 1] > 0.8) & (P[:, 1] < L - 0.8)]
    xy = df[["x_image", "y_image"]].to_numpy()
    d, i = cKDTree(xy).query(low[:, :2])
    # a detection counts for a low seed only if that seed is also the true seed nearest to
    # it: a low seed the locator missed (e.g. touching another in its slab) must not take
    # the detection of a seed stacked above it (render seed 20: 0.23 mm apart in-plane,
    # 1.5 mm in height; the one-way match read it as a 1.59 mm height error)
    back = cKDTree(P[:, :2]).query(xy[i])[1]
    ok = (d < 0.4) & np.all(P[back] == low, axis=1)
    z = df["z"].to_numpy()[i[ok]]
    dz = z - low[ok, 2]
    return float(np.sqrt(np.mean(dz ** 2))), float(dz.mean()), float(np.mean(z < 0.2)), float(df["z"].min())


BOTTOM_SEED = 3  # the scan seed of the lowest-slab test; the benchmark varies it over 0..9


def bottom_checks(seed):
    """bottom_height_errors(seed, 0) and (seed, None) as one dict (keys rms, bias, below,
    lowest and the same with a 0 for no bottom), and lowest - half the smallest effective
    diameter, bias0 - bias.  Also used by benchmarks/bench_test_tolerances.py."""
    e = dict(zip(("rms", "bias", "below", "lowest"), bottom_height_errors(seed, 0.0)))
    e.update(zip(("rms0", "bias0", "below0", "lowest0"), bottom_height_errors(seed, None)))
    e["lowest_margin"] = e["lowest"] - 0.5 * 0.65 * 0.75
    e["bias_gap"] = e["bias0"] - e["bias"]
    return e


def test_a_seed_inside_the_lowest_slab_rests_on_the_bottom():
    """A seed wholly inside the lowest slab (centre 0.375 .. 0.425 mm for 0.75 mm seeds in a
    0.8 mm slab from the bottom) has the same mass profile at any height there: nothing is
    imaged below it.  Without ``bottom`` the fit's first optimum, the slab's lower edge
    z = 0, takes it: seeds 0..29 put 0.105 .. 0.313 of the lowest slab's seeds below 0.2 mm,
    height RMS 0.226 +- 0.033 mm (0.160 .. 0.281), bias -0.081 +- 0.032 mm.  With
    ``bottom=0`` no seed is placed lower than half the smallest effective diameter
    (0.65 x 0.75 / 2 mm) above it; the height RMS of those seeds is 0.092 +- 0.026 mm
    (0.058 .. 0.170 over seeds 0..29), bias -0.003 +- 0.014 mm.  Bars at 4 sigma of seeds
    0..29 (the 10-seed bound 0.175 failed seed 20, a matching artefact since mended in
    bottom_height_errors); docs/test-tolerances.md rows "seeds in the lowest slab ..."."""
    e = bottom_checks(BOTTOM_SEED)
    rms, bias, below, lowest = e["rms"], e["bias"], e["below"], e["lowest"]
    assert lowest >= 0.5 * 0.65 * 0.75 - 1e-9 and below == 0.0
    assert rms < 0.197 and abs(bias) < 0.055, (rms, bias)
    rms0, bias0, below0, lowest0 = e["rms0"], e["bias0"], e["below0"], e["lowest0"]
    assert lowest0 == 0.0 and below0 > 0.05 and bias0 < bias - 0.02, (rms0, bias0, below0)


def test_slices_below_the_bottom_are_another_frame_and_not_clamped():
    """Slice heights in another frame than ``bottom`` (the scan shifted 20 mm down, as
    scanner coordinates are): the lowest slab's centre lies below the bottom, so the
    heights cannot be held above it; locate_scan warns naming both and returns exactly the
    heights it gives without a bottom (no seed lifted onto z = 0.375 mm)."""
    rng = np.random.default_rng(5)
    L = 128 * PX
    P = place_tracers(159, [0.4, 0.4, 0.375], [L - 0.4, L - 0.4, 2.0], 0.85, rng)
    scan = _render_scan(P, 0.75, 0.4 + 0.8 * np.arange(3), 0.8, rng)
    scan.slice_z = scan.slice_z - 20.0   # the same images, heights in another frame
    with pytest.warns(UserWarning, match="below the cell bottom 0 mm"):
        got = locate_scan(scan, bottom=0.0)
    ref = locate_scan(scan, bottom=None)
    assert len(got) == len(ref) > 100
    np.testing.assert_array_equal(got["z"].to_numpy(), ref["z"].to_numpy())
    assert got["z"].min() < -19.0
