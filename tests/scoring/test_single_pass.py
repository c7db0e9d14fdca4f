"""The single-pass predictors: last-layer Laplace, feature kNN / Mahalanobis, metamorphic."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from tests.factories import make_simulation, write_log
from tests.scoring.scoring_factories import dave2
from workbench.cli.main import app
from workbench.errors import ConfigError, InputError
from workbench.models.features import forward_with_features
from workbench.models.laplace import (
    fit_last_layer_laplace,
    functional_variance,
    log_marginal_likelihood,
)
from workbench.models.preprocessing import preprocess_batch


def random_frames(n: int, seed: int = 0, shape=(160, 320)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, *shape, 3), dtype=np.uint8)


def test_forward_with_features_is_the_network_s_own_pass():
    model = dave2(3).eval()
    x = preprocess_batch(random_frames(4))
    with torch.no_grad():
        steering, fc3 = forward_with_features(model, x)
        expected = model(x)[:, 0]
        assert torch.allclose(steering, expected)
        assert torch.allclose(fc3, model.hidden(x))
        assert forward_with_features(model, x, "fc1")[1].shape == (4, 100)
    with pytest.raises(ConfigError, match="unknown feature layer 'fc4'"):
        forward_with_features(model, x, "fc4")


# --- last-layer Laplace ---------------------------------------------------------------------


def independent_laplace(model, x, targets, prior_precision, noise_variance):
    """The posterior of fc4 from autograd Jacobians of the whole network, its evidence by
    torch.logdet and the textbook Laplace formula, and the GLM predictive variance."""
    from torch.func import functional_call, jacrev

    model = copy.deepcopy(model).double()
    params = {name: p.detach() for name, p in model.named_parameters()}
    last = {k: v for k, v in params.items() if k.startswith("fc4.")}

    def output(last_params, inputs):
        return functional_call(model, {**params, **last_params}, (inputs,))[:, 0]

    def jac(inputs):
        parts = jacrev(output)(last, inputs.double())
        return torch.cat([parts["fc4.weight"].reshape(len(inputs), -1), parts["fc4.bias"]], 1)

    j = jac(x)
    theta = torch.cat([last["fc4.weight"].flatten(), last["fc4.bias"]])
    p = len(theta)
    precision = j.T @ j / noise_variance + prior_precision * torch.eye(p, dtype=torch.float64)
    residual = torch.as_tensor(targets) - output(last, x.double()).detach()
    log_lik = torch.distributions.Normal(0.0, math.sqrt(noise_variance)).log_prob(residual).sum()
    log_prior = (
        torch.distributions.Normal(0.0, 1 / math.sqrt(prior_precision)).log_prob(theta).sum()
    )
    evidence = log_lik + log_prior + 0.5 * p * math.log(2 * math.pi) - 0.5 * torch.logdet(precision)
    covariance = torch.linalg.inv(precision)
    return (
        covariance.numpy(),
        float(evidence),
        lambda xs: torch.einsum("bi,ij,bj->b", jac(xs), covariance, jac(xs)).numpy(),
    )


@pytest.fixture(scope="module")
def tiny_fit():
    model = dave2(1).eval().double()  # float64 throughout: the comparisons are to 1e-6
    x = preprocess_batch(random_frames(40, seed=1)).double()
    with torch.no_grad():
        steering, features = forward_with_features(model, x)
    targets = steering.double().numpy() + np.random.default_rng(2).normal(0, 0.05, 40)
    fit = fit_last_layer_laplace(
        features.double().numpy(),
        targets,
        model.fc4.weight.detach().double().numpy()[0],
        float(model.fc4.bias.detach()[0]),
    )
    return model, x, targets, features.double().numpy(), fit


def test_laplace_covariance_variance_and_evidence_match_an_autograd_computation(tiny_fit):
    model, x, targets, features, fit = tiny_fit
    covariance, evidence, variance_of = independent_laplace(
        model, x, targets, fit.prior_precision, fit.noise_variance
    )
    np.testing.assert_allclose(fit.covariance, covariance, rtol=1e-6, atol=1e-12)
    assert fit.log_marginal_likelihood == pytest.approx(evidence, abs=1e-5)
    new = preprocess_batch(random_frames(5, seed=9)).double()
    with torch.no_grad():
        new_features = forward_with_features(model, new)[1].double().numpy()
    np.testing.assert_allclose(
        functional_variance(new_features, fit.covariance), variance_of(new), rtol=1e-6
    )


def test_laplace_hyperparameters_are_the_evidence_maximum_and_mackays_fixed_point(tiny_fit):
    model, _x, targets, features, fit = tiny_fit
    jac = np.concatenate([features, np.ones((len(features), 1))], axis=1)
    eigenvalues = np.clip(np.linalg.eigvalsh(jac.T @ jac), 0, None)
    weight = np.append(
        model.fc4.weight.detach().double().numpy()[0], float(model.fc4.bias.detach()[0])
    )
    sse = float(np.sum((targets - jac @ weight) ** 2))
    theta_sq = float(weight @ weight)

    def evidence(delta, s2):
        return log_marginal_likelihood(eigenvalues, sse, len(jac), theta_sq, delta, s2)

    best = evidence(fit.prior_precision, fit.noise_variance)
    for a in (0.8, 1.25):
        assert evidence(fit.prior_precision * a, fit.noise_variance) < best
        assert evidence(fit.prior_precision, fit.noise_variance * a) < best
    # MacKay (1992): gamma well-determined parameters, delta = gamma / |theta|^2,
    # s2 = SSE / (N - gamma)
    scaled = eigenvalues / fit.noise_variance
    gamma = float(np.sum(scaled / (scaled + fit.prior_precision)))
    assert fit.prior_precision == pytest.approx(gamma / theta_sq, rel=1e-3)
    assert fit.noise_variance == pytest.approx(sse / (len(jac) - gamma), rel=1e-3)


def test_laplace_variance_by_hand_when_every_feature_is_zero():
    # J = [0, 1]: the posterior of the bias alone, variance 1 / (N / s2 + delta) everywhere
    n = 50
    targets = np.random.default_rng(0).normal(0.3, 0.1, n)
    fit = fit_last_layer_laplace(np.zeros((n, 2)), targets, np.array([0.5, -0.5]), 0.3)
    expected = 1 / (n / fit.noise_variance + fit.prior_precision)
    np.testing.assert_allclose(functional_variance(np.zeros((3, 2)), fit.covariance), expected)


def test_laplace_agrees_with_laplace_torch_when_it_is_installed(tiny_fit):
    laplace = pytest.importorskip("laplace")
    from torch.utils.data import DataLoader, TensorDataset

    model, x, targets, _features, fit = tiny_fit
    la = laplace.Laplace(
        model, "regression", subset_of_weights="last_layer", hessian_structure="full"
    )
    y = torch.as_tensor(targets)[:, None]
    la.fit(DataLoader(TensorDataset(x, y), batch_size=16))
    delta = torch.tensor([fit.prior_precision], dtype=torch.float64)
    sigma = torch.tensor([fit.noise_variance**0.5], dtype=torch.float64)
    assert float(la.log_marginal_likelihood(delta, sigma)) == pytest.approx(
        fit.log_marginal_likelihood, rel=1e-4
    )
    la.prior_precision, la.sigma_noise = delta, sigma
    with torch.no_grad():
        _mean, variance = la(x[:5], pred_type="glm")
        features = forward_with_features(model, x[:5])[1].double().numpy()
    np.testing.assert_allclose(
        functional_variance(features, fit.covariance), variance.flatten().numpy(), rtol=1e-3
    )


# --- feature kNN and Mahalanobis -------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    n_ref=st.integers(1, 40),
    n_query=st.integers(1, 20),
    dims=st.integers(1, 6),
    k=st.integers(1, 40),
    max_rows=st.integers(1, 8),
    seed=st.integers(0, 10_000),
)
def test_kth_neighbour_distance_equals_brute_force(n_ref, n_query, dims, k, max_rows, seed):
    from workbench.scoring.feature_knn import kth_neighbour_distance

    rng = np.random.default_rng(seed)
    reference = rng.normal(size=(n_ref, dims)).astype(np.float32)
    queries = rng.normal(size=(n_query, dims)).astype(np.float32)
    if k > n_ref:
        with pytest.raises(ConfigError, match=f"k={k} but the reference holds {n_ref}"):
            kth_neighbour_distance(torch.from_numpy(queries), torch.from_numpy(reference), k, 4)
        return
    brute = np.array(
        [sorted(math.dist(q, r) for r in reference.astype(np.float64))[k - 1] for q in queries]
    )
    got = kth_neighbour_distance(
        torch.from_numpy(queries), torch.from_numpy(reference), k, max_rows
    )
    np.testing.assert_allclose(got, brute, rtol=1e-5, atol=1e-5)


def test_normalisations_by_hand():
    from workbench.scoring.feature_knn import FeatureNormaliser

    reference = torch.tensor([[1.0, 5.0, 0.0], [3.0, 5.0, 0.0]])  # 2nd, 3rd: constant (dead)
    query = torch.tensor([[4.0, 7.0, 3.0]])
    # mean (2, 5, 0), std (1, -, -): constant features keep their raw unit
    standard = FeatureNormaliser(reference, "standard")(query)
    assert standard.tolist() == [[2.0, 2.0, 3.0]]
    l2 = FeatureNormaliser(reference, "l2")(query)
    np.testing.assert_allclose(l2.numpy(), query.numpy() / math.sqrt(16 + 49 + 9), rtol=1e-6)
    assert FeatureNormaliser(reference, "none")(query).tolist() == query.tolist()


def test_ledoit_wolf_matches_the_outer_product_definition():
    from workbench.scoring.feature_mahalanobis import ledoit_wolf

    x = np.random.default_rng(0).normal(size=(30, 4)) * [1.0, 2.0, 0.5, 0.0]
    mean, covariance = ledoit_wolf(x)
    n, d = x.shape
    c = x - x.mean(0)
    s = c.T @ c / n
    mu = np.trace(s) / d
    d2 = np.sum((s - mu * np.eye(d)) ** 2)
    b2 = min(sum(np.sum((np.outer(v, v) - s) ** 2) for v in c) / n**2, d2)
    np.testing.assert_allclose(mean, x.mean(0))
    np.testing.assert_allclose(covariance, b2 / d2 * mu * np.eye(d) + (1 - b2 / d2) * s)
    assert np.all(np.linalg.eigvalsh(covariance) > 0)  # invertible despite the dead column


# --- metamorphic -----------------------------------------------------------------------------


def constant_dave2(value: float):
    model = dave2(0)
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        model.fc4.bias.fill_(value)
    return model


@pytest.mark.parametrize(
    ("mirror", "darken", "expected"),
    [(True, 0.2, 2 * 0.3**2), (True, 0.0, 4 * 0.3**2), (False, 0.3, 0.0)],
)
def test_metamorphic_score_of_a_constant_model_by_hand(mirror, darken, expected):
    # a constant steering c is brightness-invariant (violation 0) and mirror-symmetric, not
    # antisymmetric: the mirror relation expects -c, a violation of (c + c)^2 = 4 c^2
    from workbench.scoring.metamorphic import MetamorphicConfig, MetamorphicScorer

    scorer = MetamorphicScorer(MetamorphicConfig(mirror=mirror, darken=darken), constant_dave2(0.3))
    result = scorer.score(random_frames(5))[""]
    np.testing.assert_allclose(result.score, expected, rtol=1e-6)
    np.testing.assert_allclose(result.mean, 0.3, rtol=1e-6)


def test_metamorphic_relations_hold_exactly_for_a_model_that_obeys_them():
    # steering = w . (mean of each input column) with w odd about the centre: mirrored input
    # gives -steering; the darkened copy changes steering (the relation's violation is d y)
    from workbench.scoring.metamorphic import MetamorphicConfig, transformed_batch, violations

    x = preprocess_batch(random_frames(3))
    w = torch.linspace(-1, 1, x.shape[3])

    def odd_model(batch):
        return (batch.mean(dim=(1, 2)) * w).sum(dim=1)

    config = MetamorphicConfig(mirror=True, darken=0.0)
    y = odd_model(transformed_batch(x, config)).reshape(2, -1)
    torch.testing.assert_close(violations(y, config), torch.zeros(1, 3), atol=1e-5, rtol=0)


def test_the_scorer_finds_no_violation_on_a_dave2_with_both_symmetries():
    # a DAVE-2 made to obey both relations exactly: odd under mirroring (f(x) - f(mirrored x))
    # and blind to the per-channel affine change of its input that darkening is (each channel
    # standardised per image first); its plain self, the same weights, violates both
    from workbench.models.dave2 import Dave2
    from workbench.scoring.metamorphic import MetamorphicConfig, MetamorphicScorer

    class SymmetricDave2(Dave2):
        def forward(self, x):
            mean, std = x.mean(dim=(2, 3), keepdim=True), x.std(dim=(2, 3), keepdim=True)
            x = (x - mean) / std
            return super().forward(x) - super().forward(torch.flip(x, dims=(3,)))

    torch.manual_seed(3)
    symmetric = SymmetricDave2()
    plain = Dave2()
    plain.load_state_dict(symmetric.state_dict())
    frames = random_frames(6, seed=5)
    config = MetamorphicConfig(mirror=True, darken=0.3, max_rows=4)
    obeyed = MetamorphicScorer(config, symmetric).score(frames)[""]
    violated = MetamorphicScorer(config, plain).score(frames)[""]
    assert np.all(obeyed.score < 1e-10)
    assert np.all(violated.score > 1e-6)
    # max_rows counts network rows (4: one frame and its 2 copies per pass); it bounds memory only
    whole = MetamorphicScorer(MetamorphicConfig(mirror=True, darken=0.3), plain).score(frames)[""]
    np.testing.assert_allclose(violated.score, whole.score, rtol=1e-4, atol=1e-12)
    with torch.no_grad():
        expected = symmetric(preprocess_batch(frames))[:, 0].double().numpy()
    np.testing.assert_allclose(obeyed.mean, expected, rtol=1e-5, atol=1e-7)


def test_darkened_network_input_is_the_darkened_frame_s_input_and_mirroring_commutes():
    from workbench.scoring.metamorphic import darken_network_input

    frames = random_frames(3, seed=4)
    x = preprocess_batch(frames)
    darker = np.round(frames.astype(np.float64) * 0.75).astype(np.uint8)
    # equal up to the uint8 rounding of the darkened RGB and of its YUV (U and V each combine
    # two rounded values): within 2.5 of the 127.5 levels per unit
    torch.testing.assert_close(
        darken_network_input(x, 0.25), preprocess_batch(darker), atol=2.5 / 127.5, rtol=0
    )
    torch.testing.assert_close(
        torch.flip(x, dims=(3,)), preprocess_batch(np.ascontiguousarray(frames[:, :, ::-1]))
    )


def test_metamorphic_needs_a_relation():
    from workbench.scoring.metamorphic import MetamorphicConfig

    with pytest.raises(ConfigError, match="no relation"):
        MetamorphicConfig(mirror=False, darken=0.0)


# --- train and score through the CLI --------------------------------------------------------


@pytest.fixture
def nominal_log(tmp_path):
    sim = make_simulation(
        n_frames=30, image_shape=(80, 160), name="nom", role="nominal", distinct_frames=30
    )
    return write_log(tmp_path / "logs" / "nom.mcap", sim)


def test_train_then_score_the_reference_frames(nominal_log, tmp_path):
    from workbench.io import LogReader
    from workbench.io.channels import score_column
    from workbench.io.frame_table import read_frame_table

    runner = CliRunner()
    laplace_file, knn_file = tmp_path / "m" / "laplace", tmp_path / "m" / "knn"
    for command, out in (("laplace", laplace_file), ("feature-knn", knn_file)):
        result = runner.invoke(app, ["train", command, str(nominal_log), "--out", str(out), "-q"])
        assert result.exit_code == 0, result.output
        assert "30 " in result.output  # every frame of the log is a sample
    scored = tmp_path / "scored"
    result = runner.invoke(
        app,
        [
            "score",
            str(nominal_log),
            "--out",
            str(scored),
            "-q",
            "--scorer",
            f"laplace:model={laplace_file}",
            "--scorer",
            f"feature_knn:model={knn_file},k=1",
            "--scorer",
            f"feature_mahalanobis:model={knn_file}",
            "--scorer",
            "metamorphic",
        ],
    )
    assert result.exit_code == 0, result.output
    table = read_frame_table(scored / "nom.mcap").df
    # k = 1: every frame scored is a reference frame, at distance 0 from itself
    # (to float rounding: the fit and the scorer run the convolutions in different layouts)
    np.testing.assert_allclose(table[score_column("knn1")].to_numpy(), 0.0, atol=1e-4)
    for label in ("laplace", "mahalanobis", "metamorphic"):
        values = table[score_column(label)].to_numpy()
        assert np.all(np.isfinite(values)) and np.all(values >= 0) and values.std() > 0
    with LogReader(scored / "nom.mcap") as log:
        assert {"/uncertainty/laplace", "/uncertainty/knn1"} <= set(log.topics())


def test_train_refuses_anomalous_logs_and_unknown_layers(tmp_path):
    anomalous = write_log(tmp_path / "a.mcap", make_simulation(n_frames=5, onsets=[2]))
    result = CliRunner().invoke(app, ["train", "laplace", str(anomalous), "-o", "x", "-q"])
    assert result.exit_code == 1 and "nominal logs only" in result.output
    with pytest.raises(InputError):
        from workbench.pipeline.train_laplace import fit_laplace_from_logs

        fit_laplace_from_logs([anomalous], tmp_path / "x", driver="sample:dave2-de5/member_00")
    result = CliRunner().invoke(
        app, ["train", "feature-knn", str(anomalous), "-o", "x", "--layer", "conv1", "-q"]
    )
    assert result.exit_code == 2 and "unknown feature layer 'conv1'" in result.output  # usage


def test_a_missing_fitted_file_says_which_command_makes_it(tmp_path):
    from workbench.errors import ModelError
    from workbench.scoring import parse_scorer_spec

    with pytest.raises(ModelError, match="workbench train laplace"):
        parse_scorer_spec("laplace", root=tmp_path).build(tmp_path)


def test_unit_ratios_compare_costs_at_one_machine_speed():
    # dave2 ran while the machine was twice as fast as for `x`: ratio to bound 2 for both,
    # bounds at the run's median rates 10 and 30 ms -> x costs 3 dave2 whatever the drift
    import polars as pl

    from workbench.benchmarking import unit_ratios, with_unit_costs

    rows = [
        # case, batch, ratio_to_bound, FLOPs, bytes, matmul GFLOP/s, copy GB/s
        ("dave2", 64, 2.0, 1e9, 1e6, 200.0, 10.0),
        ("x", 64, 2.0, 3e9, 1e6, 100.0, 10.0),
        ("x", 1, 1.0, 3e9, 1e6, 100.0, 10.0),  # no dave2 row at batch 1: no ratio
    ]
    columns = ["case", "batch", "ratio_to_bound", "flop_per_frame", "bytes_per_frame"]
    columns += ["matmul_peak_gflops", "memory_bandwidth_gbs"]
    table = pl.DataFrame(rows, schema=columns, orient="row")
    assert unit_ratios(table) == {("dave2", 64): 1.0, ("x", 64): pytest.approx(3.0)}
    # the report's cost table gets them as a column, null where no dave2 row shares the batch
    assert with_unit_costs(table)["x_dave2"].to_list() == [1.0, pytest.approx(3.0), None]
    timings = pl.DataFrame({"scorer": ["a"], "ms_per_frame": [1.5]})  # no rates: left as it was
    assert with_unit_costs(timings).equals(timings)
