"""numba's cache of the DEM kernels when it cannot be written (a full disk, a read-only folder):
the kernels run compiled in memory, with one warning line, instead of numba's OSError traceback."""

import errno
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import bondcal
from bondcal.dem import bond, cache, contact, driver, integration, neighbours, packing

SRC = str(Path(bondcal.__file__).parents[1])  # the bondcal under test

# the cache folder becomes unwritable after numba chose it at import (a disk that filled up since)
_CHILD = textwrap.dedent("""
    import subprocess, sys
    import numpy as np
    from bondcal.dem.neighbours import pairs_within
    subprocess.run(["chattr", "-R", "+i", sys.argv[1]], check=True)
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    print(pairs_within(pos, np.full(3, 0.6)).tolist())
""")


def test_every_kernel_module_saves_through_the_tolerant_cache():
    from numba.core.caching import Cache

    mods = (bond, contact, driver, integration, neighbours, packing)
    kernels = [o for m in mods for o in vars(m).values() if hasattr(o, "_cache") and hasattr(o, "py_func")]
    assert kernels and all(isinstance(k._cache, cache.TolerantCache) for k in kernels)
    assert all(isinstance(k._cache._inner, Cache) for k in kernels)


@pytest.mark.skipif(shutil.which("chattr") is None or os.geteuid() != 0, reason="needs chattr +i (root)")
def test_a_cache_folder_that_cannot_be_written_is_one_warning_and_the_kernel_runs(tmp_path):
    """numba chooses its cache folder at import by writing an empty file there; a disk full (or a
    folder made read-only) after that failed only at the save, after the compilation: the run
    stopped with numba's OSError traceback."""
    folder = tmp_path / "numba-cache"
    folder.mkdir()
    env = {**os.environ, "PYTHONPATH": SRC, "NUMBA_CACHE_DIR": str(folder)}
    try:
        p = subprocess.run([sys.executable, "-c", _CHILD, str(folder)], capture_output=True, text=True,
                           timeout=300, env=env)
    finally:
        subprocess.run(["chattr", "-R", "-i", str(folder)], check=False)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if "warning" in ln]
    assert len(lines) == 1 and "numba cannot write its cache" in lines[0] and "NUMBA_CACHE_DIR" in lines[0], p.stderr
    # the pairs as a plain distance check finds them
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    expect = [[i, j] for i in range(3) for j in range(i + 1, 3) if np.linalg.norm(pos[i] - pos[j]) <= 1.2]
    assert eval(p.stdout) == expect


def test_a_failing_save_is_said_once(monkeypatch, capsys):
    class Failing:
        cache_path = "/somewhere"

        def save_overload(self, sig, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(cache, "_warned", False)
    for _ in range(3):
        cache.TolerantCache(Failing()).save_overload(None, None)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/somewhere (No space left on device)" in err


@pytest.mark.skipif(shutil.which("chattr") is None or os.geteuid() != 0, reason="needs chattr +i (root)")
def test_no_writable_cache_folder_at_all_is_one_warning_and_the_kernels_run(tmp_path):
    """NUMBA_CACHE_DIR, the __pycache__ beside the kernels and the user's cache folder all unwritable:
    importing the kernels was numba's "RuntimeError: cannot cache function ...: no locator available"."""
    src = tmp_path / "src"
    shutil.copytree(Path(SRC) / "bondcal", src / "bondcal", ignore=shutil.ignore_patterns("__pycache__"))
    pycache = src / "bondcal" / "dem" / "__pycache__"
    pycache.mkdir()
    home = tmp_path / "home"
    home.mkdir()
    code = ("import numpy as np\nfrom bondcal.dem.neighbours import pairs_within\n"
            "print(pairs_within(np.array([[0.0, 0, 0], [1.0, 0, 0], [5.0, 0, 0]]), np.full(3, 0.6)).tolist())")
    env = {**os.environ, "PYTHONPATH": str(src), "HOME": str(home), "XDG_CACHE_HOME": str(home),
           "NUMBA_CACHE_DIR": "/proc/bondcal-no-such-folder", "TMPDIR": str(tmp_path)}
    subprocess.run(["chattr", "+i", str(pycache), str(home)], check=True)
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    finally:
        subprocess.run(["chattr", "-i", str(pycache), str(home)], check=False)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if "warning" in ln]
    assert len(lines) == 1 and "numba has no cache folder it can write" in lines[0], p.stderr
    assert eval(p.stdout) == [[0, 1]]  # 1 m apart, radii 0.6 m: the only pair within reach
    assert not list(tmp_path.glob("bondcal-numba.*"))  # its temporary cache is removed at exit
