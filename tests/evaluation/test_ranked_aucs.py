"""`ranked_aucs`: one sort of the scores, every labelling's AUCs as auc_roc and auc_pr give them."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.evaluation.metrics import auc_pr, auc_roc, ranked_aucs


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@settings(max_examples=80, deadline=None)
@given(
    scores=st.lists(
        st.sampled_from([0.0, 0.1, 0.2, 0.5, 1.0, float("nan")]), min_size=1, max_size=40
    ),
    seed=st.integers(0, 1000),
)
def test_every_labelling_gets_the_aucs_of_its_positives_against_its_negatives(scores, seed):
    values = np.array(scores)
    rng = np.random.default_rng(seed)
    labellings = rng.random((3, values.size)) < [[0.0], [0.3], [0.7]]
    for labels, (roc, pr) in zip(labellings, ranked_aucs(values, labellings), strict=True):
        assert _same(roc, auc_roc(values[labels], values[~labels]))
        assert _same(pr, auc_pr(values[labels], values[~labels]))


def test_a_hand_computed_case():
    # positives 0.9 and 0.5 against negatives 0.5 and 0.1: pairs won 3, tied 1 -> 3.5 / 4
    values = np.array([0.9, 0.5, 0.5, 0.1])
    [(roc, pr)] = ranked_aucs(values, np.array([[True, True, False, False]]))
    assert roc == 3.5 / 4
    # thresholds 0.9 (P 1, R 0.5) and 0.5 (P 2/3, R 1), from (R 0, P 1)
    assert math.isclose(pr, 0.5 * 1.0 + 0.5 * (1.0 + 2 / 3) / 2)
