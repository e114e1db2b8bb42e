"""The study: a config, a store of every simulation, executors and the resumable stages.

>>> from bondcal.study import Study
>>> study = Study.from_toml("demo-study/study.toml")     # doctest: +SKIP
>>> study.run(until="factorial")                          # doctest: +SKIP
>>> study.results("factorial")                            # doctest: +SKIP
"""

from .config import STAGES, StudyConfig, load
from .pipeline import PendingRuns, Study
from .store import Store, StoreError, StoreLockedError

__all__ = ["Study", "StudyConfig", "load", "STAGES", "Store", "StoreError", "StoreLockedError", "PendingRuns"]
