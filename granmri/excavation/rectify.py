"""Rectification: a layer photo resampled onto the cell frame (mm) at the layer's height.

Markers and the depth of the layer (a decision)
-----------------------------------------------
The markers sit on the cell's rim, at height ``rim_z`` (the top of the walls), while
the exposed layer at height z lies ``rim_z - z`` (up to 40 mm) lower.  A homography fitted
to the rim markers maps the *rim plane*; applied to the layer it would be wrong by the
parallax of that depth (a scale error of depth / camera distance, about 10 % for a 30 mm
deep layer seen from 300 mm, i.e. several mm at the ends of the view).  We do not put
markers on the layer (they would hide material and cannot be fixed to loose grains).
Instead the camera is *calibrated once* (intrinsic matrix, as from a chessboard
calibration; photos are assumed free of lens distortion or undistorted beforehand) and
stored in the rig file with the marker layout.  For each photo the full camera pose is
solved from the rim markers (:func:`cv2.solvePnP`, planar IPPE then Levenberg-Marquardt
refinement), and the homography of the plane Z = z - rim_z is built from that pose
(:func:`plane_homography`): ``H_z = K [r1 r2 (r3 * (z - rim_z) + t)]``.  The layer
height z comes from the layer table.  The same pose tells which part of the layer is
hidden behind a wall (the ray from the camera to a layer point must pass through the
cell opening at the rim); hidden pixels are masked, never classified.  The
rectification error is reported at the markers (residual of the detected corners
mapped onto the rim plane, mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from granmri.excavation.colours import linearize
from granmri.excavation.rig import ExcavationError, Rig

__all__ = ["Rectified", "find_markers", "plane_homography", "rectify"]


@dataclass(frozen=True, eq=False)
class Rectified:
    """A layer photo resampled onto the cell frame.

    Attributes
    ----------
    image : numpy.ndarray, (ny, nx, 3) uint8
        BGR; rows are y (ascending from the wall y = 0), columns x.
    visible : numpy.ndarray, (ny, nx) bool
        Layer pixels the camera sees (not hidden behind a wall, inside the photo).
    x, y : numpy.ndarray
        Pixel centres, mm.
    pixel_size : float
        Pixel size, mm.
    z : float
        Layer height, mm.
    marker_rms_mm, marker_max_mm : float
        RMS and largest residual of the detected marker corners mapped onto the rim
        plane, against their known positions, mm.
    markers_found : tuple of int
    name : str
    pose : tuple
        (rvec, tvec) of the camera, rim-plane frame (x, y, Z = z - rim_z); empty if
        unknown.
    """

    image: np.ndarray
    visible: np.ndarray
    x: np.ndarray
    y: np.ndarray
    pixel_size: float
    z: float
    marker_rms_mm: float
    marker_max_mm: float
    markers_found: tuple[int, ...]
    name: str = "photo"
    pose: tuple[np.ndarray, np.ndarray] | tuple[()] = ()


def _detector(rig: Rig, subpix: bool):
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, rig.dictionary))
    p = cv2.aruco.DetectorParameters()
    if subpix:
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(d, p)


def find_markers(photo, rig: Rig, *, name="photo", max_detect_px=2000) -> dict:
    """Detect the rig's ArUco markers in a photo.

    Large photos are searched at a reduced size (longest side ``max_detect_px``) and the
    corners refined to sub-pixel accuracy on the full-resolution image.

    Returns
    -------
    dict
        {marker id: (4, 2) array of corner pixel positions (col, row)}, rig ids only.
    """
    grey = cv2.cvtColor(photo, cv2.COLOR_BGR2GRAY) if photo.ndim == 3 else photo
    # corners are refined in linear light: in the sRGB-encoded image a blurred edge's
    # midpoint shifts towards the dark side and the black squares look smaller
    lin = (linearize(grey) * 255.0).astype(np.float32)
    h, w = grey.shape
    scale = min(1.0, max_detect_px / max(h, w))
    if scale < 1.0:
        small = cv2.resize(grey, (int(round(w * scale)), int(round(h * scale))), interpolation=cv2.INTER_AREA)
    else:
        small = grey
    corners, ids, _ = _detector(rig, subpix=False).detectMarkers(small)
    known = {int(m[0]) for m in rig.markers}
    out = {}
    if ids is None:
        return out
    for c, i in zip(corners, ids.ravel()):
        if int(i) not in known or int(i) in out:
            continue
        pts = c.reshape(4, 2).astype(np.float64)
        if scale < 1.0:
            pts = (pts + 0.5) / scale - 0.5
        side = np.linalg.norm(pts[1] - pts[0])
        win = int(max(2, min(15, side / 14)))
        ref = pts.astype(np.float32).reshape(-1, 1, 2)
        cv2.cornerSubPix(lin, ref, (win, win), (-1, -1),
                         (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 0.01))
        out[int(i)] = ref.reshape(4, 2).astype(np.float64)
    return out


def plane_homography(K, rvec, tvec, Z):
    """The homography from the plane at height ``Z`` of the rim-plane frame (x, y mm;
    Z = z - rim_z, so Z = 0 is the rim and a layer lies at Z < 0) to photo pixels.

    Parameters
    ----------
    K : numpy.ndarray, (3, 3)
        Camera matrix (:meth:`Rig.camera_matrix`).
    rvec, tvec : numpy.ndarray
        Camera pose (Rodrigues vector and translation, mm), as in :attr:`Rectified.pose`.
    Z : float
        Height of the plane relative to the rim, mm.

    Returns
    -------
    numpy.ndarray, (3, 3)
        ``K [r1 r2 (r3 Z + t)]``: maps (x, y, 1) to homogeneous pixel coordinates.
    """
    R, _ = cv2.Rodrigues(rvec)
    t = tvec.reshape(3)
    return K @ np.column_stack([R[:, 0], R[:, 1], R[:, 2] * Z + t])


def rectify(photo, rig: Rig, z, *, pixel_size=0.1, name="photo", min_markers=3, wall_margin=0.4) -> Rectified:
    """Find the markers, solve the camera pose and resample the layer at height ``z``.

    Parameters
    ----------
    photo : numpy.ndarray
        BGR uint8 photo (:func:`read_photo`).
    rig : Rig
        Marker layout and camera calibration.
    z : float
        Height of the exposed layer above the cell bottom, mm (from the layer table).
    pixel_size : float
        Pixel size of the rectified image, mm.
    name : str
        The photo's name for messages.
    min_markers : int
        Fewest markers needed; at least one on each side of the cell.
    wall_margin : float
        Layer pixels closer than this (mm) to a wall, or whose line of sight passes within
        this distance of a wall's top edge, are masked as not visible.

    Returns
    -------
    Rectified

    Raises
    ------
    ExcavationError
        Too few markers found (the message names the photo and the ids found), or the
        layer lies above the rim.
    """
    if not np.isfinite(z) or z > rig.rim_z:
        raise ExcavationError(f"{name}: layer height z = {z} mm is not below the rim (rim_z = {rig.rim_z} mm)")
    found = find_markers(photo, rig, name=name)
    wanted = sorted(int(m[0]) for m in rig.markers)
    corners = rig.corners()
    ys = {int(m[0]): m[2] for m in rig.markers}
    both_sides = any(ys[i] < 0.5 * rig.width for i in found) and any(ys[i] > 0.5 * rig.width for i in found)
    if len(found) < min_markers or not both_sides:
        raise ExcavationError(
            f"{name}: found markers {sorted(found)} of {wanted}; need at least {min_markers}, "
            "on both sides of the cell (a marker hidden or out of the picture?)")
    ids = sorted(found)
    img_pts = np.concatenate([found[i] for i in ids]).astype(np.float64)
    obj_xy = np.concatenate([corners[i] for i in ids])
    obj = np.column_stack([obj_xy, np.zeros(len(obj_xy))]).astype(np.float64)
    K = rig.camera_matrix(photo.shape)
    ok, rvec, tvec = cv2.solvePnP(obj, img_pts, K, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise ExcavationError(f"{name}: could not solve the camera pose from markers {ids}")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img_pts, K, None, rvec, tvec)
    # residual at the markers on the rim plane (mm)
    H0 = plane_homography(K, rvec, tvec, 0.0)
    back = cv2.perspectiveTransform(img_pts.reshape(-1, 1, 2), np.linalg.inv(H0)).reshape(-1, 2)
    err = np.linalg.norm(back - obj_xy, axis=1)
    R, _ = cv2.Rodrigues(rvec)
    C = -R.T @ tvec.reshape(3)
    if C[2] <= 0:
        raise ExcavationError(f"{name}: the camera pose puts the camera below the rim; markers misidentified?")
    # layer grid
    Zl = float(z) - rig.rim_z
    x0, x1 = rig.x_range
    nx = int(round((x1 - x0) / pixel_size))
    ny = int(round(rig.width / pixel_size))
    xs = x0 + (np.arange(nx) + 0.5) * pixel_size
    yc = (np.arange(ny) + 0.5) * pixel_size
    A = np.array([[pixel_size, 0.0, x0 + 0.5 * pixel_size], [0.0, pixel_size, 0.5 * pixel_size], [0.0, 0.0, 1.0]])
    H = plane_homography(K, rvec, tvec, Zl)
    src, Hs = photo, H.copy()
    # pre-shrink a much finer photo so the resampling does not alias
    px_per_mm = _local_scale(H, 0.5 * (x0 + x1), 0.5 * rig.width)
    while px_per_mm * pixel_size > 2.5:
        src = cv2.pyrDown(src)
        Hs = np.diag([0.5, 0.5, 1.0]) @ Hs
        px_per_mm /= 2
    M = Hs @ A
    img = cv2.warpPerspective(src, M, (nx, ny), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    # visibility: the line of sight must pass through the cell opening at the rim
    s = (0.0 - Zl) / (C[2] - Zl)
    Qy = yc + s * (C[1] - yc)
    vis_y = (Qy > wall_margin) & (Qy < rig.width - wall_margin)
    # and not at the foot of the far wall, whose face blurs into the last pixels
    vis_y &= (yc > wall_margin) & (yc < rig.width - wall_margin)
    # inside the photo
    XX, YY = np.meshgrid(xs, yc)
    P = np.stack([XX.ravel(), YY.ravel(), np.ones(XX.size)])
    q = H @ P
    u, v = q[0] / q[2], q[1] / q[2]
    h, w = photo.shape[:2]
    inside = ((u >= 1) & (u <= w - 2) & (v >= 1) & (v <= h - 2)).reshape(ny, nx)
    visible = inside & vis_y[:, None]
    return Rectified(image=img, visible=visible, x=xs, y=yc, pixel_size=float(pixel_size), z=float(z),
                     marker_rms_mm=float(np.sqrt(np.mean(err ** 2))), marker_max_mm=float(err.max()),
                     markers_found=tuple(ids), name=str(name), pose=(rvec.ravel(), tvec.ravel()))


def _local_scale(H, x, y, d=1.0):
    """Photo pixels per mm of a plane homography near (x, y)."""
    p = np.array([[x, y], [x + d, y], [x, y + d]], dtype=float).reshape(-1, 1, 2)
    q = cv2.perspectiveTransform(p, H).reshape(-1, 2)
    return float(np.sqrt(np.linalg.norm(q[1] - q[0]) * np.linalg.norm(q[2] - q[0])) / d)
