"""Tests of NIfTI scans (granmri.io.nifti)."""

import numpy as np
import pytest

from granmri.io import ScanError, read_scan, write_scan
from tests.granmri.io.scans import make_scan


def test_truncated_nifti(tmp_path):
    s = make_scan()
    p = write_scan(s, tmp_path / "t.nii")
    b = p.read_bytes()
    p.write_bytes(b[: len(b) // 2])
    with pytest.raises(ScanError, match="t.nii: cannot read NIfTI"):
        read_scan(p)
    pg = write_scan(s, tmp_path / "t.nii.gz")
    bg = pg.read_bytes()
    pg.write_bytes(bg[: len(bg) // 2])
    with pytest.raises(ScanError, match="t.nii.gz: cannot read NIfTI"):
        read_scan(pg)


def test_nifti_scaling_applied(tmp_path):
    import nibabel as nib

    raw = np.arange(2 * 3 * 4, dtype=np.int16).reshape(4, 3, 2)  # (x, y, slice)
    aff = np.diag([0.5, 0.25, 2.0, 1.0])
    aff[2, 3] = 10.0
    img = nib.Nifti1Image(raw, aff)
    img.header.set_slope_inter(2.5, -1.0)
    nib.save(img, tmp_path / "s.nii")
    r = read_scan(tmp_path / "s.nii")
    assert r.shape == (2, 3, 4) and r.pixel_size == (0.25, 0.5)
    assert np.allclose(r.slice_z, [10.0, 12.0]) and r.slice_thickness == 2.0
    assert np.allclose(r.data, raw.transpose(2, 1, 0) * 2.5 - 1.0)
