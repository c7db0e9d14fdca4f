"""Tiny seeded models and scorer specs for the scoring and distributed tests."""

from __future__ import annotations

from pathlib import Path

import torch

from workbench.models.checkpoints import save_checkpoint
from workbench.models.dave2 import Dave2, Dave2Config
from workbench.models.selforacle import SelfOracleConfig, SelfOracleVAE
from workbench.scoring import Scorer, ScorerSpec, get_scorer, parse_scorer_spec

N_MEMBERS = 3
CHECKPOINT_SCORERS = ("deep_ensemble", "mc_dropout", "selforacle", "thirdeye")  # tiny_specs


def dave2(seed: int, dropout: float = 0.0) -> Dave2:
    torch.manual_seed(seed)
    return Dave2(Dave2Config(dropout_rate=dropout))


def write_models(folder: Path) -> dict[str, Path]:
    """Checkpoints as the models issue writes them: an ensemble folder, an MC-Dropout DAVE-2 and a
    (narrow, untrained) SelfOracle VAE."""
    folder.mkdir(parents=True, exist_ok=True)
    card = {"architecture": "dave2", "preprocessing": "dave2-yuv-80x160"}
    ensemble = folder / "de"
    for i in range(N_MEMBERS):
        save_checkpoint(
            dave2(100 + i),
            ensemble / f"member_{i:02d}",
            {**card, "config": Dave2Config().to_dict(), "seed": 100 + i},
        )
    mcd = save_checkpoint(
        dave2(7, 0.2), folder / "mcd", {**card, "config": Dave2Config(dropout_rate=0.2).to_dict()}
    )
    torch.manual_seed(3)
    vae_config = SelfOracleConfig(hidden=8)
    vae = save_checkpoint(
        SelfOracleVAE(vae_config),
        folder / "selforacle",
        {"architecture": "selforacle", "config": vae_config.to_dict()},
    )
    return {
        "ensemble": ensemble,
        "member": ensemble / "member_00.safetensors",
        "mcd": mcd,
        "selforacle": vae,
    }


def tiny_specs(models: dict[str, Path]) -> dict[str, ScorerSpec]:
    """Small specs on the checkpoints of :func:`write_models`, for the built-in scorers (the
    shared tests build every registered scorer, these and any other, with
    :func:`random_weight_scorer`)."""
    texts = {
        "deep_ensemble": f"deep_ensemble:model={models['ensemble']}",
        "mc_dropout": f"mc_dropout:model={models['mcd']},samples=4",
        "selforacle": f"selforacle:model={models['selforacle']}",
        "thirdeye": f"thirdeye:model={models['member']},smooth_samples=3",
    }
    assert tuple(texts) == CHECKPOINT_SCORERS
    return {name: parse_scorer_spec(text) for name, text in texts.items()}


def random_weight_scorer(name: str, seed: int = 0) -> Scorer:
    """A registered scorer built through the registry alone: its first quick bench case (else
    its first case) on randomly initialised models, so that a new scorer needs no factory."""
    entry = get_scorer(name)
    cases = [case for case in entry.bench_cases if case.quick] or list(entry.bench_cases)
    assert cases, f"scorer '{name}' declares no BENCH_CASES in {entry.implementation.__name__}"
    torch.manual_seed(seed)
    return entry.random_scorer(cases[0].config)
