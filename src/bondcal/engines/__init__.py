"""DEM engines behind one interface: see :mod:`bondcal.engines.base`.

:data:`ENGINES` is the one registry: name -> (module in this package, class). Adding an engine
is its module plus one line here; the study config, the executors and :func:`get_engine` read it.
"""

from importlib import import_module

from .base import RUN_STATUSES, Engine, RunResult, point_hash

__all__ = ["Engine", "RunResult", "RUN_STATUSES", "point_hash", "get_engine", "engine_class", "ENGINES"]

ENGINES: dict[str, tuple[str, str]] = {
    "builtin": ("builtin", "BuiltinEngine"),
    "analytic": ("analytic", "AnalyticEngine"),
    "yade": ("yade", "YadeEngine"),
    "external": ("external", "ExternalEngine"),
    "command": ("command", "CommandEngine"),
}


def engine_class(name: str) -> type:
    """The engine class registered as ``name`` (imported on demand)."""
    from ..errors import unknown_key

    if name not in ENGINES:
        raise unknown_key(name, ENGINES, "engine names")
    module, cls = ENGINES[name]
    return getattr(import_module(f".{module}", __name__), cls)


def get_engine(name: str, **options) -> Engine:
    """Build the engine registered as ``name`` with its keyword ``options``."""
    return engine_class(name)(**options)
