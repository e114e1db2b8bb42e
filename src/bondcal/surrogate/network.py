"""The i-j-k feed-forward network of the paper: tansig hidden layer, linear output.

A network is a flat parameter vector ``theta`` (the PSO particle) laid out as::

    theta = [W1 (j x i, row-major), b1 (j), W2 (k x j, row-major), b2 (k)]

so that ``y = W2 tanh(W1 x + b1) + b2``; ``tanh`` is MATLAB's ``tansig``. Inputs and outputs
are in the scaled space of :class:`MinMaxScaling` (MATLAB's ``mapminmax`` to [-1, 1]).

Hand-written (numpy, no deep-learning framework): the paper's method is MATLAB's PSO-BP with
``trainlm``, which needs the Jacobian of every residual with respect to every weight; the net
is tiny (tens of weights) and a batched forward pass over a whole swarm is one ``matmul``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def n_weights(n_inputs: int, n_hidden: int, n_outputs: int) -> int:
    """Number of weights and thresholds of an i-j-k network (the PSO dimension D)."""
    return n_hidden * n_inputs + n_hidden + n_outputs * n_hidden + n_outputs


def unpack(theta: np.ndarray, n_inputs: int, n_hidden: int, n_outputs: int):
    """Split parameter vector(s) into ``(W1, b1, W2, b2)``.

    Parameters
    ----------
    theta : ndarray, shape (..., D)
        One vector or a batch of them (leading axes kept).

    Returns
    -------
    W1 : (..., j, i), b1 : (..., j), W2 : (..., k, j), b2 : (..., k)
    """
    i, j, k = n_inputs, n_hidden, n_outputs
    lead = theta.shape[:-1]
    a = j * i
    b = a + j
    c = b + k * j
    W1 = theta[..., :a].reshape(*lead, j, i)
    b1 = theta[..., a:b]
    W2 = theta[..., b:c].reshape(*lead, k, j)
    b2 = theta[..., c : c + k]
    return W1, b1, W2, b2


def forward(theta: np.ndarray, X: np.ndarray, n_hidden: int, n_outputs: int) -> np.ndarray:
    """Network output for scaled inputs.

    Parameters
    ----------
    theta : ndarray, shape (D,) or (P, D)
        One network, or a swarm of P networks evaluated together.
    X : ndarray, shape (n, i)
        Scaled inputs.

    Returns
    -------
    ndarray, shape (n, k) or (P, n, k)
    """
    W1, b1, W2, b2 = unpack(theta, X.shape[1], n_hidden, n_outputs)
    H = np.tanh(X @ np.swapaxes(W1, -1, -2) + b1[..., None, :])
    return H @ np.swapaxes(W2, -1, -2) + b2[..., None, :]


def jacobian(theta: np.ndarray, X: np.ndarray, n_hidden: int, n_outputs: int):
    """Outputs and their analytic Jacobian with respect to ``theta``.

    Parameters
    ----------
    theta : ndarray, shape (D,)
    X : ndarray, shape (n, i)

    Returns
    -------
    Y : ndarray, shape (n, k)
        Network outputs.
    J : ndarray, shape (n * k, D)
        ``J[s * k + m, d] = dY[s, m] / dtheta[d]`` (sample-major rows, as ``Y.ravel()``).
    """
    n, i = X.shape
    j, k = n_hidden, n_outputs
    W1, b1, W2, b2 = unpack(theta, i, j, k)
    H = np.tanh(X @ W1.T + b1)  # (n, j)
    Y = H @ W2.T + b2
    dH = 1.0 - H * H  # tansig'
    G = W2[None, :, :] * dH[:, None, :]  # (n, k, j): dY[s,m] / d(net_h)
    eye = np.eye(k)
    J = np.concatenate(
        [
            (G[:, :, :, None] * X[:, None, None, :]).reshape(n, k, j * i),  # W1
            G,  # b1
            (eye[None, :, :, None] * H[:, None, None, :]).reshape(n, k, k * j),  # W2
            np.broadcast_to(eye, (n, k, k)),  # b2
        ],
        axis=2,
    )
    return Y, J.reshape(n * k, -1)


def nguyen_widrow(n_inputs: int, n_hidden: int, n_outputs: int, rng: np.random.Generator) -> np.ndarray:
    """Random initial weights as MATLAB's ``initnw`` (the plain BP network's start).

    Hidden layer: Nguyen-Widrow (row directions random, magnitude ``0.7 j^(1/i)``, thresholds
    spread over ``[-beta, beta]``) for inputs in [-1, 1]; output layer uniform in [-1, 1].
    """
    i, j, k = n_inputs, n_hidden, n_outputs
    beta = 0.7 * j ** (1.0 / i)
    W1 = rng.uniform(-1.0, 1.0, (j, i))
    W1 *= beta / np.linalg.norm(W1, axis=1, keepdims=True)
    b1 = beta * np.linspace(-1.0, 1.0, j) * np.sign(W1[:, 0]) if j > 1 else np.zeros(1)
    W2 = rng.uniform(-1.0, 1.0, (k, j))
    b2 = rng.uniform(-1.0, 1.0, k)
    return np.concatenate([W1.ravel(), b1, W2.ravel(), b2])


@dataclass(frozen=True)
class MinMaxScaling:
    """MATLAB's ``mapminmax``: each column mapped linearly from [lo, hi] to [-1, 1].

    Attributes
    ----------
    lo, hi : ndarray, shape (c,)
        Column minimum and maximum of the training data (original units).
    """

    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def fit(cls, A: np.ndarray) -> MinMaxScaling:
        return cls(np.asarray(A.min(axis=0), float), np.asarray(A.max(axis=0), float))

    def forward(self, A: np.ndarray) -> np.ndarray:
        """Original units -> [-1, 1]."""
        return 2.0 * (A - self.lo) / (self.hi - self.lo) - 1.0

    def inverse(self, S: np.ndarray) -> np.ndarray:
        """[-1, 1] -> original units."""
        return (S + 1.0) * 0.5 * (self.hi - self.lo) + self.lo

    def to_dict(self) -> dict:
        return {"min": self.lo.tolist(), "max": self.hi.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> MinMaxScaling:
        return cls(np.asarray(d["min"], float), np.asarray(d["max"], float))
