"""Measurements of fields and bands: zone centre lines, crossings, angles, Snell ratio.

What the tests, benchmarks and reports read off a D(y, z) field (:func:`centre_line`,
:func:`half_crossing`, :func:`centre_points`, :func:`crossing_on_segment`,
:func:`snell_ratio`, :func:`exit_angle`, :func:`incidence_angles`,
:func:`refraction_angles`), off an ensemble's
bands (:func:`escaping_fraction`) and off a band's path (:func:`interface_angles`,
:func:`resample_path`).  Lengths in mm, angles in radians.

One convention for every angle: measured from the normal of the interface in
question (Snell's law mu_1 sin(theta_1) = mu_2 sin(theta_2), critical angle
sin(beta_c) = mu_l / mu_h); the field measurements carry a standard error
(:class:`MeasuredAngle`).

The zone's centre line is read one of two ways (keyword ``centres`` of every field
measurement): ``"half"``, where D crosses 1/2 in each row or column (linear
interpolation, error D_sem / |dD/dx|; :func:`centre_points`), or ``"erf"``, the centre
of an erf step fitted to each row or column within ``ERF_WINDOW`` mm of that crossing
(:func:`granmri.profiles.fit_erf`, levels 0 and 1, error from the fit's covariance with
the D_sem weights, floored at the half crossing's error because the cells of an
ensemble's row share its bands; :func:`erf_centre_points`).  For a symmetric profile
both give the same line; the erf centre uses every cell of the zone, the half crossing
two, so it scatters less.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SnellRatio", "InterfaceAngles", "MeasuredAngle", "RefractionAngles", "refraction_angles", "centre_line", "centre_points",
           "erf_centre_points", "zone_centres", "CENTRES", "ERF_WINDOW", "half_crossing",
           "crossing_on_segment", "snell_ratio", "escaping_fraction", "exit_angle", "incidence_angles",
           "interface_angles", "resample_path"]


CENTRES = ("half", "erf")
"""The ways the field measurements read the zone's centre line (keyword ``centres``)."""

ERF_WINDOW = 3.0
"""Half-width (mm) of the window around a row's D = 1/2 crossing in which
:func:`erf_centre_points` fits the erf step (wide enough for the paper's zones, whose
erf width is 0.5-2 mm, narrow enough to keep a second branch of the zone out)."""


@dataclass(frozen=True, eq=False)
class SnellRatio:
    """Snell's law measured on a field (:func:`snell_ratio`); angles in rad from the
    interface normal, the crossing in mm."""

    ratio: float
    theta_start: float
    theta_end: float
    crossing: np.ndarray


@dataclass(frozen=True, eq=False)
class InterfaceAngles:
    """A path's angles on either side of an interface (:func:`interface_angles`); rad
    from the interface normal, the crossing (y, z) in mm."""

    theta_before: float
    theta_after: float
    crossing: np.ndarray

def centre_line(ds, along="y"):
    """Where D crosses 1/2 along every row (``along="y"``: y at each z) or column
    (``along="z"``: z at each y), by linear interpolation at the first crossing; NaN where
    D does not cross.  Returns an array over the other coordinate, mm."""
    if along not in ("y", "z"):
        raise ValueError(f"along must be 'y' or 'z', got {along!r}")
    other = "z" if along == "y" else "y"
    D = ds["D"].transpose(other, along).values
    x = ds[along].values
    return np.array([half_crossing(x, row) for row in D])


def half_crossing(x, d):
    """x where the samples d(x) first cross 1/2 (linear interpolation), NaN if they do
    not (e.g. the thickness at which an escaping fraction falls through 1/2)."""
    d = np.asarray(d, dtype=float)
    x = np.asarray(x, dtype=float)
    above = d >= 0.5
    if above.all() or not above.any():
        return np.nan
    k = int(np.argmax(above != above[0]))
    return x[k - 1] + (0.5 - d[k - 1]) / (d[k] - d[k - 1]) * (x[k] - x[k - 1])


def crossing_on_segment(ds, p0, p1, n=2000):
    """The point (y, z) on the segment p0 -> p1 (mm) where D (bilinearly interpolated)
    first crosses 1/2, or None if it does not."""
    t = np.linspace(0.0, 1.0, n)
    ys = p0[0] + t * (p1[0] - p0[0])
    zs = p0[1] + t * (p1[1] - p0[1])
    import xarray as xr

    d = ds["D"].interp(y=xr.DataArray(ys, dims="s"), z=xr.DataArray(zs, dims="s"),
                       kwargs={"fill_value": None}).values
    above = d >= 0.5
    ok = np.isfinite(d)
    if not ok.any() or above[ok].all() or not above[ok].any():
        return None
    tt = half_crossing(t, d)
    return (float(p0[0] + tt * (p1[0] - p0[0])), float(p0[1] + tt * (p1[1] - p0[1])))


def snell_ratio(scene, ds, line):
    """Snell's law for an ensemble field whose band crosses one straight interface.

    The zone's crossing P is where D = 1/2 meets the interface (:func:`crossing_on_segment`);
    the angles are those of the chords from the band's fixed start and end to P,
    measured from the interface normal.

    Parameters
    ----------
    scene : model.Scene
        A closed cell with fixed band ends on either side of the interface.
    ds : xarray.Dataset
        Its ensemble field.
    line : ((y0, z0), (y1, z1))
        The interface as a segment, mm.

    Returns
    -------
    SnellRatio
        ``ratio`` = ``mu_start sin(theta_start) / (mu_end sin(theta_end))`` (1 obeys
        Snell's law), the two angles ``theta_start``, ``theta_end`` (rad; mu is that of
        the material each chord runs in) and the ``crossing`` P (y, z), mm.
    """
    (y0, z0), (y1, z1) = line
    A, B = (np.array(p, dtype=float) for p in scene.band_ends)
    P = crossing_on_segment(ds, (y0, z0), (y1, z1))
    if P is None:
        raise ValueError("the ensemble's D = 1/2 line does not cross the interface segment")
    P = np.array(P)
    t = np.array([y1 - y0, z1 - z0], dtype=float)
    t /= np.linalg.norm(t)
    nrm = np.array([-t[1], t[0]])
    ta = np.arccos(abs((P - A) @ nrm) / np.linalg.norm(P - A))
    tb = np.arccos(abs((B - P) @ nrm) / np.linalg.norm(B - P))
    # the material of each chord, read at its midpoint (a band end may lie on an interface)
    mu_a, mu_b = scene.mu_at(*(0.5 * (A + P))), scene.mu_at(*(0.5 * (P + B)))
    return SnellRatio(float(mu_a * np.sin(ta) / (mu_b * np.sin(tb))), float(ta), float(tb), P)


def escaping_fraction(res, h, margin=1.0):
    """Fraction of the bands of an ensemble (:class:`~model.montecarlo.EnsembleResult`) of a closed cell
    whose highest point lies more than ``margin`` mm above the layer top ``h`` (mm): the
    bands that escape the bottom layer."""
    return float(np.mean(res.z_max > h + margin))


@dataclass(frozen=True)
class MeasuredAngle:
    """An angle read off a field, measured from the interface normal, with its error.

    Attributes
    ----------
    angle, angle_err : float
        Angle from the interface normal and its standard error, rad.
    sine, sine_err : float
        sin(angle) and its standard error.
    points : int
        Centre-line points the line was fitted to.
    """

    angle: float
    angle_err: float
    sine: float
    sine_err: float
    points: int

    @property
    def inverse_sine(self):
        """(1 / sin(angle), its standard error): the quantity of the paper's Fig. 7."""
        return 1.0 / self.sine, self.sine_err / self.sine ** 2


def _rows(ds, along):
    """D and D_sem as (other, along) arrays, the ``along`` and the other coordinate (mm)."""
    if along not in ("y", "z"):
        raise ValueError(f"along must be 'y' or 'z', got {along!r}")
    other = "z" if along == "y" else "y"
    return (ds["D"].transpose(other, along).values, ds["D_sem"].transpose(other, along).values,
            ds[along].values, ds[other].values)


def centre_points(ds, along="y"):
    """The D = 1/2 line with errors: for every row (``along="y"``: y at each z) or column
    (``along="z"``: z at each y) where D crosses 1/2, the crossing (linear
    interpolation, :func:`half_crossing`) and its standard error D_sem / |dD/dx| there.

    Returns
    -------
    (other, position, error) : three numpy arrays, mm
        The other coordinate of each crossing row, the crossing and its error; rows
        without a crossing are left out."""
    D, S, x, o = _rows(ds, along)
    oo, pp, ee = [], [], []
    for j in range(D.shape[0]):
        d = D[j]
        above = d >= 0.5
        if above.all() or not above.any() or not np.all(np.isfinite(d)):
            continue
        k = int(np.argmax(above != above[0]))
        slope = (d[k] - d[k - 1]) / (x[k] - x[k - 1])
        pos = x[k - 1] + (0.5 - d[k - 1]) / slope
        sem = 0.5 * (S[j, k] + S[j, k - 1])
        # a cell with D_sem 0 still has the grid's quantisation: a floor of a twentieth cell
        err = max(sem / abs(slope), 0.05 * (x[k] - x[k - 1]))
        oo.append(o[j])
        pp.append(pos)
        ee.append(err)
    return np.array(oo), np.array(pp), np.array(ee)


def erf_centre_points(ds, along="y", *, window=ERF_WINDOW):
    """The zone's centre line from erf fits, with errors: for every row (``along="y"``:
    y at each z) or column (``along="z"``: z at each y) where D crosses 1/2, the centre
    of the erf step D = (1 + erf((x - c) / w)) / 2 (or its fall) fitted
    (:func:`granmri.profiles.fit_erf`, levels fixed at 0 and 1, weights D_sem) to the
    cells within ``window`` mm of the first crossing, and its standard error: the fit's
    covariance, but no less than the crossing's own error D_sem / |dD/dx| (the cells of
    an ensemble's row share its N bands, so the fit cannot place the centre better than
    they do; a field with independent cell noise is read more precisely than this
    floor says).

    Returns
    -------
    (other, position, error) : three numpy arrays, mm
        As :func:`centre_points`; rows whose fit fails or puts the centre outside the
        window are left out."""
    from granmri.profiles import fit_erf

    if not (isinstance(window, (int, float)) and window > 0):
        raise ValueError(f"window must be a positive length in mm, got {window!r}")
    D, S, x, o = _rows(ds, along)
    oo, pp, ee = [], [], []
    for j in range(D.shape[0]):
        x0 = half_crossing(x, D[j])
        if not np.isfinite(x0):
            continue
        k = np.abs(x - x0) <= window
        fit = fit_erf(x[k], D[j][k], S[j][k], fix_levels=True)
        if not (fit.ok and abs(fit.center - x0) <= window and np.isfinite(fit.center_err)):
            continue
        # the fit treats the cells as independent; the cells of an ensemble's row share its
        # bands (D is their empirical distribution), so the centre is known no better than
        # N bands place the D = 1/2 crossing: D_sem / |dD/dx| there (a twentieth cell at least)
        i = int(np.argmax((D[j] >= 0.5) != (D[j][0] >= 0.5)))
        slope = abs(D[j][i] - D[j][i - 1]) / (x[i] - x[i - 1])
        floor = max(0.5 * (S[j][i] + S[j][i - 1]) / slope if slope > 0 else 0.0, 0.05 * (x[i] - x[i - 1]))
        oo.append(o[j])
        pp.append(fit.center)
        ee.append(max(fit.center_err, floor))
    return np.array(oo), np.array(pp), np.array(ee)


def zone_centres(ds, along="y", centres="half"):
    """The zone's centre line read the way ``centres`` names: ``"half"``
    (:func:`centre_points`, the D = 1/2 crossings) or ``"erf"``
    (:func:`erf_centre_points`, erf-fit centres); (other, position, error) arrays, mm."""
    if centres == "half":
        return centre_points(ds, along=along)
    if centres == "erf":
        return erf_centre_points(ds, along=along)
    raise ValueError(f"centres must be one of {', '.join(map(repr, CENTRES))}, got {centres!r}")


def _line_angle(u, v, err, normal_along_u):
    """Weighted straight line v = c + s u through points with errors ``err`` on v; the
    angle of the line from the normal (``normal_along_u``: the normal points along u,
    else along v), with its error from the fit's covariance (scaled by the reduced
    chi^2 where it exceeds 1)."""
    if u.size < 3:
        raise ValueError(f"need at least 3 centre-line points to fit the zone's direction, got {u.size}")
    w = 1.0 / err
    A = np.column_stack([np.ones_like(u), u]) * w[:, None]
    coef, res, *_ = np.linalg.lstsq(A, v * w, rcond=None)
    cov = np.linalg.inv(A.T @ A)
    chi2 = float(np.sum((A @ coef - v * w) ** 2)) / max(1, u.size - 2)
    s, s_err = coef[1], math.sqrt(cov[1, 1] * max(1.0, chi2))
    # the line's direction (1, s) in (u, v)
    if normal_along_u:
        ang = math.atan(abs(s))                  # from the u axis
    else:
        ang = math.atan(1.0 / abs(s)) if s != 0 else math.pi / 2   # from the v axis
    dang = s_err / (1.0 + s * s)
    return MeasuredAngle(angle=float(ang), angle_err=float(dang), sine=float(math.sin(ang)),
                         sine_err=float(abs(math.cos(ang)) * dang), points=int(u.size))


def exit_angle(scene, ds, interface_y, *, inset=(0.5, 0.7), centres="half"):
    """Angle, from the interface normal (the horizontal, for the vertical interface at
    ``interface_y``), at which the zone of an open split cell leaves the split towards
    the interface: a weighted straight line y(z) fitted to the zone's centre line (rows
    of constant z) over the rows whose centre lies between ``split + inset[0]`` and
    ``interface_y - inset[1]`` (mm).

    Parameters
    ----------
    scene : model.Scene
        The open cell (its ``split``, mm).
    ds : xarray.Dataset
        The field (``D``, ``D_sem``).
    interface_y : float
        y of the vertical interface, mm.
    inset : (float, float)
        Rows closer than these to the split and to the interface are left out, mm.
    centres : {"half", "erf"}
        The centre line: the D = 1/2 crossings (:func:`centre_points`) or the erf-fit
        centres (:func:`erf_centre_points`).

    Returns
    -------
    MeasuredAngle
        rad from the interface normal (the horizontal), with its standard error from the
        weighted fit (scaled by the reduced chi^2 where it exceeds 1); sin(angle) =
        mu_l / mu_h is total reflection at the critical angle.  The zone's centre line
        is the median band of an ensemble, which is not the narrow band's optimal path
        (docs/physics-paper-resolution.md section 2).
    """
    z, yc, err = zone_centres(ds, along="y", centres=centres)
    sel = (yc > scene.split + inset[0]) & (yc < interface_y - inset[1])
    if sel.sum() < 3:
        raise ValueError(f"fewer than 3 rows of the zone centre lie between the split and y = {interface_y} mm")
    # fit y(z) (errors are in y), then the angle from the horizontal: tan = dz/dy
    m = _line_angle(z[sel], yc[sel], err[sel], normal_along_u=False)
    return m


def incidence_angles(scene, ds, h, *, window=(0.3, 0.9), centres="half"):
    """Angles of incidence, from the interface normal (the vertical, for the horizontal
    interface at z = ``h``), of a closed cell's zone on each side: a weighted straight
    line z(y) fitted to the zone's centre line (columns of constant y, z of the centre
    in each column) over the columns whose centre lies between ``window[0] * h`` and
    ``window[1] * h`` (mm), left and right of the cell's middle.

    Parameters
    ----------
    scene : model.Scene
        The closed cell (its ``width``, mm).
    ds : xarray.Dataset
        The field (``D``, ``D_sem``).
    h : float
        Height of the horizontal interface (the layer top), mm.
    window : (float, float)
        The heights used, as fractions of ``h``.
    centres : {"half", "erf"}
        The centre line: the D = 1/2 crossings (:func:`centre_points`) or the erf-fit
        centres (:func:`erf_centre_points`).

    Returns
    -------
    (MeasuredAngle, MeasuredAngle)
        Left and right side, rad from the interface normal (the vertical), each with its
        standard error from the weighted fit (scaled by the reduced chi^2 where it
        exceeds 1); paper Fig. 7 plots 1/sin of it (``inverse_sine``), mu_h / mu_l for a
        zone reflected at the critical angle.
    """
    y, zc, err = zone_centres(ds, along="z", centres=centres)
    sel = (zc > window[0] * h) & (zc < window[1] * h)
    out = []
    for side in (y < 0.5 * scene.width, y >= 0.5 * scene.width):
        k = sel & side
        if k.sum() < 3:
            raise ValueError(f"fewer than 3 columns of the zone centre lie between z = {window[0] * h:.3g} and "
                             f"{window[1] * h:.3g} mm on one side of the cell")
        # fit z(y) with errors in z; the angle from the vertical normal: tan = dy/dz
        out.append(_line_angle(y[k], zc[k], err[k], normal_along_u=False))
    return tuple(out)


@dataclass(frozen=True, eq=False)
class RefractionAngles:
    """A zone's angles on either side of a straight interface, read off its D = 1/2 line
    (:func:`refraction_angles`); angles from the interface normal with standard errors,
    the crossing (y, z) in mm."""

    before: MeasuredAngle
    after: MeasuredAngle
    mu_before: float
    mu_after: float
    crossing: np.ndarray

    @property
    def ratio(self):
        """(mu_before sin(before) / (mu_after sin(after)), its standard error): 1 obeys
        Snell's law."""
        r = self.mu_before * self.before.sine / (self.mu_after * self.after.sine)
        return r, r * math.hypot(self.before.sine_err / self.before.sine, self.after.sine_err / self.after.sine)


def refraction_angles(scene, ds, line, *, along="z", skip=1.0, reach=8.0, centres="half"):
    """Refraction angles of a zone at a straight interface, from its centre line.

    The centre line is read with errors (``centres="half"``: the D = 1/2 crossings,
    :func:`centre_points`; ``"erf"``: the erf-fit centres, :func:`erf_centre_points`;
    ``along="z"``: z at each column y, for zones that run across the cell; ``"y"``: y at
    each row z, for zones that rise); a weighted straight line is fitted on each side of
    the interface to the points between ``skip`` and ``skip + reach`` mm (measured along
    the interface normal) from it, and each line's angle is measured from the interface
    normal, with its standard error from the fit (scaled by the reduced chi^2 where it
    exceeds 1).

    Parameters
    ----------
    scene : model.Scene
    ds : xarray.Dataset
        The field (``D``, ``D_sem``).
    line : ((y0, z0), (y1, z1))
        Two points of the interface, mm.
    along : {"z", "y"}
        Which coordinate the centre line gives (see above).
    skip, reach : float
        The points used lie between ``skip`` and ``skip + reach`` mm from the interface.
    centres : {"half", "erf"}
        How the centre line is read (see above).

    Returns
    -------
    RefractionAngles
        ``before`` on the side of the zone's first points (smallest y or z), ``after`` on
        the other (rad from the interface normal, with standard errors), the friction of
        each side and the crossing (the mean of the points where the two fitted lines
        meet the interface), mm.
    """
    (y0, z0), (y1, z1) = line
    t = np.array([y1 - y0, z1 - z0], dtype=float)
    t /= np.linalg.norm(t)
    nrm = np.array([-t[1], t[0]])
    u, v, err = zone_centres(ds, along=along, centres=centres)
    pts = np.column_stack([u, v]) if along == "z" else np.column_stack([v, u])
    dist = (pts - np.array([y0, z0])) @ nrm
    first = np.sign(dist[0]) if dist.size else 1.0
    sides = []
    for sgn in (first, -first):
        k = (np.sign(dist) == sgn) & (np.abs(dist) > skip) & (np.abs(dist) < skip + reach)
        if k.sum() < 3:
            raise ValueError(f"fewer than 3 points of the D = 1/2 line lie {skip:g}-{skip + reach:g} mm from the "
                             "interface on one side")
        w = 1.0 / err[k]
        A = np.column_stack([np.ones(k.sum()), u[k]]) * w[:, None]
        coef = np.linalg.lstsq(A, v[k] * w, rcond=None)[0]
        cov = np.linalg.inv(A.T @ A)
        chi2 = float(np.sum((A @ coef - v[k] * w) ** 2)) / max(1, k.sum() - 2)
        sl, sl_err = coef[1], math.sqrt(cov[1, 1] * max(1.0, chi2))

        def angle_of(slope):
            d = np.array([1.0, slope]) if along == "z" else np.array([slope, 1.0])
            return math.acos(min(1.0, abs(d @ nrm) / np.linalg.norm(d)))

        ang = angle_of(sl)
        h = 1e-6 * max(1.0, abs(sl))
        dang = abs(angle_of(sl + h) - angle_of(sl - h)) / (2 * h) * sl_err
        mid = pts[k].mean(axis=0)
        # where this side's fitted line meets the interface
        c0 = coef[0]
        q0 = np.array([y0, z0]) @ nrm
        if along == "z":
            uu = (q0 - c0 * nrm[1]) / (nrm[0] + sl * nrm[1])
            hit = np.array([uu, c0 + sl * uu])
        else:
            uu = (q0 - c0 * nrm[0]) / (sl * nrm[0] + nrm[1])
            hit = np.array([c0 + sl * uu, uu])
        sides.append((MeasuredAngle(angle=float(ang), angle_err=float(dang), sine=float(math.sin(ang)),
                                    sine_err=float(abs(math.cos(ang)) * dang), points=int(k.sum())),
                      float(scene.mu_at(*mid)), hit))
    # the crossing: the mean of where the two fitted lines meet the interface
    cross = 0.5 * (sides[0][2] + sides[1][2])
    return RefractionAngles(before=sides[0][0], after=sides[1][0], mu_before=sides[0][1], mu_after=sides[1][1],
                            crossing=cross)


def interface_angles(path, *, line, skip=0.5, reach=10.0):
    """Angles (rad, from the interface normal) of the band on either side of where it
    first crosses a straight interface.

    Parameters
    ----------
    path : (N, 2) array
        Band vertices (y, z), mm.
    line : ((y0, z0), (y1, z1))
        Two points of the interface line.
    skip, reach : float
        The direction on each side is the mean direction from the crossing to the
        path points between ``skip`` and ``skip + reach`` mm from it (the path is
        resampled every 0.1 mm first).

    Returns
    -------
    InterfaceAngles
        ``theta_before``, ``theta_after`` (rad, from the interface normal, before and
        after the crossing along the path) and the ``crossing`` (y, z), mm.
    """
    (y0, z0), (y1, z1) = line
    t = np.array([y1 - y0, z1 - z0], dtype=float)
    t /= np.linalg.norm(t)
    nrm = np.array([-t[1], t[0]])
    side = (path - np.array([y0, z0])) @ nrm
    ch = np.nonzero(np.sign(side[:-1]) != np.sign(side[1:]))[0]
    if ch.size == 0:
        raise ValueError("the path does not cross the interface line")
    k = int(ch[0])
    f = side[k] / (side[k] - side[k + 1])
    cross = path[k] + f * (path[k + 1] - path[k])
    q = resample_path(path, 0.1)
    sq = (q - np.array([y0, z0])) @ nrm
    dist = np.hypot(*(q - cross).T)
    sel = (dist > skip) & (dist < skip + reach)

    def angle(mask):
        if not mask.any():
            raise ValueError("no band points between skip and skip + reach of the crossing")
        v = ((q[mask] - cross) / dist[mask][:, None]).mean(axis=0)
        v /= np.linalg.norm(v)
        return float(math.acos(min(1.0, abs(v @ nrm))))

    s0 = np.sign(side[k])
    return InterfaceAngles(angle(sel & (np.sign(sq) == s0)), angle(sel & (np.sign(sq) == -s0)), cross)


def resample_path(path, spacing):
    """The polyline ``path`` ((N, 2) array of (y, z), mm) resampled every ``spacing`` mm
    or less along its length, its own vertices kept (so kinks survive); a path of zero
    length is returned as a copy."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = s[-1]
    if L <= 0:
        return path.copy()
    n = max(2, int(math.ceil(L / spacing)))
    t = np.linspace(0.0, L, n + 1)
    # keep original corners too, so kinks survive
    t = np.unique(np.concatenate([t, s]))
    y = np.interp(t, s, path[:, 0])
    z = np.interp(t, s, path[:, 1])
    out = np.column_stack([y, z])
    keep = np.concatenate([[True], np.hypot(*np.diff(out, axis=0).T) > 1e-6 * max(L, 1.0)])
    out = out[keep]
    out[-1] = path[-1]
    return out
