"""Distances between segments and spheres, compiled with numba: the planner's and the guard's.

Both functions take a segment a-b, sphere centres (N, 3) and radii (N,), NaN radii meaning no
sphere, and measure gaps as distance to a centre minus the radius (negative: inside). Their
``_among`` forms test only the spheres of an index list, such as the ones a ``SphereIndex``
(``navsim.spatial``) finds near the segment: a sphere whose centre is farther from the segment
than its radius has a positive gap and cannot make the result negative, so for the sign of
the result (all the callers ask) the spheres within the largest radius of the segment suffice.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _gaps(a, b, centre, radius):
    """(smallest gap of the segment a-b, gap of a) to one sphere."""
    d0, d1, d2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    w0, w1, w2 = centre[0] - a[0], centre[1] - a[1], centre[2] - a[2]
    length2 = d0 * d0 + d1 * d1 + d2 * d2
    t = 0.0
    if length2 > 0.0:
        t = min(1.0, max(0.0, (w0 * d0 + w1 * d1 + w2 * d2) / length2))
    e0, e1, e2 = w0 - t * d0, w1 - t * d1, w2 - t * d2
    segment = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - radius
    return segment, np.sqrt(w0 * w0 + w1 * w1 + w2 * w2) - radius


@numba.njit(cache=True)
def segment_clearance(a, b, centres, radii):
    """Smallest (distance to centre - radius) over all spheres for the segment a-b (metres)."""
    best = np.inf
    for i in range(centres.shape[0]):
        if radii[i] == radii[i]:
            best = min(best, _gaps(a, b, centres[i], radii[i])[0])
    return best


@numba.njit(cache=True)
def segment_deepening(a, b, centres, radii):
    """How far the segment a-b goes deeper into a sphere than its start point is (metres).

    Per sphere i (NaN radii skipped), with g(x) = distance to centre - radius: the segment's
    smallest g minus min(0, g(a)). A value >= 0 means the segment enters no sphere its start
    lies outside of and goes no deeper into one its start lies inside. Returns the smallest
    such value over all spheres (inf for none), so a negative result is the worst breach.
    """
    best = np.inf
    for i in range(centres.shape[0]):
        if radii[i] == radii[i]:
            segment, start = _gaps(a, b, centres[i], radii[i])
            best = min(best, segment - min(0.0, start))
    return best


@numba.njit(cache=True)
def segment_clearance_among(a, b, centres, radii, among):
    """``segment_clearance`` over the spheres ``among`` only (indices into centres and radii)."""
    best = np.inf
    for n in range(among.shape[0]):
        i = among[n]
        if radii[i] == radii[i]:
            best = min(best, _gaps(a, b, centres[i], radii[i])[0])
    return best


@numba.njit(cache=True)
def segment_deepening_among(a, b, centres, radii, among):
    """``segment_deepening`` over the spheres ``among`` only (indices into centres and radii)."""
    best = np.inf
    for n in range(among.shape[0]):
        i = among[n]
        if radii[i] == radii[i]:
            segment, start = _gaps(a, b, centres[i], radii[i])
            best = min(best, segment - min(0.0, start))
    return best
