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
    sectors of _DIRS measured, not only +x), with the step as its displacement."""
    mc = check_motion(_moving(np.random.default_rng(2), dx, dy), 2.5)
    assert mc.direction == seen and mc.agrees == (seen == "+x")
    assert abs(mc.displacement_mm - 2.5) < 0.02
    assert mc.counts[seen] > 800
