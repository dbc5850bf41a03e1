"""Numba kernels of :mod:`data_synthetic` (plain arrays in, plain arrays out).

``deposit_seeds`` is called by :func:`data_synthetic.mri.draw_seeds`; its slow numpy
reference is :func:`data_synthetic.mri._deposit_seeds_numpy` (``engine="numpy"``), and
a test compares both.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def deposit_seeds(fine, fr, fc, dz, form, weight, h, fpx, hr, hc):
    """Add every seed's chord length inside the slab to the fine grid (in place).

    Parameters
    ----------
    fine : float32 array (Qr, Qc)
        Fine grid; point ``(u, v)`` lies ``(u - fr, v - fc) * fpx`` mm from a seed
        centred at fine coordinates ``(fr, fc)``.
    fr, fc, dz : float64 arrays (n,)
        Seed centres on the fine grid (rows, cols) and their heights above the slab
        centre, mm.
    form : float64 array (n, 3, 3)
        Quadratic forms of the ellipsoids (mm^-2, cell frame x, y, z).
    weight : float64 array (n,)
        Image value per mm of chord (amplitude / thickness).
    h : float
        Half the slab thickness, mm.
    fpx : float
        Fine-grid spacing, mm.
    hr, hc : int64 arrays (n,)
        Half box sizes (rows, cols) on the fine grid.
    """
    Qr, Qc = fine.shape
    for i in range(fr.size):
        a = form[i, 2, 2]
        u0 = int(np.rint(fr[i]))
        v0 = int(np.rint(fc[i]))
        d0 = -dz[i]
        for u in range(max(u0 - hr[i], 0), min(u0 + hr[i] + 1, Qr)):
            dy = (u - fr[i]) * fpx
            for v in range(max(v0 - hc[i], 0), min(v0 + hc[i] + 1, Qc)):
                dx = (v - fc[i]) * fpx
                b = form[i, 0, 2] * dx + form[i, 1, 2] * dy
                c = form[i, 0, 0] * dx * dx + 2.0 * form[i, 0, 1] * dx * dy + form[i, 1, 1] * dy * dy - 1.0
                disc = b * b - a * c
                if disc <= 0.0:
                    continue
                root = np.sqrt(disc)
                lo = max((-b - root) / a, d0 - h)
                hi = min((-b + root) / a, d0 + h)
                if hi > lo:
                    fine[u, v] += (hi - lo) * weight[i]
