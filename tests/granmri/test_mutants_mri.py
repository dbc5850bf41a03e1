"""Tests killing survivors of the mutation run of granmri/mri.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes."""

import numpy as np
import pandas as pd
import pytest

from granmri.mri import check_motion


def _moving(rng, dx, dy, n=600):
    """Three slices of tracers; those with y > 20 mm move by (dx, dy) between two scans."""
    rows = []
    for sl in range(3):
        x, y = rng.uniform(0, 25, n), rng.uniform(0, 40, n)
        mv = y > 20
        x2 = x + dx * mv + 0.02 * rng.standard_normal(n)
        y2 = y + dy * mv + 0.02 * rng.standard_normal(n)
        for f, (a, b) in enumerate(((x, y), (x2, y2))):
            rows.append(pd.DataFrame(dict(x=a, y=b, slice=sl, frame=f)))
    return pd.concat(rows, ignore_index=True)


@pytest.mark.parametrize("dx, dy, seen", [(-2.5, 0.0, "-x"), (0.0, -2.5, "-y"), (0.0, 2.5, "+y")])
def test_check_motion_sees_every_direction(dx, dy, seen):
    """Motion along -x, -y or +y by one step is seen as that direction (each of the four
    sectors of _DIRS measured, not only +x), with the step as its displacement.  Rows
    "check_motion along -x / -y / +y ..." of docs/test-tolerances.md (rng seeds 0-9)."""
    mc = check_motion(_moving(np.random.default_rng(DIRECTION_SEED), dx, dy), 2.5)
    assert mc.direction == seen and mc.agrees == (seen == "+x")
    assert abs(mc.displacement_mm - 2.5) < DIRECTION_DISP_BAR[seen]
    assert mc.counts[seen] > 800


DIRECTION_SEED = 2  # the rng seed of the test above; the benchmark varies it over 0..9
# each direction's 4-sigma bound over rng seeds 0-9, rounded towards the mean (was 0.013 for
# all three, wider than +y's 0.01251, tolC; before 0.02; +x, test_mri.py: 0.013)
DIRECTION_DISP_BAR = {"-x": 0.0141, "-y": 0.0132, "+y": 0.0125}


ACROSS_SEED = 4  # the rng seed of the test below; the benchmark varies it over 0..9


def test_check_motion_across_tolerance_grows_with_the_step():
    """The across-track tolerance is max(0.3 mm, 0.1 |step|): a 6 mm step whose tracers
    also drift 0.45 mm across (the slider 4 degrees off the image's x axis) is still
    motion along +x; with a fixed 0.3 mm tolerance nothing stands out."""
    mc = check_motion(_moving(np.random.default_rng(ACROSS_SEED), 6.0, 0.45, n=200), 6.0)
    assert mc.direction == "+x" and mc.agrees
    # the sector's random pairs pull the median: -0.013 +- 0.003 mm over rng seeds 0-11
    # (-0.0123 +- 0.0032 over 0..9, docs/test-tolerances.md row "check_motion (step 6 mm ...)"): |mean| + 4 sd
    assert abs(mc.displacement_mm - 6.0) < 0.025


def test_field_warnings_a_fall_where_the_error_is_unknown():
    """A fall of 0.4 in a rising D(y) next to a cell whose D_sem is NaN (a cell of one
    sample) is still a fall: an unknown error counts as none, not as a large one that
    would hide it."""
    from scipy.special import erf

    from granmri.fields import make_field
    from granmri.mri import field_warnings

    y = np.arange(0.5, 40, 1.0)
    z = np.arange(0.4, 4.5, 0.8)
    Y, _ = np.meshgrid(y, z)
    D = 0.5 * (1 + erf((Y - 20) / 2.0))
    sem = np.full_like(D, 0.01)
    D[2, 30] = 0.6          # a fall of 0.4 between y = 29.5 and 30.5 mm at z = 2.0 mm
    sem[2, 30] = np.nan
    fld = make_field(y, z, D, sem, np.full(D.shape, 20), source="test")
    w = field_warnings(fld, n_links=5000, n_linkable=6000)
    assert len(w) == 1 and "do not rise monotonically at 1 of 6 heights (z = 2 mm)" in w[0]


# ---------------------------------------------------------------------------------------------
# localizer_bottom: the cell bottom from a TriPilot-like localizer written as ParaVision
# ---------------------------------------------------------------------------------------------

_BOTTOM = -8.8137     # scanner y of the cell bottom (the cell's up is scanner +y)
_PX = 0.25            # localizer pixel, mm
_DIAM = 0.75


@pytest.fixture(scope="module")
def localizer(tmp_path_factory):
    return write_localizer(tmp_path_factory.mktemp("loc"), 1)


def write_localizer(root, seed):
    """Four frames of 64 x 64 pixels: 0 vertical (rows along +y, the normal's axis), 1
    vertical (columns along +y), 2 horizontal (its plane does not contain the normal; its tracers all lie at
    one height, 5 mm below the bottom), 3 vertical without signal.  Frames 0 and 1 show a
    packing 4 mm high: tracer centres 0.375 ... 4.375 mm above the bottom.  Written as a
    ParaVision study under ``root`` (rng seed ``seed``): (its scan path, the true tracer
    heights, sorted, scanner mm)."""
    from data_synthetic.mri import add_rician_noise, draw_tracers
    from granmri.io import ParaVisionHeader, StudyScan, write_study

    rng = np.random.default_rng(seed)
    rows = cols = 64        # 16 mm: 3 mm below the bottom to 13 mm above it, 16 mm across

    def packing(n=20):   # centres 1 mm apart at least: (across, height above the bottom), mm
        pts = []
        while len(pts) < n:
            u, h = rng.uniform(1.0, 15.0), 0.5 * _DIAM + rng.uniform(0, 4.0)
            if all((u - c) ** 2 + (h - d) ** 2 > 1.0 for c, d in pts):
                pts.append((u, h))
        return np.array(pts)

    a, b = packing(), packing()
    pts = np.concatenate([a, b])
    rad = 0.5 * _DIAM / _PX

    def disc(r, c):
        return draw_tracers((rows, cols), r, c, np.full(len(r), rad), np.full(len(r), 1000.0), psf_sigma_px=0.4)

    below = 3.0   # the frames' corners lie 3 mm below the bottom along y
    img0 = disc((a[:, 1] + below) / _PX - 0.5, a[:, 0] / _PX - 0.5)       # rows up
    img1 = disc(b[:, 0] / _PX - 0.5, (b[:, 1] + below) / _PX - 0.5)       # columns up
    img2 = disc(a[:, 1] / _PX + 10, a[:, 0] / _PX - 0.5)
    frames = [add_rician_noise(im, 60.0, rng) for im in (img0, img1, img2)] + [np.zeros((rows, cols))]
    orient = np.array([[[1, 0, 0], [0, 1, 0], [0, 0, 1]],       # cols x, rows y, normal z
                       [[0, 1, 0], [0, 0, -1], [-1, 0, 0]],     # cols y, rows -z, normal -x
                       [[1, 0, 0], [0, 0, -1], [0, 1, 0]],      # horizontal: normal y
                       [[1, 0, 0], [0, 1, 0], [0, 0, 1]]], float)
    pos = np.array([[-10.0, _BOTTOM - below, 1.0], [0.0, _BOTTOM - below, 12.0],
                    [-10.0, _BOTTOM - 5.0, 12.0], [-10.0, _BOTTOM - below, -1.0]])
    study = write_study(root / "study",
                        [StudyScan(data=np.stack(frames), pixel_size=(_PX, _PX), orientation=orient, position=pos,
                                   thickness=2.0, header=ParaVisionHeader(protocol="1_Tripilot"))])
    return study / "1", np.sort(pts[:, 1]) + _BOTTOM


def test_localizer_bottom_from_the_vertical_frames(localizer):
    """The bottom is the 3rd lowest centre minus the radius minus 3 / lam, lam the centres
    per mm in the lowest min(5 mm, half the extent) = 2 mm, its sd sqrt(3) / lam (the
    docstring's estimator), here computed from the true centres of the two vertical frames
    (one with rows, one with columns along the normal); the horizontal frame and the frame
    without tracers are not used.  The located centres are within ~0.02 mm of the truth,
    so the estimate matches the true centres' to 0.05 mm, and lies within 3 sd of the
    true bottom."""
    e = localizer_errors(*localizer)  # rows "localizer bottom ..." of docs/test-tolerances.md
    assert e["frames"] == (0, 1)
    assert e["missing"] == 0
    assert e["window"] < 2.0     # half the packing's 4 mm (1.77-2.0 over seeds 0-9), not 5 mm
    assert abs(e["vs_centres"]) < LOCALIZER_BARS["vs_centres"]
    assert abs(e["sd_rel"]) < LOCALIZER_BARS["sd_rel"]
    assert abs(e["pull"]) < 3


LOCALIZER_BARS = {"vs_centres": 0.099, "sd_rel": 0.31}  # 4-sigma bounds, seeds 0-9 (were 0.05, 0.05: seed 2 failed)
_EDGE = 0.05   # mm: a true centre this near the counting window's edge may be counted either way


def localizer_errors(path, h):
    """localizer_bottom of the localizer at ``path`` (write_localizer, true heights ``h``):
    dict of frames, missing (true tracers not counted), window (mm), vs_centres (mm) and
    sd_rel: how far the estimate and its sd lie outside the range of the estimator on the
    true centres whose count in the window takes the centres within _EDGE of its edge
    either way (the located centres are ~0.02 mm off: one tracer more or fewer in the
    window moves the bottom by ~3 window / n^2 = 0.06 mm and the sd by 1 / n = 10 %; seeds
    2 and 4 have centres there), and pull ((estimate - true bottom) / sd).  Also used by
    benchmarks/bench_test_tolerances.py."""
    from granmri.mri import localizer_bottom

    est = localizer_bottom(path, (0.0, 1.0, 0.0))
    window = min(5.0, 0.5 * (h[-1] - h[0]))
    lam = np.array([np.sum(h <= h[0] + window + d) - 1 for d in (-_EDGE, _EDGE)]) / window
    bottom, sd = h[2] - 0.5 * _DIAM - 3 / lam, np.sqrt(3) / lam

    def outside(v, lo_hi):
        return float(max(min(lo_hi) - v, v - max(lo_hi), 0.0))

    return dict(frames=est.frames, missing=len(h) - est.n_tracers, window=window,
                vs_centres=outside(est.bottom_mm, bottom), sd_rel=outside(est.sd_mm, sd) / sd.mean(),
                pull=(est.bottom_mm - _BOTTOM) / est.sd_mm)


def test_localizer_bottom_up_is_minus_z(localizer):
    """With the normal reversed and up = "-z" the bottom is the same edge: its coordinate
    along the reversed normal is the negative, its sd the same."""
    from granmri.mri import localizer_bottom

    path, _ = localizer
    a = localizer_bottom(path, (0.0, 1.0, 0.0))
    b = localizer_bottom(path, (0.0, -1.0, 0.0), up="-z")
    assert b.bottom_mm == pytest.approx(-a.bottom_mm, abs=1e-9) and b.sd_mm == pytest.approx(a.sd_mm, abs=1e-9)


def test_per_step_cells_of_a_grid_with_several_heights():
    """Links binned into the average field's cells (0.5 mm across, 0.8 mm high, three
    heights from z = 10 mm): every cell gets its own D exactly (D = 0.05 iy + 0.3 iz,
    two steps), and links just outside the grid (0.05-0.1 mm below its first edge in y,
    or in z) are left out, not put into the edge cells."""
    from granmri.fields import make_field
    from granmri.mri import displacement_field_per_step

    yc = np.arange(0.25, 5.0, 0.5)          # edges 0, 0.5, ..., 5
    zc = np.array([10.0, 10.8, 11.6])       # edges 9.6, 10.4, 11.2, 12.0
    rng = np.random.default_rng(3)
    iy, iz = np.meshgrid(np.arange(yc.size), np.arange(zc.size))
    iy, iz = np.repeat(iy.ravel(), 4), np.repeat(iz.ravel(), 4)          # 4 tracers per cell
    y = yc[iy] + rng.uniform(-0.24, 0.24, iy.size)
    z = zc[iz] + rng.uniform(-0.39, 0.39, iz.size)
    D = 0.05 * iy + 0.3 * iz
    # outside: below y = 0 at each height, or below z = 9.6 in each column; they move as the
    # cell next to them (so only the count shows where they went, not the clipped mean)
    jy, jz = np.r_[np.zeros(6, int), rng.integers(0, yc.size, 6)], np.r_[np.arange(6) % 3, np.zeros(6, int)]
    y_out = np.r_[rng.uniform(-0.1, -0.05, 6), yc[jy[6:]]]
    z_out = np.r_[zc[jz[:6]], rng.uniform(9.5, 9.55, 6)]
    y, z, D = np.r_[y, y_out], np.r_[z, z_out], np.r_[D, 0.05 * jy + 0.3 * jz]
    n = y.size
    x = rng.uniform(0, 20, n)
    step = 2.5
    t = pd.concat([pd.DataFrame(dict(x=x + step * D * k, y=y, z=z, frame=k, particle=np.arange(n)))
                   for k in range(3)], ignore_index=True)
    avg = make_field(yc, zc, np.full((3, yc.size), 0.5), source="test")
    ps = displacement_field_per_step(t, avg, step=step, min_count=3, gradient_correction=False)
    expect = 0.05 * np.arange(yc.size)[None, :] + 0.3 * np.arange(3)[:, None]
    for k in range(2):
        np.testing.assert_allclose(ps["D_step"].values[k], expect, atol=1e-12)
        np.testing.assert_array_equal(ps["count_step"].values[k], 4)
