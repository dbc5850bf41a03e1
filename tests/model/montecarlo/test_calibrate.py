"""a/d calibration: recover the a/d a synthetic measured field was made with."""

import numpy as np
import pytest

from model import load_scene
from model.montecarlo.calibrate import calibrate_a_over_d, mean_zone_width
from model.montecarlo.ensemble import run


def _glass(ad):
    s = load_scene("split_glass")
    mats = s.to_dict()["materials"]
    mats["glass"]["a_over_d"] = ad
    return s.replace(materials=mats)


def test_recovers_the_a_over_d_of_a_synthetic_field():
    """A field made with a/d = 1.6 (a coarse stand-in for 0.42 at scale 3.8) is fitted
    back from trials 0.8, 1.6, 3.2 made with other seeds."""
    truth = 1.6
    measured = run(_glass(truth), 400, seed=99, grid=0.5, mesh_policy="pool:10", progress=False).field
    cal = calibrate_a_over_d(measured, _glass(0.42), trial_values=(0.8, 1.6, 3.2), n=250, seed=5)
    assert cal.material == "glass"
    assert cal.exponent > 0.1                       # wider zones on coarser meshes
    # the reported error covers the miss (3 sigma) and is informative: over measured seeds
    # 99/7/3 it is 0.16-0.22 of a/d (the 6 % width error divided by the exponent, about 0.3)
    assert abs(cal.a_over_d - truth) < 3 * cal.a_over_d_err
    assert 0 < cal.a_over_d_err < 0.3 * truth
    assert cal.a_over_d == pytest.approx(truth, rel=0.25)
    assert list(cal.trials.columns) == ["a_over_d", "width", "width_err"]
    # the simulated width grows monotonically with a/d
    assert np.all(np.diff(cal.trials["width"]) > 0)


def test_zone_width_grows_with_a():
    w = [mean_zone_width(run(_glass(ad), 150, seed=1, grid=0.5, progress=False).field, (8, 26)).width
         for ad in (0.8, 3.2)]
    assert w[1] > 1.3 * w[0]


def test_bad_input_is_refused():
    closed = load_scene("closed_h10")
    f = run(_glass(3.2), 10, seed=1, grid=1.0, progress=False).field
    with pytest.raises(ValueError, match="open"):
        calibrate_a_over_d(f, closed)
    with pytest.raises(ValueError, match="no material"):
        calibrate_a_over_d(f, _glass(3.2), material="steel")
    with pytest.raises(ValueError, match="trial_values"):
        calibrate_a_over_d(f, _glass(3.2), trial_values=(1.0,))
