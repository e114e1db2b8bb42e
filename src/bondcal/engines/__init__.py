"""DEM engines behind one interface: see :mod:`bondcal.engines.base`."""

from .base import RUN_STATUSES, Engine, RunResult, point_hash

__all__ = ["Engine", "RunResult", "RUN_STATUSES", "point_hash", "get_engine"]


def get_engine(name: str, **options) -> Engine:
    """Build an engine by name ("builtin", "yade", "external", "command")."""
    from ..errors import unknown_key

    if name == "builtin":
        from .builtin import BuiltinEngine

        return BuiltinEngine(**options)
    if name == "analytic":
        from .analytic import AnalyticEngine

        return AnalyticEngine(**options)
    if name == "yade":
        from .yade import YadeEngine

        return YadeEngine(**options)
    if name == "external":
        from .external import ExternalEngine

        return ExternalEngine(**options)
    if name == "command":
        from .command import CommandEngine

        return CommandEngine(**options)
    raise unknown_key(name, ["builtin", "analytic", "yade", "external", "command"], "engine names")
