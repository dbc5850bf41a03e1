"""Tests of The scan containers (granmri.io.scan)."""

import numpy as np
import pytest

from granmri.io import Scan, ScanError, read_scan, write_scan
from tests.granmri.io.scans import make_scan


def test_scan_validation():
    with pytest.raises(ScanError, match="slice_z"):
        Scan(np.zeros((3, 4, 4)), (1, 1), [0, 1], 1.0)
    with pytest.raises(ScanError, match="pixel_size"):
        Scan(np.zeros((1, 4, 4)), (1, -1), [0], 1.0)
    with pytest.raises(FileNotFoundError, match="no such scan"):
        read_scan("/nonexistent/scan.nii")
    with pytest.raises(ValueError, match="format"):
        write_scan(make_scan(), "/tmp/noext")
