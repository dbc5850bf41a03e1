"""3-D tracer location within one scan: one row per seed across the slices.

:func:`locate_scan` merges the detections of neighbouring slices of one scan into
one tracer per seed; its height ``z`` comes from the partial-volume brightness
profile across the slices (forced photometry in the slices above and below,
fitted with the sphere-in-slab volume model :func:`slab_mass_model`).  The stages,
in order: :func:`_locate_slices` (2-D location of every slice),
:func:`_chain_slices` (mutual nearest neighbours between adjacent slices),
:func:`_split_chains` (one chain per seed), :func:`_seed_positions` (in-plane
centre, mass and brightest slice per seed), :func:`_mass_profiles` (forced
photometry) and :func:`_seed_heights` (the height from the profile).
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from granmri.tracers.location import PAPER_TRACER_MM, locate, pixel_pair, robust_background

__all__ = ["locate_scan", "slab_mass_model", "SCAN_COLUMNS"]

SCAN_COLUMNS = ["x_image", "y_image", "z", "x_px", "y_px", "mass", "size", "signal", "slice", "n_slices"]
"""Columns of the :func:`locate_scan` table."""


def slab_mass_model(dz, diameter, thickness):
    """Fraction of a sphere's volume inside a slab: the partial-volume mass profile.

    Parameters
    ----------
    dz : array_like
        Sphere centre height minus slab centre height, mm.
    diameter : float or array_like
        Sphere (tracer) diameter, mm (broadcast against ``dz``).  For an ellipsoid
        the same profile holds with its vertical extent as the diameter: every
        horizontal cross-section of an ellipsoid has the area ``A0 (1 - u**2 / h**2)``
        at the height ``u`` from its centre (``h`` half its vertical extent).
    thickness : float
        Slab (slice) thickness, mm.

    Returns
    -------
    numpy.ndarray
        Volume inside the slab divided by the sphere's volume (0..1).
    """
    dz = np.asarray(dz, dtype=float)
    r = 0.5 * np.asarray(diameter, dtype=float)
    h = 0.5 * float(thickness)
    a = np.clip(-dz - h, -r, r)
    b = np.clip(-dz + h, -r, r)
    # integral of pi (r^2 - u^2) du from a to b over the sphere volume 4/3 pi r^3
    F = lambda u: r * r * u - u ** 3 / 3.0  # noqa: E731
    return np.maximum(F(b) - F(a), 0.0) / (4.0 / 3.0 * r ** 3)


def _aperture_mass(sig_slice, r, c, radius):
    """Aperture sums of one background-subtracted slice at float positions (forced photometry)."""
    from granmri.tracers._kernels import photometry

    return photometry(np.asarray(sig_slice, dtype=np.float64), np.asarray(r, float), np.asarray(c, float),
                      float(radius))[0]


def _slice_window(M, k_lo, slice_z):
    """The heights (mm) of each seed's window of slices (starting at slice ``k_lo``) and
    its masses clipped at 0, 0 outside the scan or where not finite, and that mask:
    (zk, m, valid), each (n, w)."""
    nz = slice_z.size
    ks = k_lo[:, None] + np.arange(M.shape[1])[None, :]
    valid = (ks >= 0) & (ks < nz) & np.isfinite(M)
    return slice_z[np.clip(ks, 0, nz - 1)], np.where(valid, np.clip(M, 0, None), 0.0), valid


def _fit_heights(M, slice_z, k_lo, diameter, thickness, dz_step=0.005, engine="numba"):
    """Least-squares heights from mass profiles.

    ``M[g, j]`` is the mass of group ``g`` in slice ``k_lo[g] + j`` (NaN outside the
    scan).  The model is ``A * slab_mass_model(z - slice_z)`` with the amplitude
    ``A`` solved in closed form for each trial height on a coarse (0.05 mm) then a
    fine (``dz_step``) grid; ``diameter`` (the sphere's) and ``thickness`` (the
    slab's) are mm.  ``engine="numpy"`` is the slow reference of
    :func:`granmri.tracers._kernels.fit_heights`.
    """
    n, w = M.shape
    zk, m, valid = _slice_window(M, k_lo, slice_z)
    tot = m.sum(axis=1)
    zc = np.where(tot > 0, (m * zk).sum(axis=1) / np.where(tot > 0, tot, 1), zk[:, w // 2])
    span = 0.5 * (thickness + diameter)
    coarse = 0.05
    grids = (np.arange(-span, span + coarse / 2, coarse), np.arange(-coarse, coarse + dz_step / 2, dz_step))
    if engine == "numba":
        from granmri.tracers._kernels import fit_heights

        return fit_heights(m, zk, valid, zc, float(diameter), float(thickness), grids)
    out = zc.copy()
    for grid in grids:
        chunk = max(1, 1_000_000 // (grid.size * w))
        centre = out.copy()
        for s in range(0, n, chunk):
            sl = slice(s, s + chunk)
            zt = centre[sl, None] + grid[None, :]  # (g, t)
            model = slab_mass_model(zt[:, :, None] - zk[sl, None, :], diameter, thickness)
            model *= valid[sl, None, :]
            mm = (model * model).sum(axis=2)
            mo = (model * m[sl, None, :]).sum(axis=2)
            # chi2 = sum m^2 - mo^2 / mm  ->  maximize mo |mo| / mm
            score = np.where(mm > 0, mo * np.abs(mo) / np.where(mm > 0, mm, 1), -np.inf)
            best = np.argmax(score, axis=1)
            out[sl] = zt[np.arange(zt.shape[0]), best]
    return out


def _fit_extents(M, slice_z, k_lo, diameter, thickness, mass_noise, *, extent_sd=0.1, model_error=0.05,
                 n_grid=15, engine="numba"):
    """Least-squares heights and effective diameters from mass profiles (non-spherical seeds).

    Every horizontal cross-section of an ellipsoid (at any orientation) has the area
    ``A0 (1 - u**2 / h**2)`` at the height ``u`` from its centroid, ``2 h`` its
    vertical extent: its mass profile across the slices is :func:`slab_mass_model`
    with the diameter ``2 h``.  For each trial diameter ``d`` on a grid from 0.65 to
    1.5 times ``diameter`` the height is fitted as in :func:`_fit_heights`; the pair
    with the least ``chi2 / var + ((d - diameter) / (extent_sd diameter))**2`` is kept
    (``var = mass_noise**2 + (model_error * largest mass)**2``; a Gaussian prior on the
    extent: where the profile cannot tell the extent, for example a seed inside one
    slab, the nominal one is used).

    Parameters
    ----------
    M, slice_z, k_lo :
        As :func:`_fit_heights`.
    diameter, thickness : float
        Nominal seed diameter and slab thickness, mm.
    mass_noise : numpy.ndarray, shape (n,)
        Standard deviation of one aperture mass of each seed (image units).
    extent_sd : float
        Relative standard deviation of the prior on the effective diameter (0.1: the
        vertical extent of 0.75 +- 0.06 mm seeds of aspect ratio 1..1.5 at random
        orientations spreads by 0.079 mm, 10.5 %).
    model_error : float
        Relative error of the mass model (the aperture misses part of the PSF's tails
        and catches part of the neighbours' light), a fraction of the largest mass.
    n_grid : int
        Trial diameters.

    Returns
    -------
    z : numpy.ndarray, shape (n,)
        Heights, mm.
    d : numpy.ndarray, shape (n,)
        Effective diameters (vertical extents), mm.
    """
    n, w = M.shape
    zk, m, valid = _slice_window(M, k_lo, slice_z)
    m2 = (m * m).sum(axis=1)
    # noise of one mass plus the model error (aperture losses, neighbours' light): a fraction
    # ``model_error`` of the seed's largest slice mass
    var = (np.asarray(mass_noise, float) ** 2 + (model_error * m.max(axis=1)) ** 2
           + 1e-24 * (m2 + 1.0))
    ds = float(diameter) * np.linspace(0.65, 1.5, int(n_grid))
    best = np.full(n, np.inf)
    z_out = np.zeros(n)
    d_out = np.full(n, float(diameter))
    for d in ds:
        z = _fit_heights(M, slice_z, k_lo, d, thickness, engine=engine)
        f = slab_mass_model(z[:, None] - zk, d, thickness) * valid
        ff = (f * f).sum(axis=1)
        fm = (f * m).sum(axis=1)
        chi2 = m2 - np.where((ff > 0) & (fm > 0), fm * fm / np.where(ff > 0, ff, 1), 0.0)
        score = chi2 / var + ((d - diameter) / (extent_sd * diameter)) ** 2
        better = score < best
        best[better] = score[better]
        z_out[better] = z[better]
        d_out[better] = d
    return z_out, d_out


def _locate_slices(data, order, diameter_px, progress, locate_kw):
    """Stage 1: :func:`granmri.tracers.locate` on every slice, in ascending height.

    Returns the detections (``_j``: rank of the slice's height) sorted by ``_j`` and
    the background-subtracted slices by rank and the background noise of each slice
    (image units).
    """
    nsl = data.shape[0]
    per = []
    sigs = {}
    noise = {}
    it = range(nsl)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="slices", leave=False)
    for j in it:
        k = order[j]
        img = np.asarray(data[k], dtype=np.float64)
        df = locate(img, diameter_px, **locate_kw)
        rb = robust_background(img)   # once per slice: its noise, and the level if locate gave none
        bg = df.attrs.get("background")
        if bg is None:
            bg = rb.level
        df["_j"] = j
        per.append(df)
        sigs[j] = img - bg
        noise[j] = rb.noise
    det = pd.concat(per, ignore_index=True) if per else pd.DataFrame()
    if len(det):
        det = det.sort_values("_j", kind="stable").reset_index(drop=True)
    return det, sigs, np.array([noise[j] for j in range(nsl)])


def _chain_slices(det, nsl, merge_radius_px):
    """Stage 2: chain ids joining mutual nearest neighbours (within ``merge_radius_px``)
    of adjacent slices."""
    J = det["_j"].to_numpy()
    R = det["y_px"].to_numpy()
    C = det["x_px"].to_numpy()
    gid = np.arange(len(det))
    starts = np.searchsorted(J, np.arange(nsl + 1))
    for j in range(nsl - 1):
        a0, a1 = starts[j], starts[j + 1]
        b0, b1 = starts[j + 1], starts[j + 2]
        if a1 == a0 or b1 == b0:
            continue
        pa = np.column_stack([R[a0:a1], C[a0:a1]])
        pb = np.column_stack([R[b0:b1], C[b0:b1]])
        dab, iab = cKDTree(pb).query(pa, distance_upper_bound=merge_radius_px)
        dba, iba = cKDTree(pa).query(pb, distance_upper_bound=merge_radius_px)
        for ia in np.nonzero(np.isfinite(dab))[0]:
            ib = iab[ia]
            if iba[ib] == ia:
                gid[b0 + ib] = gid[a0 + ia]
    return gid


def _split_chains(det, spacing, diameter, thickness):
    """Stage 3: seed ids from the chains (``_g``; rows sorted by chain and slice).

    A chain is split at each interior mass minimum (two seeds above each other; the
    minimum slice, a faint cap, goes with the neighbour closer to it in the image
    plane), and a chain longer than a seed of ``diameter`` (mm) can span through
    slices ``spacing`` apart of ``thickness`` is cut at its largest in-plane jump.
    """
    g = det["_g"].to_numpy()
    m = det["mass"].to_numpy()
    new = np.zeros(len(det), dtype=bool)
    new[0] = True
    new[1:] = g[1:] != g[:-1]
    same_prev = ~new
    inner = np.zeros(len(det), dtype=bool)
    inner[1:-1] = same_prev[1:-1] & same_prev[2:]
    is_min = np.zeros(len(det), dtype=bool)
    is_min[1:-1] = inner[1:-1] & (m[1:-1] < m[:-2]) & (m[1:-1] < m[2:])
    # start a new seed at each minimum slice; the minimum slice (a faint cap) goes
    # with the neighbour closer to it in the image plane
    cut = np.zeros(len(det), dtype=bool)
    xp = det["x_px"].to_numpy()
    yp = det["y_px"].to_numpy()
    near = lambda a, b: np.hypot(xp[a] - xp[b], yp[a] - yp[b])  # noqa: E731
    for i in np.nonzero(is_min)[0]:
        if near(i, i - 1) <= near(i, i + 1):
            cut[i + 1] = True
        else:
            cut[i] = True
    # a seed of diameter d spans at most floor((d + t) / spacing) + 1 slices: cut longer
    # chains at their largest in-plane jump
    n_max = int(np.floor((float(diameter) + thickness) / max(spacing, 1e-9) + 1e-9)) + 1
    seg = np.cumsum(new | cut) - 1
    starts_s = np.r_[0, np.nonzero(np.diff(seg))[0] + 1]
    ends_s = np.r_[starts_s[1:], seg.size]
    todo = [(a, b) for a, b in zip(starts_s, ends_s) if b - a > n_max]
    while todo:
        a, b = todo.pop()
        jumps = np.hypot(np.diff(xp[a:b]), np.diff(yp[a:b]))
        k = a + 1 + int(np.argmax(jumps))
        cut[k] = True
        todo.extend((u, v) for u, v in ((a, k), (k, b)) if v - u > n_max)
    return np.cumsum(new | cut) - 1


def _seed_positions(det):
    """Stage 4: per seed (``_s``), the mass-weighted in-plane centre (px), summed
    mass, peak signal, slice count, the size and rank of its brightest slice and the
    range of slice ranks it spans."""
    grp = det.groupby("_s", sort=True)
    mpos = np.clip(det["mass"].to_numpy(), 0, None)
    det["_wm"] = mpos
    det["_wx"] = det["x_px"] * mpos
    det["_wy"] = det["y_px"] * mpos
    agg = grp.agg(j_lo=("_j", "min"), j_hi=("_j", "max"), wm=("_wm", "sum"), wx=("_wx", "sum"),
                  wy=("_wy", "sum"), mass=("mass", "sum"), signal=("signal", "max"),
                  n_slices=("_j", "size"), x0=("x_px", "mean"), y0=("y_px", "mean"))
    wm = agg["wm"].to_numpy()
    xs = np.where(wm > 0, agg["wx"].to_numpy() / np.where(wm > 0, wm, 1), agg["x0"].to_numpy())
    ys = np.where(wm > 0, agg["wy"].to_numpy() / np.where(wm > 0, wm, 1), agg["y0"].to_numpy())
    brightest = det.loc[grp["mass"].idxmax().to_numpy()]
    return dict(xs=xs, ys=ys, mass=agg["mass"].to_numpy(), signal=agg["signal"].to_numpy(),
                n_slices=agg["n_slices"].to_numpy(), size=brightest["size"].to_numpy(),
                jb=brightest["_j"].to_numpy(), j_lo=agg["j_lo"].to_numpy(), j_hi=agg["j_hi"].to_numpy())


def _mass_profiles(det, seeds, sigs, nsl, aperture_px, merge_radius_px):
    """Stage 5: forced photometry of every seed in its slices and the one above and
    below: ``M[g, j]`` is the aperture mass (radius ``aperture_px``) of seed ``g`` in
    slice rank ``k_lo[g] + j``, NaN where that slice lies outside the scan or, outside
    the seed's own chain, shows another seed detected at the same place.

    Returns ``(M, k_lo, width)``.
    """
    xs, ys, j_lo, j_hi = seeds["xs"], seeds["ys"], seeds["j_lo"], seeds["j_hi"]
    n = xs.size
    width = int((j_hi - j_lo).max()) + 3
    M = np.full((n, width), np.nan)
    k_lo = j_lo - 1
    for jj in range(nsl):
        # which groups need slice jj, and at which column of M
        col = jj - k_lo
        need = (col >= 0) & (col < width) & (jj <= j_hi + 1)
        if need.any():
            M[need, col[need]] = _aperture_mass(sigs[jj], ys[need], xs[need], aperture_px)
    # a slice outside a seed's own chain where another seed was detected at the
    # same place measures that other seed: leave it out of the height fit
    xp = det["x_px"].to_numpy()
    yp = det["y_px"].to_numpy()
    sl_det = det["_j"].to_numpy()
    seed_of = det["_s"].to_numpy()
    tree_by_slice = {}
    for jj in range(nsl):
        sel = sl_det == jj
        if sel.any():
            tree_by_slice[jj] = (cKDTree(np.column_stack([yp[sel], xp[sel]])), seed_of[sel])
    gidx = np.arange(n)
    for jn, colfun in ((j_lo - 1, lambda g: np.zeros(g.size, int)), (j_hi + 1, lambda g: j_hi[g] + 1 - k_lo[g])):
        for jj, (tree, owners) in tree_by_slice.items():
            gs = gidx[jn == jj]
            if gs.size == 0:
                continue
            d, nn = tree.query(np.column_stack([ys[gs], xs[gs]]), distance_upper_bound=merge_radius_px)
            hit = np.isfinite(d)
            if hit.any():
                M[gs[hit], colfun(gs[hit])] = np.nan
    return M, k_lo, width


def _seed_heights(M, k_lo, width, zs, jb, nsl, z_method, diameter, thickness, engine, mass_noise, bottom=None):
    """Stage 6: the seeds' heights (mm) from their mass profiles (``zs``: slice heights
    by rank), clipped to the imaged slabs and to at least half their effective diameter
    above ``bottom`` (mm, None: no bottom), and their effective diameters (mm; the
    nominal one unless ``z_method="fit"``)."""
    d_eff = np.full(M.shape[0], float(diameter))
    if z_method == "centroid":
        zk, mm, _ = _slice_window(M, k_lo, zs[:nsl])
        t = mm.sum(axis=1)
        z = np.where(t > 0, (mm * zk).sum(axis=1) / np.where(t > 0, t, 1), zs[jb])
    elif z_method == "sphere":
        z = _fit_heights(M, zs, k_lo, float(diameter), thickness, engine=engine)
    elif z_method == "fit":
        z, d_eff = _fit_extents(M, zs, k_lo, float(diameter), thickness, mass_noise, engine=engine)
    else:
        raise ValueError(f"locate_scan: z_method must be 'fit', 'sphere', 'centroid' or 'peak', got {z_method!r}")
    # a seed centred outside the imaged slabs cannot be placed beyond them
    z = np.clip(z, zs[0] - 0.5 * thickness, zs[-1] + 0.5 * thickness)
    if bottom is not None:
        # nor below the cell bottom: a seed wholly inside the lowest slab has the same mass
        # profile at any height there (nothing is imaged below it), and the fit's first
        # optimum is the slab's lower edge; the seed rests on the bottom at the lowest
        z = np.maximum(z, float(bottom) + 0.5 * d_eff)
    return z, d_eff


def locate_scan(
    scan,
    diameter=PAPER_TRACER_MM,
    *,
    merge_radius_px=None,
    z_method="fit",
    bottom=None,
    progress=False,
    **locate_kw,
):
    """Locate the tracers of one scan in 3-D: one row per seed.

    Every slice is located with :func:`granmri.tracers.locate`; detections on
    neighbouring slices within ``merge_radius_px`` of each other are chained into one
    seed (mutual nearest neighbours between adjacent slices).  A chain with an
    interior brightness minimum is split there (two seeds above each other).  The
    seed's height comes from its partial-volume mass profile across the slices: the
    aperture mass is measured at the seed's position in the detected slices and in
    the slice above and below (forced photometry, so a faint cap below the detection
    threshold still counts), and the sphere-in-slab model :func:`slab_mass_model` is
    fitted to it.

    Parameters
    ----------
    scan : granmri.io.Scan, granmri.tracers.XYScan or object with ``data``
        (slices, rows, cols), ``pixel_size`` (row, col) mm per pixel, ``slice_z``
        (mm per slice) and ``slice_thickness`` (mm).
    diameter : float
        Tracer diameter, mm (default 0.75 mm, the paper's poppy seeds).
    merge_radius_px : float, optional
        Largest in-plane distance between the detections of one seed in adjacent
        slices, pixels (default half the diameter in pixels).
    z_method : {"fit", "sphere", "centroid", "peak"}
        Height from the partial-volume fit with an effective diameter per seed (the
        seed's vertical extent: any ellipsoid has the sphere's profile with its
        vertical extent as the diameter; fitted on a grid of 0.65 .. 1.5 ``diameter``
        with a 10 % Gaussian prior on it; default), the fit with the fixed
        ``diameter`` (spheres), the mass-weighted mean of the slice heights, or the
        height of the brightest slice.
    bottom : float, optional
        Height of the cell bottom in the frame of ``slice_z``, mm: a seed's centre lies
        at least half its (effective) diameter above it.  Where the lowest slab starts at
        the bottom, a seed wholly inside that slab has the same mass profile at every
        height it can take (nothing is imaged below it); without ``bottom`` it is put at
        the slab's lower edge (0.3-0.4 mm below its centre for the paper's seeds in 0.8 mm
        slabs), with it on the bottom.  None: the heights are only clipped to the
        imaged slabs.
    progress : bool
        Show a tqdm bar over the slices.
    **locate_kw
        Passed to :func:`granmri.tracers.locate` (``threshold``, ``minmass``,
        ``separation_px``, ...; lengths in pixels).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`SCAN_COLUMNS`: ``x_image, y_image`` (mm, image frame: column
        and row times the pixel size), ``z`` (mm, in the frame of ``slice_z``),
        ``x_px, y_px`` (column, row; pixels), ``mass`` (summed over slices),
        ``size``, ``signal`` (brightest slice), ``slice`` (index of the brightest
        slice), ``n_slices``.
    """
    data = np.asarray(scan.data)
    if data.ndim != 3:
        raise ValueError(f"locate_scan: scan data must be (slices, rows, cols), got shape {data.shape}")
    prow, pcol = pixel_pair(scan.pixel_size)
    slice_z = np.asarray(scan.slice_z, dtype=float).reshape(-1)
    if slice_z.size != data.shape[0]:
        raise ValueError(f"locate_scan: {slice_z.size} slice heights for {data.shape[0]} slices")
    thickness = getattr(scan, "slice_thickness", None)
    if thickness is None:
        if hasattr(scan, "require_thickness"):
            scan.require_thickness("the tracers' partial-volume height fit (locate_scan)")
        raise ValueError("locate_scan: the scan's slice thickness is unknown; the partial-volume "
                         "height fit needs it (give the scan a slice_thickness in mm)")
    thickness = float(thickness)
    if not (np.isfinite(thickness) and thickness > 0):
        raise ValueError(f"locate_scan: slice thickness must be a positive number of mm, got {thickness}")
    pmean = 0.5 * (prow + pcol)
    dpx = float(diameter) / pmean
    if merge_radius_px is None:
        merge_radius_px = 0.5 * dpx
    order = np.argsort(slice_z, kind="stable")
    nsl = data.shape[0]
    if bottom is not None and float(np.min(slice_z)) < float(bottom):
        # a slab centred below the bottom: slice_z is not in the frame of ``bottom`` (scanner
        # coordinates, say); clamping there would lift real seeds onto a wrong bottom
        warnings.warn(f"locate_scan: the lowest slice is centred at z = {float(np.min(slice_z)):.3f} mm, below "
                      f"the cell bottom {float(bottom):g} mm: slice_z and bottom are in different frames "
                      f"(give the series' slice heights in the cell frame); heights are not held above it")
        bottom = None
    det, sigs, noise = _locate_slices(data, order, dpx, progress, locate_kw)
    if len(det) == 0:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in SCAN_COLUMNS})
    det["_g"] = _chain_slices(det, nsl, merge_radius_px)
    det = det.sort_values(["_g", "_j"], kind="stable").reset_index(drop=True)
    spacing = float(np.median(np.diff(np.sort(slice_z)))) if nsl > 1 else thickness
    det["_s"] = _split_chains(det, spacing, diameter, thickness)
    seeds = _seed_positions(det)
    zs = slice_z[order]
    if z_method == "peak":
        z = zs[seeds["jb"]]
    else:
        aperture = 0.5 * dpx + 0.5
        M, k_lo, width = _mass_profiles(det, seeds, sigs, nsl, aperture, merge_radius_px)
        # one aperture mass: the noise of about pi aperture^2 pixels (the seed's brightest slice's noise)
        mass_noise = noise[seeds["jb"]] * np.sqrt(np.pi) * aperture
        z, _ = _seed_heights(M, k_lo, width, zs, seeds["jb"], nsl, z_method, diameter, thickness,
                             locate_kw.get("engine", "numba"), mass_noise, bottom=bottom)
    xs, ys = seeds["xs"], seeds["ys"]
    return pd.DataFrame({
        "x_image": xs * pcol, "y_image": ys * prow, "z": z, "x_px": xs, "y_px": ys,
        "mass": seeds["mass"], "size": seeds["size"], "signal": seeds["signal"],
        "slice": order[seeds["jb"]], "n_slices": seeds["n_slices"],
    })
