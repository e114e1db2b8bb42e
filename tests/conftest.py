"""Test-session set-up shared by every test file."""


def pytest_configure(config):
    """With pytest-xdist (``-n N``), compile the DEM kernels once here, before the workers start.

    Otherwise every worker that meets a simulation compiles the same kernels at the same time on
    a cold numba cache. ``make test`` runs ``bondcal warmup`` first, so this finds them cached.
    """
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", None):
        return  # an xdist worker, or a run without workers
    from bondcal.dem.warm import kernels_cached, warm_kernels

    if not kernels_cached():
        print(warm_kernels().line())
