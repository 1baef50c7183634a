"""Disentanglement metrics on synthetic data with known answers, and hand-worked DCI."""

import numpy as np
import pytest

from alda.analysis.disentanglement import (
    completeness_per_factor,
    dci_scores,
    discretize,
    evaluate,
    mig,
    physical_factors,
    sap,
)
from alda.errors import AldaError


def sources(n=2000, k=4, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, k))


def permuted(s):
    """Each latent a monotone distortion of one source, in another order."""
    return np.stack([np.tanh(2 * s[:, 2]), s[:, 0] ** 3, np.exp(s[:, 3]), 5 * s[:, 1] - 1], 1)


def episodes_of(n, length=100):
    """Episode ids of n frames in episodes of `length`."""
    return np.arange(n) // length


def rotated(s, seed=1):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(s.shape[1],) * 2))
    return s @ q


@pytest.fixture(scope="module")
def scores():
    s = sources()
    noise = np.random.default_rng(2).normal(size=s.shape)
    return {name: evaluate(z, s, episodes_of(len(s))) for name, z in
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
    # Source 0: importances (2, 1) -> 1 - H2(2/3, 1/3); source 1: (0, 1) -> 1; weighted
    # by each source's share of the importance (3/4, 1/4), as disentanglement_lib does.
    h = -(2 / 3 * np.log2(2 / 3) + 1 / 3 * np.log2(1 / 3))
    assert c == pytest.approx(0.75 * (1 - h) + 0.25 * 1)


def test_a_source_no_latent_predicts_has_completeness_zero():
    # Source 1 has no importance anywhere: its completeness is 0 (the reference's), not 1,
    # and it carries no weight in the total.
    r = np.array([[2.0, 0.0], [0.0, 0.0]])
    assert list(completeness_per_factor(r)) == [1.0, 0.0]
    d, c = dci_scores(r)
    assert d == pytest.approx(1.0) and c == pytest.approx(1.0)
    assert dci_scores(np.zeros((2, 2))) == (0.0, 0.0)


def test_mig_is_comparable_across_frame_counts():
    """The plug-in MIG of a perfect code was 0.3 at 50 frames and 0.97 at 2,000; the
    chance-adjusted one is about 1 at every N, and about 0 for an independent code."""
    rng = np.random.default_rng(0)
    for n in (50, 500, 2000):
        s = rng.uniform(-1, 1, (n, 4))
        assert mig(permuted(s), s)[0] > 0.9, n
        assert abs(mig(rng.normal(size=(n, 4)), s)[0]) < 0.1, n


def test_a_quantised_perfect_code_has_the_documented_mig_ceiling():
    # 12 equal-width levels of a uniform factor: MIG about 0.73 at 2,000 frames against
    # about 1 for a continuous perfect code (docs/analysis.md): latent_model rows of a
    # 12-entry codebook are not comparable with encoder_output rows in MIG.
    s = np.random.default_rng(0).uniform(-1, 1, (2000, 4))
    levels = np.floor((s + 1) / 2 * 12).clip(0, 11)
    assert 0.65 < mig(levels, s)[0] < 0.8
    assert mig(permuted(s), s)[0] > 0.95


def test_dci_holds_out_episodes_so_time_does_not_leak():
    """Smooth sources (a random phase per episode) and a code independent of them (its own
    smooth signals, plus a clock: the frame's index in its episode). Frames held out from
    the same episodes let trees interpolate in time; whole held-out episodes do not."""
    rng = np.random.default_rng(0)
    t = np.tile(np.arange(100) / 100.0, 20)
    episodes = episodes_of(2000)
    phase = rng.uniform(0, 2 * np.pi, (20, 3))[episodes]
    sources = np.sin(2 * np.pi * t[:, None] + phase)
    other = rng.uniform(0, 2 * np.pi, (20, 2))[episodes]
    code = np.c_[t, np.sin(2 * np.pi * t[:, None] + other)]
    r = evaluate(code, sources, episodes)
    assert r.dci_informativeness < 0.1
    with pytest.raises(AldaError, match="at least two episodes"):
        evaluate(code, sources, np.zeros(2000))


def test_a_perfect_code_of_an_angle_given_as_cos_and_sin_reaches_one():
    rng = np.random.default_rng(0)
    episodes = episodes_of(2000)
    # A pole swinging through every angle, over and over (smooth in time, as simulated).
    velocity = np.sin(np.arange(2000) / 7.0) + 0.3 * rng.normal(size=2000)
    angle = np.cumsum(0.2 * velocity) % (2 * np.pi) - np.pi  # as the simulator reports it
    angle = np.concatenate([np.unwrap(angle[episodes == e]) for e in range(20)])
    states = np.c_[np.cos(angle), np.sin(angle), velocity]
    names = ["hinge cos", "hinge sin", "hinge velocity"]
    factor_names, factors = physical_factors(names, states, episodes)
    assert factor_names == ["hinge angle", "hinge velocity"]
    code = np.c_[np.tanh(velocity), angle ** 3]  # one latent per degree of freedom
    r = evaluate(code, factors, episodes, factor_names)
    assert r.mig > 0.9 and r.dci_disentanglement > 0.9 and r.dci_completeness > 0.9
    # Against the raw cos and sin no single latent can carry both: far from 1.
    raw = evaluate(code, states, episodes, names)
    assert raw.mig < r.mig - 0.15 and raw.dci_disentanglement < 0.7


def test_an_angle_is_unwrapped_within_each_episode():
    angle = np.r_[np.linspace(2.5, 4.0, 50), np.linspace(-1.0, 1.0, 50)]
    states = np.c_[np.cos(angle), np.sin(angle)]
    _, factors = physical_factors(["a cos", "a sin"], states, episodes_of(100, 50))
    assert np.allclose(factors[:50, 0], angle[:50])  # past pi without a jump of 2 pi
    assert np.allclose(factors[50:, 0], angle[50:])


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
    s = sources(200, 4)
    s[:, 1] = 0.5
    s[:, 3] = 1e-8 * np.random.default_rng(3).normal(size=200)  # numerically constant
    r = evaluate(permuted(s)[:, :3], s, episodes_of(200, 20), names=["a", "b", "c", "d"])
    assert r.sources == ["a", "c"] and r.dropped == ["b", "d"]
    assert r.importance.shape == (3, 2) and r.frames == 200 and r.episodes == 10


def test_bad_shapes_and_values_are_one_clear_error():
    with pytest.raises(AldaError, match="same N"):
        evaluate(np.zeros((10, 2)), np.zeros((9, 2)), episodes_of(10, 5))
    with pytest.raises(AldaError, match="no state variable varies"):
        evaluate(np.random.rand(50, 2), np.ones((50, 2)), episodes_of(50, 10))
    with pytest.raises(AldaError, match="one episode id per frame"):
        evaluate(np.random.rand(50, 2), np.random.rand(50, 2), episodes_of(40, 10))
    z, s = np.random.rand(50, 2), np.random.rand(50, 2)
    z[7, 1] = np.nan
    with pytest.raises(AldaError, match="the latents hold 1 NaN or infinite.*frame 7"):
        evaluate(z, s, episodes_of(50, 10))
    s[3, 0] = np.inf
    with pytest.raises(AldaError, match="state variables hold 1 NaN.*frame 3, pole"):
        evaluate(np.random.rand(50, 2), s, episodes_of(50, 10), names=["pole", "cart"])


def test_mig_and_sap_refuse_degenerate_input_instead_of_returning_zero():
    s = sources(200, 2)
    with pytest.raises(AldaError, match="MIG needs at least two latents"):
        mig(s[:, :1], s)
    with pytest.raises(AldaError, match="SAP needs at least two latents"):
        sap(s[:, :1], s)
    constant = np.c_[s[:, 0], np.zeros(200)]
    with pytest.raises(AldaError, match="factor.*1 are constant"):
        mig(s, constant)
    with pytest.raises(AldaError, match="factor.*1 are constant"):
        sap(s, constant)
    with pytest.raises(AldaError, match="too few for MIG"):
        mig(np.random.rand(12, 3), np.random.rand(12, 2))
