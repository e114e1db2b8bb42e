"""``bondcal init DIR``: write the example study (commented study.toml + tester curves)."""

from __future__ import annotations


def register(subparsers) -> None:
    from ..study.template import PROFILE_HELP

    p = subparsers.add_parser(
        "init", help="write an example study (the paper's coated fertilizer) into a folder",
        description="Write DIR/study.toml (every key with its unit and default) and the example tester "
                    "curves (SYNTHETIC) into DIR/tests/.")
    p.add_argument("dir", help="the study folder to create")
    p.add_argument("--profile", choices=tuple(PROFILE_HELP), default="paper",
                   help="; ".join(f"{k}: {v}" for k, v in PROFILE_HELP.items()))
    p.add_argument("--force", action="store_true", help="overwrite an existing study.toml (stored runs are kept; files in tests/ that are not bondcal's example curves are never overwritten)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..core.errors import ConfigError, shell_word
    from ..study.config import load
    from ..study.template import example_curves, write_study

    if not str(args.dir).strip():  # an unset shell variable: "" would write into the working folder
        raise ConfigError(f"the study folder must be named: DIR is {args.dir!r}.")
    from ..study.store import study_lock

    with study_lock(args.dir):  # a run reads study.toml (and its report reads it again): not while it runs
        path = write_study(args.dir, args.profile, force=args.force)
    cfg = load(path)  # the written file must validate
    n = len(example_curves(args.profile))  # also a series study's, which [target] curves does not list
    print(f"{path}: study '{cfg['study']['name']}', profile {args.profile}, {n} tester curves in {path.parent / 'tests'}")
    print(f"next: bondcal run {shell_word(path)}")
    return 0
