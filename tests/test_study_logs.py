"""experiments/study/logs.sh keeps a sweep's finished cells as small archives and brings them
back: a restored cell reads the same in `zone report`, and `missing` names what is left to run."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from test_sweep import TINY

from zone.report.build import build_report
from zone.run.files import CHECKPOINT_NAME, MetricsLog
from zone.run.sweep import load_spec, run_local
from zone.run.train import seed_dir

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "study" / "logs.sh"


def logs(root: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=root, capture_output=True, text=True,
                          env={"PATH": str(Path(sys.executable).parent) + ":/usr/bin:/bin"})


def test_finished_cells_are_kept_restored_as_they_were_and_the_rest_named_missing(tmp_path):
    (tmp_path / "experiments" / "study").mkdir(parents=True)
    spec = tmp_path / "experiments" / "study" / "tiny.toml"
    spec.write_text(TINY)
    cells = load_spec(spec)
    runs = tmp_path / "runs" / "study" / "tiny"
    run_local(runs, cells[:1], progress=False)  # only the first cell finishes

    assert logs(tmp_path, "missing", "tiny").stdout.split() == ["dr", "dr+reject"]
    saved = logs(tmp_path, "save", "tiny")
    assert saved.returncode == 0, saved.stderr
    archive = tmp_path / "experiments" / "study" / "logs" / "tiny" / "dr.tar.xz"
    assert saved.stdout.startswith("kept experiments/study/logs/tiny/dr.tar.xz")
    assert archive.exists() and not archive.with_name("dr+reject.tar.xz").exists()
    assert logs(tmp_path, "missing", "tiny").stdout.split() == ["dr+reject"]

    before = {s: MetricsLog(seed_dir(runs / "dr", s) / "metrics.jsonl").read() for s in cells[0].seeds}
    report_before = (build_report([runs / "dr"], tmp_path / "report_before").parent
                     / "tables.md").read_text()
    shutil.rmtree(runs)
    restored = logs(tmp_path, "restore", "tiny")
    assert restored.returncode == 0, restored.stderr
    for s in cells[0].seeds:
        assert MetricsLog(seed_dir(runs / "dr", s) / "metrics.jsonl").read() == before[s]
        assert not (seed_dir(runs / "dr", s) / CHECKPOINT_NAME).exists()
    report_after = (build_report([runs / "dr"], tmp_path / "report_after").parent
                    / "tables.md").read_text()
    assert report_after == report_before


def test_an_unknown_part_or_action_stops_with_one_line(tmp_path):
    (tmp_path / "experiments" / "study").mkdir(parents=True)
    (tmp_path / "experiments" / "study" / "tiny.toml").write_text(TINY)
    no_spec = logs(tmp_path, "save", "nothing")
    assert no_spec.returncode == 2
    assert no_spec.stderr.strip() == "logs.sh: no spec experiments/study/nothing.toml"
    bad = logs(tmp_path, "keep", "tiny")
    assert bad.returncode == 2
    assert bad.stderr.strip() == "logs.sh: unknown action keep (save, restore or missing)"
