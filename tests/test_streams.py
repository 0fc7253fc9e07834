"""Counter-based streams: keys are SplitMix64, draws have the right statistics, one slot equals
the same slot of a batch, and the numbers are pinned (every study's draws depend on them)."""

import doctest

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robustlab import streams


def test_module_docstring_example_runs():
    assert doctest.testmod(streams, optionflags=doctest.ELLIPSIS).failed == 0


def test_keys_are_splitmix64_outputs():
    # SplitMix64 from state 0 first outputs 0xE220A8397B1DCDAF, then 0x6E789E6AA1B965F4; seed
    # s is output s + 1 of that generator (state (s + 1)·GOLDEN, finalised).
    keys = streams.keys_from_seed(0, 2)
    assert [hex(int(k)) for k in keys] == ["0xe220a8397b1dcdaf", "0x6e789e6aa1b965f4"]
    with np.errstate(over="ignore"):
        assert streams.next_keys(keys[:1])[0] == streams.mix64(keys[0] + streams.GOLDEN)
    assert streams.GOLDEN == np.uint64(0x9E3779B97F4A7C15)
    assert (streams.MIX1, streams.MIX2) == (0xBF58476D1CE4E5B9, 0x94D049BB133111EB)


def test_draws_are_pinned():
    keys = streams.keys_from_seed(0, 2)
    sensor = streams.stream_keys(keys, "sensor_noise")
    assert [hex(int(k)) for k in sensor] == ["0x761c1e7043bbd528", "0xd384660419d12ed1"]
    np.testing.assert_array_equal(
        streams.normal(keys, 1, 4),
        np.array(
            [
                [-0.4957541823387146, 1.6862492561340332, 0.34992897510528564, 0.5278891921043396],
                [0.7850672006607056, -0.7112335562705994, -1.0136698484420776, -0.7862129211425781],
            ],
            dtype=np.float32,
        ),
    )
    np.testing.assert_array_equal(
        streams.uniform_bits(keys, 3, 2), [[2254702854, 2819275404], [1622495026, 648160195]]
    )
    np.testing.assert_array_equal(
        streams.key_uniforms(keys, 2),
        [[0.6524484863740322, 0.7012121095215252], [0.27623358227789463, 0.21586845960432577]],
    )


def test_seeds_are_checked():
    with pytest.raises(ValueError, match=r"expected one seed or 3 seeds, got shape \(2,\)"):
        streams.keys_from_seed([1, 2], 3)
    with pytest.raises(ValueError, match="seeds must be non-negative integers, got -1"):
        streams.keys_from_seed(-1, 1)


def test_normal_table_is_a_symmetric_unit_normal():
    t = streams.NORMAL_TABLE.astype(np.float64)
    assert t.shape == (65536,)
    np.testing.assert_array_equal(t, -t[::-1])
    assert abs(np.mean(t**2) - 1) < 1e-6
    assert 4.2 < t.max() < 4.5


def test_normal_statistics():
    keys = streams.keys_from_seed(3, 2000)
    z = np.concatenate([streams.normal(keys, np.full(2000, d), 4) for d in range(50)])
    assert z.dtype == np.float32 and z.shape == (100000, 4)
    assert abs(z.mean()) < 0.01
    assert abs(z.std() - 1) < 0.01
    # consecutive draws of one key are uncorrelated
    a = streams.normal(keys, 1, 1)[:, 0]
    b = streams.normal(keys, 2, 1)[:, 0]
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.1


def test_words_are_splitmix64_outputs_of_the_key():
    keys = streams.keys_from_seed(5, 7)
    w = streams.words(keys, 3, 2)  # outputs 7 and 8 of each key's stream
    expected = streams.key_uniforms(keys, 2, offset=6)
    np.testing.assert_array_equal((w >> np.uint64(11)).astype(np.float64) / 2**53, expected)


def test_uniform_and_probability_threshold():
    keys = streams.keys_from_seed(0, 50000)
    u = streams.uniform(keys, 0, 2)
    assert 0 <= u.min() and u.max() < 1 and abs(u.mean() - 0.5) < 0.01
    bits = streams.uniform_bits(keys, 1, 1)
    assert abs(np.mean(bits < streams.probability_threshold(0.2)) - 0.2) < 0.01
    assert np.all(bits < streams.probability_threshold(1.0))
    assert not np.any(bits < streams.probability_threshold(0.0))


def test_stream_keys_are_independent_of_each_other():
    keys = streams.keys_from_seed(0, 4)
    a, b = streams.stream_keys(keys, "sensor_noise"), streams.stream_keys(keys, "dropout")
    assert not np.any(a == b) and not np.any(a == keys)
    np.testing.assert_array_equal(streams.stream_keys(keys[2:3], "dropout"), b[2:3])


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**40),
    slots=st.integers(1, 9),
    dims=st.integers(1, 9),
    step=st.integers(0, 10_000),
)
def test_one_slot_equals_its_row_in_a_batch(seed, slots, dims, step):
    keys = streams.keys_from_seed(seed, slots)
    steps = np.full(slots, step)
    batch = streams.normal(keys, steps, dims)
    assert batch.shape == (slots, dims) and batch.dtype == np.float32
    for i in range(slots):
        np.testing.assert_array_equal(
            streams.normal(keys[i : i + 1], steps[i : i + 1], dims)[0], batch[i]
        )
        one = streams.uniform_bits(keys[i : i + 1], step, dims)[0]
        np.testing.assert_array_equal(one, streams.uniform_bits(keys, steps, dims)[i])


# Every public draw, hashed for fixed keys: these hashes were recorded with the numpy
# implementation that preceded the compiled one (commit f762016, robustlab/streams.py), so the
# compiled loops are pinned to give the very same arrays.
_PINNED = {
    "keys_from_seed": "e0d0eb0c2bd73097",
    "next_keys": "e7a3c7e6d496eb63",
    "stream_keys": "65f776b324b936e3",
    "mix64": "36d942b1813d846c",
    "key_uniforms": "c8c7550f8a63d6fb",
    "words_1": "5d242c3db1599cf3",
    "normal_1": "1f2ff27d6f000bc4",
    "normal_scalar_1": "d3ccba7e78e61604",
    "uniform_bits_1": "95fdc48aa633754c",
    "uniform_1": "d22ef2844dbed910",
    "words_3": "4bcd973d98b7e9b4",
    "normal_3": "7f1396347f1e00b8",
    "normal_scalar_3": "530f35cf15b67710",
    "uniform_bits_3": "9292cc064403b04a",
    "uniform_3": "f4fa01c632e89996",
    "words_4": "bffbd92ab9b6f76d",
    "normal_4": "74a791032caaf439",
    "normal_scalar_4": "af110faa0b2808ad",
    "uniform_bits_4": "76546e03945f93e3",
    "uniform_4": "ca79e79f7e6b48cd",
    "words_5": "028f885c558c25cd",
    "normal_5": "955a72a3cc5aa254",
    "normal_scalar_5": "249fe422d7a050ad",
    "uniform_bits_5": "6a4630b9a4a99eb1",
    "uniform_5": "6c13e3868bf5bc7c",
    "words_9": "838c4b35be0e717e",
    "normal_9": "48d88d27ce55e77b",
    "normal_scalar_9": "a6416d765f092631",
    "uniform_bits_9": "ee660c034a555b2b",
    "uniform_9": "896c32d8e15668dc",
}


def _hash(array: np.ndarray) -> str:
    import hashlib

    little = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<"))
    return hashlib.sha256(little.tobytes()).hexdigest()[:16]


def _all_draws() -> dict[str, str]:
    keys = streams.keys_from_seed(7, 257)
    draws = np.arange(257) - 2  # negative draw indices wrap, as numpy's cast did
    out = {
        "keys_from_seed": _hash(keys),
        "next_keys": _hash(streams.next_keys(keys)),
        "stream_keys": _hash(streams.stream_keys(keys, "sensor_noise")),
        "mix64": _hash(streams.mix64(keys.reshape(257, 1))),
        "key_uniforms": _hash(streams.key_uniforms(keys, 4, 2)),
    }
    for dims in (1, 3, 4, 5, 9):
        out[f"words_{dims}"] = _hash(streams.words(keys, draws, dims))
        out[f"normal_{dims}"] = _hash(streams.normal(keys, draws, dims))
        out[f"normal_scalar_{dims}"] = _hash(streams.normal(keys, 3, dims))
        out[f"uniform_bits_{dims}"] = _hash(streams.uniform_bits(keys, draws, dims))
        out[f"uniform_{dims}"] = _hash(streams.uniform(keys, -1, dims))
    return out


def test_compiled_draws_equal_the_numpy_implementation_they_replaced():
    assert _all_draws() == _PINNED


def test_uncompiled_source_gives_the_same_draws():
    streams.use_plain(True)
    try:
        assert _all_draws() == _PINNED
    finally:
        streams.use_plain(False)


def test_scalar_draws_equal_the_batched_ones():
    keys = streams.keys_from_seed(3, 5)
    z = streams.normal(keys, 11, 6)
    bits = streams.uniform_bits(keys, 11, 3)
    for i, key in enumerate(keys):
        for k in range(6):
            assert streams.normal_at(key, np.uint64(11), 6, k, streams.NORMAL_TABLE) == z[i, k]
        for k in range(3):
            assert streams.bits32_at(key, np.uint64(11), 3, k) == bits[i, k]
