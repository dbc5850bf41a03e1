"""pipelines/calibrate_camera.py: board photos of a known lens calibrated into the rig file in
place (markers kept, image size and record written, the file replaced atomically), the
result used by the analysis; bad input answered with one line and exit status 2."""

import json
import sys

import numpy as np
import pytest

from data_synthetic.excavation import Camera, render_board_photos
from granmri.cli import run_cli
from granmri.excavation import Rig, load_rig, save_rig
from tests.pipelines.programs import ROOT, run_program

sys.path.insert(0, str(ROOT / "pipelines"))
import calibrate_camera  # noqa: E402

LENS = (-0.25, 0.03, 0.0, 0.0, 0.0)
CAM = Camera(image_size=(720, 480), distortion=LENS)  # the reference rig's long lens, small photos


def write_boards(d, seed=2):
    """Eight rendered photos of the 7x5 chessboard of 8 mm squares through CAM (render seed
    ``seed``) and a text file, in the folder ``d``."""
    rb = render_board_photos(CAM, "chessboard:7x5:8", seed=seed, n=8)
    for n, p in zip(rb.names, rb.photos):
        (d / n).write_bytes(p)
    (d / "notes.txt").write_text("not a photo")
    return d


@pytest.fixture(scope="module")
def boards(tmp_path_factory):
    return write_boards(tmp_path_factory.mktemp("boards"))


def calibrated_rig_errors(rig_path):
    """The rig calibrate_camera.py wrote at ``rig_path`` against CAM and LENS: the rig,
    ``rms`` its recorded RMS (px), ``fx_pull`` and ``k1_pull`` |fitted - true| / the
    recorded std.  Also used by benchmarks/bench_test_tolerances.py."""
    new = load_rig(rig_path)
    std = new.calibration["std"]
    return new, dict(rms=float(new.calibration["rms_px"]), fx_pull=float(abs(new.camera[0] - CAM.focal_px) / std["fx"]),
                     k1_pull=float(abs(new.distortion[0] - LENS[0]) / std["k1"]))


def _rig(path):
    rig = Rig(width=45, rim_z=40, markers=((0, 5, -8), (1, 60, -8), (2, 5, 53), (3, 60, 53)), marker_size=10,
              camera=(1000.0, 1000.0, 359.5, 239.5), image_size=(720, 480))
    save_rig(rig, path)
    return rig


def test_calibrates_into_the_rig_in_place(boards, tmp_path, capsys):
    """Bars: docs/test-tolerances.md rows "calibrate_camera.py ..."."""
    old = _rig(tmp_path / "rig.json")
    rc = run_cli(calibrate_camera.main, [str(boards), "--board", "chessboard:7x5:8", "--rig", str(tmp_path / "rig.json")])
    out = capsys.readouterr()
    assert rc == 0, out.err
    line = out.out.strip()
    assert line.count("\n") == 0 and line.startswith("calibrate_camera.py: 8 of 8 photos") and "RMS" in line
    new, e = calibrated_rig_errors(tmp_path / "rig.json")
    assert new.markers == old.markers and new.width == old.width and new.rim_z == old.rim_z
    assert new.image_size == (720, 480) and new.calibration["board"] == "chessboard:7x5:8"
    assert new.calibration["photos_used"] == 8 and e["rms"] < 0.054  # was 0.1
    assert e["fx_pull"] < 5  # 5 of OpenCV's own standard deviations
    assert e["k1_pull"] < 5 and new.distortion[4] == 0.0
    assert [p.name for p in tmp_path.iterdir()] == ["rig.json"]  # no temporary file left
    d = json.loads((tmp_path / "rig.json").read_text())
    assert set(d) >= {"distortion", "calibration"} and len(d["camera"]) == 4
    # --dry-run leaves the file alone; --k3 fits k3
    before = (tmp_path / "rig.json").read_bytes()
    rc = run_cli(calibrate_camera.main, [str(boards), "--board", "chessboard:7x5:8", "--rig", str(tmp_path / "rig.json"),
                                         "--k3", "--dry-run"])
    assert rc == 0 and "dry run" in capsys.readouterr().out
    assert (tmp_path / "rig.json").read_bytes() == before


@pytest.mark.parametrize("args, msg", [
    (["--board", "chessboard:7x5"], "expected chessboard:COLSxROWS:SQUAREmm"),
    (["--board", "chessboard:9x6:8"], r"found in 0 of 8 photos; need at least 5 \(not found in: board_01.jpg"),
    (["--board", "chessboard:7x5:8", "--min-photos", "2"], "--min-photos must be at least 3"),
])
def test_bad_input_one_line(boards, tmp_path, capsys, args, msg):
    _rig(tmp_path / "rig.json")
    before = (tmp_path / "rig.json").read_bytes()
    rc = run_cli(calibrate_camera.main, [str(boards), "--rig", str(tmp_path / "rig.json"), *args], prog="calibrate_camera.py")
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("calibrate_camera.py: error:")
    import re

    assert re.search(msg, err), err
    assert (tmp_path / "rig.json").read_bytes() == before


def test_bad_rig_refused_before_the_work(boards, tmp_path, capsys):
    d = json.loads(json.dumps({"width": 45, "rim_z": 40, "markers": [[0, 5, -8], [1, 60, -8], [2, 5, 53]],
                               "marker_size": 10, "camera": [1000, 1000, 359.5, 239.5], "image_size": [720, 480],
                               "lens": "wide"}))
    (tmp_path / "rig.json").write_text(json.dumps(d))
    r = run_program("calibrate_camera.py", boards, "--board", "chessboard:7x5:8", "--rig", tmp_path / "rig.json")
    assert r.returncode == 2 and "unknown key(s) ['lens']" in r.stderr and "Traceback" not in r.stderr
    rc = run_cli(calibrate_camera.main, [str(boards), "--board", "chessboard:7x5:8", "--rig", str(tmp_path / "no.json")],
                 prog="calibrate_camera.py")
    err = capsys.readouterr().err
    assert rc == 2 and "no.json" in err and err.count("\n") == 1


def lens_warning_run(boards, tmp_path, seed=5):
    """closed_h10's demo field photographed through CAM at z = 28 and 8 mm (render seed
    ``seed``) in ``tmp_path``, analysed with the pinhole rig a user starts with (into
    ``a``), calibrated from the board photos in ``boards`` and analysed again (into ``b``).
    Returns (exit status, stderr) of each analysis and the calibration, and a dict:
    ``uncal`` / ``cal`` the largest marker error (mm) before / after, ``k1_extra`` the lens
    check's k1 before.  Also used by benchmarks/bench_test_tolerances.py."""
    import contextlib
    import io
    from dataclasses import replace

    from data_synthetic.excavation import demo_field, render_layers
    from model import load_scene

    import analyze_excavation

    scene = load_scene("closed_h10")
    r = render_layers(demo_field(scene), scene, seed=seed, z=[28.0, 8.0], S=55.0, camera=CAM)
    (tmp_path / "photos").mkdir()
    for n, p in zip(r.layers["photo"], r.photos):
        (tmp_path / "photos" / n).write_bytes(p)
    r.layers.to_csv(tmp_path / "layers.csv", index=False)
    save_rig(replace(r.truth.rig, distortion=()), tmp_path / "rig.json")  # the pinhole a user starts with
    args = [str(tmp_path / "photos"), str(tmp_path / "layers.csv"), "-q", "--no-figures"]
    runs = []
    for prog, a in ((analyze_excavation, args + ["-o", str(tmp_path / "a")]),
                    (calibrate_camera, [str(boards), "--board", "chessboard:7x5:8", "--rig", str(tmp_path / "rig.json")]),
                    (analyze_excavation, args + ["-o", str(tmp_path / "b")])):
        so, se = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            runs.append((run_cli(prog.main, a), se.getvalue()))
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    return runs, a, b, dict(uncal=max(L["marker_max_mm"] for L in a["layers"]),
                            cal=max(L["marker_max_mm"] for L in b["layers"]),
                            k1_extra=a["camera"]["lens_check"]["k1_extra"])


def test_uncalibrated_warning_then_calibrated(boards, tmp_path):
    """The user's path: photos of a distorted lens analysed with a pinhole rig warn and name
    calibrate_camera.py; after calibrating from the board photos the warning is gone and
    summary.json reports the lens.  Bars: docs/test-tolerances.md rows "calibrate_camera.py
    then analyze_excavation.py ..."."""
    runs, summ0, summ, e = lens_warning_run(boards, tmp_path)
    (rc, err), (rc_cal, _), (rc2, err2) = runs
    assert rc == 0 and rc_cal == 0 and rc2 == 0
    assert "warning: lens distortion not described by the rig" in err and "calibrate_camera.py" in err
    assert len(summ0["warnings"]) == 1 and summ0["camera"]["distortion_k1_k2_p1_p2_k3"] is None
    assert e["k1_extra"] < -0.255  # 4-sigma bound -0.2548 rounded toward the mean (was -0.25; before that -0.1)
    assert "warning" not in err2
    rig = load_rig(tmp_path / "rig.json")
    assert summ["warnings"] == [] and summ["camera"]["distortion_k1_k2_p1_p2_k3"] == list(rig.distortion)
    assert summ["camera"]["calibration"]["board"] == "chessboard:7x5:8" and summ["rig"]["distortion"] == list(rig.distortion)
    # 4 px per mm here: the corners' own noise is ~0.1 mm, the lens added as much again
    # (render seeds 0-9: 0.123 +- 0.014 mm, up to 0.144; uncalibrated / calibrated 2.94 +- 0.36)
    assert e["cal"] < min(0.15, e["uncal"] / 1.5), e
