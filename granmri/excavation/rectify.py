"""Rectification: a layer photo resampled onto the cell frame (mm) at the layer's height.

Markers and the depth of the layer (a decision)
-----------------------------------------------
The markers sit on the cell's rim, at height ``rim_z`` (the top of the walls), while
the exposed layer at height z lies ``rim_z - z`` (up to 40 mm) lower.  A homography fitted
to the rim markers maps the *rim plane*; applied to the layer it would be wrong by the
parallax of that depth (a scale error of depth / camera distance, about 10 % for a 30 mm
deep layer seen from 300 mm, i.e. several mm at the ends of the view).  We do not put
markers on the layer (they would hide material and cannot be fixed to loose grains).
Instead the camera is *calibrated once* (intrinsic matrix and lens distortion, from a
chessboard or ChArUco calibration: ``pipelines/calibrate_camera.py``) and stored in the
rig file with the marker layout.  For each photo the full camera pose is
solved from the rim markers (:func:`cv2.solvePnP`, planar IPPE then Levenberg-Marquardt
refinement), and the homography of the plane Z = z - rim_z is built from that pose
(:func:`plane_homography`): ``H_z = K [r1 r2 (r3 * (z - rim_z) + t)]``.  The layer
height z comes from the layer table.  The same pose tells which part of the layer is
hidden behind a wall (the ray from the camera to a layer point must pass through the
cell opening at the rim); hidden pixels are masked, never classified.  The
rectification error is reported at the markers (residual of the detected corners
mapped onto the rim plane, mm).

Lens distortion is handled in every geometric step rather than by undistorting the
photo first (which would resample a 24-megapixel photo once more and blur it): the
markers are detected in the photo as taken, their corners undistorted as points before
the pose and the marker residual, and the resampling map of the layer grid is the
pinhole projection followed by the distortion (:func:`cv2.remap`).  A rig without
distortion takes exactly the pinhole path (:func:`cv2.warpPerspective`).

The rim's inner edges (the tops of the walls' inner faces, y = 0 and y = W on the rim
plane) are straight; their bow in the undistorted photo is measured for the lens check
of :func:`granmri.excavation.calibration.lens_check` (:attr:`Rectified.rim_bow_px`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from granmri.excavation.colours import linearize
from granmri.excavation.rig import ExcavationError, Rig

__all__ = ["Rectified", "find_markers", "plane_homography", "rectify", "undistort_px", "distort_px", "rim_bows", "local_scale"]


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
    corners_px, corners_mm : numpy.ndarray, (n, 2)
        The detected marker corners in the photo as taken (px, distorted) and their
        known rim-plane positions (mm).
    image_shape : tuple of int
        (rows, cols) of the photo.
    rim_bow_px, rim_bow_sigma_px : tuple of float
        Per rim edge seen (y = 0, y = W): bow of the edge in the undistorted photo
        (sagitta of a parabola fitted across the edge's length, px; a straight edge has
        none) and its standard error.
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
    corners_px: np.ndarray | None = None
    corners_mm: np.ndarray | None = None
    image_shape: tuple[int, int] = (0, 0)
    rim_bow_px: tuple[float, ...] = ()
    rim_bow_sigma_px: tuple[float, ...] = ()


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
    dist = rig.distortion_coeffs()  # normalized coordinates: not scaled with the photo
    ok, rvec, tvec = cv2.solvePnP(obj, img_pts, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise ExcavationError(f"{name}: could not solve the camera pose from markers {ids}")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img_pts, K, dist, rvec, tvec)
    # residual at the markers on the rim plane (mm)
    H0 = plane_homography(K, rvec, tvec, 0.0)
    ideal = img_pts if dist is None else undistort_px(img_pts, K, dist)
    back = cv2.perspectiveTransform(ideal.reshape(-1, 1, 2), np.linalg.inv(H0)).reshape(-1, 2)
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
    px_per_mm = local_scale(H, 0.5 * (x0 + x1), 0.5 * rig.width)
    while px_per_mm * pixel_size > 2.5:
        src = cv2.pyrDown(src)
        Hs = np.diag([0.5, 0.5, 1.0]) @ Hs
        px_per_mm /= 2
    if dist is None:
        M = Hs @ A
        img = cv2.warpPerspective(src, M, (nx, ny), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    else:
        # pinhole projection of the grid, then the lens; pyrDown's pixel i sits at 2 i
        ud, vd = distort_px(H, dist, K, *np.meshgrid(xs, yc))
        f = float(np.linalg.norm(Hs[0]) / np.linalg.norm(H[0]))  # 0.5 per pyrDown (not the size ratio)
        img = cv2.remap(src, (ud * f).astype(np.float32), (vd * f).astype(np.float32), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    # visibility: the line of sight must pass through the cell opening at the rim
    s = (0.0 - Zl) / (C[2] - Zl)
    Qy = yc + s * (C[1] - yc)
    vis_y = (Qy > wall_margin) & (Qy < rig.width - wall_margin)
    # and not at the foot of the far wall, whose face blurs into the last pixels
    vis_y &= (yc > wall_margin) & (yc < rig.width - wall_margin)
    # inside the photo
    XX, YY = np.meshgrid(xs, yc)
    if dist is None:
        P = np.stack([XX.ravel(), YY.ravel(), np.ones(XX.size)])
        q = H @ P
        u, v = q[0] / q[2], q[1] / q[2]
    else:
        u, v = ud.ravel(), vd.ravel()
    h, w = photo.shape[:2]
    inside = ((u >= 1) & (u <= w - 2) & (v >= 1) & (v <= h - 2)).reshape(ny, nx)
    visible = inside & vis_y[:, None]
    bows = rim_bows(photo, rig, K, dist, rvec, tvec)
    return Rectified(image=img, visible=visible, x=xs, y=yc, pixel_size=float(pixel_size), z=float(z),
                     marker_rms_mm=float(np.sqrt(np.mean(err ** 2))), marker_max_mm=float(err.max()),
                     markers_found=tuple(ids), name=str(name), pose=(rvec.ravel(), tvec.ravel()),
                     corners_px=img_pts.copy(), corners_mm=obj_xy.copy(), image_shape=tuple(photo.shape[:2]),
                     rim_bow_px=tuple(b[0] for b in bows), rim_bow_sigma_px=tuple(b[1] for b in bows))


def local_scale(H, x, y, d=1.0):
    """Photo pixels per mm of a plane homography near (x, y)."""
    p = np.array([[x, y], [x + d, y], [x, y + d]], dtype=float).reshape(-1, 1, 2)
    q = cv2.perspectiveTransform(p, H).reshape(-1, 2)
    return float(np.sqrt(np.linalg.norm(q[1] - q[0]) * np.linalg.norm(q[2] - q[0])) / d)


_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def undistort_px(pts, K, dist):
    """Photo pixels (as taken, (n, 2)) to the pixels of a distortion-free pinhole with the
    same matrix ``K`` (iterated to 1e-12, so a wide lens converges)."""
    pts = np.asarray(pts, np.float64).reshape(-1, 1, 2)
    out = cv2.undistortPoints(pts, K, np.asarray(dist, float), None, None, K, _UNDISTORT_CRITERIA)
    return out.reshape(-1, 2)


def distort_px(H, dist, K, X, Y):
    """Photo pixels (as taken, with the lens) of rim-frame points (X, Y) on the plane of
    the homography ``H`` (:func:`plane_homography`, built with ``K``).

    Returns
    -------
    (u, v) : numpy.ndarray
        Arrays of the shape of ``X``, px.
    """
    k1, k2, p1, p2, k3 = (float(c) for c in dist)
    q0 = H[0, 0] * X + H[0, 1] * Y + H[0, 2]
    q1 = H[1, 0] * X + H[1, 1] * Y + H[1, 2]
    q2 = H[2, 0] * X + H[2, 1] * Y + H[2, 2]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    a = (q0 / q2 - cx) / fx
    b = (q1 / q2 - cy) / fy
    r2 = a * a + b * b
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    ad = a * rad + 2 * p1 * a * b + p2 * (r2 + 2 * a * a)
    bd = b * rad + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b
    return fx * ad + cx, fy * bd + cy


def rim_bows(photo, rig: Rig, K, dist, rvec, tvec, *, n=48, half_mm=2.0):
    """Bow of the rim's inner edges (y = 0 and y = W at the rim, straight lines) in the
    undistorted photo.

    Along each edge ``n`` profiles across it (+-``half_mm``) are read from the photo
    (grey, bilinear), the edge is put at the steepest step of each (sub-pixel), the
    points are undistorted with the rig's lens and a parabola is fitted to their offset
    from the chord (outliers beyond 4 robust sigma dropped).  Through a lens described
    correctly the edge is straight: the bow is noise.

    Returns
    -------
    list of (bow_px, sigma_px)
        One per edge with at least 24 usable profiles; the sagitta of the fitted
        parabola over the edge's measured length and its standard error, px; negative
        when the edge bows towards the principal point (barrel distortion).
    """
    R, _ = cv2.Rodrigues(rvec)
    x0, x1 = rig.x_range
    h, w = photo.shape[:2]
    H0 = plane_homography(K, rvec, tvec, 0.0)
    scale = local_scale(H0, 0.5 * (x0 + x1), 0.5 * rig.width)
    ns = max(24, int(2 * half_mm * scale * 2))
    s = np.linspace(-half_mm, half_mm, ns)
    xk = np.linspace(x0 + 3.0, x1 - 3.0, n)
    out = []
    for ye, sign in ((0.0, -1.0), (rig.width, 1.0)):
        X = np.repeat(xk[:, None], ns, axis=1)
        Y = ye + sign * np.repeat(s[None, :], n, axis=0)  # s > 0 towards the rim
        if dist is None:
            q = H0 @ np.stack([X.ravel(), Y.ravel(), np.ones(X.size)])
            u, v = (q[0] / q[2]).reshape(X.shape), (q[1] / q[2]).reshape(X.shape)
        else:
            u, v = distort_px(H0, dist, K, X, Y)
        ok = (u.min(1) > 2) & (u.max(1) < w - 3) & (v.min(1) > 2) & (v.max(1) < h - 3)
        if ok.sum() < 12:
            continue
        prof = cv2.remap(photo, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR)
        g = prof.astype(np.float32).mean(axis=2) if prof.ndim == 3 else prof.astype(np.float32)
        g = linearize(np.clip(g, 0, 255).astype(np.uint8)).astype(float)
        dg = np.abs(np.diff(g, axis=1))  # the rim (grey) against a dark wall face or the grains
        # the rim edge is the step nearest the rim side (s grows towards the rim): a deep
        # layer also shows the foot of the wall face, a parallel edge further in
        k = np.empty(n, int)
        for j in range(n):
            row = dg[j]
            big = np.flatnonzero(row >= 0.5 * row.max())
            kj = int(big[-1])
            while kj > 0 and row[kj - 1] > row[kj]:
                kj -= 1
            k[j] = kj
        inner = (k > 0) & (k < ns - 2)
        kk = np.clip(k, 1, ns - 3)
        ym, y0, yp = (dg[np.arange(n), kk - 1], dg[np.arange(n), kk], dg[np.arange(n), kk + 1])
        den = ym - 2 * y0 + yp
        frac = np.where(np.abs(den) > 1e-12, 0.5 * (ym - yp) / np.where(den == 0, 1, den), 0.0)
        sk = s[0] + (kk + 0.5 + np.clip(frac, -0.5, 0.5)) * (s[1] - s[0])
        strong = y0 > 0.05  # a step of at least 5 % of full scale in linear light
        use = ok & inner & strong
        if use.sum() < 24:
            continue
        P = np.column_stack([xk[use], ye + sign * sk[use]])
        if dist is None:
            q = H0 @ np.column_stack([P, np.ones(len(P))]).T
            pts = np.column_stack([q[0] / q[2], q[1] / q[2]])
        else:
            uu, vv = distort_px(H0, dist, K, P[:, 0], P[:, 1])
            pts = undistort_px(np.column_stack([uu, vv]), K, dist)
        out_e = _bow(pts, K[:2, 2])
        if out_e is not None:
            out.append(out_e)
    return out


def _bow(pts, centre, floor_px=0.03):
    """Sagitta (px) of a parabola fitted to points along a line, and its standard error
    (the point scatter floored at ``floor_px``).  Signed with the offset measured away
    from ``centre`` (the principal point): a barrel distortion (k1 < 0) bows every
    straight line negative, a pincushion positive."""
    c = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    nrm = vt[1] if np.dot(vt[1], c - np.asarray(centre, float)) >= 0 else -vt[1]
    t = (pts - c) @ vt[0]
    d = (pts - c) @ nrm
    keep = np.ones(len(t), bool)
    for _ in range(3):
        A = np.column_stack([np.ones(keep.sum()), t[keep], t[keep] ** 2])
        coef, *_ = np.linalg.lstsq(A, d[keep], rcond=None)
        res = d - (coef[0] + coef[1] * t + coef[2] * t ** 2)
        mad = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep])))
        new = np.abs(res) <= max(4 * mad, 1e-6)
        if new.sum() < 24 or (new == keep).all():
            break
        keep = new
    A = np.column_stack([np.ones(keep.sum()), t[keep], t[keep] ** 2])
    coef, *_ = np.linalg.lstsq(A, d[keep], rcond=None)
    res = d[keep] - A @ coef
    dof = max(keep.sum() - 3, 1)
    s2 = max(float(res @ res) / dof, floor_px ** 2)
    cov = s2 * np.linalg.inv(A.T @ A)
    half = 0.5 * (t[keep].max() - t[keep].min())
    return float(coef[2] * half ** 2), float(np.sqrt(cov[2, 2]) * half ** 2)
