"""``bondcal status DIR``: what is done, running and pending."""

from __future__ import annotations

import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("status", help="show a study's stages and runs (done, running, pending)",
                              description="Show what is done, running and pending; works while a run is going on.")
    p.add_argument("dir", help="the study folder (or its study.toml)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..study import Study

    path = Path(args.dir)
    study = Study.from_toml(path)
    st = study.status()
    states = ("ok", "no-crush", "unstable", "failed", "running", "pending")
    print(f"study {study.config['study']['name']!r} in {study.dir}")
    print(f"{'stage':<14}{'state':<10}" + "".join(f"{s:>10}" for s in states))
    for stage in study.stages:
        s = st["stages"][stage]
        state = ("not used" if s.get("used") is False else "lost" if stage in st["lost"] and s["done"]
                 else "done" if s["done"] else "old" if s.get("old")
                 else "stale" if s["stale"] else "-")
        runs = s["runs"]
        cells = "".join(f"{runs.get(k, 0) if runs else '':>10}" for k in states)
        print(f"{stage:<14}{state:<10}{cells}")
    if "all_runs" in st:
        total = sum(st["all_runs"].values())
        print(f"stored simulations: {total} (" + ", ".join(f"{k} {v}" for k, v in sorted(st["all_runs"].items())) + ")")
    else:
        print("no store yet")
    if st["running_by"]:
        print("running now in process " + ", ".join(map(str, st["running_by"])))
    elif st.get("lock_holder"):
        print(f"being run by {st['lock_holder']} (between simulations)")
    if st.get("dead_owners"):
        n = st["all_runs"].get("running", 0)
        print(f"{n} run(s) marked running by process {', '.join(map(str, st['dead_owners']))}, which is gone; "
              f"the next `bondcal run` queues them again")
    for why in st["unreadable"]:
        print(f"bondcal status: note: {why}; its state is the one recorded when it ran (put the files back "
              f"before `bondcal run`)", file=sys.stderr)
    if st["lost"]:
        print(f"stage(s) marked lost were computed from runs that are no longer in {study.dir / 'store.sqlite'} "
              f"(deleted, emptied, replaced, or an older copy of it put back); `bondcal run` refuses them until the "
              f"store is restored or {study.dir / 'stages'} is deleted")
    return 0
