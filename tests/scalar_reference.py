"""A plain-Python scalar reference of Arm-2-Balls' numerics, one float operation at a time.

Python floats are IEEE-754 doubles and each of their operations rounds once, with no fused multiply-add and no
CPU dispatch: what these functions compute is defined by the standard alone. ``tests/test_portable_numerics.py``
checks that the vectorised code (the controllers, the kinematics and the grasp) gives exactly their bits, with the
scalar twins of ``imgep.portable`` (themselves checked against the array functions) for sines and cosines.
"""

from __future__ import annotations

import math

from imgep.portable import sincos_scalar


def joint_commands(basis: list[list[float]], coeffs: list[list[float]]) -> list[list[float]]:
    """q[t][j] = clip(Σ_k basis[t][k]·coeffs[j][k], -1, 1), summed in k order (``primitives.basis_sum``)."""
    out = []
    for row in basis:
        q = []
        for c in coeffs:
            total = row[0] * c[0]
            for b, w in zip(row[1:], c[1:], strict=True):
                total = total + b * w
            q.append(min(max(total, -1.0), 1.0))
        out.append(q)
    return out


def hand(q: list[float], lengths: list[float]) -> tuple[float, float]:
    """The Arm-2-Balls hand for one pose: angles π·Σ_{i<=j} q_i, then Σ_j l_j·(cos, sin) in joint order."""
    total, x, y = 0.0, 0.0, 0.0
    for j, (qj, length) in enumerate(zip(q, lengths, strict=True)):
        total = total + qj if j else qj
        sin, cos = sincos_scalar(total * math.pi, length)
        x, y = (x + cos, y + sin) if j else (cos, sin)
    return x, y


def arm2balls_episode(
    basis: list[list[float]], coeffs: list[list[float]], lengths: list[float], start: tuple[float, float], size: float
) -> tuple[tuple[float, float], tuple[float, float], int]:
    """(final ball, final hand, grasp step) of one Arm-2-Balls episode."""
    path = [hand(q, lengths) for q in joint_commands(basis, coeffs)]
    grasp = -1
    for t, (hx, hy) in enumerate(path):
        dx, dy = hx - start[0], hy - start[1]
        if dx * dx + dy * dy < size * size:
            grasp = t
            break
    return (path[-1] if grasp >= 0 else start), path[-1], grasp
