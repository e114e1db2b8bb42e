"""How often one study run validates its model, looks its packing up and builds its engine.

    python benchmarks/count_validations.py            # counts only (about a minute on 2 cores)
    python benchmarks/count_validations.py --dask     # and the Dask executor (a LocalCluster)
    python benchmarks/count_validations.py --keep DIR # and keep the study folders (to compare outputs)

A sequential study on the built-in engine with a packing ensemble of 2 (3 runs of coarse
packings of about 30 spheres), run to the uncertainty stage, counted in this process:

* ``model_validations``: full validations of a model (``Model(...)``, every value checked);
* ``as_model``: calls of :func:`bondcal.core.model.as_model` (a Model passes through unchecked);
* ``granule_for``: calls of :func:`bondcal.dem.compression.granule_for` (packing cache look-ups);
* ``engine_builds``: built-in engines constructed;
* ``seed_ensemble_checks``: validations of ``packing.seed`` and ``packing.ensemble``.

With ``--dask`` the same study runs on a 2-worker Dask cluster; each chunk a worker receives is
then evaluated again here, from the bytes Dask would send (cloudpickle), to count what a worker
validates (``worker_*``). Not a timed test: the figures are counts, not seconds.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from collections import Counter
from pathlib import Path

STUDY = ('[study]\nseed = 1\n[target]\ncrushing_displacement_m = 0.45e-3\ncrushing_load_N = 5.0\n'
         '[factors."bond.critical_shear_stress"]\nlow = 8e5\nhigh = 1.2e6\n'
         '[factors."bond.radius"]\nlow = 0.16e-3\nhigh = 0.24e-3\n'
         '[model]\n"packing.ensemble" = 2\n"packing.sphere_radius" = 0.5e-3\n[calibration]\n'
         'method = "sequential"\n[sequential]\nn_init = 2\nmax_runs = 3\nbatch_size = 1\n[engine]\nname = "builtin"\n')


def instrument(counts: Counter) -> None:
    """Wrap the counted functions (in every module that imported them)."""
    from bondcal.core import model as model_mod
    from bondcal.core import parameters
    from bondcal.dem import compression
    from bondcal.engines import builtin, process

    init = model_mod.Model.__init__

    def counted_init(self, *a, **k):
        counts["model_validations"] += 1
        init(self, *a, **k)

    model_mod.Model.__init__ = counted_init
    as_model = model_mod.as_model

    def counted_as_model(*a, **k):
        counts["as_model"] += 1
        return as_model(*a, **k)

    for mod in (model_mod, builtin, compression, process):
        if getattr(mod, "as_model", None) is as_model:
            mod.as_model = counted_as_model
    granule_for = compression.granule_for

    def counted_granule_for(*a, **k):
        counts["granule_for"] += 1
        return granule_for(*a, **k)

    compression.granule_for = counted_granule_for
    engine_init = builtin.BuiltinEngine.__init__

    def counted_engine_init(self, *a, **k):
        counts["engine_builds"] += 1
        engine_init(self, *a, **k)

    builtin.BuiltinEngine.__init__ = counted_engine_init
    validate = parameters.Parameter.validate

    def counted_validate(self, value, owner):
        if self.key in ("packing.seed", "packing.ensemble"):
            counts["seed_ensemble_checks"] += 1
        return validate(self, value, owner)

    parameters.Parameter.validate = counted_validate


def run_study(d: Path, executor: str) -> int:
    from bondcal.cli import main

    d.mkdir(parents=True)
    (d / "study.toml").write_text(STUDY)
    args = ["run", str(d / "study.toml"), "--no-progress", "--until", "uncertainty"]
    if executor != "local":
        args += ["--executor", executor, "--workers", "2"]
    return main(args)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dask", action="store_true", help="also count the Dask executor's run")
    ap.add_argument("--keep", type=Path, help="copy the study folders here")
    args = ap.parse_args()
    counts: Counter = Counter()
    instrument(counts)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        from bondcal.dem.warm import warm_kernels

        warm_kernels()  # compiled or loaded before counting
        counts.clear()
        rc = run_study(Path(tmp) / "local", "local")
        out["local"] = {"rc": rc, **dict(sorted(counts.items()))}
        if args.dask:
            import cloudpickle
            import distributed

            from bondcal.study import executors

            sent = []
            submit = distributed.Client.submit

            def recording_submit(self, fn, *a, **k):
                if fn is executors.evaluate_chunk:
                    sent.append(cloudpickle.dumps(a))
                return submit(self, fn, *a, **k)

            distributed.Client.submit = recording_submit
            counts.clear()
            rc = run_study(Path(tmp) / "dask", "dask")
            out["dask"] = {"rc": rc, **dict(sorted(counts.items()))}
            counts.clear()
            executors._ENGINES.clear()
            for payload in sent:  # what each worker does with a chunk (its engine built once per process)
                executors.evaluate_chunk(*cloudpickle.loads(payload))
            out["dask"].update({f"worker_{k}": v for k, v in sorted(counts.items())}, chunks=len(sent))
        if args.keep:
            shutil.copytree(tmp, args.keep, dirs_exist_ok=True)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
