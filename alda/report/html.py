"""`alda report --html`: the report as static pages that open from a file, with no server
and no internet (alda report's OUT/index.html and a page per run, OUT/runs/<run>/index.html).

- index.html: report.md's text and every table (the overview, retention, the --versus
  comparisons with Holm, the per-task detail and disentanglement tables) and figures (the
  per-task curves, finals.png, forest.png), a table of contents, a list of the runs, and a
  view that sets one figure kind of every agent side by side (a row per seed, a column per
  agent; a selector picks the kind);
- runs/<run>/index.html: the run's curves.png and the figures `alda analyze` wrote into its
  analysis/ (reconstructions, traversals, latent trajectories, importance, ...), its config
  and the end of its console log. The figures are copied beside the page, so the folder is
  self-contained and can be moved; only PNG files that open as images are copied.

Every string read from a run directory (run and file names, config values, agent, task and
suite names, log lines, notes) is HTML-escaped, and every src and href is a relative path
inside the output folder (file names from a run are reduced to a safe set of characters),
so a config holding markup renders it as text. A Content-Security-Policy allows images from
the folder and the page's one inline script (by its hash) only: a script that somehow got
into the page would not run, and nothing outside the folder is fetched.

The inline script, always present, shows the figure kind the selector names, and after
the page has loaded marks each <img> that did not load with `data-broken` and writes the
page's script errors into <pre id="errors"> (empty and hidden when there are none); a
headless browser's dump of the DOM then tells whether the page is whole
(tests/test_report_html.py).
"""

from __future__ import annotations

import base64
import hashlib
import html
import re
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

from alda.config import load_yaml
from alda.errors import AldaError
from alda.report.figures import display_order
from alda.report.output import write_atomic, write_text

# The figures a run's page shows, in this order, with what each is; any other PNG of its
# analysis/ follows, by name.
RUN_FIGURES = (
    ("curves", "curves.png", "evaluation return per suite over training"),
    ("reconstructions", "analysis/reconstructions.png", "frames and what their latents "
     "decode to"),
    ("traversals", "analysis/traversals.png", "each latent moved through its range, "
     "decoded"),
    ("latent_trajectories", "analysis/latent_trajectories.png", "the latents beside the "
     "simulator's state over an episode"),
    ("importance", "analysis/importance.png", "DCI importance of each latent for each "
     "state variable"),
    ("state_correlation", "analysis/state_correlation.png", "|Pearson correlation| of each "
     "latent with each state variable"),
    ("codebook_usage", "analysis/codebook_usage.png", "how often each codebook value is "
     "used"),
    ("association", "analysis/association.png", "how far the association moves the "
     "encoder's output"),
    ("q_values", "analysis/q_values.png", "the critic's Q-values"),
)
WIDE = ' class="wide"'
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_CONFIG_CHARS = 20000
LOG_TAIL_LINES = 40
MAX_LINE_CHARS = 400

SCRIPT = """(function () {
  var errors = [];
  function mark(img) {
    if (!img.hasAttribute('data-broken')) {
      img.setAttribute('data-broken', '');
      errors.push('image did not load: ' + img.getAttribute('src'));
    }
  }
  window.addEventListener('error', function (e) {
    var t = e.target;
    if (t && t.tagName === 'IMG') { mark(t); return; }
    errors.push(String(e.message || e.type) + (e.filename ? ' (' + e.filename + ':'
      + e.lineno + ')' : ''));
  }, true);
  window.addEventListener('unhandledrejection', function (e) {
    errors.push('unhandled rejection: ' + String(e.reason));
  });
  document.addEventListener('DOMContentLoaded', function () {
    var select = document.getElementById('kind-select');
    if (!select) { return; }
    var show = function () {
      var blocks = document.querySelectorAll('[data-kind]');
      for (var i = 0; i < blocks.length; i++) {
        blocks[i].hidden = select.value !== 'all'
          && blocks[i].getAttribute('data-kind') !== select.value;
      }
    };
    select.addEventListener('change', show);
    show();
  });
  window.addEventListener('load', function () {
    var imgs = document.images;
    for (var i = 0; i < imgs.length; i++) {
      if (!imgs[i].complete || imgs[i].naturalWidth === 0) { mark(imgs[i]); }
    }
    var pre = document.getElementById('errors');
    pre.textContent = errors.join('\\n');
    pre.hidden = errors.length === 0;
    document.documentElement.setAttribute('data-checked', String(imgs.length));
  });
})();"""

CSS = """
:root { --ink: #1d2330; --muted: #5b6475; --line: #d9dde5; --band: #f5f7fa;
        --accent: #2b6cb0; }
* { box-sizing: border-box; }
[hidden] { display: none !important; }
body { margin: 0; font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       color: var(--ink); background: #fff; }
a { color: var(--accent); text-decoration: none; }
a:hover { text-decoration: underline; }
nav.toc { position: fixed; top: 0; left: 0; bottom: 0; width: 250px; overflow-y: auto;
          padding: 18px 14px; background: var(--band); border-right: 1px solid var(--line);
          font-size: 13.5px; }
nav.toc .title { font-weight: 600; font-size: 15px; margin-bottom: 10px; }
nav.toc ul { list-style: none; margin: 0; padding: 0; }
nav.toc li { margin: 3px 0; }
nav.toc li.l3 { padding-left: 14px; color: var(--muted); }
main { margin-left: 250px; padding: 22px 36px 60px; max-width: 1500px; }
main.wide { margin-left: 0; margin: 0 auto; }
h1 { font-size: 26px; margin: 0 0 12px; }
h2 { font-size: 21px; margin: 34px 0 10px; padding-bottom: 4px;
     border-bottom: 2px solid var(--line); }
h3 { font-size: 17px; margin: 24px 0 8px; }
p { margin: 8px 0; max-width: 110ch; }
p.muted, .muted { color: var(--muted); font-size: 13.5px; }
code { font: 12.5px ui-monospace, SFMono-Regular, Menlo, monospace; background: var(--band);
       padding: 0 3px; border-radius: 3px; }
.table-wrap { overflow-x: auto; margin: 10px 0 14px; border: 1px solid var(--line);
              border-radius: 6px; }
table { border-collapse: collapse; font-size: 13px; width: 100%; }
th, td { padding: 5px 9px; border-bottom: 1px solid var(--line); text-align: left;
         vertical-align: top; }
th { background: var(--band); font-weight: 600; white-space: nowrap; }
tbody tr:nth-child(even) td { background: #fafbfc; }
tbody tr:hover td { background: #eef4fb; }
td:first-child { font-weight: 600; min-width: 9em; max-width: 24em; }
td .v { white-space: nowrap; }
td .ci { display: block; white-space: nowrap; color: var(--muted); font-size: 12px; }
figure { margin: 14px 0 20px; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid var(--line);
             border-radius: 4px; background: #fff; }
figcaption { color: var(--muted); font-size: 13px; margin-top: 4px; }
.compare { display: grid; gap: 12px; overflow-x: auto; margin: 8px 0 22px; }
.compare figure { margin: 0; min-width: 0; }
.compare .head { font-weight: 600; padding: 4px 0; border-bottom: 3px solid var(--line); }
.compare .none { color: var(--muted); font-size: 13px; padding: 10px 0; }
.swatch { display: inline-block; width: 11px; height: 11px; border-radius: 2px;
          margin-right: 6px; vertical-align: baseline; }
.controls { position: sticky; top: 0; background: #fff; padding: 8px 0; z-index: 1;
            border-bottom: 1px solid var(--line); }
select { font: inherit; padding: 3px 6px; }
pre { background: var(--band); border: 1px solid var(--line); border-radius: 6px;
      padding: 10px; overflow-x: auto; font-size: 12.5px; max-height: 480px; }
pre#errors { border-color: #c53030; color: #c53030; }
details { margin: 10px 0; }
summary { cursor: pointer; font-weight: 600; }
dl.meta { display: grid; grid-template-columns: max-content 1fr; gap: 2px 14px;
          font-size: 14px; }
dl.meta dt { color: var(--muted); }
dl.meta dd { margin: 0; }
@media (max-width: 900px) { nav.toc { position: static; width: auto; }
  main { margin-left: 0; } }
"""


def esc(text: Any) -> str:
    """`text` as HTML text or an attribute value: &, <, >, " and ' escaped."""
    return html.escape(str(text), quote=True)


def url(rel: str | Path) -> str:
    """A relative path (posix, inside the output folder) as an escaped src/href value."""
    rel = Path(rel).as_posix()
    if rel.startswith("/") or ".." in Path(rel).parts:
        raise AldaError(f"report --html: {rel!r} is not a path inside the report's folder")
    return esc(quote(rel))


def safe_name(name: str, taken: set[str] | None = None) -> str:
    """`name` reduced to letters, digits, '.', '_' and '-' (no leading dot), unique among
    `taken` (which it joins): a file or folder name that needs no quoting anywhere."""
    base = re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip(".")[:120] or "run"
    out, i = base, 2
    while taken is not None and out in taken:
        out, i = f"{base}-{i}", i + 1
    if taken is not None:
        taken.add(out)
    return out


def _colour(colours: dict[str, str], agent: str) -> str:
    value = str(colours.get(agent, ""))
    return value if re.fullmatch(r"#[0-9A-Fa-f]{3,8}", value) else ""


def _swatch(colours: dict[str, str], agent: str) -> str:
    c = _colour(colours, agent)
    return f'<span class="swatch" style="background:{c}"></span>' if c else ""


def is_image(path: Path) -> bool:
    """A regular file (not a link) that opens as a whole PNG image."""
    if path.is_symlink() or not path.is_file():
        return False
    try:
        with open(path, "rb") as f:
            if f.read(8) != PNG_SIGNATURE:
                return False
        from PIL import Image

        with Image.open(path) as im:
            im.load()  # decodes every row: a cut-off file fails here
        return True
    except Exception:  # noqa: BLE001 - any unreadable image is left out alike
        return False


def page(title: str, body: str, nav: str = "") -> str:
    """A whole HTML document: `title` (escaped here), `body` and `nav` (HTML already)."""
    digest = base64.b64encode(hashlib.sha256(SCRIPT.encode()).digest()).decode()
    csp = (f"default-src 'none'; img-src 'self'; style-src 'unsafe-inline'; "
           f"script-src 'sha256-{digest}'; base-uri 'none'; form-action 'none'")
    return (
        "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<meta http-equiv=\"Content-Security-Policy\" content=\"{csp}\">\n"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
        "<meta name=\"referrer\" content=\"no-referrer\">\n"
        f"<title>{esc(title)}</title>\n<style>{CSS}</style>\n<script>{SCRIPT}</script>\n"
        f"</head>\n<body>\n{nav}<main{'' if nav else WIDE}>\n"
        "<pre id=\"errors\" hidden></pre>\n"
        f"{body}\n</main>\n</body>\n</html>\n")


def _inline(text: str) -> str:
    """A line of report.md as HTML: escaped, `code` spans kept as code."""
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", esc(text))


# A table cell that is a number with its interval, "IQM 1.0 [0.5, 1.5]†", shown on two lines.
INTERVAL_CELL = re.compile(r"((?:IQM |mean )?[-+]?\d[\d.]*)( \[[^\]]+\]\S*(?: \(.*\))?)")


def _cell(text: str) -> str:
    """A table cell of report.md as HTML: a number with its interval on two lines."""
    m = INTERVAL_CELL.fullmatch(text)
    if m is None:
        return _inline(text)
    return f'<span class="v">{esc(m.group(1))}</span><span class="ci">{esc(m.group(2))}</span>'


def _cells(line: str) -> list[str]:
    inner = line.strip()
    inner = inner[1:] if inner.startswith("|") else inner
    inner = inner[:-1] if inner.endswith("|") else inner
    return [c.strip() for c in inner.split(" | ")] if inner.strip() else []


def _anchor(text: str, taken: set[str]) -> str:
    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    return safe_name(base, taken)


def markdown_html(lines: Sequence[str], out: Path) -> tuple[str, list[tuple[int, str, str]]]:
    """report.md's lines as HTML (the subset report.md uses: headings, paragraphs, tables,
    image lines, `code`), and its headings (level, id, text) for the table of contents.
    An image is shown where it names a file inside `out`; else its alt text stands."""
    parts: list[str] = []
    toc: list[tuple[int, str, str]] = []
    ids: set[str] = set()
    para: list[str] = []
    table: list[str] = []
    root = out.resolve()

    def flush() -> None:
        if para:
            parts.append(f"<p>{' '.join(_inline(x) for x in para)}</p>")
            para.clear()
        if table:
            rows = [_cells(x) for x in table]
            if len(rows) > 1 and re.fullmatch(r"\|?[-|: ]+\|?", table[1]):
                del rows[1]  # the header's separator line
            head, body = rows[0], rows[1:]
            parts.append('<div class="table-wrap"><table><thead><tr>'
                         + "".join(f"<th>{_inline(c)}</th>" for c in head)
                         + "</tr></thead><tbody>"
                         + "".join("<tr>" + "".join(f"<td>{_cell(c)}</td>" for c in r)
                                   + "</tr>" for r in body)
                         + "</tbody></table></div>")
            table.clear()

    for line in lines:
        stripped = line.strip()
        heading = re.match(r"(#{1,6}) (.*)", stripped)
        image = re.fullmatch(r"!\[(.*)\]\((.*)\)", stripped)
        if stripped.startswith("|"):
            if para:
                flush()
            table.append(stripped)
            continue
        flush()
        if not stripped:
            continue
        if heading:
            level, text = len(heading.group(1)), heading.group(2)
            if level == 1:
                parts.append(f"<h1>{_inline(text)}</h1>")
                continue
            anchor = _anchor(text, ids)
            toc.append((level, anchor, text))
            parts.append(f'<h{level} id="{esc(anchor)}">{_inline(text)}</h{level}>')
        elif image:
            alt, _, src = stripped[2:-1].rpartition("](")
            target = (out / src).resolve()
            if target.is_file() and target.is_relative_to(root):
                rel = target.relative_to(root)
                parts.append(f'<figure><a href="{url(rel)}"><img src="{url(rel)}" '
                             f'alt="{esc(alt)}"></a><figcaption>{esc(alt)}</figcaption>'
                             "</figure>")
            else:
                parts.append(f'<p class="muted">[{esc(alt)}: no figure]</p>')
        else:
            para.append(stripped)
    flush()
    return "\n".join(parts), toc


def _copy(src: Path, dest: Path) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(dest, lambda tmp: shutil.copyfile(src, tmp))


def run_figures(path: Path) -> list[tuple[str, str, str]]:
    """(kind, path inside the run directory, what it shows) of each figure of the run that
    opens as an image: RUN_FIGURES' first, then any other PNG of its analysis/ by name."""
    out = [(k, rel, what) for k, rel, what in RUN_FIGURES if is_image(path / rel)]
    known = {rel for _, rel, _ in RUN_FIGURES}
    analysis = path / "analysis"
    if analysis.is_dir() and not analysis.is_symlink():
        for p in sorted(analysis.iterdir()):
            rel = f"analysis/{p.name}"
            if p.suffix.lower() == ".png" and rel not in known and is_image(p):
                out.append((p.stem, rel, p.stem.replace("_", " ")))
    return out


def _read_text(path: Path, limit: int) -> str | None:
    if path.is_symlink() or not path.is_file():
        return None
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.read(limit + 1)
    except OSError:
        return None


def _tail(path: Path, lines: int) -> str | None:
    if path.is_symlink() or not path.is_file():
        return None
    try:
        with open(path, "rb") as f:
            f.seek(max(0, path.stat().st_size - 200_000))
            text = f.read().decode("utf-8", errors="replace")
    except OSError:
        return None
    return "\n".join(x[:MAX_LINE_CHARS] for x in text.splitlines()[-lines:])


def _config(path: Path) -> dict[str, Any]:
    try:
        config = load_yaml((path / "config.yaml").read_text(), str(path / "config.yaml"))
    except Exception:  # noqa: BLE001 - the report already read it; a page shows less
        return {}
    return config if isinstance(config, dict) else {}


def _run_page(run: Any, slug: str, figures: list[tuple[str, str, str]],
              colours: dict[str, str], index: str) -> str:
    """The page of one run (`figures` already copied beside it)."""
    config = _config(run.path)
    env = config.get("env") if isinstance(config.get("env"), dict) else {}
    name = run.path.name
    meta = [("agent", _swatch(colours, run.agent) + esc(run.agent)), ("task", esc(run.task)),
            ("seed", esc(run.seed)), ("action repeat", esc(run.action_repeat)),
            ("suites evaluated", esc(", ".join(sorted(run.evals)) or "none"))]
    if env.get("train_suite") is not None:
        meta.append(("train suite", esc(env["train_suite"])))
    if config.get("note"):
        meta.append(("note", esc(config["note"])))
    body = [f'<p><a href="{esc(index)}">&larr; the report</a></p>',
            f"<h1>{esc(name)}</h1>",
            '<dl class="meta">' + "".join(f"<dt>{k}</dt><dd>{v}</dd>" for k, v in meta)
            + "</dl>"]
    for kind, rel, what in figures:
        target = Path(rel).parent / safe_name(Path(rel).name)
        body.append(f'<h2 id="{esc(safe_name(kind))}">{esc(kind.replace("_", " "))}</h2>'
                    f'<figure><a href="{url(target)}"><img src="{url(target)}" '
                    f'alt="{esc(kind)} of {esc(name)}"></a>'
                    f"<figcaption>{esc(what)}</figcaption></figure>")
    if not any(k != "curves" for k, _, _ in figures):
        note = _read_text(run.path / "analysis" / "README.md", 2000)
        body.append("<h2>analysis</h2><p class=\"muted\">"
                    + (esc(note.strip()) if note else "No figures of <code>alda analyze</code>"
                       " in this run's analysis/.") + "</p>")
    text = _read_text(run.path / "config.yaml", MAX_CONFIG_CHARS)
    if text is not None:
        cut = len(text) > MAX_CONFIG_CHARS
        body.append("<details><summary>config.yaml</summary><pre>"
                    + esc(text[:MAX_CONFIG_CHARS]) + ("\n..." if cut else "") + "</pre></details>")
    log = _tail(run.path / "console.log", LOG_TAIL_LINES)
    if log is not None:
        body.append(f"<details><summary>console.log (last {LOG_TAIL_LINES} lines)</summary>"
                    f"<pre>{esc(log)}</pre></details>")
    return page(f"{name}: alda run", "\n".join(body))


def _compare(groups: dict[str, dict[str, list[Any]]], slugs: dict[str, str],
             figures: dict[str, list[tuple[str, str, str]]], colours: dict[str, str],
             highlight: str | None) -> tuple[str, list[str]]:
    """The side-by-side view: per task and figure kind a grid, a column per agent that has
    the kind, a row per run (in seed order); and the kinds, for the selector."""
    order = [k for k, _, _ in RUN_FIGURES]
    kinds = sorted({k for fs in figures.values() for k, _, _ in fs},
                   key=lambda k: (order.index(k) if k in order else len(order), k))
    blocks = []
    for task, agents in groups.items():
        for kind in kinds:
            cols = []
            for agent in display_order(list(agents), highlight):
                cells = []
                for run in agents[agent]:
                    rel = next((r for k, r, _ in figures[str(run.path)] if k == kind), None)
                    cells.append((run, rel))
                if any(rel for _, rel in cells):
                    cols.append((agent, cells))
            if not cols:
                continue
            rows = max(len(c) for _, c in cols)
            grid = [f'<div class="head">{_swatch(colours, a)}{esc(a)}</div>' for a, _ in cols]
            for i in range(rows):
                for _, cells in cols:
                    run, rel = cells[i] if i < len(cells) else (None, None)
                    if run is None or rel is None:
                        grid.append('<div class="none">' + ("" if run is None else
                                    f"{esc(run.path.name)}: none") + "</div>")
                        continue
                    slug = slugs[str(run.path)]
                    target = (Path("runs") / slug / Path(rel).parent
                              / safe_name(Path(rel).name))
                    grid.append(f'<figure><a href="{url(target)}"><img src="{url(target)}" '
                                f'alt="{esc(kind)} of {esc(run.path.name)}"></a>'
                                f'<figcaption><a href="{url(Path("runs") / slug / "index.html")}">'
                                f"{esc(run.path.name)}</a> (seed {esc(run.seed)})"
                                "</figcaption></figure>")
            style = f"grid-template-columns: repeat({len(cols)}, minmax(300px, 1fr))"
            blocks.append(f'<div data-kind="{esc(kind)}"><h3>{esc(task)}: '
                          f'{esc(kind.replace("_", " "))}</h3>'
                          f'<div class="compare" style="{style}">{"".join(grid)}</div></div>')
    return "\n".join(blocks), kinds


def write_html(out: Path, runs: Sequence[Any], groups: dict[str, dict[str, list[Any]]],
               lines: Sequence[str], colours: dict[str, str], highlight: str | None
               ) -> Path:
    """OUT/index.html (report.md's `lines`, the compare view, the runs) and a page per run,
    OUT/runs/<run>/index.html, with its figures copied beside it; returns index.html."""
    out = Path(out)
    taken: set[str] = set()
    slugs: dict[str, str] = {}
    figures: dict[str, list[tuple[str, str, str]]] = {}
    for run in sorted(runs, key=lambda r: r.path.name):
        key = str(run.path)
        slug = slugs[key] = safe_name(run.path.name, taken)
        figures[key] = run_figures(run.path)
        for _, rel, _ in figures[key]:
            src = run.path / rel
            _copy(src, out / "runs" / slug / Path(rel).parent / safe_name(src.name))
        write_text(out / "runs" / slug / "index.html",
                   _run_page(run, slug, figures[key], colours, "../../index.html"))

    body, toc = markdown_html(lines, out)
    compare, kinds = _compare(groups, slugs, figures, colours, highlight)
    default = "traversals" if "traversals" in kinds else (kinds[0] if kinds else "all")
    options = "".join(f'<option value="{esc(k)}"{" selected" if k == default else ""}>'
                      f'{esc(k.replace("_", " "))}</option>' for k in kinds)
    body += ('\n<h2 id="compare">Agents side by side</h2>'
             '<p class="muted">One figure kind of every agent: a column per agent, a row per '
             "run (seed order). Click a figure for it at full size, a run's name for its "
             "page.</p>")
    if kinds:
        body += ('<div class="controls"><label>figure: <select id="kind-select">'
                 f'{options}<option value="all">all kinds</option></select></label></div>'
                 + compare)
    else:
        body += '<p class="muted">No run has figures.</p>'
    rows = []
    for task, agents in groups.items():
        for agent, agent_runs in agents.items():
            for run in agent_runs:
                key = str(run.path)
                note = _config(run.path).get("note") or ""
                rows.append(f'<tr><td><a href="{url(Path("runs") / slugs[key] / "index.html")}">'
                            f"{esc(run.path.name)}</a></td><td>{_swatch(colours, agent)}"
                            f"{esc(agent)}</td><td>{esc(task)}</td><td>{esc(run.seed)}</td>"
                            f"<td>{len(figures[key])}</td><td>{esc(note)}</td></tr>")
    body += ('\n<h2 id="runs">Runs</h2><div class="table-wrap"><table><thead><tr><th>run</th>'
             "<th>agent</th><th>task</th><th>seed</th><th>figures</th><th>note</th></tr>"
             f"</thead><tbody>{''.join(rows)}</tbody></table></div>")
    toc += [(2, "compare", "Agents side by side"), (2, "runs", "Runs")]
    title = next((x[2:] for x in lines if x.startswith("# ")), "alda report")
    nav = ('<nav class="toc"><div class="title">' + esc(title) + "</div><ul>"
           + "".join(f'<li class="l{level}"><a href="#{esc(anchor)}">{_inline(text)}</a></li>'
                     for level, anchor, text in toc) + "</ul></nav>\n")
    index = out / "index.html"
    write_text(index, page(title, body, nav))
    return index
