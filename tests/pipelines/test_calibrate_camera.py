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


@pytest.fixture(scope="module")
def boards(tmp_path_factory):
    d = tmp_path_factory.mktemp("boards")
    rb = render_board_photos(CAM, "chessboard:7x5:8", seed=2, n=8)
    for n, p in zip(rb.names, rb.photos):
        (d / n).write_bytes(p)
    (d / "notes.txt").write_text("not a photo")
    return d


def _rig(path):
    rig = Rig(width=45, rim_z=40, markers=((0, 5, -8), (1, 60, -8), (2, 5, 53), (3, 60, 53)), marker_size=10,
              camera=(1000.0, 1000.0, 359.5, 239.5), image_size=(720, 480))
    save_rig(rig, path)
    return rig


def test_calibrates_into_the_rig_in_place(boards, tmp_path, capsys):
    old = _rig(tmp_path / "rig.json")
    rc = run_cli(calibrate_camera.main, [str(boards), "--board", "chessboard:7x5:8", "--rig", str(tmp_path / "rig.json")])
    out = capsys.readouterr()
    assert rc == 0, out.err
    line = out.out.strip()
    assert line.count("\n") == 0 and line.startswith("calibrate_camera.py: 8 of 8 photos") and "RMS" in line
    new = load_rig(tmp_path / "rig.json")
    assert new.markers == old.markers and new.width == old.width and new.rim_z == old.rim_z
    assert new.image_size == (720, 480) and new.calibration["board"] == "chessboard:7x5:8"
    assert new.calibration["photos_used"] == 8 and new.calibration["rms_px"] < 0.1
    std = new.calibration["std"]
    assert abs(new.camera[0] - CAM.focal_px) < 5 * std["fx"]
    assert abs(new.distortion[0] - LENS[0]) < 5 * std["k1"] and new.distortion[4] == 0.0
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


def test_uncalibrated_warning_then_calibrated(boards, tmp_path, capsys):
    """The user's path: photos of a distorted lens analysed with a pinhole rig warn and name
    calibrate_camera.py; after calibrating from the board photos the warning is gone and
    summary.json reports the lens."""
    from dataclasses import replace

    from data_synthetic.excavation import demo_field, render_layers
    from model import load_scene

    import analyze_excavation

    scene = load_scene("closed_h10")
    r = render_layers(demo_field(scene), scene, seed=5, z=[28.0, 8.0], S=55.0, camera=CAM)
    (tmp_path / "photos").mkdir()
    for n, p in zip(r.layers["photo"], r.photos):
        (tmp_path / "photos" / n).write_bytes(p)
    r.layers.to_csv(tmp_path / "layers.csv", index=False)
    save_rig(replace(r.truth.rig, distortion=()), tmp_path / "rig.json")  # the pinhole a user starts with
    args = [str(tmp_path / "photos"), str(tmp_path / "layers.csv"), "-q", "--no-figures"]
    assert run_cli(analyze_excavation.main, args + ["-o", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "warning: lens distortion not described by the rig" in err and "calibrate_camera.py" in err
    summ = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert len(summ["warnings"]) == 1 and summ["camera"]["distortion_k1_k2_p1_p2_k3"] is None
    assert summ["camera"]["lens_check"]["k1_extra"] < -0.1
    uncal = max(L["marker_max_mm"] for L in summ["layers"])
    assert run_cli(calibrate_camera.main, [str(boards), "--board", "chessboard:7x5:8", "--rig",
                                           str(tmp_path / "rig.json")]) == 0
    capsys.readouterr()
    assert run_cli(analyze_excavation.main, args + ["-o", str(tmp_path / "b")]) == 0
    assert "warning" not in capsys.readouterr().err
    summ = json.loads((tmp_path / "b" / "summary.json").read_text())
    rig = load_rig(tmp_path / "rig.json")
    assert summ["warnings"] == [] and summ["camera"]["distortion_k1_k2_p1_p2_k3"] == list(rig.distortion)
    assert summ["camera"]["calibration"]["board"] == "chessboard:7x5:8" and summ["rig"]["distortion"] == list(rig.distortion)
    # 4 px per mm here: the corners' own noise is ~0.1 mm, the lens added as much again
    assert max(L["marker_max_mm"] for L in summ["layers"]) < min(0.15, uncal / 1.5), uncal
