"""Tests of TIFF stacks (granmri.io.tiff)."""

import json

import numpy as np
import pytest

from granmri.io import ScanError, read_scan
from tests.granmri.io.scans import make_scan


def test_tiff_sidecar_and_errors(tmp_path):
    import tifffile

    s = make_scan()
    tifffile.imwrite(tmp_path / "plain.tif", s.data, photometric="minisblack")
    with pytest.raises(ScanError, match=r"plain.tif: TIFF has no geometry .* plain.json"):
        read_scan(tmp_path / "plain.tif")
    (tmp_path / "plain.json").write_text(json.dumps(
        {"pixel_size_mm": [0.156, 0.2], "slice_z_mm": s.slice_z.tolist(), "slice_thickness_mm": 0.8}))
    assert read_scan(tmp_path / "plain.tif").same_as(s, rtol=0)
    (tmp_path / "plain.json").write_text(json.dumps({"pixel_size_mm": [0.156, 0.2]}))
    with pytest.raises(ScanError, match="plain.json: geometry needs"):
        read_scan(tmp_path / "plain.tif")
    bad = s.data.copy()
    bad[1, 3, 4] = np.nan
    tifffile.imwrite(tmp_path / "nan.tif", bad, photometric="minisblack", description=json.dumps({"granmri": {
        "pixel_size_mm": [0.156, 0.2], "slice_z_mm": s.slice_z.tolist(), "slice_thickness_mm": 0.8}}))
    with pytest.raises(ScanError, match="nan.tif: TIFF contains NaN"):
        read_scan(tmp_path / "nan.tif")


def test_imagej_tiff_geometry(tmp_path):
    import tifffile

    s = make_scan()
    tifffile.imwrite(tmp_path / "fiji.tif", s.data, imagej=True, resolution=(1 / 0.2, 1 / 0.156),
                     metadata={"spacing": 0.8, "unit": "micron", "axes": "ZYX"})
    r = read_scan(tmp_path / "fiji.tif")  # unit micron: 0.156 microns per pixel = 0.156e-3 mm
    assert r.pixel_size == pytest.approx((0.156e-3, 0.2e-3), rel=1e-6)
    tifffile.imwrite(tmp_path / "fiji_mm.tif", s.data, imagej=True, resolution=(1 / 0.2, 1 / 0.156),
                     metadata={"spacing": 0.8, "unit": "mm", "axes": "ZYX"})
    r = read_scan(tmp_path / "fiji_mm.tif")
    assert r.pixel_size == pytest.approx((0.156, 0.2), rel=1e-6) and r.slice_thickness == pytest.approx(0.8)
    assert np.allclose(r.slice_z, 0.8 * np.arange(4)) and np.array_equal(r.data, s.data)
