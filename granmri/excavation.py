"""Excavation photography: layer photos -> boundary curves x_b(y) -> D(y) -> D(y, z).

The cell is filled with colour-marked material: two colours per material, laid in
stripes across the cell so that the colour changes along x at ``x0`` (the *upstream*
colour, side 0, for x < x0; the *downstream* colour, side 1, beyond).  After a shear of
``S`` mm the colour boundary at height z lies at ``x_b(y) = x0 + S * D(y, z)``.  The
material is vacuumed away layer by layer and each exposed layer is photographed from
above.  This module turns each photo into x_b(y) and D(y), and stitches the layers into
a field D(y, z) (:mod:`granmri.fields`).

Steps (each a public function):

* :func:`read_layers` -- the layer table (photo file, height ``z_mm``, shear ``S_mm``),
  checked: missing photos, heights repeated or out of order are errors naming the line.
* :func:`read_photo` -- a colour photo (EXIF orientation applied; grey-scale photos are
  refused, since the colour classes need colour).
* :func:`rectify` -- find the ArUco markers, estimate the camera pose, and resample the
  photo onto a grid in cell coordinates (mm) at the *layer's* height.
* :func:`learn_palette` / :func:`classify` -- label each pixel by colour class.
* :func:`layer_profile` -- x_b(y) per image row at sub-grain accuracy, D(y) and its
  uncertainty; :func:`bin_profile` and :func:`layer_zones` (erf fits of the zone centre).
* :func:`stitch` -- D(y, z) on a grid, interpolated between layers only.
* :func:`analyze` -- all of it for a folder of photos.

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
refinement), and the homography of the plane Z = z - rim_z is built from that pose:
``H_z = K [r1 r2 (r3 * (z - rim_z) + t)]``.  The layer height z comes from the layer
table.  The same pose tells which part of the layer is hidden behind a wall (the ray
from the camera to a layer point must pass through the cell opening at the rim); hidden
pixels are masked, never classified.  The rectification error is reported at the
markers (residual of the detected corners mapped onto the rim plane, mm).

Colour classes
--------------
Pixels are classified in rg-chromaticity (r, g) = (R, G) / (R + G + B), which does not
change under a multiplicative lighting gradient or vignetting.  Dark blue, white/grey
and brown are far apart in chromaticity; white and grey (both downstream colours, of
the two materials) coincide, which is harmless because they are on the same side of the
boundary.  The palette is learned from the photos (k-means, close clusters merged), and
each class's side is decided from where its pixels lie: upstream classes lie at smaller
x than the row's average.  A user palette (:meth:`Palette.from_colors`) may be given.

Per row (an image row of the rectified layer at height y), the boundary is first
located coarsely by the best single split of the row into upstream | downstream
pixels, then refined by integrating the upstream *area fraction* over a window around
it: ``x_b = x_left + res * sum(f)``, exact for a sharp boundary and unbiased for a
boundary smeared symmetrically over a grain or two.  The fraction f of a pixel shared by
grains of both colours comes from a two-colour mixture model in linear light (the photo
is decoded from sRGB): the pixel is A * c_up + B * c_down with the two end-member colours
averaged next to the boundary in its row band, and f = A / (A + B), which neither a
lighting gradient nor grain shading changes.  A threshold on colour would count mixed
pixels as the brighter colour (a 20 % white pixel already looks white in
chromaticity) and bias x_b by a few tenths of a mm.  Where the boundary runs obliquely
the window widens with the local slope; rows hidden behind a wall, of unknown colour, or
whose boundary left the view are flagged, not guessed.  D(y) is not
assumed to be one step: a closed cell's layer below the band's apex shows D = 1 in the
middle falling to 0 at both walls, and each row is read on its own.  Zone centres
(:func:`layer_zones`) fit one erf step where the profile has one step, and fit the
halves y < W/2 and y > W/2 separately where it has two (a hump or a trough).
"""

from __future__ import annotations

import json
import math
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from granmri.fields import make_field
from granmri.profiles import fit_erf
from granmri.report import read_document, write_text

__all__ = [
    "ExcavationError",
    "Rig",
    "Rectified",
    "Palette",
    "Classification",
    "ExcavationResult",
    "load_rig",
    "save_rig",
    "read_layers",
    "read_photo",
    "find_markers",
    "rectify",
    "linearize",
    "chromaticity",
    "learn_palette",
    "classify",
    "layer_profile",
    "bin_profile",
    "layer_zones",
    "estimate_x0",
    "estimate_shear",
    "stitch",
    "analyze",
]

SIDE_UP, SIDE_DOWN, SIDE_NONE = 0, 1, -1


class ExcavationError(ValueError):
    """Bad excavation input (photo, layer table, rig); the message names the file."""


# --------------------------------------------------------------------------- rig


@dataclass(frozen=True)
class Rig:
    """The marker layout on the cell rim and the calibrated camera.

    Attributes
    ----------
    width : float
        Inner cell width W, mm (y runs 0..W between the walls' inner faces).
    rim_z : float
        Height of the rim (the plane of the markers) above the cell bottom, mm.
    markers : tuple of (int, float, float)
        ArUco id and centre (x, y) on the rim plane, mm.  Markers are printed so that
        they read correctly from above: the marker image's columns run along +x and its
        rows along -y.
    marker_size : float
        Side of a marker's outer black square, mm.
    camera : tuple of float
        Intrinsic matrix entries (fx, fy, cx, cy), px, for photos of ``image_size``.
    image_size : tuple of int
        (width, height) in px of the photos the calibration refers to; photos of a
        uniformly scaled size use a scaled matrix.
    x_range : tuple of float
        Part of the cell (x, mm) that :func:`rectify` resamples.
    dictionary : str
        Name of the ArUco dictionary (an attribute of ``cv2.aruco``).
    """

    width: float
    rim_z: float
    markers: tuple
    marker_size: float
    camera: tuple
    image_size: tuple
    x_range: tuple = (0.0, 120.0)
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self):
        if not (self.width > 0 and math.isfinite(self.width)):
            raise ExcavationError(f"rig: 'width' must be a positive number of mm, got {self.width}")
        if len(self.markers) < 3:
            raise ExcavationError("rig: 'markers' needs at least 3 markers")
        if len(self.camera) != 4 or not all(c > 0 for c in self.camera[:2]):
            raise ExcavationError("rig: 'camera' must be [fx, fy, cx, cy] with positive focal lengths")
        if self.x_range[1] <= self.x_range[0]:
            raise ExcavationError(f"rig: 'x_range' must be increasing, got {list(self.x_range)}")
        if not hasattr(cv2.aruco, self.dictionary):
            raise ExcavationError(f"rig: unknown ArUco dictionary {self.dictionary!r}")

    def corners(self) -> dict:
        """Marker corners on the rim plane: {id: (4, 2) array of (x, y) mm} in ArUco order
        (top-left, top-right, bottom-right, bottom-left of the marker image)."""
        h = self.marker_size / 2
        out = {}
        for mid, xc, yc in self.markers:
            out[int(mid)] = np.array([[xc - h, yc + h], [xc + h, yc + h],
                                      [xc + h, yc - h], [xc - h, yc - h]], dtype=float)
        return out

    def camera_matrix(self, shape=None) -> np.ndarray:
        """The 3x3 intrinsic matrix, scaled to a photo of array ``shape`` (rows, cols).

        Raises
        ------
        ExcavationError
            If the photo's size is not a uniform scale of the calibrated size.
        """
        fx, fy, cx, cy = self.camera
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        if shape is None:
            return K
        h, w = shape[:2]
        W0, H0 = self.image_size
        sx, sy = w / W0, h / H0
        if abs(sx - sy) > 0.01 * max(sx, sy):
            raise ExcavationError(
                f"photo is {w}x{h} px but the camera was calibrated for {W0}x{H0} px "
                "(not a uniform scale; a photo rotated without an EXIF tag?)")
        s = 0.5 * (sx + sy)
        # pixel centres at integers: u' + 0.5 = s (u + 0.5)
        return np.array([[fx * s, 0.0, (cx + 0.5) * s - 0.5],
                         [0.0, fy * s, (cy + 0.5) * s - 0.5], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        return {"width": self.width, "rim_z": self.rim_z,
                "markers": [[int(m), float(x), float(y)] for m, x, y in self.markers],
                "marker_size": self.marker_size, "camera": list(self.camera),
                "image_size": list(self.image_size), "x_range": list(self.x_range),
                "dictionary": self.dictionary}

    @classmethod
    def from_dict(cls, d, *, source="rig"):
        need = ("width", "rim_z", "markers", "marker_size", "camera", "image_size")
        for k in need:
            if k not in d:
                raise ExcavationError(f"{source}: missing key {k!r}")
        try:
            return cls(width=float(d["width"]), rim_z=float(d["rim_z"]),
                       markers=tuple((int(m[0]), float(m[1]), float(m[2])) for m in d["markers"]),
                       marker_size=float(d["marker_size"]),
                       camera=tuple(float(c) for c in d["camera"]),
                       image_size=tuple(int(c) for c in d["image_size"]),
                       x_range=tuple(float(c) for c in d.get("x_range", (0.0, 120.0))),
                       dictionary=str(d.get("dictionary", "DICT_4X4_50")))
        except (TypeError, ValueError, IndexError) as exc:
            raise ExcavationError(f"{source}: {exc}") from None


def load_rig(path) -> Rig:
    """Read a rig (marker layout + camera calibration) from a JSON file."""
    d = read_document(path, "json", ExcavationError, "no such rig file (marker layout and camera calibration)")
    return Rig.from_dict(d, source=str(path))


def save_rig(rig: Rig, path):
    """Write a rig as JSON (atomically)."""
    return write_text(path, json.dumps(rig.to_dict(), indent=1))


# ----------------------------------------------------------------------- inputs


def read_layers(layers_csv, photo_dir=None) -> pd.DataFrame:
    """Read and check the layer table.

    Parameters
    ----------
    layers_csv : str or Path
        CSV with columns ``photo`` (file name, relative to ``photo_dir``), ``z_mm``
        (layer height above the cell bottom, mm) and optionally ``S_mm`` (total shear,
        mm; empty means: estimate it from the part that moved fully).
    photo_dir : str or Path, optional
        Folder of the photos (default: the CSV's folder).

    Returns
    -------
    pandas.DataFrame
        Columns ``photo``, ``z_mm``, ``S_mm``, ``path``, ``line`` in file order.

    Raises
    ------
    FileNotFoundError
        The table or a listed photo is missing (the message names the line).
    ExcavationError
        A column is missing, a height is not a number, repeated, or out of order (the
        heights must strictly decrease, the excavation order, or strictly increase).
    """
    p = Path(layers_csv)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such layer table")
    photo_dir = Path(photo_dir) if photo_dir is not None else p.parent
    try:
        df = pd.read_csv(p, dtype={"photo": str})
    except Exception as exc:  # pandas raises many kinds
        raise ExcavationError(f"{p}: not a CSV table ({exc})") from None
    for col in ("photo", "z_mm"):
        if col not in df.columns:
            raise ExcavationError(f"{p}: missing column {col!r} (need photo, z_mm[, S_mm])")
    if len(df) < 1:
        raise ExcavationError(f"{p}: no layers")
    z = pd.to_numeric(df["z_mm"], errors="coerce").to_numpy(float)
    S = (pd.to_numeric(df["S_mm"], errors="coerce").to_numpy(float) if "S_mm" in df.columns
         else np.full(len(df), np.nan))
    lines = np.arange(len(df)) + 2
    for i in range(len(df)):
        if not np.isfinite(z[i]):
            raise ExcavationError(f"{p} line {lines[i]}: z_mm = {df['z_mm'].iloc[i]!r} is not a number")
        if np.isfinite(S[i]) and S[i] <= 0:
            raise ExcavationError(f"{p} line {lines[i]}: S_mm = {S[i]} must be > 0")
    seen = {}
    for i in range(len(df)):
        if z[i] in seen:
            raise ExcavationError(f"{p} line {lines[i]}: z_mm = {z[i]:g} repeats line {seen[z[i]]}")
        seen[z[i]] = lines[i]
    if len(df) > 2:
        sign = np.sign(z[1] - z[0])
        for i in range(2, len(df)):
            if np.sign(z[i] - z[i - 1]) != sign:
                order = "decrease" if sign < 0 else "increase"
                raise ExcavationError(
                    f"{p} line {lines[i]}: z_mm = {z[i]:g} is out of order (after {z[i - 1]:g}; "
                    f"the heights must strictly {order} down the table)")
    paths = []
    for i, name in enumerate(df["photo"].astype(str)):
        q = photo_dir / name
        if not q.is_file():
            raise FileNotFoundError(f"{p} line {lines[i]}: photo {q} is listed but missing")
        paths.append(q)
    return pd.DataFrame({"photo": df["photo"].astype(str).to_numpy(), "z_mm": z, "S_mm": S,
                         "path": paths, "line": lines})


def read_photo(path) -> np.ndarray:
    """Read a colour photo as a BGR uint8 array, with its EXIF orientation applied.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ExcavationError
        If it is not an image or it is grey-scale (all channels equal).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such photo")
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)  # applies the EXIF orientation
    if img is None:
        raise ExcavationError(f"{p}: not a readable image")
    check_colour(img, name=str(p))
    return img


def check_colour(img, *, name="photo"):
    """Raise :class:`ExcavationError` if ``img`` is grey-scale (2-D or R = G = B)."""
    if img.ndim != 3 or img.shape[2] < 3:
        raise ExcavationError(f"{name}: grey-scale photo; the colour classes need a colour photo")
    sub = img[::7, ::7, :3].astype(np.int16)
    spread = np.abs(sub[..., 0] - sub[..., 1]) + np.abs(sub[..., 1] - sub[..., 2])
    if np.percentile(spread, 99) <= 6:
        raise ExcavationError(f"{name}: grey-scale photo (R = G = B); the colour classes need a colour photo")


# ----------------------------------------------------------------- rectification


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
    res : float
        Pixel size, mm.
    z : float
        Layer height, mm.
    marker_rms_mm, marker_max_mm : float
        RMS and largest residual of the detected marker corners mapped onto the rim
        plane, against their known positions, mm.
    markers_found : tuple of int
    name : str
    pose : tuple
        (rvec, tvec) of the camera, rim-plane frame (x, y, Z = z - rim_z).
    """

    image: np.ndarray
    visible: np.ndarray
    x: np.ndarray
    y: np.ndarray
    res: float
    z: float
    marker_rms_mm: float
    marker_max_mm: float
    markers_found: tuple
    name: str = "photo"
    pose: tuple = ()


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


def _plane_homography(K, rvec, tvec, Z):
    R, _ = cv2.Rodrigues(rvec)
    t = tvec.reshape(3)
    return K @ np.column_stack([R[:, 0], R[:, 1], R[:, 2] * Z + t])


def rectify(photo, rig: Rig, z, *, res=0.1, name="photo", min_markers=3, wall_margin=0.4) -> Rectified:
    """Find the markers, solve the camera pose and resample the layer at height ``z``.

    Parameters
    ----------
    photo : numpy.ndarray
        BGR uint8 photo (:func:`read_photo`).
    rig : Rig
        Marker layout and camera calibration.
    z : float
        Height of the exposed layer above the cell bottom, mm (from the layer table).
    res : float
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
    H0 = _plane_homography(K, rvec, tvec, 0.0)
    back = cv2.perspectiveTransform(img_pts.reshape(-1, 1, 2), np.linalg.inv(H0)).reshape(-1, 2)
    err = np.linalg.norm(back - obj_xy, axis=1)
    R, _ = cv2.Rodrigues(rvec)
    C = -R.T @ tvec.reshape(3)
    if C[2] <= 0:
        raise ExcavationError(f"{name}: the camera pose puts the camera below the rim; markers misidentified?")
    # layer grid
    Zl = float(z) - rig.rim_z
    x0, x1 = rig.x_range
    nx = int(round((x1 - x0) / res))
    ny = int(round(rig.width / res))
    xs = x0 + (np.arange(nx) + 0.5) * res
    yc = (np.arange(ny) + 0.5) * res
    A = np.array([[res, 0.0, x0 + 0.5 * res], [0.0, res, 0.5 * res], [0.0, 0.0, 1.0]])
    H = _plane_homography(K, rvec, tvec, Zl)
    src, Hs = photo, H.copy()
    # pre-shrink a much finer photo so the resampling does not alias
    px_per_mm = _local_scale(H, 0.5 * (x0 + x1), 0.5 * rig.width)
    while px_per_mm * res > 2.5:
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
    return Rectified(image=img, visible=visible, x=xs, y=yc, res=float(res), z=float(z),
                     marker_rms_mm=float(np.sqrt(np.mean(err ** 2))), marker_max_mm=float(err.max()),
                     markers_found=tuple(ids), name=str(name), pose=(rvec.ravel(), tvec.ravel()))


def _local_scale(H, x, y, d=1.0):
    """Photo pixels per mm of a plane homography near (x, y)."""
    p = np.array([[x, y], [x + d, y], [x, y + d]], dtype=float).reshape(-1, 1, 2)
    q = cv2.perspectiveTransform(p, H).reshape(-1, 2)
    return float(np.sqrt(np.linalg.norm(q[1] - q[0]) * np.linalg.norm(q[2] - q[0])) / d)


# ------------------------------------------------------------------- colours


def _srgb_table():
    c = np.arange(256) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


_SRGB_TO_LINEAR = _srgb_table()  # constant lookup table


def linearize(image):
    """sRGB-encoded uint8 BGR -> linear-light float32 in 0..1 (the camera's tone curve is
    taken to be sRGB); colours of grains that share a pixel mix linearly here."""
    return _SRGB_TO_LINEAR[image]


def chromaticity(image, *, blur=3):
    """rg-chromaticity of a BGR photo in linear light: (r, g) = (R, G) / (R + G + B).

    Parameters
    ----------
    image : numpy.ndarray, (..., 3) uint8 BGR (sRGB) or float32 linear BGR
    blur : int
        Side of a box filter applied first (px; 0 or 1 for none), reduces sensor noise.

    Returns
    -------
    feat : numpy.ndarray, (..., 2) float32
    total : numpy.ndarray, (...) float32
        R + G + B in linear light (0..3).
    """
    f = linearize(image) if image.dtype == np.uint8 else image.astype(np.float32)
    if blur and blur > 1 and f.ndim == 3:
        f = cv2.blur(f, (blur, blur))
    total = f.sum(axis=-1)
    inv = 1.0 / np.maximum(total, 1e-4)
    feat = np.stack([f[..., 2] * inv, f[..., 1] * inv], axis=-1)
    return feat, total


@dataclass(frozen=True, eq=False)
class Palette:
    """Colour classes in rg-chromaticity.

    Attributes
    ----------
    centers : numpy.ndarray, (k, 2)
        Class centres (r, g).
    side : tuple of int
        Per class: 0 = upstream colour (x < boundary), 1 = downstream colour.
    names : tuple of str
    max_dist : float
        Pixels farther than this from every centre are unclassified.
    min_total : float
        Pixels darker than this (linear R + G + B, 0..3) are unclassified (shadows).
    """

    centers: np.ndarray
    side: tuple
    names: tuple
    max_dist: float = 0.09
    min_total: float = 0.02

    @classmethod
    def from_colors(cls, colors, **kw):
        """A palette from user swatches: {colour (matplotlib name or RGB 0..1): side}."""
        from matplotlib.colors import to_rgb

        centers, side, names = [], [], []
        for c, s in colors.items():
            rgb = np.asarray(to_rgb(c), float)
            tot = max(rgb.sum(), 1e-6)
            centers.append([rgb[0] / tot, rgb[1] / tot])
            side.append(int(s))
            names.append(str(c))
        return cls(centers=np.asarray(centers), side=tuple(side), names=tuple(names), **kw)

    def to_dict(self):
        return {"centers_rg": np.round(self.centers, 4).tolist(), "side": list(self.side),
                "names": list(self.names), "max_dist": self.max_dist}


@dataclass(frozen=True, eq=False)
class Classification:
    """Result of :func:`classify`: ``labels`` (class index, -1 unclassified),
    ``side`` (0 upstream, 1 downstream, -1 unknown) per pixel, the palette, the
    unclassified fraction of the visible pixels, the visibility mask, optionally ``up``,
    the fraction of each pixel's area covered by upstream colour (0..1, NaN if
    unusable), and ``linear``, the layer in linear light (NaN where unusable) from which
    :func:`layer_profile` computes those fractions locally."""

    labels: np.ndarray
    side: np.ndarray
    palette: Palette
    unknown_fraction: float
    visible: np.ndarray | None = None
    up: np.ndarray | None = None
    linear: np.ndarray | None = None
    band_mm: float = 0.5


def _samples(rect: Rectified, n, rng, min_total):
    feat, tot = chromaticity(rect.image)
    ok = rect.visible & (tot > min_total)
    idx = np.flatnonzero(ok.ravel())
    if idx.size == 0:
        return np.empty((0, 2), np.float32), np.empty(0), np.empty(0, int)
    pick = rng.choice(idx, size=min(n, idx.size), replace=False)
    rows, cols = np.unravel_index(pick, ok.shape)
    return feat.reshape(-1, 2)[pick], rect.x[cols], rows


def learn_palette(rectified, *, k=6, merge=0.05, samples=20000, min_share=0.003, seed=0) -> Palette:
    """Learn the colour classes from rectified layers (k-means in rg-chromaticity).

    Equal numbers of pixels are sampled from every layer, so a colour that appears in
    one layer only still gets a class.  Centres closer than ``merge`` are merged and
    classes with less than ``min_share`` of the pixels dropped.  A class is upstream
    (side 0) if its pixels lie, on average, left (smaller x) of all the layer's pixels
    in the same rows.

    Parameters
    ----------
    rectified : sequence of Rectified
    k : int
        Initial number of clusters.
    merge : float
        Chromaticity distance below which clusters are merged.
    samples : int
        Pixels sampled per layer.
    seed : int

    Returns
    -------
    Palette
    """
    rng = np.random.default_rng(seed)
    feats, xs, rows, layer = [], [], [], []
    min_total = Palette.min_total
    for li, r in enumerate(rectified):
        f, x, rw = _samples(r, samples, rng, min_total)
        feats.append(f)
        xs.append(x)
        rows.append(rw)
        layer.append(np.full(len(x), li))
    F = np.concatenate(feats).astype(np.float32)
    if len(F) < 100:
        raise ExcavationError("too few visible layer pixels to learn the colour classes")
    X = np.concatenate(xs)
    L = np.concatenate(layer)
    Rw = np.concatenate(rows)
    kk = min(k, len(F))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    cv2.setRNGSeed(int(seed))
    _, lab, cen = cv2.kmeans(F, kk, None, crit, 3, cv2.KMEANS_PP_CENTERS)
    lab = lab.ravel()
    # merge close centres (single linkage)
    groups = list(range(kk))
    for a in range(kk):
        for b in range(a + 1, kk):
            if np.linalg.norm(cen[a] - cen[b]) < merge:
                ga, gb = groups[a], groups[b]
                groups = [ga if g == gb else g for g in groups]
    uniq = sorted(set(groups))
    gl = np.array([uniq.index(groups[i]) for i in range(kk)])[lab]
    centers, keep = [], []
    for g in range(len(uniq)):
        m = gl == g
        if m.mean() < min_share:
            continue
        centers.append(np.median(F[m], axis=0))
        keep.append(g)
    centers = np.asarray(centers)
    pop = np.array([np.mean(gl == g) for g in keep])
    # drop clusters of mixed pixels: centres on the segment between two more populous ones
    drop = set()
    for c in range(len(centers)):
        for a in range(len(centers)):
            for b in range(a + 1, len(centers)):
                if c in (a, b) or pop[a] < pop[c] or pop[b] < pop[c]:
                    continue
                ab = centers[b] - centers[a]
                tt = float(np.dot(centers[c] - centers[a], ab) / max(np.dot(ab, ab), 1e-12))
                dist = np.linalg.norm(centers[a] + tt * ab - centers[c])
                if 0.1 < tt < 0.9 and dist < 0.35 * np.linalg.norm(ab) and dist < merge:
                    drop.add(c)
    sel = [i for i in range(len(centers)) if i not in drop]
    centers = centers[sel]
    keep = [keep[i] for i in sel]
    # side from position: compare with the mean x of all samples in the same layer and row band
    key = L * 100000 + Rw // max(1, int(round(2.0 / max(rectified[0].res, 1e-6))))
    _, inv = np.unique(key, return_inverse=True)
    sums = np.bincount(inv, weights=X)
    cnts = np.bincount(inv)
    rel = X - sums[inv] / cnts[inv]
    side = []
    for g in keep:
        m = gl == g
        side.append(SIDE_UP if np.mean(rel[m]) < 0 else SIDE_DOWN)
    names = tuple(f"class{i}(r={c[0]:.2f},g={c[1]:.2f})" for i, c in enumerate(centers))
    return Palette(centers=centers, side=tuple(side), names=names)


def classify(rectified: Rectified, palette: Palette | None = None, *, max_unknown=0.1,
             band_mm=0.5) -> Classification:
    """Label each pixel of a rectified layer by colour class.

    Parameters
    ----------
    rectified : Rectified
    palette : Palette, optional
        Learned from this layer alone if omitted (better: :func:`learn_palette` over all
        layers).
    max_unknown : float
        Largest tolerated fraction of visible pixels that match no class.
    band_mm : float
        Height of the row bands in which :func:`layer_profile` averages the upstream and
        downstream colours next to the boundary.

    Returns
    -------
    Classification

    Raises
    ------
    ExcavationError
        If more than ``max_unknown`` of the visible layer matches no colour class (for
        example a layer of a material whose colours the palette lacks); names the photo.
    """
    if palette is None:
        palette = learn_palette([rectified])
    feat, tot = chromaticity(rectified.image)
    C = np.asarray(palette.centers, dtype=np.float32)
    d2 = ((feat[..., None, :] - C[None, None, :, :]) ** 2).sum(-1)
    lab = np.argmin(d2, axis=-1).astype(np.int16)
    dmin = np.sqrt(np.take_along_axis(d2, lab[..., None].astype(np.intp), axis=-1)[..., 0])
    vis = rectified.visible
    bad_colour = dmin > palette.max_dist
    dark = tot <= palette.min_total
    lab[bad_colour | dark | ~vis] = -1
    nvis = max(int(vis.sum()), 1)
    unknown = float((bad_colour & vis & ~dark).sum() / nvis)
    if unknown > max_unknown:
        raise ExcavationError(
            f"{rectified.name}: {unknown:.0%} of the visible layer matches no colour class of the palette "
            f"({', '.join(palette.names)}); a layer of another material's colours?")
    side_lut = np.array(list(palette.side) + [SIDE_NONE], dtype=np.int8)
    side = side_lut[lab]  # -1 indexes the appended SIDE_NONE
    lin = linearize(rectified.image)
    lin[~(vis & ~dark)] = np.nan
    return Classification(labels=lab, side=side, palette=palette, unknown_fraction=unknown, visible=vis,
                          linear=lin, band_mm=band_mm)


# ------------------------------------------------------------------ profiles


def layer_profile(labels, x, y, *, x0=None, S, window=4.0, min_valid=0.5, edge=1.0, err_window=1.0):
    """Boundary position x_b(y) per image row and D(y) = (x_b - x0) / S.

    Parameters
    ----------
    labels : Classification or numpy.ndarray, (ny, nx)
        Per-pixel side: 0 upstream colour, 1 downstream colour, -1 unknown.
    x, y : numpy.ndarray
        Pixel centres along the columns and rows, mm (uniform spacing).
    x0 : float, optional
        Stripe boundary before shear, mm.  If omitted it is estimated from this layer's
        rows that did not move (:func:`estimate_x0`); only valid if some did not move.
    S : float
        Total shear, mm.
    window : float
        Width of the integration window around the coarse boundary, mm (a few grains
        more than the boundary's smear).
    min_valid : float
        Rows whose window has a smaller fraction of visible pixels are ``hidden``, of
        classified pixels ``unclassified``.
    edge : float
        A boundary closer than this (mm) to the end of the view is reported as having
        left the photo (``beyond_left`` / ``beyond_right``, x_b NaN).
    err_window : float
        Half-width (mm in y) of the neighbourhood whose scatter gives ``x_b_err``.

    Returns
    -------
    pandas.DataFrame
        One row per image row: ``y``, ``x_b``, ``x_b_err`` (mm), ``D``, ``D_err``,
        ``valid_frac``, ``flag`` (``ok``, ``hidden`` (behind a wall), ``unclassified`` (too
        few pixels of a known colour near the boundary), ``beyond_left``,
        ``beyond_right`` (the boundary left the photo)).
    """
    lin = None
    if isinstance(labels, Classification):
        side = labels.side
        visible = labels.visible if labels.visible is not None else side >= 0
        soft = labels.up
        lin = labels.linear if soft is None else None
        band_mm = labels.band_mm
    else:
        side = np.asarray(labels)
        visible = side >= 0
        soft = None
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    ny, nx = side.shape
    if x.size != nx or y.size != ny:
        raise ValueError(f"layer_profile: labels are {side.shape} but x has {x.size} and y {y.size} values")
    if not (S is not None and np.isfinite(S) and S > 0):
        raise ValueError(f"layer_profile: S must be a positive shear in mm, got {S}")
    res = float(x[1] - x[0]) if nx > 1 else 1.0
    up = (side == SIDE_UP).astype(np.int32)
    dn = (side == SIDE_DOWN).astype(np.int32)
    cu = np.zeros((ny, nx + 1), np.int32)
    cd = np.zeros((ny, nx + 1), np.int32)
    np.cumsum(up, axis=1, out=cu[:, 1:])
    np.cumsum(dn, axis=1, out=cd[:, 1:])
    cost = cd + (cu[:, -1:] - cu)  # downstream left of the split + upstream right of it
    j = np.argmin(cost, axis=1)
    w = max(1, int(round(window / (2 * res))))
    r = np.arange(ny)
    if lin is not None:
        soft = _local_fractions(lin, side, j, res, band_rows=max(1, int(round(band_mm / abs(y[1] - y[0])))
                                                                   if ny > 1 else 1))
    if soft is not None:
        # soft area fractions: upstream share a, downstream share 1 - a of every usable pixel
        ok = np.isfinite(soft) & visible
        a = np.where(ok, soft, 0.0).astype(np.float64)
        cu = np.zeros((ny, nx + 1))
        cd = np.zeros((ny, nx + 1))
        np.cumsum(a, axis=1, out=cu[:, 1:])
        np.cumsum(ok - a, axis=1, out=cd[:, 1:])
        known = ok
        # the coarse split again, now with the mixed pixels counted
        j = np.argmin(cd + (cu[:, -1:] - cu), axis=1)
    else:
        known = side >= 0
    # visible but unclassified pixels (dark gaps, highlights) take the side of the coarse
    # split they lie on, so they do not pull the boundary towards the darker colour
    unk = (visible & ~known).astype(np.int32)
    ck = np.zeros((ny, nx + 1), np.int32)
    np.cumsum(unk, axis=1, out=ck[:, 1:])
    x_edge0 = x[0] - 0.5 * res

    def integrate(jc, half):
        jl = np.clip(jc - half, 0, nx)
        jr = np.clip(jc + half, 0, nx)
        jm = np.clip(jc, jl, jr)
        nu = cu[r, jr] - cu[r, jl] + (ck[r, jm] - ck[r, jl])
        nd = cd[r, jr] - cd[r, jl] + (ck[r, jr] - ck[r, jm])
        nv = nu + nd
        span = np.maximum(jr - jl, 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            xb = x_edge0 + jl * res + span * res * nu / nv
        nk = nv - (ck[r, jr] - ck[r, jl])  # classified (not imputed) pixels
        return xb, nv / span, nk / span

    xb, valid_frac, known_frac = integrate(j, np.full(ny, w))
    # second pass: re-centred on the first estimate, widened where the boundary runs
    # obliquely (a smear of a grain in y spreads it over slope * grain in x)
    if ny > 2:
        dyr = abs(float(y[1] - y[0]))
        sm = pd.Series(xb).rolling(max(3, int(round(1.0 / dyr)) | 1), center=True, min_periods=2).median()
        slope = np.abs(np.gradient(sm.to_numpy(), dyr))
        slope = np.where(np.isfinite(slope), slope, 0.0)
        ext = np.minimum(np.ceil(slope * 0.8 / res), int(round(15.0 / res))).astype(int)
        jc = np.where(np.isfinite(xb), np.round((xb - x_edge0) / res - 0.5), j).astype(int)
        xb, valid_frac, known_frac = integrate(jc, w + ext)
    flag = np.full(ny, "ok", dtype=object)
    hidden = (valid_frac < min_valid) | ~np.isfinite(xb)
    unclassified = ~hidden & (known_frac < min_valid)
    xlo, xhi = x[0] - 0.5 * res, x[-1] + 0.5 * res
    left = ~hidden & ~unclassified & (xb < xlo + edge)
    right = ~hidden & ~unclassified & (xb > xhi - edge)
    flag[hidden] = "hidden"
    flag[unclassified] = "unclassified"
    flag[left] = "beyond_left"
    flag[right] = "beyond_right"
    xb = np.where(flag == "ok", xb, np.nan)
    xb_err = _local_scatter(xb, max(1, int(round(err_window / max(abs(y[1] - y[0]) if ny > 1 else 1, 1e-9)))))
    if x0 is None:
        x0 = estimate_x0(xb)
    D = (xb - x0) / S
    return pd.DataFrame({"y": y, "x_b": xb, "x_b_err": xb_err, "D": D, "D_err": xb_err / S,
                         "valid_frac": valid_frac, "flag": flag.astype(str)})


def _local_fractions(lin, side, j, res, *, band_rows=5, near=0.0, far=12.0, min_pixels=10):
    """Per pixel, the fraction of its area covered by upstream colour (0..1, NaN where
    unusable), from a two-colour mixture model fitted next to the boundary.

    For every row band the mean linear-light colour of the upstream pixels between
    ``far`` and ``near`` mm before the coarse split ``j`` and of the downstream pixels
    between ``near`` and ``far`` mm after it are the two end members; a pixel shared by
    two grains is a sum of the two (light adds linearly), scaled by its shading, so the
    least-squares weights A, B of the end members give its area fraction A / (A + B).
    The end members are local, so a lighting gradient across the photo does not matter.
    Bands without enough pure pixels on both sides keep the hard labels."""
    ny, nx = side.shape
    col = np.arange(nx)[None, :]
    jj = j[:, None]
    dn_, df_ = int(round(near / res)), int(round(far / res))
    ok = np.isfinite(lin).all(axis=-1)
    L = (col >= jj - df_) & (col < jj - dn_) & (side == SIDE_UP) & ok
    R = (col >= jj + dn_) & (col < jj + df_) & (side == SIDE_DOWN) & ok
    l0 = np.where(ok[..., None], lin, 0.0)
    SL = np.einsum("ij,ijk->ik", L.astype(np.float32), l0)
    SR = np.einsum("ij,ijk->ik", R.astype(np.float32), l0)
    nL, nR = L.sum(1).astype(float), R.sum(1).astype(float)
    if band_rows > 1:
        from scipy.ndimage import uniform_filter1d

        SL = uniform_filter1d(SL, band_rows, axis=0, mode="nearest") * band_rows
        SR = uniform_filter1d(SR, band_rows, axis=0, mode="nearest") * band_rows
        nL = uniform_filter1d(nL, band_rows, mode="nearest") * band_rows
        nR = uniform_filter1d(nR, band_rows, mode="nearest") * band_rows
    known = ok & (side >= 0)
    up = np.where(known, (side == SIDE_UP).astype(np.float32), np.nan).astype(np.float32)
    good = (nL >= min_pixels) & (nR >= min_pixels)
    if not good.any():
        return up
    cu = SL[good] / nL[good, None]
    cd = SR[good] / nR[good, None]
    # p = A cu + B cd by least squares per pixel: A = s f, B = s (1 - f) for a pixel of
    # which the fraction f is upstream grain and the whole is shaded by s (grain shading,
    # gaps, highlights scale both alike), so f = A / (A + B)
    uu = (cu * cu).sum(1)
    dd = (cd * cd).sum(1)
    ud = (cu * cd).sum(1)
    det = np.maximum(uu * dd - ud * ud, 1e-12)
    pg = l0[good]
    pu = np.einsum("ijk,ik->ij", pg, cu)
    pdn = np.einsum("ijk,ik->ij", pg, cd)
    A = (dd[:, None] * pu - ud[:, None] * pdn) / det[:, None]
    B = (uu[:, None] * pdn - ud[:, None] * pu) / det[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = A / (A + B)
        resid = pg - A[..., None] * cu[:, None, :] - B[..., None] * cd[:, None, :]
        off = np.sqrt((resid * resid).sum(-1) / np.maximum((pg * pg).sum(-1), 1e-12))
    sub = np.clip(a, 0.0, 1.0).astype(np.float32)
    kg = known[good]
    # an unclassified pixel (a mixture of the two colours) is used if the mixture explains it
    sub[~ok[good] | ~np.isfinite(a) | (~kg & (off > 0.25)) | ((A + B) <= 0)] = np.nan
    up[good] = sub
    return up


def _local_scatter(v, half):
    """Standard deviation of v about its running median in windows of +-half samples
    (NaN-aware); a per-sample uncertainty."""
    s = pd.Series(v)
    med = s.rolling(2 * half + 1, center=True, min_periods=3).median()
    dev = (s - med).abs()
    mad = dev.rolling(2 * half + 1, center=True, min_periods=3).median()
    out = (1.4826 * mad).to_numpy()
    fill = np.nanmedian(out) if np.isfinite(out).any() else np.nan
    out = np.where(np.isfinite(out) | ~np.isfinite(v), out, fill)
    return np.where(np.isfinite(v), np.maximum(out, 1e-3), np.nan)


def estimate_x0(x_b, *, tol=1.5):
    """Stripe boundary before shear from boundary positions that include material that
    did not move: the median of the positions within ``tol`` mm of the lowest (1st
    percentile).  Assumes the material to the stationary side is present."""
    v = np.asarray(x_b, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ExcavationError("cannot estimate x0: no boundary found in any row")
    lo = np.percentile(v, 1)
    return float(np.median(v[v <= lo + tol]))


def estimate_shear(x_b, x0, *, tol=1.5):
    """Total shear from the part that moved fully: the median of the positions within
    ``tol`` mm of the highest (99th percentile), minus x0."""
    v = np.asarray(x_b, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ExcavationError("cannot estimate S: no boundary found in any row")
    hi = np.percentile(v, 99)
    S = float(np.median(v[v >= hi - tol]) - x0)
    if S <= 2 * tol:
        raise ExcavationError(f"cannot estimate S from the photos (moved part shifted by only {S:.2f} mm); "
                              "give S_mm in the layer table")
    return S


def bin_profile(profile: pd.DataFrame, edges, *, corr=0.5, min_rows=3):
    """Average a per-row profile into y bins.

    Parameters
    ----------
    profile : pandas.DataFrame
        From :func:`layer_profile`.
    edges : array_like
        Bin edges in y, mm.
    corr : float
        Correlation length of neighbouring rows (about a grain), mm: the standard error
        uses n_rows * row_spacing / corr independent samples.
    min_rows : int
        Bins with fewer rows with data (a bin cut by a wall's shadow) are NaN.

    Returns
    -------
    pandas.DataFrame
        ``y`` (bin centre), ``D``, ``D_sem``, ``n`` (rows with data).
    """
    edges = np.asarray(edges, float)
    yc = 0.5 * (edges[1:] + edges[:-1])
    y = profile["y"].to_numpy(float)
    D = profile["D"].to_numpy(float)
    dy_row = float(np.median(np.diff(y))) if len(y) > 1 else corr
    ok = np.isfinite(D)
    b = np.digitize(y[ok], edges) - 1
    inb = (b >= 0) & (b < len(yc))
    b, d = b[inb], D[ok][inb]
    n = np.bincount(b, minlength=len(yc)).astype(float)
    s1 = np.bincount(b, weights=d, minlength=len(yc))
    s2 = np.bincount(b, weights=d * d, minlength=len(yc))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / n
        var = np.maximum(s2 / n - mean ** 2, 0.0) * n / np.maximum(n - 1, 1)
        neff = np.maximum(n * dy_row / corr, 1.0)
        sem = np.sqrt(var / neff)
    few = n < min(min_rows, max(1, int(np.median(n[n > 0])) if (n > 0).any() else 1))
    mean[few] = np.nan
    sem[few] = np.nan
    return pd.DataFrame({"y": yc, "D": mean, "D_sem": sem, "n": n.astype(int)})


def layer_zones(binned: pd.DataFrame, *, width=None, two_steps=None, min_step=0.3) -> pd.DataFrame:
    """Erf fits of a layer's D(y): zone centre(s) and width(s).

    Parameters
    ----------
    binned : pandas.DataFrame
        ``y``, ``D`` and optionally ``D_sem`` (:func:`bin_profile`).
    width : float, optional
        Cell width W, mm; the two halves are split at W/2 (default: the middle of the
        y range).
    two_steps : bool, optional
        Force one or two steps; by default two when the middle third of the profile lies
        above (a hump, closed cell below the band's apex) or below both ends by more than
        ``min_step``.

    Returns
    -------
    pandas.DataFrame
        One row per step: ``part`` (``all``, ``left``, ``right``), ``center``, ``width``,
        ``center_err``, ``width_err``, ``low``, ``high``, ``ok``.
    """
    y = binned["y"].to_numpy(float)
    D = binned["D"].to_numpy(float)
    sig = binned["D_sem"].to_numpy(float) if "D_sem" in binned else None
    ok = np.isfinite(D)
    mid_y = 0.5 * width if width is not None else 0.5 * (y.min() + y.max())
    if two_steps is None:
        two_steps = False
        if ok.sum() >= 8:
            yy, dd = y[ok], D[ok]
            span = yy.max() - yy.min()
            ends_l = dd[:3]
            ends_r = dd[-3:]
            middle = dd[np.abs(yy - mid_y) < span / 6]
            if len(ends_l) and len(ends_r) and len(middle):
                m, a, b = np.mean(middle), np.mean(ends_l), np.mean(ends_r)
                two_steps = bool((m - max(a, b) > min_step) or (min(a, b) - m > min_step))
    parts = [("left", y < mid_y), ("right", y >= mid_y)] if two_steps else [("all", np.ones_like(ok))]
    rows = []
    for part, m in parts:
        f = fit_erf(y[m], D[m], None if sig is None else sig[m])
        rows.append({"part": part, "center": f.center, "width": f.width, "center_err": f.center_err,
                     "width_err": f.width_err, "low": f.low, "high": f.high, "ok": f.ok})
    return pd.DataFrame(rows)


# -------------------------------------------------------------------- stitch


def stitch(profiles, layers, *, grid=None, dy=0.5, dz=0.5, width=None, max_gap=None, method="pchip",
           source="excavation"):
    """D(y, z) from layer profiles at their heights, interpolated in z between
    neighbouring layers only (NaN outside, never extrapolated).

    Parameters
    ----------
    profiles : sequence of pandas.DataFrame
        Per-row profiles (:func:`layer_profile`), one per layer.
    layers : pandas.DataFrame or sequence of float
        The layer table (column ``z_mm``) in the same order, or the heights, mm.
    grid : tuple (y, z) of arrays, optional
        Output cell centres, mm.  Default: y bins of ``dy`` over 0..``width`` (or the
        profiles' y range) and z from the lowest to the highest layer in steps of at most
        ``dz``.
    max_gap : float, optional
        Do not interpolate across layers (with data at that y) farther apart than this,
        mm.
    method : {"pchip", "linear"}
        Interpolation in z at each y: monotone piecewise-cubic (PCHIP: follows an erf
        step between layers better than straight lines, never overshoots the data) or
        linear.  ``D_sem`` is propagated with the linear weights in both cases.
    source : str

    Returns
    -------
    xarray.Dataset
        A field (:func:`granmri.fields.make_field`) with ``D``, ``D_sem`` and ``count``
        (image rows behind each cell, from the one or two layers used).
    """
    zs = np.asarray(layers["z_mm"] if isinstance(layers, pd.DataFrame) else layers, float)
    if len(zs) != len(profiles):
        raise ValueError(f"stitch: {len(profiles)} profiles but {len(zs)} layer heights")
    if len(zs) < 2:
        raise ValueError("stitch: need at least 2 layers")
    if method not in ("pchip", "linear"):
        raise ValueError(f"stitch: method must be 'pchip' or 'linear', got {method!r}")
    if len(np.unique(zs)) != len(zs):
        raise ValueError("stitch: repeated layer height")
    order = np.argsort(zs)
    zs = zs[order]
    profiles = [profiles[i] for i in order]
    if grid is None:
        if width is None:
            width = max(float(p["y"].max()) for p in profiles) + 0.5 * float(np.median(np.diff(profiles[0]["y"])))
        ny = max(1, int(round(width / dy)))
        edges = np.linspace(0.0, width, ny + 1)
        nz = int(math.ceil((zs[-1] - zs[0]) / dz)) + 1
        zg = np.linspace(zs[0], zs[-1], nz)
    else:
        yg, zg = (np.asarray(g, float) for g in grid)
        mids = 0.5 * (yg[1:] + yg[:-1])
        edges = np.concatenate([[yg[0] - (mids[0] - yg[0]) if len(yg) > 1 else yg[0] - dy / 2], mids,
                                [yg[-1] + (yg[-1] - mids[-1]) if len(yg) > 1 else yg[0] + dy / 2]])
    binned = [bin_profile(p, edges) for p in profiles]
    yc = binned[0]["y"].to_numpy()
    Dk = np.stack([b["D"].to_numpy() for b in binned])       # (L, ny)
    Sk = np.stack([b["D_sem"].to_numpy() for b in binned])
    Nk = np.stack([b["n"].to_numpy() for b in binned])
    D = np.full((len(zg), len(yc)), np.nan)
    Se = np.full_like(D, np.nan)
    Ct = np.zeros(D.shape, np.int64)
    for j in range(len(yc)):
        ok = np.isfinite(Dk[:, j])
        if not ok.any():
            continue
        zk, dk, sk, nk = zs[ok], Dk[ok, j], Sk[ok, j], Nk[ok, j]
        inside = (zg >= zk[0] - 1e-9) & (zg <= zk[-1] + 1e-9)
        if not inside.any():
            continue
        zi = zg[inside]
        hi = np.clip(np.searchsorted(zk, zi, side="left"), 0, len(zk) - 1)
        lo = np.clip(hi - 1, 0, len(zk) - 1)
        exact = np.abs(zk[hi] - zi) < 1e-9
        lo = np.where(exact, hi, lo)
        gap = zk[hi] - zk[lo]
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(gap > 0, (zi - zk[lo]) / gap, 0.0)
        if method == "pchip" and len(zk) >= 3:
            from scipy.interpolate import PchipInterpolator

            d = PchipInterpolator(zk, dk, extrapolate=False)(zi)
        else:
            d = (1 - t) * dk[lo] + t * dk[hi]
        s = np.sqrt(((1 - t) * np.nan_to_num(sk[lo])) ** 2 + (t * np.nan_to_num(sk[hi])) ** 2)
        c = np.where(lo == hi, nk[hi], nk[lo] + nk[hi])
        if max_gap is not None:
            far = gap > max_gap
            d[far] = np.nan
            s[far] = np.nan
            c[far] = 0
        D[inside, j] = d
        Se[inside, j] = s
        Ct[inside, j] = c
    hist = (f"stitched {len(zs)} layers z = {zs[0]:.2f}..{zs[-1]:.2f} mm, {method} in z between layers, "
            f"dy = {np.median(np.diff(yc)) if len(yc) > 1 else dy:.3g} mm")
    return make_field(yc, zg, D, Se, Ct, source=source, history=hist)


# ------------------------------------------------------------------- analyze


@dataclass(frozen=True, eq=False)
class ExcavationResult:
    """Everything :func:`analyze` found.

    Attributes
    ----------
    layers : pandas.DataFrame
        The layer table plus ``x0_mm``, ``S_used_mm``, ``marker_rms_mm``,
        ``marker_max_mm``, ``n_markers``, ``rows_ok``, ``rows_hidden``,
        ``rows_beyond``, ``unknown_fraction``.
    profiles : list of pandas.DataFrame
        Per-row profiles (:func:`layer_profile`), table order.
    binned : list of pandas.DataFrame
        Profiles in y bins (:func:`bin_profile`).
    zones : list of pandas.DataFrame
        Erf fits per layer (:func:`layer_zones`).
    field : xarray.Dataset
        Stitched D(y, z).
    rectified : list of Rectified
        Thumbnails (every ``thumb``-th pixel) of the rectified layers, for figures.
    palette : Palette
    x0 : float
    rig : Rig
    """

    layers: pd.DataFrame
    profiles: list
    binned: list
    zones: list
    field: object
    rectified: list
    palette: Palette
    x0: float
    rig: Rig


def analyze(photo_dir, layers_csv, *, rig=None, res=0.1, x0=None, S=None, dy=0.5, dz=0.5, window=4.0,
            palette=None, workers=2, progress=True, thumb=2) -> ExcavationResult:
    """Analyse a folder of excavation photos into D(y, z).

    Parameters
    ----------
    photo_dir : str or Path
        Folder of the photos named in the layer table.
    layers_csv : str or Path
        Layer table (:func:`read_layers`).
    rig : Rig or path, optional
        Marker layout and camera; default ``rig.json`` beside the layer table, else in
        ``photo_dir``.
    res : float
        Rectified pixel size, mm.
    x0 : float, optional
        Stripe boundary before shear, mm; default estimated from the material that did
        not move (:func:`estimate_x0`, over all layers).
    S : float, optional
        Total shear, mm, overriding the table; where neither gives it, estimated from
        the part that moved fully.
    dy, dz : float
        Output grid spacing, mm.
    window : float
        Boundary integration window, mm (:func:`layer_profile`).
    palette : Palette, optional
        Default: learned from all layers.
    workers : int
        Threads reading and rectifying photos.
    progress : bool
        Show a progress bar.

    Returns
    -------
    ExcavationResult
    """
    layers_csv = Path(layers_csv)
    photo_dir = Path(photo_dir)
    if not photo_dir.is_dir():
        raise FileNotFoundError(f"{photo_dir}: no such photo folder")
    table = read_layers(layers_csv, photo_dir)
    if len(table) < 2:
        raise ExcavationError(f"{layers_csv}: need at least 2 layers to stitch, got {len(table)}")
    if rig is None:
        for cand in (layers_csv.parent / "rig.json", photo_dir / "rig.json"):
            if cand.is_file():
                rig = cand
                break
        else:
            raise FileNotFoundError(f"no rig.json beside {layers_csv} or in {photo_dir} "
                                    "(marker layout and camera calibration); pass rig=")
    if not isinstance(rig, Rig):
        rig = load_rig(rig)

    def one(i):
        row = table.iloc[i]
        return rectify(read_photo(row["path"]), rig, float(row["z_mm"]), res=res, name=str(row["path"]))

    from tqdm import tqdm

    rects = [None] * len(table)
    bar = tqdm(total=len(table), desc="rectifying layers", unit="photo", disable=not progress)
    with ThreadPoolExecutor(max_workers=max(1, int(workers))) as ex:
        futs = {ex.submit(one, i): i for i in range(len(table))}
        try:
            for f in as_completed(futs):
                rects[futs[f]] = f.result()
                bar.update(1)
        except BaseException:
            for f in futs:
                f.cancel()
            raise
        finally:
            bar.close()
    if palette is None:
        palette = learn_palette(rects)
    classes = [classify(r, palette) for r in rects]
    # first pass without x0 to get boundary positions
    raw = [layer_profile(c, r.x, r.y, x0=0.0, S=1.0, window=window) for c, r in zip(classes, rects)]
    all_xb = np.concatenate([p["x_b"].to_numpy() for p in raw])
    x0v = float(x0) if x0 is not None else estimate_x0(all_xb)
    Sv = table["S_mm"].to_numpy(float).copy()
    if S is not None:
        Sv[:] = float(S)
    if not np.all(np.isfinite(Sv)):
        Sest = estimate_shear(all_xb, x0v)
        Sv = np.where(np.isfinite(Sv), Sv, Sest)
    profiles, binned, zones = [], [], []
    ny = max(1, int(round(rig.width / dy)))
    edges = np.linspace(0.0, rig.width, ny + 1)
    for p, s in zip(raw, Sv):
        q = p.copy()
        q["D"] = (q["x_b"] - x0v) / s
        q["D_err"] = q["x_b_err"] / s
        profiles.append(q)
        b = bin_profile(q, edges)
        binned.append(b)
        zones.append(layer_zones(b, width=rig.width))
    fld = stitch(profiles, table, dy=dy, dz=dz, width=rig.width, source="granmri.excavation.analyze")
    out = table.drop(columns=["path"]).copy()
    out["x0_mm"] = x0v
    out["S_used_mm"] = Sv
    out["marker_rms_mm"] = [r.marker_rms_mm for r in rects]
    out["marker_max_mm"] = [r.marker_max_mm for r in rects]
    out["n_markers"] = [len(r.markers_found) for r in rects]
    out["rows_ok"] = [int((p["flag"] == "ok").sum()) for p in profiles]
    out["rows_hidden"] = [int((p["flag"] == "hidden").sum()) for p in profiles]
    out["rows_beyond"] = [int(p["flag"].str.startswith("beyond").sum()) for p in profiles]
    out["unknown_fraction"] = [c.unknown_fraction for c in classes]
    thumbs = [replace(r, image=r.image[::thumb, ::thumb].copy(), visible=r.visible[::thumb, ::thumb].copy(),
                      x=r.x[::thumb], y=r.y[::thumb], res=r.res * thumb) for r in rects]
    return ExcavationResult(layers=out, profiles=profiles, binned=binned, zones=zones, field=fld,
                            rectified=thumbs, palette=palette, x0=x0v, rig=rig)
