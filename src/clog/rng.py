"""Explicit random streams for compiled kernels.

Each realization owns a 256-bit xoshiro256** state (Blackman & Vigna, "Scrambled linear
pseudorandom number generators", ACM TOMS 47, 2021) held in a ``uint64[4]`` array. States are
made from :class:`numpy.random.SeedSequence`, never from global state, so a realization is a pure
function of (parameters, seed) whatever thread or process runs it.

Kernels draw with :func:`next_u64`, :func:`uniform`, :func:`normal` (Box-Muller) and
:func:`ziggurat_normal`; each advances the state array in place.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math

import numpy as np

from clog._jit import jit

_MASK = np.uint64(0xFFFFFFFFFFFFFFFF)


@jit(inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@jit(inline="always")
def next_u64(s):
    """Next 64-bit output of xoshiro256** and advance ``s`` (uint64[4]) in place."""
    result = _rotl(s[1] * np.uint64(5), 7) * np.uint64(9)
    t = s[1] << np.uint64(17)
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = _rotl(s[3], 45)
    return result


@jit(inline="always")
def uniform(s):
    """A double uniform on [0, 1) with 53 random bits."""
    return np.float64(next_u64(s) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@jit(inline="always")
def normal(s):
    """A standard normal deviate (Box-Muller, one of the pair; no rejection loop)."""
    u1 = 1.0 - uniform(s)  # (0, 1]
    u2 = uniform(s)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


ZIG_R = 3.6541528853610088
"""Start of the tail of the 256-layer normal ziggurat (Marsaglia & Tsang, J. Stat. Softw. 5(8),
2000; the constants of numpy's legacy generator)."""

ZIG_V = 0.00492867323399
"""Area of each of its 256 layers (under exp(-x^2/2), the tail included in the base layer)."""


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ki, wi, fi) of the 256-layer ziggurat for 52-bit mantissas (Marsaglia & Tsang's zigset).

    Layer i >= 1 is the box [0, x_i] x [f(x_i), f(x_{i-1})] with f(x) = exp(-x^2/2), x_255 = r,
    f(x_{i-1}) = f(x_i) + v / x_i; layer 0 is the base [0, v / f(r)] x [0, f(r)] with the tail
    beyond r. wi[i] = x_i / 2^52 (layer 0: v / f(r) / 2^52), fi[i] = f(x_i) (fi[0] = 1), and
    ki[i] = floor(2^52 x_{i-1} / x_i) (ki[0] = 2^52 r f(r) / v, ki[1] = 0): a 52-bit integer
    below ki[i] puts the point inside the curve without evaluating it.
    """
    m = 2.0**52
    ki = np.zeros(256, dtype=np.int64)
    wi = np.zeros(256)
    fi = np.zeros(256)
    dn = tn = ZIG_R
    q = ZIG_V / math.exp(-0.5 * dn * dn)
    ki[0] = int(dn / q * m)
    wi[0] = q / m
    wi[255] = dn / m
    fi[0] = 1.0
    fi[255] = math.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = math.sqrt(-2.0 * math.log(ZIG_V / dn + math.exp(-0.5 * dn * dn)))
        ki[i + 1] = int(dn / tn * m)
        tn = dn
        fi[i] = math.exp(-0.5 * dn * dn)
        wi[i] = dn / m
    return ki, wi, fi


ZIG_KI, ZIG_WI, ZIG_FI = _ziggurat_tables()
_ZIG_INV_R = 1.0 / ZIG_R


@jit(inline="always")
def _next4(s0, s1, s2, s3):
    """:func:`next_u64` on a state held in four scalars: (output, s0, s1, s2, s3)."""
    result = _rotl(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return result, s0, s1, s2, s3


@jit(inline="always")
def _uniform4(s0, s1, s2, s3):
    r, s0, s1, s2, s3 = _next4(s0, s1, s2, s3)
    return np.float64(r >> np.uint64(11)) * (1.0 / 9007199254740992.0), s0, s1, s2, s3


@jit(inline="always")
def ziggurat_normal4(s0, s1, s2, s3):
    """A standard normal deviate by the 256-layer ziggurat, on a state held in four scalars
    (so that a loop keeps it in registers): (deviate, s0, s1, s2, s3).

    Each try takes one 64-bit output: 8 bits choose the layer, 1 the sign, 52 the abscissa
    x = u52 wi[layer]. Inside the layer's inner box (u52 < ki[layer]) x is returned at once
    (98.8 % of tries); in the wedge it is accepted with probability
    (f(x) - f(x_i)) / (f(x_{i-1}) - f(x_i)) (one uniform and one exp); in the base layer beyond
    r, Marsaglia's tail method (two logs, a rejection loop). Rejected tries draw again, so the
    output is exactly N(0, 1) up to the 52-bit resolution of x. About 4 times cheaper than
    Box-Muller's log, sqrt and cos.
    """
    while True:
        r, s0, s1, s2, s3 = _next4(s0, s1, s2, s3)
        idx = np.intp(r & np.uint64(0xFF))
        neg = (r >> np.uint64(8)) & np.uint64(1)
        # int64, not uint64: Numba's uint64 -> float64 conversion costs ~15 ns
        rabs = np.int64((r >> np.uint64(9)) & np.uint64(0x000FFFFFFFFFFFFF))
        x = np.float64(rabs) * ZIG_WI[idx]
        if neg:
            x = -x
        if rabs < ZIG_KI[idx]:
            return x, s0, s1, s2, s3
        if idx == 0:
            while True:
                u, s0, s1, s2, s3 = _uniform4(s0, s1, s2, s3)
                xx = -_ZIG_INV_R * math.log(1.0 - u)
                u, s0, s1, s2, s3 = _uniform4(s0, s1, s2, s3)
                yy = -math.log(1.0 - u)
                if yy + yy > xx * xx:
                    return (-(ZIG_R + xx) if neg else ZIG_R + xx), s0, s1, s2, s3
        else:
            u, s0, s1, s2, s3 = _uniform4(s0, s1, s2, s3)
            if (ZIG_FI[idx - 1] - ZIG_FI[idx]) * u + ZIG_FI[idx] < math.exp(-0.5 * x * x):
                return x, s0, s1, s2, s3


@jit(inline="always")
def ziggurat_normal(s):
    """A standard normal deviate by the ziggurat (:func:`ziggurat_normal4`); advances ``s``."""
    z, s0, s1, s2, s3 = ziggurat_normal4(s[0], s[1], s[2], s[3])
    s[0] = s0
    s[1] = s1
    s[2] = s2
    s[3] = s3
    return z


def point_key(**params) -> tuple[int, ...]:
    """A stable key (four 32-bit words) for a parameter point.

    Built from a canonical text of the parameters, so that a point's random streams do not depend
    on its position in a grid or on which other points are swept beside it.
    """
    text = ";".join(f"{k}={_canon(params[k])}" for k in sorted(params))
    digest = hashlib.sha256(text.encode()).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))


def _canon(v) -> str:
    if isinstance(v, float):
        return repr(float(v))
    return str(v)


def seeding_key(model: str, params) -> tuple[int, ...]:
    """The key of a model's point: :func:`point_key` of ``model`` and every parameter field.

    ``params`` is the model's frozen parameters (:class:`clog.ca.CAParams`,
    :class:`clog.dem.Scene`) or the dict of their fields (as stored in a study).
    """
    d = dataclasses.asdict(params) if dataclasses.is_dataclass(params) else dict(params)
    return point_key(model=model, **d)


def seeds(model: str, params, seed: int, start: int, stop: int | None = None) -> np.ndarray:
    """The xoshiro states of realizations ``start .. stop-1`` (or just ``start``) of a point.

    This is how every command seeds: realization ``r`` of a point that ``clog screen`` or
    ``clog refine`` stored with root seed ``seed`` is reproduced by
    ``ca.run_realization(params, seeds("ca", params, seed, r)[0])`` (or the DEM's).

    >>> from clog.ca import CAParams
    >>> seeds("ca", CAParams(D=3.0, mu=0.5), seed=1, start=0, stop=2).shape
    (2, 4)
    """
    stop = start + 1 if stop is None else stop
    return realization_seeds(seed, seeding_key(model, params), start, stop)


def realization_seeds(seed: int, key: tuple[int, ...], start: int, stop: int) -> np.ndarray:
    """xoshiro states for realizations ``start .. stop-1`` of the point ``key``.

    Realization ``r`` uses ``SeedSequence(entropy=(seed, *key), spawn_key=(r,))``, so any subset
    of realizations can be run, in any order, on any worker, and gives the same draws.
    Returns a ``uint64`` array of shape ``(stop - start, 4)``.
    """
    if stop < start:
        raise ValueError("stop must not be below start")
    out = np.empty((stop - start, 4), dtype=np.uint64)
    entropy = (int(seed), *key)
    for i, r in enumerate(range(start, stop)):
        ss = np.random.SeedSequence(entropy=entropy, spawn_key=(r,))
        st = ss.generate_state(4, dtype=np.uint64)
        if not st.any():  # xoshiro's one forbidden state; astronomically unlikely
            st[0] = 1
        out[i] = st
    return out
