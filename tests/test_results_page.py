"""The results pages say what the committed runs say: every table between
`<!-- begin generated: NAME (alda report) -->` and `<!-- end generated: NAME -->` on
docs/results/README.md and README.md is the table `alda report` writes from the committed
runs today (each comparison's, cartpole-balance and ball_in_cup-catch, regenerated with
the collection's own command line; README's table of every task, regenerated with
scripts/report_every_task.py over both comparisons), and every relative link and image on
the results pages and README names a file of the repository (and, for a `#fragment` into
a Markdown page, one of its headings)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
COMPARISON = RESULTS / "comparison_cartpole"
BALL_IN_CUP = RESULTS / "comparison_ball_in_cup"
EVERY_TASK = RESULTS / "every_task"
RESULTS_PAGE = RESULTS / "README.md"
PAGES = [ROOT / "README.md", RESULTS_PAGE, RESULTS / "reproduce.md",
         RESULTS / "earlier_experiments.md", RESULTS / "comparison_runs.md"]

@pytest.fixture(scope="module")
def pages(load_script):
    """scripts/fill_result_pages.py: the tables a page may quote, and the filling."""
    return load_script("fill_result_pages")


def regenerate(collect, args: list[str]) -> str:
    """report.md as `alda report` writes it today with `args`, the command line
    scripts/collect_comparison.py (`collect`) gives a folder's committed runs."""
    collect.alda(*args)
    return (Path(args[args.index("--out") + 1]) / "report.md").read_text()


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory, load_script) -> str:
    """The cartpole comparison's report: its 21 runs, ALDA against each, no force."""
    collect = load_script("collect_comparison")
    args = collect.report_arguments(COMPARISON, (0.0,),
                                    tmp_path_factory.mktemp("cartpole") / "report")
    assert args[args.index("--versus"):] == [
        "--versus", "alda", "--reference", "no force (mean of 3 seeds)=752.1"]
    assert len([a for a in args if "/cartpole-balance__" in a]) == 21
    return regenerate(collect, args)


@pytest.fixture(scope="module")
def ball_in_cup(tmp_path_factory, load_script) -> str:
    """The ball_in_cup comparison's report over the runs collected so far, as the
    collection writes it (`--constants 0 1`, its published numbers)."""
    collect = load_script("collect_comparison")
    return regenerate(collect, collect.report_arguments(
        BALL_IN_CUP, (0.0, 1.0), tmp_path_factory.mktemp("ball_in_cup") / "report"))


@pytest.fixture(scope="module")
def every_task(tmp_path_factory, load_script) -> str:
    """The report over every comparison as scripts/report_every_task.py writes it today."""
    out = tmp_path_factory.mktemp("every_task") / "report"
    assert load_script("report_every_task").main(
        [str(COMPARISON), str(BALL_IN_CUP), "--out", str(out)]) == 0
    return (out / "report.md").read_text()


def test_the_committed_report_is_what_alda_report_writes(regenerated):
    assert (COMPARISON / "report" / "report.md").read_text() == regenerated


def test_the_committed_ball_in_cup_report_is_what_alda_report_writes(ball_in_cup):
    assert (BALL_IN_CUP / "report" / "report.md").read_text() == ball_in_cup


def test_the_committed_report_of_every_task_is_what_the_script_writes(every_task):
    assert (EVERY_TASK / "report.md").read_text() == every_task


@pytest.mark.parametrize("page, required", [
    (RESULTS_PAGE, {"overview", "retention", "versus", "disentanglement-train",
                    "ball_in_cup-overview", "ball_in_cup-published"}),
    (ROOT / "README.md", {"every-task"}),
])
def test_generated_blocks_equal_the_report(pages, regenerated, ball_in_cup, every_task,
                                           page, required):
    expected = {**pages.expected_blocks(regenerated),
                **pages.expected_blocks(ball_in_cup, "ball_in_cup-"),
                **pages.every_task_blocks(every_task)}
    text = page.read_text()
    blocks = pages.page_blocks(text)
    names = {name for name, _ in blocks}
    assert required <= names, f"{page.name} lacks the generated blocks {required - names}"
    # a begin marker without its end (or a misspelt name) would otherwise go unchecked
    assert text.count("<!-- begin generated:") == len(blocks)
    for name, body in blocks:
        assert name in expected, f"{page.name}: no generated table is called {name!r}"
        assert body == expected[name], (
            f"{page.name}: the block {name!r} differs from alda report's table; "
            f"run scripts/fill_result_pages.py")


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out: set[str] = set()
    for line in strip_fences(page.read_text()).splitlines():
        if line.startswith("#"):
            base = slug(line.lstrip("#"))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def strip_fences(text: str) -> str:
    return re.sub(r"^ *```.*?^ *```", "", text, flags=re.S | re.M)


def strip_code(text: str) -> str:
    """The text without code blocks and code spans, where a link is no link."""
    return re.sub(r"`[^`\n]*`", "", strip_fences(text))


LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    assert page.is_file(), page
    broken = []
    for target in LINK.findall(strip_code(page.read_text())):
        if re.match(r"[a-z]+:", target):
            continue  # http(s):, mailto:
        path, _, fragment = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page
        if ROOT not in resolved.parents and resolved != ROOT:
            broken.append(f"{target} (outside the repository)")
        elif not resolved.exists():
            broken.append(f"{target} (no such file)")
        elif fragment and resolved.suffix == ".md" and fragment not in anchors(resolved):
            broken.append(f"{target} (no heading #{fragment})")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


REPORT = """# Report

### cartpole-balance: final return per agent and suite

| agent | n | `train` |
|---|---|---|
| alda | 3 | 900.0 |
"""


def test_filling_replaces_a_stale_block_and_keeps_the_prose(pages):
    page = ("Prose before.\n<!-- begin generated: overview (alda report) -->\n"
            "| agent | n | `train` |\n|---|---|---|\n| alda | 3 | 1.0 |\n"
            "<!-- end generated: overview -->\nProse after.\n")
    blocks = pages.expected_blocks(REPORT)
    assert blocks == {"overview": "| agent | n | `train` |\n|---|---|---|\n| alda | 3 | 900.0 |"}
    new = pages.filled(page, blocks)
    assert new == page.replace("| 1.0 |", "| 900.0 |")
    assert pages.filled(new, blocks) == new


def test_filling_refuses_an_unknown_name_or_an_unmatched_marker(pages):
    blocks = pages.expected_blocks(REPORT)
    unknown = ("<!-- begin generated: overveiw (alda report) -->\n|x|\n"
               "<!-- end generated: overveiw -->\n")
    with pytest.raises(ValueError, match="overveiw.*known: overview"):
        pages.filled(unknown, blocks)
    unmatched = "<!-- begin generated: overview (alda report) -->\n|x|\n"
    with pytest.raises(ValueError, match="no matching end marker"):
        pages.filled(unmatched, blocks)


def test_the_committed_pages_are_filled_from_the_committed_reports(pages):
    assert pages.main(["--check"]) == 0
