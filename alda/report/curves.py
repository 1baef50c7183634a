"""Learning curves as PNG, written beside the CSVs, and the one palette every figure alda
draws takes its agents' colours from (`agent_colours`)."""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

# One colour per agent in every figure the project draws: the report's curves, dot plot
# and forest plot, and each run's curves.png. Keyed by the agent's name (a report group's
# label starts with it: "svea (conv)", "alda beta=100"); grey and black are kept for the
# reference levels (the random policy, the untrained agent, --reference lines).
AGENT_COLOURS = {
    "alda": "#1f77b4",  # blue
    "sac_ae": "#ff7f0e",  # orange
    "darla": "#2ca02c",  # green
    "svea": "#d62728",  # red
    "repo": "#9467bd",  # purple
    "sac": "#8c564b",  # brown
    "qlae": "#e377c2",  # pink
    "bioae": "#bcbd22",  # olive
    "alda_cg": "#17becf",  # cyan
    "alda_framestack": "#393b79",  # navy
}
# For groups no agent's colour is left for: agents from outside the project, and the
# second and later groups of one agent split by `alda report --by`.
SPARE_COLOURS = ("#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94",
                 "#f7b6d2", "#dbdb8d", "#9edae5", "#637939", "#8c6d31", "#843c39",
                 "#7b4173", "#3182bd", "#e6550d", "#31a354")
RANDOM_COLOUR = "grey"  # the random policy's level
UNTRAINED_COLOUR = "dimgrey"  # the untrained agent's
REFERENCE_COLOUR = "black"  # levels given with --reference


def agent_base(label: str) -> str | None:
    """The agent a group label names: the longest AGENT_COLOURS key that is the label or
    starts it followed by a space ("svea (conv)" -> "svea", "alda_cg" -> "alda_cg")."""
    keys = [k for k in AGENT_COLOURS if label == k or label.startswith(k + " ")]
    return max(keys, key=len) if keys else None


def agent_colours(labels: Iterable[str]) -> dict[str, str]:
    """label -> colour for the groups of one figure or report: each agent's own colour
    (AGENT_COLOURS) for the first of its groups in sorted order, a spare colour for the
    others and for agents it does not know, so the same labels always get the same
    colours and no two groups share one (past 16 spares the spares repeat)."""
    out: dict[str, str] = {}
    spare = iter(SPARE_COLOURS * (1 + len(set(labels)) // len(SPARE_COLOURS)))
    taken: set[str] = set()
    rest = []
    for label in sorted(set(labels)):
        base = agent_base(label)
        if base is not None and base not in taken:
            out[label] = AGENT_COLOURS[base]
            taken.add(base)
        else:
            rest.append(label)
    for label in rest:
        out[label] = next(spare)
    return out


def pyplot() -> Any:
    """matplotlib.pyplot on the file-only Agg backend (no display needed): every figure
    alda writes is drawn through this."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _read(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _run_config(run_dir: Path) -> tuple[str, int]:
    """(agent name, action repeat) from RUN/config.yaml; ("alda", 1) where it has none."""
    import yaml

    try:
        config = yaml.safe_load((run_dir / "config.yaml").read_text()) or {}
        env = config.get("env") or {}
        return str(config.get("agent_name", "alda")), int(env.get("action_repeat") or 1)
    except (OSError, yaml.YAMLError, AttributeError, TypeError, ValueError):
        return "alda", 1


# Suites told apart in a one-agent figure by line style and marker, not colour (colour is
# the agent's): the paper's suites first.
SUITE_STYLES = {"train": ("-", "o"), "color_hard": ("--", "s"), "distracting_cs": ("-.", "^"),
                "color_easy": (":", "D"), "video_easy": ((0, (5, 1, 1, 1, 1, 1)), "v"),
                "video_hard": ((0, (1, 1)), "P")}
OTHER_STYLES = (((0, (3, 1, 1, 1)), "X"), ((0, (6, 2)), "*"), ((0, (2, 2)), "h"))


def steps_axis(ax: Any, action_repeat: int, top_label: bool = True) -> None:
    """The x axis in simulator steps (agent steps x action repeat), every figure's one
    step unit, with the agent steps as a second axis on top."""
    ax.set_xlabel(f"simulator steps (= agent steps x action repeat {action_repeat})")
    if action_repeat > 1:
        top = ax.secondary_xaxis("top", functions=(lambda x: x / action_repeat,
                                                   lambda x: x * action_repeat))
        top.tick_params(labelsize=7)
        if top_label:
            top.set_xlabel("agent steps", fontsize=8)


def plot_curves(run_dir: str | Path, out: str | Path | None = None, title: str = "") -> Path:
    """Evaluation return per suite (mean +- std over episodes) and the training metrics
    that show learning: episode return, critic loss, reconstruction PSNR. Everything is
    drawn in the run's agent's colour (`agent_colours`, as in `alda report`'s figures);
    suites are told apart by line style and marker. x: simulator steps, agent steps on
    top."""
    plt = pyplot()

    run_dir = Path(run_dir)
    out = Path(out) if out else run_dir / "curves.png"
    agent, repeat = _run_config(run_dir)
    colour = agent_colours([agent])[agent]
    evals, train = _read(run_dir / "eval.csv"), _read(run_dir / "train.csv")
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5), layout="constrained")
    axes = axes.ravel()
    by_suite: dict[str, list[tuple[float, float, float]]] = defaultdict(list)
    random_policy: dict[str, float] = {}
    for r in evals:
        if r.get("policy", "agent") == "random":
            random_policy[r["suite"]] = float(r["return_mean"])
            continue
        by_suite[r["suite"]].append((float(r["step"]) * repeat, float(r["return_mean"]),
                                     float(r["return_std"])))
    ax = axes[0]
    for i, value in enumerate(random_policy.values()):
        ax.axhline(value, color=RANDOM_COLOUR, linestyle="--", lw=1,
                   label="random policy" if i == 0 else None)
    order = [s for s in SUITE_STYLES if s in by_suite] + sorted(set(by_suite) - set(SUITE_STYLES))
    others = iter(OTHER_STYLES * len(order))
    for suite in order:
        pts = sorted(by_suite[suite])
        x, m, s = zip(*pts)
        ls, marker = SUITE_STYLES.get(suite) or next(others)
        if len(x) > 2:  # a curve, its band
            ax.plot(x, m, color=colour, ls=ls, marker=marker, ms=5,
                    lw=2.2 if suite == "train" else 1.3, label=suite)
            ax.fill_between(x, [a - b for a, b in zip(m, s)], [a + b for a, b in zip(m, s)],
                            color=colour, alpha=0.15 if suite == "train" else 0.06, lw=0)
        else:  # evaluated at the start and the end only: points with their spread
            ax.errorbar(x, m, yerr=s, color=colour, ls="none", marker=marker, ms=5,
                        capsize=3, elinewidth=0.8, label=suite)
    ax.set(title=f"{agent}: evaluation return (mean action; band: +- std over episodes)",
           ylabel="return")
    ax.title.set_fontsize(9)
    steps_axis(ax, repeat)
    if by_suite or random_policy:
        fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", fontsize=8,
                   title="suite", title_fontsize=8)

    def series(key: str) -> tuple[list[float], list[float]]:
        xs, ys = [], []
        for r in train:
            if r.get(key) not in (None, ""):
                xs.append(float(r["step"]) * repeat)
                ys.append(float(r[key]))
        return xs, ys

    for ax, (key, label, unit) in zip(axes[1:], [
            ("episode_return", "training episode return", "return (sampled actions)"),
            ("critic_loss", "critic loss", "mean squared TD error"),
            ("psnr", "reconstruction PSNR", "PSNR (dB)")]):
        x, y = series(key)
        ax.set(title=label, ylabel=unit)
        if not x:  # an agent without this metric (no decoder: no PSNR)
            ax.text(0.5, 0.5, f"not logged by this run (train.csv has no {key})",
                    ha="center", va="center", transform=ax.transAxes, color="grey")
            ax.set(xticks=[], yticks=[])
            continue
        ax.plot(x, y, color=colour)
        steps_axis(ax, repeat)
    if title:
        fig.suptitle(title)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def step_clock(run_dir: str | Path) -> list[tuple[int, float]]:
    """(agent step, training wall-clock seconds) from train.csv's log rows, in step order."""
    rows = _read(Path(run_dir) / "train.csv")
    return sorted((int(float(r["step"])), float(r["elapsed_s"])) for r in rows
                  if r.get("elapsed_s") not in (None, ""))


def eval_points(run_dir: str | Path, suite: str = "train") -> list[tuple[int, float, float]]:
    """(agent step, wall-clock seconds, mean return) of the agent's evaluations on `suite`.

    The wall-clock is the eval row's own `elapsed_s` when it has one, else interpolated
    from train.csv's (step, elapsed_s) log (runs from before eval rows carried it); it
    counts training time across resumes, not the time a run was stopped."""
    import numpy as np

    run_dir = Path(run_dir)
    clock = step_clock(run_dir)
    steps, secs = zip(*clock) if clock else ((), ())
    points = []
    for r in _read(run_dir / "eval.csv"):
        if r["suite"] != suite or r.get("policy", "agent") != "agent":
            continue
        step = int(float(r["step"]))
        if r.get("elapsed_s") not in (None, ""):
            elapsed = float(r["elapsed_s"])
        else:
            elapsed = float(np.interp(step, [0.0, *steps], [0.0, *secs]))
        points.append((step, elapsed, float(r["return_mean"])))
    return sorted(points)


def seconds_to_step(clock: list[tuple[int, float]], step: int) -> float | None:
    """Training wall-clock at which a run with this `step_clock` passed agent step `step`
    (interpolated between log rows), or None when it never got there: the pace of runs
    that learn alike."""
    import numpy as np

    if not clock or clock[-1][0] < step:
        return None
    steps, secs = zip(*clock)
    return float(np.interp(step, [0, *steps], [0.0, *secs]))


def time_to_level(points: list[tuple[int, float, float]], level: float
                  ) -> tuple[int, float] | None:
    """(step, seconds) of the first evaluation whose return reaches `level`, or None."""
    for step, elapsed, ret in points:
        if ret >= level:
            return step, elapsed
    return None


def comparison_colours(agents: dict[str, str | None]) -> dict[str, str]:
    """label -> colour for `alda compare`'s runs from each run's agent (`agents`: label ->
    agent name, None where unknown): the first run of an agent in label order takes the
    agent's own colour (AGENT_COLOURS, as in every other figure), the others and runs of
    unknown agents a spare one."""
    out: dict[str, str] = {}
    spare = iter(SPARE_COLOURS * (1 + len(agents) // len(SPARE_COLOURS)))
    taken: set[str] = set()
    for label in sorted(agents):
        base = agent_base(agents[label]) if agents[label] else None
        if base is not None and base not in taken:
            out[label] = AGENT_COLOURS[base]
            taken.add(base)
        else:
            out[label] = next(spare)
    return out


def plot_comparison(runs: dict[str, str | Path], out: str | Path, suite: str = "train",
                    title: str = "", colours: dict[str, str] | None = None) -> Path:
    """One suite's evaluation return for several runs, against agent steps and against
    training wall-clock (minutes): how much sooner a faster configuration gets there.
    `colours`: label -> colour (comparison_colours); matplotlib's cycle without."""
    plt = pyplot()

    fig, axes = plt.subplots(1, 3, figsize=(18, 4))
    for label, run_dir in runs.items():
        colour = {"color": colours[label]} if colours and label in colours else {}
        clock = step_clock(run_dir)
        if clock:
            axes[2].plot([c[1] / 60 for c in clock], [c[0] for c in clock], label=label,
                         **colour)
        pts = eval_points(run_dir, suite)
        if not pts:
            continue
        steps, secs, rets = zip(*pts)
        axes[0].plot(steps, rets, marker="o", label=label, **colour)
        axes[1].plot([s / 60 for s in secs], rets, marker="o", label=label, **colour)
    axes[0].set(title=f"evaluation return on {suite}", xlabel="agent step", ylabel="return")
    axes[1].set(title=f"evaluation return on {suite}", xlabel="training wall-clock (min)",
                ylabel="return")
    axes[2].set(title="pace (evaluations included)", xlabel="training wall-clock (min)",
                ylabel="agent step")
    for ax in axes:
        ax.legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
