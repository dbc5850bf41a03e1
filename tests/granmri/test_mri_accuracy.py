"""Accuracy of granmri.mri.analyze against the known field of a rendered series, with
bars from the seed-to-seed spread (benchmarks/bench_test_tolerances.py,
docs/test-tolerances.md): the plateau levels (the slider step's scale), the zone centres
and the zone widths, not only an RMS."""

import numpy as np
import pytest
from scipy.special import erf

from data_synthetic.mri import render_series
from granmri.fields import field_rms_difference, make_field
from granmri.mri import analyze
from granmri.profiles import zone_table
from model import load_scene

SCENE = load_scene("open_y066")
WIDTH = 1.5  # erf width of the toy field, mm


def toy_field(slope=0.3, width=WIDTH):
    y = np.linspace(0, 40, 161)
    z = np.linspace(0, 34, 69)
    Y, Z = np.meshgrid(y, z)
    return make_field(y, z, 0.5 * (1 + erf((Y - (20 + slope * Z)) / width)), source="toy erf field")


def mri_accuracy(seed, **render):
    """Measured against true field of one rendered series (6 scans, 5 slices, 25 mm field
    of view): plateau means of D where the truth is within 0.005 of 0 or 1, the largest
    zone-centre error, the median and largest |zone-centre error| and the median and
    largest |zone-width error| (mm) over the heights.
    Also used by benchmarks/bench_test_tolerances.py."""
    field = toy_field()
    kw = dict(n_scans=6, z_range=(10.0, 13.2), fov_x=25.0)
    kw.update(render)
    rendered = render_series(field, SCENE, seed=seed, **kw)
    series = rendered.series
    fld = analyze(series).field
    truth = field["D"].interp(y=fld["y"], z=fld["z"]).values
    D = fld["D"].values
    fin = np.isfinite(D)
    moving = fin & (truth > 0.995)
    fixed = fin & (truth < 0.005)
    zt = zone_table(fld)
    zc = 20 + 0.3 * zt["z"].to_numpy()
    assert zt["ok"].all()
    dc = zt["center"].to_numpy() - zc
    dw = zt["width"].to_numpy() - WIDTH
    rms = field_rms_difference(fld, field).rms   # as test_mri.py::test_field_matches_truth: the field's cell means
    return dict(rms=rms, moving=float(D[moving].mean()), fixed=float(D[fixed].mean()),
                center_median=float(np.median(np.abs(dc))), center_max=float(np.max(np.abs(dc))),
                width_median=float(np.median(dw)), width_max=float(np.max(np.abs(dw))))


@pytest.fixture(scope="module")
def acc():
    return mri_accuracy(11)


def test_plateaus_at_zero_and_one(acc):
    """D is dx / step: the moving plateau is 1 and the fixed one 0.  Over 10 seeds the
    moving plateau is 0.99976 +- 0.00054 and the fixed one 0.00014 +- 0.00026 on the
    realistic renderer of issue 12 (docs/test-tolerances.md rows "MRI moving plateau",
    "MRI fixed plateau"); bars at about 4 sigma (every seed passes).  A slider step 2 % off moves the moving plateau by 0.02."""
    assert abs(acc["moving"] - 1.0) < 0.0024, acc
    assert abs(acc["fixed"]) < 0.001, acc


def test_zone_centres_and_widths(acc):
    """Zone centre and width over the heights against the field's 20 + 0.3 z and its erf
    width.  The field is binned in 1 mm cells: a box average of width dy adds dy^2 / 12
    to the profile's variance w^2 / 2, so the binned erf width is sqrt(w^2 + dy^2 / 6)
    = 1.5546 mm for w = 1.5 mm (measured on the realistic renderer of issue 12: median
    width error 0.054 +- 0.021 mm over 10 seeds, row "MRI zone width (median over
    heights)").  Median |centre error| 0.031 +- 0.016 mm (row "MRI zone centre (median
    over heights)"; 0.046 +- 0.024 before the clip spared the tracers of steep cells,
    0.046 +- 0.048 on the spheres before).  Bars at 4 sigma around the
    expectation (the width's a little inside it, every seed passes).  The largest errors over the heights are heavy-tailed (one height of one
    seed in ten has its transition cell empty and fits a step sharper than the 1 mm
    cells, see docs/test-tolerances.md), so the medians are tested."""
    binned = np.sqrt(WIDTH ** 2 + 1.0 / 6.0) - WIDTH
    assert abs(acc["width_median"] - binned) < 0.084, acc
    assert acc["center_median"] < 0.094, acc
