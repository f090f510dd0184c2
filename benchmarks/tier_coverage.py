"""How much of the default tier's time the rule "move a case to the exhaustive tier only when
another default case runs the same code" could move at most (issue 30). A measurement, not a
test: it runs the README's test command under coverage with one context per test (pytest-cov's
``--cov-context=test``), reads which lines of ``zone`` each test ran and how long it took, and
prints:

- the cases of parametrized tests that could go: taken from the slowest down, a case goes when
  every ``zone`` line it runs is still run by a test that stays, and each test keeps a case;
- a greedy cover: the fewest seconds of tests that still run every line the tier runs now (a
  floor for any tier chosen by lines alone; it drops whole behaviours, oracles included, so it is
  a bound, not a proposal).

Lines are only the in-process ones: what the tests' own ``zone`` processes run is not counted,
so a test that checks a subprocess looks emptier than it is. Its seconds are coverage's, slower
than a plain run's; the shares are what carries over.

    pip install -r benchmarks/tier_coverage_requirements.txt
    python benchmarks/tier_coverage.py [--keep]
"""

from __future__ import annotations

import argparse
import collections
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCHMARKS))
from soak import machine  # noqa: E402

DURATION = re.compile(r"\s*([\d.]+)s (?:call|setup|teardown)\s+(\S+)")
SHOWN = 15   # cases listed of those that could go
# Added to a test's seconds when ranking by new lines per second, so that a test pytest gave no
# duration (under its 0.005 s) ranks as very cheap rather than dividing by zero.
UNTIMED_SECONDS = 0.01


def measure(work: Path) -> tuple[dict[str, set], dict[str, float]]:
    """Runs the default tier under coverage in ``work``: {test: lines of zone it ran} and
    {test: seconds, its setup, call and teardown summed}."""
    rc = work / "coveragerc"
    rc.write_text(f"[run]\nsource = zone\ndata_file = {work / 'coverage'}\n")
    log = work / "tier.log"
    with open(log, "w") as out:
        subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "--durations=0",
                        "--cov", f"--cov-config={rc}", "--cov-context=test", "--cov-report="],
                       cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, check=True)
    import coverage

    data = coverage.CoverageData(str(work / "coverage"))
    data.read()
    lines = collections.defaultdict(set)
    for path in data.measured_files():
        for number, contexts in data.contexts_by_lineno(path).items():
            for context in contexts:
                lines[context.split("|")[0]].add((path, number))
    seconds = collections.Counter()
    for match in map(DURATION.match, log.read_text().splitlines()):
        if match:
            seconds[match.group(2)] += float(match.group(1))
    return dict(lines), dict(seconds)


def movable_cases(lines: dict[str, set], seconds: dict[str, float]) -> list[str]:
    """The parametrized cases that could go, slowest first: each leaves every line it runs to
    a test that stays, and its test keeps at least one case."""
    runs = collections.Counter(line for ran in lines.values() for line in ran)
    cases = {test: test.split("[")[0] for test in lines if "[" in test}   # case -> its test
    kept = collections.Counter(cases.values())
    moved = []
    for test in sorted(cases, key=lambda t: -seconds.get(t, 0)):
        name = cases[test]
        if kept[name] > 1 and all(runs[line] > 1 for line in lines[test]):
            moved.append(test)
            kept[name] -= 1
            runs.subtract(lines[test])
    return moved


def greedy_cover(lines: dict[str, set], seconds: dict[str, float]) -> list[str]:
    """Tests that together run every line the tier runs, chosen by new lines per second and
    then pruned of any whose lines the others run."""
    left, chosen = set().union(*lines.values()), []
    while left:
        best = max(lines, key=lambda t: len(lines[t] & left)
                   / (seconds.get(t, 0) + UNTIMED_SECONDS))
        chosen.append(best)
        left -= lines[best]
    runs = collections.Counter(line for test in chosen for line in lines[test])
    for test in sorted(chosen, key=lambda t: -seconds.get(t, 0)):
        if all(runs[line] > 1 for line in lines[test]):
            chosen.remove(test)
            runs.subtract(lines[test])
    return chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--keep", action="store_true", help="keep the coverage data and the log")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="zone-coverage-"))
    print(f"machine: {machine()}")
    lines, seconds = measure(work)
    # Lines run outside any test (imports, collection) say nothing about which test needs what.
    outside = lines.pop("", set())
    lines = {test: ran - outside for test, ran in lines.items()}
    total = sum(seconds.get(t, 0) for t in lines)
    print(f"{len(lines)} tests ran {len(set().union(*lines.values())):,} lines of zone beyond "
          f"the imports, in {total:.0f} s summed (under coverage)")
    moved = movable_cases(lines, seconds)
    moved_seconds = sum(seconds.get(t, 0) for t in moved)
    print(f"parametrized cases whose lines other tests run: {len(moved)}, "
          f"{moved_seconds:.0f} s ({moved_seconds / total:.0%} of the tier's summed time)")
    for test in moved[:SHOWN]:
        print(f"  {seconds.get(test, 0):5.1f} s  {test}")
    cover = greedy_cover(lines, seconds)
    cover_seconds = sum(seconds.get(t, 0) for t in cover)
    print(f"greedy cover of every line: {len(cover)} tests, {cover_seconds:.0f} s "
          f"({cover_seconds / total:.0%} of the tier's summed time)")
    if args.keep:
        print(f"kept: {work} (coverage, tier.log)")
    else:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
