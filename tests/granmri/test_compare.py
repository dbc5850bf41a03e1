"""Experiment beside model: field differences and zone-centre differences."""

import json

import numpy as np
import pytest

from granmri.compare import compare_fields, profile_axis, write_comparison
from granmri.fields import make_field
from granmri.profiles import erf_step


def open_field(shift=0.0, noise=0.0, seed=0):
    y = np.arange(0.25, 40, 0.5)
    z = np.arange(0.5, 34, 1.0)
    D = erf_step(y[None, :], 20 + 0.25 * z[:, None] + shift, 1.5)
    D = D + np.random.default_rng(seed).normal(0, noise, D.shape) if noise else D
    return make_field(y, z, D, np.full(D.shape, max(noise, 1e-3)), scene={"cell": "open", "name": "o"})


def closed_field(shift=0.0):
    y = np.arange(0.25, 45, 0.5)
    z = np.arange(0.25, 40, 0.5)
    top = 10 + 0.004 * y * (45 - y)  # an arch
    D = 1 - erf_step(z[:, None], top[None, :] + shift, 1.0)
    return make_field(y, z, D, np.full(D.shape, 1e-3), scene={"cell": "closed", "name": "c"})


def test_profile_axis_follows_the_cell():
    assert profile_axis(open_field()) == "y"
    assert profile_axis(closed_field()) == "z"


def test_open_cell_zone_shift_is_measured_along_y():
    c = compare_fields(open_field(shift=0.2), open_field())
    assert c["along"] == "y"
    assert c["zone_center_max_abs_diff"] == pytest.approx(0.2, abs=1e-3)
    assert all(r["diff"] == pytest.approx(0.2, abs=1e-3) for r in c["zone_center_diff"])
    # a step of erf width w shifted by d << w differs by d D'(y): RMS d / sqrt(w sqrt(2 pi) L)
    # over a row of length L (second order in d / w = 0.13: below 2 %)
    assert c["rms"] == pytest.approx(0.2 / np.sqrt(1.5 * np.sqrt(2 * np.pi) * 40.0), rel=0.02)


def test_closed_cell_zone_shift_is_measured_along_z():
    c = compare_fields(closed_field(shift=-0.3), closed_field())
    assert c["along"] == "z"
    assert c["zone_center_rms_diff"] == pytest.approx(0.3, abs=1e-3)
    assert "y" in c["zone_center_diff"][0]


def noise_rms_error(seed):
    """The RMS difference (relative to 0.02) between a field with added normal noise of sd
    0.02 (rng seed ``seed``) and the noiseless field, minus 1.  Also used by
    benchmarks/bench_test_tolerances.py."""
    return compare_fields(open_field(noise=0.02, seed=seed), open_field())["rms"] / 0.02 - 1.0


def test_identical_fields_and_noise_level():
    """Row "compare_fields: RMS of added noise 0.02 ..." of docs/test-tolerances.md."""
    assert compare_fields(open_field(), open_field())["rms"] == 0.0
    # the RMS of N = 2720 normal deviates scatters by 1 / sqrt(2 N) = 1.36 % (relative): the bar
    # 5 % is 3.7 sigma of that (measured over seeds 0-9: see the row)
    assert abs(noise_rms_error(3)) < 0.05


def test_write_comparison_report(tmp_path):
    cmp = write_comparison(open_field(shift=0.1), open_field(), tmp_path, dataset="unit")
    for f in ("comparison.png", "comparison.json", "summary.md", "summary.png"):
        assert (tmp_path / f).stat().st_size > 0
    back = json.loads((tmp_path / "comparison.json").read_text())
    assert back["zone_center_max_abs_diff"] == pytest.approx(cmp["zone_center_max_abs_diff"])
    assert "0.100" in (tmp_path / "summary.md").read_text()


def test_fields_of_different_cells_are_refused(tmp_path):
    """analyze_mri.py --compare against a field of another cell printed an RMS."""
    from granmri.compare import check_field_scene

    with pytest.raises(ValueError, match=r"reference field is of another cell than the measured field: cell 'closed'"):
        compare_fields(open_field(), closed_field())
    moved = open_field()
    moved = moved.assign_coords(y=moved.y + 100.0)  # same kind of cell, no overlap
    moved.attrs["scene"] = "{}"
    with pytest.raises(ValueError, match=r"covers y 100.25..139.75.*only 0% of the measured field's cells"):
        compare_fields(open_field(), moved)
    # and the report (its cell means, on the measured cells, would pass the overlap test)
    for other, match in ((closed_field(), "another cell"), (moved, "only 0% of the measured field's cells")):
        with pytest.raises(ValueError, match=match):
            write_comparison(open_field(), other, tmp_path)

    class Scene:
        width, height = 40.0, 34.0

        def to_dict(self):
            return {"name": "s", "cell": "open", "width": 40.0, "height": 34.0}

    check_field_scene(open_field(), Scene())  # spans the cell to within a grid cell
    with pytest.raises(ValueError, match=r"f.nc is of another cell than the scene 's': cell 'closed'"):
        check_field_scene(closed_field(), Scene(), name="f.nc")
    with pytest.raises(ValueError, match=r"f.nc: z spans 0.5..16.5 mm, but the cell of scene 's' spans z 0..34"):
        check_field_scene(open_field().isel(z=slice(0, 17)), Scene(), name="f.nc")


def test_summary_states_a_verdict_beside_each_bar(tmp_path):
    write_comparison(open_field(shift=0.35), open_field(), tmp_path, dataset="d")  # RMS 0.029, centre 0.35 mm
    md = (tmp_path / "summary.md").read_text()
    assert "(bar 0.3 mm: ABOVE the bar)" in md and "(bar 0.03: within the bar)" in md


def test_reference_centre_is_measured_by_the_measured_fields_estimator():
    """The zone centre of a profile that is not an erf depends on the fit's weights; the
    reference is fitted at the measured cells with the measured field's D_sem, so a
    measured field holding exactly the reference's cell means differs by nothing, whatever
    the reference's own D_sem.  (Fitted with its own weights, as before 2026-12-19, the
    reference's centre moves by more than 0.1 mm here.)"""
    from granmri.fields import cell_means
    from granmri.profiles import zone_table

    yr = np.arange(0.025, 40, 0.05)
    zr = np.arange(0.25, 4, 0.5)
    # a skewed band: a sharp rise and a long tail
    D = 0.6 * erf_step(yr, 18.0, 0.6) + 0.4 * erf_step(yr, 22.0, 3.0)
    Dr = np.tile(D, (zr.size, 1))
    sem = 1e-3 + 0.05 * np.exp(-((yr - 18.0) / 1.0) ** 2)      # the reference's own errors, peaked at the rise
    ref = make_field(yr, zr, Dr, np.tile(sem, (zr.size, 1)), scene={"cell": "open", "name": "o"})
    cells = make_field(np.arange(0.5, 40, 1.0), np.arange(0.4, 4, 0.8), np.zeros((5, 40)),
                       scene={"cell": "open", "name": "o"})
    meas = cell_means(ref, cells)
    meas["D_sem"] = (("z", "y"), np.full(meas["D"].shape, 0.01))
    meas["count"] = (("z", "y"), np.full(meas["D"].shape, 10))
    c = compare_fields(meas, ref)
    assert c["rms"] < 1e-12 and len(c["zone_center_diff"]) == 5
    assert c["zone_center_max_abs_diff"] < 1e-6
    own = zone_table(cell_means(ref, cells))["center"].to_numpy()   # the reference with its own weights
    assert np.all(np.abs(own - zone_table(meas)["center"].to_numpy()) > 0.1)
