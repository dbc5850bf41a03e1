"""granmri.excavation.calibration: boards read from their spec, the camera calibrated from
rendered board photos of a known lens (and against OpenCV's own textbook recipe on the
same photos), the calibration put into a rig, the lens model's projection and its inverse."""

import cv2
import numpy as np
import pytest

from data_synthetic.excavation import Camera, render_board_photos
from granmri.excavation import (Board, ExcavationError, Rig, apply_calibration, calibrate_camera, distort_px,
                                find_board, parse_board, plane_homography, undistort_px)

# the reference rig's long lens (f = 2000 px at 1200 px) scaled to 800 x 600, a strong barrel
LENS = (-0.25, 0.03, 4e-4, -3e-4, 0.0)
CAM = Camera(image_size=(800, 600), fov_mm=120.0, distortion=LENS)


def _grey(b):
    return cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_GRAYSCALE)


def chess_photos(seed):
    """Ten rendered photos of the 9x6 chessboard of 8 mm squares through CAM, render seed
    ``seed``: the rendering and the (name, grey image) pairs."""
    rb = render_board_photos(CAM, "chessboard:9x6:8", seed=seed, n=10)
    return rb, [(n, _grey(p)) for n, p in zip(rb.names, rb.photos)]


CHESS_SEED = 11  # the photo seed of the chessboard fixture; the benchmark varies it over 0..9
CHARUCO_SEED = 4  # the photo seed of test_charuco_and_refusals; the benchmark varies it over 0..9


@pytest.fixture(scope="module")
def chess():
    return chess_photos(CHESS_SEED)


def chess_calibration_errors(rb, items):
    """calibrate_camera on the chessboard photos ``(rb, items)`` (chess_photos), and OpenCV's
    textbook recipe on the same photos (findChessboardCorners, cornerSubPix 11x11,
    calibrateCamera with k3 fixed).  Returns the calibration and a dict: ``rms`` its
    reprojection RMS (px), ``pull`` the largest |fitted - true| / OpenCV's std over the
    camera and lens parameters, ``cv_rms`` the textbook recipe's RMS (px), ``cv_camera``
    and ``cv_k`` the largest difference of the camera / k1, k2 from the recipe's in units
    of max(std cx, std fx) / std k2.  Also used by benchmarks/bench_test_tolerances.py."""
    cal = calibrate_camera(items, "chessboard:9x6:8")
    K = CAM.matrix()
    truth = dict(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], k1=LENS[0], k2=LENS[1], p1=LENS[2], p2=LENS[3])
    got = dict(zip(("fx", "fy", "cx", "cy"), cal.camera)) | dict(zip(("k1", "k2", "p1", "p2"), cal.distortion))
    pull = max(abs(got[k] - v) / cal.std[k] for k, v in truth.items())
    obj, img = [], []
    for _, g in items:
        ok, c = cv2.findChessboardCorners(g, (9, 6))
        assert ok
        c = cv2.cornerSubPix(g, c, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-3))
        img.append(c)
        obj.append(parse_board("chessboard:9x6:8").object_points().astype(np.float32))
    rms, K2, d2, _, _ = cv2.calibrateCamera(obj, img, (800, 600), None, None, flags=cv2.CALIB_FIX_K3)
    d2 = d2.ravel()
    cam = np.max(np.abs(np.asarray(cal.camera) - [K2[0, 0], K2[1, 1], K2[0, 2], K2[1, 2]]))
    return cal, dict(rms=float(cal.rms_px), pull=float(pull), cv_rms=float(rms),
                     cv_camera=float(cam / max(cal.std["cx"], cal.std["fx"])),
                     cv_k=float(np.max(np.abs(np.asarray(cal.distortion[:2]) - d2[:2])) / cal.std["k2"]))


def test_parse_board():
    b = parse_board("chessboard:9x6:25")
    assert (b.kind, b.cols, b.rows, b.square) == ("chessboard", 9, 6, 25.0) and b.spec == "chessboard:9x6:25"
    assert b.size_mm == (250.0, 175.0) and b.object_points().shape == (54, 3)
    np.testing.assert_allclose(b.object_points()[[0, 1, 9]], [[25, 25, 0], [50, 25, 0], [25, 50, 0]])
    c = parse_board("charuco:7x5:30mm:22mm:DICT_5X5_100")
    assert (c.cols, c.rows, c.marker, c.dictionary) == (7, 5, 22.0, "DICT_5X5_100")
    assert c.object_points().shape == (24, 3) and parse_board(c.spec) == c
    for bad, msg in (("chess:9x6:25", "expected chessboard"), ("chessboard:9x6", "expected"),
                     ("chessboard:9x6:25:10", "COLSxROWS:SQUAREmm only"), ("charuco:7x5:30", "marker size"),
                     ("charuco:7x5:30:40", "between 0 and the square"), ("chessboard:1x6:25", "at least 2x2"),
                     ("chessboard:9x6:0", "positive"), ("charuco:7x5:30:22:DICT_NOPE", "unknown ArUco")):
        with pytest.raises(ExcavationError, match=msg):
            parse_board(bad)


def test_calibration_recovers_the_lens_and_matches_opencv(chess):
    """Bars: docs/test-tolerances.md rows "chessboard calibration ..." (the lens within 5 of
    OpenCV's standard deviations: the corner noise is not white)."""
    rb, items = chess
    cal, e = chess_calibration_errors(rb, items)
    assert len(cal.per_photo_px) == 10 and cal.rejected == () and cal.image_size == (800, 600)
    # corner noise of the rendered photos (blur 0.6 px, JPEG q85) is a few hundredths of a px
    assert e["rms"] < 0.058  # was 0.1
    assert e["pull"] <= 5
    assert cal.distortion[4] == 0.0 and cal.fix_k3
    # OpenCV's textbook recipe on the same photos
    assert e["cv_camera"] < 1.8 and e["cv_k"] < 1.0  # were 5 and 5
    assert e["cv_rms"] < 0.053  # was 0.15


def charuco_errors(seed):
    """calibrate_camera on six rendered photos of the 8x6 ChArUco board (render seed
    ``seed``), and find_board on the first photo at its own size and upsampled 3x (searched
    at 1000 px, refined at full resolution).  Returns the rendering and a dict: ``rms`` the
    reprojection RMS (px), ``n`` the photos used, ``k1_pull`` and ``fx_pull`` |fitted -
    true| / OpenCV's std, ``n3`` the corners found on the large photo, ``e1`` and ``e3``
    their RMS errors (px of each photo), ``e3_excess`` = e3 - 3 e1.  Also used by
    benchmarks/bench_test_tolerances.py."""
    rb = render_board_photos(CAM, "charuco:8x6:7:5", seed=seed, n=6)
    cal = calibrate_camera([(n, _grey(p)) for n, p in zip(rb.names, rb.photos)], "charuco:8x6:7:5")
    ch = parse_board("charuco:8x6:7:5")

    def err(g, k):
        ip, op = find_board(g, ch, max_detect_px=1000)
        ids = [int(np.flatnonzero((ch.object_points() == o).all(1))[0]) for o in op]
        return len(ip), float(np.sqrt(np.mean((ip - ((rb.corners[0][ids] + 0.5) * k - 0.5)) ** 2)))

    _, e1 = err(_grey(rb.photos[0]), 1)
    n3, e3 = err(cv2.resize(_grey(rb.photos[0]), None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC), 3)
    return rb, dict(rms=float(cal.rms_px), n=len(cal.per_photo_px),
                    k1_pull=float(abs(cal.distortion[0] - LENS[0]) / cal.std["k1"]),
                    fx_pull=float(abs(cal.camera[0] - CAM.focal_px) / cal.std["fx"]),
                    n3=n3, e1=e1, e3=e3, e3_excess=e3 - 3 * e1)


def test_charuco_and_refusals(tmp_path):
    """Bars: docs/test-tolerances.md rows "ChArUco calibration ..." (the lens within 5 of
    OpenCV's standard deviations)."""
    rb, e = charuco_errors(CHARUCO_SEED)
    assert e["n"] == 6 and e["rms"] < 0.118  # was 0.2
    assert e["k1_pull"] <= 5 and e["fx_pull"] <= 5
    # a large photo: searched at a reduced size, refined at full resolution
    assert e["n3"] >= 20 and e["e1"] < 0.18 and e["e3"] < 0.247  # e1 was 0.25
    assert e["e3_excess"] < 0.1  # as good as at the photo's own size (x3)
    # wrong board size: not found, the photos named
    with pytest.raises(ExcavationError, match=r"found in 0 of 6 photos.*board_01.jpg"):
        calibrate_camera([(n, _grey(p)) for n, p in zip(rb.names, rb.photos)], "chessboard:8x5:7")
    with pytest.raises(ExcavationError, match=r"b.png: photo is 400x300 px but a.png is 800x600"):
        calibrate_camera([("a.png", np.zeros((600, 800), np.uint8)), ("b.png", np.zeros((300, 400), np.uint8))],
                         "chessboard:9x6:8")
    with pytest.raises(FileNotFoundError, match="nope"):
        calibrate_camera(tmp_path / "nope", "chessboard:9x6:8")
    with pytest.raises(ExcavationError, match="no photos"):
        calibrate_camera(tmp_path, "chessboard:9x6:8")


def large_chess_corner_error(rb, items):
    """The largest corner error (px) of find_board on the first chessboard photo of
    ``(rb, items)`` (chess_photos) upsampled 3x to 2400 px (searched at 1000 px, refined at
    full resolution).  Also used by benchmarks/bench_test_tolerances.py."""
    g = cv2.resize(items[0][1], None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC)
    ip, op = find_board(g, parse_board("chessboard:9x6:8"), max_detect_px=1000)
    truth = (rb.corners[0] + 0.5) * 3 - 0.5
    return float(np.minimum(np.abs(ip - truth).max(), np.abs(ip - truth[::-1]).max()))


def test_find_board_on_a_large_photo_refines_at_full_resolution(chess):
    """3x upsampled: about 3x the 0.1 px of the original.  Bar: docs/test-tolerances.md row
    "chessboard photo upsampled 3x ..."."""
    assert large_chess_corner_error(*chess) < 0.5


def test_apply_calibration_keeps_the_markers(chess):
    rb, items = chess
    cal = calibrate_camera(items, parse_board("chessboard:9x6:8"))
    rig = Rig(width=45, rim_z=40, markers=((0, 5, -8), (1, 60, -8), (2, 5, 53)), marker_size=10,
              camera=(1000, 1000, 599.5, 399.5), image_size=(1200, 800), x_range=(0.0, 110.0))
    new = apply_calibration(rig, cal)
    assert new.markers == rig.markers and new.x_range == rig.x_range and new.width == rig.width
    assert new.camera == cal.camera and new.distortion == cal.distortion and new.image_size == (800, 600)
    rec = new.calibration
    assert rec["board"] == "chessboard:9x6:8" and rec["photos_used"] == 10 and rec["image_size"] == [800, 600]
    assert rec["fix_k3"] is True and abs(rec["rms_px"] - cal.rms_px) < 1e-4
    assert Rig.from_dict(new.to_dict()) == new


def test_lens_projection_and_its_inverse():
    K = CAM.matrix()
    rng = np.random.default_rng(0)
    rvec, tvec = np.array([0.1, -0.05, 0.2]), np.array([-60.0, -20.0, 300.0])
    X, Y = rng.uniform(0, 120, 200), rng.uniform(0, 45, 200)
    H = plane_homography(K, rvec, tvec, -12.0)
    u, v = distort_px(H, LENS, K, X, Y)
    ref, _ = cv2.projectPoints(np.column_stack([X, Y, np.full(200, -12.0)]), rvec, tvec, K, np.array(LENS))
    np.testing.assert_allclose(np.column_stack([u, v]), ref.reshape(-1, 2), atol=1e-9)
    # undistorted back onto the pinhole of the same K, to far better than a thousandth of a px
    ideal = cv2.perspectiveTransform(np.column_stack([X, Y]).reshape(-1, 1, 2), H).reshape(-1, 2)
    np.testing.assert_allclose(undistort_px(np.column_stack([u, v]), K, LENS), ideal, atol=1e-6)
