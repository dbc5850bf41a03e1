"""The readers on real public scanner files (tests/data, issue 11 items 4 and 5).

Each file of ``tests/data/README.md`` is either read equal to an independent reference
(nibabel, pydicom, tifffile, or for ParaVision ``visu_pars`` + ``numpy.fromfile`` of
``2dseq``: data, pixel size, slice heights, thickness) or refused with a ScanError
whose message says what the file is and what was expected.  Variants (gunzipped copies,
subsets of a folder, modified headers) are built in ``tmp_path``; the files in
tests/data are never changed.
"""

import gzip
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from granmri.io import Scan, ScanError, read_scan, write_scan
from granmri.io.jcamp import read_jcamp
from tests.granmri.io.scans import make_scan

DATA = Path(__file__).resolve().parents[2] / "data"
BANANA = DATA / "bruker_banana" / "good"
LOCALIZER = DATA / "brukerMRI" / "100"
MR2 = DATA / "pydicom" / "98892003" / "MR2"


# --------------------------------------------------------------------------------------
# references, independent of granmri.io's readers
# --------------------------------------------------------------------------------------

def _assert_equal(scan, data, pixel_size, slice_z, thickness, *, rtol=1e-6):
    """``scan`` has the reference's data, pixel size (row, col), ascending slice heights
    and thickness (None: none given)."""
    data = np.asarray(data, dtype=np.float64)
    assert scan.shape == data.shape
    assert np.allclose(scan.data, data, rtol=rtol, atol=0)
    assert scan.pixel_size == pytest.approx(tuple(pixel_size), abs=1e-6)
    assert np.allclose(scan.slice_z, slice_z, atol=1e-4, rtol=0)
    if thickness is None:
        assert scan.slice_thickness is None
    else:
        assert scan.slice_thickness == pytest.approx(thickness, abs=1e-6)


def _pv_reference(pdata):
    """Minimal ParaVision decode: raw x slope + offset per frame, px = extent / size,
    z = VisuCorePosition . VisuCoreOrientation[6:9]."""
    vp = read_jcamp(pdata / "visu_pars")
    size = np.asarray(vp["VisuCoreSize"])
    n = int(vp["VisuCoreFrameCount"])
    raw = np.fromfile(pdata / "2dseq", dtype="<i2").reshape(n, size[1], size[0]).astype(float)
    data = raw * np.asarray(vp["VisuCoreDataSlope"], float)[:, None, None] \
        + np.asarray(vp["VisuCoreDataOffs"], float)[:, None, None]
    ext = np.asarray(vp["VisuCoreExtent"], float)
    pos = np.asarray(vp["VisuCorePosition"], float).reshape(-1, 3)
    orient = np.asarray(vp["VisuCoreOrientation"], float).reshape(-1, 9)
    z = np.einsum("ij,ij->i", pos, orient[:, 6:9])
    return data, (ext[1] / size[1], ext[0] / size[0]), z, float(np.ravel(vp["VisuCoreFrameThickness"])[0])


def _dicom_reference(files):
    """pydicom: pixel_array x RescaleSlope + RescaleIntercept, PixelSpacing, z =
    ImagePositionPatient . (row x col), SliceThickness (None if empty), for single-frame
    files and enhanced multi-frame files (functional groups), sorted by z."""
    import pydicom

    imgs, zs, ps, ts = [], [], set(), set()
    for f in files:
        ds = pydicom.dcmread(f)
        arr = ds.pixel_array.astype(np.float64)
        if "PerFrameFunctionalGroupsSequence" in ds:
            shared = ds.SharedFunctionalGroupsSequence[0]
            for i, fg in enumerate(ds.PerFrameFunctionalGroupsSequence):
                def grp(key):
                    return (fg[key] if key in fg else shared[key]).value[0]
                pm, po, pp = grp("PixelMeasuresSequence"), grp("PlaneOrientationSequence"), grp("PlanePositionSequence")
                pv = grp("PixelValueTransformationSequence")
                a = arr[i] if arr.ndim == 3 else arr
                imgs.append(a * float(pv.RescaleSlope) + float(pv.RescaleIntercept))
                iop = np.asarray(po.ImageOrientationPatient, float)
                zs.append(float(np.dot(np.asarray(pp.ImagePositionPatient, float), np.cross(iop[:3], iop[3:]))))
                ps.add(tuple(float(v) for v in pm.PixelSpacing))
                ts.add(float(pm.SliceThickness) if pm.get("SliceThickness") not in (None, "") else None)
        else:
            imgs.append(arr * float(ds.get("RescaleSlope", 1) or 1) + float(ds.get("RescaleIntercept", 0) or 0))
            iop = np.asarray(ds.ImageOrientationPatient, float)
            zs.append(float(np.dot(np.asarray(ds.ImagePositionPatient, float), np.cross(iop[:3], iop[3:]))))
            ps.add(tuple(float(v) for v in ds.PixelSpacing))
            ts.add(float(ds.SliceThickness) if ds.get("SliceThickness") not in (None, "") else None)
    assert len(ps) == 1 and len(ts) == 1
    order = np.argsort(zs, kind="stable")
    return np.stack(imgs)[order], ps.pop(), np.asarray(zs)[order], ts.pop()


def _nifti_reference(img):
    """nibabel: data[x, y, slice] -> [slice, row = y, col = x], px (zooms[1], zooms[0]),
    z = affine applied to the slice centre, projected on the third affine column."""
    data = np.asarray(img.get_fdata()).transpose(2, 1, 0)
    zooms = img.header.get_zooms()
    aff = img.affine
    n = aff[:3, 2] / np.linalg.norm(aff[:3, 2])
    z = np.array([(aff @ [0, 0, k, 1])[:3] @ n for k in range(data.shape[0])])
    order = np.argsort(z)
    return data[order], (zooms[1], zooms[0]), z[order], float(zooms[2])


def _gunzip(src, tmp_path):
    out = tmp_path / src.name[:-3]
    out.write_bytes(gzip.decompress(src.read_bytes()))
    return out


def _copy(src, dst):
    shutil.copytree(src, dst)
    for f in dst.rglob("*"):
        f.chmod(0o644 if f.is_file() else 0o755)
    dst.chmod(0o755)
    return dst


def _set_records(path, **records):
    """Replace (or append) ``##$Key=`` records of a real JCAMP-DX file, keeping the rest
    of the text; a value None removes the record."""
    text = path.read_text()
    for key, value in records.items():
        pat = re.compile(rf"^##\${key}=.*?(?=^##|^\$\$)", re.M | re.S)
        new = "" if value is None else f"##${key}={value}\n"
        if pat.search(text):
            text = pat.sub(lambda m: new, text, count=1)
        elif value is not None:
            text = text.replace("##END=", new + "##END=")
    path.write_text(text)


# --------------------------------------------------------------------------------------
# ParaVision
# --------------------------------------------------------------------------------------

def test_pv_banana_read_equal():
    _assert_equal(read_scan(BANANA), *_pv_reference(BANANA / "pdata/1"))


def test_pv_localizer_refused_as_localizer():
    with pytest.raises(ScanError, match=r"100/pdata/1/visu_pars: frame group FG_SLICE holds 3 orientations "
                                        r"\(slice normals \(0, 0, 1\), \(-1, 0, 0\), \(0, 1, 0\); a localizer, "
                                        r"protocol '01 mic_flash_ortho'\), not one slice stack"):
        read_scan(LOCALIZER)


@pytest.mark.parametrize("k", [0, 1, 2])
def test_pv_localizer_one_plane_with_frame(k):
    data, ps, z, t = _pv_reference(LOCALIZER / "pdata/1")
    s = read_scan(LOCALIZER, frame={"FG_SLICE": k})
    _assert_equal(s, data[k:k + 1], ps, z[k:k + 1], t)
    assert s.meta["frame"] == {"FG_SLICE": k}


def test_pv_3d_partition_thickness_from_modified_banana_header(tmp_path):
    """No real 3-D ParaVision scan has a licence (tests/data/README.md): the banana's
    2dseq (5 x 64 x 80 int16) becomes one 3-D frame of 5 partitions by editing its real
    visu_pars.  VisuCoreFrameThickness says 15 mm (the slab, as on a PV 360 FieldMap);
    the partition is VisuCoreExtent[2] / VisuCoreSize[2] = 1.17 / 5 = 0.234 mm."""
    scan = _copy(BANANA, tmp_path / "scan3d")
    vp = scan / "pdata/1/visu_pars"
    _set_records(vp, VisuCoreFrameCount="1", VisuCoreDim="3", VisuCoreSize="( 3 )\n80 64 5",
                 VisuCoreDimDesc="( 3 )\nspatial spatial spatial", VisuCoreExtent="( 3 )\n44 44 1.17",
                 VisuCoreFrameThickness="( 1 )\n15", VisuCoreUnits="( 3, 65 )\n<mm> <mm> <mm>",
                 VisuCoreOrientation="( 1, 9 )\n1 0 0 0 1 0 0 0 1", VisuCorePosition="( 1, 3 )\n-22 -21.2 -4",
                 VisuCoreDataMin="( 1 )\n9", VisuCoreDataMax="( 1 )\n32766", VisuCoreDataOffs="( 1 )\n0",
                 VisuCoreDataSlope="( 1 )\n11.0270188718677", VisuFGOrderDescDim=None, VisuFGOrderDesc=None,
                 VisuGroupDepVals=None)
    s = read_scan(scan)
    raw = np.fromfile(BANANA / "pdata/1/2dseq", dtype="<i2").reshape(5, 64, 80)
    _assert_equal(s, raw * 11.0270188718677, (44 / 64, 44 / 80), -4 + (np.arange(5) + 0.5) * 0.234, 0.234)
    assert s.meta["visu_pars"]["VisuCoreFrameThickness"] == [15]  # kept in meta, not used as thickness


def _banana_with_groups(tmp_path, order):
    """The banana scan as 2 echoes x 5 slices (``order`` "echo-first": FG_ECHO innermost,
    as MSME writes; "slice-first": FG_SLICE innermost, then FG_CYCLE): echo/repetition 0
    is the real data, 1 the real data halved."""
    scan = _copy(BANANA, tmp_path / order)
    raw = np.fromfile(BANANA / "pdata/1/2dseq", dtype="<i2").reshape(5, 64, 80)
    second = raw // 2
    vp = scan / "pdata/1/visu_pars"
    pos = np.asarray(read_jcamp(BANANA / "pdata/1/visu_pars")["VisuCorePosition"], float)
    if order == "echo-first":
        frames = np.stack([raw, second], axis=1).reshape(10, 64, 80)  # e0s0 e1s0 e0s1 ...
        fpos = np.repeat(pos, 2, axis=0)
        desc = "( 2 )\n(2, <FG_ECHO>, <>, 0, 0) (5, <FG_SLICE>, <>, 0, 2)"
    else:
        frames = np.concatenate([raw, second])  # s0..s4 of rep 0, then of rep 1
        fpos = np.tile(pos, (2, 1))
        desc = "( 2 )\n(5, <FG_SLICE>, <>, 0, 2) (2, <FG_CYCLE>, <>, 0, 0)"
    frames.astype("<i2").tofile(scan / "pdata/1/2dseq")
    _set_records(vp, VisuCoreFrameCount="10", VisuFGOrderDescDim="2", VisuFGOrderDesc=desc,
                 VisuCoreOrientation="( 10, 9 )\n" + " ".join(["1 0 0 0 1 0 0 0 1"] * 10),
                 VisuCorePosition="( 10, 3 )\n" + " ".join(f"{v:g}" for v in fpos.ravel()),
                 VisuCoreDataSlope="( 10 )\n" + " ".join(["11.0270188718677"] * 10),
                 VisuCoreDataOffs="( 10 )\n" + " ".join(["0"] * 10),
                 VisuCoreDataMin="( 10 )\n" + " ".join(["0"] * 10), VisuCoreDataMax="( 10 )\n" + " ".join(["1"] * 10))
    return scan, raw * 11.0270188718677, second * 11.0270188718677


@pytest.mark.parametrize("order, group, alias", [("echo-first", "FG_ECHO", "echo"),
                                                  ("slice-first", "FG_CYCLE", "repetition")])
def test_pv_echo_and_repetition_groups_selectable(tmp_path, order, group, alias):
    scan, first, second = _banana_with_groups(tmp_path, order)
    with pytest.raises(ScanError, match=rf"visu_pars: frame group {group} of length 2 \(.*\); a Scan is one slice "
                                        rf"stack: select one with read_scan\(path, frame={{'{group}': i}}\), i = 0 \.\.\. 1"):
        read_scan(scan)
    ref = _pv_reference(BANANA / "pdata/1")
    for frame, want in [({group: 0}, first), ({alias: 1}, second), (1, second), ({group.lower(): 0}, first)]:
        s = read_scan(scan, frame=frame)
        _assert_equal(s, want, ref[1], ref[2], ref[3])
        assert s.meta["frame"] == {group: frame if isinstance(frame, int) else next(iter(frame.values()))}
    with pytest.raises(ScanError, match=rf"frame={{'{group}': 2}}: {group} index 2 out of range 0 \.\.\. 1"):
        read_scan(scan, frame={group: 2})
    with pytest.raises(ScanError, match=r"names 'FG_MOVIE', but this scan's frame groups are"):
        read_scan(scan, frame={"FG_MOVIE": 0})
    with pytest.raises(ScanError, match=r"the index of .* must be an integer"):
        read_scan(scan, frame={group: "0"})


def test_pv_scan_folder_with_its_own_visu_pars(tmp_path):
    """PV 6 and later keep a visu_pars in the scan folder too: the data are still in pdata/1."""
    scan = _copy(BANANA, tmp_path / "scan")
    shutil.copy(BANANA / "pdata/1/visu_pars", scan / "visu_pars")
    _assert_equal(read_scan(scan), *_pv_reference(BANANA / "pdata/1"))


def test_pv_zero_transposition_and_reverse_disk_order_refused_missing_thickness_none(tmp_path):
    scan = _copy(BANANA, tmp_path / "scan")
    vp = scan / "pdata/1/visu_pars"
    _set_records(vp, VisuCoreTransposition="( 5 )\n0 0 0 0 0")
    _assert_equal(read_scan(scan), *_pv_reference(BANANA / "pdata/1"))
    _set_records(vp, VisuCoreTransposition="( 5 )\n1 1 1 1 1")  # the real 2dseq is not stored transposed
    assert not read_scan(scan).same_as(read_scan(BANANA))  # so the frames read differently (see test_pv_transposition_applied)
    _set_records(vp, VisuCoreTransposition=None, VisuCoreDiskSliceOrder="disk_reverse_slice_order")
    with pytest.raises(ScanError, match=r"visu_pars: VisuCoreDiskSliceOrder disk_reverse_slice_order .* not supported"):
        read_scan(scan)
    _set_records(vp, VisuCoreDiskSliceOrder="disk_normal_slice_order")
    _assert_equal(read_scan(scan), *_pv_reference(BANANA / "pdata/1"))
    _set_records(vp, VisuCoreDiskSliceOrder=None, VisuCoreFrameThickness=None)
    s = read_scan(scan)
    assert s.slice_thickness is None  # not invented
    with pytest.raises(ScanError, match=r"pdata/1: slice thickness unknown .*; the tracer height fit needs it"):
        s.require_thickness("the tracer height fit")


# --------------------------------------------------------------------------------------
# DICOM
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["pydicom/MR_small.dcm", "nibabel/decimal_rescale.dcm",
                                  "nibabel/slicethickness_empty_string.dcm",
                                  "pydicom-data/parametric_map_float.dcm"])
def test_dicom_single_files_read_equal(name):
    s = read_scan(DATA / name)
    _assert_equal(s, *_dicom_reference([DATA / name]))


def test_dicom_missing_thickness_is_none_not_invented():
    s = read_scan(DATA / "nibabel/slicethickness_empty_string.dcm")
    assert s.slice_thickness is None and s.pixel_size == pytest.approx((0.520833, 0.520833))
    with pytest.raises(ScanError, match=r"slicethickness_empty_string.dcm: slice thickness unknown"):
        s.require_thickness()


def test_dicom_parametric_map_float_pixels():
    import pydicom

    s = read_scan(DATA / "pydicom-data/parametric_map_float.dcm")
    ref = pydicom.dcmread(DATA / "pydicom-data/parametric_map_float.dcm").pixel_array
    assert ref.dtype == np.float32 and np.array_equal(s.data[0], ref)
    assert s.meta["kind"] == "Parametric map" and s.slice_thickness == 5.0
    assert s.slice_z == pytest.approx([-75.699997])


def test_dicom_enhanced_mprage_gunzipped_read_equal(tmp_path):
    f = _gunzip(DATA / "nibabel/philips_mprage.dcm.gz", tmp_path)
    s = read_scan(f)
    _assert_equal(s, *_dicom_reference([f]))
    assert s.shape == (176, 256, 256) and s.slice_z[0] == pytest.approx(-88.0334, abs=1e-4)
    with pytest.raises(ScanError, match=r"philips_mprage.dcm.gz: unrecognised scan file"):
        read_scan(DATA / "nibabel/philips_mprage.dcm.gz")


def test_dicom_siemens_mosaic_tiled_equal_to_nibabel(tmp_path):
    import pydicom

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from nibabel.nicom import dicomwrappers

    f = _gunzip(DATA / "nibabel/siemens_dwi_1000.dcm.gz", tmp_path)
    s = read_scan(f)
    ds = pydicom.dcmread(f)
    w = dicomwrappers.wrapper_from_data(ds)
    assert type(w).__name__ == "MosaicWrapper"
    ref = np.asarray(w.get_data()).transpose(2, 0, 1)  # [row, col, slice] -> [slice, row, col]
    iop = np.asarray(ds.ImageOrientationPatient, float)
    n = np.cross(iop[:3], iop[3:])
    z = np.array([(w.affine @ [0, 0, k, 1])[:3] @ n for k in range(ref.shape[0])])
    _assert_equal(s, ref, w.voxel_sizes[:2], z, 2.5)
    assert s.shape == (48, 128, 128) and s.meta["mosaic_images"] == 48
    assert np.allclose(np.diff(s.slice_z), 3.0, atol=1e-4) and s.slice_z[-1] == pytest.approx(61.5835, abs=1e-4)
    with pytest.raises(ScanError, match=r"siemens_dwi_1000.dcm.gz: unrecognised scan file"):
        read_scan(DATA / "nibabel/siemens_dwi_1000.dcm.gz")


def test_dicom_truncated_mosaic_refused():
    with pytest.raises(ScanError, match=r"0.dcm: Siemens mosaic whose 256 x 256 pixel data cannot hold 48 images "
                                        r"of 128 x 128"):
        read_scan(DATA / "nibabel/0.dcm")


def test_dicom_radial_slices_refused():
    with pytest.raises(ScanError, match=r"MR700: 7 slice orientations in one DICOM series \('ANGIO Projected from +C'; "
                                        r"slice normals \(-0.757, 0.654, 0.005\), .*not one slice stack"):
        read_scan(DATA / "pydicom/98892003/MR700")


def test_dicom_several_series_refused():
    with pytest.raises(ScanError, match=r"MR2: DICOM files from 3 different series .*; put one series per folder"):
        read_scan(MR2)


def test_dicom_tri_pilot_subset_refused_and_localizer_alone_read_equal(tmp_path):
    tri = tmp_path / "tri"
    tri.mkdir()
    for n in ("4950", "4981", "5011"):
        shutil.copy(MR2 / n, tri / n)
    with pytest.raises(ScanError, match=r"tri: 3 slice orientations in one DICOM series \('T/S/C RF FAST PILOT'; "
                                        r"slice normals \(0, 1, 0\), \(0, 0, 1\), \(-1, 0, 0\)\): a localizer"):
        read_scan(tri)
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(MR2 / "15970", one / "15970")
    _assert_equal(read_scan(one), *_dicom_reference([MR2 / "15970"]))


def test_dicom_enhanced_without_functional_groups_refused():
    with pytest.raises(ScanError, match=r"emri_small.dcm: no PixelSpacing .*Enhanced MR image with 10 frames without "
                                        r"PixelMeasures/PlanePosition functional groups; no pixel size or slice positions"):
        read_scan(DATA / "pydicom-data/emri_small.dcm")


def test_dicom_echoes_at_one_position_refused_with_reason(tmp_path):
    """Two echoes of one slice (MR_small with a second EchoTime): several images at one
    position, named as such (not "no DICOM images")."""
    import pydicom

    d = tmp_path / "echoes"
    d.mkdir()
    for i, te in enumerate((10.0, 20.0)):
        ds = pydicom.dcmread(DATA / "pydicom/MR_small.dcm")
        ds.EchoTime = te
        ds.EchoNumbers = i + 1
        ds.SOPInstanceUID = f"{ds.SOPInstanceUID}.{i + 1}"
        ds.save_as(d / f"e{i}.dcm")
    with pytest.raises(ScanError, match=r"echoes: 2 DICOM images share the same position z = 6.6406 mm \(e0.dcm, "
                                        r"e1.dcm\), differing in EchoNumbers, EchoTime: several echoes"):
        read_scan(d)


# --------------------------------------------------------------------------------------
# NIfTI / CIFTI
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["anatomical.nii", "standard.nii.gz"])
def test_nifti_read_equal(name):
    import nibabel as nib

    s = read_scan(DATA / "nibabel" / name)
    _assert_equal(s, *_nifti_reference(nib.load(DATA / "nibabel" / name)))


def test_nifti_standard_pixel_size_order():
    assert read_scan(DATA / "nibabel/standard.nii.gz").pixel_size == (3.0, 1.0)  # (row = y, col = x)


@pytest.mark.parametrize("name, n", [("functional.nii", 20), ("example_nifti2.nii.gz", 2)])
def test_nifti_4d_refused_and_volume_selectable(tmp_path, name, n):
    import nibabel as nib

    kind = "NIfTI-2" if "nifti2" in name else "NIfTI"
    with pytest.raises(ScanError, match=rf"{name}: 4-D {kind} with {n} volumes .*; expected one 3-D \(x, y, slice\) "
                                        rf"volume: select one with read_scan\(path, frame=k\), k = 0 \.\.\. {n - 1}"):
        read_scan(DATA / "nibabel" / name)
    img = nib.load(DATA / "nibabel" / name)
    for k in (0, n - 1):
        vol = img.slicer[..., k]
        _assert_equal(read_scan(DATA / "nibabel" / name, frame=k), *_nifti_reference(vol))
    # volume 0 saved as its own 3-D file (NIfTI-2 stays NIfTI-2) reads equal
    out = tmp_path / ("vol0" + ("_2.nii.gz" if kind == "NIfTI-2" else ".nii.gz"))
    nib.save(img.slicer[..., 0], out)
    assert type(nib.load(out)) is type(img)
    _assert_equal(read_scan(out), *_nifti_reference(nib.load(out)))
    with pytest.raises(ScanError, match=rf"frame={n}: expected a volume index 0 \.\.\. {n - 1}"):
        read_scan(DATA / "nibabel" / name, frame=n)


def test_cifti_refused():
    with pytest.raises(ScanError, match=r"row_major.dconn.nii: CIFTI-2 file \(ConnDense\), not an image volume"):
        read_scan(DATA / "nibabel/row_major.dconn.nii")


# --------------------------------------------------------------------------------------
# TIFF
# --------------------------------------------------------------------------------------

def test_tiff_72_dpi_is_no_geometry():
    with pytest.raises(ScanError, match=r"multipage.tif: TIFF has no geometry .*resolution tags .* are not a scan "
                                        r"geometry"):
        read_scan(DATA / "scikit-image/multipage.tif")


def test_tiff_uncalibrated_imagej_refused():
    with pytest.raises(ScanError, match=r"_blobs_3d_fiji_skeleton.tif: TIFF has no geometry .*ImageJ metadata give "
                                        r"no length unit"):
        read_scan(DATA / "scikit-image/_blobs_3d_fiji_skeleton.tif")


def test_tiff_with_sidecar_read_equal_to_tifffile(tmp_path):
    import json

    import tifffile

    f = tmp_path / "multipage.tif"
    shutil.copy(DATA / "scikit-image/multipage.tif", f)
    f.chmod(0o644)
    (tmp_path / "multipage.json").write_text(json.dumps({"pixel_size_mm": [0.1, 0.2], "slice_z_mm": [0.0, 0.5],
                                                         "slice_thickness_mm": None}))
    _assert_equal(read_scan(f), tifffile.imread(DATA / "scikit-image/multipage.tif"), (0.1, 0.2), [0.0, 0.5], None)


# --------------------------------------------------------------------------------------
# every format: thickness None travels; frame= refused where there is nothing to select;
# only ScanError / FileNotFoundError leave a reader
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, fmt", [("x.npz", None), ("x.nii.gz", None), ("x.tif", None), ("pv", "paravision"),
                                       ("dd", "dicom"), ("x.dcm", None)])
def test_thickness_none_round_trip(tmp_path, name, fmt):
    s0 = make_scan(integral=True)
    s = Scan(s0.data, s0.pixel_size, s0.slice_z, None, {})
    r = read_scan(write_scan(s, tmp_path / name, format=fmt))
    assert r.slice_thickness is None and r.same_as(s, rtol=0) and not r.same_as(s0, rtol=0)


@pytest.mark.parametrize("name", ["pydicom/MR_small.dcm", "scikit-image/multipage.tif"])
def test_frame_refused_without_frame_groups(tmp_path, name):
    with pytest.raises(ScanError, match=r"frame=0 given, but .* has no frame groups"):
        read_scan(DATA / name, frame=0)
    p = write_scan(make_scan(), tmp_path / "x.npz")
    with pytest.raises(ScanError, match=r"x.npz: frame=0 given"):
        read_scan(p, frame=0)


def _real_files(tmp_path):
    out = [DATA / "pydicom/MR_small.dcm", DATA / "nibabel/decimal_rescale.dcm", DATA / "nibabel/0.dcm",
           DATA / "pydicom-data/parametric_map_float.dcm", DATA / "pydicom-data/emri_small.dcm",
           DATA / "nibabel/anatomical.nii", DATA / "nibabel/standard.nii.gz", DATA / "nibabel/row_major.dconn.nii",
           DATA / "nibabel/functional.nii", DATA / "scikit-image/multipage.tif",
           _gunzip(DATA / "nibabel/siemens_dwi_1000.dcm.gz", tmp_path)]
    return out


@pytest.mark.parametrize("cut", [0.05, 0.5, 0.97])
def test_damaged_real_files_give_only_scan_errors(tmp_path, cut):
    """Truncated copies of the real files: each reader either reads or raises ScanError
    naming the file, never a library exception (ValueError, EOFError, struct.error...)."""
    for f in _real_files(tmp_path):
        b = f.read_bytes()
        bad = tmp_path / "cut" / f"{int(cut * 100)}_{f.name}"
        bad.parent.mkdir(exist_ok=True)
        bad.write_bytes(b[: int(len(b) * cut)])
        try:
            read_scan(bad)
        except ScanError as exc:
            assert bad.name in str(exc)
    # a ParaVision visu_pars cut short (read if the core parameters survive), a 2dseq cut short
    scan = _copy(BANANA, tmp_path / "pv")
    vp = scan / "pdata/1/visu_pars"
    vp.write_text(vp.read_text()[: int(len(vp.read_text()) * cut)])
    try:
        _assert_equal(read_scan(scan), *_pv_reference(BANANA / "pdata/1"))
    except ScanError as exc:
        assert "visu_pars" in str(exc)
    seq = _copy(BANANA, tmp_path / "pv2") / "pdata/1/2dseq"
    seq.write_bytes(seq.read_bytes()[: int(seq.stat().st_size * cut)])
    with pytest.raises(ScanError, match=r"2dseq: \d+ bytes, but visu_pars says 5 frames"):
        read_scan(seq.parents[2])


def test_dicom_enhanced_echoes_at_one_position_named(tmp_path):
    """An enhanced multi-frame file holding 2 echoes x 2 slices (per-frame MREchoSequence)."""
    import pydicom
    from pydicom.dataset import Dataset
    from pydicom.sequence import Sequence

    p = write_scan(make_scan(integral=True), tmp_path / "mf.dcm")
    ds = pydicom.dcmread(p)
    for i, fg in enumerate(ds.PerFrameFunctionalGroupsSequence):
        fg.PlanePositionSequence[0].ImagePositionPatient = [0, 0, 1.0 + 0.8 * (i // 2)]
        echo = Dataset()
        echo.EffectiveEchoTime = 10.0 * (1 + i % 2)
        fg.MREchoSequence = Sequence([echo])
    ds.save_as(p)
    with pytest.raises(ScanError, match=r"mf.dcm: 2 DICOM images share the same position z = 1.0000 mm \(mf.dcm\), "
                                        r"differing in EffectiveEchoTime, frame: several echoes"):
        read_scan(p)


def test_pv_transposition_applied(tmp_path):
    """VisuCoreTransposition (as PV 360 writes it): the banana's real frames (80 x 64) stored
    with their two dimensions exchanged, some frames only, read back equal to the real scan;
    a transposition of equal-length dimensions is refused (cannot be told from the layout)."""
    scan = _copy(BANANA, tmp_path / "scan")
    ref = read_scan(BANANA)
    seq = scan / "pdata/1/2dseq"
    raw = np.fromfile(seq, dtype="<i2").reshape(5, 64, 80)
    trans = [1, 0, 1, 2, 0]  # 2 = VisuCoreDim: the first and last dimension, the same pair in 2-D
    np.concatenate([(f.T if t else f).ravel() for f, t in zip(raw, trans)]).astype("<i2").tofile(seq)
    vp = scan / "pdata/1/visu_pars"
    _set_records(vp, VisuCoreTransposition="( 5 )\n" + " ".join(map(str, trans)))
    s = read_scan(scan)
    assert s.same_as(ref, rtol=0, atol=0) and s.pixel_size == ref.pixel_size
    _set_records(vp, VisuCoreTransposition="( 5 )\n0 0 0 0 0")
    assert not read_scan(scan).same_as(ref)  # the exchanged frames do not read right without it
    _set_records(vp, VisuCoreTransposition="( 5 )\n3 0 0 0 0")
    with pytest.raises(ScanError, match=r"VisuCoreTransposition \[3\]; expected 0 \.\.\. 2"):
        read_scan(scan)
    square = _copy(BANANA, tmp_path / "sq")
    raw = np.fromfile(square / "pdata/1/2dseq", dtype="<i2").reshape(5, 64, 80)[:, :, :64]
    raw.astype("<i2").tofile(square / "pdata/1/2dseq")
    _set_records(square / "pdata/1/visu_pars", VisuCoreSize="( 2 )\n64 64", VisuCoreExtent="( 2 )\n35.2 44",
                 VisuCoreTransposition="( 5 )\n1 1 1 1 1")
    with pytest.raises(ScanError, match=r"VisuCoreTransposition 1 on frames whose exchanged dimensions have equal "
                                        r"length \(64 x 64\)"):
        read_scan(square)


def _echo_folder(tmp_path, tes=(10.0, 20.0)):
    """MR_small (pydicom, real) as a folder of echoes of one slice, echo k scaled by k + 1."""
    import pydicom

    d = tmp_path / "echoes"
    d.mkdir()
    for i, te in enumerate(tes):
        ds = pydicom.dcmread(DATA / "pydicom/MR_small.dcm")
        ds.EchoTime = te
        ds.EchoNumbers = i + 1
        ds.PixelData = (ds.pixel_array * (i + 1)).astype(ds.pixel_array.dtype).tobytes()
        ds.SOPInstanceUID = f"{ds.SOPInstanceUID}.{i + 1}"
        ds.save_as(d / f"e{i}.dcm")
    return d


def test_dicom_echo_selected_with_frame(tmp_path):
    """Echoes at one position are refused naming how to select one; frame={'echo': i},
    {'EchoNumbers': i}, {'EchoTime': i} or frame=i reads echo i equal to pydicom's pixels."""
    import pydicom

    d = _echo_folder(tmp_path)
    with pytest.raises(ScanError, match=r"several echoes.*select one with read_scan\(path, frame=\{'EchoNumbers': i\}\), "
                                        r"i = 0 \.\.\. 1"):
        read_scan(d)
    ref = read_scan(DATA / "pydicom/MR_small.dcm")
    for frame, k in [({"echo": 0}, 0), ({"echo": 1}, 1), ({"EchoNumbers": 1}, 1), ({"EchoTime": 0}, 0), (1, 1)]:
        s = read_scan(d, frame=frame)
        want = pydicom.dcmread(d / f"e{k}.dcm").pixel_array
        assert np.array_equal(s.data[0], want) and np.allclose(s.slice_z, ref.slice_z)
        assert s.pixel_size == ref.pixel_size and s.slice_thickness == ref.slice_thickness
    assert read_scan(d, frame={"echo": 1}).meta["frame"] == {"EchoNumbers": "2"}
    with pytest.raises(ScanError, match=r"EchoNumbers index 2 out of range 0 \.\.\. 1"):
        read_scan(d, frame={"echo": 2})
    with pytest.raises(ScanError, match=r"'phase' does not tell these DICOM images apart \(fields that vary: "
                                        r"\['EchoNumbers', 'EchoTime'\]"):
        read_scan(d, frame={"phase": 0})


def test_dicom_enhanced_echo_selected_with_frame(tmp_path):
    """An enhanced file of 2 echoes x 2 slices (per-frame MREchoSequence): frame={'echo': i}
    gives the two slices of echo i, in height order."""
    import pydicom
    from pydicom.dataset import Dataset
    from pydicom.sequence import Sequence

    p = write_scan(make_scan(integral=True), tmp_path / "mf.dcm")
    ds = pydicom.dcmread(p)
    for i, fg in enumerate(ds.PerFrameFunctionalGroupsSequence):
        fg.PlanePositionSequence[0].ImagePositionPatient = [0, 0, 1.0 + 0.8 * (i // 2)]
        echo = Dataset()
        echo.EffectiveEchoTime = 10.0 * (1 + i % 2)
        fg.MREchoSequence = Sequence([echo])
    ds.save_as(p)
    px = pydicom.dcmread(p).pixel_array
    for k in (0, 1):
        s = read_scan(p, frame={"echo": k})
        assert np.allclose(s.slice_z, [1.0, 1.8]) and s.meta["frame"] == {"EffectiveEchoTime": f"{10.0 * (k + 1)}"}
        assert np.array_equal(s.data, px[[k, k + 2]].astype(np.float32))
