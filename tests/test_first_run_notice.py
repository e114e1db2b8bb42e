"""The first simulation on a fresh clone compiles the numba kernels (about 45 s): one stderr line
says so, once, when numba has them not cached; nothing is said when they are (and never on stdout)."""

from __future__ import annotations

from types import SimpleNamespace

import bondcal.dem as dem


def _dispatcher(index: dict):
    """A numba dispatcher not compiled in this process, whose cache index reads ``index``."""
    return SimpleNamespace(signatures=[], _cache=SimpleNamespace(_cache_file=SimpleNamespace(_load_index=lambda: index)))


def test_uncached_kernels_are_announced_once_on_stderr(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(dem, "_announced", False)
    missing = _dispatcher({})  # numba's index: missing, stale or of another numba
    dem.announce_compilation(missing)
    dem.announce_compilation(missing)  # a second kernel, a second point: said once
    out, err = capsys.readouterr()
    assert out == ""  # --json stays clean
    assert err.splitlines() == ["bondcal: compiling the DEM kernels (first run only, about a minute)..."]


def test_cached_kernels_are_not_announced(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(dem, "_announced", False)
    dem.announce_compilation(_dispatcher({"signature": "entry"}))
    assert capsys.readouterr() == ("", "")


def test_the_real_entry_kernels_have_a_cache_index_numba_writes():
    from bondcal.dem import kernels
    from bondcal.dem.packing import _fire

    for d in (kernels.compress_point, _fire):  # the attribute path announce_compilation reads
        assert str(d._cache._cache_file._index_path).endswith(".nbi")
        assert isinstance(d._cache._cache_file._load_index(), dict)
