"""Convex polygon geometry in the plane, counter-clockwise (ccw) vertex order, metres.

A polygon is an (N, 2) array (or a sequence of (x, y) pairs) listing its vertices ccw without
repeating the first; edge ``i`` runs from ``poly[i]`` to ``poly[(i + 1) % N]``. For a ccw edge
a→b the signed line distance ``d = ((b − a) × (p − a)) / ‖b − a‖`` is positive on the inside.

These functions run every control tick on polygons of 4–16 vertices, so they work on plain
Python floats (faster than numpy at this size); they accept arrays and lists of pairs alike.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from balancebot.core.types import FloatArray

Point = Sequence[float]
Points = FloatArray | Sequence[Sequence[float]]

_EPS = 1e-12
_MERGE_M = 1e-9  # m, vertices closer than this are one


def _pts(poly: Points) -> list[tuple[float, float]]:
    """Vertices as a list of float pairs."""
    rows = poly.tolist() if isinstance(poly, np.ndarray) else poly
    return [(float(x), float(y)) for x, y in rows]


def _array(pts: list[tuple[float, float]]) -> FloatArray:
    return np.array(pts, dtype=float).reshape(-1, 2)


def area(poly: Points) -> float:
    """Signed area [m²] by the shoelace formula: > 0 for a ccw polygon.

    >>> area([(0, 0), (1, 0), (1, 1), (0, 1)])
    1.0
    >>> area([(0, 0), (0, 1), (1, 1), (1, 0)])  # the same square clockwise
    -1.0
    """
    pts = _pts(poly)
    s = 0.0
    x0, y0 = pts[-1]
    for x1, y1 in pts:
        s += x0 * y1 - x1 * y0
        x0, y0 = x1, y1
    return 0.5 * s


def ensure_ccw(poly: Points) -> FloatArray:
    """The polygon with its vertices in ccw order (reversed if it was clockwise).

    >>> ensure_ccw([(0, 0), (0, 1), (1, 1), (1, 0)]).tolist()
    [[1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]]
    """
    arr = np.asarray(poly, dtype=float).reshape(-1, 2)
    return arr[::-1].copy() if area(arr) < 0 else arr.copy()


def is_convex_ccw(poly: Points) -> bool:
    """True for a simple convex polygon listed ccw: ≥ 3 vertices, no repeated neighbours, every
    turn left or straight (within rounding), the edges winding exactly once, positive area.

    >>> is_convex_ccw([(0, 0), (1, 0), (1, 1), (0, 1)])
    True
    >>> is_convex_ccw([(0, 0), (2, 0), (1, 1), (2, 2), (0, 2)])  # a notch at (1, 1)
    False
    """
    pts = _pts(poly)
    n = len(pts)
    if n < 3 or not all(math.isfinite(c) for p in pts for c in p):
        return False
    scale = max(max(abs(c) for c in p) for p in pts) or 1.0
    tol = _EPS * scale * scale
    winding = 0.0
    for i in range(n):
        ax, ay = pts[i - 1]
        ox, oy = pts[i]
        bx, by = pts[(i + 1) % n]
        e0x, e0y, e1x, e1y = ox - ax, oy - ay, bx - ox, by - oy
        if e1x == 0.0 and e1y == 0.0:
            return False
        turn = e0x * e1y - e0y * e1x
        if turn < -tol:
            return False
        winding += math.atan2(turn, e0x * e1x + e0y * e1y)
    return abs(winding - 2.0 * math.pi) < 1e-6 and area(pts) > tol


def convex_hull(points: Points) -> FloatArray:
    """Convex hull (K, 2), ccw, without collinear vertices (Andrew's monotone chain).

    The inner point (1, 1) and the edge midpoint (1, 0) are dropped:

    >>> convex_hull([(0, 0), (2, 0), (1, 1), (2, 2), (0, 2), (1, 0)]).tolist()
    [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
    """
    return _array(_hull(_pts(points)))


def _hull(pts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    pts = sorted(set(pts))
    if len(pts) < 3:
        return pts
    chains = []
    for seq in (pts, pts[::-1]):
        chain: list[tuple[float, float]] = []
        for p in seq:
            px, py = p
            while len(chain) >= 2:
                (ox, oy), (ax, ay) = chain[-2], chain[-1]
                if (ax - ox) * (py - oy) - (ay - oy) * (px - ox) > 0.0:
                    break
                chain.pop()
            chain.append(p)
        chains.append(chain[:-1])
    return chains[0] + chains[1]


class ConvexPolygon:
    """A convex ccw polygon with its edges precomputed, for repeated queries every tick.

    Edge i: origin ``a_i``, direction ``e_i = a_{i+1} − a_i``, inward unit normal ``n_i``;
    its line is ``n_i · x = c_i``.

    >>> square = ConvexPolygon([(0, 0), (1, 0), (1, 1), (0, 1)])
    >>> square.signed_distance((0.5, 0.5)), square.signed_distance((2, 0.5))
    (-0.5, 1.0)
    """

    __slots__ = ("vertices", "_lines", "_segments")

    def __init__(self, poly: Points):
        self.vertices = _pts(poly)
        self._lines: list[tuple[float, float, float]] = []
        self._segments: list[tuple[float, float, float, float, float]] = []
        for (ax, ay), (bx, by) in zip(
            self.vertices, self.vertices[1:] + self.vertices[:1], strict=True
        ):
            ex, ey = bx - ax, by - ay
            ll = ex * ex + ey * ey
            norm = math.sqrt(ll) or 1.0
            nx, ny = -ey / norm, ex / norm
            self._lines.append((nx, ny, nx * ax + ny * ay))
            self._segments.append((ax, ay, ex, ey, 1.0 / ll if ll else 0.0))

    def line_distances(self, p: Point) -> list[float]:
        """Signed distance [m] from p to the line of each edge, ``n_i · p − c_i`` (> 0 inside).

        >>> ConvexPolygon([(0, 0), (1, 0), (1, 1), (0, 1)]).line_distances((0.5, 0.25))
        [0.25, 0.5, 0.75, 0.5]
        """
        px, py = p[0], p[1]
        return [nx * px + ny * py - c for nx, ny, c in self._lines]

    def _segment_distance2(self, i: int, px: float, py: float) -> float:
        """Squared distance [m²] from p to the segment of edge i."""
        ax, ay, ex, ey, inv_ll = self._segments[i]
        qx, qy = px - ax, py - ay
        s = (qx * ex + qy * ey) * inv_ll
        s = 0.0 if s < 0.0 else 1.0 if s > 1.0 else s
        dx, dy = qx - s * ex, qy - s * ey
        return dx * dx + dy * dy

    def edge_distances(self, p: Point) -> list[float]:
        """Distance [m] from p to each edge segment.

        From (2, 0.5) the right edge is 1 away, the bottom and top edges √1.25 (their ends):

        >>> d = ConvexPolygon([(0, 0), (1, 0), (1, 1), (0, 1)]).edge_distances((2, 0.5))
        >>> [round(x, 3) for x in d]
        [1.118, 1.0, 1.118, 2.0]
        """
        px, py = p[0], p[1]
        return [math.sqrt(self._segment_distance2(i, px, py)) for i in range(len(self._lines))]

    def signed_distance(self, p: Point) -> float:
        """< 0 inside (−min line distance), > 0 outside, 0 on the border [m].

        Outside it is the distance to the nearest edge segment: ``−d_i`` for the most violated
        edge i when p projects onto its segment (the polygon lies in that edge's half-plane),
        else the nearest segment among the edges whose line p violates (the nearest border
        point lies on one of them, convexity); never below ``−d_i``, so the sign is exact.

        Beyond a corner it is the distance to that corner:

        >>> ConvexPolygon([(0, 0), (1, 0), (1, 1), (0, 1)]).signed_distance((2, 2))
        1.4142135623730951
        """
        d = self.line_distances(p)
        worst = min(d)
        if worst >= 0.0:
            return -worst
        px, py = p[0], p[1]
        ax, ay, ex, ey, inv_ll = self._segments[d.index(worst)]
        if 0.0 <= ((px - ax) * ex + (py - ay) * ey) * inv_ll <= 1.0:
            return -worst
        best = math.inf
        for i, di in enumerate(d):
            if di < 0.0:
                dd = self._segment_distance2(i, px, py)
                if dd < best:
                    best = dd
        best = math.sqrt(best)
        return best if best > -worst else -worst

    def nearest_edge(self, p: Point) -> int:
        """Index i of the edge nearest to p (segment distance).

        >>> ConvexPolygon([(0, 0), (1, 0), (1, 1), (0, 1)]).nearest_edge((0.5, -0.3))
        0
        """
        d = self.edge_distances(p)
        return d.index(min(d))

    def exit_edge(self, p_in: Point, p_out: Point) -> int | None:
        """Edge through which the segment p_in→p_out leaves the polygon (Cyrus–Beck).

        ``p_in`` inside, ``p_out`` on or beyond the border: of the edges whose line the segment
        reaches (d_out ≤ 0 < d_in) the one reached first, at ``t = d_in / (d_in − d_out)``.
        None when the segment reaches no edge line (p_out strictly inside).

        >>> square = ConvexPolygon([(0, 0), (1, 0), (1, 1), (0, 1)])
        >>> square.exit_edge((0.5, 0.5), (0.5, 1.5))  # up, through the top edge (1, 1)→(0, 1)
        2
        >>> square.exit_edge((0.5, 0.5), (0.6, 0.6)) is None
        True
        """
        best, best_t = None, math.inf
        d_out = self.line_distances(p_out)
        for i, (a, b) in enumerate(zip(self.line_distances(p_in), d_out, strict=True)):
            if b <= 0.0 < a and a / (a - b) < best_t:
                best, best_t = i, a / (a - b)
        return best


def signed_distance(poly: Points, p: Point) -> float:
    """Signed distance [m] from p to the border of a convex ccw polygon: < 0 inside, > 0
    outside, 0 on the border (see :meth:`ConvexPolygon.signed_distance`).

    >>> square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    >>> signed_distance(square, (0.5, 0.75)), signed_distance(square, (0.5, 1.25))
    (-0.25, 0.25)
    """
    return ConvexPolygon(poly).signed_distance((float(p[0]), float(p[1])))


def contains(poly: Points, p: Point) -> bool:
    """True when p lies inside the convex ccw polygon or on its border.

    >>> square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    >>> contains(square, (0.5, 0.5)), contains(square, (1.0, 0.5)), contains(square, (1.5, 0.5))
    (True, True, False)
    """
    return signed_distance(poly, p) <= 0.0


def nearest_edge(poly: Points, p: Point) -> int:
    """Index i of the edge poly[i]→poly[i+1] nearest to p (segment distance).

    >>> nearest_edge([(0, 0), (1, 0), (1, 1), (0, 1)], (1.2, 0.5))  # the edge (1, 0)→(1, 1)
    1
    """
    return ConvexPolygon(poly).nearest_edge((float(p[0]), float(p[1])))


def exit_edge(poly: Points, p_in: Point, p_out: Point) -> int | None:
    """Edge index through which the segment p_in→p_out leaves the convex ccw polygon, or None
    (see :meth:`ConvexPolygon.exit_edge`).

    >>> exit_edge([(0, 0), (1, 0), (1, 1), (0, 1)], (0.5, 0.5), (-1.0, 0.5))  # out to the left
    3
    """
    q_in, q_out = (float(p_in[0]), float(p_in[1])), (float(p_out[0]), float(p_out[1]))
    return ConvexPolygon(poly).exit_edge(q_in, q_out)


def mirror_across_line(p: Point, a: Point, b: Point) -> FloatArray:
    """Reflection (2,) of p across the line through a and b: p' = 2·proj(p) − p.

    >>> mirror_across_line((1, 2), (0, 0), (1, 0)).tolist()  # across the x axis
    [1.0, -2.0]
    """
    ax, ay = float(a[0]), float(a[1])
    ex, ey = float(b[0]) - ax, float(b[1]) - ay
    qx, qy = float(p[0]) - ax, float(p[1]) - ay
    s = (qx * ex + qy * ey) / (ex * ex + ey * ey)
    return np.array((ax + 2.0 * s * ex - qx, ay + 2.0 * s * ey - qy))


def _clip_halfplane(
    pts: list[tuple[float, float]], a: tuple[float, float], b: tuple[float, float], offset: float
) -> list[tuple[float, float]]:
    """Keep the part of pts left of the directed line a→b moved inward by ``offset`` [m]."""
    ax, ay = a
    ex, ey = b[0] - ax, b[1] - ay
    norm = math.hypot(ex, ey)
    if norm == 0.0:
        return pts

    def side(p: tuple[float, float]) -> float:
        return (ex * (p[1] - ay) - ey * (p[0] - ax)) / norm - offset

    out: list[tuple[float, float]] = []
    if not pts:
        return out
    prev = pts[-1]
    s_prev = side(prev)
    for cur in pts:
        s_cur = side(cur)
        if (s_cur >= 0.0) != (s_prev >= 0.0):
            t = s_prev / (s_prev - s_cur)
            out.append((prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])))
        if s_cur >= 0.0:
            out.append(cur)
        prev, s_prev = cur, s_cur
    return out


def simplify(poly: Points, tol: float) -> FloatArray:
    """The convex ccw polygon without the vertices lying within ``tol`` [m] of the chord
    between their neighbours (repeated or nearly collinear ones); dropping a vertex of a convex
    polygon keeps it convex. An empty (0, 2) array when fewer than 3 vertices are left.

    >>> simplify([(0, 0), (0.5, 0), (1, 0), (1, 1), (0, 1)], 1e-6).tolist()  # (0.5, 0) goes
    [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
    """
    return _tidy(_pts(poly), tol)


def _tidy(pts: list[tuple[float, float]], tol: float = _MERGE_M) -> FloatArray:
    """Convex hull of pts, simplified with ``tol`` (see :func:`simplify`)."""
    kept = _hull(pts)
    changed = True
    while changed and len(kept) >= 3:
        changed = False
        for i in range(len(kept)):
            (ax, ay), (vx, vy), (bx, by) = kept[i - 1], kept[i], kept[(i + 1) % len(kept)]
            chord = math.hypot(bx - ax, by - ay)
            if abs((bx - ax) * (vy - ay) - (by - ay) * (vx - ax)) <= tol * max(chord, tol):
                del kept[i]
                changed = True
                break
    return _array(kept) if len(kept) >= 3 and area(kept) > _EPS**2 else np.empty((0, 2))


def clip_convex(subject: Points, clip: Points) -> FloatArray:
    """Intersection (K, 2) ccw of two convex ccw polygons (Sutherland–Hodgman); (0, 2) when
    they do not overlap.

    Two unit squares overlapping by a quarter:

    >>> a, b = [(0, 0), (1, 0), (1, 1), (0, 1)], [(0.5, 0.5), (1.5, 0.5), (1.5, 1.5), (0.5, 1.5)]
    >>> clip_convex(a, b).tolist()
    [[0.5, 0.5], [1.0, 0.5], [1.0, 1.0], [0.5, 1.0]]
    """
    out, cpts = _pts(subject), _pts(clip)
    for i in range(len(cpts)):
        out = _clip_halfplane(out, cpts[i], cpts[(i + 1) % len(cpts)], 0.0)
    return _tidy(out)


def shrink(poly: Points, margin: float) -> FloatArray:
    """The convex ccw polygon with every edge moved inward by ``margin`` [m] (the points at
    least ``margin`` inside); (0, 2) when nothing is left.

    >>> shrink([(0, 0), (2, 0), (2, 2), (0, 2)], 0.5).tolist()
    [[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [0.5, 1.5]]
    >>> shrink([(0, 0), (2, 0), (2, 2), (0, 2)], 1.5).shape
    (0, 2)
    """
    pts = _pts(poly)
    out = list(pts)
    for i in range(len(pts)):
        out = _clip_halfplane(out, pts[i], pts[(i + 1) % len(pts)], margin)
    return _tidy(out)


def clip_halfplanes(poly: Points, normals: Points, offsets: Sequence[float]) -> FloatArray:
    """The part of a convex ccw polygon where ``n_k · x ≤ h_k`` for every unit normal n_k and
    offset h_k [m]; (0, 2) when nothing is left.

    The unit square where x ≤ 0.25:

    >>> clip_halfplanes([(0, 0), (1, 0), (1, 1), (0, 1)], [(1.0, 0.0)], [0.25]).tolist()
    [[0.0, 0.0], [0.25, 0.0], [0.25, 1.0], [0.0, 1.0]]
    """
    out = _pts(poly)
    for (nx, ny), h in zip(_pts(normals), offsets, strict=True):
        # the line n·x = h, directed so that its left side is n·x ≤ h
        a = (nx * h, ny * h)
        out = _clip_halfplane(out, a, (a[0] - ny, a[1] + nx), 0.0)
    return _tidy(out)
