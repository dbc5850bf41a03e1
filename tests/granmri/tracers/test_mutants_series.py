"""Tests killing the survivors of the mutation run of granmri/tracers/series.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes.
The series are duck-typed stand-ins: only the attributes the functions read."""

from types import SimpleNamespace as NS

import numpy as np

from granmri.tracers import frame_numbers, xy_view


def test_frame_numbers_from_frames_and_from_the_last_integer_of_names():
    assert frame_numbers(NS(scans=[None] * 3, frames=[3, 5, 6])).tolist() == [0, 2, 3]
    named = NS(scans=[NS(name=f"s1_echo2_{k:04d}.dcm") for k in (10, 12, 13)])
    assert frame_numbers(named).tolist() == [0, 2, 3]      # the last integer, not the first (1)


def _series(series_z, n_slices):
    scan = NS(data=np.zeros((n_slices, 4, 5)), pixel_size=(0.2, 0.3), slice_z=np.arange(n_slices) * 2.0,
              slice_thickness=1.5)
    return NS(load=lambda i: scan, slice_z=series_z, image_xy=lambda d: d, x_axis="cols")


def test_xy_view_takes_the_series_heights_only_with_one_per_slice():
    """The series' slice heights are used when there is one per slice of the scan; a
    list of another length (too short or too long) leaves the scan's own."""
    own = np.arange(3) * 2.0
    np.testing.assert_array_equal(xy_view(_series(np.array([7.0, 8.0, 9.0]), 3), 0).slice_z, [7.0, 8.0, 9.0])
    for wrong in (np.array([7.0, 8.0]), np.array([7.0, 8.0, 9.0, 10.0])):
        v = xy_view(_series(wrong, 3), 0)
        np.testing.assert_array_equal(v.slice_z, own)
    v = xy_view(_series(None, 3), 1)
    assert v.index == 1 and v.pixel_size == (0.2, 0.3) and v.slice_thickness == 1.5
