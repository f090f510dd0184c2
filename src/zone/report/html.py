"""The report's HTML: embedded images, cells of values with their intervals, the score
tables, the notes before the figures, the table of runs and the page itself."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

from zone.report.runs import Group, Skipped
from zone.report.scores import LAST_QUARTER, MIN_SEEDS, SCORES, improvement_ci
from zone.run.files import write_atomic

# Once the page has loaded, the body records how many of its images a browser decoded, so a
# headless browser (the report's test) can check that every image is shown.
IMAGE_CHECK = ("<script>window.addEventListener('load',function(){var i=document.images,n=0;"
               "for(var k=0;k<i.length;k++){if(i[k].complete&&i[k].naturalWidth>0)n++;}"
               "document.body.setAttribute('data-images',i.length);"
               "document.body.setAttribute('data-images-loaded',n);});</script>")


def counted(groups: list[Group]) -> str:
    """``3 variants, 15 runs`` (``1 variant, 1 run``)."""
    variants, runs = len(groups), sum(len(g.runs) for g in groups)
    return (f"{variants} variant{'s' if variants != 1 else ''}, "
            f"{runs} run{'s' if runs != 1 else ''}")


def data_uri(path: Path) -> str:
    kind = {"png": "image/png", "gif": "image/gif", "svg": "image/svg+xml"}[path.suffix[1:]]
    return f"data:{kind};base64," + base64.b64encode(path.read_bytes()).decode()


def img(path: Path, alt: str, width: str = "100%") -> str:
    return f'<img src="{data_uri(path)}" alt="{html.escape(alt)}" style="max-width:{width}">'


def interval_text(numbers) -> str:
    """(value, low, high) as "v [low, high]", or "v (n = 1)" where there is no interval."""
    value, low, high = numbers
    if low is None:
        return f"{value:.2f} (n = 1)"
    return f"{value:.2f} [{low:.2f}, {high:.2f}]"


def cell(numbers, suffix: str = "") -> str:
    """A table cell: (value, low, high) as ``interval_text`` then ``suffix`` (HTML), a text as
    it is, None a dash."""
    if numbers is None:
        return "<td>-</td>"
    if isinstance(numbers, str):
        return f"<td>{html.escape(numbers)}</td>"
    return f"<td>{interval_text(numbers)}{suffix}</td>"


def improvement_cell(scores: np.ndarray, base_scores: np.ndarray, base: str | None) -> str:
    """The cell of the probability of improvement of (seeds, tasks) ``scores`` over those of
    the base algorithm ``base`` (a dash without a base)."""
    if base is None:
        return cell(None)
    return cell(improvement_ci(scores, base_scores), f" over {html.escape(base)}")


def score_table(groups: list[Group], headers: list[str], cells_of) -> str:
    """A table of one row per group and entry of SCORES: the group, the score's name, the
    cells ``cells_of(group, score)`` (under ``headers``) and the number of seeds. A group that
    ``cells_of`` gives None for (no evaluation yet) gets one row saying so."""
    rows = ["<table><tr><th>variant</th><th>score</th>"
            + "".join(f"<th>{html.escape(h)}</th>" for h in headers) + "<th>seeds</th></tr>"]
    for group in groups:
        name, seeds = html.escape(group.name), f"<td>{len(group.runs)}</td>"
        for label, score in SCORES.items():
            cells = cells_of(group, score)
            if cells is None:
                rows.append(f"<tr><td>{name}</td><td>-</td><td colspan={len(headers)}>"
                            f"not evaluated yet</td>{seeds}</tr>")
                break
            rows.append(f"<tr><td>{name}</td><td>{label}</td>{''.join(cells)}{seeds}</tr>")
    return "".join(rows) + "</table>"


def notes(groups: list[Group], skipped: list[Skipped]) -> list[str]:
    """What to know before the figures: how the tables summarise a run, the folders skipped
    and why, the groups of a single seed, and those whose runs differ in length."""
    parts = [f"<p>The tables give each seed's final evaluation and the mean of its last "
             f"quarter of evaluations (the last ceil({LAST_QUARTER:g} n) of its n, at least one), "
             f"each summarised over seeds alike.</p>"]
    if skipped:
        parts.append("<h2>Skipped</h2><ul class='skipped'>" + "".join(
            f"<li><code>{html.escape(str(s.path))}</code>: {html.escape(s.reason)}</li>"
            for s in skipped) + "</ul>")
    single = [html.escape(g.name) for g in groups if len(g.runs) < MIN_SEEDS]
    if single:
        parts.append(f"<p>n = 1 for {', '.join(single)}: one seed's values are shown without an "
                     f"interval, and no probability of improvement is computed.</p>")
    uneven = [html.escape(g.name) for g in groups if len({len(r.rows) for r in g.runs}) > 1]
    if uneven:
        parts.append(f"<p>Runs of different lengths in {', '.join(uneven)} (a run in progress?): "
                     f"a band covers the evaluations every seed reached; the tables take each "
                     f"seed's own evaluations.</p>")
    return parts


def runs_table(groups: list[Group]) -> str:
    """Every run with its seed, directory, code version and config."""
    runs_html = ["<h2>Runs</h2><table><tr><th>group</th><th>seed</th><th>directory</th>"
                 "<th>code</th><th>config</th></tr>"]
    for group in groups:
        for run in group.runs:
            code = f"zone {run.info.get('zone_version', '?')}, commit {run.info.get('git_commit') or 'unknown'}"
            if run.info.get("git_dirty"):
                code += " (uncommitted changes)"
            runs_html.append(
                f"<tr><td>{html.escape(group.name)}</td><td>{run.seed}</td><td>{html.escape(str(run.path))}</td>"
                f"<td>{html.escape(code)}</td><td><details><summary>config</summary><pre>"
                f"{html.escape(json.dumps(run.config, indent=1, sort_keys=True))}</pre></details></td></tr>")
    return "".join(runs_html) + "</table>"


def write_page(out: Path, parts: list[str]) -> Path:
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>zone report</title><style>"
            "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;"
            "font-size:13px}figure{display:inline-block;margin:4px;vertical-align:top}"
            "figure.levels{width:32%}figure.gif img{image-rendering:pixelated}pre{font-size:11px}</style></head><body>"
            + "\n".join(parts) + IMAGE_CHECK + "</body></html>")
    path = out / "index.html"
    write_atomic(path, page.encode())
    return path
