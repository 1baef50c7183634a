"""Disentanglement of learned latents against known sources: the simulator's state.

The paper shows disentanglement as pictures because the metrics need the true factors of
variation; in simulation we have them (`PixelDMC.state_variables`). Three standard scores,
each in [0, 1], 1 = every source is captured by its own single latent:

- MIG, the mutual information gap (Chen et al. 2018, "Isolating Sources of Disentanglement
  in Variational Autoencoders", eq. 6): per source, the gap between the two latents that
  share the most information with it, divided by the source's entropy; averaged over
  sources. Latents and sources are discretised into `bins` equal-mass bins (quantiles),
  so the score does not change under a monotone reparametrisation of a latent.
  (disentanglement_lib, Locatello et al. 2019, uses equal-width bins, which penalise a
  latent that is a non-linear but one-to-one function of its source.)
- SAP, the separated attribute predictability (Kumar et al. 2018, "Variational Inference
  of Disentangled Latent Concepts from Unlabeled Observations", section 3): per source,
  the score of every latent is the R^2 of a one-variable linear regression of the source
  on that latent (the paper's choice for continuous factors: the squared correlation);
  the gap between the best two, averaged over sources.
- DCI (Eastwood & Williams 2018, "A Framework for the Quantitative Evaluation of
  Disentangled Representations", section 3): a regressor per source on all latents gives
  an importance matrix R (latents x sources). Disentanglement: each latent's importance
  spread over the sources, 1 - entropy (base: number of sources), weighted by the
  latent's share of the total importance. Completeness: each source's importance spread
  over the latents, 1 - entropy (base: number of latents), averaged over sources.
  Informativeness: how well the regressors predict the sources on held-out data (every
  fifth block of 10 consecutive frames, `held_out_mask`), here 1 - MSE / Var(source)
  clipped at 0, averaged over sources (higher is better; the paper reports the normalised error).
  The regressors are gradient-boosted trees, as in disentanglement_lib's DCI, with
  impurity importances (scikit-learn's `feature_importances_`).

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


def mig(latents: np.ndarray, sources: np.ndarray, bins: int = 20
        ) -> tuple[float, np.ndarray]:
    """MIG and its per-source gaps (K,)."""
    _check(latents, sources, 2)
    mi = mutual_information_matrix(latents, sources, bins)
    h = np.array([_entropy(c) for c in discretize(sources, bins).T])
    top = np.sort(mi, axis=0)[::-1]
    second = top[1] if len(top) > 1 else np.zeros(mi.shape[1])
    gaps = (top[0] - second) / np.maximum(h, 1e-12)
    return float(gaps.mean()), gaps


def sap(latents: np.ndarray, sources: np.ndarray) -> tuple[float, np.ndarray]:
    """SAP and its (L, K) score matrix: R^2 of each source regressed on each latent."""
    _check(latents, sources, 2)
    z = latents - latents.mean(0)
    s = sources - sources.mean(0)
    cov = z.T @ s / len(z)
    var = np.outer((z**2).mean(0), (s**2).mean(0))
    scores = np.where(var > 1e-12, cov**2 / np.maximum(var, 1e-24), 0.0)
    top = np.sort(scores, axis=0)[::-1]
    second = top[1] if len(top) > 1 else np.zeros(scores.shape[1])
    return float((top[0] - second).mean()), scores


def _entropy_rows(p: np.ndarray, base: int) -> np.ndarray:
    """Entropy of each row of a row-stochastic matrix, in the given base."""
    if base < 2:
        return np.zeros(len(p))
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, p * np.log(p), 0.0)
    return -terms.sum(1) / np.log(base)


def dci_scores(importance: np.ndarray) -> tuple[float, float]:
    """Disentanglement and completeness of an (L, K) non-negative importance matrix."""
    r = np.abs(np.asarray(importance, np.float64))
    total = r.sum()
    if total <= 0:
        return 0.0, 0.0
    n_lat, n_src = r.shape
    per_latent = r.sum(1)
    p = r / np.maximum(per_latent[:, None], 1e-12)
    disentanglement = 1.0 - _entropy_rows(p, n_src)
    weights = per_latent / total
    q = (r / np.maximum(r.sum(0, keepdims=True), 1e-12)).T
    completeness = 1.0 - _entropy_rows(q, n_lat)
    return float((weights * disentanglement).sum()), float(completeness.mean())


def held_out_mask(n: int, block: int = 10, every: int = 5) -> np.ndarray:
    """(n,) bool: every `every`-th block of `block` consecutive samples is held out.

    Collected frames are a time series: a random split would put a frame's neighbours in
    the training part (leaking it), and a final held-out stretch can be a state region the
    training part never visited (trees do not extrapolate). Interleaved blocks cover the
    whole trajectory and leak only at block edges."""
    return (np.arange(n) // block) % every == every - 1


def importance_matrix(latents: np.ndarray, sources: np.ndarray, n_estimators: int = 50,
                      seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(L, K) importances of the latents for predicting each source with gradient-boosted
    trees fitted on the training blocks (`held_out_mask`), and each source's held-out
    score on the other blocks, (K,): 1 - MSE / Var(source), at least 0."""
    from sklearn.ensemble import GradientBoostingRegressor

    _check(latents, sources, 10)
    test = held_out_mask(len(latents))
    if test.sum() < 5 or (~test).sum() < 5:
        raise AldaError(f"DCI needs at least 5 held-out and 5 training samples (got "
                        f"{len(latents)})")
    z = np.asarray(latents, np.float64)
    importance = np.zeros((z.shape[1], sources.shape[1]))
    r2 = np.zeros(sources.shape[1])
    for j in range(sources.shape[1]):
        y = np.asarray(sources[:, j], np.float64)
        model = GradientBoostingRegressor(n_estimators=n_estimators, max_depth=3,
                                          random_state=seed)
        model.fit(z[~test], y[~test])
        importance[:, j] = model.feature_importances_
        # The held-out error relative to the source's variance over all samples (a
        # held-out part with little spread would blow its own variance's ratio up).
        mse = ((model.predict(z[test]) - y[test]) ** 2).mean()
        r2[j] = max(0.0, 1.0 - mse / y.var()) if y.var() > 1e-12 else 0.0
    return importance, r2


# The scores `Disentanglement.row` gives, in the order the CSVs write them.
METRICS = ("mig", "dci_disentanglement", "dci_completeness", "dci_informativeness", "sap")


@dataclass
class Disentanglement:
    """The scores of one set of latents against one set of sources."""

    mig: float
    dci_disentanglement: float
    dci_completeness: float
    dci_informativeness: float
    sap: float
    importance: np.ndarray  # (L, K) DCI importances
    sources: list[str]  # the sources scored (those that vary in the data)
    dropped: list[str]  # sources constant over the data, left out

    def row(self) -> dict[str, float]:
        return {"mig": self.mig, "dci_disentanglement": self.dci_disentanglement,
                "dci_completeness": self.dci_completeness,
                "dci_informativeness": self.dci_informativeness, "sap": self.sap}


def evaluate(latents: np.ndarray, sources: np.ndarray, names: list[str] | None = None,
             bins: int = 20, seed: int = 0) -> Disentanglement:
    """All scores of (N, L) latents against (N, K) sources. Sources that do not vary in
    the data carry no information to capture and are left out (listed in `dropped`);
    latents that do not vary stay in (a dead latent is part of the representation)."""
    latents = np.asarray(latents, np.float64)
    sources = np.asarray(sources, np.float64)
    _check(latents, sources, 10)
    names = list(names) if names is not None else [f"state_{j}" for j in range(
        sources.shape[1])]
    if len(names) != sources.shape[1]:
        raise AldaError(f"{len(names)} source names for {sources.shape[1]} sources")
    varies = sources.std(0) > 1e-9
    if not varies.any():
        raise AldaError("no state variable varies over the collected frames: collect "
                        "more frames (alda analyze --frames)")
    sources = sources[:, varies]
    importance, r2 = importance_matrix(latents, sources, seed=seed)
    d, c = dci_scores(importance)
    return Disentanglement(
        mig=mig(latents, sources, bins)[0], dci_disentanglement=d, dci_completeness=c,
        dci_informativeness=float(r2.mean()), sap=sap(latents, sources)[0],
        importance=importance, sources=[n for n, v in zip(names, varies) if v],
        dropped=[n for n, v in zip(names, varies) if not v])


def _check(latents: np.ndarray, sources: np.ndarray, minimum: int) -> None:
    if latents.ndim != 2 or sources.ndim != 2 or len(latents) != len(sources):
        raise AldaError(f"latents (N, L) and sources (N, K) with the same N expected; got "
                        f"{latents.shape} and {sources.shape}")
    if len(latents) < minimum:
        raise AldaError(f"disentanglement metrics need at least {minimum} samples "
                        f"(got {len(latents)})")
