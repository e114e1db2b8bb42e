"""``bondcal warmup``: every kernel entry point compiled or loaded, and said so in one line."""

import json

from bondcal.cli import main
from bondcal.dem.warm import WARM_MODEL, _entry_points, kernels_cached


def test_warmup_loads_or_compiles_every_kernel(capsys):
    assert main(["warmup", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["seconds"] >= 0 and report["compiled"] >= 0 and report["loaded"] >= 0
    assert all(d.signatures for d in _entry_points().values())  # every entry point is ready now
    assert kernels_cached()
    assert main(["warmup"]) == 0  # a second time in one process: nothing left to do
    assert capsys.readouterr().out.startswith("DEM kernels ready in ")


def test_warm_case_is_the_smallest_crushing_run():
    from bondcal.dem.compression import run_batch

    (res,) = run_batch(WARM_MODEL, [{}], workers=1)
    assert res.status == "ok" and res.diagnostics["n_particles"] <= 10
