"""The disk cache: atomic files, and nothing read from disk is ever unpickled."""

import numpy as np

from pipeline.campaign.cache import DiskCache


class _Trap:
    """Unpickling this object would create a file: the proof that something was unpickled."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


def test_a_pickled_cache_file_is_ignored_never_unpickled(tmp_path, caplog):
    cache = DiskCache(tmp_path / "cache")
    payload = {"n": 3}
    trap = tmp_path / "unpickled"
    cache.path("matrix", payload).mkdir(parents=True)
    np.save(cache.path("matrix", payload) / "m.npy", np.array([_Trap(trap)], dtype=object), allow_pickle=True)
    with caplog.at_level("WARNING"):
        assert cache.load("matrix", payload) is None
    assert not trap.exists()
    assert "unreadable" in caplog.text
    built = cache.get("matrix", payload, lambda: {"m": np.arange(3.0)})   # rebuilt, then stored plainly
    np.testing.assert_array_equal(built["m"], np.arange(3.0))
    np.testing.assert_array_equal(cache.load("matrix", payload)["m"], np.arange(3.0))


def test_put_is_atomic_and_leaves_no_temporary(tmp_path):
    cache = DiskCache(tmp_path)
    cache.put("a", {"k": 1}, {"x": np.ones(4)})
    assert [p.name for p in tmp_path.iterdir()] == [cache.path("a", {"k": 1}).name]


def test_large_arrays_are_memory_mapped_read_only_and_small_ones_loaded(tmp_path, monkeypatch):
    monkeypatch.setattr(DiskCache, "MMAP_BYTES", 1000)
    cache = DiskCache(tmp_path)
    big, small = np.arange(500.0).reshape(20, 25), np.arange(3, dtype=np.int32)
    cache.put("m", {"k": 2}, {"big": big, "small": small})
    got = cache.load("m", {"k": 2})
    np.testing.assert_array_equal(got["big"], big)
    np.testing.assert_array_equal(got["small"], small)
    assert isinstance(got["big"], np.memmap) and not got["big"].flags.writeable
    assert not isinstance(got["small"], np.memmap) and got["small"].flags.writeable
    assert got["big"].dtype == big.dtype and got["small"].dtype == np.int32
