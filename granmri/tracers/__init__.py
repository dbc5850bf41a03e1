"""Tracer location and linking for MRI scans of a sheared granular cell.

One module per stage:

* :mod:`granmri.tracers.location` -- :func:`locate`: tracer centres in one 2-D image
  to sub-pixel accuracy, from the spots' measured profile (:class:`SpotProfile`,
  :func:`measure_profile`, :func:`disc_profile`; lengths in pixels, ``diameter_px``);
* :mod:`granmri.tracers.scan` -- :func:`locate_scan`: one row per seed of one scan,
  merged across its slices, with the height from the partial-volume profile
  (:func:`slab_mass_model`);
* :mod:`granmri.tracers.predict` -- the displacement prediction of the linker
  (:func:`vote_table`, :func:`predict_table`, :class:`DisplacementTable`,
  :func:`fill_table`, :func:`table_interpolator`);
* :mod:`granmri.tracers.linking` -- :func:`link`: tracers linked between successive
  scans (:class:`LinkResult`, :class:`LinkReport`);
* :mod:`granmri.tracers.series` -- :func:`locate_series`: every scan of a series in
  the cell frame (:class:`LocatedSeries`, the x/y view :class:`XYScan`,
  :func:`estimate_walls`, :func:`frame_numbers`).

Tables are pandas DataFrames with trackpy-compatible columns: ``x, y`` (mm, cell
frame; from :func:`locate_series` on), ``x_px, y_px`` (pixels: column, row),
``mass, size, signal``; :func:`locate` and :func:`locate_scan` give image-frame mm
as ``x_image, y_image``; :func:`locate_scan` adds ``z`` (mm), ``slice``,
``n_slices``; :func:`locate_series` adds ``scan``, ``frame``; :func:`link` adds
``particle`` (-1: unlinked), ``link_cost`` and ``dx_pred``.  The numba kernels are
in the private :mod:`granmri.tracers._kernels` and :mod:`granmri.tracers._spot_kernels`
(the least-squares fits of :func:`locate`).
"""

from granmri.tracers.linking import LinkReport, LinkResult, link
from granmri.tracers.location import (
    PAPER_DIAMETER_PX,
    PAPER_PIXEL_MM,
    PAPER_TRACER_MM,
    SpotProfile,
    disc_profile,
    locate,
    measure_profile,
    pixel_pair,
    Background,
    robust_background,
)
from granmri.tracers.predict import DisplacementTable, fill_table, predict_table, table_interpolator, vote_table
from granmri.tracers.scan import SCAN_COLUMNS, locate_scan, slab_mass_model
from granmri.tracers.series import LocatedSeries, XYScan, estimate_walls, frame_numbers, locate_series, xy_view

__all__ = [
    "PAPER_PIXEL_MM",
    "PAPER_TRACER_MM",
    "PAPER_DIAMETER_PX",
    "locate",
    "SpotProfile",
    "measure_profile",
    "disc_profile",
    "Background",
    "robust_background",
    "pixel_pair",
    "locate_scan",
    "slab_mass_model",
    "SCAN_COLUMNS",
    "DisplacementTable",
    "vote_table",
    "predict_table",
    "fill_table",
    "table_interpolator",
    "LinkReport",
    "LinkResult",
    "link",
    "XYScan",
    "xy_view",
    "frame_numbers",
    "estimate_walls",
    "LocatedSeries",
    "locate_series",
]
