"""Portable float64 math: the same bits on every IEEE-754 machine, whatever its SIMD level or libm.

numpy's and torch's ``sin``, ``cos``, ``exp`` and ``arctan2`` dispatch on the CPU (SVML on AVX-512, SLEEF in torch,
glibc's FMA and non-FMA variants elsewhere), and their results differ in the last bit from one machine to another.
The functions here are the FreeBSD msun algorithms (Cody-Waite argument reduction, then the minimax polynomials of
``k_sin.c``, ``k_cos.c``, ``s_atan.c``, ``e_exp.c``) written as a fixed sequence of numpy ufuncs that each round
once (add, subtract, multiply, divide, sqrt, rint, floor, ldexp, copysign): IEEE-754 defines every such result
exactly, and a sequence of separate ufunc calls cannot be fused into FMAs. They are accurate to 2 ulp, not
correctly rounded.

Each function has a plain-Python scalar twin (``sincos_scalar``, ``atan2_scalar``, ``exp_scalar``): the same
operations on Python floats, which the array functions use for a handful of values (a ufunc call costs more than
the whole scalar computation) and which the suite checks bit for bit against the array code.

Domains: ``sincos`` needs |x| <= 2^19·π/2 (about 8e5; the reduction's k·π/2 is exact there), which is checked;
``exp`` is for |x| <= 700; ``atan2`` takes finite inputs.
"""

from __future__ import annotations

import math

import numpy as np

_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # the first 33 bits of π/2
_PIO2_1T = 6.07710050650619224932e-11  # π/2 - _PIO2_1
_SINCOS_LIMIT = 2.0**19 * _PIO2_1
_SMALL = 8  # up to this many values, the scalar twins are faster than ufunc calls
_S = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
      2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)  # fmt: skip
_C = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
      -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)  # fmt: skip
_ATAN_HI = np.array([0.0, 4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01,
                     1.57079632679489655800e00])  # fmt: skip
_ATAN_HI_LIST = _ATAN_HI.tolist()
_ATAN_LO = np.array([0.0, 2.26987774529616870924e-17, 3.06161699786838301793e-17, 1.39033110312309984516e-17,
                     6.12323399573676603587e-17])  # fmt: skip
_ATAN_LO_LIST = _ATAN_LO.tolist()
_AT = (3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
       -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
       6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
       -3.65315727442169155270e-02, 1.62858201153657823623e-02)  # fmt: skip
_PI, _PI_LO = 3.1415926535897931160e00, 1.2246467991473531772e-16
_LN2_HI, _LN2_LO, _INV_LN2 = 6.93147180369123816490e-01, 1.90821492927058770002e-10, 1.44269504088896338700e00
_P = (1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05,
      -1.65339022054652515390e-06, 4.13813679705723846039e-08)  # fmt: skip


def sincos(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sin x, cos x) of a float64 array of any shape, |x| <= 2^19·π/2."""
    x = np.asarray(x, dtype=np.float64)
    if x.size <= _SMALL:  # checked and computed on Python floats: ufunc calls would cost more than the work
        values = x.reshape(-1).tolist()
        if not all(-_SINCOS_LIMIT <= v <= _SINCOS_LIMIT for v in values):
            raise ValueError(f"sincos: |x| must be <= {_SINCOS_LIMIT:.0f} and finite, got {values}")
        pairs = np.array([sincos_scalar(v) for v in values], dtype=np.float64).reshape(-1, 2)
        return pairs[:, 0].reshape(x.shape), pairs[:, 1].reshape(x.shape)
    if not (x.max() <= _SINCOS_LIMIT and x.min() >= -_SINCOS_LIMIT):
        raise ValueError(f"sincos: |x| must be <= {_SINCOS_LIMIT:.0f} and finite, got max {np.abs(x).max()}")
    out = np.empty((2, x.size))
    sincos_into(np.ascontiguousarray(x).reshape(-1), out)
    return out[0].reshape(x.shape), out[1].reshape(x.shape)


def sincos_into(x: np.ndarray, out: np.ndarray, scale: np.ndarray | None = None) -> None:
    """out[0] = scale·sin x, out[1] = scale·cos x: x (M,) float64 within sincos's domain (unchecked), out (2, M),
    scale (M,) or None (1).

    x = r + k·π/2 with |r| <= π/4; sin r = r + S(z)·z·r and cos r = (1 − z/2) + C(z)·z·z (z = r², msun's minimax
    S and C by Horner's rule). The quarter turns enter exactly: with m = k mod 2 and σ = ±1 (− where k mod 4 >= 2),
    sin x = σ·(sin r·(1 − m) + cos r·m) and cos x = σ·(cos r·(1 − m) − sin r·m); σ·scale is exact, so scaling adds
    no rounding. About forty in-place ufunc calls whatever the size, with no masks or fancy indexing (those are
    many times slower than arithmetic on the explorer's small batches).
    """
    sin, cos = out
    k = x * _INV_PIO2
    np.rint(k, out=k)
    r = k * -_PIO2_1
    r += x
    t = k * _PIO2_1T
    r -= t  # (x − k·P1) − k·P1t
    z = r * r
    _horner(z, _S, sin)
    sin *= z
    sin *= r
    sin += r
    _horner(z, _C, cos)
    cos *= z
    cos *= z
    np.multiply(z, -0.5, out=t)
    t += 1.0
    cos += t
    # r, t and z are free from here on; floor, not np.remainder, which is several times slower
    m = _mod(k, 2.0, out=z)
    sign = _mod(k, 4.0, out=r)
    np.subtract(1.5, sign, out=sign)
    np.copysign(1.0, sign, out=sign)
    if scale is not None:
        sign *= scale
    np.multiply(cos, m, out=t)  # cos r·m
    sin_m = np.multiply(sin, m, out=k)  # sin r·m
    np.subtract(1.0, m, out=m)
    sin *= m
    sin += t
    cos *= m
    cos -= sin_m
    sin *= sign
    cos *= sign


def _mod(k: np.ndarray, n: float, out: np.ndarray) -> np.ndarray:
    """k mod n for integer-valued float k and a power of two n, exactly: k − n·⌊k/n⌋."""
    np.multiply(k, 1.0 / n, out=out)
    np.floor(out, out=out)
    out *= -n
    out += k
    return out


def _horner(z: np.ndarray, coeffs: tuple[float, ...], out: np.ndarray) -> None:
    """out = c0 + z·(c1 + z·(... + z·c_n)), from the innermost product outwards."""
    np.multiply(z, coeffs[-1], out=out)
    for c in coeffs[-2:0:-1]:
        out += c
        out *= z
    out += coeffs[0]


def atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The angle of (x, y) in [-π, π], elementwise over broadcast float64 arrays (atan2(±0, ±0) as C99's)."""
    y, x = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64))
    if y.size <= _SMALL:
        flat = [atan2_scalar(b, a) for b, a in zip(y.reshape(-1).tolist(), x.reshape(-1).tolist(), strict=True)]
        return np.array(flat, dtype=np.float64).reshape(y.shape)
    ay, ax = np.abs(y), np.abs(x)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = _atan_nonnegative(np.where((ay == 0.0) & (ax == 0.0), 0.0, ay / ax))
    left = np.signbit(x)
    z = np.where(left, _PI - (z - _PI_LO), z)
    return np.where(np.signbit(y), -z, z)


def _atan_nonnegative(a: np.ndarray) -> np.ndarray:
    """atan(a) for a >= 0 (inf included): msun's five intervals, each reduced to |t| < 7/16."""
    band = np.searchsorted(np.array([0.4375, 0.6875, 1.1875, 2.4375]), a, side="right")  # 0..4
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.select(
            [band == 0, band == 1, band == 2, band == 3],
            [a, (2.0 * a - 1.0) / (2.0 + a), (a - 1.0) / (a + 1.0), (a - 1.5) / (1.0 + 1.5 * a)],
            -1.0 / a,
        )
    return _ATAN_HI[band] - ((_atan_poly(t) - _ATAN_LO[band]) - t)


def _atan_poly(t: float | np.ndarray) -> float | np.ndarray:
    """msun's polynomial for t − atan(t), |t| < 7/16; floats and arrays take the same operations in one order."""
    z = t * t
    w = z * z
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10 = _AT
    odd = z * (a0 + w * (a2 + w * (a4 + w * (a6 + w * (a8 + w * a10)))))
    even = w * (a1 + w * (a3 + w * (a5 + w * (a7 + w * a9))))
    return t * (odd + even)


def _exp_reduced(x: float | np.ndarray, k: float | np.ndarray) -> float | np.ndarray:
    """e^x / 2^k for k = rint(x / ln 2): msun's reduction and rational approximation (floats or arrays alike)."""
    hi = x - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    z = r * r
    p1, p2, p3, p4, p5 = _P
    c = r - z * (p1 + z * (p2 + z * (p3 + z * (p4 + z * p5))))
    return 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)


def exp(x: np.ndarray) -> np.ndarray:
    """e^x of a float64 array, |x| <= 700."""
    x = np.asarray(x, dtype=np.float64)
    if x.size <= _SMALL:
        return np.array([exp_scalar(v) for v in x.reshape(-1).tolist()], dtype=np.float64).reshape(x.shape)
    k = np.rint(x * _INV_LN2)
    y = _exp_reduced(x, k)
    return np.ldexp(y, k.astype(np.int64))


def hypot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """sqrt(x² + y²) elementwise (no overflow guard: for lengths, not for values near 1e154)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return np.sqrt(x * x + y * y)


# ----------------------------------------------------------------------------------------------------------
# scalar twins: the same operations on Python floats
# ----------------------------------------------------------------------------------------------------------
def _rint(v: float) -> float:
    """np.rint on a Python float: half to even, and the sign of a zero result kept."""
    return math.copysign(float(round(v)), v)


def _floor(v: float) -> float:
    """np.floor on a Python float (floor(-0.0) is -0.0)."""
    return float(math.floor(v)) if v else v


def sincos_scalar(x: float, scale: float = 1.0) -> tuple[float, float]:
    """scale·sin x, scale·cos x of a Python float, in ``sincos_into``'s order of operations (unchecked domain).

    The polynomials and modulos are written out inline (this runs a few times an episode).
    """
    k = _rint(x * _INV_PIO2)
    r = k * -_PIO2_1 + x
    r = r - k * _PIO2_1T
    z = r * r
    s1, s2, s3, s4, s5, s6 = _S
    c1, c2, c3, c4, c5, c6 = _C
    sin = (((((((z * s6 + s5) * z + s4) * z + s3) * z + s2) * z + s1) * z) * r) + r
    cos = ((((((z * c6 + c5) * z + c4) * z + c3) * z + c2) * z + c1) * z) * z + (z * -0.5 + 1.0)
    m = _floor(k * 0.5) * -2.0 + k
    sign = math.copysign(1.0, 1.5 - (_floor(k * 0.25) * -4.0 + k)) * scale
    cos_m, sin_m = cos * m, sin * m
    keep = 1.0 - m
    return (sin * keep + cos_m) * sign, (cos * keep - sin_m) * sign


def _atan_scalar(a: float) -> float:
    band = sum(a >= edge for edge in (0.4375, 0.6875, 1.1875, 2.4375))
    if band == 0:
        t = a
    elif band == 1:
        t = (2.0 * a - 1.0) / (2.0 + a)
    elif band == 2:
        t = (a - 1.0) / (a + 1.0)
    elif band == 3:
        t = (a - 1.5) / (1.0 + 1.5 * a)
    else:
        t = -1.0 / a
    return _ATAN_HI_LIST[band] - ((_atan_poly(t) - _ATAN_LO_LIST[band]) - t)


def atan2_scalar(y: float, x: float) -> float:
    ay, ax = abs(y), abs(x)
    ratio = 0.0 if ay == 0.0 and ax == 0.0 else (ay / ax if ax != 0.0 else math.inf)
    z = _atan_scalar(ratio)
    if math.copysign(1.0, x) < 0.0:
        z = _PI - (z - _PI_LO)
    return -z if math.copysign(1.0, y) < 0.0 else z


def exp_scalar(x: float) -> float:
    k = _rint(x * _INV_LN2)
    return math.ldexp(_exp_reduced(x, k), int(k))
