"""A canonical digest of a study folder's results, to compare two source trees (issue 19).

    python benchmarks/study_digest.py STUDY_DIR > a.txt      # on the old tree's study
    python benchmarks/study_digest.py STUDY_DIR > b.txt      # the same study run by the new tree
    diff a.txt b.txt                                          # empty: byte-identical results

One line per stored row of ``runs``, ``settings`` and ``plan`` (store.sqlite), per stage file
(``stages/**``: CSV, JSON, text), per report table (``report/tables/*.csv``) and per stored curve
(``curves/*.npz``), each with a hash of its content. What differs between two runs of the same
study on the same tree is left out: wall times and time stamps (columns and keys named wall,
seconds or time; ``created``, ``started``, ``finished``, ``heartbeat``, ``owner_pid``), the random
``store_id`` in each ``done.json`` and ``report/tables/stage_times.csv``. Run twice on one tree,
the digests are identical. Not a timed test: the figures are hashes.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import re
import sqlite3
from pathlib import Path

STORE_TIMES = {"owner_pid", "heartbeat", "created", "started", "finished", "wall_s"}
DONE_TIMES = {"finished", "started", "wall_s", "seconds", "when", "store_id", "store"}
TIME_NAME = re.compile(r"wall|seconds|time")


def _strip(o):
    if isinstance(o, dict):
        return {k: _strip(v) for k, v in o.items() if not TIME_NAME.search(k)}
    if isinstance(o, list):
        return [_strip(v) for v in o]
    return o


def _file_text(p: Path) -> str:
    t = p.read_text(encoding="utf-8")
    if p.name == "done.json":
        return json.dumps({k: v for k, v in json.loads(t).items() if k not in DONE_TIMES}, sort_keys=True)
    if p.suffix == ".json":
        return json.dumps(_strip(json.loads(t)), sort_keys=True)
    if p.suffix == ".csv":
        rows = list(csv.reader(io.StringIO(t)))
        if rows:
            drop = {i for i, h in enumerate(rows[0]) if TIME_NAME.search(h)}
            return "\n".join(",".join(c for i, c in enumerate(r) if i not in drop) for r in rows)
    return t


def digest(study: Path) -> list[str]:
    """The digest's lines of one study folder (see the module docstring)."""
    out = []
    con = sqlite3.connect(f"file:{study / 'store.sqlite'}?mode=ro", uri=True)
    try:
        for table in ("runs", "settings", "plan"):
            keep = [r[1] for r in con.execute(f"pragma table_info({table})") if r[1] not in STORE_TIMES]
            for row in sorted(con.execute(f"select {','.join(keep)} from {table}").fetchall(), key=repr):
                r = dict(zip(keep, row))
                if "diagnostics" in r:
                    r["diagnostics"] = json.dumps(_strip(json.loads(r["diagnostics"])), sort_keys=True)
                out.append(f"{table} {json.dumps(r, sort_keys=True)}")
    finally:
        con.close()
    files = sorted([*(study / "stages").rglob("*"), *(study / "report" / "tables").glob("*.csv")])
    for p in files:
        if p.is_file() and p.suffix in (".csv", ".json", ".txt") and p.name != "stage_times.csv":
            h = hashlib.sha256(_file_text(p).encode()).hexdigest()[:16]
            out.append(f"file {p.relative_to(study)} {h}")
    for p in sorted((study / "curves").glob("*.npz")):
        out.append(f"curve {p.name} {hashlib.sha256(p.read_bytes()).hexdigest()[:16]}")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study", type=Path, help="a study folder (with store.sqlite)")
    args = ap.parse_args()
    if not (args.study / "store.sqlite").is_file():
        ap.error(f"{args.study}: no store.sqlite (is it a study folder?)")
    print("\n".join(digest(args.study)))
