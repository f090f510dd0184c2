"""``zone report DIR... -o OUT``: the paper's figures and tables from run directories alone.

Every folder under the given DIRs that holds ``config.json`` and ``metrics.jsonl`` is a run. Runs
group by their sweep cell (the folder above ``seed_<n>``) or, outside a sweep, by variant; the
seeds of a group are its runs. OUT gets ``index.html`` (self-contained: every image is embedded)
and ``figures/`` with each figure as PNG and SVG.

The report takes what real folders hold. A run in progress counts with the rows it has (a torn
last line, a write under way, is left out); a folder that cannot be reported (no config, no
metrics yet, a file that does not parse, not a run at all) is listed on the page under
"Skipped" with its reason, and the usable runs are still reported. A band over seeds covers the
evaluations every seed of its group reached (the shortest seed bounds it); the tables take each
seed's own evaluations. A single seed gets its value and "n = 1": no interval, no probability of
improvement.
"""

from __future__ import annotations

from pathlib import Path

from zone.report.domain_page import domain_page, is_domain_report
from zone.report.goal_page import goal_page
from zone.report.html import notes, write_page
from zone.report.maze_page import maze_page
from zone.report.runs import Group, find_runs, group_runs, is_goal_run
from zone.report.tables import TABLES_NAME, markdown_page
from zone.run.files import write_atomic


def build_report(dirs: list[Path], out: Path) -> Path:
    """Writes OUT/index.html and OUT/figures/; returns the page's path. Folders that cannot be
    reported are listed on the page; with no usable run at all it stops with their reasons."""
    out = Path(out)
    runs, skipped = find_runs(dirs)
    if not runs:
        raise ValueError("no run to report: "
                         + "; ".join(f"{s.path}: {s.reason}" for s in skipped))
    groups = group_runs(runs)
    (title, *body), tables = page_parts(groups, out)
    write_atomic(out / TABLES_NAME, markdown_page(
        f"zone report: tables ({', '.join(str(d) for d in dirs)})", tables).encode())
    return write_page(out, [title, *notes(groups, skipped), *body])


def page_parts(groups: list[Group], out: Path) -> tuple[list[str], list]:
    """The page's parts (HTML strings, the title first) of the kind the runs need, the goal
    domains', the goal worlds' or the mazes', and its comparison tables
    (``zone.report.tables.Table``), which the page shows and ``OUT/tables.md`` repeats."""
    if is_domain_report(groups):
        return domain_page(groups, out)
    goal_runs = [is_goal_run(g) for g in groups]
    if any(goal_runs):
        if not all(goal_runs):
            raise ValueError("the runs mix maze and goal worlds: report them separately")
        return goal_page(groups, out)
    return maze_page(groups, out)
