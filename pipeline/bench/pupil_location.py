"""Locating the pupil images of a pyramid's calibration frames, on real pupils.

A calibration frame (the PSF pushed far off the apex, onto one face) shows
one bright pupil image and faint light in the others. Real pupils are not
disks: spider vanes cut the lit image into pieces, a central obstruction or
a missing segment leaves holes and notches, the illumination varies across
the pupil and the edge can ring bright. What calibration needs is the
*outer* edge. So :func:`locate_pupil`

1. takes the frame's lit pixels (half the lit pupil's median level) and the
   position where a disk of the expected diameter covers most of them: the
   dominant image's centre, whatever pieces it is cut into;
2. follows 360 rays out from that centre and keeps, on each, the outermost
   crossing of half the ray's own interior level (so a gradient or a bright
   rim does not move the edge, and a ray along a vane or through a missing
   segment has no edge and is dropped);
3. fits a circle to those crossings with a robust loss, then rejects the
   crossings off it (notches of missing segments, the last pixels of a vane)
   and refits;

and refuses in one line a frame it cannot read as one pupil image: nothing
lit, a second image about as bright as the first, an image cut by the
detector's edge, too few edge crossings. :func:`check_layout` checks that
four located images sit on a square pyramid layout in the labels' order.

Coordinates: x = columns, y = rows, in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.optimize import least_squares

#: Rays along which the pupil edge is located.
N_RAYS = 360
#: Edge level, in units of the ray's interior intensity.
EDGE_LEVEL = 0.5
#: A ray whose interior is darker than this fraction of the frame's lit level has no edge (vane, notch).
DARK_RAY = 0.3
#: A second lit region larger than this fraction of the pupil image's lit area is a second pupil image.
SECOND_IMAGE = 0.25
#: The lit pupil's level must exceed the frame's noise (rms of its negative pixels) this many times.
SIGNAL_TO_NOISE = 10.0
#: Relative tolerance of the square layout: sides, diagonals, their ratio to sqrt 2.
LAYOUT_TOLERANCE = 0.10


@dataclass(frozen=True)
class PupilImage:
    """One pupil image on the detector.

    Attributes
    ----------
    centre : (float, float)
        Centre (x, y), detector pixels.
    diameter : float
        Fitted outer edge circle's diameter, pixels.
    level : float
        Median intensity of the lit pupil (counts): the face's throughput times the source's.
    n_edge : int
        Edge crossings the circle was fitted to (of :data:`N_RAYS`).
    """

    centre: tuple
    diameter: float
    level: float
    n_edge: int = N_RAYS


def _disk(diameter: float) -> np.ndarray:
    r = diameter / 2
    c = np.arange(-int(np.ceil(r)), int(np.ceil(r)) + 1)
    return (np.hypot(*np.meshgrid(c, c)) <= r).astype(float)


def _centre_guess(lit: np.ndarray, diameter: float) -> tuple:
    """(x, y) where a disk of ``diameter`` covers the most lit pixels (centroid of the near-maxima)."""
    from scipy.signal import fftconvolve   # scipy.signal takes ~0.4 s to import: only this needs it

    cover = fftconvolve(lit.astype(float), _disk(diameter), mode="same")
    top = cover >= cover.max() - max(1.0, 0.005 * cover.max())
    ys, xs = np.nonzero(top)
    w = cover[ys, xs]
    # Only the near-maxima connected to the best one: a second image elsewhere does not pull the centre.
    labels, _ = ndimage.label(top)
    best = labels[np.unravel_index(np.argmax(cover), cover.shape)]
    keep = labels[ys, xs] == best
    return float(np.average(xs[keep], weights=w[keep])), float(np.average(ys[keep], weights=w[keep]))


def _illumination(frame, lit, centre, radius):
    """The lit pupil's illumination as a plane ``a + b x + c y`` (least squares over the lit pixels
    within ``radius`` of ``centre``): a gradient across the pupil, without its vanes and holes."""
    rows, cols = frame.shape
    yy, xx = np.mgrid[:rows, :cols]
    sel = lit & (np.hypot(xx - centre[0], yy - centre[1]) < radius)
    if sel.sum() < 10:
        return np.array([float(np.median(frame[lit])), 0.0, 0.0])
    a = np.column_stack([np.ones(int(sel.sum())), xx[sel], yy[sel]])
    return np.linalg.lstsq(a, frame[sel], rcond=None)[0]


def _edge_crossings(frame, centre, r_min, r_max, plane, level):
    """Per ray, the outermost crossing of half the illumination ``plane`` at the edge (NaN where none).

    A ray whose samples between ``r_min`` and the edge stay darker than :data:`DARK_RAY` times
    the illumination (a ray along a vane, or through a missing segment) has no edge.
    """
    angles = 2 * np.pi * np.arange(N_RAYS) / N_RAYS
    r = np.arange(r_min, r_max, 0.05)
    xs = centre[0] + np.cos(angles)[:, None] * r
    ys = centre[1] + np.sin(angles)[:, None] * r
    g = ndimage.map_coordinates(frame, [ys, xs], order=1, mode="constant", cval=0.0)
    # The illumination where each ray meets the edge (the plane at ~0.9 of the search's middle radius).
    re = 0.5 * (r_min + r_max)
    local = plane[0] + plane[1] * (centre[0] + re * np.cos(angles)) + plane[2] * (centre[1] + re * np.sin(angles))
    local = np.maximum(local, 0.2 * level)
    out = np.full(N_RAYS, np.nan)
    for k in range(N_RAYS):
        above = g[k] >= EDGE_LEVEL * local[k]
        if not np.any(g[k][r < re] > DARK_RAY * local[k]):
            continue
        idx = np.nonzero(above[:-1] & ~above[1:])[0]
        if idx.size:
            i = idx[-1]
            t = (g[k, i] - EDGE_LEVEL * local[k]) / (g[k, i] - g[k, i + 1])
            out[k] = r[i] + t * (r[i + 1] - r[i])
    return angles, out


def _fit_circle(x, y):
    """Algebraic least-squares circle ``x^2 + y^2 + D x + E y + F = 0`` -> (cx, cy, R)."""
    a = np.column_stack([x, y, np.ones_like(x)])
    (d, e, f), *_ = np.linalg.lstsq(a, -(x**2 + y**2), rcond=None)
    cx, cy = -d / 2, -e / 2
    return cx, cy, float(np.sqrt(max(cx**2 + cy**2 - f, 0.0)))


def _robust_circle(x, y):
    """Circle through edge points with outliers (notches): robust geometric fit, then refits on inliers.

    Returns (cx, cy, R, inliers).
    """
    c0 = np.asarray(_fit_circle(x, y))
    sol = least_squares(lambda p: np.hypot(x - p[0], y - p[1]) - p[2], c0, loss="soft_l1", f_scale=0.5)
    cx, cy, rad = sol.x
    ok = np.ones(x.size, bool)
    for _ in range(3):
        dist = np.hypot(x - cx, y - cy) - rad
        mad = np.median(np.abs(dist[ok])) + 1e-3
        ok = np.abs(dist) < max(4 * mad, 0.3)
        if ok.sum() < 20:
            break
        cx, cy, rad = _fit_circle(x[ok], y[ok])
    return cx, cy, abs(rad), ok


def locate_pupil(frame: np.ndarray, name: str = "frame", diameter_guess: float | None = None) -> PupilImage:
    """Locate the dominant pupil image of a frame: its outer edge, to sub-pixel precision.

    Parameters
    ----------
    frame : ndarray, shape (rows, cols)
        Dark-subtracted intensity in which one pupil image holds most of the light.
    name : str
        Names the frame in error messages.
    diameter_guess : float, optional
        Expected diameter, pixels (a manifest's ``pupil.diameter_px``); it only seeds the
        search. Default: from the lit area.

    Raises
    ------
    ValueError
        One line naming ``name`` and what was seen: no lit pupil image, a second one, an
        image cut by the frame's edge, no edge.
    """
    f = np.asarray(frame, dtype=float)
    rows, cols = f.shape
    top = np.percentile(f, 99.5)
    if not np.isfinite(top) or top <= 0:
        raise ValueError(f"{name}: no illuminated pupil image found (the frame is dark)")
    level = float(np.median(f[f > 0.25 * top]))        # the lit pupil's typical level: a rim is a few pixels
    neg = f[f < 0]                                      # only noise about zero goes below it
    noise = float(np.sqrt(np.mean(neg**2))) if neg.size else 0.0
    if level <= SIGNAL_TO_NOISE * noise:
        raise ValueError(f"{name}: no illuminated pupil image found (lit level {level:.3g} counts, noise "
                         f"{noise:.3g} counts)")
    lit = f > EDGE_LEVEL * level
    if lit.mean() > 0.9:
        raise ValueError(f"{name}: no pupil image: {lit.mean():.0%} of the frame is lit (a bias without a dark?)")
    labels, n = ndimage.label(lit)
    sizes = ndimage.sum_labels(np.ones_like(f), labels, index=np.arange(1, n + 1)) if n else np.zeros(0)
    if n == 0 or sizes.max() < 10:
        raise ValueError(f"{name}: no illuminated pupil image found (no lit region over 10 px)")
    d = float(diameter_guess) if diameter_guess else 2 * np.sqrt(sizes.max() / np.pi)
    cx, cy = _centre_guess(lit, d)
    for _ in range(3):
        r_max = 0.575 * d + 3            # beyond a diameter 15 % over the guess, short of the next image
        plane = _illumination(f, lit, (cx, cy), 0.4 * d)
        angles, r = _edge_crossings(f, (cx, cy), 0.25 * d, r_max, plane, level)
        ok = np.isfinite(r)
        if ok.sum() < 20:
            raise ValueError(f"{name}: no pupil edge found around ({cx:.1f}, {cy:.1f}) "
                             f"({int(ok.sum())} of {N_RAYS} rays crossed one)")
        x, y = cx + r[ok] * np.cos(angles[ok]), cy + r[ok] * np.sin(angles[ok])
        cx, cy, rad, inl = _robust_circle(x, y)
        if rad < 3:
            raise ValueError(f"{name}: the brightest region is {2 * rad:.1f} px across, not a pupil image")
        d = 2 * rad
    n_edge = int(inl.sum())
    if n_edge < 20:
        raise ValueError(f"{name}: pupil edge not found ({n_edge} consistent crossings of {N_RAYS} rays)")
    if cx - rad < -0.5 or cy - rad < -0.5 or cx + rad > cols - 0.5 or cy + rad > rows - 0.5:
        raise ValueError(f"{name}: the pupil image (centre ({cx:.1f}, {cy:.1f}), {2 * rad:.1f} px across) is cut "
                         f"by the detector's edge ({cols} x {rows} px)")
    yy, xx = np.mgrid[:rows, :cols]
    inside = np.hypot(xx - cx, yy - cy) <= rad + 2
    area = float((lit & inside).sum())
    out_labels, m = ndimage.label(lit & ~inside)
    if m:
        out_sizes = ndimage.sum_labels(np.ones_like(f), out_labels, index=np.arange(1, m + 1))
        k = int(np.argmax(out_sizes))
        if out_sizes[k] > SECOND_IMAGE * area:
            sy, sx = ndimage.center_of_mass(out_labels == k + 1)
            raise ValueError(f"{name}: two pupil images are lit: one at ({cx:.1f}, {cy:.1f}), {area:.0f} px, and "
                             f"another at ({sx:.1f}, {sy:.1f}), {out_sizes[k]:.0f} px (one face per frame expected)")
    return PupilImage(centre=(float(cx), float(cy)), diameter=float(2 * rad), level=level, n_edge=n_edge)


def check_layout(centres, labels, diameters=None, tolerance: float = LAYOUT_TOLERANCE) -> None:
    """Refuse four image centres that are not a square pyramid layout in the labels' order.

    Parameters
    ----------
    centres : ndarray, shape (4, 2)
        Located centres (x, y), in the order of ``labels``.
    labels : sequence of str
        The quadrant label of each centre (``"+x+y"`` ...): opposite labels must sit at
        opposite corners of the square (either orientation, any rotation).
    diameters : sequence of float, optional
        The images' diameters: images closer than half a diameter are one image located twice.
    tolerance : float
        Relative tolerance on the sides, the diagonals and their ratio (sqrt 2).

    Raises
    ------
    ValueError
        One line naming ``calibration.pupil_quadrants`` and the numbers that failed.
    """
    c = {lab: np.asarray(v, float) for lab, v in zip(labels, centres)}
    diag = [np.linalg.norm(c["+x+y"] - c["-x-y"]), np.linalg.norm(c["-x+y"] - c["+x-y"])]
    ring = ["+x+y", "-x+y", "-x-y", "+x-y"]
    sides = [np.linalg.norm(c[ring[k]] - c[ring[(k + 1) % 4]]) for k in range(4)]
    where = "; ".join(f"{lab} ({v[0]:.1f}, {v[1]:.1f})" for lab, v in c.items())
    if diameters is not None and min(sides + diag) < 0.5 * float(np.mean(diameters)):
        raise ValueError(f"calibration.pupil_frames: two frames show the same pupil image ({where})")
    s, dg = float(np.mean(sides)), float(np.mean(diag))
    bad = []
    if max(abs(v / s - 1) for v in sides) > tolerance:
        bad.append("sides " + ", ".join(f"{v:.1f}" for v in sides) + " px")
    if max(abs(v / dg - 1) for v in diag) > tolerance:
        bad.append("diagonals " + ", ".join(f"{v:.1f}" for v in diag) + " px")
    if abs(dg / s / np.sqrt(2) - 1) > tolerance:
        bad.append(f"diagonal / side {dg / s:.2f} (square: 1.41)")
    if bad:
        raise ValueError(f"calibration.pupil_quadrants: the four pupil images are not a square pyramid layout in "
                         f"the labels' order ({'; '.join(bad)}; tolerance {tolerance:.0%}): {where}")


def check_triangle_layout(centres, directions, diameters=None, tolerance: float = LAYOUT_TOLERANCE) -> None:
    """Refuse three image centres that are not a 3-sided pyramid's layout for their push directions.

    The images of a 3-sided pyramid sit at the corners of an equilateral triangle around the
    undeviated pupil, each displaced along the direction its frame's PSF was pushed (the face
    the PSF lands on deviates the beam towards that side).

    Parameters
    ----------
    centres : ndarray, shape (3, 2)
        Located centres (x, y), in the order of ``directions``.
    directions : sequence of float
        Degrees from +x towards +y: where each frame's PSF was pushed.
    diameters : sequence of float, optional
        The images' diameters: images closer than half a diameter are one image located twice.
    tolerance : float
        Relative tolerance on the sides; each image's direction from the triangle's centre must be
        within ``tolerance`` of a turn (36 degrees at 10 %) of its push's.

    Raises
    ------
    ValueError
        One line naming ``calibration.pupil_directions`` (or ``calibration.pupil_frames``) and the numbers.
    """
    c = np.asarray(centres, float)
    where = "; ".join(f"{d:g} deg ({v[0]:.1f}, {v[1]:.1f})" for d, v in zip(directions, c))
    sides = [float(np.linalg.norm(c[k] - c[(k + 1) % 3])) for k in range(3)]
    if diameters is not None and min(sides) < 0.5 * float(np.mean(diameters)):
        raise ValueError(f"calibration.pupil_frames: two frames show the same pupil image ({where})")
    s = float(np.mean(sides))
    if max(abs(v / s - 1) for v in sides) > tolerance:
        raise ValueError(f"calibration.pupil_directions: the three pupil images are not an equilateral triangle "
                         f"(sides {', '.join(f'{v:.1f}' for v in sides)} px; tolerance {tolerance:.0%}): {where}")
    rel = c - c.mean(axis=0)
    seen = np.rad2deg(np.arctan2(rel[:, 1], rel[:, 0]))
    off = (seen - np.asarray(directions, float) + 180) % 360 - 180
    if np.max(np.abs(off)) > 360 * tolerance:
        if np.all(np.abs((off + 360) % 360 - 180) < 360 * tolerance):
            why = "each sits opposite to its push (a mirrored 3-sided pyramid is not modelled)"
        else:
            why = "they do not sit towards their pushes in the directions' order"
        raise ValueError(f"calibration.pupil_directions: {why}: seen at "
                         f"{', '.join(f'{v:.0f}' for v in seen)} deg: {where}")
