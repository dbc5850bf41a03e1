"""Scan geometry and intensity scaling that real data have and granmri's own writers
would not test: per-frame ParaVision slopes and offsets that differ between frames (a
real banana header edited in tmp_path, decoded in the test with numpy), and DICOM and
NIfTI written by third-party writers (pydicom, nibabel) with non-square pixels, a slice
thickness different from the spacing, and per-file rescale slopes."""

import numpy as np
import pytest

from granmri.io import read_scan
from tests.granmri.io.test_real_files import BANANA, _copy, _set_records

SLOPES = np.array([1.5, 11.0270188718677, 0.25, 3.0, 7.125])
OFFSETS = np.array([0.0, -10.0, 5.5, 100.0, -3.25])


def test_paravision_per_frame_slope_and_offset_follow_their_frame(tmp_path):
    """The banana's real 2dseq (5 frames of int16) with its real visu_pars edited to five
    different slopes and offsets and the slice positions given in descending order
    (z = 4, 2, 0, -2, -4): each frame is scaled by its own slope and offset and stays with
    its position when the slices are sorted.  Reference: numpy.fromfile of the 2dseq
    (little-endian int16, frames of 64 rows x 80 columns), raw * slope_k + offset_k,
    frames reversed.  A reader that used the first slope for every frame, or sorted the
    frames without their scaling, fails."""
    scan_dir = _copy(BANANA, tmp_path / "banana")
    vp = scan_dir / "pdata/1/visu_pars"
    _set_records(vp, VisuCoreDataSlope="( 5 )\n" + " ".join(repr(float(s)) for s in SLOPES),
                 VisuCoreDataOffs="( 5 )\n" + " ".join(repr(float(o)) for o in OFFSETS),
                 VisuCorePosition="( 5, 3 )\n-22 -21.2 4 -22 -21.2 2 -22 -21.2 0 -22 -21.2 -2 -22 -21.2 -4")
    raw = np.fromfile(scan_dir / "pdata/1/2dseq", dtype="<i2").reshape(5, 64, 80).astype(np.float64)
    ref = raw * SLOPES[:, None, None] + OFFSETS[:, None, None]
    s = read_scan(scan_dir)
    np.testing.assert_allclose(s.slice_z, [-4, -2, 0, 2, 4], atol=1e-9)
    np.testing.assert_allclose(s.data, ref[::-1], rtol=1e-6, atol=1e-6 * np.abs(ref).max())
    assert s.pixel_size == pytest.approx((44 / 64, 44 / 80))  # non-square: 0.6875 x 0.55 mm
    assert s.slice_thickness == pytest.approx(1.5)  # 1.5 mm slices every 2 mm


def _pydicom_series(folder, *, pixel_spacing=(0.3, 0.156), thickness=1.5, spacing=2.0, n=4, seed=0):
    """An MR series written by pydicom (not by granmri): n single-frame files, axial,
    positions ``spacing`` apart in shuffled file order, each with its own RescaleSlope and
    RescaleIntercept.  Returns the expected data (slice, row, col) sorted by z and z."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, MRImageStorage, generate_uid

    rng = np.random.default_rng(seed)
    rows, cols = 12, 20
    series_uid, study_uid, frame_uid = generate_uid(), generate_uid(), generate_uid()
    z = -3.0 + spacing * np.arange(n)
    expected = []
    order = rng.permutation(n)
    for k in range(n):
        raw = rng.integers(0, 4000, (rows, cols)).astype(np.uint16)
        slope, inter = 0.5 + 0.75 * k, -20.0 + 13.0 * k
        expected.append(raw * slope + inter)
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = MRImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = MRImageStorage, meta.MediaStorageSOPInstanceUID
        ds.Modality = "MR"
        ds.SeriesInstanceUID, ds.StudyInstanceUID, ds.FrameOfReferenceUID = series_uid, study_uid, frame_uid
        ds.InstanceNumber = int(k + 1)
        ds.Rows, ds.Columns = rows, cols
        ds.PixelSpacing = [f"{pixel_spacing[0]:g}", f"{pixel_spacing[1]:g}"]
        ds.SliceThickness = f"{thickness:g}"
        ds.SpacingBetweenSlices = f"{spacing:g}"
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [-10.0, -5.0, float(z[k])]
        ds.RescaleSlope, ds.RescaleIntercept = f"{slope:g}", f"{inter:g}"
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
        ds.PixelData = raw.tobytes()
        ds.save_as(folder / f"IM{order[k]:04d}.dcm", enforce_file_format=True)
    return np.array(expected), z


def test_pydicom_series_non_square_pixels_thickness_and_per_file_rescale(tmp_path):
    """pydicom writes the series; granmri reads pixel size (row, col) = PixelSpacing
    (0.3, 0.156), thickness 1.5 mm (not the 2 mm spacing), z sorted, each file's rescale
    applied to its own slice."""
    folder = tmp_path / "dcm"
    folder.mkdir()
    data, z = _pydicom_series(folder)
    s = read_scan(folder)
    assert s.pixel_size == pytest.approx((0.3, 0.156), abs=1e-9)
    assert s.slice_thickness == pytest.approx(1.5)
    np.testing.assert_allclose(s.slice_z, z, atol=1e-6)
    assert np.diff(s.slice_z) == pytest.approx(np.full(3, 2.0))
    np.testing.assert_allclose(s.data, data, rtol=1e-6)


def test_nibabel_written_nifti_anisotropic_voxels_and_scaling(tmp_path):
    """nibabel writes a NIfTI with voxels 0.156 (x) x 0.3 (y) x 2.0 (slice) mm and
    scl_slope 2.5, scl_inter -7: granmri reads pixel_size (row = y, col = x) = (0.3,
    0.156), slices 2 mm apart, data (slice, row, col) = raw.T * 2.5 - 7."""
    import nibabel as nib

    rng = np.random.default_rng(1)
    raw = rng.integers(0, 1000, (20, 12, 4)).astype(np.int16)  # nibabel order (x, y, slice)
    img = nib.Nifti1Image(raw, np.diag([0.156, 0.3, 2.0, 1.0]))
    img.header.set_slope_inter(2.5, -7.0)
    path = tmp_path / "aniso.nii"
    nib.save(img, path)
    s = read_scan(path)
    assert s.pixel_size == pytest.approx((0.3, 0.156), abs=1e-6)
    np.testing.assert_allclose(s.slice_z, 2.0 * np.arange(4), atol=1e-6)
    np.testing.assert_allclose(s.data, raw.transpose(2, 1, 0) * 2.5 - 7.0, rtol=1e-6)
