#!/usr/bin/env bash
# Keeps the study's finished cells in git as small logs, so that a sweep that spans sessions
# (or machines) loses no finished cell, and every table can be rebuilt without rerunning it.
# From the repository root:
#
#   bash experiments/study/logs.sh save PART      # archive each finished cell not yet archived
#   bash experiments/study/logs.sh restore PART   # unpack the archived cells into runs/study/PART
#   bash experiments/study/logs.sh missing PART   # the spec's cells with no archive, one per line
#
# PART is a spec's name: maze, replay, goalgan or domains. A cell's archive,
# experiments/study/logs/PART/<cell>.tar.xz, holds what `zone report` reads: every seed's
# config.json, run.json, metrics.jsonl and goals.jsonl, and the first seed's images (the level
# pictures and coverage records the report shows). Checkpoints, GIFs and TensorBoard files stay
# out. A restored cell has no checkpoint, so `zone sweep` counts it unfinished: run the sweep
# on the others only, with `--cells $(bash experiments/study/logs.sh missing PART)`.
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: logs.sh {save|restore|missing} PART" >&2; exit 2; }
action=$1 part=$2
spec=experiments/study/$part.toml
runs=runs/study/$part
logs=experiments/study/logs/$part
[ -f "$spec" ] || { echo "logs.sh: no spec $spec" >&2; exit 2; }

cells() {  # the spec's cells, one name per line
  python -c "import sys; from zone.run.sweep import load_spec; print('\n'.join(c.name for c in load_spec(sys.argv[1])))" "$spec"
}

finished() {  # the cells whose every seed has its final update logged and checkpointed
  python -c "
import sys
from pathlib import Path
from zone.run.sweep import cell_finished, load_spec
print('\n'.join(c.name for c in load_spec(sys.argv[1]) if cell_finished(Path(sys.argv[2]), c)))" "$spec" "$runs"
}

case $action in
  save)
    mkdir -p "$logs"
    for cell in $(finished); do
      archive=$logs/$cell.tar.xz
      [ -f "$archive" ] && continue
      files=$(cd "$runs" && find "$cell" -maxdepth 2 \( -name config.json -o -name run.json \
                -o -name metrics.jsonl -o -name goals.jsonl \) | sort)
      first=$(cd "$runs" && find "$cell" -mindepth 1 -maxdepth 1 -name 'seed_*' | sort -V | head -1)
      images=$(cd "$runs" && find "$first/images" -maxdepth 1 \( -name '*.png' -o -name '*.json' \) 2>/dev/null | sort)
      # Written beside the archive and renamed, so an interrupted save leaves no partial archive.
      (cd "$runs" && tar -cJf - $files $images) > "$archive.tmp"
      mv "$archive.tmp" "$archive"
      echo "kept $archive ($(du -k "$archive" | cut -f1) KB)"
    done ;;
  restore)
    mkdir -p "$runs"
    for archive in "$logs"/*.tar.xz; do
      [ -f "$archive" ] || continue
      tar -xJf "$archive" -C "$runs"
      echo "restored $(basename "$archive" .tar.xz) into $runs"
    done ;;
  missing)
    for cell in $(cells); do
      [ -f "$logs/$cell.tar.xz" ] || echo "$cell"
    done ;;
  *) echo "logs.sh: unknown action $action (save, restore or missing)" >&2; exit 2 ;;
esac
