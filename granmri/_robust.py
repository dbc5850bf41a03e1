"""Robust statistics of grouped values: the median of each group and the median/MAD clip.

The one implementation behind the clipped cell means of :mod:`granmri.mri` and the
per-tracer means of :func:`granmri.profiles.tracer_points`.
"""

from __future__ import annotations

import numpy as np


def group_median(x, label, n):
    """The median of ``x`` in each of ``n`` groups (``label`` 0 .. n - 1 per value; NaN for
    a group without values): ``numpy.median``'s value bit for bit (the middle value, or
    the mean of the two middle ones), from one sort by group and value."""
    x = np.asarray(x, float)
    order = np.lexsort((x, label))
    xs = x[order]
    cnt = np.bincount(label, minlength=n)
    st = np.cumsum(cnt) - cnt
    out = np.full(n, np.nan)
    has = cnt > 0
    lo, hi = (st + (cnt - 1) // 2)[has], (st + cnt // 2)[has]
    out[has] = 0.5 * (xs[lo] + xs[hi])
    return out


def median_spread(x, label, n, min_spread):
    """The deviations of grouped values from their group's median and each group's robust
    standard deviation.

    Parameters
    ----------
    x : numpy.ndarray
        The values (for example D, dimensionless).
    label : numpy.ndarray of int
        The group of each value, 0 .. n - 1.
    n : int
        Number of groups.
    min_spread : float
        The least standard deviation of a group (units of ``x``).

    Returns
    -------
    dev : numpy.ndarray
        |x - median of its group| per value.
    s : numpy.ndarray
        Per group: 1.4826 times the median of its ``dev`` (the MAD), at least
        ``min_spread``; a value farther than ``clip * s`` from the median is an outlier of
        the clip ``dev <= clip * s[label]``.
    """
    dev = np.abs(np.asarray(x, float) - group_median(x, label, n)[label])
    return dev, np.maximum(1.4826 * group_median(dev, label, n), min_spread)
