"""Reading a layer photo (:func:`read_photo`: EXIF orientation applied) and refusing
grey-scale ones (:func:`check_colour`), since the colour classes need colour."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from granmri.excavation.rig import ExcavationError

__all__ = ["read_photo", "check_colour"]


def read_photo(path, *, sensor_frame=False) -> np.ndarray:
    """Read a colour photo as a BGR uint8 array, with its EXIF orientation applied.

    Parameters
    ----------
    path : str or Path
    sensor_frame : bool
        Return the pixels as the sensor recorded them, ignoring the EXIF orientation tag
        (a phone held upright stores a landscape array and a "rotate 90" tag).  The lens
        calibration (principal point, distortion) belongs to the sensor's frame, so the
        geometry (:func:`analyze`, :func:`calibrate_camera`) reads photos this way
        (:func:`analyze` falls back to the displayed frame when only that one fits the
        calibrated size); a photo whose pixels were rotated by software without a tag
        has lost that frame.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ExcavationError
        If it is not an image, a truncated JPEG or grey-scale (all channels equal).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such photo")
    _check_complete_jpeg(p)
    flags = cv2.IMREAD_COLOR | (cv2.IMREAD_IGNORE_ORIENTATION if sensor_frame else 0)
    img = cv2.imread(str(p), flags)  # applies the EXIF orientation unless told not to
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


def _check_complete_jpeg(p):
    """Refuse a truncated JPEG (no end-of-image marker near its end): OpenCV would decode
    it with the missing part grey, and the markers or boundaries there would be lost."""
    with open(p, "rb") as fh:
        if fh.read(2) != b"\xff\xd8":
            return  # not a JPEG
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - 4096))
        tail = fh.read()
    if b"\xff\xd9" not in tail:
        raise ExcavationError(f"{p}: truncated JPEG (no end-of-image marker; {size} bytes); "
                              "copy the photo again from the camera")
