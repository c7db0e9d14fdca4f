"""Last-layer Laplace approximation of a steering regressor, in closed form.

The network's last layer is linear, ``y = w . phi(x) + b``, with ``phi`` the penultimate
features (``fc3``'s output for DAVE-2). With a Gaussian likelihood of noise variance ``s2`` and
an isotropic Gaussian prior of precision ``delta`` on ``theta = (w, b)``, the generalised
Gauss-Newton matrix of the last layer is exact: ``G = J^T J / s2`` with ``J = [phi, 1]`` the
Jacobian of the output in ``theta``. The Laplace posterior around the trained weights
``theta*`` has precision ``P = G + delta I`` and covariance ``P^-1``; the predictive variance of
the network output (the "GLM predictive", linear in ``theta``) is ``J(x) P^-1 J(x)^T``, to which
the likelihood adds the constant ``s2``.

``delta`` and ``s2`` are chosen by the Laplace marginal likelihood (MacKay 1992; Immer et al.
2021, laplace-torch's ``log_marginal_likelihood``)::

    log Z = -N/2 log(2 pi s2) - SSE / (2 s2) + p/2 log delta - delta |theta*|^2 / 2
            - 1/2 log det(G + delta I)

with ``SSE`` the squared residuals of the trained network and ``p`` the number of last-layer
parameters. With the eigenvalues ``l_i`` of ``J^T J`` this is a function of two numbers, maximised
over ``log delta`` and ``log s2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.errors import ConfigError


@dataclass(frozen=True)
class LastLayerLaplace:
    """A fitted last-layer Laplace approximation.

    Attributes:
        covariance: ``(p, p)`` posterior covariance of ``(w, b)`` (bias last).
        prior_precision: ``delta``, by marginal likelihood.
        noise_variance: ``s2``, by marginal likelihood.
        log_marginal_likelihood: ``log Z`` at the fitted ``delta`` and ``s2``.
        n_frames: frames it was fitted on.
    """

    covariance: np.ndarray
    prior_precision: float
    noise_variance: float
    log_marginal_likelihood: float
    n_frames: int


def jacobian(features: np.ndarray) -> np.ndarray:
    """``(N, D)`` features -> ``(N, D + 1)`` Jacobian of ``w . phi + b`` in ``(w, b)``."""
    features = np.asarray(features, dtype=np.float64)
    return np.concatenate([features, np.ones((len(features), 1))], axis=1)


def log_marginal_likelihood(
    eigenvalues: np.ndarray,
    sse: float,
    n: int,
    theta_sq: float,
    prior_precision: float,
    noise_variance: float,
) -> float:
    """``log Z`` of the module docstring from the eigenvalues of ``J^T J``."""
    p = len(eigenvalues)
    return float(
        -0.5 * n * math.log(2 * math.pi * noise_variance)
        - 0.5 * sse / noise_variance
        + 0.5 * p * math.log(prior_precision)
        - 0.5 * prior_precision * theta_sq
        - 0.5 * np.sum(np.log(eigenvalues / noise_variance + prior_precision))
    )


def fit_last_layer_laplace(
    features: np.ndarray, targets: np.ndarray, weight: np.ndarray, bias: float
) -> LastLayerLaplace:
    """Fit the approximation around the trained last layer (``weight`` ``(D,)``, ``bias``) on
    the penultimate ``features`` ``(N, D)`` of frames whose steering is ``targets`` ``(N,)``."""
    from scipy.optimize import minimize

    jac = jacobian(features)
    targets = np.asarray(targets, dtype=np.float64)
    if len(jac) < 2 or len(targets) != len(jac):
        raise ConfigError(
            f"laplace: need at least 2 frames with one target each, got {len(jac)} frames and "
            f"{len(targets)} targets"
        )
    theta = np.append(np.asarray(weight, dtype=np.float64), float(bias))
    if theta.shape != (jac.shape[1],):
        raise ConfigError(f"laplace: {jac.shape[1] - 1} features but a {theta.shape} weight")
    gram = jac.T @ jac
    eigenvalues = np.clip(np.linalg.eigvalsh(gram), 0.0, None)
    sse = float(np.sum((targets - jac @ theta) ** 2))
    theta_sq = float(theta @ theta)
    n = len(jac)

    def negative(log_params: np.ndarray) -> float:
        delta, s2 = np.exp(log_params)
        return -log_marginal_likelihood(eigenvalues, sse, n, theta_sq, delta, s2)

    # start from MacKay's fixed point with every parameter well determined (gamma = p)
    start = np.log([len(theta) / max(theta_sq, 1e-12), max(sse / n, 1e-12)])
    best = minimize(negative, start, method="L-BFGS-B", bounds=[(-30.0, 30.0)] * 2)
    delta, s2 = (float(v) for v in np.exp(best.x))
    covariance = np.linalg.inv(gram / s2 + delta * np.eye(len(theta)))
    return LastLayerLaplace(
        covariance=0.5 * (covariance + covariance.T),
        prior_precision=delta,
        noise_variance=s2,
        log_marginal_likelihood=-float(best.fun),
        n_frames=n,
    )


def functional_variance(features: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """``(B,)`` predictive variance of the network output, ``J(x) Sigma J(x)^T``, per frame."""
    jac = jacobian(features)
    return np.maximum(np.einsum("bi,ij,bj->b", jac, covariance, jac), 0.0)
