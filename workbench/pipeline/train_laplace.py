"""``train laplace``: fit the last-layer Laplace approximation of a driving model on nominal
logs (the camera frames and the recorded steering) and write it with the model's weights
(:mod:`workbench.models.fitted_heads`)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from workbench.pipeline.train import SinglePassFitResult, nominal_features, single_pass_card


def fit_laplace_from_logs(
    logs: Sequence[str | Path],
    out: str | Path,
    *,
    driver: str,
    every: int = 1,
    quiet: bool = True,
) -> SinglePassFitResult:
    """Fit the last-layer Laplace approximation of ``driver`` on the nominal ``logs``' frames
    (targets: their recorded steering) and write it to ``out``."""
    from workbench.models.features import PENULTIMATE
    from workbench.models.fitted_heads import save_fitted_head
    from workbench.models.laplace import fit_last_layer_laplace
    from workbench.scoring.laplace import COVARIANCE

    started = time.perf_counter()
    found = nominal_features(logs, driver, PENULTIMATE, every, "laplace", quiet)
    last = found.driver.fc4
    fit = fit_last_layer_laplace(
        found.features,
        found.steering,
        last.weight.detach().double().numpy()[0],
        float(last.bias.detach()[0]),
    )
    details = {
        "prior_precision": fit.prior_precision,
        "noise_variance": fit.noise_variance,
        "log_marginal_likelihood": fit.log_marginal_likelihood,
    }
    card = single_pass_card("laplace", found, PENULTIMATE, every) | {"fit": details}
    path = save_fitted_head(out, found.driver, {COVARIANCE: fit.covariance}, card)
    return SinglePassFitResult(path, fit.n_frames, time.perf_counter() - started, details)
