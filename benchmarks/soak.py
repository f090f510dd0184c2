"""Soak: does a long run's memory or file count grow? A benchmark, not a test (issue 11).

    python benchmarks/soak.py [--algo dr|paired|both] [--updates N] [--every 50] [--out FILE.json]

Runs ``zone train --preset cpu --algo ALGO --total-steps S --run-dir TMP --no-progress --no-gifs``
as a child process (tensorboard on, as real runs have it), with S the student steps of exactly
``--updates`` updates (default 2,000 for DR, 300 for PAIRED; an update of the ``cpu`` preset is
num_levels x ppo.num_steps protagonist steps, checked against ``zone.run.train.updates_for``).
It polls the run's ``metrics.jsonl`` 20 times a second. At every multiple k of ``--every``
updates it samples the child while it computes update k: from the moment row k - 1 is logged until
row k is, every 10 ms, its resident memory (``VmRSS`` of ``/proc/PID/status``, and its anonymous
part ``RssAnon``) and what its file descriptors point to (``/proc/PID/fd``; the metrics log's own
append, open for a moment each update, is not counted). A sample is that window's peak and floor of
resident memory and the files open through the whole window (a file open for part of it, such
as an image being written, is listed apart). A single reading would not do: within one update
the resident memory swings by 10-20%, so where in the update a reading fell would decide the
figure. At the ``cpu`` preset the window of every 50th update also holds that update's held-out
evaluation and the writing of its images; its checkpoint comes after row k, outside it.
A window that the poll began late (past row k - 1) is marked late and labelled with its own update.

Warm-up: the samples in the first 20% of the updates (DR: 400, PAIRED: 60) are warm-up (the
first compiles, the first evaluation, checkpoint and images; allocator pools filling). After it,
the reference is the first sample past the warm-up, and the figure is the largest deviation of any
later sample from it, in %: PASS when it is within 5% for the resident memory's peak and for open
files (the floor and the anonymous part are printed, not judged). ``--out`` keeps every sample,
with the files that were open, as JSON.
Prints the machine (CPU model, cores, zone's git commit), the table of samples and the verdicts.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

DEFAULT_UPDATES = {"dr": 2000, "paired": 300}
WARMUP_FRACTION = 0.2
TOLERANCE = 0.05
POLL_SECONDS = 0.05
WINDOW_SECONDS = 0.01
REPO = Path(__file__).resolve().parents[1]


def git_commit() -> str:
    """zone's commit, read from .git without running git (HEAD, a loose ref or packed-refs)."""
    git = REPO / ".git"
    try:
        if git.is_file():  # a worktree: "gitdir: PATH"
            git = (REPO / git.read_text().split(":", 1)[1].strip()).resolve()
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head[:12]
        ref = head.split(None, 1)[1]
        directories = [git]
        if (git / "commondir").exists():  # a worktree's branches live in the main .git
            directories.append((git / (git / "commondir").read_text().strip()).resolve())
        for directory in directories:
            if (directory / ref).exists():
                return (directory / ref).read_text().strip()[:12]
            packed = directory / "packed-refs"
            if packed.exists():
                for line in packed.read_text().splitlines():
                    if line.endswith(" " + ref):
                        return line.split()[0][:12]
    except (OSError, IndexError):
        pass
    return "unknown"


def machine() -> str:
    from zone.bench import cpu_model

    cpu = cpu_model()
    commit = git_commit()
    try:
        with open("/proc/meminfo") as f:
            total = int(f.readline().split()[1]) / 2**20
        memory = f", {total:.0f} GB"
    except (OSError, ValueError, IndexError):
        memory = ""
    try:
        from importlib.metadata import version
        jax = f", jax {version('jax')}"
    except Exception:  # noqa: BLE001 - only a label
        jax = ""
    return (f"{cpu}, {os.cpu_count()} cores{memory}, Python {platform.python_version()}{jax}, "
            f"zone {commit}")


def steps_for(algo: str, updates: int) -> int:
    """The ``--total-steps`` that makes a ``cpu`` preset run of ``algo`` train exactly
    ``updates`` updates."""
    import dataclasses

    from zone.run.config import preset
    from zone.run.train import updates_for

    config = preset("cpu", algo)
    steps = updates * config.num_levels * config.ppo.num_steps
    got = updates_for(dataclasses.replace(config, total_steps=steps))
    if got != updates:
        raise SystemExit(f"{algo}: --total-steps {steps} gives {got} updates, not {updates}")
    return steps


def status(pid: int) -> dict:
    """Resident memory (MB: total, anonymous, file-backed; the peak so far) and threads of
    process ``pid`` now, from ``/proc/PID/status``."""
    fields = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            fields[key] = value.split()
    kb = lambda name: int(fields[name][0]) / 1024 if name in fields else 0.0
    return {"rss_mb": kb("VmRSS"), "anon_mb": kb("RssAnon"), "file_mb": kb("RssFile"),
            "hwm_mb": kb("VmHWM"), "threads": int(fields.get("Threads", ["0"])[0])}


def open_files(pid: int, log: Path) -> list[str]:
    """What process ``pid``'s file descriptors point to, less one descriptor on ``log`` (the
    metrics log's append, open for a moment once per update; a second one would be a leak)."""
    targets = []
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            targets.append(os.readlink(f"/proc/{pid}/fd/{fd}"))
        except OSError:  # closed meanwhile
            pass
    if str(log) in targets:
        targets.remove(str(log))
    return sorted(targets)


def window(pid: int, tail: "LogTail", update: int) -> dict:
    """Samples process ``pid`` every ``WINDOW_SECONDS`` while it computes ``update`` (until the
    log has its row): the peak and floor of resident and anonymous memory, the files open through
    the whole window, and those open for part of it (an image being written)."""
    start, rows = time.perf_counter(), []
    while True:
        rows.append({**status(pid), "fds": open_files(pid, tail.path)})
        if tail.poll() >= update:
            break
        time.sleep(WINDOW_SECONDS)
    counts = [len(r["fds"]) for r in rows]
    held, seen = Counter(rows[0]["fds"]), Counter()  # with multiplicity: stdout, stderr
    for r in rows:
        held &= Counter(r["fds"])
        seen |= Counter(r["fds"])
    return {"rss_mb": max(r["rss_mb"] for r in rows), "rss_floor_mb": min(r["rss_mb"] for r in rows),
            "anon_mb": max(r["anon_mb"] for r in rows), "anon_floor_mb": min(r["anon_mb"] for r in rows),
            "file_mb": max(r["file_mb"] for r in rows), "hwm_mb": rows[-1]["hwm_mb"],
            "threads": max(r["threads"] for r in rows),
            "open_files": sum(held.values()), "open_files_max": max(counts),
            "fds": sorted(held.elements()), "fds_passing": sorted((seen - held).elements()),
            "window_seconds": time.perf_counter() - start, "window_samples": len(rows)}


class LogTail:
    """The last update that ``metrics.jsonl`` has a whole row for, read incrementally."""

    def __init__(self, path: Path):
        self.path, self.offset, self.rest, self.update = path, 0, b"", 0

    def poll(self) -> int:
        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                data = f.read()
        except FileNotFoundError:
            return self.update
        self.offset += len(data)
        *lines, self.rest = (self.rest + data).split(b"\n")
        for line in lines:
            if line.strip():
                try:
                    self.update = max(self.update, int(json.loads(line)["update"]))
                except (ValueError, KeyError):
                    pass
        return self.update


def soak(algo: str, updates: int, every: int, keep: str | None) -> dict:
    steps = steps_for(algo, updates)
    run_dir = Path(keep) if keep else Path(tempfile.mkdtemp(prefix=f"zone-soak-{algo}-"))
    command = [sys.executable, "-m", "zone.cli", "train", "--preset", "cpu", "--algo", algo,
               "--total-steps", str(steps), "--run-dir", str(run_dir), "--no-progress", "--no-gifs"]
    shown = " ".join(["zone"] + command[3:])
    print(f"\n{algo}: {updates} updates = {steps:,} steps; {shown}", flush=True)
    child_log = open(run_dir.parent / f"{run_dir.name}.log", "wb")
    start = time.perf_counter()
    child = subprocess.Popen(command, stdout=child_log, stderr=subprocess.STDOUT)
    tail, samples, next_at = LogTail(run_dir / "metrics.jsonl"), [], every
    while child.poll() is None:
        update = tail.poll()
        if update >= next_at - 1:
            late = update >= next_at  # the poll missed row next_at - 1: this window is later's
            at = time.perf_counter() - start
            try:
                row = {"update": update + 1, "late": late, "seconds": at,
                       **window(child.pid, tail, update + 1)}
            except (FileNotFoundError, ProcessLookupError):  # the child ended meanwhile
                break
            samples.append(row)
            print(f"  update {row['update']:5d} {at:7.0f} s  RSS {row['rss_floor_mb']:7.1f}"
                  f"..{row['rss_mb']:7.1f} MB (anon ..{row['anon_mb']:7.1f}, file {row['file_mb']:6.1f})"
                  f"  open files {row['open_files']:3d}  threads {row['threads']}"
                  f"  [{row['window_seconds']:.2f} s, {row['window_samples']} samples]"
                  f"{'  (late)' if late else ''}", flush=True)
            next_at = (row["update"] // every + 1) * every
        else:
            time.sleep(POLL_SECONDS)
    code = child.wait()
    child_log.close()
    wall = time.perf_counter() - start
    tail.poll()
    if code != 0:
        print(f"  the run failed (exit {code}); its output: {child_log.name}")
    return {"algo": algo, "updates": updates, "steps": steps, "command": shown,
            "run_dir": str(run_dir), "exit_code": code, "wall_seconds": wall,
            "last_update": tail.update, "samples": samples, **verdict(samples, updates)}


def verdict(samples: list[dict], updates: int) -> dict:
    """The warm-up cut, the reference sample and the largest post-warm-up deviation from it
    (in %) of resident memory (the windows' peaks) and of open files (the windows' most),
    each against the 5% tolerance; the windows' floors and anonymous memory for the record."""
    cut = WARMUP_FRACTION * updates
    after = [s for s in samples if s["update"] > cut]
    if len(after) < 2:
        return {"warmup_until": cut, "ok": False, "note": "fewer than two samples after warm-up"}
    result = {"warmup_until": cut, "reference_update": after[0]["update"],
              "fds_reference": after[0]["fds"],
              "fds_not_in_reference": sorted({fd for s in after for fd in s["fds"]}
                                             - set(after[0]["fds"])),
              "fds_passing": sorted({fd for s in after for fd in s["fds_passing"]})}
    for name in ("rss_mb", "rss_floor_mb", "anon_mb", "open_files"):
        ref = after[0][name]
        deviations = [100 * (s[name] - ref) / ref for s in after]
        worst = max(deviations, key=abs)
        result[name] = {"reference": ref, "min": min(s[name] for s in after),
                        "max": max(s[name] for s in after), "max_deviation_pct": worst,
                        "last_deviation_pct": deviations[-1],
                        "pass": abs(worst) <= 100 * TOLERANCE}
    result["ok"] = result["rss_mb"]["pass"] and result["open_files"]["pass"]
    return result


def report(run: dict) -> None:
    print(f"\n{run['algo']}: {run['last_update']} of {run['updates']} updates in "
          f"{run['wall_seconds'] / 60:.1f} min (exit {run['exit_code']}); {run['command']}")
    print(f"{'update':>7} {'RSS peak MB':>11} {'RSS floor MB':>12} {'anon peak MB':>12} "
          f"{'open files':>10}  {'window s':>8}")
    for s in run["samples"]:
        mark = " (warm-up)" if s["update"] <= run["warmup_until"] else ""
        mark += " (late)" if s.get("late") else ""
        print(f"{s['update']:>7} {s['rss_mb']:>11.1f} {s['rss_floor_mb']:>12.1f} "
              f"{s['anon_mb']:>12.1f} {s['open_files']:>10}  {s['window_seconds']:8.2f}{mark}")
    if "rss_mb" not in run:
        print(f"verdict: FAIL ({run.get('note')})")
        return
    print(f"warm-up: the first {WARMUP_FRACTION:.0%} of updates (to update {run['warmup_until']:.0f}); "
          f"reference: the sample at update {run['reference_update']}")
    for name, label, judged in (("rss_mb", "resident memory, peak", True),
                                ("rss_floor_mb", "resident memory, floor", False),
                                ("anon_mb", "anonymous memory, peak", False),
                                ("open_files", "open files", True)):
        r = run[name]
        mark = ("PASS" if r["pass"] else "FAIL") if judged else "(not judged)"
        print(f"{label:23s} {r['reference']:7.1f} -> {r['min']:.1f}..{r['max']:.1f}  "
              f"max deviation {r['max_deviation_pct']:+6.2f}%  last {r['last_deviation_pct']:+6.2f}%  "
              f"{mark}")
    if run["fds_not_in_reference"]:
        print(f"open after the reference only: {', '.join(run['fds_not_in_reference'])}")
    if run["fds_passing"]:
        passing = run["fds_passing"]
        shown = ", ".join(passing[:2]) + (f" and {len(passing) - 2} more" if len(passing) > 2 else "")
        print(f"open for part of a window only (not counted): {shown}")
    ok = run["ok"] and run["exit_code"] == 0 and run["last_update"] == run["updates"]
    print(f"verdict: {'PASS' if ok else 'FAIL'} (within {TOLERANCE:.0%}, after warm-up)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=("dr", "paired", "both"), default="both")
    parser.add_argument("--updates", type=int, default=None,
                        help="updates per run (default: 2000 for DR, 300 for PAIRED)")
    parser.add_argument("--every", type=int, default=50, help="updates between samples (>= 2)")
    parser.add_argument("--out", default=None, help="write the samples and verdicts as JSON here")
    parser.add_argument("--run-dir", default=None,
                        help="the run directory (one algo only; default: a new temporary one)")
    args = parser.parse_args()
    if args.every < 2:
        parser.error("--every must be at least 2")
    algos = ("dr", "paired") if args.algo == "both" else (args.algo,)
    if args.run_dir and len(algos) > 1:
        parser.error("--run-dir needs a single --algo")
    print(f"machine: {machine()}")
    print(f"date: {datetime.datetime.now().isoformat(timespec='seconds')}")
    runs = []
    for algo in algos:
        runs.append(soak(algo, args.updates or DEFAULT_UPDATES[algo], args.every, args.run_dir))
        if args.out:  # after each run, so that a long soak keeps what it has measured
            Path(args.out).write_text(json.dumps({"machine": machine(), "runs": runs}, indent=1))
    for run in runs:
        report(run)


if __name__ == "__main__":
    main()
