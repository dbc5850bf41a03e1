"""Tests killing survivors of the mutation run of granmri/io/paravision.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes,
on the real Bruker scans of tests/data (or copies of them with a visu_pars record edited)
wherever the case exists there."""

import numpy as np
import pytest

from granmri.io import ScanError, read_scan
from granmri.io.jcamp import read_jcamp, write_jcamp
from granmri.io.paravision import ParaVisionHeader, read_frame_geometry, write_paravision, write_paravision_frames
from granmri.io.scan import Scan
from tests.granmri.io.test_real_files import BANANA, LOCALIZER, _copy, _set_records

RAW = np.fromfile(BANANA / "pdata/1/2dseq", dtype="<i2").reshape(5, 64, 80)
SLOPE = 11.0270188718677  # the banana's VisuCoreDataSlope (every frame)


@pytest.fixture()
def banana(tmp_path):
    """A writable copy of the banana scan and its visu_pars."""
    scan = _copy(BANANA, tmp_path / "banana")
    return scan, scan / "pdata/1/visu_pars"


# --------------------------------------------------------------------------------------
# read_frame_geometry on the real scans
# --------------------------------------------------------------------------------------

def test_frame_geometry_of_the_real_scans():
    """visu_pars alone, as recorded: the banana (5 axial slices, identity orientation,
    corner (-22, -21.2, z), 1.5 mm slices, protocol EPI-SE-FOVsat) and the localizer
    (three orientations, its own corners, 1 mm, protocol '01 mic_flash_ortho')."""
    g = read_frame_geometry(BANANA)
    assert g.size == (80, 64) and g.extent == (44.0, 44.0) and g.n_frames == 5
    assert np.array_equal(g.orientation, np.tile(np.eye(3), (5, 1, 1)))
    assert np.allclose(g.position, [[-22, -21.2, z] for z in (-4, -2, 0, 2, 4)])
    assert g.thickness == 1.5 and g.groups == ((5, "FG_SLICE", ""),) and g.protocol == "EPI-SE-FOVsat"
    g = read_frame_geometry(LOCALIZER)
    assert np.array_equal(g.orientation[:, 2], [[0, 0, 1], [-1, 0, 0], [0, 1, 0]])
    assert np.array_equal(g.orientation[1], [[0, 1, 0], [0, 0, -1], [-1, 0, 0]])
    assert np.allclose(g.position, [[-12.5, -12.5, 0], [0, -12.5, 12.5], [-12.5, 0, 12.5]])
    assert g.thickness == 1.0 and g.protocol == "01 mic_flash_ortho"


def _echoes_of_one_slice(banana):
    """The banana's 5 frames relabelled as 5 echoes of one slice, with one
    VisuCoreOrientation and one VisuCorePosition for all frames (the one-entry form)."""
    scan, vp = banana
    _set_records(vp, VisuFGOrderDesc="( 1 )\n(5, <FG_ECHO>, <>, 0, 2)",
                 VisuCoreOrientation="( 1, 9 )\n1 0 0 0 1 0 0 0 1", VisuCorePosition="( 1, 3 )\n-22 -21.2 1.5",
                 VisuGroupDepVals=None)
    return scan


def test_one_orientation_and_position_for_every_frame(banana):
    """A single VisuCoreOrientation / VisuCorePosition entry applies to every frame: the
    geometry repeats it 5 times, and echo 3 reads as the banana's frame 3 at z = 1.5 mm."""
    scan = _echoes_of_one_slice(banana)
    g = read_frame_geometry(scan)
    assert g.orientation.shape == (5, 3, 3) and np.array_equal(g.orientation, np.tile(np.eye(3), (5, 1, 1)))
    assert np.allclose(g.position, np.tile([-22, -21.2, 1.5], (5, 1)))
    s = read_scan(scan, frame={"FG_ECHO": 3})
    assert np.allclose(s.data[0], RAW[3] * SLOPE, rtol=1e-6) and np.allclose(s.slice_z, [1.5])


def test_3d_geometry_thickness_is_the_partition(tmp_path):
    """A 3-D frame (size 6 x 4 x 3, extent 12 x 8 x 6 mm, slab thickness 6 mm): the
    geometry's thickness is the partition 6 / 3 = 2 mm, not the slab."""
    _write_3d(tmp_path / "s3d", np.zeros((3, 4, 6)), transposition=0)
    assert read_frame_geometry(tmp_path / "s3d").thickness == pytest.approx(2.0)


# --------------------------------------------------------------------------------------
# read_paravision: defaults and checks, on edited copies of the real scans
# --------------------------------------------------------------------------------------

def test_without_slope_and_offset_the_data_are_the_stored_values(banana):
    """No VisuCoreDataSlope / VisuCoreDataOffs: slope 1, offset 0 (the int16 values)."""
    scan, vp = banana
    _set_records(vp, VisuCoreDataSlope=None, VisuCoreDataOffs=None)
    assert np.array_equal(read_scan(scan).data, RAW.astype(np.float32))


def test_without_orientation_the_normal_is_z(banana):
    """No VisuCoreOrientation: the identity, so the slice heights are the positions' z."""
    scan, vp = banana
    _set_records(vp, VisuCoreOrientation=None)
    s = read_scan(scan)
    assert np.allclose(s.slice_z, [-4, -2, 0, 2, 4]) and np.allclose(s.data, RAW * SLOPE, rtol=1e-6)


def test_two_frames_at_one_height_are_refused(banana):
    scan, vp = banana
    _set_records(vp, VisuCorePosition="( 5, 3 )\n-22 -21.2 -4 -22 -21.2 -2 -22 -21.2 -2 -22 -21.2 2 -22 -21.2 4")
    with pytest.raises(ScanError, match=r"5 frames with 4 distinct slice positions \(z = -2 mm twice\)"):
        read_scan(scan)


def test_a_per_frame_parameter_with_too_few_values_is_refused(banana):
    scan, vp = banana
    _set_records(vp, VisuCoreDataSlope="( 2 )\n11.0270188718677 11.0270188718677")
    with pytest.raises(ScanError, match=r"VisuCoreDataSlope has 2 values, expected 1 or one per frame \(5\)"):
        read_scan(scan)


def test_a_frame_group_entry_without_comment(banana):
    """A VisuFGOrderDesc entry of only (length, group) is read with an empty comment."""
    scan, vp = banana
    _set_records(vp, VisuFGOrderDesc="( 1 )\n(5, <FG_SLICE>)")
    assert read_frame_geometry(scan).groups == ((5, "FG_SLICE", ""),)
    assert np.allclose(read_scan(scan).data, RAW * SLOPE, rtol=1e-6)


def test_two_unselected_groups_are_both_named(tmp_path):
    """2 echoes x 2 repetitions, neither selected: the refusal names the first and
    lists the other one to select."""
    write_paravision_frames(tmp_path / "s", np.ones((4, 4, 5)), pixel_size=(1.0, 1.0),
                            position=[[0, 0, z] for z in range(4)])
    _set_records(tmp_path / "s/pdata/1/visu_pars", VisuFGOrderDescDim="2",
                 VisuFGOrderDesc="( 2 )\n(2, <FG_ECHO>, <>, 0, 2) (2, <FG_CYCLE>, <>, 0, 2)")
    with pytest.raises(ScanError, match=r"frame group FG_ECHO of length 2 .*; also to select: \['FG_CYCLE'\]"):
        read_scan(tmp_path / "s")


def test_localizer_refusal_names_the_slice_group_after_a_group_of_one(tmp_path):
    """The localizer with a group of length 1 (one echo) before its slices: the refusal
    names FG_SLICE, the group whose frames differ, not the group of one."""
    scan = _copy(LOCALIZER, tmp_path / "loc")
    _set_records(scan / "pdata/1/visu_pars", VisuFGOrderDescDim="2",
                 VisuFGOrderDesc="( 2 )\n(1, <FG_ECHO>, <>, 0, 2) (3, <FG_SLICE>, <>, 0, 2)")
    with pytest.raises(ScanError, match=r"visu_pars: frame group FG_SLICE holds 3 orientations"):
        read_scan(scan)


def _write_3d(path, volume, *, transposition):
    """One 3-D float32 frame, ``volume`` (partitions, rows, cols), written by hand
    (visu_pars with write_jcamp, 2dseq with numpy): VisuCoreSize (cols, rows, partitions),
    extent 12 x 8 x 6 mm; with VisuCoreTransposition 2 the rows and partitions are
    stored exchanged (the file's C array is (rows, partitions, cols))."""
    pd = path / "pdata" / "1"
    pd.mkdir(parents=True)
    p, r, c = volume.shape
    stored = volume if transposition == 0 else volume.transpose(1, 0, 2)
    np.ascontiguousarray(stored, dtype="<f4").tofile(pd / "2dseq")
    write_jcamp(pd / "visu_pars", {
        "VisuCoreFrameCount": 1, "VisuCoreDim": 3, "VisuCoreSize": np.array([c, r, p]),
        "VisuCoreExtent": np.array([12.0, 8.0, 6.0]), "VisuCoreFrameThickness": np.array([6.0]),
        "VisuCoreOrientation": np.eye(3).reshape(1, 9), "VisuCorePosition": np.array([[0.0, 0.0, 1.0]]),
        "VisuCoreWordType": "_32BIT_FLOAT", "VisuCoreByteOrder": "littleEndian",
        "VisuCoreTransposition": np.array([transposition])})


def test_3d_frame_transposed_rows_and_partitions(tmp_path):
    """VisuCoreTransposition 2 on a 3-D frame exchanges dimensions 1 and 2 (rows and
    partitions, of unequal length 4 and 3): read back in VisuCoreSize order, partitions
    at z = 1 + (k + 1/2) 2 mm."""
    vol = np.arange(3 * 4 * 6, dtype=float).reshape(3, 4, 6)
    _write_3d(tmp_path / "t2", vol, transposition=2)
    s = read_scan(tmp_path / "t2")
    assert np.array_equal(s.data, vol) and np.allclose(s.slice_z, [2, 4, 6]) and s.slice_thickness == 2.0


# --------------------------------------------------------------------------------------
# the writer, against the real scans' headers
# --------------------------------------------------------------------------------------

def test_writer_offsets_and_counts_are_the_banana_s(tmp_path):
    """The banana's frames written with its geometry: the acquisition offsets (of the
    field of view's centre) and counts in acqp are the banana's own - read offset 0,
    phase offset 0.8 mm in size (the banana, Head_Supine, has -0.8: our writer keeps the
    sign of the VisuCorePosition axes, see docs/mutation-testing.md), slice offsets the
    heights, NI 5 frames, NR 1 repetition."""
    g = read_frame_geometry(BANANA)
    write_paravision_frames(tmp_path / "w", RAW * SLOPE, pixel_size=(44 / 64, 44 / 80), orientation=g.orientation,
                            position=g.position, thickness=1.5)
    ours, theirs = read_jcamp(tmp_path / "w/acqp"), read_jcamp(BANANA / "acqp")
    assert np.allclose(ours["ACQ_read_offset"], theirs["ACQ_read_offset"], atol=1e-9)
    assert np.allclose(np.abs(ours["ACQ_phase1_offset"]), np.abs(theirs["ACQ_phase1_offset"]), atol=1e-9)
    assert np.allclose(ours["ACQ_slice_offset"], theirs["ACQ_slice_offset"], atol=1e-9)
    assert (ours["NI"], ours["NR"]) == (theirs["NI"], theirs["NR"]) == (5, 1)


def test_writer_keeps_a_given_orientation(tmp_path):
    """Frames written in the localizer's sagittal orientation: visu_pars holds that
    orientation, and the heights along its normal (-x)."""
    g = read_frame_geometry(LOCALIZER)
    o = g.orientation[1]
    write_paravision_frames(tmp_path / "sag", np.ones((2, 4, 5)), pixel_size=(1.0, 1.0), orientation=o,
                            position=[[-1.0, 0, 0], [-3.0, 0, 0]])
    assert np.array_equal(read_frame_geometry(tmp_path / "sag").orientation, np.stack([o, o]))
    assert np.allclose(read_scan(tmp_path / "sag").slice_z, [1.0, 3.0])


def test_write_paravision_default_corner_is_the_origin(tmp_path):
    scan = Scan(np.ones((2, 3, 4), np.float32), (0.5, 0.25), np.array([1.0, 2.0]), None)
    write_paravision(scan, tmp_path / "c")
    assert np.allclose(read_frame_geometry(tmp_path / "c").position, [[0, 0, 1], [0, 0, 2]])


def test_writer_scan_times(tmp_path):
    """The default header is a 60 s acquisition (ACQ_scan_time and VisuAcqScanTime in
    ms, PVM_ScanTimeStr as the banana writes it, '0h0m2s0ms'); 3725.5 s is 1h2m5s500ms."""
    frames = np.ones((1, 4, 5))
    write_paravision_frames(tmp_path / "d", frames, pixel_size=(1.0, 1.0))
    acqp, method = read_jcamp(tmp_path / "d/acqp"), read_jcamp(tmp_path / "d/method")
    assert acqp["ACQ_scan_time"] == 60000 and method["PVM_ScanTimeStr"] == "0h1m0s0ms"
    assert read_jcamp(tmp_path / "d/pdata/1/visu_pars")["VisuAcqScanTime"] == 60000
    write_paravision_frames(tmp_path / "l", frames, pixel_size=(1.0, 1.0), header=ParaVisionHeader(scan_time_s=3725.5))
    assert read_jcamp(tmp_path / "l/method")["PVM_ScanTimeStr"] == "1h2m5s500ms"
    assert read_jcamp(BANANA / "method")["PVM_ScanTimeStr"] == "0h0m2s0ms"


def test_int16_of_integers_outside_and_at_the_range(tmp_path):
    """Integer values reaching -32768 fit int16 unscaled (slope 1, read exactly); integers
    down to -40000 do not, and are scaled (slope 41000 / 32767, read within half of it)."""
    inside = np.array([[[-32768.0, 0.0], [5.0, 32767.0]]])
    write_paravision_frames(tmp_path / "in", inside, pixel_size=(1.0, 1.0))
    assert np.array_equal(read_scan(tmp_path / "in").data, inside)
    assert np.array_equal(read_jcamp(tmp_path / "in/pdata/1/visu_pars")["VisuCoreDataSlope"], [1])
    outside = np.array([[[-40000.0, 0.0], [5.0, 1000.0]]])
    write_paravision_frames(tmp_path / "out", outside, pixel_size=(1.0, 1.0))
    slope = 41000 / 32767
    assert np.allclose(read_jcamp(tmp_path / "out/pdata/1/visu_pars")["VisuCoreDataSlope"], [slope])
    assert np.abs(read_scan(tmp_path / "out").data - outside).max() <= 0.5 * slope + 1e-3


def test_reco_map_offset_is_the_visu_offset_in_stored_units(tmp_path):
    """int16 of non-integral values: RECO_map_slope = 1 / VisuCoreDataSlope (as in both
    real scans) and RECO_map_offset = VisuCoreDataOffs / VisuCoreDataSlope (the writer's
    convention; both real scans have offset 0)."""
    data = np.random.default_rng(0).uniform(100.3, 900.7, (2, 6, 7))
    write_paravision_frames(tmp_path / "r", data, pixel_size=(1.0, 1.0), position=[[0, 0, 0], [0, 0, 1]])
    reco, vp = read_jcamp(tmp_path / "r/pdata/1/reco"), read_jcamp(tmp_path / "r/pdata/1/visu_pars")
    slope, offs = np.asarray(vp["VisuCoreDataSlope"]), np.asarray(vp["VisuCoreDataOffs"])
    assert np.all(np.abs(offs) > 100)
    assert np.allclose(reco["RECO_map_slope"], 1 / slope, rtol=1e-12)
    assert np.allclose(reco["RECO_map_offset"], offs / slope, rtol=1e-12, atol=0)
