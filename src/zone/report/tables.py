"""The report's comparison tables: every variant against every other, on held-out scores and on
training diagnostics, rendered for the page (HTML) and for ``OUT/tables.md`` (Markdown), from
the same numbers.

For each score a page names there are two tables:

- the aggregate: per variant, the IQM over its seeds x tasks with a stratified-bootstrap 95%
  interval (``zone.report.stats``), and its number of seeds;
- the pairwise probability of improvement: row r, column c holds P(r > c) with its bootstrap
  interval, so that any two variants can be compared, not only a variant and its base
  algorithm.

A training diagnostic gives each seed one number, a window of a per-update metric averaged (the
whole run, or its first 10%: the paper's Figure 5), and is then one task.
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from zone.report.runs import Group, series
from zone.report.scores import (EARLY_SHARE, MIN_SEEDS, SCORES, SINGLE_SEED, improvement_ci, iqm_ci,
                                score_matrix)

TABLES_NAME = "tables.md"


@dataclass(frozen=True)
class Table:
    """A titled table of text cells (the first column names the row)."""

    title: str
    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


def text(numbers) -> str:
    """(value, low, high) as "v [low, high]" to three decimals (held-out rates near 0 need the
    third), "v (n = 1)" without an interval; a text as it is; None as a dash."""
    if numbers is None:
        return "-"
    if isinstance(numbers, str):
        return numbers
    value, low, high = numbers
    return f"{value:.3f} (n = 1)" if low is None else f"{value:.3f} [{low:.3f}, {high:.3f}]"


def html_table(table: Table) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in table.headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                   for row in table.rows)
    return f"<h3>{html.escape(table.title)}</h3><table><tr>{head}</tr>{body}</table>"


def markdown_table(table: Table) -> str:
    def line(cells):
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"
    return "\n".join([f"## {table.title}", "", line(table.headers),
                      line(["---"] * len(table.headers)), *map(line, table.rows), ""])


def comparisons(what: str, matrices: dict[str, np.ndarray]) -> list[Table]:
    """The aggregate and the pairwise table of ``matrices``: group name -> (seeds, tasks)
    scores. Groups without scores are left out."""
    names = [name for name, m in matrices.items() if m.size]
    if not names:
        return []
    aggregate = Table(f"{what}: IQM over seeds x tasks",
                      ("variant", "IQM [95% interval]", "seeds"),
                      tuple((n, text(iqm_ci(matrices[n])), str(len(matrices[n]))) for n in names))
    rows = []
    for row in names:
        rows.append((row, *("-" if row == col else text(improvement_ci(matrices[row], matrices[col]))
                            for col in names)))
    pairwise = Table(f"{what}: P(row > column) [95% interval]", ("row \\ column", *names),
                     tuple(rows))
    return [aggregate, pairwise]


def held_out_tables(groups: list[Group], keys: list[str], what: str) -> list[Table]:
    """The two tables for each of the report's per-seed scores (``SCORES``) of the evaluation
    metrics ``keys`` (the tasks)."""
    tables = []
    for label, score in SCORES.items():
        matrices = {g.name: score_matrix(g, keys, score) for g in groups}
        tables += comparisons(f"{what}, {label}", matrices)
    return tables


def whole_run(values: np.ndarray) -> Optional[float]:
    """The mean of a per-update metric over every update logged."""
    return float(np.mean(values)) if len(values) else None


def early_share(values: np.ndarray) -> Optional[float]:
    """The mean over the first EARLY_SHARE of the updates logged (at least one)."""
    return float(np.mean(values[:max(1, int(EARLY_SHARE * len(values)))])) if len(values) else None


# (what the table says, the per-update metric, the window that makes it one number per seed)
Diagnostic = tuple[str, str, Callable[[np.ndarray], Optional[float]]]


def training_tables(groups: list[Group], diagnostics: list[Diagnostic]) -> list[Table]:
    """The two tables for each diagnostic, over the seeds that logged its metric."""
    tables = []
    for what, key, window in diagnostics:
        matrices = {}
        for group in groups:
            values = [window(series(run, key)[1]) for run in group.runs]
            values = [v for v in values if v is not None]
            matrices[group.name] = np.array(values, float).reshape(len(values), 1)
        tables += comparisons(what, matrices)
    return tables


def markdown_page(title: str, tables: list[Table]) -> str:
    """``OUT/tables.md``: every table of the page, in Markdown."""
    return "\n".join([f"# {title}", "",
                      "Intervals are 95% bootstrap intervals over seeds (stratified by task for "
                      "the IQM); P(row > column) is the probability of improvement, ties "
                      f"counting one half. A group with fewer than {MIN_SEEDS} seeds gets "
                      f"\"{SINGLE_SEED}\".", "",
                      *map(markdown_table, tables)])
