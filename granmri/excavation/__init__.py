"""Excavation photography: layer photos -> boundary curves x_b(y) -> D(y) -> D(y, z).

The cell is filled with colour-marked material: two colours per material, laid in
stripes across the cell so that the colour changes along x at ``x0`` (the *upstream*
colour, side 0, for x < x0; the *downstream* colour, side 1, beyond).  After a shear of
``S`` mm the colour boundary at height z lies at ``x_b(y) = x0 + S * D(y, z)``.  The
material is vacuumed away layer by layer and each exposed layer is photographed from
above.  This package turns each photo into x_b(y) and D(y), and stitches the layers into
a field D(y, z) (:mod:`granmri.fields`).

Steps (each a public function, a module per step):

* :func:`load_rig` / :func:`save_rig` (``rig``) -- the marker layout and the camera
  (intrinsics and lens distortion).
* :func:`calibrate_camera` / :func:`apply_calibration` (``calibration``) -- the camera's
  intrinsics and distortion from photos of a chessboard or ChArUco board;
  :func:`lens_check` -- does a photo set show a distortion the rig does not describe?
* :func:`read_layers` (``layers``) -- the layer table (photo file, height ``z_mm``,
  shear ``S_mm``), checked: missing photos, heights repeated or out of order are errors
  naming the line.
* :func:`read_photo` (``photos``) -- a colour photo (EXIF orientation applied, or the
  sensor's frame for the geometry; grey-scale photos are refused, since the colour
  classes need colour).
* :func:`rectify` (``rectify``) -- find the ArUco markers, estimate the camera pose, and
  resample the photo onto a grid in cell coordinates (mm) at the *layer's* height (the
  markers sit on the rim; why and how the layer's depth is corrected is told there).
* :func:`learn_palette` / :func:`classify` (``colours``) -- label each pixel by colour
  class.
* :func:`layer_profile` (``profiles``) -- x_b(y) per image row at sub-grain accuracy,
  D(y) and its uncertainty; :func:`bin_profile` and :func:`layer_zones` (erf fits of the
  zone centre).
* :func:`stitch` (``stitch``) -- D(y, z) on a :class:`granmri.fields.Grid`,
  interpolated between layers only.
* :func:`analyze` (``analysis``) -- all of it for a folder of photos.

Lengths are mm; the rectified pixel size is ``pixel_size`` (mm per pixel).
"""

from granmri.excavation.analysis import ExcavationResult, analyze
from granmri.excavation.calibration import (Board, CameraCalibration, LensCheck, apply_calibration, calibrate_camera,
                                            find_board, lens_check, parse_board)
from granmri.excavation.colours import (SIDE_DOWN, SIDE_NONE, SIDE_UP, Chromaticity, Classification, Palette,
                                        chromaticity, classify, learn_palette, linearize)
from granmri.excavation.layers import read_layers
from granmri.excavation.photos import check_colour, read_photo
from granmri.excavation.profiles import bin_profile, estimate_shear, estimate_x0, layer_profile, layer_zones
from granmri.excavation.rectify import (Rectified, distort_px, find_markers, local_scale, plane_homography, rectify,
                                        rim_bows, undistort_px)
from granmri.excavation.rig import ExcavationError, Rig, load_rig, save_rig
from granmri.excavation.stitch import stitch

__all__ = [
    "ExcavationError",
    "Rig",
    "Rectified",
    "Palette",
    "Classification",
    "Chromaticity",
    "ExcavationResult",
    "SIDE_UP",
    "SIDE_DOWN",
    "SIDE_NONE",
    "load_rig",
    "save_rig",
    "read_layers",
    "read_photo",
    "check_colour",
    "find_markers",
    "plane_homography",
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
    "Board",
    "CameraCalibration",
    "LensCheck",
    "parse_board",
    "find_board",
    "calibrate_camera",
    "apply_calibration",
    "lens_check",
    "undistort_px",
    "distort_px",
    "rim_bows",
    "local_scale",
]
