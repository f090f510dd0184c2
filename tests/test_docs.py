"""The documentation site's code runs: every ``bash`` and ``python`` block of ``docs/`` (the
pages as the site shows them, snippets included) is run here, at the tiny sizes its page's
comments name (``tests/docs_blocks.py``), and every block that is not run says why. The site is
also built (``mkdocs build --strict``: no broken link, no missing reference) and two of its pages
opened in Chromium, where the docs' extra is installed.

The getting-started page and the own-teacher guide run in the default tier; the rest of the
site's blocks in the exhaustive one (``-m slow``)."""

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from docs_blocks import DATA, DOCS, ROOT, RUN, all_blocks, bash_script

BLOCKS = all_blocks()
DEFAULT_TIER = {"getting-started.md", "guides/own-teacher.md"}
# Files a page's commands read, relative to the repository's root.
SHARED = ("examples", "experiments")


def test_every_block_says_what_it_is():
    unnamed = [b.id for b in BLOCKS if b.language not in RUN + DATA]
    assert not unnamed, f"give these blocks a language ({', '.join(RUN + DATA)}): {unnamed}"
    assert len([b for b in BLOCKS if b.language in RUN and b.not_run is None]) >= 10


def _zone_command(bin_dir: Path) -> None:
    """A ``zone`` on PATH that runs this interpreter's zone (installed or not)."""
    script = bin_dir / "zone"
    script.write_text(f'#!/bin/sh\nexec "{sys.executable}" -c '
                      f'"import sys; from zone.cli import main; sys.exit(main())" "$@"\n')
    script.chmod(0o755)


def _workdir(tmp_path: Path) -> Path:
    work = tmp_path / "work"
    work.mkdir()
    for name in SHARED:
        (work / name).symlink_to(ROOT / name)
    return work


@pytest.mark.parametrize("block", [
    pytest.param(b, id=b.id, marks=() if b.page in DEFAULT_TIER else pytest.mark.slow)
    for b in BLOCKS if b.language in RUN and b.not_run is None])
def test_the_block_runs(block, tmp_path):
    work = _workdir(tmp_path)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _zone_command(bin_dir)
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    if block.language == "bash":
        command = ["bash", "-euo", "pipefail", "-c", bash_script(block)]
    else:
        command = [sys.executable, "-c", textwrap.dedent(block.code)]
    done = subprocess.run(command, cwd=work, env=env, capture_output=True, text=True,
                          timeout=1800)
    assert done.returncode == 0, (f"{block.id} failed:\n{done.stdout[-3000:]}\n"
                                  f"{done.stderr[-3000:]}")


def test_a_block_not_run_says_why():
    for block in BLOCKS:
        if block.not_run is not None:
            assert len(block.not_run.split()) >= 3, f"{block.id}: say why it is not run"


mkdocs = pytest.importorskip("mkdocs", reason="the docs' extra: pip install -e '.[docs]'")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-4000:]
    return out


def test_the_site_builds_strictly_with_every_page(site):
    pages = {str(p.relative_to(DOCS).with_suffix("")) for p in DOCS.rglob("*.md")}
    built = {str(p.parent.relative_to(site)) for p in site.rglob("index.html")}
    missing = sorted(p for p in pages if p != "index" and p not in built)
    assert not missing, missing
    cli = (site / "reference" / "cli" / "index.html").read_text()
    assert "zone eval" in cli and "--episodes" in cli          # generated from the CLI
    config = (site / "reference" / "config" / "index.html").read_text()
    assert "--ppo.learning-rate" in config and "&gt; 0" in config   # the validation table's
    api = (site / "reference" / "api" / "index.html").read_text()
    assert "ZoneSettings" in api and "teacher_reward" in api    # from the docstrings


def _chromium() -> str | None:
    return next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(n)), None)


@pytest.mark.skipif(_chromium() is None, reason="needs Chromium (.ci/run installs it)")
@pytest.mark.parametrize("page", ["index.html", "guides/own-teacher/index.html"])
def test_a_browser_draws_the_page(site, page, tmp_path):
    shot = tmp_path / "page.png"
    dom = subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu",
                          "--dump-dom", (site / page).as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert dom.returncode == 0 and "<h1" in dom.stdout
    subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu",
                    f"--screenshot={shot}", "--window-size=1200,900", (site / page).as_uri()],
                   capture_output=True, timeout=120)
    assert shot.exists() and shot.stat().st_size > 10_000
