"""`alda report`: what many runs say together, with honest uncertainty over seeds.

Runs are grouped by task and agent (and any config keys given with `--by`). Per task, one
figure laid out like the paper's main figure: a panel per evaluation suite, for each agent
the mean evaluation return over its runs at each evaluation step with a 95% bootstrap
confidence interval. A markdown table gives each agent's final return per suite (each
run's last evaluation) as the interquartile mean over runs with its 95% interval, and the
runs' disentanglement numbers (analysis/disentanglement.csv) where they have them.

Statistics follow rliable (Agarwal et al. 2021, "Deep RL at the Edge of the Statistical
Precipice"): the IQM is the mean of the middle 50% of runs (scipy's `trim_mean` with 25%
cut from each end, as rliable computes it) and intervals are percentile bootstraps over
runs (rliable's stratified bootstrap reduces to this within one task). rliable itself
builds from source with pinned dependencies that do not install beside this project, so
the same definitions are written here with numpy.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from alda.disentanglement import METRICS
from alda.errors import AldaError


def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean after cutting int(n / 4) values from each end."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(values, np.float64), 0.25))


def bootstrap_ci(values: np.ndarray, statistic: Callable[[np.ndarray], float] = np.mean,
                 reps: int = 2000, confidence: float = 0.95, seed: int = 0
                 ) -> tuple[float, float]:
    """Percentile bootstrap interval of `statistic` over `values` (resampled with
    replacement `reps` times from a generator seeded with `seed`)."""
    values = np.asarray(values, np.float64)
    if len(values) == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(values), size=(reps, len(values)))
    stats = np.array([statistic(values[i]) for i in idx])
    tail = (1.0 - confidence) / 2
    lo, hi = np.quantile(stats, [tail, 1.0 - tail])
    return float(lo), float(hi)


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

    def final(self, suite: str) -> tuple[int, float] | None:
        points = self.evals.get(suite)
        if not points:
            return None
        step = max(points)
        return step, points[step]


def _lookup(config: dict[str, Any], key: str) -> Any:
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise AldaError(f"--by {key}: not a key of this run's config.yaml")
        node = node[part]
    return node


def load_run(path: str | Path, by: list[str] | None = None) -> Run:
    path = Path(path)
    if not (path / "eval.csv").is_file():
        raise AldaError(f"{path} is not a run directory: it has no eval.csv (a run writes "
                        "it at its first evaluation)")
    if not (path / "config.yaml").is_file():
        raise AldaError(f"{path} has no config.yaml: the report reads each run's task and "
                        "agent from it")
    try:
        config = yaml.safe_load((path / "config.yaml").read_text()) or {}
        with open(path / "eval.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        evals: dict[str, dict[int, float]] = defaultdict(dict)
        random: dict[str, float] = {}
        for r in rows:
            if r.get("policy", "agent") == "random":
                random[r["suite"]] = float(r["return_mean"])
            else:
                evals[r["suite"]][int(float(r["step"]))] = float(r["return_mean"])
    except (yaml.YAMLError, KeyError, ValueError) as exc:
        raise AldaError(f"{path}: cannot read its config.yaml or eval.csv ({exc})") from exc
    agent = str(config.get("agent_name", "alda"))
    for key in by or []:
        agent += f" {key.split('.')[-1]}={_lookup(config, key)}"
    dis = []
    if (path / "analysis" / "disentanglement.csv").is_file():
        with open(path / "analysis" / "disentanglement.csv", newline="") as f:
            dis = list(csv.DictReader(f))
    env = config.get("env", {})
    return Run(path=path, task=str(env.get("task", "?")), agent=agent,
               seed=int(config.get("train", {}).get("seed", 0)),
               action_repeat=int(env.get("action_repeat") or 1), evals=dict(evals),
               random=random, disentanglement=dis)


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


def suites_of(runs: list[Run]) -> list[str]:
    order = ["train", "color_easy", "color_hard", "distracting_cs", "video_easy",
             "video_hard"]
    seen = {s for r in runs for s in r.evals}
    return [s for s in order if s in seen] + sorted(seen - set(order))


def curve(runs: list[Run], suite: str, reps: int = 2000, seed: int = 0
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Environment steps (agent step x action repeat, so runs of different action repeats
    line up) at which every run evaluated on `suite`, the mean return over runs there,
    and its 95% bootstrap interval (lower, upper)."""
    by_env_step = [{step * r.action_repeat: v for step, v in r.evals.get(suite, {}).items()}
                   for r in runs]
    common = sorted(set.intersection(*(set(e) for e in by_env_step)))
    mean, lo, hi = [], [], []
    for step in common:
        values = np.array([e[step] for e in by_env_step])
        mean.append(values.mean())
        a, b = bootstrap_ci(values, np.mean, reps, seed=seed)
        lo.append(a)
        hi.append(b)
    return np.array(common), np.array(mean), np.array(lo), np.array(hi)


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


def final_table(groups: dict[str, dict[str, list[Run]]], reps: int = 2000, seed: int = 0
                ) -> list[dict[str, Any]]:
    """A row per task, agent and suite: each run's last evaluation, their IQM with its 95%
    bootstrap interval, mean and standard deviation."""
    rows = []
    for task, agents in groups.items():
        for agent, runs in agents.items():
            for suite in suites_of(runs):
                finals = [r.final(suite) for r in runs]
                values = np.array([f[1] for f in finals if f is not None])
                if not len(values):
                    continue
                lo, hi = bootstrap_ci(values, iqm, reps, seed=seed)
                rows.append({"task": task, "agent": agent, "suite": suite,
                             "runs": len(values), "iqm": iqm(values), "iqm_low": lo,
                             "iqm_high": hi, "mean": float(values.mean()),
                             "std": float(values.std()),
                             "finals": [round(float(v), 1) for v in values],
                             "steps": [f[0] for f in finals if f is not None]})
    return rows


def disentanglement_table(groups: dict[str, dict[str, list[Run]]]) -> list[dict[str, Any]]:
    """Mean over the runs that have analysis/disentanglement.csv, per task, agent, suite
    and latent kind."""
    rows = []
    for task, agents in groups.items():
        for agent, runs in agents.items():
            acc: dict[tuple[str, str], list[dict[str, str]]] = defaultdict(list)
            for r in runs:
                for row in r.disentanglement:
                    acc[(row["suite"], row["latents"])].append(row)
            for (suite, kind), items in acc.items():
                rows.append({"task": task, "agent": agent, "suite": suite, "latents": kind,
                             "runs": len(items),
                             **{m: float(np.mean([float(i[m]) for i in items]))
                                for m in METRICS}})
    return rows


def plot_task(task: str, agents: dict[str, list[Run]], out: Path, reps: int = 2000) -> Path:
    """A panel per suite: each agent's mean return over runs with its 95% interval."""
    from alda.plots import pyplot

    plt = pyplot()

    all_runs = [r for runs in agents.values() for r in runs]
    suites = suites_of(all_runs)
    fig, axes = plt.subplots(1, len(suites), figsize=(4.6 * len(suites), 3.8), squeeze=False,
                             sharey=True)
    for ax, suite in zip(axes[0], suites):
        for agent, runs in agents.items():
            steps, mean, lo, hi = curve(runs, suite, reps)
            if not len(steps):
                continue
            line, = ax.plot(steps, mean, marker="o", ms=3, label=f"{agent} ({len(runs)} runs)")
            ax.fill_between(steps, lo, hi, color=line.get_color(), alpha=0.2)
            finals = finals_past(runs, suite, int(steps[-1]))
            if finals:
                ax.scatter(*zip(*finals), marker="x", s=24, color=line.get_color(),
                           label=f"{agent}: a run's last evaluation, past the common steps")
        randoms = [v for v in (random_return(r, suite) for r in all_runs) if v is not None]
        if randoms:
            ax.axhline(float(np.mean(randoms)), color="grey", ls="--", lw=1,
                       label="random policy")
        ax.set(title=suite, xlabel="environment steps (simulator steps)")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("evaluation return (mean action)")
    axes[0, -1].legend(fontsize=8)
    fig.suptitle(f"{task}: mean over runs, shaded 95% bootstrap confidence interval",
                 fontsize=10)
    fig.tight_layout()
    path = out / f"{task}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def report(paths: list[str | Path], out: str | Path, by: list[str] | None = None,
           reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Write DIR/<task>.png per task, DIR/final_returns.csv, DIR/disentanglement.csv (when
    any run has one) and DIR/report.md; return the tables."""
    runs = [load_run(p, by) for p in find_runs(paths)]
    if not runs:
        raise AldaError("alda report needs at least one run directory")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    groups = group(runs)
    figures = [plot_task(task, agents, out, reps) for task, agents in groups.items()]
    finals = final_table(groups, reps, seed)
    dis = disentanglement_table(groups)
    with open(out / "final_returns.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "agent", "suite", "runs", "iqm", "iqm_ci_low", "iqm_ci_high",
                    "mean", "std", "final_returns", "final_steps"])
        for r in finals:
            w.writerow([r["task"], r["agent"], r["suite"], r["runs"], f"{r['iqm']:.2f}",
                        f"{r['iqm_low']:.2f}", f"{r['iqm_high']:.2f}", f"{r['mean']:.2f}",
                        f"{r['std']:.2f}", " ".join(map(str, r["finals"])),
                        " ".join(map(str, r["steps"]))])
    lines = [f"# Report over {len(runs)} runs", "",
             "Final return: each run's last evaluation (mean action). IQM: interquartile "
             f"mean over runs; interval: 95% percentile bootstrap over runs ({reps} "
             f"resamples, seed {seed}).", ""]
    for task in groups:
        lines += [f"## {task}", "", f"![{task}]({task}.png)", "",
                  "| agent | suite | runs | final return IQM [95% CI] | mean +- std | "
                  "each run (step) |", "|---|---|---|---|---|---|"]
        for r in (r for r in finals if r["task"] == task):
            each = ", ".join(f"{v} ({s})" for v, s in zip(r["finals"], r["steps"]))
            lines.append(f"| {r['agent']} | {r['suite']} | {r['runs']} | {r['iqm']:.1f} "
                         f"[{r['iqm_low']:.1f}, {r['iqm_high']:.1f}] | {r['mean']:.1f} +- "
                         f"{r['std']:.1f} | {each} |")
        task_dis = [r for r in dis if r["task"] == task]
        if task_dis:
            lines += ["", "Disentanglement of the runs' last checkpoints against the "
                      "simulator's state (alda analyze; mean over the runs with "
                      "analysis/):", "",
                      "| agent | suite | latents | runs | MIG | DCI D | DCI C | DCI I | SAP |",
                      "|---|---|---|---|---|---|---|---|---|"]
            for r in task_dis:
                lines.append(f"| {r['agent']} | {r['suite']} | {r['latents']} | {r['runs']} | "
                             + " | ".join(f"{r[m]:.3f}" for m in METRICS) + " |")
        lines.append("")
    if dis:
        with open(out / "disentanglement.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["task", "agent", "suite", "latents", "runs",
                                              *METRICS])
            w.writeheader()
            for r in dis:
                w.writerow({k: f"{v:.4f}" if isinstance(v, float) else v
                            for k, v in r.items()})
    (out / "report.md").write_text("\n".join(lines))
    return {"runs": len(runs), "figures": [str(p) for p in figures], "final": finals,
            "disentanglement": dis}


def check_one_task(runs: list[Run]) -> str:
    """The task of runs drawn in one figure; runs of several tasks are refused."""
    tasks = sorted({r.task for r in runs}) or ["?"]
    if len(tasks) > 1:
        raise AldaError("one figure compares runs of one task; these runs are of "
                        f"{', '.join(tasks)} (alda report draws one figure per task)")
    return tasks[0]
