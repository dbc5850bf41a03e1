"""Tests of NumPy npz scans (granmri.io.npz)."""

import numpy as np
import pytest

from granmri.io import ScanError, read_scan, write_npz
from tests.granmri.io.scans import make_scan


def test_npz_quantised(tmp_path):
    s = make_scan()
    write_npz(s, tmp_path / "q.npz", dtype="uint8")
    r = read_scan(tmp_path / "q.npz")
    assert np.abs(r.data - s.data).max() <= 1000 / 255 / 2 * 1.01


def test_npz_missing_arrays(tmp_path):
    np.savez(tmp_path / "bad.npz", data=np.zeros((1, 2, 2)))
    with pytest.raises(ScanError, match=r"bad.npz: npz scan lacks array\(s\) \['pixel_size', 'slice_thickness', 'slice_z'\]"):
        read_scan(tmp_path / "bad.npz")
