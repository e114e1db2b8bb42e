"""The study: a config, a store of every simulation, executors and the resumable stages.

>>> from bondcal.study import Study
>>> study = Study.from_toml("demo-study/study.toml")     # doctest: +SKIP
>>> study.run(until="factorial")                          # doctest: +SKIP
>>> study.results("factorial")                            # doctest: +SKIP

Names load on first use, so that ``bondcal --help`` (which imports ``study.config`` for the
stage names) does not import pandas and the pipeline.
"""

from importlib import import_module

_WHERE = {
    "STAGES": "config", "StudyConfig": "config", "load": "config",
    "PendingRuns": "pipeline", "Study": "pipeline",
    "Store": "store", "StoreError": "store", "StoreLockedError": "store",
}
__all__ = list(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
