"""Shared helpers of the granmri.io tests: a small random scan and the real ParaVision data."""

from pathlib import Path

import numpy as np

from granmri.io import Scan

BANANA = Path(__file__).resolve().parents[2] / "data" / "bruker_banana"


def make_scan(n=4, rows=30, cols=20, seed=0, integral=False):
    rng = np.random.default_rng(seed)
    data = rng.random((n, rows, cols)) * 1000
    if integral:
        data = np.rint(data)
    return Scan(data.astype(np.float32), (0.156, 0.2), 1.0 + 0.8 * np.arange(n), 0.8, {"k": 1})
