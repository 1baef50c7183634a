"""Disentanglement metrics on synthetic data with known answers, and hand-worked DCI."""

import numpy as np
import pytest

from alda.disentanglement import dci_scores, discretize, evaluate, mig, sap
from alda.errors import AldaError


def sources(n=2000, k=4, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, k))


def permuted(s):
    """Each latent a monotone distortion of one source, in another order."""
    return np.stack([np.tanh(2 * s[:, 2]), s[:, 0] ** 3, np.exp(s[:, 3]), 5 * s[:, 1] - 1], 1)


def rotated(s, seed=1):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(s.shape[1],) * 2))
    return s @ q


@pytest.fixture(scope="module")
def scores():
    s = sources()
    noise = np.random.default_rng(2).normal(size=s.shape)
    return {name: evaluate(z, s) for name, z in
            [("permuted", permuted(s)), ("rotated", rotated(s)), ("noise", noise)]}


def test_permutation_scores_near_one(scores):
    r = scores["permuted"]
    assert r.mig > 0.9 and r.sap > 0.8
    assert r.dci_disentanglement > 0.9 and r.dci_completeness > 0.9
    assert r.dci_informativeness > 0.95
    # The importance matrix puts each source on the latent made from it.
    assert list(r.importance.argmax(0)) == [1, 3, 0, 2]


def test_independent_noise_scores_near_zero(scores):
    r = scores["noise"]
    assert r.mig < 0.05 and r.sap < 0.05
    assert r.dci_disentanglement < 0.2 and r.dci_completeness < 0.2
    assert r.dci_informativeness < 0.05


def test_rotation_scores_in_between(scores):
    for metric in ("mig", "sap", "dci_disentanglement", "dci_completeness"):
        low, mid, high = (getattr(scores[n], metric) for n in ("noise", "rotated", "permuted"))
        assert low < mid < high, metric
        assert 0.05 < mid < 0.8, (metric, mid)
    # A rotation loses no information: every source is still predictable.
    assert scores["rotated"].dci_informativeness > 0.8


def test_dci_hand_worked():
    # Two latents, two sources. Latent 0 serves only source 0; latent 1 splits evenly.
    r = np.array([[2.0, 0.0], [1.0, 1.0]])
    d, c = dci_scores(r)
    # D_0 = 1, D_1 = 1 - H2(1/2, 1/2) = 0; weights 2/4 and 2/4 -> 0.5.
    assert d == pytest.approx(0.5)
    # Source 0: importances (2, 1) -> 1 - H2(2/3, 1/3); source 1: (0, 1) -> 1.
    h = -(2 / 3 * np.log2(2 / 3) + 1 / 3 * np.log2(1 / 3))
    assert c == pytest.approx(((1 - h) + 1) / 2)


def test_mig_and_sap_hand_worked():
    # A latent that is the source itself and one that is constant.
    s = np.repeat(np.arange(4.0), 25)[:, None]
    z = np.stack([s[:, 0], np.zeros(100)], 1)
    score, gaps = mig(z, s, bins=4)
    assert score == pytest.approx(1.0) and gaps.shape == (1,)
    score, matrix = sap(z, s)
    assert score == pytest.approx(1.0) and matrix[1, 0] == 0.0


def test_discretize_is_invariant_to_monotone_maps():
    x = np.random.default_rng(0).normal(size=(500, 1))
    assert (discretize(x) == discretize(np.exp(3 * x))).all()
    # A latent with three values keeps three bins.
    assert len(np.unique(discretize(np.repeat([0.0, 1.0, 2.0], 10)[:, None]))) == 3


def test_constant_sources_are_dropped_and_named():
    s = sources(200, 3)
    s[:, 1] = 0.5
    r = evaluate(permuted(np.c_[s, s[:, :1]])[:, :3], s, names=["a", "b", "c"])
    assert r.sources == ["a", "c"] and r.dropped == ["b"] and r.importance.shape == (3, 2)


def test_bad_shapes_are_one_clear_error():
    with pytest.raises(AldaError, match="same N"):
        evaluate(np.zeros((10, 2)), np.zeros((9, 2)))
    with pytest.raises(AldaError, match="no state variable varies"):
        evaluate(np.random.rand(50, 2), np.ones((50, 2)))


def test_held_out_blocks_interleave_over_the_trajectory():
    from alda.disentanglement import held_out_mask

    mask = held_out_mask(100)
    assert list(np.flatnonzero(mask)) == list(range(40, 50)) + list(range(90, 100))
