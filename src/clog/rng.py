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
def xoshiro_step(s0, s1, s2, s3):
    """:func:`next_u64` on a state held in four scalars: (output, s0, s1, s2, s3), the same
    stream bit for bit (for loops that keep the state in registers: the CA's step, the
    ziggurat)."""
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
    r, s0, s1, s2, s3 = xoshiro_step(s0, s1, s2, s3)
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
        r, s0, s1, s2, s3 = xoshiro_step(s0, s1, s2, s3)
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


LATE_FIELDS = {"noise_law": "gaussian"}
"""Parameters added after the streams were fixed, with their defaults: each enters a point's key
only away from its default, so every point that existed before keeps its streams."""


def _key_fields(params) -> dict:
    if dataclasses.is_dataclass(params):  # flat dataclasses of scalars: asdict without its copy
        d = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}
    else:
        d = dict(params)
    for k, default in LATE_FIELDS.items():
        if k in d and d[k] == default:
            del d[k]
    return d


def seeding_key(model: str, params) -> tuple[int, ...]:
    """The key of a model's point: :func:`point_key` of ``model`` and every parameter field
    (those of :data:`LATE_FIELDS` only away from their defaults).

    ``params`` is the model's frozen parameters (:class:`clog.ca.CAParams`,
    :class:`clog.dem.Scene`) or the dict of their fields (as stored in a study).
    """
    return point_key(model=model, **_key_fields(params))


def grid_seeding_keys(model: str, base, D, mu) -> np.ndarray:
    """:func:`seeding_key` of ``base`` with D = D[i] and mu = mu[i], for every i: int64 (n, 4).

    The canonical text of a point is A + repr(D) + B + repr(mu) + C (D's field sorts before
    mu's): the hash of A + repr(D) + B is made once per distinct D and copied per point, and
    repr(mu) + C encoded once per distinct mu (distinct by bits: -0.0 is not 0.0), so a grid's
    key costs one copy, one update and one digest.
    """
    d = _key_fields(base) | {"model": model, "D": "\0D\0", "mu": "\0mu\0"}
    text = ";".join(f"{k}={_canon(d[k])}" for k in sorted(d))  # as point_key
    a, rest = text.split("=\0D\0", 1)
    b, c = rest.split("=\0mu\0", 1)
    Db, iD = np.unique(np.asarray(D, dtype=np.float64).view(np.int64), return_inverse=True)
    mb, imu = np.unique(np.asarray(mu, dtype=np.float64).view(np.int64), return_inverse=True)
    heads = [hashlib.sha256(f"{a}={x!r}{b}=".encode()) for x in Db.view(np.float64).tolist()]
    tails = [f"{x!r}{c}".encode() for x in mb.view(np.float64).tolist()]
    parts = []
    for i, j in zip(iD.ravel().tolist(), imu.ravel().tolist(), strict=True):
        h = heads[i].copy()
        h.update(tails[j])
        parts.append(h.digest())
    words = np.frombuffer(b"".join(parts), dtype="<u4").reshape(-1, 8)[:, :4]
    return words.astype(np.int64)


def check_states(states) -> np.ndarray:
    """``states`` as a C-contiguous uint64 array (n, 4) of xoshiro states; ValueError for any
    other shape or type, or an all-zero (forbidden) state."""
    states = np.asarray(states)
    if states.dtype != np.uint64 or states.ndim != 2 or states.shape[1] != 4:
        raise ValueError(
            f"states must be a uint64 array of shape (n, 4), got {states.dtype} {states.shape}"
        )
    if states.shape[0] and not states.any(axis=1).all():
        raise ValueError("states must not contain the all-zero xoshiro state")
    return np.ascontiguousarray(states)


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
    Returns a ``uint64`` array of shape ``(stop - start, 4)``. Computed by
    :func:`point_seeds` (the same words as ``SeedSequence``, without its ~10 us per object).
    """
    if stop < start:
        raise ValueError("stop must not be below start")
    n = stop - start
    keys = np.broadcast_to(np.asarray(key, dtype=np.int64), (n, len(key)))
    return point_seeds(seed, keys, np.arange(start, stop, dtype=np.int64))


_MASK32 = 0xFFFFFFFF
_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715


def _uint32_words(n: int) -> list[int]:
    """numpy's ``_int_to_uint32_array``: little-endian 32-bit words of n >= 0 (0 -> [0])."""
    if n < 0:
        raise ValueError("seed and key words must be non-negative")
    words = [0] if n == 0 else []
    while n > 0:
        words.append(n & _MASK32)
        n >>= 32
    return words


@jit(inline="always")
def _hashmix(value, hc):
    value = (value ^ hc) & _MASK32
    hc = (hc * _MULT_A) & _MASK32
    value = (value * hc) & _MASK32
    return value ^ (value >> 16), hc


@jit(inline="always")
def _mix(x, y):
    r = (_MIX_L * x - _MIX_R * y) & _MASK32
    return r ^ (r >> 16)


@jit
def _seed_states(ent, out):
    """SeedSequence(entropy).generate_state(4, uint64) for every row of ``ent``: int64 words,
    each below 2^32, the run entropy (zero-padded to 4 words, as numpy pads it when a spawn key
    follows) then the spawn key."""
    m, length = ent.shape
    mixer = np.empty(4, dtype=np.int64)
    for i in range(m):
        hc = np.int64(_INIT_A)
        for k in range(4):
            mixer[k], hc = _hashmix(ent[i, k], hc)
        for src in range(4):
            for dst in range(4):
                if src != dst:
                    h, hc = _hashmix(mixer[src], hc)
                    mixer[dst] = _mix(mixer[dst], h)
        for src in range(4, length):
            for dst in range(4):
                h, hc = _hashmix(ent[i, src], hc)
                mixer[dst] = _mix(mixer[dst], h)
        hb = np.int64(_INIT_B)
        for k in range(4):
            lo = (mixer[(2 * k) % 4] ^ hb) & _MASK32
            hb = (hb * _MULT_B) & _MASK32
            lo = (lo * hb) & _MASK32
            lo ^= lo >> 16
            hi = (mixer[(2 * k + 1) % 4] ^ hb) & _MASK32
            hb = (hb * _MULT_B) & _MASK32
            hi = (hi * hb) & _MASK32
            hi ^= hi >> 16
            out[i, k] = np.uint64(lo) | (np.uint64(hi) << np.uint64(32))
        if out[i, 0] == 0 and out[i, 1] == 0 and out[i, 2] == 0 and out[i, 3] == 0:
            out[i, 0] = 1  # xoshiro's one forbidden state; astronomically unlikely


def point_seeds(seed: int, keys, rs) -> np.ndarray:
    """States of realization ``rs[i]`` of the point ``keys[i]`` (rows of 32-bit words, each as
    :func:`point_key` gives), all at once: row i is
    ``realization_seeds(seed, tuple(keys[i]), rs[i], rs[i] + 1)[0]``.

    The words are those of ``SeedSequence(entropy=(seed, *keys[i]), spawn_key=(rs[i],))``
    (numpy's algorithm: entropy words hashed into a pool of four, the pool hashed into the
    state), computed in one compiled loop. Returns uint64 (n, 4).
    """
    keys = np.asarray(keys, dtype=np.int64)
    rs = np.asarray(rs, dtype=np.int64).reshape(-1)
    if keys.ndim != 2 or keys.shape[0] != rs.size:
        raise ValueError("keys must be (n, k) with one row per realization index")
    out = np.empty((rs.size, 4), dtype=np.uint64)
    if rs.size == 0:
        return out
    if keys.min() < 0 or keys.max() > _MASK32 or rs.min() < 0:
        raise ValueError("key words must be 32-bit, realization indices non-negative")
    head = _uint32_words(int(seed))
    if rs.max() > _MASK32:  # more than one word of spawn key: numpy's own path
        for i in range(rs.size):
            ss = np.random.SeedSequence(
                entropy=(int(seed), *map(int, keys[i])), spawn_key=(int(rs[i]),)
            )
            st = ss.generate_state(4, dtype=np.uint64)
            if not st.any():
                st[0] = 1
            out[i] = st
        return out
    n_run = len(head) + keys.shape[1]
    ent = np.zeros((rs.size, max(n_run, 4) + 1), dtype=np.int64)  # numpy pads the run to 4
    ent[:, : len(head)] = head
    ent[:, len(head) : n_run] = keys
    ent[:, -1] = rs
    _seed_states(ent, out)
    return out
