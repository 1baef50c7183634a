"""Disentanglement of learned latents against known sources: the simulator's state.

The paper shows disentanglement as pictures because the metrics need the true factors of
variation; in simulation we have them (`PixelDMC.state_variables`). The metrics score the
latents against one factor per physical degree of freedom (`physical_factors`: a hinge's
cos and sin become its angle, unwrapped over each episode; velocities stay), so that a
perfect code of the physics can reach 1. Three standard scores, 1 = every factor is
captured by its own single latent (docs/analysis.md gives each one's ceiling and its
dependence on the data):

- MIG, the mutual information gap (Chen et al. 2018, "Isolating Sources of Disentanglement
  in Variational Autoencoders", eq. 6): per factor, the gap between the two latents that
  share the most information with it, divided by the factor's entropy; averaged over
  factors. Latents and factors are discretised into `bins` equal-mass bins (quantiles),
  so the score does not change under a monotone reparametrisation of a latent
  (disentanglement_lib uses equal-width bins). The plug-in mutual information of 20 x 20
  bins is biased upward by about (bins - 1)^2 / (2N) nats, which made MIG depend on the
  number of frames (a perfect code scored 0.3 at 50 frames, 0.97 at 2,000). Here each
  mutual information is chance-adjusted, as the adjusted mutual information of Vinh et
  al. 2010 is: minus its expectation under independence (the mean over `permutations`
  seeded shuffles of the frames), divided by the factor's entropy minus that same
  expectation. A perfect code then scores about 1 and an independent one about 0 at any
  N (tests/test_disentanglement.py).
- SAP, the separated attribute predictability (Kumar et al. 2018, "Variational Inference
  of Disentangled Latent Concepts from Unlabeled Observations", section 3): per factor,
  the score of every latent is the R^2 of a one-variable linear regression of the factor
  on that latent (the paper's choice for continuous factors: the squared correlation);
  the gap between the best two, averaged over factors.
- DCI (Eastwood & Williams 2018, "A Framework for the Quantitative Evaluation of
  Disentangled Representations", section 3): a regressor per factor on all latents gives
  an importance matrix R (latents x factors). Disentanglement: each latent's importance
  spread over the factors, 1 - entropy (base: number of factors), weighted by the
  latent's share of the total importance. Completeness: each factor's importance spread
  over the latents, 1 - entropy (base: number of latents), weighted by the factor's share
  of the total importance, as disentanglement_lib computes it (a factor no latent
  predicts has completeness 0 and weight 0). Informativeness: how well the regressors
  predict each factor on episodes they were not fitted on (`episode_folds`: leave one
  episode out, or five folds of whole episodes), 1 - MSE / Var(factor) over all held-out
  predictions, clipped at 0, averaged over factors. Holding out whole episodes matters:
  neighbouring frames are nearly identical, so frames held out from the same trajectories
  let the trees interpolate in time (a code independent of the physics scored 0.5, and a
  latent that only counts time took every factor's importance). The regressors are
  gradient-boosted trees, as in disentanglement_lib's DCI, with impurity importances
  (scikit-learn's `feature_importances_`) averaged over the folds.

A factor that does not vary, or varies by less than a millionth of its magnitude (or of
1, for quantities near 0: far below what a 64x64 frame shows), is dropped and listed; a
NaN or infinity in the latents or factors is an error naming where it is.

No maintained disentanglement library installs beside this project's torch
(disentanglement_lib is TensorFlow 1; `disent` pins torchvision and Lightning), so the
definitions above are implemented here and tested on synthetic data with known answers
(tests/test_disentanglement.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from alda.errors import AldaError


def discretize(x: np.ndarray, bins: int = 20) -> np.ndarray:
    """(N, D) values -> (N, D) integer bins of roughly equal mass per column. Ties (a
    latent that takes few values, such as codebook entries) share one bin."""
    x = np.asarray(x, np.float64)
    out = np.zeros(x.shape, np.int64)
    for j in range(x.shape[1]):
        edges = np.unique(np.quantile(x[:, j], np.linspace(0, 1, bins + 1)[1:-1]))
        out[:, j] = np.searchsorted(edges, x[:, j], side="right")
    return out


def _entropy(labels: np.ndarray) -> float:
    p = np.bincount(labels) / len(labels)
    p = p[p > 0]
    return float(-(p * np.log(p)).sum())


def _mutual_information(a: np.ndarray, b: np.ndarray) -> float:
    """I(a; b) in nats of two integer label vectors (the plug-in estimate)."""
    joint = np.zeros((a.max() + 1, b.max() + 1))
    np.add.at(joint, (a, b), 1.0)
    joint /= len(a)
    pa, pb = joint.sum(1, keepdims=True), joint.sum(0, keepdims=True)
    nz = joint > 0
    return float((joint[nz] * np.log(joint[nz] / (pa @ pb)[nz])).sum())


def mutual_information_matrix(latents: np.ndarray, sources: np.ndarray, bins: int = 20
                              ) -> np.ndarray:
    """(L, K) mutual information (nats) between each discretised latent and source."""
    zl, sl = discretize(latents, bins), discretize(sources, bins)
    return np.array([[_mutual_information(zl[:, i], sl[:, j]) for j in range(sl.shape[1])]
                     for i in range(zl.shape[1])])


def chance_mutual_information(latent_bins: np.ndarray, source_bins: np.ndarray,
                              permutations: int = 20, seed: int = 0) -> np.ndarray:
    """(L, K) expected plug-in mutual information (nats) of each discretised latent and
    factor under independence: the mean over `permutations` seeded shuffles of the
    factors' frames (the same shuffle for every latent)."""
    rng = np.random.default_rng(seed)
    n_lat, n_src = latent_bins.shape[1], source_bins.shape[1]
    null = np.zeros((n_lat, n_src))
    for _ in range(permutations):
        shuffled = source_bins[rng.permutation(len(source_bins))]
        null += [[_mutual_information(latent_bins[:, i], shuffled[:, j])
                  for j in range(n_src)] for i in range(n_lat)]
    return null / permutations


def mig(latents: np.ndarray, sources: np.ndarray, bins: int = 20, permutations: int = 20,
        seed: int = 0) -> tuple[float, np.ndarray]:
    """The chance-adjusted MIG (module docstring) and its per-factor gaps (K,). Needs two
    latents or more (the gap to the second is undefined with one) and factors that vary;
    either missing is an AldaError, not a silent 0."""
    _check(latents, sources, 2)
    if latents.shape[1] < 2:
        raise AldaError(f"MIG needs at least two latents (the gap between the best and the "
                        f"second best); got {latents.shape[1]}")
    zl, sl = discretize(latents, bins), discretize(sources, bins)
    h = np.array([_entropy(c) for c in sl.T])
    if (h <= 0).any():
        raise AldaError(f"MIG of a factor that does not vary is undefined: factor(s) "
                        f"{', '.join(map(str, np.flatnonzero(h <= 0)))} are constant")
    mi = np.array([[_mutual_information(zl[:, i], sl[:, j]) for j in range(sl.shape[1])]
                   for i in range(zl.shape[1])])
    null = chance_mutual_information(zl, sl, permutations, seed)
    room = h[None, :] - null
    if (room <= 0.05 * h[None, :]).any():
        raise AldaError(f"{len(latents)} frames are too few for MIG with {bins} bins: by "
                        "chance alone the latents share almost all of a factor's entropy; "
                        "collect more frames (alda analyze --frames)")
    adjusted = (mi - null) / room
    top = np.sort(adjusted, axis=0)[::-1]
    gaps = top[0] - top[1]
    return float(gaps.mean()), gaps


def sap(latents: np.ndarray, sources: np.ndarray) -> tuple[float, np.ndarray]:
    """SAP and its (L, K) score matrix: R^2 of each factor regressed on each latent.
    Needs two latents or more and factors that vary (else an AldaError)."""
    _check(latents, sources, 2)
    if latents.shape[1] < 2:
        raise AldaError(f"SAP needs at least two latents (the gap between the best and the "
                        f"second best); got {latents.shape[1]}")
    constant = np.flatnonzero(np.asarray(sources, np.float64).std(0) <= 0)
    if len(constant):
        raise AldaError(f"SAP of a factor that does not vary is undefined: factor(s) "
                        f"{', '.join(map(str, constant))} are constant")
    z = latents - latents.mean(0)
    s = sources - sources.mean(0)
    cov = z.T @ s / len(z)
    var = np.outer((z**2).mean(0), (s**2).mean(0))
    scores = np.where(var > 1e-12, cov**2 / np.maximum(var, 1e-24), 0.0)
    top = np.sort(scores, axis=0)[::-1]
    return float((top[0] - top[1]).mean()), scores


def _entropy_rows(p: np.ndarray, base: int) -> np.ndarray:
    """Entropy of each row of a row-stochastic matrix, in the given base."""
    if base < 2:
        return np.zeros(len(p))
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, p * np.log(p), 0.0)
    return -terms.sum(1) / np.log(base)


def dci_scores(importance: np.ndarray) -> tuple[float, float]:
    """Disentanglement and completeness of an (L, K) non-negative importance matrix, as
    disentanglement_lib computes them: each latent's (each factor's) score weighted by its
    share of the total importance; a factor with no importance has completeness 0 (and
    weight 0), a latent with none disentanglement 0 (and weight 0)."""
    r = np.abs(np.asarray(importance, np.float64))
    total = r.sum()
    if total <= 0:
        return 0.0, 0.0
    n_lat, n_src = r.shape
    per_latent, per_source = r.sum(1), r.sum(0)
    p = r / np.maximum(per_latent[:, None], 1e-12)
    disentanglement = np.where(per_latent > 0, 1.0 - _entropy_rows(p, n_src), 0.0)
    q = (r / np.maximum(per_source[None, :], 1e-12)).T
    completeness = np.where(per_source > 0, 1.0 - _entropy_rows(q, n_lat), 0.0)
    return (float((per_latent / total * disentanglement).sum()),
            float((per_source / total * completeness).sum()))


def completeness_per_factor(importance: np.ndarray) -> np.ndarray:
    """(K,) each factor's completeness (0 where no latent has importance for it)."""
    r = np.abs(np.asarray(importance, np.float64))
    per_source = r.sum(0)
    q = (r / np.maximum(per_source[None, :], 1e-12)).T
    return np.where(per_source > 0, 1.0 - _entropy_rows(q, r.shape[0]), 0.0)


def episode_folds(episodes: np.ndarray, folds: int = 5) -> list[np.ndarray]:
    """Held-out masks over whole episodes: leave one episode out with `folds` episodes or
    fewer, else `folds` groups of episodes (episode i in group i mod folds). Frames of
    one episode are never split between fitting and scoring: neighbouring frames are
    nearly identical, and a split inside an episode lets a regressor interpolate in time."""
    episodes = np.asarray(episodes)
    ids = np.unique(episodes)
    if len(ids) < 2:
        raise AldaError(f"DCI's held-out score needs frames of at least two episodes to fit "
                        f"on some and score on others; got {len(ids)} episode (alda analyze "
                        "--frames: more frames than one episode's agent steps)")
    group = {e: i % folds for i, e in enumerate(ids)}
    labels = np.array([group[e] for e in episodes])
    return [labels == k for k in range(min(folds, len(ids)))]


def importance_matrix(latents: np.ndarray, sources: np.ndarray, episodes: np.ndarray,
                      n_estimators: int = 50, seed: int = 0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(L, K) importances of the latents for predicting each factor with gradient-boosted
    trees, averaged over the `episode_folds` fits, and each factor's held-out score over
    all held-out predictions, (K,): 1 - MSE / Var(factor), at least 0."""
    from sklearn.ensemble import GradientBoostingRegressor

    _check(latents, sources, 10)
    folds = episode_folds(episodes)
    z = np.asarray(latents, np.float64)
    importance = np.zeros((z.shape[1], sources.shape[1]))
    r2 = np.zeros(sources.shape[1])
    for j in range(sources.shape[1]):
        y = np.asarray(sources[:, j], np.float64)
        predicted = np.empty_like(y)
        for test in folds:
            model = GradientBoostingRegressor(n_estimators=n_estimators, max_depth=3,
                                              random_state=seed)
            model.fit(z[~test], y[~test])
            importance[:, j] += model.feature_importances_ / len(folds)
            predicted[test] = model.predict(z[test])
        # Relative to the factor's variance over all frames (one held-out episode with
        # little spread would blow its own variance's ratio up).
        r2[j] = max(0.0, 1.0 - ((predicted - y) ** 2).mean() / y.var())
    return importance, r2


def physical_factors(names: list[str], states: np.ndarray, episodes: np.ndarray
                     ) -> tuple[list[str], np.ndarray]:
    """One factor per physical degree of freedom: each hinge's "NAME cos" and "NAME sin"
    become "NAME angle" (atan2, unwrapped within each episode, so that it does not jump
    by 2 pi where the pole passes straight down); every other variable is kept as it is.
    (The linear state probe reads the raw state: cos and sin are what a linear map of
    pixels can give.)"""
    states = np.asarray(states, np.float64)
    episodes = np.asarray(episodes)
    out_names, columns = [], []
    for j, name in enumerate(names):
        if name.endswith(" sin") and f"{name[:-4]} cos" in names:
            continue  # taken with its cos
        if name.endswith(" cos") and f"{name[:-4]} sin" in names:
            angle = np.arctan2(states[:, names.index(f"{name[:-4]} sin")], states[:, j])
            for e in np.unique(episodes):
                at = episodes == e
                angle[at] = np.unwrap(angle[at])
            out_names.append(f"{name[:-4]} angle")
            columns.append(angle)
        else:
            out_names.append(name)
            columns.append(states[:, j])
    return out_names, np.stack(columns, 1)


# A factor varying by less than this fraction of max(1, |its mean|) is constant here.
CONSTANT_RELATIVE_STD = 1e-6


def _varying(sources: np.ndarray) -> np.ndarray:
    scale = np.maximum(1.0, np.abs(sources.mean(0)))
    return sources.std(0) > CONSTANT_RELATIVE_STD * scale


def _check_finite(values: np.ndarray, what: str, names: list[str] | None = None) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        frame, column = map(int, np.argwhere(bad)[0])
        label = names[column] if names is not None else f"column {column}"
        raise AldaError(f"{what} hold {int(bad.sum())} NaN or infinite values (the first at "
                        f"frame {frame}, {label}); the metrics need finite numbers")


# The scores `Disentanglement.row` gives, in the order the CSVs write them.
METRICS = ("mig", "dci_disentanglement", "dci_completeness", "dci_informativeness", "sap")


@dataclass
class Disentanglement:
    """The scores of one set of latents against one set of factors."""

    mig: float
    dci_disentanglement: float
    dci_completeness: float
    dci_informativeness: float
    sap: float
    importance: np.ndarray  # (L, K) DCI importances
    sources: list[str]  # the factors scored (those that vary in the data)
    dropped: list[str]  # factors constant over the data, left out
    frames: int = 0  # the frames scored: MIG and DCI depend on how many (docs/analysis.md)
    episodes: int = 0  # the episodes they come from (DCI holds out whole episodes)

    def row(self) -> dict[str, float]:
        return {"mig": self.mig, "dci_disentanglement": self.dci_disentanglement,
                "dci_completeness": self.dci_completeness,
                "dci_informativeness": self.dci_informativeness, "sap": self.sap}


def evaluate(latents: np.ndarray, sources: np.ndarray, episodes: np.ndarray,
             names: list[str] | None = None, bins: int = 20, seed: int = 0
             ) -> Disentanglement:
    """All scores of (N, L) latents against (N, K) factors of frames from `episodes` (N,
    each frame's episode; DCI fits on some episodes and scores on the others, so at least
    two are needed). Factors that do not vary in the data (module docstring) carry no
    information to capture and are left out (listed in `dropped`); latents that do not
    vary stay in (a dead latent is part of the representation)."""
    latents = np.asarray(latents, np.float64)
    sources = np.asarray(sources, np.float64)
    _check(latents, sources, 10)
    episodes = np.asarray(episodes)
    if episodes.shape != (len(latents),):
        raise AldaError(f"one episode id per frame expected: {len(latents)} frames, "
                        f"episodes of shape {episodes.shape}")
    names = list(names) if names is not None else [f"state_{j}" for j in range(
        sources.shape[1])]
    if len(names) != sources.shape[1]:
        raise AldaError(f"{len(names)} source names for {sources.shape[1]} sources")
    _check_finite(latents, "the latents")
    _check_finite(sources, "the state variables", names)
    varies = _varying(sources)
    if not varies.any():
        raise AldaError("no state variable varies over the collected frames: collect "
                        "more frames (alda analyze --frames)")
    sources = sources[:, varies]
    importance, r2 = importance_matrix(latents, sources, episodes, seed=seed)
    d, c = dci_scores(importance)
    return Disentanglement(
        mig=mig(latents, sources, bins, seed=seed)[0], dci_disentanglement=d,
        dci_completeness=c, dci_informativeness=float(r2.mean()),
        sap=sap(latents, sources)[0], importance=importance,
        sources=[n for n, v in zip(names, varies) if v],
        dropped=[n for n, v in zip(names, varies) if not v], frames=len(latents),
        episodes=len(np.unique(episodes)))


def _check(latents: np.ndarray, sources: np.ndarray, minimum: int) -> None:
    if latents.ndim != 2 or sources.ndim != 2 or len(latents) != len(sources):
        raise AldaError(f"latents (N, L) and sources (N, K) with the same N expected; got "
                        f"{latents.shape} and {sources.shape}")
    if len(latents) < minimum:
        raise AldaError(f"disentanglement metrics need at least {minimum} samples "
                        f"(got {len(latents)})")
