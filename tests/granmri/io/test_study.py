"""ParaVision studies: read_study, study_series and write_study, the writer's headers checked
against the real scans in tests/data/ (bruker_banana/good: PV 5.1 EPI; brukerMRI/100: PV 5.1
TriPilot)."""

import datetime as dt
import shutil
from pathlib import Path

import numpy as np
import pytest

from granmri.io import (ParaVisionHeader, Scan, ScanError, StudyScan, cell_heights, parse_scan_list, read_experiment,
                        read_jcamp, read_scan, read_series, read_study, study_series, write_experiment, write_study)

DATA = Path(__file__).resolve().parents[2] / "data"
REAL = (DATA / "bruker_banana" / "good", DATA / "brukerMRI" / "100")
O_STACK = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # cols along bore, normal up (scanner y)
T0 = dt.datetime(2011, 3, 14, 9, 12, 5)


def _stack(rng, z, shape=(12, 10), px=(0.5, 0.25)):
    return Scan(rng.uniform(0, 900, (len(z),) + shape).astype(np.float32), px, np.asarray(z, float), 0.8)


def _study(tmp_path, *, other_offset=False):
    """A localizer (3 orientations), four stacks at scanner heights with float noise, and
    (scan 4) a stack that differs only by its in-plane field-of-view offset."""
    rng = np.random.default_rng(1)
    z = -7.3172 + 0.4 + 0.8 * np.arange(5) + 1e-13  # float noise as in real headers
    loc_o = np.array([np.eye(3), [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], [[1, 0, 0], [0, 0, -1], [0, 1, 0]]], float)
    scans = [StudyScan(data=rng.uniform(0, 100, (3, 16, 16)), pixel_size=(1.5, 1.5), orientation=loc_o,
                       position=np.zeros((3, 3)), thickness=2.0,
                       header=ParaVisionHeader(protocol="1_Tripilot", acq_time=T0))]
    stacks = []
    for k in range(5):
        corner = (-3.1, -2.7) if (k == 3 and other_offset) else (-3.1, -2.9)
        s = _stack(rng, z)
        stacks.append(s)
        scans.append(StudyScan.from_scan(s, orientation=O_STACK, corner=corner, header=ParaVisionHeader(
            protocol="FLASH_tracers", acq_time=T0 + dt.timedelta(minutes=3 * (k + 1)))))
    return write_study(tmp_path / "study", scans), stacks, z


def test_write_read_study_round_trip(tmp_path):
    """The table: kinds, protocols, times, geometry numbers; the stacks read back equal
    (int16 with per-frame slope: within half a quantum) at their scanner positions."""
    path, stacks, z = _study(tmp_path)
    assert (path / "subject").is_file()
    t = read_study(path)
    assert list(t["scan"]) == [1, 2, 3, 4, 5, 6]
    assert list(t["kind"]) == ["localizer"] + ["image stack"] * 5
    assert list(t["geometry"]) == [-1, 0, 0, 0, 0, 0]
    assert t["protocol"].iloc[0] == "1_Tripilot" and set(t["protocol"].iloc[1:]) == {"FLASH_tracers"}
    assert t["acq_time"].iloc[2] - t["acq_time"].iloc[1] == np.timedelta64(180, "s")
    assert t["acq_time"].iloc[0] == np.datetime64("2011-03-14T09:12:05")
    r = t.iloc[1]
    assert r["matrix"] == (12, 10) and np.allclose(r["pixel_size_mm"], (0.5, 0.25)) and r["thickness_mm"] == 0.8
    assert np.allclose(r["slice_pos_mm"], z, atol=1e-4) and r["normal"] == (0.0, 1.0, 0.0)
    assert np.allclose(r["corner_mm"], (-3.1, -2.9))
    for k, s in enumerate(stacks):
        back = read_scan(path / str(k + 2))
        vp = read_jcamp(path / str(k + 2) / "pdata" / "1" / "visu_pars")
        assert read_jcamp(path / str(k + 2) / "pdata" / "1" / "reco")["RECO_wordtype"] == "_16BIT_SGN_INT"
        q = np.asarray(vp["VisuCoreDataSlope"])
        assert q.size == 5 and np.all(q > 0)  # per frame
        assert np.allclose(back.data, s.data, atol=0.51 * q.max(), rtol=0)
        assert np.allclose(back.slice_z, z, atol=1e-9) and back.pixel_size == (0.5, 0.25)


def test_study_series_cell_heights_frames_and_skips(tmp_path):
    """Heights from --bottom/--up (float noise rounded away), one slider step per used scan
    (a skipped scan in the middle leaves no gap), the localizer and the scan of another
    field-of-view offset named with their reasons."""
    path, _, z = _study(tmp_path, other_offset=True)
    ss = study_series(path, step=2.5, bottom=-7.3172)
    assert ss.scans == (2, 3, 4, 6)
    assert ss.series.frames == (0, 1, 2, 3)
    assert list(ss.series.slice_z) == [0.4, 1.2, 2.0, 2.8, 3.6]  # exactly, float noise rounded
    reasons = {d["scan"]: d["reason"] for d in ss.skipped}
    assert reasons[1] == "localizer" and "field-of-view offset" in reasons[5]
    down = study_series(path, step=2.5, bottom=-2.0, up="-z")
    assert np.allclose(down.series.slice_z, -2.0 - z, atol=1e-6)
    ss2 = study_series(path, step=2.5, bottom=-7.3172, scans=parse_scan_list("3-6"))
    assert ss2.scans == (3, 4, 6)
    with pytest.raises(ScanError, match="--scans lists scan"):
        study_series(path, step=2.5, bottom=0.0, scans=(2, 40))
    from granmri.tracers import frame_numbers

    assert list(frame_numbers(ss.series)) == [0, 1, 2, 3]  # not 0, 1, 2, 4 from the folder names


def test_study_scan_without_image_data_is_other(tmp_path):
    path, _, _ = _study(tmp_path)
    (path / "3" / "pdata" / "1" / "2dseq").unlink()
    shutil.rmtree(path / "4" / "pdata")
    t = read_study(path).set_index("scan")
    assert t.loc[3, "kind"] == "other" and "2dseq: missing" in t.loc[3, "note"]
    assert t.loc[4, "kind"] == "other" and "pdata" in t.loc[4, "note"]
    assert study_series(path, step=1.0, bottom=0.0).scans == (2, 5, 6)


def test_read_study_real_tripilot():
    """brukerMRI's real PV 5.1 TriPilot (scan 100) is a localizer, with its header's
    protocol, method, time and matrix."""
    t = read_study(DATA / "brukerMRI")
    r = t.iloc[0]
    assert r["scan"] == 100 and r["kind"] == "localizer" and r["geometry"] == -1
    assert r["protocol"] == "01 mic_flash_ortho" and r["method"] == "mic_flash"
    assert r["frames"] == 3 and r["matrix"] == (128, 128) and np.allclose(r["pixel_size_mm"], 25 / 128)
    assert r["acq_time"] == np.datetime64("2013-11-05T10:59:49")  # ACQ_abs_time, UTC (11:59:49 CET)
    with pytest.raises(ScanError, match="no image stack"):
        study_series(DATA / "brukerMRI", step=1.0, bottom=0.0)
    with pytest.raises(ScanError, match="no numbered scan folders"):
        read_study(DATA / "bruker_banana")


def _params(folder):
    return {**read_jcamp(folder / "acqp"), **read_jcamp(folder / "method"),
            **read_jcamp(folder / "pdata" / "1" / "reco"), **read_jcamp(folder / "pdata" / "1" / "visu_pars")}


def _relations(p):
    """Relations between parameters that a scanner's files satisfy."""
    o = np.asarray(p["VisuCoreOrientation"], float).reshape(-1, 9)
    pos = np.asarray(p["VisuCorePosition"], float).reshape(-1, 3)
    ext = np.asarray(p["VisuCoreExtent"], float)
    return {
        "ACQ_fov (cm) = VisuCoreExtent / 10": np.allclose(np.asarray(p["ACQ_fov"]) * 10, ext),
        "RECO_fov = ACQ_fov": np.allclose(p["RECO_fov"], p["ACQ_fov"]),
        "PVM_Fov = VisuCoreExtent": np.allclose(p["PVM_Fov"], ext),
        "PVM_Matrix = RECO_size = VisuCoreSize": np.array_equal(p["PVM_Matrix"], p["VisuCoreSize"])
        and np.array_equal(p["RECO_size"], p["VisuCoreSize"]),
        "PVM_SpatResol = PVM_Fov / PVM_Matrix": np.allclose(p["PVM_SpatResol"],
                                                            np.asarray(p["PVM_Fov"]) / p["PVM_Matrix"], rtol=1e-6),
        "RECO_map_slope = 1 / VisuCoreDataSlope": np.allclose(np.asarray(p["RECO_map_slope"]) *
                                                              np.asarray(p["VisuCoreDataSlope"]), 1, rtol=1e-6),
        "ACQ_slice_offset = position . normal": np.allclose(
            sorted(np.atleast_1d(p["ACQ_slice_offset"])), sorted(np.einsum("ij,ij->i", pos, o[:, 6:9])), atol=1e-6),
        "NSLICES = VisuCoreFrameCount": p["NSLICES"] == p["VisuCoreFrameCount"],
        "ACQ_slice_thick = VisuCoreFrameThickness": np.isclose(p["ACQ_slice_thick"], p["VisuCoreFrameThickness"]),
        "Method = ACQ_method": p["Method"] == p["ACQ_method"],
        "ACQ_protocol_name = VisuAcquisitionProtocol": p["ACQ_protocol_name"] == p["VisuAcquisitionProtocol"],
        "PVM_EchoTime = VisuAcqEchoTime": np.isclose(p["PVM_EchoTime"], np.atleast_1d(p["VisuAcqEchoTime"])[0]),
        "PVM_RepetitionTime = VisuAcqRepetitionTime": np.isclose(p["PVM_RepetitionTime"],
                                                                 np.atleast_1d(p["VisuAcqRepetitionTime"])[0]),
    }


@pytest.mark.parametrize("real", REAL, ids=lambda p: p.parent.name)
def test_writer_headers_are_a_scanners(tmp_path, real):
    """What write_study writes per scan (acqp, method, reco, visu_pars) uses only parameter
    names that the real PV 5.1 scans hold, with the same kind of value (string, word,
    number, array), and satisfies the relations between them that the real scans
    satisfy (field of view in cm in acqp/reco, mm in method/visu_pars; RECO_map_slope the
    inverse of VisuCoreDataSlope; slice offsets = positions along the normal ...)."""
    path, _, _ = _study(tmp_path)
    ours = _params(path / "2")
    theirs = _params(real)
    names = set(theirs) | set(_params(REAL[0])) | set(_params(REAL[1]))
    invented = sorted(k for k in ours if k not in names and k not in ("TITLE", "JCAMPDX", "DATATYPE", "ORIGIN"))
    assert not invented, invented
    for k, v in ours.items():
        if k in theirs:
            a, b = np.asarray(v), np.asarray(theirs[k])
            assert (a.dtype.kind in "iuf") == (b.dtype.kind in "iuf"), (k, v, theirs[k])
    rel_real = _relations(theirs)
    rel_ours = _relations(ours)
    for k, ok in rel_real.items():
        if ok:  # a relation the real scan satisfies must hold in ours
            assert rel_ours[k], k
    assert sum(rel_real.values()) >= 9, rel_real  # the relations are the scanner's, not made up
    # the times as a PV 5.1 scanner writes them
    assert ours["ACQ_time"] == "09:15:05 14 Mar 2011" and ours["ACQ_abs_time"] == 1300094105
    subject = read_jcamp(path / "subject")
    assert subject["SUBJECT_id"] == "granmri" and subject["SUBJECT_abs_date"] == 1300093925


def test_parse_scan_list():
    assert parse_scan_list("5-8") == (5, 6, 7, 8)
    assert parse_scan_list("5, 7,9-10") == (5, 7, 9, 10)
    for bad in ("5-", "a", "8-5", "5,5"):
        with pytest.raises(ValueError, match="--scans"):
            parse_scan_list(bad)


def test_cell_heights():
    assert list(cell_heights([-6.9172, -6.1172], -7.3172)) == [0.4, 1.2]
    assert list(cell_heights([1.0, 2.0], 3.0, "-z")) == [2.0, 1.0]
    with pytest.raises(ValueError, match="--up"):
        cell_heights([1.0], 0.0, "up")


def test_experiment_frames_round_trip(tmp_path):
    """frames in experiment.toml: written, read back into ScanSeries.frames; a wrong length or
    a non-increasing list is refused naming 'frames'."""
    rng = np.random.default_rng(0)
    from granmri.io import write_scan

    for i in range(3):
        write_scan(_stack(rng, [0.4, 1.2]), tmp_path / f"s{i}.npz")
    write_experiment(tmp_path, step_mm=2.5, slice_z_mm=[0.4, 1.2], scans=["s0.npz", "s1.npz", "s2.npz"],
                     frames=[0, 1, 3])
    assert read_experiment(tmp_path).frames == (0, 1, 3)
    assert read_series(tmp_path).frames == (0, 1, 3)
    text = (tmp_path / "experiment.toml").read_text()
    (tmp_path / "experiment.toml").write_text(text.replace("frames = [0, 1, 3]", "frames = [0, 2, 1]"))
    with pytest.raises(ScanError, match="'frames' must be increasing"):
        read_experiment(tmp_path)
    (tmp_path / "experiment.toml").write_text(text.replace("frames = [0, 1, 3]", "frames = [0, 1]"))
    with pytest.raises(ScanError, match="'frames' has 2 entries"):
        read_experiment(tmp_path)
