"""The numbers `alda report` gives with their uncertainty over seeds: a centre and a 95%
interval over runs (`interval`, which the tables and the figures' bands both use, so the two
agree), one group's difference from another (`difference`, `difference_p`, `separation`) and
Holm's adjustment over a family of such comparisons (`holm`).

Intervals are over runs and always printed with their n and their name:

- n >= 5: the IQM with a 95% percentile bootstrap over runs, "95% bootstrap CI, n=N".
  Following rliable (Agarwal et al. 2021, "Deep RL at the Edge of the Statistical
  Precipice"), the IQM is the mean of the middle 50% of runs (scipy's `trim_mean` with 25%
  cut from each end, as rliable computes it), and rliable's stratified bootstrap reduces to
  the percentile bootstrap over runs within one task. rliable itself builds from source with
  pinned dependencies that do not install beside this project, so the same definitions are
  written here with numpy and scipy.
- 2 <= n < 5: the mean with a Student-t interval, mean +- t(0.975, n-1) sd / sqrt(n),
  "95% t-interval of the mean, n=N": a percentile bootstrap over so few runs is no wider
  than their range (at n = 3 it is their range, which holds the mean about three times in
  four). Below n = 4 `trim_mean` cuts nothing, so the IQM is the mean; at n = 4 it drops
  one run from each end, so the table gives that IQM beside the mean and says the interval
  is of the mean.
- n = 1: no interval, "n=1, no interval".

Standard deviations are sample ones (ddof=1): nan ("n/a" in report.md) for one run.

A difference of two groups' returns has a 95% interval of the difference itself (the two
groups' runs are independent, so it is not two intervals read for overlap): from 5 runs in
both groups the difference of IQMs with a bootstrap that resamples each group on its own,
from 2 runs each the difference of means with Welch's t-interval. Its p-value follows the
same rule, so the interval excludes 0 where p < 0.05.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

CONFIDENCE = 0.95
MIN_BOOTSTRAP = 5  # fewer runs than this get a t-interval of the mean
HOLM_LEVEL = 0.05  # family-wise error rate of the --versus comparisons


def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean after cutting int(n / 4) values from each end."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(values, np.float64), 0.25))


def bootstrap_ci(values: np.ndarray, statistic: Callable[[np.ndarray], float] = np.mean,
                 reps: int = 2000, confidence: float = CONFIDENCE, seed: int = 0
                 ) -> tuple[float, float]:
    """Percentile bootstrap interval of `statistic` over `values` (resampled with
    replacement `reps` times from a generator seeded with `seed`)."""
    values = np.asarray(values, np.float64)
    if len(values) == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(values), size=(reps, len(values)))
    if statistic is np.mean:
        stats = values[idx].mean(axis=1)
    elif statistic is iqm:  # the same cut as `iqm`, all resamples at once
        from scipy.stats import trim_mean

        stats = trim_mean(values[idx], 0.25, axis=1)
    else:
        stats = np.array([statistic(values[i]) for i in idx])
    tail = (1.0 - confidence) / 2
    lo, hi = np.quantile(stats, [tail, 1.0 - tail])
    return float(lo), float(hi)


def sample_std(values: Sequence[float] | np.ndarray) -> float:
    """Standard deviation with ddof=1; nan for fewer than two values."""
    values = np.asarray(values, np.float64)
    return float(values.std(ddof=1)) if len(values) >= 2 else float("nan")


def interval_label(n: int) -> str:
    """What `interval` computes for n runs, with n, as report.md and the figures print it."""
    if n >= MIN_BOOTSTRAP:
        return f"95% bootstrap CI, n={n}"
    if n >= 2:
        return f"95% t-interval of the mean, n={n}"
    return f"n={n}, no interval"


def centre_name(n: int) -> str:
    """The statistic `interval` centres on for n runs."""
    return "IQM" if n >= MIN_BOOTSTRAP else "mean"


def interval(values: Sequence[float] | np.ndarray, reps: int = 2000, seed: int = 0
             ) -> tuple[float, float, float, str]:
    """(centre, low, high, label) of `values`, one per run: with n >= 5 the IQM and its 95%
    percentile bootstrap interval (`reps` resamples seeded with `seed`); with 2 <= n < 5 the
    mean and its Student-t 95% interval, mean +- t(0.975, n-1) sd(ddof=1) / sqrt(n); with
    one value that value and no interval (nan bounds)."""
    from scipy.stats import t

    values = np.asarray(values, np.float64)
    n = len(values)
    label = interval_label(n)
    nan = float("nan")
    if n == 0:
        return nan, nan, nan, label
    if n == 1:
        return float(values[0]), nan, nan, label
    if n < MIN_BOOTSTRAP:
        mean = float(values.mean())
        half = float(t.ppf(1 - (1 - CONFIDENCE) / 2, n - 1)) * sample_std(values) / math.sqrt(n)
        return mean, mean - half, mean + half, label
    lo, hi = bootstrap_ci(values, iqm, reps, seed=seed)
    return iqm(values), lo, hi, label


def difference(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
               reps: int = 2000, seed: int = 0) -> tuple[float, float, float, str]:
    """(centre, low, high, label) of group a's returns minus group b's, the two groups'
    runs independent (different agents, each its own seeds):

    - both n >= 5: the difference of the IQMs, with a 95% percentile bootstrap that
      resamples each group on its own (`reps` resamples seeded with `seed`);
    - both n >= 2 and one below 5: the difference of the means, with Welch's t-interval
      (mean_a - mean_b) +- t(0.975, df) se, se^2 = s_a^2 / n_a + s_b^2 / n_b (ddof=1) and
      the Welch-Satterthwaite df; the groups' spreads are not assumed equal;
    - a group of one run: the difference of the values, no interval (nan bounds).
    """
    from scipy.stats import t, trim_mean

    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    na, nb = len(a), len(b)
    nan = float("nan")
    if na == 0 or nb == 0:
        return nan, nan, nan, f"n={na} vs {nb}, no runs"
    if min(na, nb) < 2:
        return float(a.mean() - b.mean()), nan, nan, f"n={na} vs {nb}, no interval"
    if min(na, nb) >= MIN_BOOTSTRAP:
        rng = np.random.default_rng(seed)
        diffs = (trim_mean(a[rng.integers(0, na, size=(reps, na))], 0.25, axis=1)
                 - trim_mean(b[rng.integers(0, nb, size=(reps, nb))], 0.25, axis=1))
        tail = (1.0 - CONFIDENCE) / 2
        lo, hi = np.quantile(diffs, [tail, 1.0 - tail])
        return (iqm(a) - iqm(b), float(lo), float(hi),
                f"difference of IQMs, 95% bootstrap CI, n={na} vs {nb}")
    va, vb = a.var(ddof=1) / na, b.var(ddof=1) / nb
    centre = float(a.mean() - b.mean())
    label = f"difference of means, 95% Welch t-interval, n={na} vs {nb}"
    if va + vb == 0.0:  # both groups constant: nothing to widen the interval
        return centre, centre, centre, label
    df = (va + vb) ** 2 / (va ** 2 / (na - 1) + vb ** 2 / (nb - 1))
    half = float(t.ppf(1 - (1 - CONFIDENCE) / 2, df)) * math.sqrt(va + vb)
    return centre, centre - half, centre + half, label


def separation(low: float, high: float) -> str:
    """What a difference's interval says: "above" or "below" where it excludes 0, "not
    separated" where it holds 0, "no interval" without one."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return "no interval"
    if low > 0:
        return "above"
    if high < 0:
        return "below"
    return "not separated"


def difference_p(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                 reps: int = 2000, seed: int = 0) -> tuple[float, str]:
    """(two-sided p-value, test) of "group a's final return equals group b's", by the
    rule `difference`'s interval follows, so the interval excludes 0 where p < 0.05:

    - both n >= 5: from the same bootstrap resamples of the difference of IQMs,
      p = 2 (k + 1) / (reps + 1), k the resamples on the smaller side of 0, at most 1;
    - both n >= 2 and one below 5: Welch's t-test (t = difference of means / se, the
      Welch-Satterthwaite df); two constant groups: 0 where they differ, else 1;
    - a group of one run: nan, no test."""
    from scipy.stats import trim_mean, ttest_ind

    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    na, nb = len(a), len(b)
    if min(na, nb) < 2:
        return float("nan"), "no test"
    if min(na, nb) >= MIN_BOOTSTRAP:
        rng = np.random.default_rng(seed)  # the draws `difference` makes
        diffs = (trim_mean(a[rng.integers(0, na, size=(reps, na))], 0.25, axis=1)
                 - trim_mean(b[rng.integers(0, nb, size=(reps, nb))], 0.25, axis=1))
        k = min(int(np.sum(diffs <= 0)), int(np.sum(diffs >= 0)))
        return min(1.0, 2 * (k + 1) / (reps + 1)), "bootstrap"
    if a.var(ddof=1) + b.var(ddof=1) == 0.0:
        return (0.0 if a.mean() != b.mean() else 1.0), "Welch t-test"
    return float(ttest_ind(a, b, equal_var=False).pvalue), "Welch t-test"


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm(-Bonferroni) adjusted p-values, in the order given: sorted ascending, the i-th
    smallest (i from 1) of m becomes max over j <= i of min(1, (m - j + 1) p_(j)). A
    comparison is separated at family-wise error 5% where its adjusted p < 0.05. nan (no
    test) stays nan and is not counted in m."""
    tested = [(p, i) for i, p in enumerate(pvalues) if math.isfinite(p)]
    m = len(tested)
    out = [float("nan")] * len(pvalues)
    running = 0.0
    for rank, (p, i) in enumerate(sorted(tested)):
        running = max(running, min(1.0, (m - rank) * p))
        out[i] = running
    return out
