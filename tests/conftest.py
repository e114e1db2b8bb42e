"""Test-session set-up shared by every test file."""

import pytest
from hypothesis import settings

# `make test` (and so CI) runs hypothesis with a seed derived from each test, so the same tree
# gives the same verdict; a plain `pytest` explores fresh random examples every run.
settings.register_profile("repeatable", derandomize=True)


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



def pytest_collection_modifyitems(config, items):
    """Test files with a ``slow`` test first, the rest after, each group in its collection order.

    ``make test`` hands whole files to 2 workers in this order (``--dist loadfile
    --no-loadscope-reorder``). xdist's own order, most tests first, left the long end-to-end files
    of a few tests (a killed-and-resumed study, two processes on one study) to the end, where one
    worker ran them while the other waited.
    """
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow)  # stable: collection order within a group


@pytest.fixture(scope="session")
def finished_study(tmp_path_factory):
    """A whole study on the analytic engine (``write_study``'s defaults: 3-level factorial), report
    included, run once for the session by the pipeline. Read only: a test that changes it works on
    a copy (``shutil.copytree`` into its ``tmp_path``)."""
    from bondcal.report import build_report
    from bondcal.study import Study

    from study_helpers import write_study

    d = tmp_path_factory.mktemp("finished") / "study"
    Study.from_toml(write_study(d), report=build_report).run()
    assert (d / "report" / "report.html").is_file()  # written by the pipeline's last stage
    return d
