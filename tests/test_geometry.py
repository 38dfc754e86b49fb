"""Convex polygon geometry: properties (hypothesis) and a few worked examples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from balancebot.core.geometry import (
    ConvexPolygon,
    area,
    clip_convex,
    clip_halfplanes,
    contains,
    convex_hull,
    ensure_ccw,
    exit_edge,
    is_convex_ccw,
    mirror_across_line,
    nearest_edge,
    shrink,
    signed_distance,
)

coord = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord)
far_point = st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))


@st.composite
def convex_polygons(draw: st.DrawFn) -> np.ndarray:
    """Convex ccw polygons of 3–16 vertices, not too thin (area > 0.01 m²)."""
    hull = convex_hull(np.array(draw(st.lists(point, min_size=3, max_size=16))))
    assume(len(hull) >= 3 and area(hull) > 0.01)
    return hull


SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def test_square_examples() -> None:
    assert signed_distance(SQUARE, (0.5, 0.5)) == pytest.approx(-0.5)
    assert signed_distance(SQUARE, (0.5, 0.0)) == 0.0
    assert signed_distance(SQUARE, (2.0, 0.5)) == pytest.approx(1.0)
    assert signed_distance(SQUARE, (2.0, 2.0)) == pytest.approx(math.sqrt(2.0))
    assert nearest_edge(SQUARE, (0.5, -0.2)) == 0
    assert nearest_edge(SQUARE, (1.3, 0.6)) == 1
    assert nearest_edge(SQUARE, (0.5, 0.9)) == 2
    assert area(SQUARE) == 1.0
    assert not is_convex_ccw(SQUARE[::-1])
    np.testing.assert_array_equal(ensure_ccw(SQUARE[::-1]), SQUARE)
    np.testing.assert_allclose(mirror_across_line((0.2, 0.3), (0.0, 1.0), (1.0, 1.0)), [0.2, 1.7])


def test_is_convex_ccw_rejects_bad_polygons() -> None:
    assert is_convex_ccw([[0, 0], [2, 0], [2, 0], [2, 1]]) is False  # repeated vertex
    assert is_convex_ccw([[0, 0], [2, 0], [1, 0.2], [2, 1], [0, 1]]) is False  # reflex vertex
    star = [[math.cos(a), math.sin(a)] for a in np.arange(5) * 4 * math.pi / 5]
    assert is_convex_ccw(star) is False  # self-intersecting, winds twice
    assert is_convex_ccw([[0, 0], [1, 0]]) is False
    assert is_convex_ccw([[0, 0], [1, 0], [float("nan"), 1]]) is False
    assert is_convex_ccw([[0, 0], [1, 0], [2, 0], [2, 1], [0, 1]]) is True  # collinear is fine


def test_exit_edge_first_line_reached() -> None:
    # from the centre towards (3, 0.5): the segment crosses the line of edge 2 (y = 1) only
    # beyond x = 1, after leaving through edge 1 (x = 1)
    assert exit_edge(SQUARE, (0.5, 0.5), (3.0, 0.9)) == 1
    assert exit_edge(SQUARE, (0.5, 0.5), (0.9, 3.0)) == 2
    assert exit_edge(SQUARE, (0.5, 0.5), (0.6, 0.6)) is None
    assert exit_edge(SQUARE, (0.5, 0.5), (1.0, 0.5)) == 1  # reaching the border counts


@given(convex_polygons(), far_point)
def test_containment_agrees_with_signed_distance(poly: np.ndarray, p: tuple) -> None:
    d = signed_distance(poly, p)
    assert contains(poly, p) == (d <= 0.0)
    assert d == ConvexPolygon(poly.tolist()).signed_distance(p)


@given(convex_polygons(), far_point)
def test_signed_distance_is_the_distance_to_the_border(poly: np.ndarray, p: tuple) -> None:
    """|d| equals the distance to the densely sampled border."""
    n = len(poly)
    s = np.linspace(0.0, 1.0, 2001)[:, None]
    border = np.concatenate([poly[i] + s * (poly[(i + 1) % n] - poly[i]) for i in range(n)])
    dense = np.min(np.hypot(*(border - np.asarray(p)).T))
    assert abs(signed_distance(poly, p)) == pytest.approx(dense, abs=2e-3)


@given(convex_polygons(), st.data(), st.floats(0.0, 1.0))
def test_point_on_an_edge_has_distance_zero(poly: np.ndarray, data: st.DataObject, t: float):
    i = data.draw(st.integers(0, len(poly) - 1))
    a, b = poly[i], poly[(i + 1) % len(poly)]
    p = a + t * (b - a)
    assert signed_distance(poly, p) == pytest.approx(0.0, abs=1e-12)


@given(point, point, point)
def test_mirror_is_an_involution_preserving_distance_and_flipping_side(p, a, b) -> None:
    ab = np.subtract(b, a)
    assume(np.hypot(*ab) > 1e-3)

    def side(q: np.ndarray) -> float:
        """Signed distance to the line a→b."""
        qa = np.subtract(q, a)
        return float((ab[0] * qa[1] - ab[1] * qa[0]) / np.hypot(*ab))

    m = mirror_across_line(p, a, b)
    np.testing.assert_allclose(mirror_across_line(m, a, b), p, atol=1e-9)
    assert abs(side(m)) == pytest.approx(abs(side(p)), abs=1e-9)  # same distance to the line
    assert side(m) == pytest.approx(-side(p), abs=1e-9)  # on the other side


@given(st.lists(point, min_size=3, max_size=40))
def test_convex_hull_contains_all_points_and_is_convex_ccw(points: list) -> None:
    hull = convex_hull(np.array(points))
    assume(len(hull) >= 3 and area(hull) > 1e-9)
    assert is_convex_ccw(hull)
    assert all(signed_distance(hull, p) <= 1e-12 for p in points)
    assert {tuple(v) for v in hull.tolist()} <= set(points)


@given(convex_polygons(), convex_polygons())
def test_clip_lies_inside_both_polygons(a: np.ndarray, b: np.ndarray) -> None:
    out = clip_convex(a, b)
    assert out.shape[1] == 2
    if len(out):
        assert is_convex_ccw(out)
        assert all(signed_distance(a, v) <= 1e-9 and signed_distance(b, v) <= 1e-9 for v in out)
    # every point inside both polygons is inside the result
    for v in np.concatenate([a, b]):
        if signed_distance(a, v) < -1e-9 and signed_distance(b, v) < -1e-9:
            assert len(out) and signed_distance(out, v) <= 1e-9


@given(convex_polygons(), st.floats(0.0, 0.1), far_point)
def test_shrink_keeps_the_points_at_least_margin_inside(poly, margin, p) -> None:
    inner = shrink(poly, margin)
    if len(inner) and signed_distance(inner, p) <= -1e-9:
        assert signed_distance(poly, p) <= -margin + 1e-9


def test_clip_disjoint_and_halfplanes() -> None:
    assert clip_convex(SQUARE, SQUARE + 5.0).shape == (0, 2)
    half = clip_halfplanes(SQUARE, [[1.0, 0.0]], [0.25])  # x ≤ 0.25
    np.testing.assert_allclose(half[:, 0].max(), 0.25)
    assert area(half) == pytest.approx(0.25)
