"""A corpus of malformed inputs, each run through the real CLI in a child process.

Every case must exit with status 2, print at most two lines on stderr that name the file, key or
value (no traceback, no warning), be refused within ``REFUSAL_S`` CPU seconds, and leave every stored
run of a study unchanged. Each child runs under a 2 GiB address-space limit (``RLIMIT_AS``), a
CPU-time limit and a wall-clock timeout, so an input that would allocate or loop without bound
fails the test instead of the machine. The cases run
two at a time (each in its own folder; a study case works on its own copy of the study).

A child is a fork of a server process that has done what every ``python -m bondcal`` does before it
parses its arguments (import :mod:`bondcal.cli` and every command module) and imported the
third-party libraries most cases import later (``PRELOAD``), so a case does not pay the
interpreter's start-up again (and frozen those objects, ``gc.freeze``, so that a child's garbage
collections do not write to every inherited page and have it copied); it then runs ``python -m bondcal`` as the
interpreter would (``runpy``, ``SystemExit`` as the exit status, an uncaught exception printed as a
traceback, status 1). Its exit status, stderr and CPU time are its own; the server's start-up CPU
time is added to each case's, so ``REFUSAL_S`` still counts the start-up. One case of each command
(``FRESH``) also runs as a fresh ``python -m bondcal`` process and must pass the same checks.
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

ADDRESS_SPACE = 2 * 1024**3  # bytes
CPU_S = 60
WALL_S = 60  # a hang (a FIFO read) ends here, as a failure
REFUSAL_S = 10  # CPU seconds of each refusal, the child's own (start-up and imports included: a forked
                # child adds the server's start-up): the machine's load does not count, a refusal that
                # parses 50 MB or loops does
WORKERS = 2
pytestmark = pytest.mark.slow  # 250 child processes: the longest file of the suite


def _limits():
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))
    resource.setrlimit(resource.RLIMIT_CPU, (CPU_S, CPU_S))


@dataclass
class Case:
    """One malformed input: ``make(d)`` writes what it needs into ``d`` and returns the CLI args."""

    id: str
    make: Callable[[Path], list[str]]
    names: tuple[str, ...]  # stderr must contain at least one of these (file, key or value)
    study: str | None = None  # "analytic" or "external": a copy of that study at d / "study"
    check: Callable[[Path], None] | None = None  # extra check after the run


CASES: list[Case] = []


def case(id_, names, study=None, check=None):
    def deco(fn):
        CASES.append(Case(id_, fn, tuple([names] if isinstance(names, str) else names), study, check))
        return fn
    return deco


def simple(id_, args, names, study=None):
    CASES.append(Case(id_, lambda d, a=args: [x.format(d=d) for x in a],
                      tuple([names] if isinstance(names, str) else names), study))


def write(path: Path, text, mode="w") -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    if mode == "wb":
        path.write_bytes(text)
    else:
        path.write_text(text)
    return str(path)


# ============================================================================ simulate =========
for key, value in [("bond.normal_stiffness_per_area", "1e30"), ("bond.shear_stiffness_per_area", "1e30"),
                   ("particle.shear_modulus", "1e30"), ("loading.platen_speed", "1e-300"),
                   ("granule.diameter", "0.2"), ("packing.sphere_radius", "1e-9"),
                   ("loading.time_step_fraction", "1e-300"), ("particle.density", "1e-300"),
                   ("loading.max_travel", "1e300"), ("loading.initial_gap", "1e300")]:
    simple(f"simulate-{key}={value}", ["simulate", "--set", f"{key}={value}"], key)
simple("simulate-record-rows", ["simulate", "--set", "loading.record_every=1", "--set", "loading.platen_speed=1e-4"],
       "loading.record_every")
simple("simulate-granule-axis", ["simulate", "--set", "granule.shape=ellipsoid", "--set", "granule.axis_z=10"],
       "granule.axis_z")
simple("simulate-typo", ["simulate", "--set", "bond.raduis=1e-4"], "bond.raduis")
simple("simulate-negative", ["simulate", "--set", "bond.radius=-1"], "bond.radius")
simple("simulate-nan", ["simulate", "--set", "bond.radius=nan"], "bond.radius")
simple("simulate-inf", ["simulate", "--set", "bond.radius=inf"], "bond.radius")
simple("simulate-no-equals", ["simulate", "--set", "bond.radius"], "bond.radius")
simple("simulate-text", ["simulate", "--set", "bond.radius=wide"], "wide")
simple("simulate-shape", ["simulate", "--set", "granule.shape=cube"], "cube")
simple("simulate-wide-bond", ["simulate", "--set", "bond.radius=1e-2"], "bond.radius")
simple("simulate-record-every-0", ["simulate", "--set", "loading.record_every=0"], "loading.record_every")
simple("simulate-record-every-float", ["simulate", "--set", "loading.record_every=2.5"], "loading.record_every")
simple("simulate-poisson", ["simulate", "--set", "particle.poisson_ratio=0.5"], "particle.poisson_ratio")
simple("simulate-polydispersity", ["simulate", "--set", "packing.polydispersity=0.9"], "packing.polydispersity")
simple("simulate-sphere-vs-granule", ["simulate", "--set", "packing.sphere_radius=3e-3"], "packing.sphere_radius")
simple("simulate-missing-config", ["simulate", "{d}/nope.toml"], "nope.toml")
simple("simulate-missing-packing", ["simulate", "--set", "packing.file={d}/nope.csv"], "nope.csv")
simple("simulate-snapshot-every-0", ["simulate", "--snapshot-every", "0", "--vtk", "{d}/vtk"], "--snapshot-every")
simple("simulate-gif-missing-folder", ["simulate", "--gif", "{d}/no/such/x.gif"], "no/such")
simple("simulate-plot-is-folder", ["simulate", "--plot", "{d}"], "--plot")


@case("simulate-bad-toml", "bad.toml")
def _(d):
    return ["simulate", write(d / "bad.toml", "[model\nbond.radius = 1")]


@case("simulate-toml-no-model", "[model]")
def _(d):
    return ["simulate", write(d / "m.toml", "[other]\nx = 1\n")]


@case("simulate-toml-bad-value", "bond.radius")
def _(d):
    return ["simulate", write(d / "m.toml", '[model]\n"bond.radius" = "big"\n')]


@case("simulate-toml-binary", "m.toml")
def _(d):
    return ["simulate", write(d / "m.toml", b"\x89PNG\r\n\x1a\n\x00\xff\xfe", "wb")]


@case("simulate-toml-huge-stiffness", "bond.normal_stiffness_per_area")
def _(d):
    return ["simulate", write(d / "m.toml", '[model.bond]\nnormal_stiffness_per_area = 1e30\n')]


@case("simulate-packing-nan", "p.csv")
def _(d):
    path = write(d / "p.csv", "x,y,z,r\n0,0,0,1e-4\nnan,0,0,1e-4\n")
    return ["simulate", "--set", f"packing.file={path}"]


@case("simulate-packing-binary", "p.csv")
def _(d):
    path = write(d / "p.csv", bytes(range(256)) * 8, "wb")
    return ["simulate", "--set", f"packing.file={path}"]


# ============================================================================ packing ==========
simple("packing-big-granule", ["packing", "--set", "granule.diameter=0.2"], "granule.diameter")
simple("packing-tiny-spheres", ["packing", "--set", "packing.sphere_radius=1e-9"], "packing.sphere_radius")
simple("packing-out-missing-folder", ["packing", "-o", "{d}/no/p.csv"], "no/p.csv")
simple("packing-negative-seed", ["packing", "--set", "packing.seed=-1"], "packing.seed")

# ============================================================================ design ===========
F4 = ["--factor", "X1=6.4e9:9.6e9", "--factor", "X2=1.28e10:1.92e10", "--factor", "X3=4e5:6e5",
      "--factor", "X4=8e5:1.2e6"]
simple("design-factorial-levels-100", ["design", "factorial", "--levels", "100", *F4], ["100", "levels"])
simple("design-factorial-levels-1", ["design", "factorial", "--levels", "1", *F4], "levels")
simple("design-lhs-huge", ["design", "lhs", "--runs", "1000000000", *F4], "1e+09")
simple("design-sobol-no-runs", ["design", "sobol", *F4], "--runs")
simple("design-ccd-30-factors", ["design", "ccd", *[a for i in range(30) for a in ("--factor", f"F{i}=0:1")]],
       "central composite")
simple("design-out-missing-folder", ["design", "pb", *F4, "--out", "{d}/no/such/design.csv"], "no/such")
simple("design-out-under-a-file", ["design", "pb", *F4, "--out", "/etc/hostname/design.csv"], "/etc/hostname")
simple("design-low-above-high", ["design", "pb", "--factor", "X1=2:1", "--factor", "X2=0:1"], "X1")
simple("design-not-a-number", ["design", "pb", "--factor", "X1=a:b", "--factor", "X2=0:1"], "X1")
simple("design-no-range", ["design", "pb", "--factor", "X1", "--factor", "X2=0:1"], "X1")
simple("design-nan", ["design", "pb", "--factor", "X1=nan:1", "--factor", "X2=0:1"], "X1")
simple("design-inf", ["design", "factorial", "--factor", "X1=0:inf", "--factor", "X2=0:1"], "X1")
simple("design-duplicate", ["design", "pb", "--factor", "X1=0:1", "--factor", "X1=0:2"], "X1")
simple("design-pb-13", ["design", "pb", *F4, "--runs", "13"], "13")
simple("design-bad-kind", ["design", "taguchi", *F4], "taguchi")

# ============================================================================ anova / ascent ===
RESULTS = "run,X1,X2,X3,Y1,Y2\n" + "".join(
    f"{i + 1},{a},{b},{c},{0.4 + 0.01 * i},{50 + i}\n"
    for i, (a, b, c) in enumerate([(1, 1, -1), (-1, 1, 1), (1, -1, 1), (-1, -1, -1), (1, 1, 1), (-1, 1, -1),
                                    (1, -1, -1), (-1, -1, 1), (1, 1, 1), (-1, -1, -1), (1, -1, 1), (-1, 1, -1)]))


def _anova(d, text=RESULTS, extra=()):
    return ["anova", write(d / "results.csv", text), "--factors", "X1,X2,X3", "--responses", "Y1,Y2", *extra]


case("anova-missing-file", "nope.csv")(lambda d: ["anova", str(d / "nope.csv"), "--factors", "X1", "--responses", "Y1"])
case("anova-missing-column", "X9")(lambda d: _anova(d)[:3] + ["X1,X9", "--responses", "Y1"])
case("anova-text-cell", "fifty")(lambda d: _anova(d, RESULTS.replace(",50\n", ",fifty\n", 1)))
case("anova-nan-cell", ["Y2", "results.csv"])(lambda d: _anova(d, RESULTS.replace(",50\n", ",nan\n", 1)))
case("anova-empty-file", "results.csv")(lambda d: _anova(d, ""))
case("anova-binary-file", "results.csv")(lambda d: ["anova", write(d / "results.csv", b"\x00\xff" * 500, "wb"),
                                                    "--factors", "X1", "--responses", "Y1"])
case("anova-csv-missing-folder", "no/t.csv")(lambda d: _anova(d, extra=("--csv", str(d / "no" / "t.csv"))))
case("anova-plot-missing-folder", "no/p.png")(lambda d: _anova(d, extra=("--plot", str(d / "no" / "p.png"))))
case("anova-alpha", "alpha")(lambda d: _anova(d, extra=("--alpha", "2")))
case("anova-same-factor-response", "Y1")(lambda d: _anova(d)[:3] + ["X1,Y1", "--responses", "Y1"])
case("ascent-target-zero", "Y1=0")(lambda d: ["ascent", _anova(d)[1], "--factors", "X1,X2,X3", "--responses", "Y1,Y2",
                                              "--target", "Y1=0", "--target", "Y2=58"])
case("ascent-target-text", "abc")(lambda d: ["ascent", _anova(d)[1], "--factors", "X1,X2,X3", "--responses", "Y1,Y2",
                                             "--target", "Y1=abc", "--target", "Y2=58"])
case("ascent-out-missing-folder", "no/s.csv")(lambda d: ["ascent", _anova(d)[1], "--factors", "X1,X2,X3",
                                                         "--responses", "Y1,Y2", "--target", "Y1=0.45",
                                                         "--target", "Y2=58", "--out", str(d / "no" / "s.csv")])
case("ascent-huge-steps", "steps")(lambda d: ["ascent", _anova(d)[1], "--factors", "X1,X2,X3", "--responses", "Y1,Y2",
                                              "--target", "Y1=0.45", "--target", "Y2=58", "--steps", "1000000000"])

# ============================================================================ train / invert ===


def _model_doc(kind="rsm") -> dict:
    from bondcal.surrogate import make_surrogate
    from bondcal.surrogate.serialize import surrogate_to_dict

    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (30, 2))
    Y = np.column_stack([1 + X[:, 0] + X[:, 1] ** 2, 2 + X[:, 0] * X[:, 1]])
    params = {"pso-bp": dict(hidden=3, pso_particles=4, pso_iterations=3, max_epochs=5)}.get(kind, {})
    m = make_surrogate(kind, **params).fit(X, Y, factor_names=["a", "b"], response_names=["y1", "y2"])
    return surrogate_to_dict(m)


DOCS: dict[str, dict] = {}


def _doc(kind="rsm"):
    if kind not in DOCS:
        DOCS[kind] = _model_doc(kind)
    return json.loads(json.dumps(DOCS[kind]))


def _invert(d, doc=None, text=None, extra=(), targets=("y1=1.5", "y2=2.2")):
    path = d / "model.json"
    if text is not None:
        write(path, text, "wb" if isinstance(text, bytes) else "w")
    else:
        write(path, json.dumps(doc if doc is not None else _doc()))
    return ["invert", str(path), *[a for t in targets for a in ("--target", t)], *extra]


def _mutate(kind, fn):
    doc = _doc(kind)
    fn(doc)
    return doc


def _runs(m, n):
    """``m``'s training runs replaced by ``n`` varied ones, its data range theirs (a consistent document)."""
    X = [[i % 7 / 7, i % 11 / 11] for i in range(n)]
    Y = [[1 + i % 5 / 2.5, 2 + i % 3 / 3] for i in range(n)]
    m["data"].update(n_samples=n, X=X, Y=Y, input_min=[0.0, 0.0], input_max=[6 / 7, 10 / 11],
                     output_min=[1.0, 2.0], output_max=[1 + 4 / 2.5, 2 + 2 / 3])
    for side, scaling in m["state"]["scaling"].items():  # every kind scales by the data's range
        scaling.update(min=m["data"][f"{side}_min"], max=m["data"][f"{side}_max"])


case("invert-binary", "model.json")(lambda d: _invert(d, text=bytes(range(256)) * 40))
case("invert-not-json", "model.json")(lambda d: _invert(d, text="{not json"))
case("invert-json-list", "model.json")(lambda d: _invert(d, text="[1, 2, 3]"))
case("invert-deep-nesting", "model.json")(lambda d: _invert(d, text="[" * 200000 + "]" * 200000))
case("invert-nan-coefficient", "model.json")(  # written as NaN, which JSON does not have
    lambda d: _invert(d, _mutate("rsm", lambda m: m["state"]["coef"][0].__setitem__(0, float("nan")))))
case("invert-null-coefficient", ["model.json", "state.coef"])(
    lambda d: _invert(d, _mutate("rsm", lambda m: m["state"]["coef"][0].__setitem__(0, None))))
case("invert-1e999-coefficient", ["model.json", "state.coef"])(  # parses as inf
    lambda d: _invert(d, text=json.dumps(_mutate("rsm", lambda m: m["state"]["coef"][0].__setitem__(0, 12345.678)))
                      .replace("12345.678", "1e999")))
case("invert-wrong-shape-coef", ["model.json", "state.coef"])(
    lambda d: _invert(d, _mutate("rsm", lambda m: m["state"].__setitem__("coef", m["state"]["coef"][:2]))))
case("invert-wrong-shape-X", ["model.json", "data.X"])(
    lambda d: _invert(d, _mutate("rsm", lambda m: m["data"].__setitem__("X", [r[:1] for r in m["data"]["X"]]))))
case("invert-wrong-shape-min", ["model.json", "input_min"])(
    lambda d: _invert(d, _mutate("rsm", lambda m: m["data"].__setitem__("input_min", [0.0]))))
case("invert-ragged", ["model.json", "data.Y"])(
    lambda d: _invert(d, _mutate("rsm", lambda m: m["data"]["Y"][0].append(3.0))))
case("invert-weights-shape", ["model.json", "state.weights"])(
    lambda d: _invert(d, _mutate("pso-bp", lambda m: m["state"].__setitem__("weights", m["state"]["weights"][:-1]))))
case("invert-weights-null", ["model.json", "state.weights"])(
    lambda d: _invert(d, _mutate("pso-bp", lambda m: m["state"]["weights"].__setitem__(0, None))))
case("invert-hidden-huge", ["model.json", "state.hidden"])(
    lambda d: _invert(d, _mutate("pso-bp", lambda m: m["state"].__setitem__("hidden", 10**9))))
case("invert-constant-scaling", ["model.json", "scaling"])(
    lambda d: _invert(d, _mutate("rsm", lambda m: m["state"]["scaling"]["input"].__setitem__(
        "max", m["state"]["scaling"]["input"]["min"]))))
case("invert-unknown-kind", ["model.json", "xyz"])(lambda d: _invert(d, _mutate("rsm", lambda m: m.__setitem__("kind", "xyz"))))
case("invert-names-not-strings", ["model.json", "factor_names"])(
    lambda d: _invert(d, _mutate("rsm", lambda m: m["data"].__setitem__("factor_names", [1, 2]))))
case("invert-missing-state", ["model.json", "state"])(lambda d: _invert(d, _mutate("rsm", lambda m: m.pop("state"))))
case("invert-n-samples-text", ["model.json", "n_samples"])(
    lambda d: _invert(d, _mutate("rsm", lambda m: m["data"].__setitem__("n_samples", "many"))))
case("invert-unknown-target", "nope")(lambda d: _invert(d, targets=("nope=1",)))
case("invert-target-text", "abc")(lambda d: _invert(d, targets=("y1=abc", "y2=2")))
case("invert-out-missing-folder", "no/c.csv")(lambda d: _invert(d, extra=("--out", str(d / "no" / "c.csv"))))
case("invert-candidates-0", "n_candidates")(lambda d: _invert(d, extra=("--candidates", "0")))
case("invert-starts-huge", "n_starts")(lambda d: _invert(d, extra=("--starts", "1000000000")))
case("invert-seed-negative", "--seed")(lambda d: _invert(d, extra=("--seed", "-1")))
simple("design-seed-negative", ["design", "lhs", "--runs", "8", *F4, "--seed", "-1"], "--seed")
case("invert-gp-too-many-samples", ["model.json", "n_samples"])(
    lambda d: _invert(d, _mutate("gp", lambda m: _runs(m, 20000))))
case("invert-not-a-file", "/dev/zero")(lambda d: ["invert", "/dev/zero", "--target", "y1=1"])


@case("invert-huge-file", "model.json")
def _(d):
    path = d / "model.json"
    with path.open("wb") as fh:  # sparse: 400 MiB claimed, nothing written
        fh.truncate(400 * 1024**2)
    return ["invert", str(path), "--target", "y1=1"]


TRAIN = "a,b,y\n" + "".join(f"{i % 5},{i % 3},{i * 0.1}\n" for i in range(30))


def _train(d, text=TRAIN, extra=()):
    return ["train", write(d / "data.csv", text), "--factors", "a,b", "--responses", "y", "--model", "rsm",
            "--out", str(d / "m.json"), *extra]


case("train-missing-file", "nope.csv")(lambda d: ["train", str(d / "nope.csv"), "--factors", "a", "--responses", "y"])
case("train-seed-negative", "--seed")(lambda d: _train(d, extra=("--seed", "-1")))
case("train-hidden-0", "--hidden")(lambda d: _train(d, extra=("--hidden", "0")))
case("train-hidden-huge", "hidden")(lambda d: _train(d, extra=("--hidden", "100000000", "--model", "bp")))
case("train-nan-cell", "data.csv")(lambda d: _train(d, TRAIN.replace("\n0,0,0.0\n", "\n0,0,nan\n")))
case("train-out-under-a-file", "/etc/hostname")(lambda d: _train(d)[:-2] + ["--out", "/etc/hostname/m.json"])
case("train-factor-is-response", "y")(lambda d: _train(d)[:3] + ["a,y", "--responses", "y"])
case("train-folds-huge", ["folds", "1000000000"])(lambda d: _train(d, extra=("--model", "auto", "--folds", "1000000000")))

# ============================================================================ target ===========
CURVE = "Displacement (mm),Force (N)\n" + "".join(f"{x / 100:.3f},{(x if x < 45 else 10) * 1.3:.3f}\n"
                                                 for x in range(80))
simple("target-missing-file", ["target", "{d}/nope.csv"], "nope.csv")
case("target-delimiter-two-chars", ";;")(lambda d: ["target", write(d / "c.csv", CURVE), "--delimiter", ";;"])
case("target-delimiter-letter", "'x'")(lambda d: ["target", write(d / "c.csv", CURVE), "--delimiter", "x"])
case("target-binary", "c.csv")(lambda d: ["target", write(d / "c.csv", bytes(range(256)) * 30, "wb")])
case("target-empty", "c.csv")(lambda d: ["target", write(d / "c.csv", "")])
case("target-text-only", "c.csv")(lambda d: ["target", write(d / "c.csv", "hello\nworld\n")])
case("target-bad-unit", "parsec")(lambda d: ["target", write(d / "c.csv", CURVE), "--displacement-unit", "parsec"])
case("target-bad-layout", "nope")(lambda d: ["target", write(d / "c.csv", CURVE), "--layout", "nope"])
case("target-bad-encoding", "klingon")(lambda d: ["target", write(d / "c.csv", CURVE), "--encoding", "klingon"])
case("target-csv-missing-folder", "--csv")(lambda d: ["target", write(d / "c.csv", CURVE), "--csv", str(d / "no" / "t.csv")])
case("target-plot-missing-folder", "--plot")(lambda d: ["target", write(d / "c.csv", CURVE), "--plot", str(d / "no" / "t.png")])
case("target-features-bad-window", "--post-peak-window")(
    lambda d: ["target", write(d / "c.csv", CURVE), "--features", "--post-peak-window", "-1"])
case("simulate-curve-missing-folder", "--curve")(lambda d: ["simulate", "--curve", str(d / "no" / "c.csv")])

# ============================================================================ sensitivity ======
simple("sensitivity-not-a-study", ["sensitivity", "{d}/nope"], "nope")
simple("sensitivity-bad-stage", ["sensitivity", "{d}/study", "--stage", "nonsense"], "nonsense", study="analytic")
simple("sensitivity-bad-alpha", ["sensitivity", "{d}/study", "--alpha", "1.5"], "--alpha", study="analytic")

# ============================================================================ study config =====


def _edit_study(d, old, new, count=1):
    toml = d / "study" / "study.toml"
    text = toml.read_text()
    if old is None:
        text += new
    else:
        assert old in text, old
        text = text.replace(old, new, count)
    toml.write_text(text)
    return str(toml)


def study_case(id_, old, new, names, command="run", extra=()):
    def make(d):
        toml = _edit_study(d, old, new)
        target = toml if command in ("run",) else str(Path(toml).parent)
        return [command, target, *(["--no-progress"] if command == "run" else []), *extra]
    CASES.append(Case(id_, make, tuple([names] if isinstance(names, str) else names), "analytic"))


study_case("config-unknown-section", None, "\n[screenin]\nruns = 12\n", "screenin")
study_case("config-unknown-key", "[factorial]\n", "[factorial]\nlevles = 3\n", "levles")
study_case("config-levels-100-range", "[factorial]\nlevels = 3\n",
           '[ascent.factorial_range]\n"bond.radius" = [1e-4, 2e-4]\n"bond.critical_normal_stress" = [4e5, 6e5]\n'
           '"bond.critical_shear_stress" = [8e5, 1.2e6]\n"bond.normal_stiffness_per_area" = [6.4e9, 9.6e9]\n'
           '[factorial]\nlevels = 100\n', ["factorial.levels"])
study_case("config-levels-huge", "levels = 3", "levels = 1000000000", "factorial.levels")
study_case("config-levels-100-significant", "[factorial]\nlevels = 3\n",
           '[screening]\nsignificant_factors = ["bond.radius", "bond.critical_normal_stress", "bond.critical_shear_stress",'
           ' "bond.normal_stiffness_per_area"]\n[factorial]\nlevels = 100\n', ["factorial.levels"])
study_case("config-levels-text", "levels = 3", 'levels = "four"', "factorial.levels")
study_case("config-ascent-steps-huge", "steps = 5", "steps = 1000000000", "ascent.steps")
study_case("config-hidden-huge", "hidden = 5", "hidden = 100000000", "surrogate.hidden")
study_case("config-particles-huge", "particles = 8", "particles = 1000000000", "surrogate.particles")
study_case("config-starts-huge", "starts = 20", "starts = 1000000000", "inverse.starts")
study_case("config-bad-toml", "[factorial]\n", "[factorial\n", "study.toml")
study_case("config-range-reversed", "low = 6.4e9", "low = 9.9e9", "bond.normal_stiffness_per_area")
study_case("config-range-nan", "low = 6.4e9", "low = nan", "bond.normal_stiffness_per_area")
study_case("config-range-text", "low = 6.4e9", 'low = "low"', "bond.normal_stiffness_per_area")
study_case("config-model-typo", "[target]\n", '[model]\n"bond.raduis" = 1e-4\n[target]\n', "bond.raduis")
study_case("config-model-huge-spheres", 'name = "analytic"',
           'name = "builtin"\n[model]\n"packing.sphere_radius" = 1e-9\n', "packing.sphere_radius")
study_case("config-limits-bad", "[factorial]\n", '[ascent.limits]\n"bond.radius" = "wide"\n[factorial]\n',
           "bond.radius")
study_case("config-limits-unknown-factor", "[factorial]\n", '[ascent.limits]\n"bond.radios" = [1, 2]\n[factorial]\n',
           "bond.radios")
study_case("config-engine-unknown", 'name = "analytic"', 'name = "edem-pro"', "edem-pro")
study_case("config-engine-option", 'name = "analytic"', 'name = "analytic"\nspeed = 3', "speed")

# ============================================================================ advise ===========
_CANDIDATE = '\n[[advise.candidate]]\nname = "small"\n[advise.candidate.model]\n'
study_case("advise-no-posterior", None, "", ["no posterior", "uncertainty"], command="advise")
study_case("advise-candidate-typo", None, _CANDIDATE + '"granule.diamter" = 3e-3\n', "granule.diamter", command="advise")
study_case("advise-candidate-refused", None, _CANDIDATE + '"granule.shape" = "ellipsoid"\n', "granule.shape",
           command="advise")
study_case("advise-candidate-value", None, _CANDIDATE + '"granule.diameter" = -3e-3\n', "granule.diameter",
           command="advise")
study_case("advise-candidate-key", None, '\n[[advise.candidate]]\nnme = "small"\n', "nme", command="advise")
study_case("advise-candidate-name", None, '\n[[advise.candidate]]\nname = "a/b"\n', "a/b", command="advise")
study_case("advise-candidate-twice", None, '\n[[advise.candidate]]\nname = "a"\n[[advise.candidate]]\nname = "a"\n',
           "'a'", command="advise")
study_case("advise-step", None, "\n[advise]\nstep = 5\n", "advise.step", command="advise")
study_case("advise-section-key", None, "\n[advise]\nstepp = 0.1\n", "stepp", command="advise")
simple("advise-no-study", ["advise", "{d}/nowhere"], "nowhere")
study_case("config-reader-typo", "[factorial]\n", '[target.reader]\ndelimter = ";"\n[factorial]\n', ["delimter"])
study_case("config-weights", "[inverse]\n", "[inverse]\nweights = [0, 0]\n", "inverse.weights")
study_case("config-features-unknown", "crushing_load_N = 58.668\n",
           'crushing_load_N = 58.668\nfeatures = ["crushing_load"]\n',
           ["target.features", "crushing_load", "secant_stiffness_50_N_per_m"])
study_case("config-features-without-curves", "crushing_load_N = 58.668\n",
           'crushing_load_N = 58.668\nfeatures = ["crushing_load_N", "secant_stiffness_50_N_per_m"]\n',
           ["[target] features", "secant_stiffness_50_N_per_m", "curves"])
study_case("config-executor", 'name = "local"', 'name = "ssh://x"', "ssh://x")
study_case("config-runs-not-multiple", "[surrogate]", "[screening]\nruns = 13\n[surrogate]", "screening.runs")
study_case("config-empty-limits-still-checks-the-rest", "[factorial]\n", "[ascent.limits]\n[factorial]\nlevles = 3\n",
           "levles")
study_case("run-until-typo", None, "", "screenin", extra=("--until", "screenin"))
study_case("run-workers-0", None, "", "--workers", extra=("--workers", "0"))
study_case("run-executor-bad", None, "", "ftp://x", extra=("--executor", "ftp://x"))
study_case("status-bad-config", "[factorial]\n", "[factorial]\nlevles = 3\n", "levles", command="status")
study_case("export-out-is-a-file", None, "", "study.toml", command="export",
           extra=("--out", "{toml}"))


@case("run-missing-study", "nope")
def _(d):
    return ["run", str(d / "nope" / "study.toml")]


@case("run-binary-study", "study.toml")
def _(d):
    return ["run", write(d / "x" / "study.toml", b"\xff\xfe\x00\x01" * 100, "wb")]


def _victim_untouched(d):
    assert (d / "victim.txt").read_text() == "precious\n"


@case("run-lock-symlink", "store.lock", study="analytic", check=_victim_untouched)
def _(d):
    write(d / "victim.txt", "precious\n")
    lock = d / "study" / "store.lock"
    lock.unlink(missing_ok=True)
    lock.symlink_to(d / "victim.txt")
    return ["run", str(d / "study" / "study.toml"), "--no-progress"]


@case("run-curves-symlink", "curves", study="analytic")
def _(d):
    (d / "elsewhere").mkdir()
    shutil.rmtree(d / "study" / "curves", ignore_errors=True)
    (d / "study" / "curves").symlink_to(d / "elsewhere")
    return ["run", str(d / "study" / "study.toml"), "--no-progress"]


@case("status-missing", "nope")
def _(d):
    return ["status", str(d / "nope")]


simple("warmup-unknown-option", ["warmup", "--jsn"], "--jsn")


@case("report-missing", "nope")
def _(d):
    return ["report", str(d / "nope")]


@case("init-onto-a-file", "study.toml", study="analytic")
def _(d):
    return ["init", str(d / "study")]


simple("init-empty-folder-name", ["init", ""], "DIR is ''")  # an unset shell variable: not the working folder


# ============================================================================ external engine ==


def _ext(d, body, units="mm,N"):
    table = write(d / "r.csv", f"run_id,crushing_displacement,crushing_load\nunit,{units}\n{body}")
    return ["import-results", str(d / "study"), table]


case("import-unknown-run", "screening-099", study="external")(lambda d: _ext(d, "screening-001,0.4,50\nscreening-099,0.4,50\n"))
case("import-nan", "screening-002", study="external")(lambda d: _ext(d, "screening-001,0.4,50\nscreening-002,nan,50\n"))
case("import-text", "fifty", study="external")(lambda d: _ext(d, "screening-001,0.4,fifty\n"))
case("import-duplicate", "screening-001", study="external")(lambda d: _ext(d, "screening-001,0.4,50\nscreening-001,0.4,50\n"))
case("import-bad-unit", "inches", study="external")(lambda d: _ext(d, "screening-001,0.4,50\n", "inches,N"))
case("import-missing-file", "nope.csv", study="external")(lambda d: ["import-results", str(d / "study"), str(d / "nope.csv")])
case("import-binary-file", "r.csv", study="external")(
    lambda d: ["import-results", str(d / "study"), write(d / "r.csv", bytes(range(256)) * 20, "wb")])
case("export-design-bad-stage", "screenin", study="external")(
    lambda d: ["export-design", str(d / "study"), "--stage", "screenin"])


# ============================================================================ round 3 ==========
# Issue 18 (96 cases): unbounded recursion, special files, extreme values, allocations sized by data, quiet
# loss of the store, warnings, doubtful acceptances, speed of refusal.

def _deep_brackets(n):
    return "\n[model]\nx = " + "[" * n + "]" * n + "\n"


def _deep_inline(n):
    return "\n[model]\nx = " + "{a = " * n + "1" + "}" * n + "\n"


def _deep_header(n):
    return "\n[model." + ".".join(["a"] * n) + "]\nb = 1\n"


def _deep_dotted(n):
    return "\n[model]\n" + ".".join(["a"] * n) + " = 1\n"


# --- 1. unbounded recursion: refused by depth (the brackets counted before tomllib parses)
for n in (33, 3000, 100000):
    study_case(f"config-deep-brackets-{n}", None, _deep_brackets(n), ["study.toml", "nested"])
for n in (3000, 50000):
    study_case(f"config-deep-inline-table-{n}", None, _deep_inline(n), ["study.toml", "nested"])
study_case("config-deep-header", None, _deep_header(5000), ["study.toml", "nested"])
study_case("config-deep-dotted-key", None, _deep_dotted(100000), ["study.toml", "nested"])
study_case("config-deep-factors-header", None, "\n[factors." + ".".join(["b"] * 3000) + "]\nlow = 1\nhigh = 2\n",
           ["study.toml", "nested"])
study_case("status-deep-config", None, _deep_brackets(3000), ["study.toml", "nested"], command="status")
study_case("config-deep-ascent-range", None, "\n[ascent.factorial_range]\n" + "x." * 40 + "y = [1, 2]\n",
           ["study.toml", "nested"])
for name, text in [("brackets", _deep_brackets(5000)), ("inline", _deep_inline(5000)),
                   ("header", _deep_header(5000)), ("dotted", _deep_dotted(100000))]:
    case(f"simulate-deep-{name}", ["m.toml", "nested"])(lambda d, t=text: ["simulate", write(d / "m.toml", t)])
case("invert-deep-object", "model.json")(lambda d: _invert(d, text='{"a": ' * 100000 + "1" + "}" * 100000))


# --- 2. special files: only regular files are read (a FIFO never hangs, /dev/zero never fills memory)
def _fifo(path: Path) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    os.mkfifo(path)
    return str(path)


def _sparse(path: Path, size: int) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:  # claimed, never written
        fh.truncate(size)
    return str(path)


case("run-fifo-study", ["study.toml", "named pipe"])(lambda d: ["run", _fifo(d / "x" / "study.toml"), "--no-progress"])
case("status-fifo-study", ["study.toml", "named pipe"])(lambda d: ["status", _fifo(d / "x" / "study.toml")])
simple("run-dev-zero", ["run", "/dev/zero", "--no-progress"], "/dev/zero")
simple("status-dev-zero", ["status", "/dev/zero"], "/dev/zero")
simple("simulate-dev-zero", ["simulate", "/dev/zero"], "/dev/zero")
case("simulate-fifo-config", ["m.toml", "named pipe"])(lambda d: ["simulate", _fifo(d / "m.toml")])
simple("simulate-packing-dev-zero", ["simulate", "--set", "packing.file=/dev/zero"], "/dev/zero")
simple("simulate-packing-folder", ["simulate", "--set", "packing.file={d}"], "folder")
case("simulate-packing-fifo", ["p.csv", "named pipe"])(
    lambda d: ["simulate", "--set", f"packing.file={_fifo(d / 'p.csv')}"])
simple("target-dev-zero", ["target", "/dev/zero"], "/dev/zero")
simple("target-folder", ["target", "{d}"], "folder")
case("target-fifo", ["c.csv", "named pipe"])(lambda d: ["target", _fifo(d / "c.csv")])
simple("anova-dev-zero", ["anova", "/dev/zero", "--factors", "X1", "--responses", "Y1"], "/dev/zero")
case("anova-fifo", ["r.csv", "named pipe"])(lambda d: ["anova", _fifo(d / "r.csv"), "--factors", "X1", "--responses", "Y1"])
simple("train-dev-zero", ["train", "/dev/zero", "--factors", "a", "--responses", "y"], "/dev/zero")
case("invert-fifo", ["model.json", "named pipe"])(lambda d: ["invert", _fifo(d / "model.json"), "--target", "y1=1"])
case("import-dev-zero", "/dev/zero", study="external")(lambda d: ["import-results", str(d / "study"), "/dev/zero"])
case("import-fifo", ["r.csv", "named pipe"], study="external")(
    lambda d: ["import-results", str(d / "study"), _fifo(d / "r.csv")])
case("import-folder", "folder", study="external")(lambda d: ["import-results", str(d / "study"), str(d)])


def _curves_study(d, make_entry):
    """The analytic study with its targets read from ``[target] curves`` matching what ``make_entry`` makes."""
    make_entry(d / "study")
    return _edit_study(d, "crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668\n",
                       'curves = ["tester*"]\n')


case("run-curves-glob-matches-folder", ["tester", "folder"], study="analytic")(
    lambda d: ["run", _curves_study(d, lambda s: (s / "tester-1").mkdir()), "--no-progress"])
case("run-curves-glob-matches-fifo", ["tester", "named pipe"], study="analytic")(
    lambda d: ["run", _curves_study(d, lambda s: _fifo(s / "tester-1.csv")), "--no-progress"])
case("run-curves-huge-sparse", ["tester", "MiB"], study="analytic")(
    lambda d: ["run", _curves_study(d, lambda s: _sparse(s / "tester-1.csv", 100 * 1024**2)), "--no-progress"])

# --- test series ([[target.series]], docs/series.md): each bad series is one line, nothing stored lost
SERIES = ('[[target.series]]\nname = "big"\ncurves = ["big/*.csv"]\n'
          '[[target.series]]\nname = "small"\ncurves = ["small/*.csv"]\n[target.series.model]\n'
          '"granule.diameter" = 3.0e-3\n')


def _series_study(d, old="", new="", method="sequential", engine="analytic"):
    """The analytic study as a study with two test series (one curve file each), ``old`` -> ``new``
    in its series tables."""
    for name in ("big", "small"):
        write(d / "study" / name / "t1.csv", CURVE)
    series = SERIES.replace(old, new) if old else SERIES + new
    _edit_study(d, 'name = "analytic"', f'name = "{engine}"')
    _edit_study(d, None, f'\n[calibration]\nmethod = "{method}"\n')
    return _edit_study(d, "crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668\n", series)


for _id, _old, _new, _names, _kw in (
        ("series-without-curves", 'curves = ["small/*.csv"]\n', "", ["small", "curves"], {}),
        ("series-glob-matches-nothing", "small/*.csv", "nope/*.csv", ["small", "nope/*.csv"], {}),
        ("series-duplicate-name", 'name = "small"', 'name = "big"', ["'big'", "two series"], {}),
        ("series-unknown-override-key", '"granule.diameter"', '"granule.diamter"', ["small", "granule.diamter"], {}),
        ("series-unknown-key", 'name = "small"', 'name = "small"\ncolour = "red"', ["small", "colour"], {}),
        ("series-single-table", "[[target.series]]\nname = \"big\"\ncurves = [\"big/*.csv\"]\n[[target.series]]",
         "[target.series]", ["target.series", "array"], {}),
        ("series-granule-over-budget", "3.0e-3", "30e-3", ["small", "granule.diameter"], {"engine": "builtin"})):
    case(f"run-{_id}", _names, study="analytic")(
        lambda d, o=_old, n=_new, kw=_kw: ["run", _series_study(d, o, n, **kw), "--no-progress"])


# --- 8. speed of refusal: size first (a 50 MB config is refused before it is parsed)
case("run-config-50MB", ["study.toml", "MiB"])(
    lambda d: ["run", write(d / "x" / "study.toml", "# padding\n" * 5_000_000), "--no-progress"])
case("run-config-sparse-1GB", ["study.toml", "MiB"])(
    lambda d: ["run", _sparse(d / "x" / "study.toml", 1024**3), "--no-progress"])
case("simulate-config-50MB", ["m.toml", "MiB"])(lambda d: ["simulate", write(d / "m.toml", "# pad\n" * 9_000_000)])
case("target-huge-sparse", ["c.csv", "MiB"])(lambda d: ["target", _sparse(d / "c.csv", 100 * 1024**2)])
case("anova-huge-sparse", ["r.csv", "MiB"])(
    lambda d: ["anova", _sparse(d / "r.csv", 100 * 1024**2), "--factors", "X1", "--responses", "Y1"])
case("simulate-packing-huge-sparse", ["p.csv", "MiB"])(
    lambda d: ["simulate", "--set", f"packing.file={_sparse(d / 'p.csv', 100 * 1024**2)}"])
case("import-huge-sparse", ["r.csv", "MiB"], study="external")(
    lambda d: ["import-results", str(d / "study"), _sparse(d / "r.csv", 100 * 1024**2)])

# --- 3. silently wrong numbers from extreme values: refused at the edge, the limit named
case("import-load-1e308", ["screening-001", "crushing load"], study="external")(
    lambda d: _ext(d, "screening-001,0.4,1e308\n"))
case("import-displacement-1e308-mm", ["screening-001", "crushing displacement"], study="external")(
    lambda d: _ext(d, "screening-001,1e308,50\n"))
case("import-unit-m-on-mm-values", ["screening-001", "granule.diameter"], study="external")(
    lambda d: _ext(d, "screening-001,0.4,50\n", "m,N"))
case("import-load-1e5-kN", ["screening-001", "crushing load"], study="external")(
    lambda d: _ext(d, "screening-001,0.4,100000\n", "mm,kN"))
study_case("config-target-displacement-0.4-m", "crushing_displacement_m = 0.45e-3", "crushing_displacement_m = 0.4",
           ["study.toml", "granule.diameter"])
study_case("config-target-load-1e308", "crushing_load_N = 58.668", "crushing_load_N = 1e308",
           ["study.toml", "crushing load"])
study_case("config-target-load-inf", "crushing_load_N = 58.668", "crushing_load_N = inf", "crushing_load_N")
study_case("config-weights-inf", "[inverse]\n", "[inverse]\nweights = [inf, 1]\n", "inverse.weights")
study_case("config-weights-1e309", "[inverse]\n", "[inverse]\nweights = [1e309, 1e308]\n", "inverse.weights")
case("invert-target-1e308", ["y1", "training range"])(lambda d: _invert(d, targets=("y1=1e308", "y2=2.2")))
case("invert-target-minus-1e308", ["y1", "training range"])(lambda d: _invert(d, targets=("y1=-1e308", "y2=2.2")))
case("invert-target-far", ["y1", "training range"])(lambda d: _invert(d, targets=("y1=1e4", "y2=2.2")))
case("invert-target-inf", "y1")(lambda d: _invert(d, targets=("y1=inf", "y2=2.2")))
case("invert-weights-inf", "weights")(lambda d: _invert(d, extra=("--weights", "inf,1")))
case("anova-cell-1e308", ["results.csv", "1e308"])(lambda d: _anova(d, RESULTS.replace(",50\n", ",1e308\n", 1)))
case("anova-cell-1e200", ["results.csv", "1e200"])(lambda d: _anova(d, RESULTS.replace(",50\n", ",1e200\n", 1)))
case("ascent-cell-1e200", ["results.csv", "1e200"])(
    lambda d: ["ascent", _anova(d, RESULTS.replace(",50\n", ",1e200\n", 1))[1], "--factors", "X1,X2,X3",
               "--responses", "Y1,Y2", "--target", "Y1=0.45", "--target", "Y2=58"])
case("train-response-1e308", ["data.csv", "1e308"])(lambda d: _train(d, TRAIN.replace("\n0,0,0.0\n", "\n0,0,1e308\n")))
case("train-factor-1e308", ["data.csv", "1e308"])(lambda d: _train(d, TRAIN.replace("\n0,0,0.0\n", "\n1e308,0,1\n")))
simple("design-factor-1e309", ["design", "pb", "--factor", "X1=0:1e309", "--factor", "X2=0:1"], "X1")

# --- 4. allocations sized by data: sized before allocating, the limit named
case("invert-intervals-60000-rows", "BONDCAL_MAX_GP_RUNS")(
    lambda d: _invert(d, _mutate("rsm", lambda m: _runs(m, 60000)),
                      extra=("--intervals",)))
SEQ = '[calibration]\nmethod = "sequential"\n[sequential]\n'
study_case("config-sequential-100000", "[inverse]\n", SEQ + "max_runs = 100000\nbatch_size = 100000\n[inverse]\n",
           ["sequential.max_runs", "BONDCAL_MAX_GP_RUNS"])
study_case("config-sequential-batch-huge", "[inverse]\n", SEQ + "max_runs = 25\nbatch_size = 100000\n[inverse]\n",
           ["sequential.batch_size", "BONDCAL_MAX_BATCH"])
study_case("config-sequential-n-init-huge", "[inverse]\n", SEQ + "max_runs = 10000000\nn_init = 10000000\n[inverse]\n",
           ["sequential", "BONDCAL_MAX_GP_RUNS"])
study_case("config-workers-1e8", 'name = "local"', 'name = "local"\nworkers = 100000000', "executor.workers")
study_case("config-workers-float-1e8", 'name = "local"', 'name = "local"\nworkers = 1e8', "executor.workers")
study_case("config-chunk-size-huge", "chunk_size = 4", "chunk_size = 1000000000", "executor.chunk_size")
study_case("run-workers-1e8", None, "", "--workers", extra=("--workers", "100000000"))
case("invert-repeats-1e12", "--repeats")(lambda d: _invert(d, extra=("--intervals", "--repeats", "1000000000000")))
case("invert-repeats-float", "--repeats")(lambda d: _invert(d, extra=("--intervals", "--repeats", "1e12")))

# --- 5. quiet loss: stage results whose store is gone are one line, never the old answer
def _lose_store(d, how):
    study = d / "study"
    for p in study.glob("store.sqlite*"):
        p.unlink()
    if how == "empty":
        (study / "store.sqlite").write_bytes(b"")
    elif how == "other":
        from bondcal.study.store import Store

        Store.open(study).close()
    return ["run", str(study / "study.toml"), "--no-progress"]


case("run-store-deleted", ["store.sqlite", "gone"], study="analytic")(lambda d: _lose_store(d, "deleted"))
case("run-store-empty", ["store.sqlite", "gone"], study="analytic")(lambda d: _lose_store(d, "empty"))
case("run-store-replaced", ["store.sqlite", "gone"], study="analytic")(lambda d: _lose_store(d, "other"))
case("report-store-deleted", ["store.sqlite", "gone"], study="analytic")(
    lambda d: ["report", _lose_store(d, "deleted")[1].removesuffix("/study.toml")])
case("report-store-replaced", ["store.sqlite", "gone"], study="analytic")(
    lambda d: ["report", _lose_store(d, "other")[1].removesuffix("/study.toml")])

# --- 6. warnings: a GP model.json with absurd kernel hyper-parameters is one line, no scikit-learn warning
case("invert-gp-theta-huge", ["model.json", "kernel_theta"])(
    lambda d: _invert(d, _mutate("gp", lambda m: m["state"]["kernel_theta"][0].__setitem__(0, 1e300))))
case("invert-gp-theta-tiny", ["model.json", "kernel_theta"])(
    lambda d: _invert(d, _mutate("gp", lambda m: m["state"]["kernel_theta"][1].__setitem__(1, -1e300))))

# --- 7. doubtful acceptances, decided (docs/limits.md "Decided cases")
study_case("config-model-int-as-text", "[target]\n", '[model]\n"packing.ensemble" = "3"\n[target]\n',
           "packing.ensemble")
study_case("config-levels-as-text", "levels = 3", 'levels = "3"', "factorial.levels")
study_case("config-seed-as-text", "seed = 3", 'seed = "3"', "study.seed")
study_case("config-factor-low-as-text", "low = 6.4e9", 'low = "6.4e9"', "bond.normal_stiffness_per_area")
study_case("config-force-scale-1e308", "[target]\n", '[model]\n"granule.force_scale" = 1e308\n[target]\n',
           "granule.force_scale")
simple("simulate-force-scale-1e308", ["simulate", "--set", "granule.force_scale=1e308"], "granule.force_scale")
study_case("config-two-spellings", "[target]\n",
           '[model]\n"bond.lifecycle" = "contact"\nbond.lifecycle = "formation"\n[target]\n', "bond.lifecycle")
study_case("config-two-spellings-tables", "[target]\n",
           '[model]\n"bond.radius" = 2e-4\n[model.bond]\nradius = 1e-4\n[target]\n', "bond.radius")
study_case("config-two-spellings-base", '"bond.radius" = 0.18e-3', '"bond.radius" = 0.18e-3\nbond.radius = 0.2e-3',
           "bond.radius")
case("simulate-two-spellings", "bond.lifecycle")(
    lambda d: ["simulate", write(d / "m.toml", '[model]\n"bond.lifecycle" = "contact"\nbond.lifecycle = "formation"\n')])
case("simulate-int-as-text", "packing.ensemble")(
    lambda d: ["simulate", write(d / "m.toml", '[model]\n"packing.ensemble" = "3"\n')])
case("invert-target-sd-0", "--target-sd")(lambda d: _invert(d, extra=("--intervals", "--target-sd", "y1=0")))
case("invert-target-sd-negative", "--target-sd")(lambda d: _invert(d, extra=("--intervals", "--target-sd", "y1=-1")))


# ============================================================================ machinery ========
def _store_digest(study: Path) -> str:
    """Hash of every stored run (rows of runs and plan, and the curve files)."""
    h = hashlib.sha256()
    db = study / "store.sqlite"
    if db.is_file() and not db.is_symlink() and db.stat().st_size == 0:
        h.update(b"an empty store.sqlite")
    elif db.is_file() and not db.is_symlink():
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            for table in ("runs", "plan"):
                for row in con.execute(f"SELECT * FROM {table} ORDER BY rowid"):
                    h.update(repr(row).encode())
        finally:
            con.close()
    curves = study / "curves"
    if curves.is_dir() and not curves.is_symlink():
        for p in sorted(curves.iterdir()):
            h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    """The two studies the cases copy: analytic (screening stored) and external (screening pending)."""
    from bondcal.cli import main

    from study_helpers import write_study

    root = tmp_path_factory.mktemp("corpus-studies")
    toml = write_study(root / "analytic")
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0
    ext = root / "external"
    assert main(["init", str(ext), "--profile", "quick"]) == 0
    t = ext / "study.toml"
    t.write_text(t.read_text().replace('name = "builtin"', 'name = "external"'))
    assert main(["run", str(t), "--no-progress"]) == 3
    return {"analytic": root / "analytic", "external": ext}


def _run_case(c: Case, root: Path, studies: dict, server: _Server | None) -> dict:
    """Run one case: forked from ``server``, or as a fresh ``python -m bondcal`` where it is None."""
    d = root / (c.id.replace("/", "_") + ("" if server else "@fresh"))
    d.mkdir(parents=True)
    if c.study:
        shutil.copytree(studies[c.study], d / "study", symlinks=True)
    t0 = time.perf_counter()
    args = [a.replace("{toml}", str(d / "study" / "study.toml")) for a in c.make(d)]
    before = _store_digest(d / "study") if c.study else None
    if server is None:
        rc, err, child_s, cpu_s = _child([sys.executable, "-m", "bondcal", *args], d, _env())
    else:
        rc, err, child_s, cpu_s = server.run(args, d)
    after = _store_digest(d / "study") if c.study else None
    return {"rc": rc, "err": err, "args": args, "unchanged": before == after, "dir": d,
            "wall_s": time.perf_counter() - t0, "child_s": child_s, "cpu_s": cpu_s}


def _env() -> dict:
    return {k: v for k, v in os.environ.items() if not k.startswith("BONDCAL_")}


def _child(argv: list[str], cwd: Path, env: dict) -> tuple[int | str, str, float, float]:
    """Run ``argv`` under the limits: (exit status or "timeout", stderr, wall s, CPU s of that child alone)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(argv, stdout=out, stderr=err, cwd=cwd, env=env, preexec_fn=_limits)
        killed = threading.Event()

        def kill():
            killed.set()
            p.kill()

        timer = threading.Timer(WALL_S, kill)
        timer.start()
        try:
            _, status, usage = os.wait4(p.pid, 0)  # its own resource usage, whatever runs beside it
        finally:
            timer.cancel()
        p.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        err.seek(0)
        text = err.read().decode(errors="replace")
    rc = "timeout" if killed.is_set() else p.returncode
    return rc, text, wall, usage.ru_utime + usage.ru_stime


# The fork server: started as `python -c SERVER` with the children's environment. It reads one job
# (a JSON line) at a time on stdin and answers one JSON line once that job's child has ended, so its
# stdin buffer is empty whenever it forks.
SERVER = r"""
import json, os, resource, runpy, signal, sys, time, traceback

import bondcal.cli

bondcal.cli.build_parser()  # what every `python -m bondcal` imports before it parses its arguments
for name in sys.argv[1:]:  # PRELOAD: libraries many commands import later (none reads the working folder)
    __import__(name)
import gc

gc.freeze()  # the inherited objects out of the children's collections, which touched (and so copied) every page
startup = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"startup_cpu_s": startup.ru_utime + startup.ru_stime}), flush=True)


def child(job):
    code = 1
    try:
        os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
        os.dup2(os.open(job["out"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC), 1)
        os.dup2(os.open(job["err"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC), 2)
        os.chdir(job["cwd"])
        sys.path[0] = job["cwd"]  # as `python -m` puts the working folder first
        resource.setrlimit(resource.RLIMIT_AS, (job["as"], job["as"]))
        resource.setrlimit(resource.RLIMIT_CPU, (job["cpu_s"], job["cpu_s"]))
        signal.alarm(job["wall_s"])  # SIGALRM's default action ends the child: the wall-clock timeout
        sys.argv = ["-m", *job["args"]]
        try:
            runpy.run_module(job["module"], run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as exc:
            if exc.code is None:
                code = 0
            elif isinstance(exc.code, int):
                code = exc.code & 0xFF
            else:
                print(exc.code, file=sys.stderr)
                code = 1
        except BaseException:
            traceback.print_exc()
            code = 1
        import atexit, threading

        threading._shutdown()  # as the interpreter's exit: wait for threads, then the atexit functions
        atexit._run_exitfuncs()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:
                pass
    finally:
        os._exit(code)


for line in iter(sys.stdin.readline, ""):
    job = json.loads(line)
    t0 = time.perf_counter()
    pid = os.fork()
    if pid == 0:
        child(job)
    _, status, usage = os.wait4(pid, 0)
    print(json.dumps({"status": status, "wall_s": time.perf_counter() - t0,
                      "cpu_s": usage.ru_utime + usage.ru_stime}), flush=True)
"""


# Third-party libraries that most cases import after parsing (the study, surrogate and inference
# modules): imported once by the server instead of once per case. Each case is still charged the
# server's whole start-up CPU time, these imports included (more than a fresh process pays where it
# would not import them), its RLIMIT_AS counts them, and a warning they print fails the corpus (the
# server's stderr must stay empty). bondcal's own modules, numba and matplotlib (which read
# configuration from the working folder) are not preloaded.
PRELOAD = ("pandas", "scipy.optimize", "scipy.stats", "sklearn.gaussian_process")


class _Server:
    """One fork server; ``run`` is one child at a time (``WORKERS`` servers, each case takes a free one)."""

    def __init__(self, cwd: Path):
        self.proc = subprocess.Popen([sys.executable, "-c", SERVER, *PRELOAD], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, cwd=cwd, env=_env(), text=True)
        first = self.proc.stdout.readline()
        if not first:
            raise RuntimeError(f"the fork server did not start: {self.proc.stderr.read()[-2000:]}")
        self.startup_cpu_s = json.loads(first)["startup_cpu_s"]
        self.cwd = cwd

    def run(self, args: list[str], cwd: Path, module: str = "bondcal",
            wall_s: int = WALL_S) -> tuple[int | str, str, float, float]:
        """``python -m module *args`` in ``cwd``, forked: (exit status or "timeout", stderr, wall s, CPU s:
        the child's own plus the server's start-up)."""
        with tempfile.TemporaryDirectory(dir=self.cwd) as io_dir:
            job = {"args": args, "cwd": str(cwd), "out": f"{io_dir}/out", "err": f"{io_dir}/err",
                   "as": ADDRESS_SPACE, "cpu_s": max(1, int(CPU_S - self.startup_cpu_s)), "wall_s": wall_s,
                   "module": module}
            self.proc.stdin.write(json.dumps(job) + "\n")
            self.proc.stdin.flush()
            answer = json.loads(self.proc.stdout.readline())
            text = Path(job["err"]).read_bytes().decode(errors="replace")
        status = answer["status"]
        timed_out = os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGALRM
        rc = "timeout" if timed_out else os.waitstatus_to_exitcode(status)
        return rc, text, answer["wall_s"], answer["cpu_s"] + self.startup_cpu_s

    def close(self) -> str:
        """End the server; its stderr (empty: its start-up warned nothing)."""
        self.proc.stdin.close()
        self.proc.wait(timeout=WALL_S)
        return self.proc.stderr.read()


def _first_of_each_command() -> set[str]:
    """The first case of each command (the id's first word): these also run as fresh processes."""
    firsts: dict[str, str] = {}
    for c in CASES:
        firsts.setdefault(c.id.split("-")[0], c.id)
    return set(firsts.values())


FRESH = _first_of_each_command()


@pytest.fixture(scope="module")
def outcomes(studies, tmp_path_factory):
    """Each case's outcomes: forked from a server, and for the ``FRESH`` cases also a fresh process."""
    root = tmp_path_factory.mktemp("corpus")
    servers: queue.Queue[_Server] = queue.Queue()
    started = [_Server(root) for _ in range(WORKERS)]
    for s in started:
        servers.put(s)

    def forked(c: Case) -> dict:
        server = servers.get()
        try:
            return _run_case(c, root, studies, server)
        finally:
            servers.put(server)

    jobs = [(c, "forked") for c in CASES] + [(c, "fresh") for c in CASES if c.id in FRESH]
    with ThreadPoolExecutor(WORKERS) as pool:
        futures = [(c.id, how, pool.submit(forked, c) if how == "forked" else pool.submit(_run_case, c, root, studies,
                                                                                             None))
                   for c, how in jobs]
        out: dict[str, list[dict]] = {}
        for k, how, f in futures:
            try:
                o = f.result()
            except Exception as exc:  # a case that cannot even be set up fails alone
                o = {"rc": "setup", "err": repr(exc), "args": [], "unchanged": True, "dir": root, "wall_s": 0,
                     "child_s": 0, "cpu_s": 0}
            out.setdefault(k, []).append(o | {"how": how})
    server_err = [s.close() for s in started]
    assert not any(server_err), f"the fork server's start-up wrote on stderr: {server_err}"
    slowest = sorted(((k, o) for k, os_ in out.items() for o in os_), key=lambda kv: -kv[1]["cpu_s"])[:8]
    print("\nslowest corpus cases (CPU s, wall s): " + ", ".join(f"{k} ({v['how']}) {v['cpu_s']:.1f}, {v['child_s']:.1f}"
                                                               for k, v in slowest))
    return out


def test_the_corpus_is_large_and_covers_every_command():
    from bondcal.cli import COMMAND_MODULES

    ids = [c.id for c in CASES]
    assert len(ids) >= 221 and len(set(ids)) == len(ids)  # 161 before issue 18, which asked for 60 more
    prefixes = {i.split("-")[0] for i in ids} | {"config", "run"}
    covered = {m.replace("_", "-").split("-")[0] for m in COMMAND_MODULES} - prefixes
    assert not covered, f"no case for {covered}"


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_clean_line(c, outcomes):
    assert len(outcomes[c.id]) == (2 if c.id in FRESH else 1)
    for o in outcomes[c.id]:
        _check(c, o)


def _check(c: Case, o: dict) -> None:
    err = o["err"]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    how = f"({o['how']})"
    assert o["rc"] == 2, f"{how} {o['args']}: exit {o['rc']}\n{err[-2000:]}"
    assert "Traceback" not in err, err[-2000:]
    warned = [ln for ln in lines if "Warning" in ln]
    assert not warned, f"{how} {len(warned)} warning line(s) on stderr: {err[-2000:]}"
    assert 1 <= len(lines) <= 2, err
    assert o["cpu_s"] <= REFUSAL_S, f"{how} {o['args']}: refused after {o['cpu_s']:.1f} CPU s (limit {REFUSAL_S} s)"
    assert "error" in lines[-1], err
    assert any(n in err for n in c.names), f"stderr names none of {c.names}: {err}"
    if c.study:
        assert o["unchanged"], f"{how} {o['args']}: the stored runs changed"
    if c.check:
        c.check(o["dir"])


def test_a_forked_child_shows_what_a_fresh_process_would(tmp_path):
    """The fork server hides nothing the checks look for: an uncaught exception is a traceback and
    status 1, a warning reaches stderr, ``SystemExit``'s code is the exit status, an allocation past
    ``ADDRESS_SPACE`` fails, a hang ends as "timeout", and each child's CPU time counts the start-up."""
    probes = {
        "raise": ("raise ValueError('boom')\n", 1, "Traceback"),
        "warn": ("import warnings\nwarnings.warn('careful')\nraise SystemExit(2)\n", 2, "UserWarning: careful"),
        "status": ("import sys\nprint('x', file=sys.stderr)\nsys.exit(3)\n", 3, "x"),
        "allocate": (f"bytearray({ADDRESS_SPACE})\n", 1, "MemoryError"),
        "hang": ("import time\ntime.sleep(30)\n", "timeout", ""),
    }
    server = _Server(tmp_path)
    try:
        for name, (code, rc, text) in probes.items():
            (tmp_path / f"probe_{name}.py").write_text(code)
            got_rc, err, wall, cpu = server.run([], tmp_path, module=f"probe_{name}", wall_s=2)
            assert got_rc == rc and text in err, (name, got_rc, err)
            assert cpu >= server.startup_cpu_s > 0
        assert server.run(["--version"], tmp_path)[0] == 0  # bondcal itself, after all that
    finally:
        assert server.close() == ""


@pytest.mark.parametrize("value", [1, 5, 30.0, 100])
def test_a_fraction_written_as_a_percentage_gets_the_hint(value):
    """A (0, 1) key given 1-100 (1 meaning 1 %, 30 meaning 30 %) is refused with what it means."""
    from bondcal.core.errors import ConfigError, check_number

    with pytest.raises(ConfigError, match=r"must be a float in the range \(0, 1\)\. Got .* instead "
                                          r"\(a fraction: 0\.01 is 1 %\)\.$"):
        check_number(value, "calibration.tolerance", "study.toml", lo=0, hi=1)
    with pytest.raises(ConfigError, match=r"instead\.$"):  # no hint for what is no percentage
        check_number(250, "calibration.tolerance", "study.toml", lo=0, hi=1)
