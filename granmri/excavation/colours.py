"""Colour classes: linear light, rg-chromaticity, the palette and the per-pixel labels.

Pixels are classified in rg-chromaticity (r, g) = (R, G) / (R + G + B), which does not
change under a multiplicative lighting gradient or vignetting.  Dark blue, white/grey
and brown are far apart in chromaticity; white and grey (both downstream colours, of
the two materials) coincide, which is harmless because they are on the same side of the
boundary.  The palette is learned from the photos (k-means, close clusters merged), and
each class's side is decided from where its pixels lie: upstream classes lie at smaller
x than the row's average.  A user palette (:meth:`Palette.from_colors`) may be given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from granmri.excavation.rig import ExcavationError

if TYPE_CHECKING:
    from granmri.excavation.rectify import Rectified

__all__ = ["SIDE_UP", "SIDE_DOWN", "SIDE_NONE", "linearize", "Chromaticity", "chromaticity", "Palette",
           "Classification", "learn_palette", "classify"]

SIDE_UP, SIDE_DOWN, SIDE_NONE = 0, 1, -1  # side of a colour class: upstream, downstream, unknown


def _srgb_table():
    c = np.arange(256) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


_SRGB_TO_LINEAR = _srgb_table()  # constant lookup table


def linearize(image):
    """sRGB-encoded uint8 BGR -> linear-light float32 in 0..1 (the camera's tone curve is
    taken to be sRGB); colours of grains that share a pixel mix linearly here."""
    return _SRGB_TO_LINEAR[image]


@dataclass(frozen=True, eq=False)
class Chromaticity:
    """Result of :func:`chromaticity`.

    Attributes
    ----------
    rg : numpy.ndarray, (..., 2) float32
        (r, g) = (R, G) / (R + G + B) in linear light.
    total : numpy.ndarray, (...) float32
        R + G + B in linear light (0..3).
    """

    rg: np.ndarray
    total: np.ndarray


def chromaticity(image, *, blur=3) -> Chromaticity:
    """rg-chromaticity of a BGR photo in linear light: (r, g) = (R, G) / (R + G + B).

    Parameters
    ----------
    image : numpy.ndarray, (..., 3) uint8 BGR (sRGB) or float32 linear BGR
    blur : int
        Side of a box filter applied first (px; 0 or 1 for none), reduces sensor noise.

    Returns
    -------
    Chromaticity
        ``rg`` (..., 2) float32 and ``total`` (...) float32, R + G + B in linear light
        (0..3).
    """
    f = linearize(image) if image.dtype == np.uint8 else image.astype(np.float32)
    if blur and blur > 1 and f.ndim == 3:
        f = cv2.blur(f, (blur, blur))
    total = f.sum(axis=-1)
    inv = 1.0 / np.maximum(total, 1e-4)
    feat = np.stack([f[..., 2] * inv, f[..., 1] * inv], axis=-1)
    return Chromaticity(rg=feat, total=total)


@dataclass(frozen=True, eq=False)
class Palette:
    """Colour classes in rg-chromaticity.

    Attributes
    ----------
    centers : numpy.ndarray, (k, 2)
        Class centres (r, g).
    side : tuple of int
        Per class: 0 = upstream colour (x < boundary), 1 = downstream colour.
    names : tuple of str
    max_dist : float
        Pixels farther than this from every centre are unclassified.
    min_total : float
        Pixels darker than this (linear R + G + B, 0..3) are unclassified (shadows).
    """

    centers: np.ndarray
    side: tuple[int, ...]
    names: tuple[str, ...]
    max_dist: float = 0.09
    min_total: float = 0.02

    @classmethod
    def from_colors(cls, colors, **kw):
        """A palette from user swatches: {colour (matplotlib name or RGB 0..1): side}."""
        from matplotlib.colors import to_rgb

        centers, side, names = [], [], []
        for c, s in colors.items():
            rgb = np.asarray(to_rgb(c), float)
            tot = max(rgb.sum(), 1e-6)
            centers.append([rgb[0] / tot, rgb[1] / tot])
            side.append(int(s))
            names.append(str(c))
        return cls(centers=np.asarray(centers), side=tuple(side), names=tuple(names), **kw)

    def to_dict(self):
        return {"centers_rg": np.round(self.centers, 4).tolist(), "side": list(self.side),
                "names": list(self.names), "max_dist": self.max_dist}


@dataclass(frozen=True, eq=False)
class Classification:
    """Result of :func:`classify`: ``labels`` (class index, -1 unclassified),
    ``side`` (0 upstream, 1 downstream, -1 unknown) per pixel, the palette, the
    unclassified fraction of the visible pixels, the visibility mask, optionally ``up``,
    the fraction of each pixel's area covered by upstream colour (0..1, NaN if
    unusable), and ``linear``, the layer in linear light (NaN where unusable) from which
    :func:`layer_profile` computes those fractions locally."""

    labels: np.ndarray
    side: np.ndarray
    palette: Palette
    unknown_fraction: float
    visible: np.ndarray | None = None
    up: np.ndarray | None = None
    linear: np.ndarray | None = None
    band_mm: float = 0.5


def _samples(rect: Rectified, n, rng, min_total):
    ch = chromaticity(rect.image)
    feat, tot = ch.rg, ch.total
    ok = rect.visible & (tot > min_total)
    idx = np.flatnonzero(ok.ravel())
    if idx.size == 0:
        return np.empty((0, 2), np.float32), np.empty(0), np.empty(0, int)
    pick = rng.choice(idx, size=min(n, idx.size), replace=False)
    rows, cols = np.unravel_index(pick, ok.shape)
    return feat.reshape(-1, 2)[pick], rect.x[cols], rows


def learn_palette(rectified, *, k=6, merge=0.05, samples=20000, min_share=0.003, seed=0) -> Palette:
    """Learn the colour classes from rectified layers (k-means in rg-chromaticity).

    Equal numbers of pixels are sampled from every layer, so a colour that appears in
    one layer only still gets a class.  Centres closer than ``merge`` are merged and
    classes with less than ``min_share`` of the pixels dropped.  A class is upstream
    (side 0) if its pixels lie, on average, left (smaller x) of all the layer's pixels
    in the same rows.

    Parameters
    ----------
    rectified : sequence of Rectified
    k : int
        Initial number of clusters.
    merge : float
        Chromaticity distance below which clusters are merged.
    samples : int
        Pixels sampled per layer.
    seed : int

    Returns
    -------
    Palette
    """
    rng = np.random.default_rng(seed)
    feats, xs, rows, layer = [], [], [], []
    min_total = Palette.min_total
    for li, r in enumerate(rectified):
        f, x, rw = _samples(r, samples, rng, min_total)
        feats.append(f)
        xs.append(x)
        rows.append(rw)
        layer.append(np.full(len(x), li))
    F = np.concatenate(feats).astype(np.float32)
    if len(F) < 100:
        raise ExcavationError("too few visible layer pixels to learn the colour classes")
    X = np.concatenate(xs)
    L = np.concatenate(layer)
    Rw = np.concatenate(rows)
    kk = min(k, len(F))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    cv2.setRNGSeed(int(seed))
    _, lab, cen = cv2.kmeans(F, kk, None, crit, 3, cv2.KMEANS_PP_CENTERS)
    lab = lab.ravel()
    # merge close centres (single linkage)
    groups = list(range(kk))
    for a in range(kk):
        for b in range(a + 1, kk):
            if np.linalg.norm(cen[a] - cen[b]) < merge:
                ga, gb = groups[a], groups[b]
                groups = [ga if g == gb else g for g in groups]
    uniq = sorted(set(groups))
    gl = np.array([uniq.index(groups[i]) for i in range(kk)])[lab]
    centers, keep = [], []
    for g in range(len(uniq)):
        m = gl == g
        if m.mean() < min_share:
            continue
        centers.append(np.median(F[m], axis=0))
        keep.append(g)
    centers = np.asarray(centers)
    pop = np.array([np.mean(gl == g) for g in keep])
    # drop clusters of mixed pixels: centres on the segment between two more populous ones
    drop = set()
    for c in range(len(centers)):
        for a in range(len(centers)):
            for b in range(a + 1, len(centers)):
                if c in (a, b) or pop[a] < pop[c] or pop[b] < pop[c]:
                    continue
                ab = centers[b] - centers[a]
                tt = float(np.dot(centers[c] - centers[a], ab) / max(np.dot(ab, ab), 1e-12))
                dist = np.linalg.norm(centers[a] + tt * ab - centers[c])
                if 0.1 < tt < 0.9 and dist < 0.35 * np.linalg.norm(ab) and dist < merge:
                    drop.add(c)
    sel = [i for i in range(len(centers)) if i not in drop]
    centers = centers[sel]
    keep = [keep[i] for i in sel]
    # side from position: compare with the mean x of all samples in the same layer and row band
    key = L * 100000 + Rw // max(1, int(round(2.0 / max(rectified[0].pixel_size, 1e-6))))
    _, inv = np.unique(key, return_inverse=True)
    sums = np.bincount(inv, weights=X)
    cnts = np.bincount(inv)
    rel = X - sums[inv] / cnts[inv]
    side = []
    for g in keep:
        m = gl == g
        side.append(SIDE_UP if np.mean(rel[m]) < 0 else SIDE_DOWN)
    names = tuple(f"class{i}(r={c[0]:.2f},g={c[1]:.2f})" for i, c in enumerate(centers))
    return Palette(centers=centers, side=tuple(side), names=names)


def classify(rectified: Rectified, palette: Palette | None = None, *, max_unknown=0.1,
             band_mm=0.5) -> Classification:
    """Label each pixel of a rectified layer by colour class.

    Parameters
    ----------
    rectified : Rectified
    palette : Palette, optional
        Learned from this layer alone if omitted (better: :func:`learn_palette` over all
        layers).
    max_unknown : float
        Largest tolerated fraction of visible pixels that match no class.
    band_mm : float
        Height of the row bands in which :func:`layer_profile` averages the upstream and
        downstream colours next to the boundary.

    Returns
    -------
    Classification

    Raises
    ------
    ExcavationError
        If more than ``max_unknown`` of the visible layer matches no colour class (for
        example a layer of a material whose colours the palette lacks); names the photo.
    """
    if palette is None:
        palette = learn_palette([rectified])
    ch = chromaticity(rectified.image)
    feat, tot = ch.rg, ch.total
    C = np.asarray(palette.centers, dtype=np.float32)
    d2 = ((feat[..., None, :] - C[None, None, :, :]) ** 2).sum(-1)
    lab = np.argmin(d2, axis=-1).astype(np.int16)
    dmin = np.sqrt(np.take_along_axis(d2, lab[..., None].astype(np.intp), axis=-1)[..., 0])
    vis = rectified.visible
    bad_colour = dmin > palette.max_dist
    dark = tot <= palette.min_total
    lab[bad_colour | dark | ~vis] = -1
    nvis = max(int(vis.sum()), 1)
    unknown = float((bad_colour & vis & ~dark).sum() / nvis)
    if unknown > max_unknown:
        raise ExcavationError(
            f"{rectified.name}: {unknown:.0%} of the visible layer matches no colour class of the palette "
            f"({', '.join(palette.names)}); a layer of another material's colours?")
    side_lut = np.array(list(palette.side) + [SIDE_NONE], dtype=np.int8)
    side = side_lut[lab]  # -1 indexes the appended SIDE_NONE
    lin = linearize(rectified.image)
    lin[~(vis & ~dark)] = np.nan
    return Classification(labels=lab, side=side, palette=palette, unknown_fraction=unknown, visible=vis,
                          linear=lin, band_mm=band_mm)
