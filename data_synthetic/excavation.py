"""Synthetic excavation photographs of a sheared cell, with ground truth.

What is rendered (cell frame: x along the shear, y across 0..W, z up):

* The exposed layer at height z: grains of each material's size (a jittered lattice,
  Voronoi cells, random shade per grain, round glass beads with a highlight, angular
  corundum with a random facet gradient, dark gaps between grains).  The material at
  (y, z) comes from the scene; its two ``colors`` are the stripes: ``colors[0]``
  (upstream) for grains whose pre-shear position was x < x0, ``colors[1]`` beyond.  After
  the shear S a grain at height z sits at x + S * D(y, z); the colour boundary is at
  ``x_b(y) = x0 + S * D(y, z)`` and each grain decides its colour from its centre
  against x_b plus a random offset of 0.6 grain diameters (the boundary is smeared over
  a grain or two, symmetrically, so x_b stays the mean).
* The cell: the walls' inner faces (seen below the rim when the camera looks in at an
  angle; they hide part of a deep layer), the rim (the top of the walls, at ``rim_z`` =
  the filling height) with ArUco markers printed on it, a dark table around.
* The camera: a pinhole (intrinsics in the rig file) with, optionally, OpenCV's lens
  distortion (``Camera.distortion``: k1, k2, p1, p2, k3; every pixel's ray is the
  undistorted direction of that pixel, so straight lines bend as through the lens)
  about 300 mm above the rim, re-placed for every layer: tilt up to ``tilt_max_deg`` in
  a random direction, roll about the optical axis, distance and aim jittered; the layer
  sinks below the fixed rim, so it appears smaller and shifted by parallax.  Then a
  lighting gradient, vignetting, exposure and white balance drawn per photo, optical
  blur, sensor noise and JPEG compression, with an EXIF orientation tag if asked
  (the pixels stay in the sensor's frame, as a phone stores them).  :meth:`Camera.phone`
  is a phone's wide lens used closer (12 MP by default, 8-24 MP as asked);
  :func:`render_board_photos` renders the calibration photo set of the same camera.

The markers stay on the rim (they are not moved to the layer's height); the analysis
(:mod:`granmri.excavation`) solves the camera pose from them and projects the layer's
own plane, using the known layer height and the calibrated camera matrix.

``render_layers`` returns the photos (JPEG bytes), the layer table and the truth
(:class:`RenderedLayers`, :class:`ExcavationTruth`); ``make_dataset`` writes a dataset
folder (see :func:`make_dataset`), ``read_truth`` reads its truth back and ``score``
scores an analysis against it (:class:`ExcavationScore`).
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import xarray as xr
from scipy.special import ndtri

from granmri.excavation import Rig, save_rig
from granmri.fields import Grid, make_field, save_field
from granmri.report import atomic_write, write_text

__all__ = ["Camera", "TrueBoundary", "CameraPose", "RenderedPhoto", "ExcavationTruth", "RenderedLayers", "ExcavationScore", "default_rig", "demo_field",
           "layer_heights", "truth_boundary", "layer_texture", "camera_pose", "render_photo", "render_layers",
           "RenderedBoards", "render_board_photos",
           "make_dataset", "read_truth", "score", "WALL_THICKNESS"]

WALL_THICKNESS = 16.0  # mm, the rim on either side that carries the markers


@dataclass(frozen=True)
class Camera:
    """Camera and imaging conditions of a synthetic excavation.

    Attributes
    ----------
    image_size : tuple of int
        (width, height) px.
    fov_mm : float
        Width of the rim plane seen at the nominal distance, mm (sets the focal length).
    distance : float
        Nominal distance from the camera to the rim plane, mm.
    tilt_max_deg, roll_max_deg : float
        Largest tilt of the optical axis from the vertical and roll about it, degrees.
    distance_jitter : float
        Relative jitter of the distance per layer.
    aim_jitter : tuple of float
        Standard deviation of the aim point (x, y), mm.
    blur_px : float
        Gaussian optical blur, px.
    noise_dn : float
        Sensor noise standard deviation, 8-bit digital numbers (plus 1 % shot-like noise).
    light_gradient : tuple of float
        Range of the relative lighting gradient across the picture.
    vignetting : tuple of float
        Range of the relative darkening at the picture's corners.
    jpeg_quality : int
    distortion : tuple of float
        Lens distortion (k1, k2, p1, p2, k3), OpenCV's model in normalized coordinates;
        empty: none.
    exposure : tuple of float
        Range of the overall exposure factor drawn per photo (linear light).
    white_balance : tuple of float
        Range of the per-channel gain drawn per photo (a white-balance change).
    orientations : tuple of int
        EXIF orientation tags (1 upright, 3, 6, 8 rotated) written to the photos in turn;
        the pixels are the sensor's in every case.
    """

    image_size: tuple = (1200, 800)
    fov_mm: float = 180.0
    distance: float = 300.0
    tilt_max_deg: float = 10.0
    roll_max_deg: float = 8.0
    distance_jitter: float = 0.03
    aim_jitter: tuple = (3.0, 1.5)
    blur_px: float = 0.6
    noise_dn: float = 2.5
    light_gradient: tuple = (0.1, 0.3)
    vignetting: tuple = (0.15, 0.35)
    jpeg_quality: int = 85
    distortion: tuple = ()
    exposure: tuple = (0.9, 1.05)
    white_balance: tuple = (0.95, 1.05)
    orientations: tuple = (1,)

    @property
    def focal_px(self) -> float:
        return self.image_size[0] * self.distance / self.fov_mm

    @classmethod
    def phone(cls, megapixels=12.0, **kw) -> "Camera":
        """A phone's main camera: a wide lens (about 68 degrees across, a 26 mm
        equivalent) with its barrel distortion (k1 = -0.18, k2 = 0.05, a slight
        decentring), held 150 mm above the rim, 4:3 photos of ``megapixels`` (8-24),
        auto exposure and white balance changing from photo to photo, strong
        vignetting, JPEG q90.  ``kw`` overrides any field."""
        mp = float(megapixels)
        if not 1.0 <= mp <= 64.0:
            raise ValueError(f"Camera.phone: megapixels must be in 1..64, got {megapixels}")
        w = int(round(math.sqrt(mp * 1e6 * 4 / 3) / 8)) * 8
        h = int(round(w * 3 / 4 / 8)) * 8
        d = 150.0
        args = dict(image_size=(w, h), fov_mm=2 * d * math.tan(math.radians(34.0)), distance=d, tilt_max_deg=12.0,
                    roll_max_deg=10.0, aim_jitter=(4.0, 3.0), blur_px=0.9 * w / 4000 + 0.3, noise_dn=3.0,
                    vignetting=(0.35, 0.5), jpeg_quality=90, distortion=(-0.18, 0.05, 4e-4, -3e-4, 0.0),
                    exposure=(0.65, 1.25), white_balance=(0.85, 1.15))
        args.update(kw)
        return cls(**args)

    def matrix(self) -> np.ndarray:
        """The 3x3 intrinsic matrix: focal length :attr:`focal_px`, principal point at the
        picture's centre (pixel centres at integers)."""
        w, h = self.image_size
        f = self.focal_px
        return np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class TrueBoundary:
    """Result of :func:`truth_boundary`: the colour boundary ``x_b`` (mm) and ``D`` at
    the requested y."""

    x_b: np.ndarray
    D: np.ndarray


@dataclass(frozen=True, eq=False)
class CameraPose:
    """A camera placement (:func:`camera_pose`).

    Attributes
    ----------
    R : numpy.ndarray, (3, 3)
        World (rim frame: x, y, Z = z - rim_z) to camera rotation.
    t : numpy.ndarray, (3,)
        Translation, mm.
    tilt_deg, azimuth_deg, roll_deg : float
        Tilt of the optical axis from the vertical, its direction, roll about it.
    distance_mm : float
        Distance from the aim point.
    """

    R: np.ndarray
    t: np.ndarray
    tilt_deg: float
    azimuth_deg: float
    roll_deg: float
    distance_mm: float

    def info(self) -> dict:
        """``tilt_deg``, ``azimuth_deg``, ``roll_deg``, ``distance_mm`` (the columns of
        ``truth/poses.csv``)."""
        return {"tilt_deg": self.tilt_deg, "azimuth_deg": self.azimuth_deg, "roll_deg": self.roll_deg,
                "distance_mm": self.distance_mm}


@dataclass(frozen=True, eq=False)
class RenderedPhoto:
    """Result of :func:`render_photo`.

    Attributes
    ----------
    image : numpy.ndarray, (h, w, 3) uint8
        BGR photo before JPEG compression.
    pose : CameraPose
    markers : dict
        {marker id: (4, 2) true corner pixels}.
    y, x_b, D : numpy.ndarray
        The true boundary on a 0.05 mm y grid (mm, mm, dimensionless).
    """

    image: np.ndarray
    pose: CameraPose
    markers: dict[int, np.ndarray]
    y: np.ndarray
    x_b: np.ndarray
    D: np.ndarray


@dataclass(frozen=True, eq=False)
class ExcavationTruth:
    """The ground truth of a synthetic excavation (:func:`render_layers`, :func:`read_truth`).

    Attributes
    ----------
    field : xarray.Dataset
        The true D(y, z).
    rig : granmri.excavation.Rig
        Marker layout and camera calibration.
    x0, S : float
        Stripe boundary before shear and total shear, mm.
    boundaries : pandas.DataFrame
        True boundary per layer: ``photo``, ``z_mm``, ``y_mm``, ``x_b_mm``, ``D``.
    markers : pandas.DataFrame
        True marker corners per photo: ``photo``, ``id``, ``corner``, ``u_px``, ``v_px``,
        ``x_mm``, ``y_mm``.
    poses : pandas.DataFrame
        Camera placement per photo.
    """

    field: xr.Dataset
    rig: Rig
    x0: float
    S: float
    boundaries: pd.DataFrame
    markers: pd.DataFrame
    poses: pd.DataFrame


@dataclass(frozen=True, eq=False)
class RenderedLayers:
    """Result of :func:`render_layers`.

    Attributes
    ----------
    photos : list of bytes
        JPEG files, excavation order.
    layers : pandas.DataFrame
        The layer table: ``photo`` (file name), ``z_mm``, ``S_mm``.
    truth : ExcavationTruth
    """

    photos: list[bytes]
    layers: pd.DataFrame
    truth: ExcavationTruth


@dataclass(frozen=True, eq=False)
class ExcavationScore:
    """Errors of an excavation analysis against the truth (:func:`score`).

    Attributes
    ----------
    per_layer : pandas.DataFrame
        ``photo``, ``z_mm``, ``marker_err_max_mm`` (true corner pixels, undistorted with
        the analysis's lens, mapped by the estimated rim-plane homography, against their
        known mm positions),
        ``D_rms_rows`` (per image row), ``D_rms`` (in the y bins of the grid),
        ``D_bias``, ``n_bins``, ``zone_err_mm`` (largest |centre - true centre| over the
        layer's erf steps seen on both sides; NaN where there is none), ``zone_parts``,
        ``zones_at_wall`` (true steps not scored: centre within one width of the seen edge).
    marker_err_max_mm : float
        Largest marker error over the photos, mm.
    D_rms_max, D_rms_mean : float
        Largest and mean per-layer ``D_rms``.
    zone_err_max_mm : float
        Largest zone-centre error, mm (NaN if no step was scored).
    field_rms : float
        Stitched vs true field between the first and last layer.
    field_cells : int
        Cells behind ``field_rms``.
    zones_scored : int
        Erf steps scored (seen on both sides).
    zones_at_wall : int
        True steps against a wall, not scored.
    """

    per_layer: pd.DataFrame
    marker_err_max_mm: float
    D_rms_max: float
    D_rms_mean: float
    zone_err_max_mm: float
    field_rms: float
    field_cells: int
    zones_scored: int
    zones_at_wall: int


def default_rig(scene, camera: Camera = Camera(), *, x_range=(0.0, 120.0)) -> Rig:
    """Six 10-mm ArUco markers (DICT_4X4_50, ids 0-5) on the two rims at x = 5, 60, 115 mm,
    the rim at the filling height, and the camera's intrinsics and lens distortion (the
    true camera: what a perfect calibration would give)."""
    W = float(scene.width)
    yl, yr = -WALL_THICKNESS / 2, W + WALL_THICKNESS / 2
    xs = (5.0, 60.0, 115.0)
    markers = tuple((i, x, yl) for i, x in enumerate(xs)) + tuple((3 + i, x, yr) for i, x in enumerate(xs))
    w, h = camera.image_size
    f = camera.focal_px
    return Rig(width=W, rim_z=float(scene.height), markers=markers, marker_size=10.0,
               camera=(f, f, (w - 1) / 2, (h - 1) / 2), image_size=(int(w), int(h)),
               x_range=tuple(map(float, x_range)), distortion=tuple(map(float, camera.distortion)))


def demo_field(scene, *, ny=91, nz=None, width=2.0):
    """A smooth analytic D(y, z) of the right shape for ``scene`` (no Monte Carlo).

    Closed cell: D = 1 below an arched band z_b(y) = h (sin(pi y / W))^0.6 with apex
    h = 0.45 H, smoothed across it by an erf of ``width`` mm.  Open cell: D = 1 beyond a
    zone centre y_c(z) = split + (z / H)^1.5 * 0.3 W that leans away from the split
    (erf in y, width growing with height).

    Returns
    -------
    xarray.Dataset
    """
    from scipy.special import erf

    W, H = float(scene.width), float(scene.height)
    nz = nz or int(round(H / 0.5)) + 1
    y = (np.arange(ny) + 0.5) * W / ny
    z = np.linspace(0.0, H, nz)
    Y, Z = np.meshgrid(y, z)
    if scene.cell == "closed":
        zb = 0.45 * H * np.clip(np.sin(np.pi * Y / W), 0, 1) ** 0.6
        D = 0.5 * (1 - erf((Z - zb) / width))
    else:
        split = scene.split if scene.split is not None else W / 2
        yc = split + (Z / H) ** 1.5 * 0.3 * W
        wz = width * (1 + 2 * Z / H)
        D = 0.5 * (1 + erf((Y - yc) / wz))
    return make_field(y, z, D, np.zeros_like(D), np.ones(D.shape, int), source="data_synthetic.excavation.demo_field",
                      history=f"analytic {scene.cell}-cell field, erf width {width} mm", scene=scene)


def layer_heights(rng, n, height, *, min_gap=1.0, max_gap=2.2, bottom=1.0, top_margin=1.5):
    """Unevenly spaced layer heights in excavation order (top first), at least ``min_gap``
    apart, between ``bottom`` and ``height - top_margin`` mm."""
    span = height - top_margin - bottom
    if (n - 1) * min_gap > span:
        raise ValueError(f"n_layers = {n} layers at least {min_gap} mm apart do not fit in {span:.1f} mm")
    gaps = rng.uniform(min_gap, max_gap, n - 1)
    if gaps.sum() > span:
        extra = gaps - min_gap
        gaps = min_gap + extra * (span - (n - 1) * min_gap) / extra.sum()
    start = bottom + rng.uniform(0, max(0.0, span - gaps.sum()) * 0.3)
    z = start + np.concatenate([[0.0], np.cumsum(gaps)])
    return np.round(z[::-1], 2)


def truth_boundary(field, z, y, x0, S) -> TrueBoundary:
    """x_b(y) = x0 + S * D(y, z), D interpolated linearly in z and y (y clipped to the
    field's range)."""
    fy = field["y"].values
    fz = field["z"].values
    Dm = field["D"].values
    zc = float(np.clip(z, fz[0], fz[-1]))
    k = int(np.clip(np.searchsorted(fz, zc) - 1, 0, max(len(fz) - 2, 0)))
    if len(fz) == 1:
        row = Dm[0]
    else:
        t = (zc - fz[k]) / (fz[k + 1] - fz[k])
        row = (1 - t) * Dm[k] + t * Dm[k + 1]
    row = np.where(np.isfinite(row), row, 0.0)
    D = np.interp(np.clip(y, fy[0], fy[-1]), fy, row)
    return TrueBoundary(x_b=x0 + S * D, D=D)


def _hash(cx, cy, salt):
    """Uniform (0, 1) per integer lattice cell and salt."""
    h = (np.asarray(cx, np.int64) * 374761393 + np.asarray(cy, np.int64) * 668265263
         + np.int64(salt) * 1442695041) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return (h.astype(np.float64) + 0.5) / 4294967296.0


def _to_linear(c):
    c = np.asarray(c, np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def _to_srgb(v):
    v = np.clip(v, 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1 / 2.4) - 0.055)


def _rgb(name):
    """A named colour in linear light (paper-white grains are not saturated)."""
    from matplotlib.colors import to_rgb

    return _to_linear(np.minimum(np.asarray(to_rgb(name), np.float32), 0.93))


def layer_texture(xb_y, materials, mat_rows, x_lo, nx, ny, pixel_size, *, salt, smear=0.6, chunk=256):
    """Render the grains of an exposed layer (cell frame, rows y, columns x), RGB float32.

    Parameters
    ----------
    xb_y : numpy.ndarray, (ny,)
        Colour boundary x_b at each row's y, mm.
    materials : sequence
        Per material index: ``(grain_mm, (upstream_rgb, downstream_rgb), round)``.
    mat_rows : numpy.ndarray, (ny,) int
        Material index of each row.
    x_lo : float
        Left edge of the texture, mm; pixel j's centre is x_lo + (j + 0.5) pixel_size.
    nx, ny : int
    pixel_size : float
        Texture pixel size, mm.
    salt : int
        Random stream of this layer.
    smear : float
        Standard deviation of a grain's colour-decision offset, grain diameters.

    Returns
    -------
    numpy.ndarray, (ny, nx, 3) float32
    """
    out = np.zeros((ny, nx, 3), np.float32)
    xs = x_lo + (np.arange(nx) + 0.5) * pixel_size
    ys = (np.arange(ny) + 0.5) * pixel_size
    for m in np.unique(mat_rows):
        grain, (c_up, c_dn), is_round = materials[int(m)]
        a = float(grain)
        rows_m = np.flatnonzero(mat_rows == m)
        ix0 = np.floor(xs / a).astype(np.int64)
        for s0 in range(0, len(rows_m), chunk):
            rr = rows_m[s0:s0 + chunk]
            yy = ys[rr]
            iy0 = np.floor(yy / a).astype(np.int64)
            d1 = np.full((len(rr), nx), np.inf, np.float32)
            d2 = np.full_like(d1, np.inf)
            bx = np.zeros((len(rr), nx), np.int64)
            by = np.zeros_like(bx)
            for di in (-1, 0, 1):
                cx = (ix0 + di)[None, :]
                for dj in (-1, 0, 1):
                    cy = (iy0 + dj)[:, None]
                    px = (cx + 0.1 + 0.8 * _hash(cx, cy, salt * 16 + 1)) * a
                    py = (cy + 0.1 + 0.8 * _hash(cx, cy, salt * 16 + 2)) * a
                    dd = ((xs[None, :] - px) ** 2 + (yy[:, None] - py) ** 2).astype(np.float32)
                    closer = dd < d1
                    d2 = np.where(closer, d1, np.minimum(d2, dd))
                    d1 = np.where(closer, dd, d1)
                    bx = np.where(closer, cx, bx)
                    by = np.where(closer, cy, by)
            gx = (bx + 0.1 + 0.8 * _hash(bx, by, salt * 16 + 1)) * a
            gy = (by + 0.1 + 0.8 * _hash(bx, by, salt * 16 + 2)) * a
            off = smear * a * ndtri(_hash(bx, by, salt * 16 + 3))
            xb_g = np.interp(gy, ys, xb_y)
            up = (gx + off) < xb_g
            shade = 0.72 + 0.36 * _hash(bx, by, salt * 16 + 4)
            base = np.where(up[..., None], c_up, c_dn).astype(np.float32)
            jit = np.stack([0.04 * (_hash(bx, by, salt * 16 + 5 + c) - 0.5) for c in range(3)], -1)
            col = base * (shade[..., None] + jit).astype(np.float32)
            dx = (xs[None, :] - gx) / a
            dy = (yy[:, None] - gy) / a
            r1 = np.sqrt(d1) / a
            if is_round:
                dome = 0.78 + 0.3 * np.sqrt(np.clip(1 - (r1 / 0.55) ** 2, 0, 1))
                col = col * dome[..., None].astype(np.float32)
                hl = 0.22 * np.exp(-((dx + 0.12) ** 2 + (dy - 0.12) ** 2) / 0.012)
                col = col + hl[..., None].astype(np.float32)
            else:
                gxr = _hash(bx, by, salt * 16 + 9) - 0.5
                gyr = _hash(bx, by, salt * 16 + 10) - 0.5
                facet = 1 + 0.3 * (dx * gxr + dy * gyr)
                col = col * facet[..., None].astype(np.float32)
            gap = (np.sqrt(d2) - np.sqrt(d1)) / a < 0.07
            col[gap] *= 0.45
            out[rr] = col
    return out


def camera_pose(rng, camera: Camera, rig: Rig, *, tries=200) -> CameraPose:
    """A random camera placement whose picture contains all markers and the layer view.

    Returns
    -------
    CameraPose
    """
    w, h = camera.image_size
    K = camera.matrix()
    x0, x1 = rig.x_range
    W = rig.width
    half = rig.marker_size / 2 + 1.5
    check = []
    for _, xc, yc in rig.markers:
        check += [(xc - half, yc - half, 0), (xc + half, yc - half, 0), (xc + half, yc + half, 0),
                  (xc - half, yc + half, 0)]
    for zl in (0.0, -rig.rim_z):
        check += [(x0, 0, zl), (x1, 0, zl), (x1, W, zl), (x0, W, zl)]
    check = np.asarray(check, float)
    for _ in range(tries):
        tilt = math.radians(camera.tilt_max_deg) * math.sqrt(rng.uniform())
        az = rng.uniform(0, 2 * math.pi)
        roll = math.radians(rng.uniform(-camera.roll_max_deg, camera.roll_max_deg))
        dist = camera.distance * (1 + rng.uniform(-camera.distance_jitter, camera.distance_jitter))
        target = np.array([0.5 * (x0 + x1) + rng.normal(0, camera.aim_jitter[0]),
                           0.5 * W + rng.normal(0, camera.aim_jitter[1]), -0.3 * rig.rim_z])
        dirv = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])
        C = target + dist * dirv
        zc = -dirv
        ex = np.array([1.0, 0, 0]) - zc * zc[0]
        ex /= np.linalg.norm(ex)
        ey = np.cross(zc, ex)
        xc_ = math.cos(roll) * ex + math.sin(roll) * ey
        yc_ = np.cross(zc, xc_)
        R = np.stack([xc_, yc_, zc])
        t = -R @ C
        if camera.distortion:
            if np.any((R @ check.T + t[:, None])[2] <= 0):
                continue
            uv = _project(K, camera.distortion, R, t, check)
            u, v = uv[:, 0], uv[:, 1]
        else:
            q = (K @ (R @ check.T + t[:, None]))
            u, v = q[0] / q[2], q[1] / q[2]
        if u.min() > 0.02 * w and u.max() < 0.98 * w and v.min() > 0.02 * h and v.max() < 0.98 * h:
            return CameraPose(R=R, t=t, tilt_deg=math.degrees(tilt), azimuth_deg=math.degrees(az),
                              roll_deg=math.degrees(roll), distance_mm=dist)
    raise ValueError("camera_pose: no placement fits the markers into the picture; widen Camera.fov_mm")


def render_photo(field, scene, z, S, *, rng, camera: Camera, rig: Rig, x0=30.0, salt=0, pose=None,
                 smear=0.6) -> RenderedPhoto:
    """Render one layer photo (before JPEG compression).

    Parameters
    ----------
    field : xarray.Dataset
        True D(y, z).
    scene : model.Scene
    z, S : float
        Layer height and total shear, mm.
    rng : numpy.random.Generator
    camera : Camera
    rig : Rig
    x0 : float
        Stripe boundary before shear, mm.
    salt : int
        Random stream for the grains of this layer.
    pose : CameraPose, optional
        Camera placement (default: :func:`camera_pose`).

    Returns
    -------
    RenderedPhoto
        The BGR image, the pose, the true marker corner pixels and the true boundary on
        a 0.05 mm y grid.
    """
    w, h = camera.image_size
    f = camera.focal_px
    cxp, cyp = (w - 1) / 2, (h - 1) / 2  # Python floats: the float32 ray arrays stay float32
    K = camera.matrix()
    pose = pose if pose is not None else camera_pose(rng, camera, rig)
    R, t = pose.R, pose.t
    C = -R.T @ t
    W = rig.width
    Zl = float(z) - rig.rim_z
    # rays: each pixel's undistorted direction (a, b, 1) in the camera frame
    if camera.distortion:
        a, b = _pixel_rays(K, camera.distortion, w, h)
    else:
        a = ((np.arange(w, dtype=np.float32) - cxp) / f)[None, :]
        b = ((np.arange(h, dtype=np.float32) - cyp) / f)[:, None]
    Rf = R.astype(np.float32)
    dxw = Rf[0, 0] * a + Rf[1, 0] * b + Rf[2, 0]
    dyw = Rf[0, 1] * a + Rf[1, 1] * b + Rf[2, 1]
    dzw = Rf[0, 2] * a + Rf[1, 2] * b + Rf[2, 2]
    s_r = (0.0 - C[2]) / dzw
    xr = C[0] + s_r * dxw
    yr = C[1] + s_r * dyw
    s_l = (Zl - C[2]) / dzw
    xl = C[0] + s_l * dxw
    yl = C[1] + s_l * dyw
    del s_r, s_l
    opening = (yr >= 0) & (yr <= W)
    layer_vis = opening & (yl >= 0) & (yl <= W)
    wall = opening & ~layer_vis
    rim = ~opening & (yr >= -WALL_THICKNESS) & (yr <= W + WALL_THICKNESS)
    img = np.empty((h, w, 3), np.float32)
    img[:] = _to_linear([0.10, 0.10, 0.11])  # table
    # layer texture
    px_mm_layer = f / (camera.distance - Zl)
    tres = 0.8 / px_mm_layer
    xv = xl[layer_vis]
    xlo, xhi = float(xv.min()) - 2, float(xv.max()) + 2
    ntx = int(math.ceil((xhi - xlo) / tres))
    nty = int(math.ceil(W / tres))
    ty = (np.arange(nty) + 0.5) * tres
    yfine = np.arange(0.0, W + 0.05, 0.05)
    tb = truth_boundary(field, z, yfine, x0, S)
    xb_fine, D_fine = tb.x_b, tb.D
    xb_rows = np.interp(ty, yfine, xb_fine)
    mats = []
    for m in scene.materials:
        cols = tuple(m.colors) if len(m.colors) >= 2 else ("darkblue", "white")
        mats.append((m.grain, (_rgb(cols[0]), _rgb(cols[1])), m.name.lower().startswith("glass")))
    mat_rows = np.asarray(scene.material_index(ty, np.full(nty, float(z))))
    tex = layer_texture(xb_rows, mats, mat_rows, xlo, ntx, nty, tres, salt=salt, smear=smear)
    mapx = ((xl - xlo) / tres - 0.5).astype(np.float32)
    mapy = (yl / tres - 0.5).astype(np.float32)
    lay = cv2.remap(tex, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    img[layer_vis] = lay[layer_vis]
    del lay, mapx, mapy, tex
    # wall faces (dark, a little lighter near the rim)
    with np.errstate(divide="ignore", invalid="ignore"):
        yw = np.where(yl < 0, 0.0, W)
        s_w = (yw - C[1]) / dyw
        zw = C[2] + s_w * dzw
    shade = _to_linear(0.22 + 0.12 * np.clip(1 - zw / min(Zl, -1e-6), 0, 1))
    img[wall] = (shade[wall, None] * np.array([1.0, 1.0, 1.05], np.float32))
    # rim with markers
    img[rim] = _to_linear([0.80, 0.80, 0.78])
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, rig.dictionary))
    true_corners = {}
    for mid, xc, yc in rig.markers:
        s = rig.marker_size
        bits = cv2.aruco.generateImageMarker(d, int(mid), 6).astype(np.float32) / 255.0
        cell = s / 6
        corners = np.array([[xc - s / 2, yc + s / 2], [xc + s / 2, yc + s / 2],
                            [xc + s / 2, yc - s / 2], [xc - s / 2, yc - s / 2]])
        P = np.column_stack([corners, np.zeros(4)])
        true_corners[int(mid)] = _project(K, camera.distortion, R, t, P)
        mg = 1.5 * cell
        big = np.array([[xc - s / 2 - mg, yc - s / 2 - mg, 0], [xc + s / 2 + mg, yc + s / 2 + mg, 0],
                        [xc - s / 2 - mg, yc + s / 2 + mg, 0], [xc + s / 2 + mg, yc - s / 2 - mg, 0]])
        qb = _project(K, camera.distortion, R, t, big)
        ub, vb = qb[:, 0], qb[:, 1]
        pad = 2 if not camera.distortion else 6
        u0, u1 = max(int(ub.min()) - pad, 0), min(int(ub.max()) + pad + 1, w)
        v0, v1 = max(int(vb.min()) - pad, 0), min(int(vb.max()) + pad + 1, h)
        if u1 <= u0 or v1 <= v0:
            continue
        # 4x4 supersampling of the marker and its white margin (anti-aliased edges)
        Hinv = np.linalg.inv(K @ np.column_stack([R[:, 0], R[:, 1], t]))
        uu, vv = np.meshgrid(np.arange(u0, u1, dtype=np.float64), np.arange(v0, v1, dtype=np.float64))
        acc = np.zeros(uu.shape, np.float32)
        cover = np.zeros(uu.shape, np.float32)
        offs = (np.arange(4) + 0.5) / 4 - 0.5
        for ou in offs:
            for ov in offs:
                su, sv = (uu + ou).ravel(), (vv + ov).ravel()
                if camera.distortion:  # the smooth ray maps, read between their pixels
                    m_u, m_v = su.astype(np.float32).reshape(uu.shape), sv.astype(np.float32).reshape(uu.shape)
                    sa = cv2.remap(a, m_u, m_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).ravel()
                    sb = cv2.remap(b, m_u, m_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).ravel()
                    su, sv = K[0, 0] * sa.astype(np.float64) + K[0, 2], K[1, 1] * sb.astype(np.float64) + K[1, 2]
                q = Hinv @ np.stack([su, sv, np.ones(uu.size)])
                X = (q[0] / q[2]).reshape(uu.shape)
                Y = (q[1] / q[2]).reshape(uu.shape)
                inm = (np.abs(X - xc) < s / 2 + mg) & (np.abs(Y - yc) < s / 2 + mg)
                ins = (np.abs(X - xc) < s / 2) & (np.abs(Y - yc) < s / 2)
                ci = np.clip(np.floor((X - (xc - s / 2)) / cell).astype(int), 0, 5)
                ri = np.clip(np.floor(((yc + s / 2) - Y) / cell).astype(int), 0, 5)
                val = np.where(ins, _to_linear(0.06 + 0.86 * bits[ri, ci]), float(_to_linear(0.92)))
                acc += np.where(inm, val, 0.0).astype(np.float32)
                cover += inm
        sub = img[v0:v1, u0:u1]
        frac = (cover / 16.0)[..., None]
        m = (cover > 0) & rim[v0:v1, u0:u1]
        mixed = (acc / np.maximum(cover, 1))[..., None] * frac + sub * (1 - frac)
        sub[m] = mixed[m]
    del xr, yr, xl, yl, dxw, dyw, dzw
    # lighting, vignetting, colour cast
    un = ((np.arange(w, dtype=np.float32) - cxp) / (w / 2))[None, :]
    vn = ((np.arange(h, dtype=np.float32) - cyp) / (w / 2))[:, None]
    g = rng.uniform(*camera.light_gradient)
    al = rng.uniform(0, 2 * math.pi)
    vig = rng.uniform(*camera.vignetting)
    rmax2 = 1.0 + (h / w) ** 2
    illum = rng.uniform(*camera.exposure) * (1 + g * (math.cos(al) * un + math.sin(al) * vn) / 1.2) \
        * (1 - vig * (un ** 2 + vn ** 2) / rmax2)
    cast = rng.uniform(*camera.white_balance, 3).astype(np.float32)
    img *= illum[..., None].astype(np.float32)
    img *= cast
    if camera.blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), camera.blur_px)
    # sensor noise in linear light (read noise + shot noise), then the sRGB tone curve
    noise = rng.standard_normal(img.shape, dtype=np.float32)
    img += noise * (camera.noise_dn / 255.0 * 0.3 + 0.02 * np.sqrt(np.maximum(img, 0)) * 0.3)
    out = (_to_srgb(img) * 255.0 + 0.5).astype(np.uint8)
    return RenderedPhoto(image=out[..., ::-1].copy(), pose=pose, markers=true_corners, y=yfine, x_b=xb_fine,
                         D=D_fine)


def _jpeg(img, quality, orientation=1):
    """JPEG bytes of a BGR image; an EXIF orientation tag other than 1 is written in an
    APP1 segment after the start of image (the pixels unchanged: the sensor's frame)."""
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    data = buf.tobytes()
    if int(orientation) == 1:
        return data
    if int(orientation) not in range(2, 9):
        raise ValueError(f"EXIF orientation must be 1..8, got {orientation}")
    import struct

    # little-endian TIFF: header, one IFD with one entry (0x0112 SHORT 1), no next IFD
    tiff = b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", 1) \
        + struct.pack("<HHIHH", 0x0112, 3, 1, int(orientation), 0) + struct.pack("<I", 0)
    body = b"Exif\x00\x00" + tiff
    app1 = b"\xff\xe1" + struct.pack(">H", len(body) + 2) + body
    return data[:2] + app1 + data[2:]


def _undistort(K, dist, u, v):
    """Distorted pixels (u, v) to ideal pinhole pixels of the same K (iterated)."""
    pts = np.column_stack([np.ravel(u), np.ravel(v)]).astype(np.float64).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 60, 1e-10)
    out = cv2.undistortPoints(pts, K, np.asarray(dist, float), None, None, K, crit).reshape(-1, 2)
    return out[:, 0].reshape(np.shape(u)), out[:, 1].reshape(np.shape(u))


def _project(K, dist, R, t, P):
    """Pixels (n, 2) of world points P (n, 3) through the lens (none if ``dist`` empty)."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, float))
    d = np.asarray(dist, float) if len(dist) else None
    q, _ = cv2.projectPoints(np.asarray(P, float).reshape(-1, 1, 3), rvec, np.asarray(t, float).reshape(3, 1), K, d)
    return q.reshape(-1, 2)


def _pixel_rays(K, dist, w, h, step=8):
    """Undistorted normalized ray (a, b) of every pixel, (h, w) float32 each: exact on a
    grid every ``step`` px, bicubic in between (the lens map is smooth), then polished
    per pixel by fixed-point iterations of the lens model."""
    gu = np.arange(0, w + step, step, dtype=np.float64)
    gv = np.arange(0, h + step, step, dtype=np.float64)
    U, V = np.meshgrid(gu, gv)
    iu, iv = _undistort(K, dist, U, V)
    ga = ((iu - K[0, 2]) / K[0, 0]).astype(np.float32)
    gb = ((iv - K[1, 2]) / K[1, 1]).astype(np.float32)
    mu = np.broadcast_to((np.arange(w, dtype=np.float32) / step)[None, :], (h, w))
    mv = np.broadcast_to((np.arange(h, dtype=np.float32) / step)[:, None], (h, w))
    mu, mv = np.ascontiguousarray(mu), np.ascontiguousarray(mv)
    a = cv2.remap(ga, mu, mv, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    b = cv2.remap(gb, mu, mv, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    del mu, mv
    # remap's map coordinates are fixed point (1/32 of a grid step): polish the estimate by
    # fixed-point iterations of the lens model, x = (x_d - tangential(x)) / radial(x)
    k1, k2, p1, p2, k3 = (float(c) for c in dist)
    xd = ((np.arange(w, dtype=np.float32) - float(K[0, 2])) / float(K[0, 0]))[None, :]
    yd = ((np.arange(h, dtype=np.float32) - float(K[1, 2])) / float(K[1, 1]))[:, None]
    for _ in range(6):
        r2 = a * a + b * b
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        ab = a * b
        a_new = (xd - (2 * p1 * ab + p2 * (r2 + 2 * a * a))) / rad
        b = (yd - (p1 * (r2 + 2 * b * b) + 2 * p2 * ab)) / rad
        a = a_new
        del r2, rad, ab, a_new
    return a, b


def render_layers(field, scene, *, seed, n_layers=22, z=None, S=None, x0=30.0, camera: Camera | None = None,
                  rig: Rig | None = None, progress=False, smear=0.6) -> RenderedLayers:
    """Photographs of the excavated layers of a sheared cell, with ground truth.

    Parameters
    ----------
    field : xarray.Dataset
        True D(y, z) (:mod:`granmri.fields`).
    scene : model.Scene
        Materials (sizes, colours) and geometry.
    seed : int
    n_layers : int
        Number of layers (20-25 in the paper); ignored if ``z`` is given.
    z : sequence of float, optional
        Layer heights, mm, in excavation order (default: :func:`layer_heights`, unevenly
        spaced, at least 1 mm apart, top first).
    S : float, optional
        Total shear, mm (default: uniform in 50..60 mm).
    x0 : float
        Stripe boundary before shear, mm.
    camera : Camera, optional
    rig : Rig, optional
        Default :func:`default_rig`.

    Returns
    -------
    RenderedLayers
        ``photos`` (JPEG files, quality ``camera.jpeg_quality``, excavation order),
        ``layers`` (``photo`` file name, ``z_mm``, ``S_mm``) and ``truth``
        (:class:`ExcavationTruth`).
    """
    camera = camera or Camera()
    rig = rig or default_rig(scene, camera)
    rng = np.random.default_rng(seed)
    zs = np.asarray(z, float) if z is not None else layer_heights(rng, n_layers, scene.height)
    Sv = float(S) if S is not None else float(np.round(rng.uniform(50.0, 60.0), 1))
    names = [f"layer_{i + 1:02d}.jpg" for i in range(len(zs))]
    photos, bnd, mk, poses = [], [], [], []
    it = range(len(zs))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="rendering layers", unit="photo")
    corners_mm = rig.corners()
    for i in it:
        ph = render_photo(field, scene, float(zs[i]), Sv, rng=rng, camera=camera, rig=rig, x0=x0,
                          salt=seed * 1000 + i, smear=smear)
        photos.append(_jpeg(ph.image, camera.jpeg_quality, camera.orientations[i % len(camera.orientations)]))
        bnd.append(pd.DataFrame({"photo": names[i], "z_mm": zs[i], "y_mm": ph.y, "x_b_mm": ph.x_b, "D": ph.D}))
        for mid, c in ph.markers.items():
            for k in range(4):
                mk.append({"photo": names[i], "id": mid, "corner": k, "u_px": c[k, 0], "v_px": c[k, 1],
                           "x_mm": corners_mm[mid][k, 0], "y_mm": corners_mm[mid][k, 1]})
        R, t, pinfo = ph.pose.R, ph.pose.t, ph.pose.info()
        del ph  # the full-size image
        rvec, _ = cv2.Rodrigues(R)
        poses.append({"photo": names[i], "z_mm": zs[i], **{k: round(v, 4) for k, v in pinfo.items()},
                      "rvec": json.dumps(np.round(rvec.ravel(), 8).tolist()),
                      "tvec_mm": json.dumps(np.round(t, 6).tolist())})
    layers = pd.DataFrame({"photo": names, "z_mm": zs, "S_mm": Sv})
    truth = ExcavationTruth(field=field, rig=rig, x0=float(x0), S=Sv, boundaries=pd.concat(bnd, ignore_index=True),
                            markers=pd.DataFrame(mk), poses=pd.DataFrame(poses))
    return RenderedLayers(photos=photos, layers=layers, truth=truth)


@dataclass(frozen=True, eq=False)
class RenderedBoards:
    """Result of :func:`render_board_photos`.

    Attributes
    ----------
    photos : list of bytes
        JPEG files.
    names : list of str
        File names (``board_NN.jpg``).
    corners : list of numpy.ndarray
        True corner pixels per photo, (n, 2), in the order of
        :meth:`granmri.excavation.Board.object_points`.
    poses : pandas.DataFrame
        ``photo``, ``tilt_deg``, ``distance_mm``, ``rvec``, ``tvec_mm`` (board frame to
        camera).
    camera : Camera
    board : granmri.excavation.Board
    """

    photos: list[bytes]
    names: list[str]
    corners: list[np.ndarray]
    poses: pd.DataFrame
    camera: Camera
    board: object


def render_board_photos(camera: Camera, board, *, seed, n=12, tilt_deg=(10.0, 45.0), fill=(0.45, 0.8),
                        tries=4000) -> RenderedBoards:
    """Photos of a flat calibration board taken with ``camera`` (its lens, blur, noise,
    vignetting, exposure, JPEG and EXIF orientation tags), the calibration set of the
    camera that takes the layer photos.

    The board (:class:`granmri.excavation.Board`, printed on white paper with a margin
    of one square, on a grey table) is placed at a random position in the picture, tilted
    by ``tilt_deg`` about a random axis and rolled at random, at a distance at which it
    spans ``fill`` of the picture's width; every corner stays in the picture.  Each pixel
    is the average of 2x2 samples of the board's picture through the lens.

    Parameters
    ----------
    camera : Camera
    board : granmri.excavation.Board or str
    seed : int
    n : int
        Number of photos.
    tilt_deg, fill : tuple of float
        Ranges of the board's tilt (degrees) and of its width over the picture's width.
    tries : int
        Random placements drawn per photo before giving up (400 gave up on render seed 0
        of a 7x5 board on 720 x 480 photos; a seed that succeeds draws the same photos).

    Returns
    -------
    RenderedBoards
    """
    from granmri.excavation import parse_board

    board = parse_board(board) if isinstance(board, str) else board
    rng = np.random.default_rng(seed)
    w, h = camera.image_size
    K = camera.matrix()
    f = camera.focal_px
    if camera.distortion:
        a, b = _pixel_rays(K, camera.distortion, w, h)
    else:
        a = np.broadcast_to(((np.arange(w, dtype=np.float32) - K[0, 2]) / f)[None, :], (h, w))
        b = np.broadcast_to(((np.arange(h, dtype=np.float32) - K[1, 2]) / f)[:, None], (h, w))
    BW, BH = board.size_mm
    m = board.square  # white paper margin
    obj = board.object_points()
    outline = np.array([[-m, -m, 0], [BW + m, -m, 0], [BW + m, BH + m, 0], [-m, BH + m, 0]], float)
    photos, names, corners, poses = [], [], [], []
    for i in range(n):
        for _ in range(tries):
            tilt = math.radians(rng.uniform(*tilt_deg))
            ax = rng.uniform(0, 2 * math.pi)
            roll = rng.uniform(0, 2 * math.pi)
            Rt, _ = cv2.Rodrigues(np.array([math.cos(ax), math.sin(ax), 0.0]) * tilt)
            Rr, _ = cv2.Rodrigues(np.array([0.0, 0.0, roll]))
            R = Rt @ Rr
            dist = f * max(BW, BH) / (rng.uniform(*fill) * w)
            target = np.array([rng.uniform(-0.35, 0.35) * w / f, rng.uniform(-0.35, 0.35) * h / f, 1.0])
            t = dist * target - R @ np.array([BW / 2, BH / 2, 0.0])
            pts = np.vstack([obj, outline[:, :3]])
            if np.any((R @ pts.T + t[:, None])[2] <= 0.1 * dist):
                continue
            uv = _project(K, camera.distortion, R, t, pts)
            if (uv[:, 0].min() > 0.02 * w and uv[:, 0].max() < 0.98 * w and uv[:, 1].min() > 0.02 * h
                    and uv[:, 1].max() < 0.98 * h):
                break
        else:
            raise ValueError("render_board_photos: no board placement fits the picture; a smaller board?")
        # pixel footprint on the board -> texture resolution (2 texels per pixel)
        tex = board.texture(max(8, int(round(2.0 * f / dist * board.square)))).astype(np.float32) / 255.0
        ppm = tex.shape[1] / BW  # texels per mm (an integer number per square)
        tex = _to_linear(0.06 + 0.84 * tex)
        nrm = [float(v) for v in R[:, 2]]  # Python floats keep the float32 arrays float32
        c = float(R[:, 2] @ t)
        acc = np.zeros((h, w), np.float32)
        Rt_ = R.T.astype(np.float32)
        tt = t.astype(np.float32)
        for ou in (-0.25, 0.25):
            for ov in (-0.25, 0.25):
                # sample rays a quarter pixel off the centre (the ray maps are smooth)
                aa = a + np.float32(ou / f)
                bb = b + np.float32(ov / f)
                den = nrm[0] * aa + nrm[1] * bb + nrm[2]
                with np.errstate(divide="ignore", invalid="ignore"):
                    sc = np.float32(c) / den
                X0, X1, X2 = sc * aa - tt[0], sc * bb - tt[1], sc - tt[2]
                bx = Rt_[0, 0] * X0 + Rt_[0, 1] * X1 + Rt_[0, 2] * X2
                by = Rt_[1, 0] * X0 + Rt_[1, 1] * X1 + Rt_[1, 2] * X2
                del X0, X1, X2, aa, bb, den
                val = cv2.remap(tex, (bx * ppm - 0.5).astype(np.float32), (by * ppm - 0.5).astype(np.float32),
                                cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
                paper = (bx >= -m) & (bx <= BW + m) & (by >= -m) & (by <= BH + m) & (sc > 0)
                onboard = (bx >= 0) & (bx <= BW) & (by >= 0) & (by <= BH)
                val = np.where(onboard, val, np.float32(_to_linear(0.90)))
                acc += np.where(paper, val, np.float32(_to_linear(0.30)))
                del bx, by, val, paper, onboard, sc
        img = np.repeat((acc / 4)[..., None], 3, axis=2)
        del acc
        un = ((np.arange(w, dtype=np.float32) - K[0, 2]) / (w / 2))[None, :]
        vn = ((np.arange(h, dtype=np.float32) - K[1, 2]) / (w / 2))[:, None]
        g = rng.uniform(*camera.light_gradient)
        al = rng.uniform(0, 2 * math.pi)
        vig = rng.uniform(*camera.vignetting)
        illum = rng.uniform(*camera.exposure) * (1 + g * (math.cos(al) * un + math.sin(al) * vn) / 1.2) \
            * (1 - vig * (un ** 2 + vn ** 2) / (1.0 + (h / w) ** 2))
        img *= illum[..., None].astype(np.float32)
        img *= rng.uniform(*camera.white_balance, 3).astype(np.float32)
        if camera.blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), camera.blur_px)
        noise = rng.standard_normal(img.shape, dtype=np.float32)
        img += noise * (camera.noise_dn / 255.0 * 0.3 + 0.02 * np.sqrt(np.maximum(img, 0)) * 0.3)
        del noise
        out = (_to_srgb(img) * 255.0 + 0.5).astype(np.uint8)[..., ::-1]
        del img
        name = f"board_{i + 1:02d}.jpg"
        photos.append(_jpeg(np.ascontiguousarray(out), camera.jpeg_quality,
                            camera.orientations[i % len(camera.orientations)]))
        names.append(name)
        corners.append(_project(K, camera.distortion, R, t, obj))
        rvec, _ = cv2.Rodrigues(R)
        poses.append({"photo": name, "tilt_deg": round(math.degrees(tilt), 3), "distance_mm": round(dist, 3),
                      "rvec": json.dumps(np.round(rvec.ravel(), 8).tolist()),
                      "tvec_mm": json.dumps(np.round(t, 6).tolist())})
    return RenderedBoards(photos=photos, names=names, corners=corners, poses=pd.DataFrame(poses), camera=camera,
                          board=board)


def _write_bytes(path, data):
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def _write_csv(path, df):
    atomic_write(path, lambda tmp: df.to_csv(tmp, index=False, float_format="%.6g"))


def make_dataset(field, scene, out, *, seed, n_layers=22, camera: Camera | None = None, x0=30.0, S=None,
                 preview=True, progress=False) -> str:
    """Render an excavation dataset folder.

    Layout of ``out``::

        photos/layer_NN.jpg     the layer photos, excavation order (top first), JPEG q85
        layers.csv              photo, z_mm, S_mm  (photo relative to photos/)
        rig.json                marker layout on the rim and camera calibration
        truth/field.nc          the true D(y, z)
        truth/boundaries.csv    photo, z_mm, y_mm, x_b_mm, D  (true boundary per layer)
        truth/markers_px.csv    true marker corner pixels per photo
        truth/poses.csv         camera placement per photo
        truth/params.json       seed, x0, S, camera
        preview.png             sample photos and the true field with the layer heights

    Analyse it with ``pipelines/analyze_excavation.py out/photos out/layers.csv -o RESULT/``.

    Returns
    -------
    str
        A one-line summary.
    """
    out = Path(out)
    camera = camera or Camera()
    rendered = render_layers(field, scene, seed=seed, n_layers=n_layers, camera=camera, x0=x0, S=S,
                             progress=progress)
    photos, layers, truth = rendered.photos, rendered.layers, rendered.truth
    for name, data in zip(layers["photo"], photos):
        _write_bytes(out / "photos" / name, data)
    _write_csv(out / "layers.csv", layers)
    save_rig(truth.rig, out / "rig.json")
    save_field(field, out / "truth" / "field.nc")
    _write_csv(out / "truth" / "boundaries.csv", truth.boundaries)
    _write_csv(out / "truth" / "markers_px.csv", truth.markers)
    _write_csv(out / "truth" / "poses.csv", truth.poses)
    params = {"seed": int(seed), "n_layers": int(len(layers)), "x0_mm": truth.x0, "S_mm": truth.S,
              "scene": scene.name, "camera": {k: (list(v) if isinstance(v, tuple) else v)
                                              for k, v in camera.__dict__.items()},
              "field_source": field.attrs.get("source", "")}
    write_text(out / "truth" / "params.json", json.dumps(params, indent=1))
    if preview:
        _preview(out / "preview.png", photos, layers, truth, scene)
    size = sum(len(p) for p in photos) / 1e6
    return (f"{len(layers)} layers z = {layers['z_mm'].min():.2f}..{layers['z_mm'].max():.2f} mm, "
            f"S = {truth.S:.1f} mm, {camera.image_size[0]}x{camera.image_size[1]} px JPEG q{camera.jpeg_quality} "
            f"({size:.1f} MB), seed {seed}")


def read_truth(folder) -> ExcavationTruth:
    """The truth of a dataset written by :func:`make_dataset`, read back from ``folder``.

    Returns
    -------
    ExcavationTruth
        As :func:`render_layers` returns it (for :func:`score`; the CSV files keep 6
        significant digits).
    """
    from granmri.excavation import load_rig
    from granmri.fields import load_field

    folder = Path(folder)
    t = folder / "truth"
    params = json.loads((t / "params.json").read_text())
    return ExcavationTruth(field=load_field(t / "field.nc"), rig=load_rig(folder / "rig.json"),
                           x0=float(params["x0_mm"]), S=float(params["S_mm"]),
                           boundaries=pd.read_csv(t / "boundaries.csv"), markers=pd.read_csv(t / "markers_px.csv"),
                           poses=pd.read_csv(t / "poses.csv"))


def _preview(path, photos, layers, truth, scene):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from granmri.fields import plot_field

    n = len(photos)
    pick = sorted(set([0, n // 3, 2 * n // 3, n - 1]))
    fig = plt.figure(figsize=(13, 7))
    for k, i in enumerate(pick):
        ax = fig.add_subplot(2, 3, k + 1 if k < 2 else k + 2)
        img = cv2.imdecode(np.frombuffer(photos[i], np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
        ax.imshow(img)
        ax.set_title(f"{layers['photo'][i]}: z = {layers['z_mm'][i]:.2f} mm", fontsize=9)
        ax.set_axis_off()
    ax = fig.add_subplot(1, 3, 3)
    plot_field(truth.field, ax=ax, scene=scene, title=f"true D(y,z), S = {truth.S:.1f} mm")
    for zz in layers["z_mm"]:
        ax.axhline(zz, color="r", lw=0.5, alpha=0.7)
    ax.text(0.02, 0.98, "red: layer heights", transform=ax.transAxes, va="top", color="r", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=90)
    plt.close(fig)
    _write_bytes(path, buf.getvalue())


def score(result, truth: ExcavationTruth, *, grid=0.5) -> ExcavationScore:
    """Errors of an :func:`granmri.excavation.analyze` result against the truth.

    Parameters
    ----------
    result : granmri.excavation.ExcavationResult
    truth : ExcavationTruth
        From :func:`render_layers` or :func:`read_truth`.
    grid : granmri.fields.Grid or float
        The analysis's grid (its y cells are the bins the truth is averaged in).

    Returns
    -------
    ExcavationScore
        Per-layer errors and their summary.
    """
    from granmri.excavation import layer_zones, plane_homography, undistort_px
    from granmri.fields import field_rms_difference

    grid = Grid.of(grid)
    dy = grid.step("y")
    rig = truth.rig
    tb = truth.boundaries
    tm = truth.markers
    rows = []
    W = rig.width
    edges = grid.edges("y", (0.0, W))
    for i, lay in result.layers.reset_index(drop=True).iterrows():
        photo = Path(str(lay["photo"])).name
        rect = result.rectified[i]
        prof = result.profiles[i]
        b = tb[tb["photo"] == photo]
        Dt_rows = np.interp(prof["y"], b["y_mm"], b["D"])
        d_rows = prof["D"].to_numpy() - Dt_rows
        binned = result.binned[i]
        # the measurement averages the rows of a bin: compare with the bin-averaged truth
        yb, Db = b["y_mm"].to_numpy(float), b["D"].to_numpy(float)
        idx = np.digitize(yb, edges) - 1
        okb = (idx >= 0) & (idx < len(edges) - 1)
        cnt = np.bincount(idx[okb], minlength=len(edges) - 1)
        Dt_bins = np.bincount(idx[okb], weights=Db[okb], minlength=len(edges) - 1) / np.maximum(cnt, 1)
        Dt_bins = np.where(cnt > 0, Dt_bins, np.interp(binned["y"], yb, Db))
        d_bins = binned["D"].to_numpy() - Dt_bins
        # true error at the markers
        m = tm[tm["photo"] == photo]
        merr = np.nan
        if len(m) and rect.pose:
            rvec, tvec = rect.pose
            # the analysis's own camera (a calibrated one may differ from the truth)
            arig = result.rig
            shape = rect.image_shape if rect.image_shape[0] else (arig.image_size[1], arig.image_size[0])
            K = arig.camera_matrix(shape)
            H0 = plane_homography(K, np.asarray(rvec, float), np.asarray(tvec, float), 0.0)
            uv = m[["u_px", "v_px"]].to_numpy(float).reshape(-1, 1, 2)
            if arig.has_distortion:
                uv = undistort_px(uv, K, arig.distortion_coeffs()).reshape(-1, 1, 2)
            xy = cv2.perspectiveTransform(uv, np.linalg.inv(H0)).reshape(-1, 2)
            merr = float(np.max(np.hypot(xy[:, 0] - m["x_mm"], xy[:, 1] - m["y_mm"])))
        # zone centres: the same fits on the true profile
        # fitted on the same bins as the measurement (where the layer was seen)
        Dt_seen = np.where(np.isfinite(binned["D"].to_numpy()), Dt_bins, np.nan)
        tz = layer_zones(pd.DataFrame({"y": binned["y"], "D": Dt_seen, "D_sem": binned["D_sem"]}), width=W)
        ez = result.zones[i]
        zerr = np.nan
        seen = binned["y"].to_numpy()[np.isfinite(binned["D"].to_numpy())]
        lo_seen, hi_seen = (seen.min(), seen.max()) if seen.size else (np.inf, -np.inf)
        # a step is scored if both its sides were seen: its centre at least one erf width
        # (and one bin) inside the seen part of the layer; a step against a wall, or hidden
        # behind one, has only its upper part in view and an ill-conditioned fit
        margin = np.maximum(tz["width"].abs().fillna(0.0), dy)
        inside = tz["ok"] & (tz["center"] > lo_seen + margin) & (tz["center"] < hi_seen - margin)
        n_edge = int((tz["ok"] & ~inside).sum())
        tz = tz[inside]
        parts = ",".join(tz["part"])
        if len(tz):
            e = []
            for _, tr in tz.iterrows():
                er = ez[ez["part"] == tr["part"]]
                e.append(abs(float(er["center"].iloc[0]) - tr["center"]) if len(er) and er["ok"].iloc[0] else np.inf)
            zerr = float(max(e))
        rows.append({"photo": photo, "z_mm": float(lay["z_mm"]), "marker_err_max_mm": merr,
                     "D_rms_rows": float(np.sqrt(np.nanmean(d_rows ** 2))),
                     "D_rms": float(np.sqrt(np.nanmean(d_bins ** 2))), "D_bias": float(np.nanmean(d_bins)),
                     "n_bins": int(np.isfinite(d_bins).sum()), "zone_err_mm": zerr, "zone_parts": parts,
                     "zones_at_wall": n_edge})
    per = pd.DataFrame(rows)
    fd = field_rms_difference(result.field, truth.field)
    frms, ncell = fd.rms, fd.n_cells
    return ExcavationScore(
        per_layer=per, marker_err_max_mm=float(per["marker_err_max_mm"].max()), D_rms_max=float(per["D_rms"].max()),
        D_rms_mean=float(per["D_rms"].mean()),
        zone_err_max_mm=float(np.nanmax(per["zone_err_mm"])) if per["zone_err_mm"].notna().any() else float("nan"),
        field_rms=frms, field_cells=ncell, zones_scored=int(sum(len(p.split(",")) for p in per["zone_parts"] if p)),
        zones_at_wall=int(per["zones_at_wall"].sum()))
