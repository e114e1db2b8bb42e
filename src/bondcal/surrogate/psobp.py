"""PSO-BP: a back-propagation network whose initial weights come from a particle swarm.

The paper's method as MATLAB users run it (``feedforwardnet`` + a PSO script + ``trainlm``):

1. inputs and outputs scaled to [-1, 1] (``mapminmax``, fitted on all runs);
2. random split 70/15/15 (``dividerand``: 180/38/38 of 256), seeded;
3. a particle is the flattened weights and thresholds; PSO (c1 = c2 = 2, inertia 0.9 -> 0.4,
   position and velocity limits) minimises the training MSE;
4. the best particle initialises the net; Levenberg-Marquardt with ``trainlm``'s schedule (mu
   0.001, x0.1 after a successful step, x10 after a failed one, stop at mu > 1e10, 1000 epochs,
   gradient < 1e-7) or gradient descent with a learning rate (``traingd``, the paper's 0.3)
   trains it, stopping early after 6 consecutive validation failures and keeping the weights of
   the best validation epoch.

Hand-written because this exact procedure is the paper's own method and no maintained Python
library implements PSO initialisation followed by ``trainlm``-scheduled Levenberg-Marquardt with
``dividerand``/early stopping; scikit-learn's MLPRegressor has neither LM nor a swarm start.
``use_pso=False`` gives the plain BP network (Nguyen-Widrow start, MATLAB's ``initnw``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bondcal.core.errors import ConfigError, InputFileError, check_number

from . import network, pso
from .base import SurrogateBase
from .data import min_samples_for_split, split_sizes

#: MATLAB trainlm defaults.
LM_MU, LM_MU_DEC, LM_MU_INC, LM_MU_MAX, LM_MIN_GRAD = 1e-3, 0.1, 10.0, 1e10, 1e-7


@dataclass
class TrainRecord:
    """One training run (MATLAB's ``tr``): performance per epoch and why it stopped."""

    perf: list[float] = field(default_factory=list)  # training MSE (scaled units)
    vperf: list[float] = field(default_factory=list)  # validation MSE
    tperf: list[float] = field(default_factory=list)  # test MSE
    mu: list[float] = field(default_factory=list)
    best_epoch: int = 0
    stop: str = ""

    def to_dict(self) -> dict:
        return {
            "perf": self.perf,
            "vperf": self.vperf,
            "tperf": self.tperf,
            "mu": self.mu,
            "best_epoch": self.best_epoch,
            "stop": self.stop,
        }


def _mse(theta, X, T, j, k) -> float:
    if len(X) == 0:
        return math.nan
    return float(np.mean((network.forward(theta, X, j, k) - T) ** 2))


def train_network(
    theta0: np.ndarray,
    data: dict[str, tuple[np.ndarray, np.ndarray]],
    n_hidden: int,
    *,
    trainer: str = "lm",
    learning_rate: float = 0.3,
    max_epochs: int = 1000,
    max_fail: int = 6,
) -> tuple[np.ndarray, TrainRecord]:
    """Train a network from ``theta0`` by LM (``trainlm``) or gradient descent (``traingd``).

    Parameters
    ----------
    theta0 : ndarray, shape (D,)
        Initial weights and thresholds.
    data : dict
        ``{"train": (X, T), "validation": (X, T), "test": (X, T)}`` in scaled units; an empty
        validation set disables early stopping.
    n_hidden : int
    trainer : {"lm", "gd"}
    learning_rate : float
        Gradient-descent step (``traingd``'s ``lr``); unused by LM.
    max_epochs, max_fail : int
        Epoch limit and consecutive validation failures before stopping.

    Returns
    -------
    theta : ndarray
        Weights of the best validation epoch (of the last epoch without validation data).
    record : TrainRecord
    """
    Xtr, Ttr = data["train"]
    Xva, Tva = data["validation"]
    Xte, Tte = data["test"]
    k = Ttr.shape[1]
    N = Ttr.size
    D = theta0.size
    has_val = len(Xva) > 0
    rec = TrainRecord()
    theta = theta0.copy()
    Y, J = network.jacobian(theta, Xtr, n_hidden, k)
    e = (Y - Ttr).ravel()
    perf = float(e @ e / N)
    mu = LM_MU

    def log() -> float:
        v = _mse(theta, Xva, Tva, n_hidden, k)
        rec.perf.append(perf)
        rec.vperf.append(v)
        rec.tperf.append(_mse(theta, Xte, Tte, n_hidden, k))
        rec.mu.append(mu)
        return v

    best_v = log()
    best_theta = theta.copy()
    fails = 0
    eye = np.eye(D) if trainer == "lm" else None  # D x D: gradient descent needs none
    rec.stop = "max_epochs"
    for epoch in range(1, max_epochs + 1):
        Jte = J.T @ e
        if np.linalg.norm(2.0 * Jte / N) < LM_MIN_GRAD:
            rec.stop = "min_grad"
            break
        if trainer == "lm":
            JtJ = J.T @ J
            while mu <= LM_MU_MAX:
                try:
                    step = np.linalg.solve(JtJ + mu * eye, Jte)
                except np.linalg.LinAlgError:
                    mu *= LM_MU_INC
                    continue
                trial = theta - step
                perf2 = _mse(trial, Xtr, Ttr, n_hidden, k)
                if perf2 < perf:
                    theta, perf = trial, perf2
                    mu = max(mu * LM_MU_DEC, 1e-20)
                    break
                mu *= LM_MU_INC
            if mu > LM_MU_MAX:
                rec.stop = "mu_max"
                break
        else:
            theta = theta - learning_rate * (2.0 * Jte / N)
        with np.errstate(over="ignore", invalid="ignore"):  # a step too long: said below, not warned
            Y, J = network.jacobian(theta, Xtr, n_hidden, k)
            e = (Y - Ttr).ravel()
            perf = float(e @ e / N)
        if not np.isfinite(perf) or not np.all(np.isfinite(theta)):
            rec.stop = "diverged"
            break
        v = log()
        if not has_val:
            best_theta, rec.best_epoch = theta.copy(), epoch
        elif v < best_v:
            best_v, best_theta, rec.best_epoch, fails = v, theta.copy(), epoch, 0
        elif v > best_v:
            fails += 1
            if fails >= max_fail:
                rec.stop = "validation_stop"
                break
        if perf == 0.0:
            rec.stop = "goal"
            break
    return best_theta, rec


def hidden_sizes(n_inputs: int, n_outputs: int) -> list[tuple[int, int]]:
    """Paper eq. 4: ``j = sqrt(i + k) + z``, z = 1..10, rounded; returns ``(z, j)`` pairs."""
    return [(z, int(round(math.sqrt(n_inputs + n_outputs) + z))) for z in range(1, 11)]


#: Largest PSO coefficient (c1, c2, inertia) and learning rate: the paper's are 2, 0.9 and 0.3; a
#: swarm is unstable beyond c1 + c2 = 4 already, and 1e308 overflowed (a RuntimeWarning, NaN weights).
MAX_COEFFICIENT = 100.0
#: Largest PSO position limit of the weights (default 1; the inputs are scaled to [-1, 1]): 1e308
#: overflowed the velocity limit.
MAX_WEIGHT_LIMIT = 1e6


class PSOBPRegressor(SurrogateBase):
    """PSO-initialised back-propagation network (the paper's surrogate).

    Parameters
    ----------
    hidden : int or "auto"
        Hidden neurons j; "auto" tries eq. 4's sizes (crossed with ``learning_rates`` when
        ``trainer="gd"``) and keeps the one with the lowest validation MSE (ties: fewer neurons).
    learning_rate : float
        Gradient-descent step (``trainer="gd"``); the paper's 0.3.
    trainer : {"lm", "gd"}
        Levenberg-Marquardt (MATLAB ``trainlm``, default) or gradient descent (``traingd``).
    pso_particles, pso_iterations : int
        Swarm size and iterations of the weight search.
    c1, c2 : float
        PSO acceleration coefficients.
    inertia : (float, float)
        PSO inertia weight, first and last iteration.
    split : (float, float, float)
        Training, validation, test fractions (random, seeded).
    max_epochs, max_fail : int
        Training epochs and validation failures before early stopping.
    seed : int
        Seed of the split, the swarm and the random start.
    use_pso : bool
        False: plain BP network from a Nguyen-Widrow random start (the "bp" baseline).
    weight_limit : float
        PSO position limit: weights and thresholds searched in ``[-weight_limit, weight_limit]``
        (velocity limit 20 % of that range).
    learning_rates : sequence of float
        Learning rates crossed with the hidden sizes when ``hidden="auto"`` and ``trainer="gd"``.

    Attributes
    ----------
    weights_ : ndarray (D,)
        Flattened weights and thresholds (see :mod:`bondcal.surrogate.network`).
    hidden_ : int
    scaling_ : dict
        ``{"input": MinMaxScaling, "output": MinMaxScaling}``.
    split_ : dict
        Indices of the ``train``, ``validation`` and ``test`` runs.
    metrics_ : dict
        See :func:`bondcal.surrogate.base.regression_metrics`.
    pso_history_ : ndarray or None
        Best training MSE (scaled) after each PSO iteration.
    train_record_ : TrainRecord
    hidden_trials_ : DataFrame or None
        With ``hidden="auto"``: z, hidden, learning_rate, mse_train, mse_validation, mse_test,
        epochs, stop, seconds, chosen.
    """

    kind = "pso-bp"
    #: The parameters that are whole numbers (a TOML ``30.0`` is one: the study config makes it an int).
    INT_PARAMS = ("hidden", "pso_particles", "pso_iterations", "max_epochs", "max_fail", "seed")

    def __init__(
        self,
        *,
        hidden=10,
        learning_rate=0.3,
        trainer="lm",
        pso_particles=30,
        pso_iterations=100,
        c1=2.0,
        c2=2.0,
        inertia=(0.9, 0.4),
        split=(0.7, 0.15, 0.15),
        max_epochs=1000,
        max_fail=6,
        seed=0,
        use_pso=True,
        weight_limit=1.0,
        learning_rates=(0.05, 0.1, 0.3, 0.5),
    ):
        self.hidden = hidden
        self.learning_rate = learning_rate
        self.trainer = trainer
        self.pso_particles = pso_particles
        self.pso_iterations = pso_iterations
        self.c1 = c1
        self.c2 = c2
        self.inertia = inertia
        self.split = split
        self.max_epochs = max_epochs
        self.max_fail = max_fail
        self.seed = seed
        self.use_pso = use_pso
        self.weight_limit = weight_limit
        self.learning_rates = learning_rates

    # ------------------------------------------------------------------------------------------
    def check_params(self) -> None:
        """Raise :class:`~bondcal.core.errors.ConfigError` (one line naming the parameter and its
        value) for a parameter the fit cannot take; called by ``fit`` and by the study config for
        ``[surrogate] options`` (which reach here past the schema's own checks).

        Counts (particles, iterations, epochs, hidden neurons) are bounded by :mod:`bondcal.limits`
        before anything is allocated: ``pso_particles = 1e9`` asked numpy for 276 GiB.
        """
        from bondcal.limits import check_count

        owner = type(self).__name__
        if self.trainer not in ("lm", "gd"):
            raise ConfigError(f"The 'trainer' parameter of {owner} must be 'lm' or 'gd'. Got {self.trainer!r} instead.")
        if self.hidden != "auto":
            check_number(self.hidden, "hidden", owner, lo=1, lo_closed=True, integer=True)
            check_count(self.hidden, "(hidden)", owner, "max_hidden", advice="lower hidden")
        check_number(self.learning_rate, "learning_rate", owner, lo=0, hi=MAX_COEFFICIENT, hi_closed=True)
        for name in ("pso_particles", "pso_iterations", "max_epochs"):
            check_number(getattr(self, name), name, owner, lo=1 if name == "pso_particles" else 0, lo_closed=True,
                         integer=True)
            check_count(getattr(self, name), f"({name})", owner, advice=f"lower {name}")
        check_number(self.max_fail, "max_fail", owner, lo=1, lo_closed=True, integer=True)
        check_number(self.weight_limit, "weight_limit", owner, lo=0, hi=MAX_WEIGHT_LIMIT, hi_closed=True)
        check_number(self.seed, "seed", owner, lo=0, hi=2**32 - 1, lo_closed=True, hi_closed=True, integer=True)
        if not isinstance(self.use_pso, bool):
            raise ConfigError(f"The 'use_pso' parameter of {owner} must be true or false. Got {self.use_pso!r} instead.")
        self._check_swarm(owner)
        s = () if isinstance(self.split, (str, bytes)) or not hasattr(self.split, "__len__") else tuple(self.split)
        if len(s) != 3 or any(not (isinstance(v, (int, float)) and 0 <= v < math.inf) for v in s) or s[0] <= 0:
            raise ConfigError(
                f"The 'split' parameter of {owner} must be three fractions (train > 0, validation, "
                f"test >= 0). Got {self.split!r} instead."
            )

    def _check_swarm(self, owner: str) -> None:
        """The PSO coefficients, the inertia pair and the learning rates: numbers in
        ``[0, MAX_COEFFICIENT]`` (a NaN coefficient trained on without a word)."""
        for name in ("c1", "c2"):
            check_number(getattr(self, name), name, owner, lo=0, lo_closed=True, hi=MAX_COEFFICIENT, hi_closed=True)
        inertia = self.inertia
        if isinstance(inertia, (str, bytes)) or not hasattr(inertia, "__len__") or len(inertia) != 2:
            raise ConfigError(f"The 'inertia' parameter of {owner} must be two numbers (first and last "
                              f"iteration). Got {inertia!r} instead.")
        for i, w in enumerate(inertia):
            check_number(w, f"inertia[{i}]", owner, lo=0, lo_closed=True, hi=MAX_COEFFICIENT, hi_closed=True)
        rates = self.learning_rates
        if isinstance(rates, (str, bytes)) or not hasattr(rates, "__len__") or not len(rates):
            raise ConfigError(f"The 'learning_rates' parameter of {owner} must be a non-empty list of numbers > 0. "
                              f"Got {rates!r} instead.")
        for i, r in enumerate(rates):
            check_number(r, f"learning_rates[{i}]", owner, lo=0, hi=MAX_COEFFICIENT, hi_closed=True)

    def _fit(self, X: np.ndarray, Y: np.ndarray, source: str) -> None:
        self.check_params()
        n, i = X.shape
        k = Y.shape[1]
        need = min_samples_for_split(self.split)
        if n < need:
            raise InputFileError(
                f"{source} has {n} runs; the split {tuple(self.split)} needs at least {need}."
            )
        self._check_size(n, i, k, source)
        sx, sy = network.MinMaxScaling.fit(X), network.MinMaxScaling.fit(Y)
        self.scaling_ = {"input": sx, "output": sy}
        Xs, Ys = sx.forward(X), sy.forward(Y)
        rng = np.random.default_rng(self.seed)
        n_tr, n_val, _ = split_sizes(n, self.split)
        perm = rng.permutation(n)
        self.split_ = {
            "train": np.sort(perm[:n_tr]),
            "validation": np.sort(perm[n_tr : n_tr + n_val]),
            "test": np.sort(perm[n_tr + n_val :]),
        }
        data = {name: (Xs[idx], Ys[idx]) for name, idx in self.split_.items()}

        if self.hidden == "auto":
            lrs = list(self.learning_rates) if self.trainer == "gd" else [None]
            trials, rows = [], []
            seeds = np.random.SeedSequence(self.seed).spawn(len(lrs) * 10)
            t_index = 0
            for z, j in hidden_sizes(i, k):
                for lr in lrs:
                    t0 = time.perf_counter()
                    out = self._train_one(j, lr if lr is not None else self.learning_rate, data,
                                          np.random.default_rng(seeds[t_index]))
                    t_index += 1
                    theta, rec, hist = out
                    b = rec.best_epoch
                    rows.append(
                        {
                            "z": z,
                            "hidden": j,
                            "learning_rate": lr if lr is not None else math.nan,
                            "mse_train": rec.perf[b],
                            "mse_validation": rec.vperf[b],
                            "mse_test": rec.tperf[b],
                            "epochs": len(rec.perf) - 1,
                            "stop": rec.stop,
                            "seconds": time.perf_counter() - t0,
                        }
                    )
                    trials.append((j, out))
            table = pd.DataFrame(rows)
            crit = table["mse_validation"].fillna(table["mse_train"]).to_numpy()
            best = int(np.lexsort((table["hidden"].to_numpy(), crit))[0])
            table["chosen"] = False
            table.loc[best, "chosen"] = True
            self.hidden_trials_ = table
            j, (theta, rec, hist) = trials[best]
            if self.trainer == "gd":
                self.learning_rate_ = float(table.loc[best, "learning_rate"])
        else:
            j = int(self.hidden)
            theta, rec, hist = self._train_one(j, self.learning_rate, data, rng)
            if rec.stop == "diverged" and rec.best_epoch == 0:  # the weights never improved on PSO's
                raise ConfigError(f"Gradient descent diverged with learning rate {self.learning_rate:g} "
                                  f"(the error overflowed in epoch {len(rec.perf)}); lower the learning rate "
                                  f"(the paper's traingd: 0.3).")
            self.hidden_trials_ = None
        self.hidden_ = j
        self.weights_ = theta
        self.train_record_ = rec
        self.pso_history_ = hist

    def _check_size(self, n: int, i: int, k: int, source: str) -> None:
        """The largest network this fit trains, against ``BONDCAL_MAX_MEMORY``, before the swarm or
        the training allocates: Levenberg-Marquardt solves with D x D matrices of the D weights (a
        table of 3000 factor columns asked for 6.7 GiB, a MemoryError traceback after 30 s)."""
        from bondcal.limits import Limits, limits

        h = max(j for _, j in hidden_sizes(i, k)) if self.hidden == "auto" else int(self.hidden)
        D = network.n_weights(i, h, k)
        lm = self.trainer == "lm"
        need = 8.0 * ((3.0 * D * D if lm else 0.0) + 2.0 * n * k * D + float(self.pso_particles) * n * (h + k))
        lim = limits().max_memory
        if not need <= lim:
            raise ConfigError(
                f"{source}: a {i}-{h}-{k} network has {D} weights; training it needs {need / 2**30:.3g} GiB"
                f"{f' (Levenberg-Marquardt solves with {D} x {D} matrices)' if lm else ''}, above the memory limit "
                f"of {lim / 2**30:.3g} GiB ({Limits.variable('max_memory')}); use fewer factors or hidden neurons"
                f"{', or --trainer gd' if lm else ''}.")

    def _train_one(self, j, learning_rate, data, rng):
        Xtr, Ttr = data["train"]
        i, k = Xtr.shape[1], Ttr.shape[1]
        D = network.n_weights(i, j, k)
        if self.use_pso:
            lim = np.full(D, float(self.weight_limit))

            def fitness(P):
                return np.mean((network.forward(P, Xtr, j, k) - Ttr) ** 2, axis=(1, 2))

            res = pso.minimize(
                fitness,
                -lim,
                lim,
                n_particles=self.pso_particles,
                n_iterations=self.pso_iterations,
                c1=self.c1,
                c2=self.c2,
                inertia=tuple(self.inertia),
                seed=rng,
            )
            theta0, hist = res.x, res.history
        else:
            theta0, hist = network.nguyen_widrow(i, j, k, rng), None
        theta, rec = train_network(
            theta0,
            data,
            j,
            trainer=self.trainer,
            learning_rate=learning_rate,
            max_epochs=self.max_epochs,
            max_fail=self.max_fail,
        )
        return theta, rec, hist

    def _predict(self, X: np.ndarray) -> np.ndarray:
        sx, sy = self.scaling_["input"], self.scaling_["output"]
        Ys = network.forward(self.weights_, sx.forward(X), self.hidden_, len(self.response_names_))
        return sy.inverse(Ys)

    # -- serialize -----------------------------------------------------------------------------
    def _state(self) -> dict:
        return {
            "hidden": self.hidden_,
            "weights": self.weights_.tolist(),
            "scaling": {k: v.to_dict() for k, v in self.scaling_.items()},
            "split": {k: v.tolist() for k, v in self.split_.items()},
            "pso_history": None if self.pso_history_ is None else self.pso_history_.tolist(),
            "train_record": self.train_record_.to_dict(),
            "hidden_trials": None if self.hidden_trials_ is None else self.hidden_trials_.to_dict(orient="list"),
        }

    def _load_state(self, s: dict) -> None:
        self.hidden_ = int(s["hidden"])
        self.weights_ = np.asarray(s["weights"], dtype=float)
        self.scaling_ = {k: network.MinMaxScaling.from_dict(v) for k, v in s["scaling"].items()}
        self.split_ = {k: np.asarray(v, dtype=int) for k, v in s["split"].items()}
        h = s.get("pso_history")
        self.pso_history_ = None if h is None else np.asarray(h, dtype=float)
        self.train_record_ = TrainRecord(**s["train_record"])
        t = s.get("hidden_trials")
        self.hidden_trials_ = None if t is None else pd.DataFrame(t)

