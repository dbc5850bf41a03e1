"""Synthetic measured fields for the fit tests, generated on the fly from seeds: zones of
known geometry smoothed by an erf and sampled with binomial noise (D_sem consistent with
the noise), none made by the function a test fits."""

from __future__ import annotations

import math

import numpy as np

from granmri.fields import make_field
from granmri.profiles import erf_step

RATIO = 0.6544 / 0.4020


def _noisy(scene, y, z, D, n, seed):
    rng = np.random.default_rng(seed)
    Dn = rng.binomial(n, np.clip(D, 0, 1)) / n
    sem = np.sqrt(np.maximum(Dn * (1 - Dn), 1.0 / n) / (n - 1))
    return make_field(y, z, Dn, sem, np.full(Dn.shape, n), scene=scene)


def straight_closed(scene, h, *, ratio=RATIO, width=0.8, n=400, seed=0, grid=1.0, fraction=1.0, lower=1.5):
    """A closed cell's zone of straight segments (the paper's idealisation): from each bottom
    corner up at the critical angle beta (sin beta = 1 / ratio, from the vertical) to the
    layer top h, along it between; with ``fraction`` < 1 the other bands run flat at
    z = ``lower`` mm (the branch that stays), D the mixture."""
    beta = math.asin(1.0 / ratio)
    y = np.arange(grid / 2, scene.width, grid)
    z = np.arange(grid / 2, scene.height, grid)
    zc = np.minimum(h, np.minimum(y, scene.width - y) / math.tan(beta))
    esc = 1 - erf_step(z[:, None], zc[None, :], width)
    zs = np.minimum(lower, np.minimum(y, scene.width - y) / math.tan(beta))
    stay = 1 - erf_step(z[:, None], zs[None, :], 0.6 * width)
    return _noisy(scene, y, z, fraction * esc + (1 - fraction) * stay, n, seed)


def band_closed(scene, path, *, width=0.8, n=400, seed=0, grid=1.0):
    """A closed cell's zone along a given path (y, z) (a narrow band solved finer than the
    fit solves it), erf-smoothed and noisy."""
    y = np.arange(grid / 2, scene.width, grid)
    z = np.arange(grid / 2, scene.height, grid)
    apex = int(np.argmax(path[:, 1]))
    zc = np.empty_like(y)
    for part, sel in ((slice(0, apex + 1), y <= path[apex, 0]), (slice(apex, None), y > path[apex, 0])):
        py, pz = path[part, 0], path[part, 1]
        o = np.argsort(py)
        zc[sel] = np.interp(y[sel], py[o], pz[o])
    D = 1 - erf_step(z[:, None], zc[None, :], width)
    return _noisy(scene, y, z, D, n, seed)


def open_zone(scene, *, exit_sine=0.78, fraction=1.0, width=0.8, n=400, seed=0, grid=1.0):
    """An open cell's zone: from the split straight towards the interface at the angle
    ``exit_sine`` (from the horizontal normal), then up along the interface (the bent
    branch); with ``fraction`` < 1 the other bands rise vertically from the split."""
    split = scene.split
    yi = float(scene.to_dict()["layers"][0]["left_of"])
    th = math.asin(exit_sine)
    y = np.arange(grid / 2, scene.width, grid)
    z = np.arange(grid / 2, scene.height, grid)
    yb = np.minimum(yi + 0.5, split + z / math.tan(th))
    bent = erf_step(y[None, :], yb[:, None], width)
    vert = erf_step(y[None, :], split + 0.1 * z[:, None], width)
    return _noisy(scene, y, z, fraction * bent + (1 - fraction) * vert, n, seed)
