"""Soak test of run folders under concurrent writers and SIGKILL (a benchmark script, not a test).

``python -m benchmarks.bench_soak`` starts 8 ``qdtraj run`` processes at once
into 4 folders (two per folder, the same settings), kills random ones at random moments with
SIGKILL, and keeps starting two writers per unfinished folder (``--resume`` once a checkpoint
exists) until every folder is finished. It then checks each folder: ``history.csv`` has one row
per generation, in order; ``summary.json`` and ``checkpoint.pt`` agree on the generations; no
temporary files are left; and the archive equals that of an uninterrupted run with the same seed.
It prints the number of processes started, killed and refused by the folder lock.

Small runs of the real simulator (floating gripper, in-process evaluation), meant for a loaded
2-core machine; run it under ``nice``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import torch

from qdtraj_maniskill.experiments.run import ARCHIVE_FILE, CHECKPOINT_FILE, HISTORY_FILE, SUMMARY_FILE
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.checkpoint import load_checkpoint


def _command(out: Path, seed: int, args: argparse.Namespace, resume: bool) -> list[str]:
    base = [sys.executable, "-m", "qdtraj_maniskill.cli", "run", "--no-progress"]
    if resume:
        return [*base, "--resume", str(out)]
    return [*base, "--task", args.task, "--robot", args.robot,
            "--generations", str(args.generations), "--batch-size", str(args.batch_size),
            "--checkpoint-every", str(args.checkpoint_every), "--num-workers", "0", "--seed", str(seed),
            "--out", str(out)]  # fmt: skip


def _finished(out: Path, generations: int) -> bool:
    try:
        return json.loads((out / SUMMARY_FILE).read_text())["generations"] == generations
    except (OSError, ValueError, KeyError):
        return False


def _same_archive(a: GridArchive, b: GridArchive) -> bool:
    def equal(x, y) -> bool:
        if isinstance(x, torch.Tensor):
            return isinstance(y, torch.Tensor) and x.dtype == y.dtype and torch.equal(x, y)
        if isinstance(x, dict):
            return isinstance(y, dict) and x.keys() == y.keys() and all(equal(x[k], y[k]) for k in x)
        return x == y

    return equal(a.state_dict(), b.state_dict())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="experimental_box:slider_open")
    parser.add_argument("--robot", default="floating_panda_gripper")
    parser.add_argument("--generations", type=int, default=6)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--checkpoint-every", type=int, default=2)
    parser.add_argument("--folders", type=int, default=4)
    parser.add_argument("--writers", type=int, default=2, help="processes started per folder in each round")
    parser.add_argument(
        "--kill-probability", type=float, default=0.6, help="chance that a process of a round is killed"
    )
    parser.add_argument("--max-kill-rounds", type=int, default=4, help="rounds with kills; later rounds run to the end")
    parser.add_argument("--seed", type=int, default=0, help="seeds the kill schedule")
    parser.add_argument("--dir", default=None, help="working folder (default: a temporary one, removed)")
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    root = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="qdtraj_soak_"))
    root.mkdir(parents=True, exist_ok=True)
    folders = [(root / f"folder{i}", i % 2) for i in range(args.folders)]  # two seeds: each shared by two folders
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    started = killed = refused = failed = 0
    started_at = time.monotonic()
    round_index = 0
    while True:
        todo = [(out, seed) for out, seed in folders if not _finished(out, args.generations)]
        if not todo:
            break
        kills_allowed = round_index < args.max_kill_rounds
        processes = []
        for out, seed in todo:
            for _ in range(args.writers):
                resume = (out / CHECKPOINT_FILE).exists()
                process = subprocess.Popen(
                    _command(out, seed, args, resume),
                    env=env,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE,
                    text=True,
                )
                kill_at = (
                    time.monotonic() + rng.uniform(1.0, 40.0)
                    if kills_allowed and rng.random() < args.kill_probability
                    else None
                )
                processes.append((process, kill_at))
                started += 1
        while any(p.poll() is None for p, _ in processes):
            now = time.monotonic()
            for process, kill_at in processes:
                if kill_at is not None and now >= kill_at and process.poll() is None:
                    process.send_signal(signal.SIGKILL)
            time.sleep(0.1)
        for process, _ in processes:
            err = process.stderr.read()
            if process.returncode == -signal.SIGKILL:
                killed += 1
            elif process.returncode == 2 and "in use by another writer" in err:
                refused += 1
            elif process.returncode != 0:
                failed += 1
                print(
                    f"round {round_index}: exit {process.returncode}: "
                    f"{err.strip().splitlines()[-1] if err.strip() else ''}",
                    file=sys.stderr,
                )
        print(
            f"round {round_index}: {len(processes)} processes, "
            f"{sum(_finished(o, args.generations) for o, _ in folders)}/{len(folders)} folders finished",
            file=sys.stderr,
        )
        round_index += 1

    references = {}
    for seed in sorted({seed for _, seed in folders}):
        out = root / f"reference_seed{seed}"
        subprocess.run(_command(out, seed, args, resume=False), env=env, check=True, stdout=subprocess.DEVNULL)
        references[seed] = GridArchive.load(out / ARCHIVE_FILE)
    problems = []
    for out, seed in folders:
        history = pd.read_csv(out / HISTORY_FILE)
        if history["generation"].tolist() != list(range(args.generations)):
            problems.append(f"{out.name}: history generations {history['generation'].tolist()}")
        if load_checkpoint(out / CHECKPOINT_FILE).generation != args.generations:
            problems.append(f"{out.name}: checkpoint generation differs")
        leftovers = [p.name for p in out.iterdir() if p.name.endswith(".tmp")]
        if leftovers:
            problems.append(f"{out.name}: temporary files left {leftovers}")
        if not _same_archive(GridArchive.load(out / ARCHIVE_FILE), references[seed]):
            problems.append(f"{out.name}: archive differs from the uninterrupted run of seed {seed}")
    print(
        f"{started} processes started ({killed} killed with SIGKILL, {refused} refused by the folder lock, {failed} "
        "other failures) "
        f"over {round_index} rounds into {len(folders)} folders in {time.monotonic() - started_at:.0f} s; "
        f"{len(folders) - len({p.split(':')[0] for p in problems})}/{len(folders)} folders consistent"
    )
    for problem in problems:
        print(f"  {problem}")
    if not args.dir:
        shutil.rmtree(root, ignore_errors=True)
    return 1 if problems or failed else 0


if __name__ == "__main__":
    sys.exit(main())
