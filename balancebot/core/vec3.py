"""3-vectors and 3×3 rotations on plain floats, for the per-tick paths.

At this size Python floats are several times cheaper than numpy calls. A vector is any
sequence of three floats; a matrix is its three rows (``ndarray.tolist()`` of a 3×3).
"""

from __future__ import annotations

from collections.abc import Sequence

Vec3 = tuple[float, float, float]
Rows3 = Sequence[Sequence[float]]


def sub(a: Sequence[float], b: Sequence[float]) -> Vec3:
    """a − b.

    >>> sub((1.0, 2.0, 3.0), (1.0, 1.0, 1.0))
    (0.0, 1.0, 2.0)
    """
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    """a × b.

    >>> cross((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))  # x × y = z
    (0.0, 0.0, 1.0)
    """
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def rotate(R: Rows3, v: Sequence[float]) -> Vec3:
    """R v.

    A rotation by π/2 about z takes x to y:

    >>> R = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    >>> rotate(R, (1.0, 0.0, 0.0))
    (0.0, 1.0, 0.0)
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    x, y, z = v
    return (
        r00 * x + r01 * y + r02 * z,
        r10 * x + r11 * y + r12 * z,
        r20 * x + r21 * y + r22 * z,
    )


def rotate_back(R: Rows3, v: Sequence[float]) -> Vec3:
    """Rᵀ v.

    The inverse rotation: π/2 about z takes y back to x:

    >>> R = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    >>> rotate_back(R, (0.0, 1.0, 0.0))
    (1.0, 0.0, 0.0)
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    x, y, z = v
    return (
        r00 * x + r10 * y + r20 * z,
        r01 * x + r11 * y + r21 * z,
        r02 * x + r12 * y + r22 * z,
    )


def rows(flat: Sequence[float]) -> Rows3:
    """The rows of a row-major 3×3 given as 9 numbers (e.g. PyBullet's quaternion matrix).

    >>> rows([1, 2, 3, 4, 5, 6, 7, 8, 9])
    ([1, 2, 3], [4, 5, 6], [7, 8, 9])
    """
    return (flat[0:3], flat[3:6], flat[6:9])
