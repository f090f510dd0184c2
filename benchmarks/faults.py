"""Faults at random moments: does a run that is killed, stopped or starved of disk again and
again, and restarted each time with the same command plus ``--resume``, end where it would have
ended? A benchmark, not a test (issue 27).

    python benchmarks/faults.py [--loops paired goalgan] [--faults 12] [--seed 0] [--out FILE.json]

For each loop (PAIRED+REJECT+GRAD on the maze; Goal GAN on the point U-maze), at a small size:

1. The run uninterrupted, in a folder of its own: its ``metrics.jsonl`` is the reference, and
   its wall time sets the window faults are drawn in.
2. The same command in a run folder on a small filesystem (a tmpfs mounted for the purpose),
   hit by ``--faults`` faults in turn, drawn at random (``--seed``): SIGKILL, SIGTERM or a full
   disk, each at a moment uniform over the restarted process's expected life (the uninterrupted
   run's start-up, then its time per update times the updates left), so a fault may land in the
   start-up, before the first checkpoint, inside a checkpoint's write or an evaluation.
   A full disk is a file filling the filesystem: the run must stop with exit status 2 and one
   line naming a path in its folder and ENOSPC (beside, at most, the warning that it took over
   a killed run's lock), or, where the disk filled after the run's last write, end as usual;
   the file is then removed. After each fault the
   checkpoints left behind must load (``zone.run.files.read_checkpoint_header``), and the run is
   restarted with the same command plus ``--resume``. A fault that comes after the run ended is
   not counted: that run's metrics must equal the reference's, and the run starts over in a
   fresh folder.
3. Once the faults are spent, the run is resumed to its end: its metrics must equal the
   reference's line for line, timing fields aside, and no temporary file of a write killed
   half way may be left in its folder.

Where no tmpfs can be mounted (not root, a container without the capability), full disks are
skipped, saying so, and the other faults run in a temporary folder.
Prints the machine, every fault (kind, moment, exit status, the update of the checkpoint it left,
the full disk's line), and per loop the faults survived and the verdict.
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from soak import machine  # noqa: E402  (the benchmarks' common machine line)

FILESYSTEM_MB = 128
TIMING_FIELDS = ("sps", "time")
FAULTS = ("SIGKILL", "SIGTERM", "full disk")
# Small runs of each loop: a minute or two uninterrupted on two cores, a checkpoint every 2
# updates, one update per compiled chunk, an evaluation every 4.
COMMON = ["--no-progress", "--no-gifs", "--no-tensorboard", "--updates-per-chunk", "1",
          "--checkpoint-every", "2", "--images-every", "4"]
LOOPS = {
    "paired": ["--preset", "cpu", "--algo", "paired", "--zone", "reject+grad", "--rounds", "24",
               "--num-levels", "8", "--ppo.num-steps", "128", "--eval.every", "4",
               "--eval.episodes", "10", "--eval-mazes", "SixteenRooms", "Labyrinth"],
    "goalgan": ["--preset", "cpu", "--algo", "goalgan", "--world", "point-umaze", "--rounds", "16",
                "--goals.batch-steps", "2000", "--goals.pretrain-states", "1000",
                "--goals.on-policy-states", "1000", "--goals.eval-episodes", "1",
                "--gan.gan-iterations", "50", "--gan.num-new-goals", "40",
                "--gan.num-old-goals", "20", "--eval.every", "4"],
}


def rows(run_dir: Path) -> list[dict]:
    """The run's metrics rows, timing aside; a torn last line (a kill mid-write, which the
    resumed run cuts away) is left out."""
    path = run_dir / "metrics.jsonl"
    if not path.exists():
        return []
    out = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            out.append({k: v for k, v in json.loads(line).items() if k not in TIMING_FIELDS})
        except ValueError:
            break
    return out


def train(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "zone.cli", "train", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def checkpoint_updates(run_dir: Path) -> list[int]:
    """The update of each checkpoint in the folder; raises if one does not load."""
    from zone.run.files import checkpoint_candidates, read_checkpoint_header
    return [read_checkpoint_header(path)[0]["update"] for path in checkpoint_candidates(run_dir)]


def fill(where: Path) -> Path:
    """Fills the filesystem at ``where`` to the last byte; returns the filler file."""
    filler = where / "filler"
    try:
        with open(filler, "wb") as f:
            while True:
                f.write(b"\0" * (1 << 16))
                f.flush()
    except OSError:  # full (the run's own files may have filled the last bytes first)
        pass
    return filler


class Filesystem:
    """A tmpfs of ``FILESYSTEM_MB`` MB for the faulted run, or a plain temporary folder (no full
    disks) where none can be mounted."""

    def __init__(self, root: Path):
        self.path = root / "fs"
        self.path.mkdir(parents=True)
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={FILESYSTEM_MB}m", "tmpfs",
                               str(self.path)], capture_output=True, text=True)
        self.mounted = done.returncode == 0
        self.why_not = "" if self.mounted else (done.stderr.strip() or "mount failed")

    def close(self) -> None:
        if self.mounted:
            subprocess.run(["umount", "-l", str(self.path)], capture_output=True)


def one_fault(kind: str, args: list[str], run_dir: Path, fs: Filesystem, at: float,
              updates: int) -> dict:
    """Starts the run (``updates`` long), brings ``kind`` at ``at`` seconds, and returns what
    happened."""
    proc = train(args)
    started = time.perf_counter()
    while proc.poll() is None and time.perf_counter() - started < at:
        time.sleep(0.01)
    record = {"fault": kind, "at_s": round(at, 2)}
    if proc.poll() is not None:
        _, stderr = proc.communicate()
        record.update(status=proc.returncode, landed=False, stderr=stderr.strip()[-300:])
        return record
    filler = None
    if kind == "SIGKILL":
        proc.send_signal(signal.SIGKILL)
    elif kind == "SIGTERM":
        proc.send_signal(signal.SIGTERM)
    else:
        filler = fill(fs.path)
    try:
        _, stderr = proc.communicate(timeout=600)
    finally:
        if filler is not None:
            filler.unlink(missing_ok=True)
    lines = [line for line in stderr.splitlines() if line.strip()]
    record.update(status=proc.returncode, landed=True, checkpoints=checkpoint_updates(run_dir),
                  rows=len(rows(run_dir)))
    if kind == "full disk":
        record["line"] = lines[-1] if lines else ""
        # A full disk that came while the run wrote nothing (compiling, training a chunk) is
        # met only at its next write; either way the run must stop in one line naming its file.
        # (A restart after a SIGKILL may warn first that it takes over the dead run's lock.)
        errors = [line for line in lines if not line.startswith("zone: warning:")]
        # A disk that fills after the run's last write (its final checkpoint) stops nothing.
        finished = proc.returncode == 0 and not errors and record["rows"] == updates
        record["ok"] = finished or (proc.returncode == 2 and len(errors) == 1
                                    and "ENOSPC" in errors[0] and str(run_dir) in errors[0])
    elif kind == "SIGTERM":
        record["ok"] = proc.returncode in (128 + signal.SIGTERM, -signal.SIGTERM, 0)
    else:
        record["ok"] = proc.returncode == -signal.SIGKILL
    if not record["ok"]:
        record["stderr"] = stderr.strip()[-500:]
    return record


def soak_loop(name: str, faults: int, rng: random.Random, root: Path) -> dict:
    base = LOOPS[name] + COMMON
    reference_dir = root / f"{name}-uninterrupted"
    began = time.perf_counter()
    proc = train(base + ["--run-dir", str(reference_dir)])
    startup = None
    while proc.poll() is None:
        if startup is None and rows(reference_dir):
            startup = time.perf_counter() - began
        time.sleep(0.01)
    duration = time.perf_counter() - began
    _, stderr = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"{name}: the uninterrupted run failed: {stderr.strip()[-500:]}")
    reference = rows(reference_dir)
    startup = duration if startup is None else startup
    print(f"\n{name}: uninterrupted run {duration:.0f} s ({startup:.0f} s to its first row), "
          f"{len(reference)} updates", flush=True)

    fs = Filesystem(root / name)
    kinds = FAULTS if fs.mounted else FAULTS[:2]
    if not fs.mounted:
        print(f"  no small filesystem ({fs.why_not}): full disks skipped", flush=True)
    run_dir = fs.path / "run"
    args = base + ["--run-dir", str(run_dir)]
    records, landed, ends = [], 0, []
    try:
        while landed < faults:
            kind = rng.choice(kinds)
            # Uniform over what is left of the run: its start-up, then its remaining updates.
            left = 1 - len(rows(run_dir)) / len(reference) if run_dir.exists() else 1
            at = rng.uniform(0, startup + (duration - startup) * left)
            record = one_fault(kind, args if not records else args + ["--resume"], run_dir, fs, at,
                               len(reference))
            records.append(record)
            landed += record["landed"]
            print(f"  {kind:9s} at {at:6.1f} s: status {record['status']}, "
                  + (f"checkpoints {record.get('checkpoints')}, rows {record.get('rows')}"
                     f"{', ' + record['line'] if 'line' in record else ''}"
                     f" -> {'ok' if record['ok'] else 'FAILED'}" if record["landed"]
                     else "the run had ended: not counted"), flush=True)
            if record["landed"] and not record["ok"]:
                break
            if not record["landed"]:
                # The run finished between faults: its end must be the uninterrupted one's too;
                # then it starts over in a fresh folder, so that the next fault lands.
                ends.append(record["status"] == 0 and rows(run_dir) == reference)
                shutil.rmtree(run_dir)
                records.append({"fault": "restart", "landed": False})
        final = subprocess.run([sys.executable, "-m", "zone.cli", "train", *args, "--resume"],
                               capture_output=True, text=True)
        ends.append(final.returncode == 0 and rows(run_dir) == reference)
        same = all(ends)
        # A write killed half way leaves its temporary file; the resumed writer removes it.
        leftovers = [str(p) for p in (*run_dir.glob(".*.tmp"), *run_dir.glob("*/.*.tmp"))]
    finally:
        fs.close()
    survived = sum(1 for r in records if r.get("landed") and r.get("ok"))
    counts = {kind: sum(1 for r in records if r.get("landed") and r["fault"] == kind)
              for kind in kinds}
    verdict = "PASS" if same and survived == landed and not leftovers else "FAIL"
    print(f"  {name}: {survived} of {landed} faults survived ({counts}); "
          f"{sum(ends)} of {len(ends)} ends equal the uninterrupted run's; "
          f"{len(leftovers)} temporary files left behind: {verdict}", flush=True)
    if final.returncode != 0:
        print(f"  the last resume failed: {final.stderr.strip()[-500:]}", flush=True)
    return {"loop": name, "command": base, "uninterrupted_s": round(duration, 1),
            "updates": len(reference), "faults": records, "survived": survived,
            "landed": landed, "by_kind": counts, "ends": ends, "same_end": same,
            "leftovers": leftovers,
            "verdict": verdict,
            "full_disk": fs.mounted}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--loops", nargs="+", choices=tuple(LOOPS), default=list(LOOPS))
    parser.add_argument("--faults", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    print(time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as root:
        results = [soak_loop(name, args.faults, rng, Path(root)) for name in args.loops]
    if args.out:
        args.out.write_text(json.dumps({"machine": machine(), "results": results}, indent=2))
    return 0 if all(r["verdict"] == "PASS" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
