"""Counter-based random streams: episode keys, and the draws of every step made from them.

**Episode keys.** Every episode is named by a 64-bit key. A key is derived from a user seed and
the env's slot (``seed + slot``, as gymnasium's vector envs do), and the next episode of the
same slot gets the next key of a SplitMix64 chain. Because keys never depend on what an agent
did, episode ``k`` of slot ``i`` sees the same initial state and the same noise for every agent
and every level of a sweep. Everything here is vectorised over slots; nothing touches numpy's
global generator.

**Draws per (episode key, step).** Draw ``d`` of a slot uses SplitMix64 outputs
``d·w + 1 … d·w + w`` of the stream that starts at the slot's key (``w`` 64-bit words per draw,
as :func:`key_uniforms` counts them). The noise of a step is thus a pure function of (episode
key, step index): one slot of a batch and a single env seeded alike get bit-identical draws,
whatever the agent does.

Why this scheme (measured on this project's machine, N = 4096 slots, 4 dimensions):

- numpy ``Generator.standard_normal((4096, 4), float32)``: 159 µs, but one generator per batch
  cannot give each slot its own reproducible stream, and one generator per slot costs ~10 µs to
  create at every (auto)reset — 1-2 ms per step when a random policy resets ~140 slots a step;
- SplitMix64 + Box-Muller (log, sqrt, cos on every draw): ~855 µs;
- SplitMix64 (in place, one 64-bit word per slot per 4 dimensions) + inverse-CDF table: ~45 µs
  in numpy, a few µs as the compiled loop below.

A standard normal is read from a table of the 2¹⁶ equal-probability quantiles of N(0, 1)
(``Φ⁻¹((k + ½) / 2¹⁶)``, rescaled to unit variance) indexed by 16 hashed bits. Its CDF is within
2⁻¹⁷ of the normal's everywhere, far below what any study can resolve; the only visible
difference is that draws stop at ±4.3 σ (probability 1.5·10⁻⁵ beyond). Uniforms have 32 bits.

**One implementation, compiled.** Every draw is a scalar function (:func:`splitmix`,
:func:`word`, :func:`normal_at`, :func:`bits32_at`, :func:`unit_at`) compiled by numba
(``cache=True``, serial: no threads), which the fused perturbation stages call per slot; the
numpy API below is loops over the same functions. :data:`PLAIN` holds the uncompiled source
(``py_func``) of the loops, the reference the tests compare against.

Example:
    >>> from robustlab import streams
    >>> keys = streams.keys_from_seed(0, 2)  # two slots seeded 0 and 1
    >>> streams.normal(keys, 1, 4).shape  # step 1's noise, 4 dimensions per slot
    (2, 4)
    >>> bool((streams.keys_from_seed(1, 1) == keys[1:]).all())  # slot 1 = a single env seeded 1
    True
"""

from __future__ import annotations

import types
import zlib
from typing import Any

import numba
import numpy as np
import numpy.typing as npt
from scipy.special import ndtri

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
"""SplitMix64's increment (2⁶⁴ / φ): one step along a key chain, one counter of a stream."""
MIX1 = np.uint64(0xBF58476D1CE4E5B9)
"""SplitMix64's first finaliser multiplier."""
MIX2 = np.uint64(0x94D049BB133111EB)
"""SplitMix64's second finaliser multiplier."""
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_S11, _S16, _S32 = np.uint64(11), np.uint64(16), np.uint64(32)
_ONE = np.uint64(1)
_LOW16, _LOW32 = np.uint64(0xFFFF), np.uint64(0xFFFFFFFF)

KeyArray = npt.NDArray[np.uint64]


def _compiled(function: Any) -> Any:
    """numba's ``njit``, cached on disk and serial (no thread pool)."""
    return numba.njit(cache=True)(function)


# --- the scalar maths (uint64 throughout: numpy scalars and numba wrap modulo 2⁶⁴) -------------


@_compiled
def splitmix(z):
    """SplitMix64's finaliser of one uint64: a bijective, well-mixing hash."""
    z = z ^ (z >> _S30)
    z = z * MIX1
    z = z ^ (z >> _S27)
    z = z * MIX2
    return z ^ (z >> _S31)


@_compiled
def word(key, counter):
    """Output ``counter`` (1, 2, …) of the SplitMix64 stream that starts at ``key``."""
    return splitmix(key + counter * GOLDEN)


@_compiled
def draw_word(key, draw, n_words, j):
    """Word ``j`` (0-based) of draw ``draw`` (uint64) when a draw takes ``n_words`` words:
    output ``draw·n_words + j + 1`` of the key's stream."""
    return word(key, draw * n_words + np.uint64(j) + _ONE)


@_compiled
def normal_of(w, q, table):
    """The standard normal (float32) in the ``q``-th 16 bits (little-endian order) of word ``w``."""
    return table[(w >> (_S16 * np.uint64(q))) & _LOW16]


@_compiled
def bits32_of(w, q):
    """The ``q``-th 32 bits (little-endian order) of word ``w``, as a uint64."""
    return (w >> (_S32 * np.uint64(q))) & _LOW32


@_compiled
def normal_at(key, draw, dims, k, table):
    """Dimension ``k`` of draw ``draw`` of ``dims`` standard normals (float32): 16 bits
    ``k % 4`` of word ``k // 4`` read in ``table``."""
    w = draw_word(key, draw, np.uint64((dims + 3) // 4), k // 4)
    return normal_of(w, k % 4, table)


@_compiled
def bits32_at(key, draw, dims, k):
    """Dimension ``k`` of draw ``draw`` of ``dims`` uint32 uniforms (as a uint64): 32 bits
    ``k % 2`` of word ``k // 2``."""
    w = draw_word(key, draw, np.uint64((dims + 1) // 2), k // 2)
    return bits32_of(w, k % 2)


@_compiled
def unit_at(key, counter):
    """A 53-bit uniform in [0, 1) from output ``counter`` of the key's stream."""
    return np.float64(word(key, counter) >> _S11) * (1.0 / 9007199254740992.0)


# --- loops over slots --------------------------------------------------------------------------


@_compiled
def mix_into(z, out):
    """:func:`splitmix` of every element of ``z`` (1-D uint64) into ``out``."""
    for i in range(z.shape[0]):
        out[i] = splitmix(z[i])


@_compiled
def next_keys_into(keys, out):
    """Each key's next key along its chain (``splitmix(key + GOLDEN)``) into ``out``."""
    for i in range(keys.shape[0]):
        out[i] = splitmix(keys[i] + GOLDEN)


@_compiled
def words_into(keys, draws, out):
    """``out[i, j]`` = word ``j`` of draw ``draws[i]`` of ``keys[i]`` (``out``: (N, w))."""
    n_words = np.uint64(out.shape[1])
    for i in range(keys.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = draw_word(keys[i], draws[i], n_words, j)


@_compiled
def normal_into(keys, draws, table, out):
    """:func:`normal_at` of draw ``draws[i]`` of ``keys[i]``, every dimension, into the
    float32 ``out`` (N, dims); each word is computed once for its four dimensions."""
    dims = out.shape[1]
    n_words = np.uint64((dims + 3) // 4)
    for i in range(keys.shape[0]):
        for j in range((dims + 3) // 4):
            w = draw_word(keys[i], draws[i], n_words, j)
            for q in range(min(4, dims - 4 * j)):
                out[i, 4 * j + q] = normal_of(w, q, table)


@_compiled
def bits32_into(keys, draws, out):
    """:func:`bits32_at` of draw ``draws[i]`` of ``keys[i]``, every dimension, into the
    uint32 ``out`` (N, dims); each word is computed once for its two dimensions."""
    dims = out.shape[1]
    n_words = np.uint64((dims + 1) // 2)
    for i in range(keys.shape[0]):
        for j in range((dims + 1) // 2):
            w = draw_word(keys[i], draws[i], n_words, j)
            for q in range(min(2, dims - 2 * j)):
                out[i, 2 * j + q] = bits32_of(w, q)


@_compiled
def units_into(keys, offset, out):
    """:func:`unit_at` of outputs ``offset + 1 …`` of each key into the float64 ``out``."""
    for i in range(keys.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = unit_at(keys[i], np.uint64(offset + j + 1))


def _plain_twins(namespace: dict[str, Any]) -> types.SimpleNamespace:
    """The uncompiled twins (``py_func``) of this module's compiled functions, calling each
    other uncompiled (numpy scalars wrap modulo 2⁶⁴ as numba does; overflow warnings off)."""
    twins: dict[str, Any] = {}
    scope = dict(namespace)
    for name, value in namespace.items():
        if isinstance(value, numba.core.registry.CPUDispatcher):
            f = value.py_func
            twins[name] = types.FunctionType(f.__code__, scope, f.__name__, f.__defaults__)
    scope.update(twins)
    return types.SimpleNamespace(**twins)


# --- episode keys ------------------------------------------------------------------------------


def _keys(keys: npt.ArrayLike) -> KeyArray:
    return np.ascontiguousarray(keys, dtype=np.uint64)


def mix64(z: npt.ArrayLike) -> KeyArray:
    """SplitMix64's finaliser: a bijective, well-mixing hash of 64-bit integers (any shape)."""
    z = np.array(z, dtype=np.uint64)
    flat = z.reshape(-1)
    _kernels.mix_into(flat, flat)
    return flat.reshape(z.shape)


def keys_from_seed(seed: int | npt.ArrayLike, num_envs: int) -> KeyArray:
    """Episode keys for ``num_envs`` slots.

    ``seed`` is one int (slot ``i`` gets ``seed + i``, gymnasium's convention) or one int per slot.
    A single env seeded with ``s + i`` therefore gets the same key as slot ``i`` seeded with ``s``.
    """
    seeds = np.asarray(seed, dtype=np.int64)
    if seeds.ndim == 0:
        seeds = seeds + np.arange(num_envs, dtype=np.int64)
    if seeds.shape != (num_envs,):
        raise ValueError(f"expected one seed or {num_envs} seeds, got shape {seeds.shape}")
    if np.any(seeds < 0):
        raise ValueError(f"seeds must be non-negative integers, got {seeds.min()}")
    with np.errstate(over="ignore"):
        return mix64(seeds.astype(np.uint64) * GOLDEN + GOLDEN)


def next_keys(keys: KeyArray) -> KeyArray:
    """The key of each slot's next episode (one step along a SplitMix64 chain)."""
    keys = _keys(keys).reshape(-1)
    out = np.empty_like(keys)
    _kernels.next_keys_into(keys, out)
    return out


def stream_keys(keys: KeyArray, stream: str) -> KeyArray:
    """Independent keys for a named stream (a wrapper's noise) within the same episodes."""
    salt = np.uint64(zlib.crc32(stream.encode()) * 0x100000001B3 & 0xFFFFFFFFFFFFFFFF)
    return mix64(np.asarray(keys, dtype=np.uint64) ^ mix64(salt))


def key_uniforms(keys: KeyArray, size: int, offset: int = 0) -> npt.NDArray[np.float64]:
    """``size`` uniform numbers in [0, 1) per key (53-bit), as a ``(len(keys), size)`` array.

    Draw ``j`` of key ``k`` is the ``offset + j``-th output of the SplitMix64 stream that starts
    at ``k``: cheap, exact and identical whether computed for one slot or for many (the envs'
    initial states use it).
    """
    keys = _keys(keys).reshape(-1)
    out = np.empty((len(keys), size))
    _kernels.units_into(keys, offset, out)
    return out


# --- per-step draws ----------------------------------------------------------------------------


def _quantile_table() -> npt.NDArray[np.float32]:
    half = ndtri((np.arange(2**15, 2**16) + 0.5) / 2**16)  # upper half, exact symmetry below
    table = np.concatenate([-half[::-1], half])
    return (table / np.sqrt(np.mean(table**2))).astype(np.float32)


NORMAL_TABLE = _quantile_table()
"""The 65536 standard-normal quantiles that :func:`normal` draws from (float32, unit variance)."""


def _draws(keys: KeyArray, draw: npt.ArrayLike) -> np.ndarray:
    """``draw`` (one index, or one per slot) as a uint64 array of one per key (negative
    indices wrap modulo 2⁶⁴, as numpy's cast does)."""
    if isinstance(draw, np.ndarray) and draw.shape == keys.shape:
        return draw.astype(np.uint64)
    return np.broadcast_to(np.asarray(draw, dtype=np.int64), keys.shape).astype(np.uint64)


def words(keys: KeyArray, draw: npt.ArrayLike, n_words: int) -> np.ndarray:
    """``(N, n_words)`` uint64 SplitMix64 outputs of draw ``draw`` (per slot) of each key."""
    keys = _keys(keys)
    out = np.empty((len(keys), n_words), dtype=np.uint64)
    _kernels.words_into(keys, _draws(keys, draw), out)
    return out


def normal(keys: KeyArray, draw: npt.ArrayLike, dims: int) -> np.ndarray:
    """``(N, dims)`` float32 standard normals: draw ``draw`` of each slot's key."""
    keys = _keys(keys)
    out = np.empty((len(keys), dims), dtype=np.float32)
    _kernels.normal_into(keys, _draws(keys, draw), NORMAL_TABLE, out)
    return out


def uniform_bits(keys: KeyArray, draw: npt.ArrayLike, dims: int) -> np.ndarray:
    """``(N, dims)`` uint32 uniform integers: draw ``draw`` of each slot's key."""
    keys = _keys(keys)
    out = np.empty((len(keys), dims), dtype=np.uint32)
    _kernels.bits32_into(keys, _draws(keys, draw), out)
    return out


def uniform(keys: KeyArray, draw: npt.ArrayLike, dims: int) -> np.ndarray:
    """``(N, dims)`` float64 uniforms in [0, 1) with 32-bit resolution: draw ``draw``."""
    return uniform_bits(keys, draw, dims) * (1.0 / 2**32)


def probability_threshold(probability: float | np.ndarray) -> np.ndarray:
    """The uint32 threshold ``t`` such that ``bits < t`` has probability ``probability``."""
    p = np.clip(np.asarray(probability, dtype=np.float64), 0.0, 1.0)
    return np.round(p * 2**32).astype(np.uint64)


PLAIN = _plain_twins(globals())
"""The compiled functions' uncompiled source (``py_func``), calling each other uncompiled."""
COMPILED = types.SimpleNamespace(**{name: globals()[name] for name in vars(PLAIN)})
"""The compiled functions by name."""
_kernels = COMPILED


def _quiet(function: Any) -> Any:
    def run(*args: Any) -> Any:
        with np.errstate(over="ignore"):  # numpy scalars warn where uint64 wraps
            return function(*args)

    return run


def use_plain(on: bool) -> None:
    """Run the numpy API on the uncompiled source (True; slow, for tests) or compiled."""
    global _kernels
    _kernels = (
        types.SimpleNamespace(**{n: _quiet(f) for n, f in vars(PLAIN).items()}) if on else COMPILED
    )
