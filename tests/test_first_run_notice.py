"""The first simulation on a fresh clone compiles the numba kernels (about 45 s): one stderr line
says so, once, when numba has them not cached; nothing is said when they are (and never on stdout)."""

from __future__ import annotations

from types import SimpleNamespace

import bondcal.dem as dem


def _dispatcher(index_path):
    return SimpleNamespace(_cache=SimpleNamespace(_cache_file=SimpleNamespace(_index_path=str(index_path))))


def test_uncached_kernels_are_announced_once_on_stderr(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(dem, "_announced", False)
    missing = _dispatcher(tmp_path / "driver.compress_batch-290.py311.nbi")
    dem.announce_compilation(missing)
    dem.announce_compilation(missing)  # a second kernel, a second point: said once
    out, err = capsys.readouterr()
    assert out == ""  # --json stays clean
    assert err.splitlines() == ["bondcal: compiling the DEM kernels (first run only, about a minute)..."]


def test_cached_kernels_are_not_announced(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(dem, "_announced", False)
    index = tmp_path / "driver.compress_batch-290.py311.nbi"
    index.write_bytes(b"")
    dem.announce_compilation(_dispatcher(index))
    assert capsys.readouterr() == ("", "")


def test_the_real_entry_kernels_have_a_cache_index_numba_writes():
    from bondcal.dem import kernels
    from bondcal.dem.packing import _fire

    for d in (kernels.compress_batch, _fire):  # the attribute path announce_compilation reads
        assert str(d._cache._cache_file._index_path).endswith(".nbi")
