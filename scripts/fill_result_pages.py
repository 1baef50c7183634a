"""Copy the tables `alda report` wrote into the pages that quote them: every block between
`<!-- begin generated: NAME (alda report) -->` and `<!-- end generated: NAME -->` on
README.md and docs/results/README.md gets the table NAME of the committed report.md it
comes from (the cartpole comparison's, the ball_in_cup comparison's with the prefix
`ball_in_cup-`, and the report over every task for README's `every-task`). The prose
around a block is the writer's; the block itself is never typed by hand.

    .venv/bin/python scripts/fill_result_pages.py           # rewrite stale blocks
    .venv/bin/python scripts/fill_result_pages.py --check   # exit 1 if any is stale

Run it after scripts/collect_comparison.py and scripts/report_every_task.py have
rewritten the reports. A block whose name no report gives, or a begin marker without its
end, is an error: the page is left as it was.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
REPORTS = {  # report.md -> the prefix its block names carry on the pages
    RESULTS / "comparison_cartpole" / "report" / "report.md": "",
    RESULTS / "comparison_ball_in_cup" / "report" / "report.md": "ball_in_cup-",
}
EVERY_TASK_REPORT = RESULTS / "every_task" / "report.md"
PAGES = (ROOT / "README.md", RESULTS / "README.md")

BLOCK = re.compile(r"<!-- begin generated: (?P<name>[\w-]+) \(alda report\) -->\n"
                   r"(?P<body>.*?)\n<!-- end generated: (?P=name) -->", re.S)
BEGIN = "<!-- begin generated:"
ZERO_SHOT = ["`train`", "`color_hard`", "`distracting_cs`"]


def tables(markdown: str) -> list[tuple[str, list[str]]]:
    """Each table of a Markdown text (consecutive lines starting with '|') with the last
    heading above it."""
    found: list[tuple[str, list[str]]] = []
    heading, current = "", None
    for line in markdown.splitlines():
        if line.startswith("|"):
            if current is None:
                current = []
                found.append((heading, current))
            current.append(line)
            continue
        current = None
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
    return found


def cells(line: str) -> list[str]:
    """A table row's cells, unstripped, so that joining them gives the row back."""
    return line.strip()[1:-1].split("|")


def columns(table: list[str], keep: list[str], lead: int = 2) -> list[str]:
    """The table with only its first `lead` columns and the columns headed `keep`."""
    header = [c.strip() for c in cells(table[0])]
    index = list(range(lead)) + [header.index(name) for name in keep]
    return ["|" + "|".join(cells(line)[i] for i in index) + "|" for line in table]


def rows_where(table: list[str], column: str, value: str) -> list[str]:
    header = [c.strip() for c in cells(table[0])]
    at = header.index(column)
    return table[:2] + [line for line in table[2:] if cells(line)[at].strip() == value]


def expected_blocks(report_md: str, prefix: str = "") -> dict[str, str]:
    """Every block name a page may use for one comparison (named `prefix` + NAME), and
    the table it must hold, from that comparison's report.md."""
    found = tables(report_md)

    def after(heading_part: str) -> list[str] | None:
        return next((t for h, t in found if heading_part in h), None)

    def headed(start: str) -> list[str] | None:
        return next((t for _, t in found if t[0].startswith(start)), None)

    latents = headed("| agent | suite | latents |")
    blocks = {
        "overview": after("final return per agent and suite"),
        "retention": after("retention"),
        "versus": headed("| suite | agent | alda |"),
        "published": after("against published numbers"),
        "disentanglement-train": latents and rows_where(latents, "suite", "train"),
    }
    return {prefix + name: "\n".join(lines) for name, lines in blocks.items() if lines}


def every_task_blocks(report_md: str) -> dict[str, str]:
    """README's table of every task (task, agent, n and the zero-shot suites) from the
    report over both comparisons."""
    table = next(t for h, t in tables(report_md) if h.startswith("Every task"))
    return {"every-task": "\n".join(columns(table, ZERO_SHOT, lead=3))}


def committed_blocks() -> dict[str, str]:
    """Every block name the pages may use, with its table from the committed reports."""
    blocks: dict[str, str] = {}
    for report, prefix in REPORTS.items():
        blocks.update(expected_blocks(report.read_text(), prefix))
    blocks.update(every_task_blocks(EVERY_TASK_REPORT.read_text()))
    return blocks


def page_blocks(text: str) -> list[tuple[str, str]]:
    """The (name, body) of each generated block of a page."""
    return [(m["name"], m["body"].strip()) for m in BLOCK.finditer(text)]


def filled(text: str, blocks: dict[str, str], page: str = "page") -> str:
    """`text` with each generated block's body replaced by its table from `blocks`.
    Raises ValueError naming the block when a name is unknown or a marker unmatched."""
    found = page_blocks(text)
    if text.count(BEGIN) != len(found):
        raise ValueError(f"{page}: a '{BEGIN} ...' marker has no matching end marker "
                         f"(or a misspelt name); {len(found)} well-formed blocks of "
                         f"{text.count(BEGIN)}")
    unknown = sorted({name for name, _ in found} - set(blocks))
    if unknown:
        raise ValueError(f"{page}: no report gives a table called {', '.join(unknown)}; "
                         f"known: {', '.join(sorted(blocks))}")

    def body(match: re.Match[str]) -> str:
        name = match["name"]
        return (f"<!-- begin generated: {name} (alda report) -->\n{blocks[name]}\n"
                f"<!-- end generated: {name} -->")

    return BLOCK.sub(body, text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="change nothing; exit 1 naming each page with a stale block")
    args = parser.parse_args(argv)
    blocks = committed_blocks()
    stale = []
    for page in PAGES:
        text = page.read_text()
        try:
            new = filled(text, blocks, str(page.relative_to(ROOT)))
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        if new == text:
            continue
        stale.append(page.relative_to(ROOT))
        if not args.check:
            page.write_text(new)
    verb = "stale" if args.check else "rewritten"
    print(f"{verb}: {', '.join(map(str, stale))}" if stale else "every block is current")
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
