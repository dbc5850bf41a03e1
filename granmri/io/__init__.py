"""Scan readers and writers: a module per format, the containers and the series.

:mod:`~granmri.io.scan` holds :class:`Scan`, :class:`ScanSeries` and :class:`ScanError`;
:mod:`~granmri.io.series` reads and writes a scan in any format (:func:`read_scan`,
:func:`write_scan`, detected by :func:`scan_format`), a series folder and its
``experiment.toml``; :mod:`~granmri.io.study` tabulates, selects and writes ParaVision
studies; one module per format: :mod:`~granmri.io.paravision` (Bruker
ParaVision, with the JCAMP-DX parser :mod:`~granmri.io.jcamp`), :mod:`~granmri.io.nifti`,
:mod:`~granmri.io.dicom`, :mod:`~granmri.io.tiff` and :mod:`~granmri.io.npz`.
"""

from granmri.io.dicom import read_dicom, write_dicom
from granmri.io.jcamp import JcampError, format_jcamp, parse_jcamp, read_jcamp, write_jcamp
from granmri.io.nifti import read_nifti, write_nifti
from granmri.io.npz import read_npz, write_npz
from granmri.io.paravision import (
    FrameGeometry,
    ParaVisionHeader,
    is_paravision_dir,
    read_frame_geometry,
    read_paravision,
    resolve_pdata,
    write_paravision,
    write_paravision_frames,
)
from granmri.io.scan import Scan, ScanError, ScanSeries, json_default
from granmri.io.series import (
    FORMATS,
    Experiment,
    format_suffix,
    read_experiment,
    read_scan,
    read_series,
    scan_format,
    write_experiment,
    write_scan,
    write_series,
)
from granmri.io.study import (
    STUDY_COLUMNS,
    StudyScan,
    StudySeries,
    cell_heights,
    image_stacks,
    is_study,
    parse_scan_list,
    read_study,
    study_series,
    write_study,
)
from granmri.io.tiff import read_tiff, write_tiff

__all__ = [
    # containers
    "ScanError",
    "Scan",
    "ScanSeries",
    "json_default",
    # any format
    "FORMATS",
    "format_suffix",
    "scan_format",
    "read_scan",
    "write_scan",
    # series and experiment.toml
    "Experiment",
    "read_experiment",
    "write_experiment",
    "read_series",
    "write_series",
    # ParaVision studies
    "STUDY_COLUMNS",
    "is_study",
    "read_study",
    "parse_scan_list",
    "cell_heights",
    "image_stacks",
    "StudySeries",
    "study_series",
    "StudyScan",
    "write_study",
    # one module per format
    "read_paravision",
    "write_paravision",
    "write_paravision_frames",
    "ParaVisionHeader",
    "FrameGeometry",
    "read_frame_geometry",
    "is_paravision_dir",
    "resolve_pdata",
    "read_nifti",
    "write_nifti",
    "read_dicom",
    "write_dicom",
    "read_tiff",
    "write_tiff",
    "read_npz",
    "write_npz",
    # JCAMP-DX parameter files
    "JcampError",
    "parse_jcamp",
    "read_jcamp",
    "format_jcamp",
    "write_jcamp",
]
