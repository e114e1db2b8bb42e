"""The report page: one self-contained HTML file (inline CSS, figures as base64 PNG).

Plain string assembly (no template engine): a page is a header, a table of contents and a list of
:class:`Section`; each section holds HTML blocks made by :func:`figure_html`, :func:`decision_html`,
:func:`problem_html` or a table's own ``to_html()``. A tiny inline script marks the document once
it has loaded (``data-images``, ``data-broken-images``, ``data-script-errors``) so a headless
browser can check that every picture decoded; it changes nothing a reader sees.
"""

from __future__ import annotations

import base64
import html
import json
import struct
from dataclasses import dataclass, field
from typing import Any

from ..core.parameters import PARAMETERS
from ..study.results import Problem
from .figures import FigureFile
from .tables import column_label, format_cell

CSS = """
:root { --ink:#1d2330; --muted:#5b6576; --rule:#d5dae2; --accent:#1f5fa8; --warn:#b26a00;
        --bg-note:#f3f6fb; --bg-warn:#fff7e8; --bg-best:#eef6ee; }
* { box-sizing: border-box; }
html { font-size: 15px; }
body { margin: 0; color: var(--ink); background: #fff; line-height: 1.5;
       font-family: "Source Sans 3", "Segoe UI", "Helvetica Neue", Arial, sans-serif; }
header.top { background: #16233a; color: #fff; padding: 1.6rem 0 1.3rem; }
header.top .wrap { display: flex; justify-content: space-between; align-items: flex-end; gap: 2rem; flex-wrap: wrap; }
header.top h1 { margin: 0; font-size: 1.55rem; font-weight: 600; letter-spacing: .01em; }
header.top .sub { color: #b8c4d8; font-size: .9rem; margin-top: .2rem; max-width: 40rem; }
header.top dl { display: grid; grid-template-columns: auto auto; gap: .1rem .9rem; margin: 0; font-size: .85rem; }
header.top dt { color: #b8c4d8; } header.top dd { margin: 0; font-variant-numeric: tabular-nums; }
.wrap { max-width: 1060px; margin: 0 auto; padding: 0 1.5rem; }
nav.toc { border-bottom: 1px solid var(--rule); background: #f7f8fa; padding: .7rem 0; font-size: .88rem; }
nav.toc ol { margin: 0; padding: 0; list-style: none; display: flex; flex-wrap: wrap; gap: .2rem 1.2rem; }
nav.toc a { color: var(--accent); text-decoration: none; } nav.toc a:hover { text-decoration: underline; }
nav.toc .missing a { color: var(--warn); }
.summary { display: grid; grid-template-columns: repeat(auto-fit, minmax(180px, 1fr)); gap: .8rem; margin: 1.4rem 0 .4rem; }
.card { border: 1px solid var(--rule); border-radius: 6px; padding: .7rem .9rem; }
.card .k { color: var(--muted); font-size: .78rem; text-transform: uppercase; letter-spacing: .05em; }
.card .v { font-size: 1.1rem; font-weight: 600; font-variant-numeric: tabular-nums; }
.card .s { color: var(--muted); font-size: .8rem; }
section { padding: 1.2rem 0 .6rem; border-bottom: 1px solid var(--rule); }
section h2 { font-size: 1.22rem; margin: 0 0 .5rem; font-weight: 600; }
section h2 .num { color: var(--accent); margin-right: .45rem; }
section h3 { font-size: 1rem; margin: 1.1rem 0 .3rem; }
p.lead { color: var(--muted); margin: .1rem 0 .8rem; max-width: 52rem; }
figure { margin: .9rem 0 1.1rem; }
figure.plot img { display: block; max-width: 100%; height: auto; margin: 0 auto; }
figure.plot.narrow img { max-width: 420px; }
.small table { font-size: .78rem; } .small tbody td { padding: .12rem .5rem; }
table.anova td:not(:first-child) { text-align: right; } table.anova caption { display: none; }
figcaption { font-size: .86rem; color: var(--muted); margin: .35rem 0; }
figure.table figcaption { color: var(--ink); font-weight: 600; margin-bottom: .3rem; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; font-size: .84rem; font-variant-numeric: tabular-nums; min-width: 40%; }
thead th { border-top: 1.5px solid var(--ink); border-bottom: 1px solid var(--ink); padding: .3rem .6rem;
           text-align: right; font-weight: 600; vertical-align: bottom; }
thead th.txt, thead th:first-child { text-align: left; }
tbody td { padding: .22rem .6rem; border-bottom: 1px solid #eef0f3; }
tbody tr:last-child td { border-bottom: 1.5px solid var(--ink); }
td.num { text-align: right; white-space: nowrap; } td.txt { text-align: left; }
tr.best td { background: var(--bg-best); font-weight: 600; }
ol.notes { font-size: .8rem; color: var(--muted); margin: .3rem 0 0 1.1rem; padding: 0; }
p.csv { font-size: .75rem; color: var(--muted); margin: .2rem 0 0; }
code { font-family: "JetBrains Mono", "SFMono-Regular", Consolas, monospace; font-size: .85em; }
.decision { background: var(--bg-note); border-left: 3px solid var(--accent); padding: .5rem .8rem; margin: .7rem 0;
            font-size: .88rem; border-radius: 0 4px 4px 0; }
.decision .tag { font-weight: 600; color: var(--accent); margin-right: .4rem; }
.decision .manual { color: var(--muted); font-style: italic; }
.problem { background: var(--bg-warn); border-left: 3px solid var(--warn); padding: .5rem .8rem; margin: .7rem 0;
           font-size: .88rem; border-radius: 0 4px 4px 0; }
.problem.rebuilt { background: #f1f4f8; border-left-color: #6b7a90; }
.problem.rebuilt .tag { color: #4b5a70; }
.problem ul { margin: .2rem 0 0 1.1rem; padding: 0; }
.problem .tag { font-weight: 600; color: var(--warn); margin-right: .4rem; }
.reach { background: var(--bg-warn); border-left: 3px solid var(--warn); padding: .5rem .8rem; margin: .7rem 0;
         font-size: .9rem; border-radius: 0 4px 4px 0; }
.reach .tag { font-weight: 600; color: var(--warn); margin-right: .4rem; }
ul.sentences { font-size: .88rem; margin: .3rem 0 .8rem 1.1rem; padding: 0; max-width: 52rem; }
.grid2 { display: grid; grid-template-columns: minmax(0, 1.35fr) minmax(0, 1fr); gap: 1.2rem; align-items: start; }
@media (max-width: 820px) { .grid2 { grid-template-columns: 1fr; } }
footer { color: var(--muted); font-size: .8rem; padding: 1.2rem 0 2rem; }
@media print {
  @page { size: A4; margin: 14mm 12mm; }
  html { font-size: 10.5pt; }
  header.top { background: none; color: var(--ink); padding: 0 0 .6rem; border-bottom: 2px solid var(--ink); }
  header.top .sub, header.top dt { color: var(--muted); }
  nav.toc { display: none; }
  .wrap { max-width: none; padding: 0; }
  section { border: none; padding: .6rem 0 0; }
  section h2 { break-after: avoid; }
  figure, .decision, .problem, .card { break-inside: avoid; }
  .scroll { overflow: visible; }
  a { color: inherit; text-decoration: none; }
}
"""

CHECK_SCRIPT = """
(function () {
  var root = document.documentElement, errors = 0;
  function count() { errors += 1; root.setAttribute("data-script-errors", String(errors)); }
  window.addEventListener("error", count);  /* script errors only: a failed image does not bubble */
  window.addEventListener("unhandledrejection", count);
  root.setAttribute("data-script-errors", "0");
  window.addEventListener("load", function () {
    var imgs = Array.prototype.slice.call(document.images);
    var broken = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
    broken.forEach(function (i) { i.setAttribute("data-broken", "1"); });
    root.setAttribute("data-images", String(imgs.length));
    root.setAttribute("data-broken-images", String(broken.length));
    root.setAttribute("data-ready", "1");
  });
})();
"""


@dataclass
class Section:
    """One section of the report (``id`` is the anchor the browser test looks for)."""

    id: str
    title: str
    lead: str = ""
    blocks: list[str] = field(default_factory=list)
    complete: bool = True

    def add(self, block: str | None) -> None:
        if block:
            self.blocks.append(block)


def esc(x: Any) -> str:
    return html.escape(str(x))


def figure_html(fig: FigureFile, caption: str, narrow: bool = False) -> str:
    """A figure embedded as base64 PNG, with its caption and the names of its files."""
    data = base64.b64encode(fig.png_bytes).decode("ascii")
    cls = "plot narrow" if narrow else "plot"
    size = ""
    if fig.png_bytes[:8] == b"\x89PNG\r\n\x1a\n":  # IHDR width/height: shown at 100 px per inch
        w, h = struct.unpack(">II", fig.png_bytes[16:24])
        size = f' width="{round(w / 1.5)}" height="{round(h / 1.5)}"'
    return (f'<figure class="{cls}" id="fig-{esc(fig.name)}">'
            f'<img alt="{esc(caption)}"{size} src="data:image/png;base64,{data}">'
            f"<figcaption>{esc(caption)} <code>figures/{esc(fig.name)}.png</code> / "
            f"<code>.svg</code></figcaption></figure>")


def _value_text(v: Any, key: str = "") -> str:
    """A decision's value in words: parameter keys by their paper labels, numbers in display units."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return format_cell(float(v), key)
    if isinstance(v, str) and v in PARAMETERS:
        return column_label(v)
    if isinstance(v, (list, tuple)):
        if key and len(v) == 2 and all(isinstance(x, (int, float)) for x in v):
            return f"{_value_text(v[0], key)} to {_value_text(v[1], key)}"
        return ", ".join(_value_text(x, key) for x in v)
    if isinstance(v, dict):
        return "; ".join(f"{column_label(k) if k in PARAMETERS else k}: {_value_text(x, k)}" for k, x in v.items())
    return str(v)


def decision_html(d: dict) -> str:
    """An automatic (or configured) decision, stated where it was made."""
    name = d.get("decision", "decision")
    auto = d.get("automatic", True)
    reason = d.get("reason", "")
    how = "" if auto else ' <span class="manual">(set in study.toml, not automatic)</span>'
    return (f'<div class="decision"><span class="tag">Decision · {esc(name)}</span>'
            f"<b>{esc(_value_text(d.get('value', '')))}</b>{how}"
            + (f"<br>{esc(reason)}" if reason else "") + "</div>")


def problem_html(problems: list[Problem], hint: str = "") -> str:
    """The box saying what is missing or damaged, and how to get it."""
    if not problems and not hint:
        return ""
    items = "".join(f"<li><code>{esc(p.path)}</code> {esc(p.kind)}: {esc(p.detail)}</li>" for p in problems)
    kinds = {p.kind for p in problems}
    tag = "Rebuilt" if kinds == {"rebuilt"} else "Missing" if kinds == {"missing"} else "Incomplete"
    cls = "problem rebuilt" if tag == "Rebuilt" else "problem"
    return (f'<div class="{cls}"><span class="tag">{tag}</span>'
            + (f'<ul>{items}</ul>' if items else "")
            + (f"<div>{esc(hint)}</div>" if hint else "") + "</div>")


def reach_html(line: str, reachable: bool = False) -> str:
    """The out-of-reach sentence (the calibrated set misses the tolerance), boxed; ``reachable``:
    the fitted effects meet the targets inside the box (more runs should get there)."""
    tag = "Not reached" if reachable else "Out of reach"
    return f'<div class="reach"><span class="tag">{tag}</span>{esc(line)}</div>'


def not_used_html(method: str) -> str:
    """What a section of a stage the study's method does not use says instead."""
    return (f'<div class="decision"><span class="tag">Not used</span>This study calibrates with '
            f'<code>[calibration] method = "{esc(method)}"</code>, which does not use this stage.</div>')


def cards_html(cards: list[tuple[str, str, str]]) -> str:
    """Summary cards (key, value, small print)."""
    body = "".join(f'<div class="card"><div class="k">{esc(k)}</div><div class="v">{esc(v)}</div>'
                   f'<div class="s">{esc(s)}</div></div>' for k, v, s in cards)
    return f'<div class="summary">{body}</div>'


def page(title: str, subtitle: str, facts: list[tuple[str, str]], summary: str,
         sections: list[Section], footer: str) -> str:
    """The whole document."""
    toc = "".join(f'<li class="{"" if s.complete else "missing"}"><a href="#{esc(s.id)}">'
                  f"{i}. {esc(s.title)}</a></li>" for i, s in enumerate(sections, 1))
    dl = "".join(f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in facts)
    body = []
    for i, s in enumerate(sections, 1):
        body.append(f'<section id="{esc(s.id)}" data-complete="{str(s.complete).lower()}">'
                    f'<h2><span class="num">{i}</span>{esc(s.title)}</h2>'
                    + (f'<p class="lead">{esc(s.lead)}</p>' if s.lead else "")
                    + "".join(s.blocks) + "</section>")
    meta = json.dumps({"sections": [s.id for s in sections]})
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="bondcal">
<title>{esc(title)}</title>
<style>{CSS}</style>
<script>{CHECK_SCRIPT}</script>
<script type="application/json" id="report-meta">{meta}</script>
</head>
<body>
<header class="top"><div class="wrap"><div><h1>{esc(title)}</h1><div class="sub">{esc(subtitle)}</div></div>
<dl>{dl}</dl></div></header>
<nav class="toc"><div class="wrap"><ol>{toc}</ol></div></nav>
<main class="wrap">
{summary}
{''.join(body)}
</main>
<footer><div class="wrap">{footer}</div></footer>
</body>
</html>
"""
