"""Are evaluations bit-identical between two versions of the code? ``write`` on each, then ``compare``.

    python benchmarks/identity_check.py write OUT.pt [--partnet-dir DIR]
    python benchmarks/identity_check.py compare A.pt B.pt

``write`` evaluates fixed, seeded sets of genotypes in this process (CPU backend, one env at a
time) and saves every ``EvaluationResult`` field of every case to ``OUT.pt``. The cases cross
the built-in box's hinge and slider tasks and one PartNet-Mobility task (skipped, with a
message, when the dataset folder is absent) with the panda and the floating gripper and the
``adaptive``, ``where2act`` and ``vatmart`` interactions. Each case evaluates:

* ``random``: genotypes uniform in the task's search region, orientations uniform on SO(3)
  (most end at reset: unreachable or colliding starts);
* ``facing``: positions in the search region, the gripper approaching the object's front (+x)
  with a random roll (more of these grasp);
* ``grasping``: small mutations around grasps: the box's reference handle genotype, and the
  ``random`` and ``facing`` genotypes that grasped in this case's first pass.

A grasp seed is picked from results, so the same code picks the same seeds; where results
differ the genotypes differ too, and the comparison reports that.

``compare`` reports, for every field, whether it is bitwise equal (dtype, shape and bytes) in
every case both files hold, names the cases that differ, and exits 1 if any does. It only uses
the package's public API, so one copy of this file can be run by another checkout's Python
(a released install against a working tree).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import fields
from pathlib import Path

if __name__ == "__main__":
    # Run as a file, this folder would come first on sys.path: keep its modules from shadowing others.
    _here = Path(__file__).resolve().parent
    sys.path[:] = [entry for entry in sys.path if Path(entry or ".").resolve() != _here]

import torch  # noqa: E402

TASKS = ("experimental_box:hinge_close", "experimental_box:slider_open", "partnet_sample:microwave_7128_door_close")
ROBOTS = ("panda", "floating_panda_gripper")
INTERACTIONS = ("adaptive", "where2act", "vatmart")
SEED = 0
PER_SET = 6
"""Genotypes in each of the random, facing and grasping sets of a case."""
FORMAT = "qdtraj-identity-check/1"


def _generator(*parts: object) -> torch.Generator:
    """A generator seeded from the case and the set's name (stable across Python runs)."""
    return torch.Generator().manual_seed(sum((i + 1) * ord(c) for i, c in enumerate("/".join(map(str, parts)))) + SEED)


def _normalised(genotypes: torch.Tensor) -> torch.Tensor:
    out = genotypes.clone()
    out[:, 3:] = out[:, 3:] / out[:, 3:].norm(dim=1, keepdim=True)
    return out


def _random(low: torch.Tensor, high: torch.Tensor, n: int, generator: torch.Generator) -> torch.Tensor:
    position = low + (high - low) * torch.rand(n, 3, generator=generator)
    return _normalised(torch.cat([position, torch.randn(n, 4, generator=generator)], dim=1))


def _facing(low: torch.Tensor, high: torch.Tensor, n: int, generator: torch.Generator) -> torch.Tensor:
    """The TCP's z axis along +x (towards the object's front), rolled about it at random."""
    position = low + (high - low) * torch.rand(n, 3, generator=generator)
    roll = (torch.rand(n, generator=generator) * 2 - 1) * math.pi
    # (rotation about x by roll) * (rotation about y by +90 deg): approach +x, fingers rolled.
    c, s = torch.cos(roll / 2), torch.sin(roll / 2)
    h = math.sqrt(0.5)
    quat = torch.stack([c * h, s * h, c * h, s * h], dim=1)
    return _normalised(torch.cat([position, quat + 0.05 * torch.randn(n, 4, generator=generator)], dim=1))


def _mutated(seeds: torch.Tensor, n: int, generator: torch.Generator) -> torch.Tensor:
    """``n`` genotypes cycling through ``seeds``: positions +- ~1 cm, quaternions perturbed by ~0.05."""
    base = seeds[torch.arange(n) % len(seeds)]
    noise = torch.cat(
        [0.01 * torch.randn(n, 3, generator=generator), 0.05 * torch.randn(n, 4, generator=generator)], dim=1
    )
    return _normalised(base + noise)


def _handle_seed(task: str) -> torch.Tensor | None:
    from qdtraj_maniskill.assets.box_handles import handle_genotype

    prefix, name = task.split(":")
    return handle_genotype(name) if prefix == "experimental_box" else None


def _as_rows(result) -> dict[str, torch.Tensor]:
    return {f.name: getattr(result, f.name).detach().cpu().clone() for f in fields(result)}


def _cat(parts: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    return {name: torch.cat([part[name] for part in parts]) for name in parts[0]}


def evaluate_case(task, robot: str, interaction: str, label: str) -> dict[str, torch.Tensor]:
    """Every result field of the case's random, facing and grasping genotypes, in that order."""
    from qdtraj_maniskill.evaluation.evaluator import Evaluator

    with Evaluator(task, robot=robot, num_workers=0, seed=SEED, interaction=interaction) as evaluator:
        low, high = (bound.cpu().float() for bound in evaluator.search_region())
        first = torch.cat(
            [
                _random(low, high, PER_SET, _generator(label, "random")),
                _facing(low, high, PER_SET, _generator(label, "facing")),
            ]
        )
        first_rows = _as_rows(evaluator.evaluate(first))
        seeds = [first[first_rows["grasp_success"]]]
        handle = _handle_seed(label.split("|")[0])
        if handle is not None:
            seeds.insert(0, handle)
        seeds = torch.cat(seeds)
        if len(seeds) == 0:  # no grasp known: mutate the fittest, then the first, start
            seeds = first[torch.argsort(first_rows["fitness"], descending=True, stable=True)[:1]]
        grasping = _mutated(seeds, PER_SET, _generator(label, "grasping"))
        return _cat([first_rows, _as_rows(evaluator.evaluate(grasping))])


def _tasks(partnet_dir: str | None) -> list[tuple[str, object]]:
    from qdtraj_maniskill.tasks import load_suite

    tasks: list[tuple[str, object]] = []
    for ref in TASKS:
        suite, name = ref.split(":")
        if suite == "experimental_box":
            tasks.append((ref, ref))
            continue
        directory = partnet_dir or os.environ.get("QDTRAJ_PARTNET_DIR")
        if not directory or not Path(directory).is_dir():
            print(f"skipping {ref}: no PartNet-Mobility folder (--partnet-dir or QDTRAJ_PARTNET_DIR)", flush=True)
            continue
        tasks.append((ref, load_suite(suite, partnet_dir=directory)[name]))
    return tasks


def write(path: str, partnet_dir: str | None) -> None:
    cases: dict[str, dict[str, torch.Tensor]] = {}
    for ref, task in _tasks(partnet_dir):
        for robot in ROBOTS:
            for interaction in INTERACTIONS:
                label = f"{ref}|{robot}|{interaction}"
                started = time.perf_counter()
                cases[label] = evaluate_case(task, robot, interaction, label)
                rows = cases[label]
                print(
                    f"{label}: {len(rows['genotypes'])} genotypes, {int(rows['grasp_success'].sum())} grasped, "
                    f"{int(rows['success'].sum())} succeeded ({time.perf_counter() - started:.1f} s)",
                    flush=True,
                )
    torch.save({"format": FORMAT, "cases": cases}, path)
    print(f"wrote {len(cases)} cases to {path}")


def _load(path: str) -> dict[str, dict[str, torch.Tensor]]:
    data = torch.load(path, weights_only=True)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise SystemExit(f"{path}: not an identity-check file ({FORMAT})")
    return data["cases"]


def bitwise_equal(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Same dtype, shape and bytes (NaN equals NaN of the same bits; -0.0 differs from 0.0)."""
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    return a.contiguous().view(torch.uint8).equal(b.contiguous().view(torch.uint8)) if a.numel() else True


def compare_cases(
    a: dict[str, dict[str, torch.Tensor]], b: dict[str, dict[str, torch.Tensor]]
) -> tuple[dict[str, list[str]], list[str]]:
    """``({field: [cases where it differs]}, [cases in only one of the two])`` over the shared cases."""
    shared = [label for label in a if label in b]
    only = sorted(set(a) ^ set(b))
    differing: dict[str, list[str]] = {}
    for label in shared:
        for name in sorted(set(a[label]) | set(b[label])):
            differing.setdefault(name, [])
            if name not in a[label] or name not in b[label] or not bitwise_equal(a[label][name], b[label][name]):
                differing[name].append(label)
    return differing, only


def compare(path_a: str, path_b: str) -> int:
    a, b = _load(path_a), _load(path_b)
    differing, only = compare_cases(a, b)
    shared = sum(label in b for label in a)
    rows = sum(len(a[label]["genotypes"]) for label in a if label in b)
    print(f"{shared} cases, {rows} evaluations in both files")
    for label in only:
        print(f"  only in {'the first' if label in a else 'the second'} file: {label}")
    for name, labels in differing.items():
        print(f"  {name:18s} {'bitwise equal' if not labels else 'DIFFERS in ' + ', '.join(labels)}")
    same = shared > 0 and not any(differing.values())
    print("all fields bitwise equal" if same else "NOT identical")
    return 0 if same else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    writing = commands.add_parser("write", help="evaluate the cases and save every result field")
    writing.add_argument("out")
    writing.add_argument("--partnet-dir", default=None, help="PartNet-Mobility folder (default: $QDTRAJ_PARTNET_DIR)")
    comparing = commands.add_parser("compare", help="report per field whether two files are bitwise equal")
    comparing.add_argument("a")
    comparing.add_argument("b")
    args = parser.parse_args(argv)
    if args.command == "write":
        write(args.out, args.partnet_dir)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
