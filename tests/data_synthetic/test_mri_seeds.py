"""Seeds as a scanner sees them (issue 12): the ellipsoidal seeds, the coil profile, the
k-space truncation and the noise of data_synthetic.mri, against known answers."""

import numpy as np
import pytest
from scipy import stats

from data_synthetic import mri
from granmri.fields import make_field
from model import load_scene

PX = 0.156


@pytest.fixture(scope="module")
def scene():
    return load_scene("open_y066")


@pytest.fixture(scope="module")
def flat_field(scene):
    y = np.linspace(0, scene.width, 5)
    z = np.linspace(0, scene.height, 5)
    return make_field(y, z, np.zeros((5, 5)), source="test: no motion", scene=scene)


def test_seed_kernel_matches_numpy_reference():
    rng = np.random.default_rng(2)
    n = 25
    seeds = mri.seed_shapes(n, rng)
    rows, cols = rng.uniform(-3, 43, n), rng.uniform(-3, 43, n)  # some beyond the edges
    dz = rng.uniform(-0.8, 0.8, n)
    for k_space in (True, False):
        a = mri.draw_seeds((40, 40), rows, cols, dz, seeds, pixel_size=PX, thickness=0.8, k_space=k_space)
        b = mri.draw_seeds((40, 40), rows, cols, dz, seeds, pixel_size=PX, thickness=0.8, k_space=k_space,
                           engine="numpy")
        np.testing.assert_allclose(a, b, atol=1e-4 * float(np.abs(b).max()))


def test_seed_shape_distributions():
    """Aspect ratio uniform on [1, 1.5], volume-equivalent diameter 0.75 +- 0.06 mm,
    oil-content spread 15 % about the mean signal, orientations uniform on the sphere;
    bars 4 standard errors of the mean (n = 20000).  docs/test-tolerances.md rows "seed
    shapes ..." (seeds 0..9)."""
    n = 20000
    s = mri.seed_shapes(n, np.random.default_rng(7))
    a = s.aspect
    assert a.min() >= 1.0 and a.max() <= 1.5 + 1e-12
    assert abs(a.mean() - 1.25) < 4 * (0.5 / np.sqrt(12)) / np.sqrt(n)
    assert stats.kstest((a - 1.0) / 0.5, "uniform").pvalue > 1e-4
    assert np.all(s.axes[:, 0] >= s.axes[:, 1]) and np.all(s.axes[:, 1] >= s.axes[:, 2])
    # the volume is that of the volume-equivalent sphere
    np.testing.assert_allclose(s.volume, np.pi / 6 * s.diameter ** 3, rtol=1e-12)
    assert abs(s.diameter.mean() - 0.75) < 4 * 0.06 / np.sqrt(n)
    assert s.diameter.std() == pytest.approx(0.06, rel=4 / np.sqrt(2 * n))
    amp = s.amplitude / 1000.0
    assert abs(amp.mean() - 1.0) < 4 * 0.15 / np.sqrt(n)
    # log-normal: the sd of the sd is ~1.2x the normal one; -0.0012 +- 0.0049 relative over seeds 0..9,
    # bar |mean| + 4 sd (was 0.05)
    assert amp.std() == pytest.approx(0.15, rel=0.0206)  # 4-sigma bound 0.02063 (was 0.021)
    # rotations: orthonormal, and the long axis's z component uniform in |cos| (isotropic)
    R = s.rotation
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    cz = np.abs(R[:, 2, 0])
    assert abs(cz.mean() - 0.5) < 4 / np.sqrt(12 * n)
    # the half extents are those of the ellipsoid: a point on the surface along z
    h = s.half_extent
    assert np.all(h <= s.axes[:, :1] + 1e-12) and np.all(h >= s.axes[:, 2:] - 1e-12)


def test_coil_profile_range_and_smoothness():
    """Largest deviation from 1 over the box is the requested variation (scaled on a 17^3
    grid: within 2 % of it on a 41^3 grid), the profile is smooth on the scale of the box."""
    lo, hi = np.array([0.0, -1.0, 0.4]), np.array([40.0, 41.0, 33.6])
    g = np.linspace(0, 1, 41)
    for seed in range(5):
        coil = mri.CoilProfile.random(lo, hi, 0.3, np.random.default_rng(seed))
        S = coil.grid(*(lo[:, None] + (hi - lo)[:, None] * g[None, :]))
        dev = np.abs(S - 1).max()
        assert 0.3 <= dev < 0.3 * 1.02, dev
        assert S.min() >= 0.7 * 0.99 and S.max() <= 1.3 * 1.01
        # smooth: neighbouring grid points (1 mm apart along x) differ by < 0.3 * pi * 2 / 40 * 2 per mm
        assert np.abs(np.diff(S, axis=2)).max() < 0.1
        # point evaluation agrees with the grid
        x, y, z = lo + (hi - lo) * np.array([0.3, 0.55, 0.8])
        assert coil(x, y, z) == pytest.approx(S[32, 22, 12], abs=1e-12)
    assert np.all(mri.CoilProfile.random(lo, hi, 0.0, np.random.default_rng(0)).grid([0, 9], [3], [4]) == 1.0)


CENTROID_SEED = 11  # rng seed of seed_centroid_errors; benchmarks/bench_test_tolerances.py varies it over 0..9


def seed_centroid_errors(seed=CENTROID_SEED, n=12):
    """``n`` isolated seeds (random size, elongation and tilt, rng ``seed``) rendered without
    noise in 0.05 mm slabs that tile z: the largest |first moment - truth| in-plane (px) and
    in z (mm), and the largest |image mass / (amplitude x volume) - 1|.  Also used by
    benchmarks/bench_test_tolerances.py."""
    rng = np.random.default_rng(seed)
    seeds = mri.seed_shapes(n, rng)
    t = 0.05
    zs = np.arange(-0.6, 0.6, t) + 0.5 * t
    rr, cc = np.mgrid[:41, :41]
    px, z, mass = [], [], []
    for i in range(n):
        one = seeds.subset([i])
        r0, c0, z0 = 20 + rng.random(), 20 + rng.random(), rng.uniform(-0.05, 0.05)
        stack = np.array([mri.draw_seeds((41, 41), [r0], [c0], [z0 - z], one, pixel_size=PX, thickness=t)
                          for z in zs], dtype=float)
        m = stack.sum()
        px += [abs((stack.sum(axis=0) * rr).sum() / m - r0), abs((stack.sum(axis=0) * cc).sum() / m - c0)]
        z.append(abs(stack.sum(axis=(1, 2)) @ zs / m - z0))
        mass.append(abs(m / (one.amplitude[0] * one.volume[0] / (t * PX * PX)) - 1))
    return dict(px=max(px), z=max(z), mass=max(mass))


def test_truth_is_the_seed_centroid():
    """An isolated seed (random size, elongation and tilt) rendered without noise in thin
    slabs that tile z: the first moments of its images are its centroid (in-plane to
    0.03 px: the k-space truncation's tails beyond the 41 px window; in z to 0.94 um: the
    slabs' midpoint rule) and their sum is its volume x amplitude (to the fine grid's 1 %).
    docs/test-tolerances.md rows "isolated seed centroids ..." (rng seeds 0..9: 0.0154 +-
    0.0046 px, 0.31 +- 0.16 um, 0.0060 +- 0.0015; the z bar is its 4-sigma bound, was 5 um)."""
    e = seed_centroid_errors()
    assert e["px"] < 0.03 and e["z"] < 0.00094 and e["mass"] < 0.01, e


TRUTH_SEED = 3  # render seed of series_truth_errors; benchmarks/bench_test_tolerances.py varies it over 0..9


def series_truth_errors(flat_field, scene, seed=TRUTH_SEED):
    """Isolated seeds (3 mm apart) of a noise-free series (one scan of 0.1 mm slices): for
    each seed well inside the image, the first moments of the magnitude image over the
    slices it reaches against its truth (row, column in px, z in mm) and its image mass /
    (amplitude x coil x volume).  Returns the seeds' table and a dict of arrays ``dy``,
    ``dx``, ``dz`` (signed errors) and ``ratio``.  Also used by
    benchmarks/bench_test_tolerances.py."""
    kw = dict(n_scans=2, z_range=(7.05, 12.95), slice_spacing=0.1, fov_x=25.0, density=0.01, snr=1e9,
              min_separation=3.0)
    r = mri.render_series(flat_field, scene, seed=seed, **kw)
    data = r.series.load(0).data.astype(float)
    sz = r.series.slice_z
    t = r.truth[r.truth.scan == 0]
    inner = t[(t.z > 7.7) & (t.z < 12.3) & (t.x_px > 12) & (t.x_px < data.shape[2] - 13) & (t.y_px > 12)
              & (t.y_px < data.shape[1] - 13)]  # (the window inside the image: render seed 0 has a seed at the wall)
    rr, cc = np.mgrid[-12:13, -12:13]
    out = {k: [] for k in ("dy", "dx", "dz", "ratio")}
    for _, s in inner.iterrows():
        r0, c0 = int(round(s.y_px)), int(round(s.x_px))
        here = np.abs(sz - s.z) < 0.5 * s.extent_z + 0.05  # the slices the seed reaches
        win = data[here, r0 - 12:r0 + 13, c0 - 12:c0 + 13]
        m = win.sum()
        out["dy"].append(win.sum(axis=(0, 2)) @ rr[:, 0] / m + r0 - s.y_px)
        out["dx"].append(win.sum(axis=(0, 1)) @ cc[0] / m + c0 - s.x_px)
        out["dz"].append(win.sum(axis=(1, 2)) @ sz[here] / m - s.z)
        out["ratio"].append(m / (1000.0 * s.amplitude * s.coil * np.pi / 6 * s.diameter ** 3 / (0.1 * PX * PX)))
    return inner, {k: np.array(v) for k, v in out.items()}


def test_series_truth_matches_its_images(flat_field, scene):
    """Isolated seeds of a noise-free rendered series: the moments of the magnitude image
    over the slices a seed reaches sit at the truth's position (the magnitude rectifies the
    ringing of the neighbours), and the image mass is proportional to amplitude x coil x
    volume (the ratio's spread is well below the coil's ~6 %; it is a few per cent above 1
    because the magnitude image rectifies the ringing's negative lobes).  docs/test-tolerances.md
    rows "noise-free series truth ..." (render seeds 0..9): the bars are their 4-sigma
    bounds (TRUTH_BARS)."""
    inner, e = series_truth_errors(flat_field, scene)
    assert len(inner) >= 15
    assert inner.coil.max() - inner.coil.min() > 0.15  # the coil profile does vary under them
    inplane = np.abs(np.concatenate([e["dy"], e["dx"]]))
    assert inplane.max() < TRUTH_BARS["px"] and np.median(inplane) < TRUTH_BARS["px_median"], e
    assert np.abs(e["dz"]).max() < TRUTH_BARS["z"], e["dz"]
    ratios = e["ratio"]
    assert ratios.std() < TRUTH_BARS["ratio_sd"], ratios
    assert TRUTH_BARS["ratio_mean"][0] < ratios.mean() < TRUTH_BARS["ratio_mean"][1], ratios
    assert (ratios * inner.coil.to_numpy()).std() > 2 * ratios.std()


# 4-sigma bounds over render seeds 0..9 (docs/test-tolerances.md rows "noise-free series truth ..."),
# rounded toward the mean: the largest in-plane error 0.150 +- 0.073 px (heavy-tailed: one seed
# of ~35 at 0.25-0.30 px in seeds 0 and 6, which failed the former 0.25; the median
# 0.016 +- 0.003 px), the largest z error 0.0057 +- 0.0017 mm (was 0.02), the ratios' sd
# 0.0144 +- 0.0024 and mean 1.0785 +- 0.0034 (were 0.02 and 1.0-1.12)
TRUTH_BARS = dict(px=0.442, px_median=0.0289, z=0.0124, ratio_sd=0.0239, ratio_mean=(1.07, 1.09))


def test_gibbs_ringing_only_with_k_space_truncation():
    """A flat disc (a 4 mm sphere cut by a 0.2 mm slab through its centre) has the Gibbs
    overshoot inside its edge and a negative lobe outside with k-space truncation (9 % and
    -5 % without a PSF, reduced by the 0.38 px Gaussian), none without."""
    big = mri.SeedShapes(np.array([4.0]), np.full((1, 3), 2.0), np.eye(3)[None], np.array([1.0]))
    kw = dict(pixel_size=PX, thickness=0.2)
    for psf, over, under in ((0.0, 1.06, -0.03), (0.38, 1.01, -0.005)):
        on = mri.draw_seeds((61, 61), [30.2], [30.4], [0.0], big, psf_sigma_px=psf, k_space=True, **kw)
        plateau = float(np.median(on[25:36, 25:36]))
        assert plateau == pytest.approx(1.0, abs=0.01)
        assert on.max() > over * plateau and on.min() < under * plateau, (psf, on.max(), on.min())
        off = mri.draw_seeds((61, 61), [30.2], [30.4], [0.0], big, psf_sigma_px=psf, k_space=False, **kw)
        assert off.max() <= 1.0 + 1e-4 and off.min() >= -1e-4, (psf, off.max(), off.min())


RICIAN_SEED = 1  # render seed of rician_background; benchmarks/bench_test_tolerances.py varies it over 0..9


def rician_background(flat_field, scene, seed=RICIAN_SEED):
    """(tracers rendered, pixels n, dict of relative errors ``mean``, ``square``, ``sd``) of
    the background of an empty cell (2 scans, 3 slices, 10 mm field of view) against the
    Rayleigh moments sigma sqrt(pi/2), 2 sigma^2, sigma sqrt(2 - pi/2).  Also used by
    benchmarks/bench_test_tolerances.py."""
    r = mri.render_series(flat_field, scene, seed=seed, n_scans=2, z_range=(5.0, 6.6), fov_x=10.0, density=1e-7)
    img = np.concatenate([r.series.load(k).data.ravel() for k in range(2)]).astype(float)
    sigma = mri.Acquisition().noise_sigma()
    return len(r.truth), img.size, dict(mean=img.mean() / (sigma * np.sqrt(np.pi / 2)) - 1,
                                        square=np.mean(img ** 2) / (2 * sigma ** 2) - 1,
                                        sd=img.std() / (sigma * np.sqrt(2 - np.pi / 2)) - 1)


# relative standard errors x sqrt(n) of a Rayleigh sample's mean (sd / mean = sqrt((4 - pi) / pi)),
# mean square (M^2 exponential: 1) and sd (sqrt((excess kurtosis + 2) / 4), excess kurtosis 0.2451)
RICIAN_SE = dict(mean=0.5227, square=1.0, sd=0.7492)


def test_rician_background_statistics(flat_field, scene):
    """The background of an empty cell is Rayleigh: mean sigma sqrt(pi/2), mean square
    2 sigma^2, sd sigma sqrt(2 - pi/2).  Analytic bars: 4 relative standard errors
    RICIAN_SE / sqrt(n) of n independent pixels (were 1 % each: 6.1, 3.2 and 4.2 of them);
    docs/test-tolerances.md rows "empty-cell Rayleigh background ..." (render seeds 0..9)
    measured the pulls: sd 1.0, 1.2, 1.2, consistent with 1 within the +-0.24 sampling error
    of a 10-seed sd (the pixels' correlation, if any, is below what 10 seeds resolve)."""
    n_tracers, n, rel = rician_background(flat_field, scene)
    assert n_tracers == 0 and n > 1e5
    for k, v in rel.items():
        assert abs(v) < 4 * RICIAN_SE[k] / np.sqrt(n), (k, v, n)


def test_ideal_acquisition_is_the_sphere_renderer():
    a = mri.Acquisition.ideal(snr=20.0)
    assert (a.aspect_max, a.signal_sd, a.coil_variation, a.k_space, a.psf_sigma, a.snr) == (1.0, 0.0, 0.0, False, 0.1,
                                                                                            20.0)
    with pytest.raises(ValueError, match="aspect_max"):
        mri.Acquisition(aspect_max=0.9)
    with pytest.raises(ValueError, match="coil_variation"):
        mri.Acquisition(coil_variation=1.2)
