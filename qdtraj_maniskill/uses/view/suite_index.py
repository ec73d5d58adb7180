"""The page of a ``qdtraj suite`` folder: one entry per task with its numbers; opening one shows
that run's page (:class:`~.server.RunPage`) on the same server, with a way back to the list.

A suite folder holds ``suite_results.csv`` (or ``suite_config.yaml``) and one run folder per task;
the tasks are listed in the results' order, then any other run folder inside.
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path

import viser

from .run_data import SUMMARY_FILE, ViewInputError, is_run_folder, load_view_run
from .scene import ViewScene
from .server import RunPage

SUITE_RESULTS_FILE = "suite_results.csv"
SUITE_CONFIG_FILE = "suite_config.yaml"
SUITE_BARS_FILE = "suite_bars.png"


@dataclass(frozen=True)
class SuiteTask:
    """One task of a suite folder.

    Attributes:
        name: the task's name (its run folder's name).
        run_dir: its run folder; ``None`` when the task did not run (a build or run error).
        successes, grasps: the final archive's counts (``summary.json``); ``None`` if unknown.
        families: its number of grasp families; ``None`` if the summary has none.
        status: the suite's status (``ok``, ``build_error``, ``run_error``) or ``ok`` for a run folder.
        error: the suite's error message, ``""`` if none.
    """

    name: str
    run_dir: Path | None
    successes: int | None
    grasps: int | None
    families: int | None
    status: str = "ok"
    error: str = ""

    def label(self) -> str:
        if self.run_dir is None:
            return f"{self.name}: {self.status}"
        counts = "no summary" if self.successes is None else f"{self.successes} successful, {self.grasps} grasps"
        families = "" if self.families is None else f", {self.families} families"
        return f"{self.name}: {counts}{families}"


def is_suite_folder(path: Path) -> bool:
    """``path`` is a suite output folder (or a folder of run folders)."""
    if not path.is_dir() or is_run_folder(path):
        return False
    if (path / SUITE_RESULTS_FILE).is_file() or (path / SUITE_CONFIG_FILE).is_file():
        return True
    return any(is_run_folder(child) for child in path.iterdir() if child.is_dir())


def suite_tasks(path: Path) -> list[SuiteTask]:
    """The tasks of a suite folder (module docstring)."""
    tasks, seen = [], set()
    results = path / SUITE_RESULTS_FILE
    if results.is_file():
        with open(results, newline="", encoding="utf-8") as handle:
            for row in csv.DictReader(handle):
                name = row.get("task", "")
                run_dir = path / (row.get("run_dir") or name)
                ok = row.get("status", "ok") == "ok" and is_run_folder(run_dir)
                tasks.append(_task(name, run_dir if ok else None, row.get("status", "ok"), row.get("error", "")))
                seen.add(run_dir.resolve())
    for child in sorted(path.iterdir()):
        if child.is_dir() and child.resolve() not in seen and is_run_folder(child):
            tasks.append(_task(child.name, child, "ok", ""))
    return tasks


def _task(name: str, run_dir: Path | None, status: str, error: str) -> SuiteTask:
    successes = grasps = families = None
    if run_dir is not None and (run_dir / SUMMARY_FILE).is_file():
        try:
            summary = json.loads((run_dir / SUMMARY_FILE).read_text(encoding="utf-8"))
            successes, grasps = summary["final"]["num_successes"], summary["final"]["num_grasps"]
            if "grasp_families" in summary:
                families = len(summary["grasp_families"]["families"])
        except (ValueError, KeyError, TypeError):
            pass
    return SuiteTask(name, run_dir, successes, grasps, families, status if run_dir is None else "ok", error)


class SuitePage:
    """A suite folder's page on ``server``: its bar chart, and a button per task that ran.

    Args:
        server: the viser server.
        path: the suite folder.
        partnet_dir: passed on to each run (:func:`~.run_data.load_view_run`).

    Raises:
        ViewInputError: the folder holds no task that ran.
    """

    def __init__(
        self, server: viser.ViserServer, path: str | os.PathLike, *, partnet_dir: str | os.PathLike | None = None
    ) -> None:
        self.server = server
        self.path = Path(path)
        self.partnet_dir = partnet_dir
        self.tasks = suite_tasks(self.path)
        if not any(task.run_dir is not None for task in self.tasks):
            raise ViewInputError(f"{self.path}: a suite folder without a finished run: nothing to view")
        self.run_page: RunPage | None = None
        self.buttons: dict[str, viser.GuiButtonHandle] = {}
        self._show_index()

    def _show_index(self) -> None:
        gui = self.server.gui
        ran = [task for task in self.tasks if task.run_dir is not None]
        gui.add_markdown(
            f"**Suite {self.path.name}**: {len(ran)} of {len(self.tasks)} tasks ran. Open one to see its archive."
        )
        self.status = gui.add_markdown("")
        with gui.add_folder("Tasks"):
            for task in self.tasks:
                button = gui.add_button(task.label(), disabled=task.run_dir is None, hint=task.error or None)
                button.on_click(lambda _, name=task.name: self.open(name))
                self.buttons[task.name] = button
        bars = self.path / SUITE_BARS_FILE
        if bars.is_file():
            import numpy as np

            try:
                from PIL import Image

                gui.add_image(
                    np.asarray(Image.open(bars).convert("RGB")),
                    label="successful trajectories (dark) and grasps (light) per task",
                )
            except (ImportError, OSError):
                pass
        self.server.scene.set_up_direction("+z")
        self.server.scene.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1, section_size=0.5)

    def open(self, name: str) -> RunPage | None:
        """Shows task ``name``'s run; a run that cannot be shown leaves the list with its reason."""
        task = next(task for task in self.tasks if task.name == name)
        self.status.content = f"opening {name}..."
        try:
            scene = ViewScene(load_view_run(task.run_dir, partnet_dir=self.partnet_dir))
        except Exception as error:  # noqa: BLE001  (any reason a run cannot be shown is reported on the page)
            self.status.content = f"cannot open {name}: {error}"
            return None
        self.server.scene.reset()
        self.server.gui.reset()
        self.buttons = {}
        self.run_page = RunPage(self.server, scene, back=self.back)
        return self.run_page

    def back(self) -> None:
        """Closes the run's page and shows the list again."""
        if self.run_page is not None:
            page, self.run_page = self.run_page, None
            page.close()
        self._show_index()

    def close(self) -> None:
        if self.run_page is not None:
            self.run_page.close()
            self.run_page = None
