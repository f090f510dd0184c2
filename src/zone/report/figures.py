"""The report's figures: one colour per group in every figure, bands over seeds on an axis, and
each figure written as PNG and SVG under ``OUT/figures``."""

from __future__ import annotations

from pathlib import Path

from zone.report.runs import Group
from zone.report.scores import seed_band

WALL_BINS = 30        # bins of the early-walls histogram, over the values' own range
# The paper's colours: the base algorithm black, REJECT red, GRAD blue, REJECT+GRAD purple.
PAPER_COLOURS = {"": "black", "+reject": "tab:red", "+grad": "tab:blue",
                 "+reject+grad": "tab:purple", "grad-only": "tab:green"}
SMOOTHING = 10        # updates in the running mean of per-update diagnostics

SINGLE_POINT_MARKER = "o"   # a curve of one evaluation is a dot, not an invisible line


def figure_files(fig, out: Path, name: str) -> Path:
    import matplotlib.pyplot as plt

    png = out / "figures" / f"{name}.png"
    fig.savefig(png, dpi=110, bbox_inches="tight")
    fig.savefig(out / "figures" / f"{name}.svg", bbox_inches="tight")
    plt.close(fig)
    return png


def group_colours(groups: list[Group]) -> dict[str, str]:
    """One colour per group, the same in every figure: the paper's colours when each variant
    appears once and no two bases share them (paired and dr each black otherwise), else the
    default cycle by the group's place in the report."""
    variants = [g.variant for g in groups]
    bases = {v.partition("+")[0] for v in variants if v != "grad-only"}
    if len(set(variants)) == len(variants) and len(bases) <= 1:
        def zone_part(variant):
            _, plus, techniques = variant.partition("+")
            return variant if variant == "grad-only" else plus + techniques
        return {g.name: PAPER_COLOURS[zone_part(g.variant)] for g in groups}
    return {g.name: f"C{i % 10}" for i, g in enumerate(groups)}


def band_plot(ax, groups, key, colours: dict[str, str], smooth=1, band_of=None,
               xlabel: str = "environment steps (protagonist)"):
    """Each group's band over seeds of ``key`` (``band_of(group, key, smooth)``, default
    ``seed_band``) on ``ax``; groups that never logged ``key`` are left out. A single seed's
    curve has no band; a curve of a single point is a marker (with its interval as a bar)."""
    band_of = band_of or seed_band
    for group in groups:
        band = band_of(group, key, smooth)
        if band is None:
            continue
        colour = colours[group.name]
        single_point = len(band.steps) == 1
        ax.plot(band.steps, band.mean, color=colour, label=f"{group.name} (n={band.seeds})",
                marker=SINGLE_POINT_MARKER if single_point else None)
        if band.low is None:
            continue
        if single_point:
            ax.vlines(band.steps, band.low, band.high, color=colour, alpha=0.4, lw=4)
        else:
            ax.fill_between(band.steps, band.low, band.high, color=colour, alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.grid(alpha=0.3)
