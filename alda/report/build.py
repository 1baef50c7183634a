"""`alda report`: what many runs say together, with honest uncertainty over seeds.

Runs are grouped by task and agent (and any config keys given with `--by`). Everything it
writes is computed from the run directories alone (and the levels given with --reference):

- <task>.png, per task, laid out like the paper's main figure (alda/report/figures.py): a
  panel per evaluation suite, the paper's first (train, color_hard, distracting_cs), for
  each agent the centre over its runs at each environment step every run evaluated (agent
  step x action repeat, so runs of different action repeats line up; agent steps on a
  second axis) with a shaded 95% interval;
- finals.png: each run's final return per suite, each agent's centre and interval beside
  them, and the reference levels; with --versus, forest.png: the difference from each
  agent with its interval, Holm-separated points filled;
- overview.csv and report.md's overview (alda/report/tables.py): each agent's final return
  per suite with its interval and n, and the random policy, the untrained agent and the
  --reference levels beside them; retention.csv: each run's shifted-suite return over its
  train return, and its interval over runs;
- final_returns.csv, versus.csv (with p-values, Holm-adjusted over the family of every
  --versus comparison), disentanglement.csv, and report.md holding every table.

Each agent has one colour in every figure (alda.report.curves.agent_colours). The figures and the
overview draw and give intervals cut at the task's return range ([0, 1000]), report.md
naming each cut (final_returns.csv and overview.csv keep the uncut bounds).

Intervals (`interval`, used by both the table and the figure's bands, so the two agree) are
over runs and always printed with their n and their name:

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

The final return of a group on a suite is taken at the last environment step every run of
the group evaluated on that suite (the table's "at step"), so runs stopped by a time limit at
different steps are compared at one step; each run's own last evaluation and its step are
listed beside it. Step 0 (the untrained agent) does not count as a common step: where the
runs share no evaluated step past it (as for a shifted suite evaluated only at the start and
at each run's end), each run's last evaluation is used and the row says so.

With `--versus AGENT` the report also gives, per suite, that group's final return minus
each other group's with a 95% interval of the difference (`difference`: the two groups'
runs are independent, so the interval is of the difference itself, not two intervals
read for overlap): from 5 runs in both groups the difference of IQMs with a bootstrap that
resamples each group on its own, from 2 runs each the difference of means with Welch's
t-interval, and whether the interval excludes 0 (versus.csv and report.md).

The disentanglement table gives each metric's mean and sample std over the runs that have a
number for it (cells of "n/a", "nan" or other non-numbers are skipped and n is counted per
metric) and, where the CSVs have a `frames` column, the frame counts (min-max), on which
MIG's estimate depends.

Nothing is taken on trust: every eval.csv row is checked as it is read (`read_evals`: its
field count, a finite return inside the task's `return_range`, a whole step, no
(step, suite, policy) twice), a run directory given twice or two that are one run (a
symlink, a copy: `check_distinct`) are refused, and every file is written through a
temporary file renamed into place (`write_atomic`), so a full disk leaves no 0-byte or
half-written file; each as one AldaError naming the file, line or folder.
"""

from __future__ import annotations

import csv
import errno
import io
import math
import os
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from alda.analysis.disentanglement import METRICS
from alda.config import load_yaml, yaml_problem
from alda.errors import AldaError

CONFIDENCE = 0.95
MIN_BOOTSTRAP = 5  # fewer runs than this get a t-interval of the mean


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


@dataclass
class Run:
    """One run directory as the report reads it."""

    path: Path
    task: str
    agent: str  # the group label: agent name plus any --by keys
    seed: int
    action_repeat: int
    evals: dict[str, dict[int, float]]  # suite -> agent step -> mean return
    random: dict[str, float]  # suite -> the random policy's return
    disentanglement: list[dict[str, str]] = field(default_factory=list)
    identity: list[tuple[Any, ...]] = field(default_factory=list)  # see `run_identity`

    def final(self, suite: str) -> tuple[int, float] | None:
        points = self.evals.get(suite)
        if not points:
            return None
        step = max(points)
        return step, points[step]

    def env_evals(self, suite: str) -> dict[int, float]:
        """Environment step (agent step x action repeat) -> return on `suite`."""
        return {step * self.action_repeat: v for step, v in self.evals.get(suite, {}).items()}


def _lookup(config: dict[str, Any], key: str) -> Any:
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise AldaError(f"--by {key}: not a key of this run's config.yaml")
        node = node[part]
    return node


def agent_label(config: dict[str, Any]) -> str:
    """A run's group name: its agent's `report_label` of the config (SVEA names its
    augmentation), or the agent's name where its class cannot be imported here."""
    from alda.agents import agent_class

    name = str(config.get("agent_name", "alda"))
    try:
        return agent_class(name).report_label(config.get("agent") or {})
    except AldaError:  # an outside agent not installed where the report is made
        return name


def return_range(task: str) -> tuple[float, float]:
    """(lowest, highest) evaluation return a run of `task` can log: every dm_control
    suite task rewards each simulator step with a number in [0, 1], and an episode is
    `EPISODE_SIM_STEPS` (1000) simulator steps whatever the action repeat (alda/envs/dmc.py),
    so an episode's return, and a mean of them, lies in [0, 1000]."""
    from alda.envs.dmc import EPISODE_SIM_STEPS

    return 0.0, float(EPISODE_SIM_STEPS)


# Float noise allowed past `return_range`'s ends (eval.csv keeps 6 significant digits).
RETURN_SLACK = 1e-6
EVAL_COLUMNS = ("step", "suite", "return_mean")  # what the report needs of eval.csv


def _finite(cell: str) -> float | None:
    try:
        value = float(cell)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def read_evals(path: Path, task: str) -> tuple[dict[str, dict[int, float]], dict[str, float]]:
    """The agent's returns (suite -> agent step -> mean return) and the random policy's
    (suite -> return) from RUN/eval.csv, every row checked: one AldaError naming the file,
    the line and the cell for a row whose field count differs from the header's (a row
    cut off when the run was killed mid-write is one), a step that is not a whole number
    >= 0, an empty suite, a return that is not a finite number or lies outside the task's
    `return_range`, or a (step, suite, policy) logged twice. An empty file or a header
    alone is a run with no evaluation yet."""
    file = path / "eval.csv"
    lo, hi = return_range(task)
    slack = RETURN_SLACK * (hi - lo)
    evals: dict[str, dict[int, float]] = defaultdict(dict)
    random: dict[str, float] = {}
    seen: dict[tuple[int, str, str], int] = {}
    try:
        with open(file, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                return {}, {}
            missing = [c for c in EVAL_COLUMNS if c not in header]
            if missing:
                raise AldaError(f"{file} line 1: the header {','.join(header)!r} has no "
                                f"{', '.join(missing)} column; it is not an eval.csv that "
                                "alda train wrote")
            col = {name: i for i, name in enumerate(header)}
            for cells in reader:
                line = reader.line_num
                if not cells:  # a blank line holds nothing
                    continue
                where = f"{file} line {line}"
                if len(cells) != len(header):
                    raise AldaError(
                        f"{where}: {len(cells)} fields where the header has {len(header)} "
                        f"({','.join(cells)!r}): a row cut off (the run killed while "
                        "writing it?) or garbled; repair or delete that line")
                step_cell = cells[col["step"]]
                step_value = _finite(step_cell)
                if step_value is None or step_value < 0 or step_value != int(step_value):
                    raise AldaError(f"{where}: step {step_cell!r} is not a whole number "
                                    ">= 0")
                step = int(step_value)
                suite = cells[col["suite"]]
                if not suite:
                    raise AldaError(f"{where}: the suite is empty")
                policy = cells[col["policy"]] if "policy" in col else "agent"
                ret_cell = cells[col["return_mean"]]
                value = _finite(ret_cell)
                if value is None:
                    raise AldaError(f"{where}: return {ret_cell!r} is not a finite number")
                if not lo - slack <= value <= hi + slack:
                    raise AldaError(
                        f"{where}: return {ret_cell!r} lies outside [{lo:g}, {hi:g}], the "
                        f"returns {task} can give (rewards in [0, 1] per simulator step, "
                        f"{hi:g} simulator steps an episode)")
                key = (step, suite, policy)
                if key in seen:
                    raise AldaError(
                        f"{where}: step {step}, suite {suite}, policy {policy or 'agent'} "
                        f"is logged twice (first at line {seen[key]}): which return "
                        "counts is not clear; delete one of the two lines")
                seen[key] = line
                if policy == "random":
                    random[suite] = value
                else:
                    evals[suite][step] = value
    except csv.Error as exc:
        raise AldaError(f"{file}: not a readable CSV ({exc})") from None
    except OSError as exc:
        raise AldaError(f"cannot read {file}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise AldaError(f"{file}: not text ({exc.reason})") from None
    return dict(evals), random


def load_run(path: str | Path, by: list[str] | None = None) -> Run:
    path = Path(path)
    if not (path / "eval.csv").is_file():
        raise AldaError(f"{path} is not a run directory: it has no eval.csv (a run writes "
                        "it at its first evaluation)")
    if not (path / "config.yaml").is_file():
        raise AldaError(f"{path} has no config.yaml: the report reads each run's task and "
                        "agent from it")
    try:
        config = load_yaml((path / "config.yaml").read_text(), str(path / "config.yaml")) or {}
    except yaml.YAMLError as exc:  # aliases and values Python cannot hold: AldaError already
        raise AldaError(f"{path}: cannot read its config.yaml ({yaml_problem(exc)})") from None
    if not isinstance(config, dict):
        raise AldaError(f"{path}/config.yaml is not a mapping of config sections")
    env = config.get("env") or {}
    task = str(env.get("task", "?"))
    evals, random = read_evals(path, task)
    agent = agent_label(config)
    for key in by or []:
        agent += f" {key.split('.')[-1]}={_lookup(config, key)}"
    dis = []
    if (path / "analysis" / "disentanglement.csv").is_file():
        with open(path / "analysis" / "disentanglement.csv", newline="") as f:
            dis = list(csv.DictReader(f))
    try:
        seed = int((config.get("train") or {}).get("seed", 0))
        action_repeat = int(env.get("action_repeat") or 1)
    except (TypeError, ValueError) as exc:
        raise AldaError(f"{path}/config.yaml: train.seed and env.action_repeat must be "
                        f"whole numbers ({exc})") from None
    return Run(path=path, task=task, agent=agent, seed=seed, action_repeat=action_repeat,
               evals=evals, random=random, disentanglement=dis,
               identity=run_identity(path, config, task, seed, bool(evals or random)))


def run_identity(path: Path, config: dict[str, Any], task: str, seed: int,
                 evaluated: bool = True) -> list[tuple[Any, ...]]:
    """What makes two run directories one run, beside being one place on disk: the same
    task, agent and seed with a byte-identical eval.csv holding an evaluation (a copy;
    `evaluated` false: none yet, and two fresh runs are not told apart by it), or with
    the same start in meta.json (its `started` time, host and command: a copy, or a copy
    trained on further)."""
    import hashlib

    from alda.run.directory import read_metadata

    who = (task, str(config.get("agent_name", "alda")), seed)
    out: list[tuple[Any, ...]] = []
    if evaluated:
        digest = hashlib.sha256((path / "eval.csv").read_bytes()).hexdigest()
        out.append(("identical eval.csv", *who, digest))
    meta = read_metadata(path)
    if meta.get("started"):
        out.append((f"meta.json: both started {meta['started']}", *who, str(meta["started"]),
                    str(meta.get("host")), str(meta.get("command"))))
    return out


def check_distinct(runs: list[Run]) -> None:
    """Each run once: a run directory given twice (also through a symlink, or as a sweep
    root and a run inside it) or two directories that are one run (`run_identity`: a
    copy) would count as two seeds; one AldaError naming both paths."""
    places: dict[Path, Run] = {}
    same: dict[tuple[Any, ...], Run] = {}
    for r in runs:
        place = r.path.resolve()
        if place in places:
            raise AldaError(f"{places[place].path} and {r.path} are one run directory "
                            f"({place}) given twice: a run counts once, as one seed; give "
                            "it once")
        places[place] = r
        for key in r.identity:
            if key in same:
                raise AldaError(
                    f"{same[key].path} and {r.path} are one run (task {r.task}, agent "
                    f"{key[2]}, seed {r.seed}, {key[0]}): a copy of a run is not another "
                    "seed; give one of them")
            same[key] = r


def find_runs(paths: list[str | Path]) -> list[Path]:
    """The run directories named, or found one level below a directory that is not one
    itself (a sweep's root)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if (p / "eval.csv").is_file() or not p.is_dir():
            found.append(p)
            continue
        inside = sorted(q for q in p.iterdir() if (q / "eval.csv").is_file())
        found += inside or [p]  # none inside: load_run names what is missing
    return found


def group(runs: list[Run]) -> dict[str, dict[str, list[Run]]]:
    """task -> agent -> runs (in seed order)."""
    out: dict[str, dict[str, list[Run]]] = defaultdict(lambda: defaultdict(list))
    for r in sorted(runs, key=lambda r: (r.task, r.agent, r.seed, str(r.path))):
        out[r.task][r.agent].append(r)
    return {t: dict(a) for t, a in out.items()}


# The paper's suites first (its main figure: train, color_hard, distracting_cs), then the
# others the project evaluates.
SUITE_ORDER = ("train", "color_hard", "distracting_cs", "color_easy", "video_easy",
               "video_hard")


def suites_of(runs: list[Run]) -> list[str]:
    """The suites these runs evaluated the agent on, in SUITE_ORDER, any others after it
    in name order."""
    order = list(SUITE_ORDER)
    seen = {s for r in runs for s in r.evals}
    return [s for s in order if s in seen] + sorted(seen - set(order))


def on_suite(runs: list[Run], suite: str) -> list[Run]:
    """The runs that evaluated the agent on `suite` at all."""
    return [r for r in runs if r.evals.get(suite)]


def curve(runs: list[Run], suite: str, reps: int = 2000, seed: int = 0
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str]:
    """Environment steps (agent step x action repeat, so runs of different action repeats
    line up) at which every run that evaluated `suite` did, and there `interval` over those
    runs: its centre, lower and upper bounds, and its label (n is the same at every step)."""
    runs = on_suite(runs, suite)
    by_env_step = [r.env_evals(suite) for r in runs]
    common = sorted(set.intersection(*(set(e) for e in by_env_step))) if runs else []
    centre, lo, hi = [], [], []
    for step in common:
        c, a, b, _ = interval([e[step] for e in by_env_step], reps, seed)
        centre.append(c)
        lo.append(a)
        hi.append(b)
    return (np.array(common), np.array(centre), np.array(lo), np.array(hi),
            interval_label(len(runs)))


def finals_past(runs: list[Run], suite: str, last_common: int) -> list[tuple[int, float]]:
    """(environment step, return) of each run's last evaluation on `suite` that lies past
    `last_common`, the curve's last common step: runs stopped by a time limit end at
    different steps, so their last evaluations are drawn one by one."""
    out = []
    for r in runs:
        final = r.final(suite)
        if final is not None and final[0] * r.action_repeat > last_common:
            out.append((final[0] * r.action_repeat, final[1]))
    return out


def random_return(run: Run, suite: str) -> float | None:
    """The random policy's return: it does not look at the pixels, so a run evaluates it
    once, on its first suite, and it stands for every suite (alda/evaluate.py)."""
    if suite in run.random:
        return run.random[suite]
    return next(iter(run.random.values()), None)


NO_COMMON_STEP = "no common step: each run's last"


def final_table(groups: dict[str, dict[str, list[Run]]], reps: int = 2000, seed: int = 0
                ) -> list[dict[str, Any]]:
    """A row per task, agent and suite, over the runs that evaluated the suite: their
    returns at the last environment step past 0 all of them evaluated (`at_step`; None where
    they share none, and then each run's last evaluation), `interval` of those returns (centre,
    low, high, label), IQM, mean and sample std, and each run's own last evaluation and its
    environment step."""
    rows = []
    for task, agents in groups.items():
        for agent, runs in agents.items():
            for suite in suites_of(runs):
                suite_runs = on_suite(runs, suite)
                if not suite_runs:
                    continue
                by_env_step = [r.env_evals(suite) for r in suite_runs]
                last_steps = [max(e) for e in by_env_step]
                last_returns = [e[s] for e, s in zip(by_env_step, last_steps)]
                # Step 0 is the untrained agent, not a final: a shifted suite evaluated
                # only at the start and at each run's end shares nothing past it.
                common = set.intersection(*(set(e) for e in by_env_step)) - {0}
                at_step = max(common) if common else None
                if at_step is not None:
                    values, steps = [e[at_step] for e in by_env_step], [at_step] * len(by_env_step)
                else:
                    values, steps = last_returns, last_steps
                centre, lo, hi, label = interval(values, reps, seed)
                n = len(values)
                rows.append({"task": task, "agent": agent, "suite": suite, "runs": n,
                             "n": n, "at_step": at_step, "centre": centre_name(n),
                             "value": centre, "low": lo, "high": hi, "interval": label,
                             "iqm": iqm(np.array(values)),
                             "mean": float(np.mean(values)), "std": sample_std(values),
                             "values": [float(v) for v in values],
                             "finals": [round(float(v), 1) for v in values], "steps": steps,
                             "last_returns": [round(float(v), 1) for v in last_returns],
                             "last_steps": last_steps,
                             "paths": [str(r.path) for r in suite_runs]})
    return rows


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


HOLM_LEVEL = 0.05  # family-wise error rate of the --versus comparisons


def versus_table(finals: list[dict[str, Any]], versus: str, reps: int = 2000,
                 seed: int = 0) -> list[dict[str, Any]]:
    """Per task and suite, `versus`'s final return minus each other agent's (`final_table`
    rows: each group's returns at its own "at step"), `difference`'s centre, interval and
    label, and `separation` of the interval; `difference_p`'s p-value and test, and over
    the family of every row with a test (all tasks, suites and agents) its `holm`-adjusted
    p-value and what it separates at HOLM_LEVEL (`separation_holm`)."""
    by_key = {(r["task"], r["suite"], r["agent"]): r for r in finals}
    rows = []
    for r in finals:
        mine = by_key.get((r["task"], r["suite"], versus))
        if r["agent"] == versus or mine is None:
            continue
        centre, lo, hi, label = difference(mine["values"], r["values"], reps, seed)
        # The statistic the difference is of: IQMs only where both groups have 5 runs.
        stat = "iqm" if min(mine["n"], r["n"]) >= MIN_BOOTSTRAP else "mean"
        rows.append({"task": r["task"], "suite": r["suite"], "versus": versus,
                     "agent": r["agent"], "n_versus": mine["n"], "n_agent": r["n"],
                     "at_step_versus": mine["at_step"], "at_step_agent": r["at_step"],
                     "versus_value": mine[stat], "agent_value": r[stat],
                     "statistic": stat.upper() if stat == "iqm" else stat,
                     "value": centre, "low": lo, "high": hi, "interval": label,
                     "separation": separation(lo, hi),
                     **dict(zip(("p", "p_test"),
                                difference_p(mine["values"], r["values"], reps, seed)))})
    family = sum(math.isfinite(r["p"]) for r in rows)
    for r, adjusted in zip(rows, holm([r["p"] for r in rows])):
        r["p_holm"] = adjusted
        r["family"] = family
        if not math.isfinite(adjusted):
            r["separation_holm"] = "no test"
        elif adjusted >= HOLM_LEVEL:
            r["separation_holm"] = "not separated"
        else:
            r["separation_holm"] = "above" if r["value"] > 0 else "below"
    return rows


def check_versus(groups: dict[str, dict[str, list[Run]]], versus: str) -> None:
    """`--versus` names a group some task has; else one error listing the groups."""
    names = sorted({a for agents in groups.values() for a in agents})
    if versus not in names:
        raise AldaError(f"--versus {versus}: no group of that name among these runs; the "
                        f"groups are: {', '.join(names)}")


def number(cell: Any) -> float | None:
    """A finite float from a CSV cell, or None ("n/a", "nan", empty, any other text)."""
    try:
        value = float(cell)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def disentanglement_table(groups: dict[str, dict[str, list[Run]]]) -> list[dict[str, Any]]:
    """Per task, agent, suite and latent kind, over the runs that have
    analysis/disentanglement.csv: the number of runs, and for each metric the mean, the
    sample std (nan for one value) and the number of runs with a number for it (`<m>_std`,
    `<m>_n`); with a `frames` column, the frame counts' range (`frames_min`, `frames_max`,
    else None)."""
    rows = []
    for task, agents in groups.items():
        for agent, runs in agents.items():
            acc: dict[tuple[str, str], list[tuple[Run, dict[str, str]]]] = defaultdict(list)
            for r in runs:
                for row in r.disentanglement:
                    acc[(row.get("suite") or "?", row.get("latents") or "?")].append((r, row))
            for (suite, kind), items in acc.items():
                out: dict[str, Any] = {"task": task, "agent": agent, "suite": suite,
                                       "latents": kind,
                                       "runs": len({str(r.path) for r, _ in items})}
                for m in METRICS:
                    values = [v for v in (number(row.get(m)) for _, row in items)
                              if v is not None]
                    out[m] = float(np.mean(values)) if values else float("nan")
                    out[f"{m}_std"] = sample_std(values)
                    out[f"{m}_n"] = len(values)
                frames = [v for v in (number(row.get("frames")) for _, row in items)
                          if v is not None]
                out["frames_min"] = int(min(frames)) if frames else None
                out["frames_max"] = int(max(frames)) if frames else None
                out["paths"] = sorted({str(r.path) for r, _ in items})
                rows.append(out)
    return rows


def parse_reference(text: str) -> tuple[str, float]:
    """`LABEL=VALUE` (alda report --reference) as (label, value): a return level that the
    runs do not evaluate themselves, such as a constant action's, drawn in every panel."""
    label, sep, value = text.rpartition("=")
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not sep or not label.strip() or not math.isfinite(number):
        raise AldaError(f"--reference {text!r}: expected LABEL=VALUE with a finite number, "
                        "e.g. --reference 'no force=752.1'")
    return label.strip(), number


def write_atomic(path: Path, write: Callable[[Path], Any]) -> None:
    """`write(tmp)` a temporary file beside `path`, then rename it to `path` (atomic on one
    file system): a write that fails (a full disk) leaves no 0-byte or half-written file,
    and a `path` that was there stays as it was. An OSError becomes one AldaError naming
    the output folder."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise output_error(path.parent, exc, path) from None
        raise


def output_error(out: Path, exc: OSError, path: Path | None = None) -> AldaError:
    """A failed write into the report's folder `out` as one line saying what to do."""
    at = f" (writing {path.name})" if path is not None else ""
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        why = "the disk is full; free some space or give an --out on another disk"
    elif exc.errno == errno.EROFS:
        why = "it is on a read-only file system; give an --out in a writable place"
    else:
        why = f"{exc.strerror or exc}; give an --out in a writable place"
    return AldaError(f"cannot write the report into {out}{at}: {why} (no half-written file "
                     "is left there; files it already held may be of an earlier report)")


def write_text(path: Path, text: str) -> None:
    """`text` to `path` through `write_atomic`."""
    write_atomic(path, lambda tmp: tmp.write_text(text, newline=""))


def _cell(value: float | None, digits: int = 1) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _final_cell(r: dict[str, Any]) -> str:
    """`interval` as the table prints it: the centre named, its bounds where it has some,
    and at n = 4 the IQM beside the mean the interval is of."""
    text = f"{r['centre']} {r['value']:.1f}"
    if r["n"] >= 2:
        text += f" [{r['low']:.1f}, {r['high']:.1f}]"
    if r["n"] == 4:
        text += f" (IQM {r['iqm']:.1f}; the interval is of the mean)"
    return text


def _frames(r: dict[str, Any]) -> str:
    if r["frames_min"] is None:
        return "n/a"
    if r["frames_min"] == r["frames_max"]:
        return str(r["frames_min"])
    return f"{r['frames_min']}-{r['frames_max']}"


def _metric_cell(r: dict[str, Any], m: str) -> str:
    text = f"{_cell(r[m], 3)} +- {_cell(r[m + '_std'], 3)}"
    if r[f"{m}_n"] != r["runs"]:
        text += f" (n={r[m + '_n']})"
    return text


def report(paths: list[str | Path], out: str | Path, by: list[str] | None = None,
           reps: int = 2000, seed: int = 0, versus: str | None = None,
           references: dict[str, float] | None = None, html: bool = False
           ) -> dict[str, Any]:
    """Write, from the run directories alone: DIR/<task>.png per task (the curves),
    DIR/finals.png (each run's final return and each agent's interval), with `versus` (a
    group's name) DIR/forest.png and DIR/versus.csv (its difference from each other
    group, p-values Holm-adjusted over the family), DIR/overview.csv (final returns with
    the reference rows: random policy, untrained agent, `references`), DIR/retention.csv
    (shifted over train return per run), DIR/final_returns.csv, DIR/disentanglement.csv
    (when any run has one) and DIR/report.md; return the tables. `references` (label ->
    return) are drawn as lines and listed in report.md. `runs` counts the runs the tables
    hold (`loaded` every run directory read). With `html`, also DIR/index.html and a page
    per run (alda/report/html.py; `html` in the result: index.html's path)."""
    from alda.report.curves import agent_colours
    from alda.report.figures import default_highlight, plot_finals, plot_forest, plot_task
    from alda.report.tables import (
        cut_lines,
        overview_table,
        retention_table,
        write_overview,
        write_retention,
    )

    runs = [load_run(p, by) for p in find_runs(paths)]
    if not runs:
        raise AldaError("alda report needs at least one run directory")
    check_distinct(runs)
    groups = group(runs)
    if versus is not None:
        check_versus(groups, versus)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(out, exc) from None
    labels = sorted({a for agents in groups.values() for a in agents})
    colours = agent_colours(labels)  # one colour per agent in every figure
    highlight = default_highlight(labels, versus)
    cuts: list[str] = []
    figures = [plot_task(task, agents, out, reps, seed, references, colours, highlight, cuts)
               for task, agents in groups.items()]
    finals = final_table(groups, reps, seed)
    vs = versus_table(finals, versus, reps, seed) if versus is not None else []
    overview = overview_table(groups, finals, references, reps, seed)
    retention = retention_table(groups, reps, seed)
    if finals:
        figures.append(plot_finals(overview, out, colours, highlight))
    if versus is not None and vs:
        figures.append(plot_forest(vs, out, colours, versus))
    dis = disentanglement_table(groups)
    counted = {p for r in [*finals, *dis] for p in r["paths"]}
    left_out = sorted(r.path.name for r in runs if str(r.path) not in counted)
    _write_final_returns(out / "final_returns.csv", finals)
    write_overview(out / "overview.csv", overview)
    write_retention(out / "retention.csv", retention)
    lines = _intro_lines(len(counted), left_out, reps, seed)
    if references:
        lines += ["Reference levels drawn in every panel as dotted lines (given to alda "
                  "report, not evaluated by these runs): "
                  + "; ".join(f"{k} {v:.1f}" for k, v in references.items()) + ".", ""]
    lines += _headline_lines(groups, overview, retention, vs, versus, highlight,
                             cut_lines(overview, cuts))
    for task in groups:
        lines += _task_lines(task, [r for r in finals if r["task"] == task],
                             [r for r in dis if r["task"] == task],
                             [r for r in vs if r["task"] == task], versus)
    if dis:
        _write_disentanglement(out / "disentanglement.csv", dis)
    if versus is not None:
        _write_versus(out / "versus.csv", vs)
    write_text(out / "report.md", "\n".join(lines))
    page = None
    if html:
        from alda.report.html import write_html

        page = str(write_html(out, runs, groups, lines, colours, highlight))
    return {"runs": len(counted), "loaded": len(runs), "figures": [str(p) for p in figures],
            "final": finals, "disentanglement": dis, "versus": vs, "overview": overview,
            "retention": retention, "html": page}


def _headline_lines(groups: dict[str, dict[str, list[Run]]], overview: list[dict[str, Any]],
                    retention: list[dict[str, Any]], vs: list[dict[str, Any]],
                    versus: str | None, highlight: str | None, cuts: list[str]
                    ) -> list[str]:
    """report.md's headline: per task the overview table (with finals.png) and the
    retention table; with `versus` the rule for reading its comparisons together and
    forest.png; the note of intervals cut at the return range."""
    from alda.report.figures import display_order
    from alda.report.tables import holm_lines, overview_lines, retention_lines

    lines = ["## Headline", ""]
    for task, agents in groups.items():
        order = display_order(list(agents), highlight)
        lines += overview_lines(task, [r for r in overview if r["task"] == task], order)
        lines += retention_lines(task, [r for r in retention if r["task"] == task], order)
    lines += ["![each run's final return per suite, and each agent's interval](finals.png)",
              ""]
    if versus is not None and vs:
        lines += [f"### {versus} against each agent", ""]
        lines += holm_lines(vs, versus)
        lines += [f"![{versus} minus each agent per suite, with its interval](forest.png)",
                  "", "The table of each comparison is in its task's section below "
                  "(versus.csv: every column).", ""]
    return lines + cuts


def _write_final_returns(path: Path, finals: list[dict[str, Any]]) -> None:
    """final_returns.csv: a row of `final_table` per task, agent and suite."""
    with io.StringIO(newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "agent", "suite", "runs", "n", "at_step", "centre", "value",
                    "ci_low", "ci_high", "interval", "iqm", "mean", "std", "final_returns",
                    "final_steps", "last_returns", "last_steps"])
        for r in finals:
            w.writerow([r["task"], r["agent"], r["suite"], r["runs"], r["n"],
                        "" if r["at_step"] is None else r["at_step"], r["centre"],
                        f"{r['value']:.2f}", f"{r['low']:.2f}", f"{r['high']:.2f}",
                        r["interval"], f"{r['iqm']:.2f}", f"{r['mean']:.2f}",
                        f"{r['std']:.2f}", " ".join(map(str, r["finals"])),
                        " ".join(map(str, r["steps"])), " ".join(map(str, r["last_returns"])),
                        " ".join(map(str, r["last_steps"]))])
        write_text(path, f.getvalue())


def _p(p: float) -> str:
    """A p-value as versus.csv and report.md give it: 4 significant digits, "" for none."""
    return "" if not math.isfinite(p) else f"{p:.4g}"


def _step(step: int | None) -> str:
    return "" if step is None else str(step)


def _write_versus(path: Path, vs: list[dict[str, Any]]) -> None:
    """versus.csv: a row of `versus_table` per task, suite and other agent."""
    with io.StringIO(newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "suite", "versus", "agent", "n_versus", "n_agent",
                    "at_step_versus", "at_step_agent", "statistic", "versus_value",
                    "agent_value", "difference", "ci_low", "ci_high",
                    "interval", "separation", "p_value", "p_test", "p_holm", "family",
                    "separation_holm"])
        for r in vs:
            w.writerow([r["task"], r["suite"], r["versus"], r["agent"], r["n_versus"],
                        r["n_agent"], _step(r["at_step_versus"]), _step(r["at_step_agent"]),
                        r["statistic"], f"{r['versus_value']:.2f}",
                        f"{r['agent_value']:.2f}", f"{r['value']:.2f}", f"{r['low']:.2f}",
                        f"{r['high']:.2f}", r["interval"], r["separation"], _p(r["p"]),
                        r["p_test"], _p(r["p_holm"]), r["family"], r["separation_holm"]])
        write_text(path, f.getvalue())


def _write_disentanglement(path: Path, dis: list[dict[str, Any]]) -> None:
    """disentanglement.csv: a row of `disentanglement_table` per task, agent, suite and
    latent kind (its paths left out)."""
    fields = ["task", "agent", "suite", "latents", "runs",
              *(f"{m}{s}" for m in METRICS for s in ("", "_std", "_n")),
              "frames_min", "frames_max"]
    with io.StringIO(newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        for r in dis:
            w.writerow({k: f"{v:.4f}" if isinstance(v, float) else "" if v is None else v
                        for k, v in r.items()})
        write_text(path, f.getvalue())


def _intro_lines(counted: int, left_out: list[str], reps: int, seed: int) -> list[str]:
    """report.md's title, the runs left out, and what the final returns and the intervals
    are."""
    lines = [f"# Report over {counted} runs", ""]
    if left_out:
        lines += [f"Left out, with no agent evaluation or disentanglement numbers: "
                  f"{', '.join(left_out)}.", ""]
    lines += ["Final return (mean action): each group's return on the suite at the last "
              "environment step (agent step x action repeat) that every one of its runs "
              "evaluated there, the column \"at step\"; where the runs share no evaluated "
              "step past 0 (the untrained agent), each run's last evaluation, and the column "
              f"says \"{NO_COMMON_STEP}\". "
              "\"each run (step)\" lists each run's own last evaluation and its environment "
              "step.", "",
              "Intervals are over runs and name their n: with n >= 5 runs the IQM "
              "(interquartile mean) with its 95% percentile bootstrap CI over runs "
              f"({reps} resamples, seed {seed}); with 2 <= n < 5 the mean with its "
              "Student-t 95% interval, mean +- t(0.975, n-1) sd / sqrt(n) (at n = 4 the "
              "IQM, which then drops one run from each end, is given beside it); with n = 1 "
              "no interval. The figures' bands follow the same rule at each step. std: "
              "sample standard deviation (ddof=1), n/a for one run.", ""]
    return lines


def _task_lines(task: str, finals: list[dict[str, Any]], dis: list[dict[str, Any]],
                vs: list[dict[str, Any]] | None = None, versus: str | None = None
                ) -> list[str]:
    """report.md's section of one task: its figure, its final-return table, with `versus`
    its table of differences, and, where its runs have them, its disentanglement table
    (`finals`, `dis` and `vs`: the task's rows)."""
    lines = [f"## {task}", "", f"![{task}]({task}.png)", "",
             "| agent | suite | runs | at step | final return [interval] | interval | "
             "mean +- std | each run (step) |", "|---|---|---|---|---|---|---|---|"]
    for r in finals:
        each = ", ".join(f"{v} ({s})" for v, s in zip(r["last_returns"], r["last_steps"]))
        at = NO_COMMON_STEP if r["at_step"] is None else str(r["at_step"])
        lines.append(f"| {r['agent']} | {r['suite']} | {r['runs']} | {at} | "
                     f"{_final_cell(r)} | {r['interval']} | {r['mean']:.1f} +- "
                     f"{_cell(r['std'])} | {each} |")
    if versus is not None:
        lines += _versus_lines(vs or [], versus)
    if dis:
        lines += _disentanglement_lines(dis)
    lines.append("")
    return lines


def _versus_lines(vs: list[dict[str, Any]], versus: str) -> list[str]:
    """report.md's table of `versus` against each other agent on one task."""
    lines = ["", f"{versus} against each other agent: the difference of the final returns "
             f"above ({versus} minus the agent), with a 95% interval of the difference, the "
             "groups' runs taken as independent: with 5 or more runs in both groups the "
             "difference of IQMs and a percentile bootstrap resampling each group on its "
             "own; else, from 2 runs each, the difference of means and Welch's t-interval "
             "(unequal spreads, Welch-Satterthwaite degrees of freedom); with one run in "
             "either, no interval. \"above\" or \"below\": the interval excludes 0; "
             "\"not separated\": it holds 0. Where the two groups' final steps differ, "
             "both are given. p: the two-sided p-value of the same test (Welch's t-test; "
             "the bootstrap from 5 runs each); Holm p: adjusted over the family of every "
             f"comparison of {versus} in this report, and \"after Holm\" what it separates "
             f"at {HOLM_LEVEL:g} family-wise.", ""]
    if not vs:
        return lines + [f"No other agent shares a suite with {versus} on this task.", ""]
    lines += [f"| suite | agent | {versus} | agent | difference [interval] | interval | "
              "separated | p | Holm p | after Holm |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in vs:
        diff = f"{r['value']:+.1f}"
        if math.isfinite(r["low"]):
            diff += f" [{r['low']:+.1f}, {r['high']:+.1f}]"
        if r["at_step_versus"] != r["at_step_agent"]:
            diff += (f" (at steps {_step(r['at_step_versus']) or 'each last'} and "
                     f"{_step(r['at_step_agent']) or 'each last'})")
        lines.append(f"| {r['suite']} | {r['agent']} | {r['statistic']} "
                     f"{r['versus_value']:.1f} (n={r['n_versus']}) | {r['statistic']} "
                     f"{r['agent_value']:.1f} (n={r['n_agent']}) | {diff} | {r['interval']} | "
                     f"{r['separation']} | {_p(r['p']) or 'n/a'} | "
                     f"{_p(r['p_holm']) or 'n/a'} | {r['separation_holm']} |")
    return lines


def _disentanglement_lines(dis: list[dict[str, Any]]) -> list[str]:
    """report.md's disentanglement table of one task, with a frames column where the runs'
    CSVs have one."""
    frames = any(r["frames_min"] is not None for r in dis)
    lines = ["", "Disentanglement of the runs' last checkpoints against the "
             "simulator's state (alda analyze): mean +- sample std (ddof=1; n/a for "
             "one run) over the runs with analysis/; (n=k) where only k of them "
             "have a number for the metric."
             + (" frames: the frames each run was scored on (min-max); MIG's "
                "estimate depends on it." if frames else ""), "",
             "| agent | suite | latents | runs | MIG | DCI D | DCI C | DCI I | SAP |"
             + (" frames |" if frames else ""),
             "|---|---|---|---|---|---|---|---|---|" + ("---|" if frames else "")]
    for r in dis:
        lines.append(f"| {r['agent']} | {r['suite']} | {r['latents']} | {r['runs']} | "
                     + " | ".join(_metric_cell(r, m) for m in METRICS) + " |"
                     + (f" {_frames(r)} |" if frames else ""))
    return lines


def check_one_task(runs: list[Run]) -> str:
    """The task of runs drawn in one figure; runs of several tasks are refused."""
    tasks = sorted({r.task for r in runs}) or ["?"]
    if len(tasks) > 1:
        raise AldaError("one figure compares runs of one task; these runs are of "
                        f"{', '.join(tasks)} (alda report draws one figure per task)")
    return tasks[0]
