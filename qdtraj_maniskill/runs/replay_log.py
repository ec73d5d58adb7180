"""``replay_<variant>.jsonl``: the replays of a run's elites, written one by one as they finish.

``qdtraj replay`` appends one JSON line per replayed elite (flushed and fsynced), so a crash or a
kill loses at most the replay in progress, and running it again replays only the elites not in
the file. The first line identifies what the rows belong to: the archive's content hash, the
variant and the seed; a file written for another archive (the run was extended) or variant is
started afresh. A last line cut by a kill is dropped when the file is opened.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

import torch

from qdtraj_maniskill.core.atomic import atomic_write_text, open_no_follow
from qdtraj_maniskill.runs.fingerprint import file_sha256

LOG_FORMAT = "qdtraj_maniskill.replay_log"  # a file-format tag, kept as written before the module moved
LOG_VERSION = 1


def replay_log_path(run_dir: str | os.PathLike, variant: str) -> Path:
    return Path(run_dir) / f"replay_{variant}.jsonl"


class ReplayLog:
    """The replay rows of one run folder and variant (module docstring).

    Args:
        run_dir: the run folder (its ``archive.pt`` identifies the rows).
        archive_path: the run's archive file.
        variant: the replay variant.
        seed: the seed replays reset with.

    Attributes:
        rows: ``{elite index: row dict}`` of the replays already done (``fitness``,
            ``final_success``, ``genotype``, ``trajectory``).
    """

    def __init__(self, run_dir: str | os.PathLike, *, archive_path: str | os.PathLike, variant: str, seed: int) -> None:
        self.path = replay_log_path(run_dir, variant)
        self.header = {
            "format": LOG_FORMAT,
            "version": LOG_VERSION,
            "archive_sha256": file_sha256(archive_path),
            "variant": variant,
            "seed": int(seed),
        }
        self.rows: dict[int, dict] = {}
        if not self._read_existing():
            atomic_write_text(self.path, json.dumps(self.header) + "\n")

    def _read_existing(self) -> bool:
        """Loads the rows of a file with this header; ``False`` when there is none to continue."""
        try:
            with open_no_follow(self.path, "rb", what="replay log") as handle:
                lines = handle.read().split(b"\n")
        except (FileNotFoundError, IsADirectoryError):
            return False
        try:
            if json.loads(lines[0]) != self.header:
                return False
        except ValueError:
            return False
        good = len(lines[0]) + 1
        for line in lines[1:]:
            try:
                row = json.loads(line)
                index = int(row["index"])
            except (ValueError, KeyError, TypeError):
                break  # a line cut by a kill (or the empty tail after the last newline)
            self.rows[index] = row
            good += len(line) + 1
        with open_no_follow(self.path, "r+b", what="replay log") as handle:
            handle.truncate(good)
        return True

    def matching(self, index: int, genotype: torch.Tensor) -> Mapping | None:
        """The stored row of elite ``index`` if it replayed this ``genotype``, else ``None``."""
        row = self.rows.get(index)
        if row is None or row.get("genotype") != genotype.tolist():
            return None
        return row

    def append(
        self, index: int, genotype: torch.Tensor, *, fitness: float, final_success: bool, trajectory: torch.Tensor
    ) -> None:
        row = {
            "index": int(index),
            "genotype": genotype.tolist(),
            "fitness": float(fitness),
            "final_success": bool(final_success),
            "trajectory": trajectory.tolist(),
        }
        with open_no_follow(self.path, "a", what="replay log") as handle:
            handle.write(json.dumps(row) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        self.rows[int(index)] = row
