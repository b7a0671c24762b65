"""Explicit random streams for compiled kernels.

Each realization owns a 256-bit xoshiro256** state (Blackman & Vigna, "Scrambled linear
pseudorandom number generators", ACM TOMS 47, 2021) held in a ``uint64[4]`` array. States are
made from :class:`numpy.random.SeedSequence`, never from global state, so a realization is a pure
function of (parameters, seed) whatever thread or process runs it.

Kernels draw with :func:`next_u64`, :func:`uniform` and :func:`normal`; each advances the state
array in place.
"""

from __future__ import annotations

import dataclasses
import hashlib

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
