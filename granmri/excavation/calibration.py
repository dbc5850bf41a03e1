"""Camera calibration for the excavation rig, and the lens check of an analysis.

:func:`calibrate_camera` measures a camera's intrinsics and lens distortion from photos
of a flat calibration board (a chessboard, ``chessboard:COLSxROWS:SQUAREmm`` with the
inner corners counted, or a ChArUco board, ``charuco:COLSxROWS:SQUAREmm:MARKERmm[:DICT]``
with the squares counted) with OpenCV (:func:`cv2.calibrateCamera`): fx, fy, cx, cy and
the distortion k1, k2, p1, p2 (k3 fixed at 0 unless asked for: with a dozen photos of a
long lens it is poorly determined and trades off against k1 and k2), with the RMS
reprojection error.  :func:`apply_calibration` puts it into a :class:`Rig` (markers
kept, the calibration's image size and provenance recorded); ``pipelines/calibrate_camera.py``
does both and rewrites the rig file atomically.

:func:`lens_check` asks whether an analysed photo set shows a lens distortion that the
rig does not describe, in two independent ways:

* the marker corners: each photo's pose is solved from its 24-odd corners; a radial
  term k1 common to all photos is fitted on top of the rig's lens, the poses re-solved.
  Its significance ``z = sqrt(chi2(0) - chi2(k1)) / sigma`` (a likelihood ratio; sigma
  the corner scatter left with k1) says whether the residuals are above what the
  corner-location noise explains;
* the rim's inner edges (straight): their bow in the undistorted photos
  (:func:`granmri.excavation.rectify.rim_bows`), combined over the photos in units of
  its standard error.

Either beyond ``z_warn`` (default 6) together with an error on the layer plane beyond
``min_effect_mm`` (default 0.05 mm, half a rectified pixel) gives a warning naming ``calibrate_camera.py``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import cv2
import numpy as np

from granmri.excavation.rectify import local_scale, plane_homography
from granmri.excavation.rig import ExcavationError, Rig

__all__ = ["Board", "parse_board", "find_board", "CameraCalibration", "calibrate_camera", "apply_calibration",
           "LensCheck", "lens_check"]

PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")


@dataclass(frozen=True)
class Board:
    """A flat calibration board.

    Attributes
    ----------
    kind : str
        ``"chessboard"`` or ``"charuco"``.
    cols, rows : int
        Chessboard: inner corners along the board's width and height.  ChArUco: squares.
    square : float
        Side of a square, mm.
    marker : float
        ChArUco: side of the ArUco marker inside a white square, mm (0 for a chessboard).
    dictionary : str
        ChArUco: the ArUco dictionary (an attribute of ``cv2.aruco``).
    """

    kind: str
    cols: int
    rows: int
    square: float
    marker: float = 0.0
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self):
        if self.kind not in ("chessboard", "charuco"):
            raise ExcavationError(f"board: kind must be 'chessboard' or 'charuco', got {self.kind!r}")
        lo = 2 if self.kind == "chessboard" else 3
        if self.cols < lo or self.rows < lo:
            raise ExcavationError(f"board: need at least {lo}x{lo} "
                                  f"{'inner corners' if self.kind == 'chessboard' else 'squares'}, "
                                  f"got {self.cols}x{self.rows}")
        if not (self.square > 0 and math.isfinite(self.square)):
            raise ExcavationError(f"board: square size must be a positive number of mm, got {self.square}")
        if self.kind == "charuco":
            if not (0 < self.marker < self.square):
                raise ExcavationError(f"board: ChArUco marker size must be between 0 and the square size "
                                      f"{self.square} mm, got {self.marker}")
            if not hasattr(cv2.aruco, self.dictionary):
                raise ExcavationError(f"board: unknown ArUco dictionary {self.dictionary!r}")

    @property
    def spec(self) -> str:
        """The board as :func:`parse_board` reads it."""
        if self.kind == "chessboard":
            return f"chessboard:{self.cols}x{self.rows}:{self.square:g}"
        return f"charuco:{self.cols}x{self.rows}:{self.square:g}:{self.marker:g}:{self.dictionary}"

    @property
    def size_mm(self) -> tuple[float, float]:
        """Width and height of the squared area, mm."""
        n = (self.cols + 1, self.rows + 1) if self.kind == "chessboard" else (self.cols, self.rows)
        return n[0] * self.square, n[1] * self.square

    def object_points(self) -> np.ndarray:
        """(n, 3) corner positions on the board, mm (Z = 0): chessboard inner corners in
        OpenCV's order, or ChArUco corners by id."""
        if self.kind == "charuco":
            return np.asarray(self._charuco().getChessboardCorners(), float).reshape(-1, 3)
        g = np.mgrid[0:self.cols, 0:self.rows].T.reshape(-1, 2).astype(float)
        # the first inner corner sits one square in from the board's edge
        return np.column_stack([(g + 1.0) * self.square, np.zeros(len(g))])

    def _charuco(self):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square, self.marker, d)

    def texture(self, px_per_square: int) -> np.ndarray:
        """The board's picture (uint8 grey: black 0, white 255), the squared area only,
        rows along +y from y = 0, ``px_per_square`` texels per square (an integer, so
        every square edge falls on a texel boundary; a ChArUco board may come back a few
        texels per square larger, read it from the shape); texel j covers
        [j, j + 1) * square / px_per_square mm."""
        k = int(px_per_square)
        if k < 4:
            raise ExcavationError(f"board texture: need at least 4 texels per square, got {px_per_square}")
        nx, ny = (self.cols + 1, self.rows + 1) if self.kind == "chessboard" else (self.cols, self.rows)
        if self.kind == "charuco":
            # OpenCV 5.1 fails an assertion for a few sizes (rounding of the marker's
            # place): take the next size that works; the caller reads k from the shape
            for kk in range(k, k + 8):
                try:
                    img = self._charuco().generateImage((nx * kk, ny * kk), marginSize=0, borderBits=1)
                except cv2.error:
                    continue
                return np.ascontiguousarray(img)
            raise ExcavationError(f"board texture: OpenCV could not draw {self.spec} at {k} px per square")
        j = np.arange(nx * k) // k
        i = np.arange(ny * k) // k
        return np.where((j[None, :] + i[:, None]) % 2 == 0, 0, 255).astype(np.uint8)


def parse_board(spec: str) -> Board:
    """Read a board from ``chessboard:COLSxROWS:SQUAREmm`` (inner corners) or
    ``charuco:COLSxROWS:SQUAREmm:MARKERmm[:DICT]`` (squares), e.g.
    ``chessboard:9x6:25`` or ``charuco:7x5:30:22:DICT_4X4_50``."""
    m = re.fullmatch(r"\s*(chessboard|charuco):(\d+)x(\d+):([0-9.eE+-]+)(?:mm)?"
                     r"(?::([0-9.eE+-]+)(?:mm)?)?(?::(DICT_\w+))?\s*", str(spec))
    if not m:
        raise ExcavationError(f"--board {spec!r}: expected chessboard:COLSxROWS:SQUAREmm (inner corners) or "
                              "charuco:COLSxROWS:SQUAREmm:MARKERmm[:DICT] (squares), e.g. chessboard:9x6:25")
    kind, c, r, sq, mk, dic = m.groups()
    if kind == "chessboard" and (mk or dic):
        raise ExcavationError(f"--board {spec!r}: a chessboard takes COLSxROWS:SQUAREmm only")
    if kind == "charuco" and not mk:
        raise ExcavationError(f"--board {spec!r}: a ChArUco board needs the marker size: "
                              "charuco:COLSxROWS:SQUAREmm:MARKERmm")
    try:
        return Board(kind, int(c), int(r), float(sq), float(mk or 0.0), dic or "DICT_4X4_50")
    except ValueError as exc:
        raise ExcavationError(f"--board {spec!r}: {exc}") from None


def find_board(grey, board: Board, *, max_detect_px=2000):
    """Find the board's corners in a grey photo.

    Returns
    -------
    (image_points, object_points) : numpy.ndarray or None
        (n, 2) px and (n, 3) mm, or None if the board is not found (a chessboard must be
        seen whole; a ChArUco board needs at least 6 corners).
    """
    h, w = grey.shape[:2]
    scale = min(1.0, max_detect_px / max(h, w))
    small = cv2.resize(grey, (int(round(w * scale)), int(round(h * scale))),
                       interpolation=cv2.INTER_AREA) if scale < 1 else grey
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 60, 1e-3)
    if board.kind == "chessboard":
        ok, c = cv2.findChessboardCorners(small, (board.cols, board.rows),
                                          cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            return None
        c = c.reshape(-1, 2).astype(np.float64)
        if scale < 1:
            c = (c + 0.5) / scale - 0.5
        # refinement window: a third of the smallest square side, at full resolution
        side = _min_spacing(c.reshape(board.rows, board.cols, 2))
        win = int(max(3, min(25, side / 3)))
        ref = c.astype(np.float32).reshape(-1, 1, 2)
        cv2.cornerSubPix(grey, ref, (win, win), (-1, -1), crit)
        return ref.reshape(-1, 2).astype(np.float64), board.object_points()
    det = cv2.aruco.CharucoDetector(board._charuco())
    cc, ids, _, _ = det.detectBoard(small)
    if ids is None or len(ids) < 6:
        return None
    c = cc.reshape(-1, 2).astype(np.float64)
    if scale < 1:
        c = (c + 0.5) / scale - 0.5
        ref = c.astype(np.float32).reshape(-1, 1, 2)
        # a third of the corner spacing (the nearest neighbour of each corner, median), and
        # inside the white margin between the corner and the ArUco markers' edges (the
        # markers' edges pull a wider window off the corner)
        dd = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=2)
        np.fill_diagonal(dd, np.inf)
        spacing = np.median(dd.min(axis=1))
        margin = 0.5 * (board.square - board.marker) / board.square * spacing
        win = int(max(3, min(25, spacing / 3, 0.8 * margin)))
        cv2.cornerSubPix(grey, ref, (win, win), (-1, -1), crit)
        c = ref.reshape(-1, 2).astype(np.float64)
    return c, board.object_points()[ids.ravel()]


def _min_spacing(g):
    dx = np.linalg.norm(np.diff(g, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(g, axis=0), axis=2)
    return float(min(dx.min(), dy.min()))


@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """Result of :func:`calibrate_camera`.

    Attributes
    ----------
    camera : tuple of float
        (fx, fy, cx, cy), px, for photos of ``image_size`` (pixel centres at integers).
    distortion : tuple of float
        (k1, k2, p1, p2, k3), dimensionless.
    image_size : tuple of int
        (width, height) of the calibration photos, px.
    rms_px : float
        RMS reprojection error over all corners used, px.
    per_photo_px : dict
        {photo name: RMS reprojection error, px} of the photos used.
    rejected : tuple of str
        Photos in which the board was not found.
    board : Board
    fix_k3 : bool
    std : dict
        Standard deviations of the estimates (``fx``, ``fy``, ``cx``, ``cy``, ``k1``,
        ``k2``, ``p1``, ``p2``, ``k3``) from OpenCV.
    n_corners : int
    """

    camera: tuple[float, float, float, float]
    distortion: tuple[float, float, float, float, float]
    image_size: tuple[int, int]
    rms_px: float
    per_photo_px: dict
    rejected: tuple[str, ...]
    board: Board
    fix_k3: bool
    std: dict = field(default_factory=dict)
    n_corners: int = 0

    def record(self) -> dict:
        """What :func:`apply_calibration` stores in the rig's ``calibration``."""
        return {"board": self.board.spec, "photos_used": len(self.per_photo_px), "photos_rejected": len(self.rejected),
                "corners": int(self.n_corners), "rms_px": round(float(self.rms_px), 4),
                "image_size": list(self.image_size), "fix_k3": bool(self.fix_k3),
                "std": {k: float(f"{v:.3g}") for k, v in self.std.items()},
                "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}


def _read_grey(path):
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such photo")
    # the sensor's frame: the EXIF orientation is not applied (see read_photo)
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION)
    if img is None:
        raise ExcavationError(f"{p}: not a readable image")
    return img


def calibrate_camera(photos, board, *, fix_k3=True, min_photos=5, max_detect_px=2000) -> CameraCalibration:
    """Calibrate a camera from photos of a flat board.

    Parameters
    ----------
    photos : str or Path or sequence
        A folder (its .jpg/.jpeg/.png/.tif/.tiff/.bmp files, sorted) or a list of photo
        files or of (name, grey uint8 array) pairs.  Read in the sensor's frame (the
        EXIF orientation not applied), as :func:`analyze` reads the layer photos.
    board : Board or str
        The board (:func:`parse_board`).
    fix_k3 : bool
        Keep k3 at 0 (default) or fit it too.
    min_photos : int
        Fewest photos with the board found.
    max_detect_px : int
        Largest side the board is searched at (corners refined at full resolution).

    Returns
    -------
    CameraCalibration

    Raises
    ------
    ExcavationError
        Photos of different sizes (naming the first that differs), the board found in
        fewer than ``min_photos`` photos (naming those without it).
    """
    board = parse_board(board) if isinstance(board, str) else board
    if isinstance(photos, (str, Path)):
        folder = Path(photos)
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: no such folder of calibration photos")
        items = sorted(p for p in folder.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES)
        if not items:
            raise ExcavationError(f"{folder}: no photos ({', '.join(PHOTO_SUFFIXES)}) in the folder")
    else:
        items = list(photos)
    obj, img, names, rejected = [], [], [], []
    size = None
    first = None
    for it in items:
        name, grey = (str(it[0]), it[1]) if isinstance(it, tuple) else (str(it), _read_grey(it))
        if grey.ndim == 3:
            grey = cv2.cvtColor(grey, cv2.COLOR_BGR2GRAY)
        s = (grey.shape[1], grey.shape[0])
        if size is None:
            size, first = s, name
        elif s != size:
            raise ExcavationError(f"{name}: photo is {s[0]}x{s[1]} px but {first} is {size[0]}x{size[1]} px; "
                                  "calibrate with photos of one size and orientation")
        found = find_board(grey, board, max_detect_px=max_detect_px)
        if found is None:
            rejected.append(name)
            continue
        img.append(found[0].astype(np.float32).reshape(-1, 1, 2))
        obj.append(found[1].astype(np.float32).reshape(-1, 1, 3))
        names.append(name)
    if len(names) < min_photos:
        raise ExcavationError(f"board {board.spec} found in {len(names)} of {len(items)} photos; need at least "
                              f"{min_photos} (not found in: {', '.join(Path(n).name for n in rejected[:6])}"
                              f"{' ...' if len(rejected) > 6 else ''}); wrong COLSxROWS?")
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs, sd_int, _, per = cv2.calibrateCameraExtended(obj, img, size, None, None,
                                                                             flags=flags, criteria=crit)
    dist = np.asarray(dist, float).ravel()
    dist = np.concatenate([dist, np.zeros(max(0, 5 - len(dist)))])[:5]
    sd = np.asarray(sd_int, float).ravel()
    keys = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
    return CameraCalibration(camera=(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])),
                             distortion=tuple(float(c) for c in dist), image_size=(int(size[0]), int(size[1])),
                             rms_px=float(rms), per_photo_px={n: float(e) for n, e in zip(names, np.ravel(per))},
                             rejected=tuple(rejected), board=board, fix_k3=bool(fix_k3),
                             std={k: float(v) for k, v in zip(keys, sd)}, n_corners=int(sum(len(i) for i in img)))


def apply_calibration(rig: Rig, cal: CameraCalibration) -> Rig:
    """The rig with the calibrated camera: intrinsics, distortion, the calibration's
    image size and its record (:meth:`CameraCalibration.record`); markers and cell
    unchanged."""
    return replace(rig, camera=tuple(cal.camera), distortion=tuple(cal.distortion), image_size=tuple(cal.image_size),
                   calibration=cal.record())


# ------------------------------------------------------------------------- lens check


@dataclass(frozen=True)
class LensCheck:
    """Result of :func:`lens_check`.

    Attributes
    ----------
    k1_extra : float
        Radial k1 fitted on top of the rig's lens from the marker corners of all
        photos (0: none needed).
    marker_z : float
        Its significance, in standard deviations of the corner noise.
    marker_sigma_px : float
        Corner scatter left with ``k1_extra``, px.
    marker_rms_px, marker_rms_px_fitted : float
        Corner RMS reprojection error with the rig's lens and with ``k1_extra``, px.
    rim_bow_mm : float
        Weighted mean bow of the rim edges in the undistorted photos, mm on the rim
        plane; negative: bowed towards the picture's centre (barrel distortion).
    rim_z : float
        |rim_bow_mm| over its standard error.
    rim_edges : int
        Edges measured.
    effect_mm : float
        Largest displacement ``k1_extra`` implies on the layer view, mm.
    warning : str
        Empty, or the warning naming ``calibrate_camera.py``.
    """

    k1_extra: float
    marker_z: float
    marker_sigma_px: float
    marker_rms_px: float
    marker_rms_px_fitted: float
    rim_bow_mm: float
    rim_z: float
    rim_edges: int
    effect_mm: float
    warning: str

    def to_dict(self) -> dict:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


def _marker_chi2(rects, rig, k1):
    """Sum of squared corner reprojection errors (px^2) and corner count over photos,
    each pose re-solved with the rig's lens plus a radial ``k1``."""
    base = rig.distortion_coeffs()
    dist = np.zeros(5) if base is None else base.copy()
    dist[0] += k1
    chi2, n, poses = 0.0, 0, 0
    for r in rects:
        if r.corners_px is None or len(r.corners_px) < 8:
            continue
        K = rig.camera_matrix(r.image_shape)
        obj = np.column_stack([r.corners_mm, np.zeros(len(r.corners_mm))]).astype(np.float64)
        ip = r.corners_px.astype(np.float64)
        ok, rv, tv = cv2.solvePnP(obj, ip, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            continue
        rv, tv = cv2.solvePnPRefineLM(obj, ip, K, dist, rv, tv)
        pr, _ = cv2.projectPoints(obj, rv, tv, K, dist)
        e = pr.reshape(-1, 2) - ip
        chi2 += float((e ** 2).sum())
        n += 2 * len(ip)
        poses += 1
    return chi2, n, poses


def lens_check(rects, rig: Rig, *, z_warn=6.0, min_effect_mm=0.05, k1_bound=0.8) -> LensCheck:
    """Does the photo set show a lens distortion the rig does not describe?

    Parameters
    ----------
    rects : sequence of Rectified
        The rectified layers (:func:`rectify`; their corners and rim bows are used).
    rig : Rig
    z_warn : float
        Significance (standard deviations) beyond which a test counts.
    min_effect_mm : float
        Smallest error on the layer plane worth a warning, mm.
    k1_bound : float
        Search range of the extra k1 is +-``k1_bound``.

    Returns
    -------
    LensCheck
    """
    from scipy.optimize import minimize_scalar

    chi0, n, poses = _marker_chi2(rects, rig, 0.0)
    if poses == 0:
        return LensCheck(0.0, 0.0, float("nan"), float("nan"), float("nan"), float("nan"), 0.0, 0, 0.0, "")
    opt = minimize_scalar(lambda k: _marker_chi2(rects, rig, k)[0], bounds=(-k1_bound, k1_bound), method="bounded",
                          options={"xatol": 1e-5})
    k1, chi1 = float(opt.x), float(opt.fun)
    if chi1 > chi0:
        k1, chi1 = 0.0, chi0
    dof = max(n - 6 * poses - 1, 1)
    sigma2 = chi1 / dof
    zm = math.sqrt(max(chi0 - chi1, 0.0) / sigma2) if sigma2 > 0 else 0.0
    # what k1_extra does on the layer view: radial displacement at the farthest layer corner
    effect = 0.0
    for r in rects:
        if not r.pose:
            continue
        K = rig.camera_matrix(r.image_shape)
        x0, x1 = rig.x_range
        P = np.array([[x0, 0, 0], [x1, 0, 0], [x1, rig.width, 0], [x0, rig.width, 0]], float)
        rv, tv = (np.asarray(a, float) for a in r.pose)
        pr, _ = cv2.projectPoints(P, rv, tv, K, None)
        a = (pr.reshape(-1, 2) - K[:2, 2]) / np.diag(K)[:2]
        rr = np.sqrt((a ** 2).sum(1))
        s = local_scale(plane_homography(K, rv, tv, 0.0), 0.5 * (x0 + x1), 0.5 * rig.width)
        effect = max(effect, float(abs(k1) * rr.max() ** 3 * K[0, 0] / s))
        break
    bows, sig = [], []
    for r in rects:
        if not r.pose or not r.rim_bow_px:
            continue
        K = rig.camera_matrix(r.image_shape)
        rv, tv = (np.asarray(q, float) for q in r.pose)
        s = local_scale(plane_homography(K, rv, tv, 0.0), 0.5 * sum(rig.x_range), 0.5 * rig.width)
        bows += [b / s for b in r.rim_bow_px]  # mm on the rim plane
        sig += [q / s for q in r.rim_bow_sigma_px]
    bows, sig = np.array(bows), np.array(sig)
    nb = len(bows)
    if nb:
        # signed: a barrel distortion bows every edge negative (towards the centre)
        w = 1.0 / sig ** 2
        rim_bow = float(np.sum(w * bows) / np.sum(w))
        rim_z = float(abs(rim_bow) * math.sqrt(np.sum(w)))
    else:
        rim_z, rim_bow = 0.0, float("nan")
    marker_hit = zm > z_warn and effect > min_effect_mm
    rim_hit = rim_z > z_warn and nb >= 4 and abs(rim_bow) > min_effect_mm
    warning = ""
    if marker_hit or rim_hit:
        what = []
        if marker_hit:
            what.append(f"the marker corners need an extra radial distortion k1 = {k1:+.3f} ({zm:.0f} sigma of "
                        f"the corner noise; up to {effect:.2f} mm on the layer)")
        if rim_hit:
            what.append(f"the straight rim edges are bent by {abs(rim_bow):.2f} mm on average "
                        f"({'barrel' if rim_bow < 0 else 'pincushion'}, {rim_z:.0f} sigma)")
        lens = "the rig's lens distortion is wrong" if rig.has_distortion else "the rig has no lens distortion"
        warning = (f"lens distortion not described by the rig ({lens}): {'; '.join(what)}; calibrate the camera "
                   "with pipelines/calibrate_camera.py PHOTOS/ --board chessboard:COLSxROWS:SQUAREmm --rig RIG.json")
    return LensCheck(k1_extra=k1, marker_z=zm, marker_sigma_px=math.sqrt(sigma2),
                     marker_rms_px=math.sqrt(chi0 / max(n, 1) * 2), marker_rms_px_fitted=math.sqrt(chi1 / max(n, 1) * 2),
                     rim_bow_mm=rim_bow, rim_z=rim_z, rim_edges=nb, effect_mm=effect, warning=warning)
