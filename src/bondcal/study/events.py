"""The study's event log (``log.jsonl``) and its decisions log (each stage's ``decision.json``).

``log.jsonl`` holds one JSON object a line, appended: ``time`` (ISO 8601 UTC), ``event`` and the
event's fields (docs/layout.md lists them). A decision is written twice: as a ``decision`` event,
and into its stage's ``decision.json`` (one object, or ``{"stage", "decisions": [...]}`` when a
stage decides several things), which the stage removes when it starts, so what is there was
decided in the stage's last run.
"""

from __future__ import annotations

import json
import os
import stat
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ..core.io import jsonable
from .files import StageFolder


def now() -> str:
    """The current time, ISO 8601 UTC to the millisecond."""
    return datetime.now(UTC).isoformat(timespec="milliseconds")


class EventLog:
    """Appends to ``<study_dir>/log.jsonl``."""

    def __init__(self, study_dir: str | Path):
        self.path = Path(study_dir) / "log.jsonl"

    def write(self, event: str, **fields: Any) -> None:
        """Append one event."""
        from .store import StoreError, folder_gone

        rec = {"time": now(), "event": event, **fields}
        if not self.path.parent.is_dir():  # moved or deleted during the run: said as such
            raise folder_gone(self.path.parent)
        line = (json.dumps(jsonable(rec), sort_keys=False) + "\n").encode("utf-8")
        try:  # O_NONBLOCK: a named pipe there is not waited on (the run hung, deaf to SIGTERM)
            fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT | os.O_NONBLOCK | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise StoreError(f"{self.path}: cannot be written ({exc.strerror or exc}).") from None
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise self._not_a_file()
            os.write(fd, line)
        except OSError as exc:
            raise StoreError(f"{self.path}: cannot be written ({exc.strerror or exc}).") from None
        finally:
            os.close(fd)

    def check(self) -> None:
        """Refuse, before a run creates anything (the store), a ``log.jsonl`` that exists and is not
        a regular file (a named pipe, a folder): the run's first event failed on it, after an empty
        store had been made."""
        if self.path.exists() and not self.path.is_symlink() and not self.path.is_file():
            raise self._not_a_file()

    def _not_a_file(self) -> Exception:
        from .store import StoreError

        return StoreError(f"{self.path}: is not a regular file (a named pipe? a folder?); the study's event log is "
                          f"written there. Remove it.")

    def decide(self, folder: StageFolder, decision: str, value: Any, automatic: bool, reason: str,
               **extra: Any) -> dict:
        """Record a decision of ``folder``'s stage: a ``decision`` event and ``decision.json``.

        A decision made again in the same run replaces the earlier one of the same name.
        """
        d = {"stage": folder.stage, "decision": decision, "value": value, "automatic": automatic,
             "reason": reason, **extra}
        self.write("decision", **d)
        path = folder.path("decision.json")
        existing = json.loads(path.read_text()) if path.is_file() else None
        if existing is not None:
            items = existing.get("decisions", [existing]) if isinstance(existing, dict) else list(existing)
            existing = {"stage": folder.stage,
                        "decisions": [e for e in items if e.get("decision") != decision] + [d]}
        else:
            existing = d
        folder.write_json("decision.json", existing)
        return d
