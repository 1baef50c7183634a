"""`alda report --html`: the page escapes every string a run directory holds (a config note
of `<script>alert(1)</script>`, markup in run, agent and suite names, log lines), references
only files inside the output folder by relative paths, and every file it references is
there; and in a real headless Chromium every image loads and the page logs no error."""

from __future__ import annotations

import csv
import re
import shutil
import subprocess
import time
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
import yaml
from PIL import Image

from alda.cli import main
from alda.report.command import report
from alda.report.html import SCRIPT

EVIL = "<script>alert(1)</script>"
ODD_SUITE = "x<y>&z"


def make_run(root: Path, name: str, agent: str, seed: int, note: str = "",
             figures: tuple[str, ...] = ("curves.png",)) -> Path:
    """A run directory: config.yaml (with `note`), eval.csv over two suites (one of them
    named with markup), a console.log, and small PNGs at `figures` (paths in the run)."""
    run = root / name
    run.mkdir(parents=True)
    config = {"agent_name": agent, "note": note, "env": {"task": "cartpole-balance",
              "action_repeat": 8, "train_suite": "train"}, "train": {"seed": seed}}
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    with open(run / "eval.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "suite", "policy", "return_mean", "return_std", "episodes"])
        w.writerow([0, "train", "random", 250.0, 10.0, 10])
        for step in (0, 1000, 2000):
            for suite, base in (("train", 300.0), (ODD_SUITE, 200.0)):
                w.writerow([step, suite, "agent", base + step / 10 + 7 * seed, 5.0, 10])
    (run / "console.log").write_text(f"step 1000 {EVIL}\nstep 2000 done & <b>ok</b>\n")
    for i, rel in enumerate(figures):
        (run / rel).parent.mkdir(parents=True, exist_ok=True)
        Image.new("RGB", (60 + 10 * i, 40), (40 * i % 255, 90, 160)).save(run / rel)
    return run


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """A report with --html over five runs: ALDA (two seeds, one with the hostile note and
    a run name holding markup), SAC+AE (two seeds) and an unknown agent named with markup;
    one run has a cut-off traversals.png and one a PNG that is a link outside: both left
    out."""
    root = tmp_path_factory.mktemp("runs")
    analysis = ("curves.png", "analysis/reconstructions.png", "analysis/traversals.png",
                "analysis/importance.png", "analysis/extra_plot.png")
    runs = [make_run(root, "cartpole__alda__seed1", "alda", 1, note=EVIL, figures=analysis),
            make_run(root, 'cartpole__alda__seed2 <b>&"x', "alda", 2, figures=analysis),
            make_run(root, "cartpole__sac_ae__seed1", "sac_ae", 1,
                     figures=("curves.png", "analysis/reconstructions.png")),
            make_run(root, "cartpole__sac_ae__seed2", "sac_ae", 2,
                     figures=("curves.png", "analysis/reconstructions.png")),
            make_run(root, "cartpole__odd__seed1", "<img src=x onerror=alert(2)>", 1)]
    # A cut-off PNG and a PNG that is a link to a file outside the run: neither is shown.
    data = (runs[2] / "analysis" / "reconstructions.png").read_bytes()
    (runs[2] / "analysis" / "traversals.png").write_bytes(data[: len(data) // 2])
    secret = root / "secret.png"
    Image.new("RGB", (8, 8)).save(secret)
    (runs[3] / "analysis" / "traversals.png").symlink_to(secret)
    out = root / "report"
    main(["report", *map(str, runs), "--out", str(out), "--versus", "alda", "--reps", "50",
          "--html"])
    return out


class Page(HTMLParser):
    """Every tag's attributes, the text of each <script>, and the page's text."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.scripts: list[str] = []
        self.text: list[str] = []
        self._in_script = False

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        self._in_script = tag == "script"
        if self._in_script:
            self.scripts.append("")

    def handle_endtag(self, tag):
        if tag == "script":
            self._in_script = False

    def handle_data(self, data):
        if self._in_script:
            self.scripts[-1] += data
        else:
            self.text.append(data)


def parse(text: str) -> Page:
    p = Page()
    p.feed(text)
    return p


def pages(out: Path) -> list[Path]:
    return [out / "index.html", *sorted((out / "runs").glob("*/index.html"))]


def test_html_escapes_and_links_only_files_inside_the_folder(built):
    out = built.resolve()
    assert len(pages(out)) == 6  # index.html and one page per run
    for path in pages(out):
        raw = path.read_text()
        page = parse(raw)
        # One script, the page's own; no markup from a run became an element.
        assert page.scripts == [SCRIPT], path
        assert not any(t == "img" and "onerror" in a for t, a in page.tags), path
        assert "<b>" not in raw.split("<body>", 1)[1], path
        ids = {a["id"] for _, a in page.tags if a.get("id")}
        for tag, attrs in page.tags:
            for name in ("src", "href"):
                value = attrs.get(name)
                if value is None:
                    continue
                parts = urlsplit(value)
                assert not parts.scheme and not parts.netloc, (path, value)
                if value.startswith("#"):
                    assert value[1:] in ids, (path, value)
                    continue
                assert not value.startswith("/") and "\\" not in value, (path, value)
                target = (path.parent / unquote(parts.path)).resolve()
                assert target.is_relative_to(out), (path, value)
                assert target.is_file(), (path, value)
            if tag == "img":
                Image.open((path.parent / unquote(attrs["src"])).resolve()).load()
    index = (out / "index.html").read_text()
    # The hostile strings render as text: in the runs table and on the run's page.
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in index
    assert "&lt;img src=x onerror=alert(2)&gt;" in index
    assert "x&lt;y&gt;&amp;z" in index  # a suite name in the tables
    assert EVIL in "".join(parse(index).text)
    run_page = (out / "runs" / "cartpole__alda__seed1" / "index.html").read_text()
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in run_page
    assert "step 1000 &lt;script&gt;" in run_page  # a console.log line
    # Every table and figure of the report is on the page.
    for heading in ("final return per agent and suite", "retention", "alda against each agent"):
        assert heading in index
    assert "Holm" in index and "MIG" not in index  # no analysis/disentanglement.csv here
    for figure in ("cartpole-balance.png", "finals.png", "forest.png"):
        assert f'src="{figure}"' in index
    # The run's figures were copied (names made safe), the broken and the linked PNG not.
    copied = sorted(p.relative_to(out).as_posix() for p in (out / "runs").rglob("*.png"))
    odd = "cartpole__alda__seed2__b___x"
    assert copied == sorted(
        [f"runs/{r}/{f}" for r in ("cartpole__alda__seed1", odd) for f in
         ("curves.png", "analysis/reconstructions.png", "analysis/traversals.png",
          "analysis/importance.png", "analysis/extra_plot.png")]
        + [f"runs/cartpole__sac_ae__seed{s}/{f}" for s in (1, 2)
           for f in ("curves.png", "analysis/reconstructions.png")]
        + ["runs/cartpole__odd__seed1/curves.png"])
    # The side-by-side view: a block per figure kind, each agent's figure in one row.
    kinds = re.findall(r'<div data-kind="([^"]+)">', index)
    assert kinds == ["curves", "reconstructions", "traversals", "importance", "extra_plot"]
    recon = index.split('data-kind="reconstructions"')[1].split("data-kind=")[0]
    assert recon.count("<img") == 4 and "sac_ae" in recon


def test_the_folder_moves_whole(built, tmp_path):
    """Copied elsewhere, every page still finds every file it names."""
    moved = tmp_path / "moved"
    shutil.copytree(built, moved)
    for path in pages(moved):
        for tag, attrs in parse(path.read_text()).tags:
            value = attrs.get("src") if tag == "img" else None
            if value:
                assert (path.parent / unquote(value)).is_file(), (path, value)


def chromium() -> str | None:
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser",
                                               "google-chrome")) if p), None)


def dump_dom(browser: str, page: Path, profile: Path) -> tuple[str, list[str]]:
    """The DOM after load (and the page's check) as headless Chromium serialises it, and
    the console messages it logged."""
    cmd = [browser, "--headless=new", "--disable-gpu", "--no-sandbox", "--no-first-run",
           "--disable-extensions", "--disable-background-networking",
           f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
           "--virtual-time-budget=15000", "--dump-dom", page.as_uri()]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    console = [x for x in done.stderr.splitlines() if ":CONSOLE" in x]
    return done.stdout, console


def test_every_page_loads_whole_in_a_real_browser(built, tmp_path):
    browser = chromium()
    if browser is None:
        pytest.skip("no chromium binary on PATH (Debian: apt-get install chromium; .ci/run "
                    "installs it)")
    start = time.monotonic()
    for path in pages(built):
        dom, console = dump_dom(browser, path, tmp_path / "profile")
        page = parse(dom)
        html_attrs = next(a for t, a in page.tags if t == "html")
        imgs = [a for t, a in page.tags if t == "img"]
        assert html_attrs.get("data-checked") == str(len(imgs)), (path, "check did not run")
        assert imgs, path
        broken = [a["src"] for a in imgs if "data-broken" in a]
        assert not broken, (path, broken)
        errors = next(a for t, a in page.tags if t == "pre" and a.get("id") == "errors")
        assert "hidden" in errors, (path, dom.split('id="errors"')[1][:500])
        assert not console, (path, console)
        # The hostile strings stayed text: no script or img element came of them.
        assert len([t for t, _ in page.tags if t == "script"]) == 1, path
        assert not any("onerror" in a for a in imgs), path
        if path.parent.name == "cartpole__alda__seed1":
            assert "&lt;script&gt;alert(1)&lt;/script&gt;" in dom
        if path.name == "index.html" and path.parent == built:
            assert "&lt;script&gt;alert(1)&lt;/script&gt;" in dom
            # The selector's script ran: only the chosen kind is shown.
            shown = [a["data-kind"] for t, a in page.tags
                     if "data-kind" in a and "hidden" not in a]
            assert shown == ["traversals"], shown
    print(f"chromium checked {len(pages(built))} pages in {time.monotonic() - start:.1f}s")


REAL = Path(__file__).resolve().parent.parent / "docs" / "results" / "comparison_cartpole"


@pytest.mark.slow
def test_the_real_cartpole_report_loads_whole(tmp_path):
    """The 21-run comparison of docs/results as one HTML report, in Chromium."""
    browser = chromium()
    runs = sorted(REAL.glob("cartpole-balance__*"))
    if browser is None or not runs:
        pytest.skip("needs chromium and docs/results/comparison_cartpole")
    result = report(runs, tmp_path / "out", versus="alda", reps=200, html=True)
    dom, console = dump_dom(browser, Path(result["html"]), tmp_path / "profile")
    page = parse(dom)
    imgs = [a for t, a in page.tags if t == "img"]
    assert len(imgs) > 100 and not [a for a in imgs if "data-broken" in a]
    assert not console
