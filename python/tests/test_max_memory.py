"""`max_memory` as the command line's --max-memory takes it: an int, or a
string with a suffix K, M, G or T (powers of 1024, decimals allowed)."""

import numpy as np
import pytest

import pss


def ball(n=32, r=10.0):
    z, y, x = np.meshgrid(*[np.arange(n, dtype=np.float64)] * 3, indexing="ij")
    d = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 2) ** 2)
    return (127.5 * (1.0 - np.tanh((d - r) / 1.5))).astype(np.float32)


def test_max_memory_string_is_the_int():
    vol = ball()
    a = pss.extract(vol, iso=127.5, max_memory="64M", backend="cpu")
    b = pss.extract(vol, iso=127.5, max_memory=64 << 20, backend="cpu")
    assert len(a["points"]) > 500
    np.testing.assert_array_equal(a["points"], b["points"])
    for text in ("1.5G", "0.5T", "65536k", "64MiB"):
        c = pss.extract(vol, iso=127.5, max_memory=text, backend="cpu")
        np.testing.assert_array_equal(c["points"], a["points"])
    # numpy integers are ints too
    d = pss.extract(vol, iso=127.5, max_memory=np.int64(64 << 20), backend="cpu")
    np.testing.assert_array_equal(d["points"], a["points"])


@pytest.mark.parametrize("bad", ["64X", "1.5", "0.3K", "", "-1G", "99999999T"])
def test_max_memory_bad_strings_raise_value_error(bad):
    with pytest.raises(ValueError, match="max_memory"):
        pss.extract(ball(16, 5.0), iso=127.5, max_memory=bad, backend="cpu")


def test_max_memory_bad_types():
    vol = ball(16, 5.0)
    with pytest.raises(ValueError, match="max_memory"):
        pss.extract(vol, iso=127.5, max_memory=-1, backend="cpu")
    for bad in (1.5e9, True, [64]):
        with pytest.raises(TypeError, match="max_memory"):
            pss.extract(vol, iso=127.5, max_memory=bad, backend="cpu")
