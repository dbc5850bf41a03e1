"""The excavation rig: the ArUco marker layout on the cell rim and the calibrated camera
(:class:`Rig`, read and written as JSON by :func:`load_rig` / :func:`save_rig`), and
:class:`ExcavationError`, the error of every bad excavation input.

The camera is a pinhole (fx, fy, cx, cy) with, optionally, OpenCV's lens distortion
(k1, k2, p1, p2, k3: radial and tangential coefficients in *normalized* image
coordinates, so they do not change when the photo is scaled), as
``pipelines/calibrate_camera.py`` measures it.  A rig file without ``distortion`` is a
distortion-free pinhole, exactly as before distortion was supported; a key the rig does
not know is an error (it is never dropped)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from granmri.report import read_document, write_text

__all__ = ["ExcavationError", "Rig", "load_rig", "save_rig"]


_RIG_KEYS = ("width", "rim_z", "markers", "marker_size", "camera", "image_size", "x_range", "dictionary",
             "distortion", "calibration")


class ExcavationError(ValueError):
    """Bad excavation input (photo, layer table, rig); the message names the file."""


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
    distortion : tuple of float
        Lens distortion (k1, k2, p1, p2, k3) in OpenCV's model, dimensionless (normalized
        image coordinates); empty: none (a pinhole; four values are read with k3 = 0).
    calibration : dict, optional
        How the camera was calibrated (board, photos used, reprojection error in px, the
        calibration's image size, k3 fixed or not), as :func:`apply_calibration` records
        it; kept and reported, not used in the geometry.
    """

    width: float
    rim_z: float
    markers: tuple[tuple[int, float, float], ...]
    marker_size: float
    camera: tuple[float, float, float, float]
    image_size: tuple[int, int]
    x_range: tuple[float, float] = (0.0, 120.0)
    dictionary: str = "DICT_4X4_50"
    distortion: tuple[float, ...] = ()
    calibration: dict | None = field(default=None, hash=False)

    def __post_init__(self):
        if not (self.width > 0 and math.isfinite(self.width)):
            raise ExcavationError(f"rig: 'width' must be a positive number of mm, got {self.width}")
        if len(self.markers) < 3:
            raise ExcavationError("rig: 'markers' needs at least 3 markers")
        if len(self.camera) != 4 or not all(c > 0 for c in self.camera[:2]):
            raise ExcavationError(f"rig: 'camera' must be [fx, fy, cx, cy] in px with positive focal lengths, got "
                                  f"{list(self.camera)} (lens distortion goes in 'distortion': [k1, k2, p1, p2, k3])")
        if self.x_range[1] <= self.x_range[0]:
            raise ExcavationError(f"rig: 'x_range' must be increasing, got {list(self.x_range)}")
        if not hasattr(cv2.aruco, self.dictionary):
            raise ExcavationError(f"rig: unknown ArUco dictionary {self.dictionary!r}")
        if len(self.image_size) != 2 or not all(int(v) > 0 for v in self.image_size):
            raise ExcavationError(f"rig: 'image_size' must be [width, height] in px, got {list(self.image_size)}")
        dist = tuple(float(c) for c in self.distortion)
        if len(dist) == 4:
            dist = dist + (0.0,)
        if len(dist) not in (0, 5) or not all(math.isfinite(c) for c in dist):
            raise ExcavationError("rig: 'distortion' must be [k1, k2, p1, p2] or [k1, k2, p1, p2, k3] "
                                  f"(finite, normalized image coordinates), got {list(self.distortion)}")
        object.__setattr__(self, "distortion", dist)
        if self.calibration is not None and not isinstance(self.calibration, dict):
            raise ExcavationError(f"rig: 'calibration' must be an object, got {self.calibration!r}")
        if dist:
            self._check_monotonic()

    def _check_monotonic(self):
        """Refuse a radial distortion that folds back inside the calibrated photo (the
        model r_d = r (1 + k1 r^2 + k2 r^4 + k3 r^6) must grow with r out to the
        photo's corners, else points cannot be undistorted uniquely)."""
        k1, k2, _, _, k3 = self.distortion
        fx, fy, cx, cy = self.camera
        W0, H0 = self.image_size
        rd_max = max(math.hypot((u - cx) / fx, (v - cy) / fy) for u in (-0.5, W0 - 0.5) for v in (-0.5, H0 - 0.5))
        r = np.linspace(0.0, 1.5 * rd_max + 0.05, 400)
        rd = r * (1 + k1 * r ** 2 + k2 * r ** 4 + k3 * r ** 6)
        d = 1 + 3 * k1 * r ** 2 + 5 * k2 * r ** 4 + 7 * k3 * r ** 6
        reach = rd >= rd_max
        end = int(np.argmax(reach)) if reach.any() else len(r)
        if not reach.any() or np.any(d[:end + 1] <= 0):
            raise ExcavationError(
                f"rig: 'distortion' {list(self.distortion)} folds the image back before the photo's corner "
                f"(normalized radius {rd_max:.3f}); not a lens this camera can have: recalibrate")

    @property
    def has_distortion(self) -> bool:
        """True if the rig gives a lens distortion (even one of zeros)."""
        return bool(self.distortion)

    def distortion_coeffs(self):
        """OpenCV's distortion vector (k1, k2, p1, p2, k3), or None for a pinhole.  The
        coefficients are in normalized coordinates: the same for every photo size."""
        return np.array(self.distortion, dtype=float) if self.distortion else None

    def corners(self) -> dict:
        """Marker corners on the rim plane: {id: (4, 2) array of (x, y) mm} in ArUco order
        (top-left, top-right, bottom-right, bottom-left of the marker image)."""
        h = self.marker_size / 2
        out = {}
        for mid, xc, yc in self.markers:
            out[int(mid)] = np.array([[xc - h, yc + h], [xc + h, yc + h],
                                      [xc + h, yc - h], [xc - h, yc - h]], dtype=float)
        return out

    def fits(self, shape) -> bool:
        """True if a photo of array ``shape`` (rows, cols) is a uniform scale of the
        calibrated image size (so :meth:`camera_matrix` accepts it)."""
        h, w = shape[:2]
        W0, H0 = self.image_size
        sx, sy = w / W0, h / H0
        return abs(sx - sy) <= 0.01 * max(sx, sy)

    def camera_matrix(self, shape=None) -> np.ndarray:
        """The 3x3 intrinsic matrix, scaled to a photo of array ``shape`` (rows, cols).

        Only K scales with the photo; the distortion coefficients
        (:meth:`distortion_coeffs`) are in normalized coordinates and do not.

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
        if not self.fits(shape):
            raise ExcavationError(
                f"photo is {w}x{h} px but the camera was calibrated for {W0}x{H0} px "
                "(not a uniform scale; a photo rotated without an EXIF tag?)")
        s = 0.5 * (sx + sy)
        # pixel centres at integers: u' + 0.5 = s (u + 0.5)
        return np.array([[fx * s, 0.0, (cx + 0.5) * s - 0.5],
                         [0.0, fy * s, (cy + 0.5) * s - 0.5], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        """The rig as a JSON-ready dict (``distortion`` and ``calibration`` only if set, so
        a pinhole rig is written as before)."""
        d = {"width": self.width, "rim_z": self.rim_z,
             "markers": [[int(m), float(x), float(y)] for m, x, y in self.markers],
             "marker_size": self.marker_size, "camera": list(self.camera),
             "image_size": list(self.image_size), "x_range": list(self.x_range),
             "dictionary": self.dictionary}
        if self.distortion:
            d["distortion"] = list(self.distortion)
        if self.calibration is not None:
            d["calibration"] = dict(self.calibration)
        return d

    @classmethod
    def from_dict(cls, d, *, source="rig"):
        """A rig from a dict (:meth:`to_dict`); a missing required key or an unknown key is
        an :class:`ExcavationError` naming ``source``."""
        if not isinstance(d, dict):
            raise ExcavationError(f"{source}: a rig must be a JSON object, got {type(d).__name__}")
        need = ("width", "rim_z", "markers", "marker_size", "camera", "image_size")
        for k in need:
            if k not in d:
                raise ExcavationError(f"{source}: missing key {k!r}")
        unknown = sorted(set(d) - set(_RIG_KEYS))
        if unknown:
            raise ExcavationError(f"{source}: unknown key(s) {unknown}; a rig has {list(_RIG_KEYS)}")
        try:
            return cls(width=float(d["width"]), rim_z=float(d["rim_z"]),
                       markers=tuple((int(m[0]), float(m[1]), float(m[2])) for m in d["markers"]),
                       marker_size=float(d["marker_size"]),
                       camera=tuple(float(c) for c in d["camera"]),
                       image_size=tuple(int(c) for c in d["image_size"]),
                       x_range=tuple(float(c) for c in d.get("x_range", (0.0, 120.0))),
                       dictionary=str(d.get("dictionary", "DICT_4X4_50")),
                       distortion=tuple(float(c) for c in d.get("distortion", ())),
                       calibration=d.get("calibration"))
        except ExcavationError as exc:
            raise ExcavationError(str(exc).replace("rig:", f"{source}:", 1)) from None
        except (TypeError, ValueError, IndexError) as exc:
            raise ExcavationError(f"{source}: {exc}") from None


def load_rig(path) -> Rig:
    """Read a rig (marker layout + camera calibration) from a JSON file."""
    d = read_document(path, "json", ExcavationError, "no such rig file (marker layout and camera calibration)")
    return Rig.from_dict(d, source=str(path))


def save_rig(rig: Rig, path):
    """Write a rig as JSON (atomically)."""
    return write_text(path, json.dumps(rig.to_dict(), indent=1))
