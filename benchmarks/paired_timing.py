"""Is one version's full evaluation faster than another's? Two checkouts timed side by side.

    python benchmarks/paired_timing.py OLD_CHECKOUT NEW_CHECKOUT [--rounds 40]

A machine whose speed drifts (a shared VM: this project's showed ~50 % steal time and 1.5x
swings within minutes) makes two benchmark runs taken one after the other incomparable. Here
one child process per checkout builds the four ``qdtraj bench`` cases (the box hinge and slider,
panda and floating gripper), then the two evaluate the handle genotype in turn, case by case,
the order alternating each round: both see the same machine state. For each case it prints the
median PhysX share of each version's full-length evaluations (``qdtraj bench``'s measure), the
median of the paired share differences, how many repeats of each reached 0.8, and the time
outside PhysX (minimum and median).

Both checkouts run with this Python. A checkout's own code is imported, not the installed
package: the child drops the editable install's import hook and puts the checkout first on
``sys.path`` (``qdtraj_maniskill/__init__.py`` finds ``envs/`` beside it in a source checkout),
and refuses to run if a module still comes from elsewhere.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

CASES = [
    ("hinge_close", "floating_panda_gripper"),
    ("slider_open", "floating_panda_gripper"),
    ("hinge_close", "panda"),
    ("slider_open", "panda"),
]


def _child(root: str) -> None:
    """Evaluates case ``i`` once per line ``i`` read; prints ``wall physics`` seconds."""
    sys.meta_path[:] = [finder for finder in sys.meta_path if "editable" not in getattr(finder, "__name__", "").lower()]
    sys.path.insert(0, root)
    import time

    import qdtraj_maniskill.envs.cpu_io
    from qdtraj_maniskill.assets.box_handles import handle_genotype
    from qdtraj_maniskill.evaluation.evaluator import Evaluator

    for module in (qdtraj_maniskill, qdtraj_maniskill.envs.cpu_io):
        if not Path(module.__file__).resolve().is_relative_to(Path(root).resolve()):
            raise SystemExit(f"paired_timing: {module.__name__} comes from {module.__file__}, not from {root}")
    evaluators = []
    for task, robot in CASES:
        evaluator = Evaluator(f"experimental_box:{task}", robot=robot, num_workers=0, seed=0)
        genotype = handle_genotype(task)
        evaluator.evaluate(genotype)  # warm-up
        evaluators.append((evaluator, genotype))
    print("ready", flush=True)
    for line in sys.stdin:
        evaluator, genotype = evaluators[int(line)]
        physics_before = evaluator.timing()["physics_s"]
        started = time.perf_counter()
        evaluator.evaluate(genotype)
        wall = time.perf_counter() - started
        print(f"{wall!r} {evaluator.timing()['physics_s'] - physics_before!r}", flush=True)


def compare(old: str, new: str, rounds: int) -> list[str]:
    """The report lines for checkouts ``old`` and ``new`` after ``rounds`` rounds."""
    for root in (old, new):
        if (
            not (Path(root) / "envs" / "cpu_io.py").is_file()
            or not (Path(root) / "qdtraj_maniskill" / "__init__.py").is_file()
        ):
            raise SystemExit(
                f"paired_timing: {root} is not a qdtraj-maniskill checkout (no envs/cpu_io.py or qdtraj_maniskill/)"
            )
    children = {
        name: subprocess.Popen(
            [sys.executable, __file__, "--child", root], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        for name, root in (("old", old), ("new", new))
    }
    try:
        for name, child in children.items():
            if child.stdout.readline().strip() != "ready":
                raise SystemExit(f"paired_timing: the {name} checkout's process did not start (its error is above)")
        samples = {(name, case): [] for name in children for case in range(len(CASES))}
        for round_index in range(rounds):
            for case in range(len(CASES)):
                for name in ("old", "new") if round_index % 2 == 0 else ("new", "old"):
                    child = children[name]
                    child.stdin.write(f"{case}\n")
                    child.stdin.flush()
                    wall, physics = map(float, child.stdout.readline().split())
                    samples[(name, case)].append((wall, physics))
    finally:
        for child in children.values():
            child.stdin.close()
            child.wait()
    lines = []
    for case, (task, robot) in enumerate(CASES):
        shares = {name: [physics / wall for wall, physics in samples[(name, case)]] for name in children}
        outside = {name: [(wall - physics) * 1e3 for wall, physics in samples[(name, case)]] for name in children}
        gain = statistics.median(b - a for a, b in zip(shares["old"], shares["new"]))
        lines.append(
            f"{task}/{robot}: PhysX share old {statistics.median(shares['old']):.3f} new "
            f"{statistics.median(shares['new']):.3f} "
            f"(median paired difference {gain:+.3f}; >= 0.8 in {sum(s >= 0.8 for s in shares['old'])}/{rounds} old, "
            f"{sum(s >= 0.8 for s in shares['new'])}/{rounds} new) | outside PhysX, ms: old min "
            f"{min(outside['old']):.1f} "
            f"median {statistics.median(outside['old']):.1f}, new min {min(outside['new']):.1f} median "
            f"{statistics.median(outside['new']):.1f}"
        )
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="paired_timing.py", description=__doc__.splitlines()[0])
    parser.add_argument("old", help="the checkout to compare against (a git worktree of the earlier commit)")
    parser.add_argument("new", nargs="?", help="the checkout under test")
    parser.add_argument("--rounds", type=int, default=40, help="evaluations of each case by each version (default: 40)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return _child(args.old)
    if args.new is None:
        parser.error("two checkouts are needed: OLD NEW")
    if args.rounds < 1:
        parser.error(f"--rounds must be >= 1, got {args.rounds}")
    print("\n".join(compare(args.old, args.new, args.rounds)))


if __name__ == "__main__":
    # Run as a file, this folder would come first on sys.path: keep its modules from shadowing others.
    _here = str(Path(__file__).resolve().parent)
    sys.path[:] = [entry for entry in sys.path if str(Path(entry or ".").resolve()) != _here]
    main()
