"""Table I and the filling-curve figure of a comparison study, from its runs' results
(:mod:`qdtraj_maniskill.experiments.study`'s module docstring describes both)."""

from __future__ import annotations

import dataclasses
import io
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from qdtraj_maniskill.core.atomic import atomic_write_bytes
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.experiments.run import HISTORY_FILE

if TYPE_CHECKING:
    from qdtraj_maniskill.experiments.batch import PlannedRun


class StudyDesign(Protocol):
    """What the tables read of a study's configuration (``experiments.study.StudyConfig``)."""

    tasks: tuple[str, ...]
    selections: tuple[str, ...]
    interactions: tuple[str, ...]
    seeds: tuple[int, ...]
    generations: int
    batch_size: int
    robot: str
    sim_backend: str


FIGURE_SELECTION = "explore"

SELECTION_LABELS = {
    "explore": "MAP-Elites-Explore",
    "success": "MAP-Elites-Success",
    "success_unsolved": "MAP-Elites-Success (unsolved parents)",
    "random": "Random",
}
INTERACTION_LABELS = {"adaptive": "Adaptive-AS (ours)", "where2act": "Where2Act-AS", "vatmart": "VAT-Mart-AS"}
PAPER_TASK_LABELS = {
    "experimental_box:hinge_close": r"Hinge ($\Gamma_1$)",
    "experimental_box:slider_open": r"Slider ($\Gamma_2$)",
}
"""LaTeX block titles of the paper's two tasks (other tasks are titled by their reference)."""


def aggregate_cells(results: pd.DataFrame, config: StudyDesign) -> pd.DataFrame:
    """Table I's cells from ``results.csv`` rows: mean and std (ddof 0) over seeds, per task,
    selection and interaction, in ``config``'s order (columns: see :attr:`StudyResult.cells`)."""
    rows = []
    for task in config.tasks:
        for selection in config.selections:
            for interaction in config.interactions:
                runs = results[
                    (results.task == task) & (results.selection == selection) & (results.interaction == interaction)
                ]
                grasps, successes = runs.num_grasps.to_numpy(float), runs.num_successes.to_numpy(float)
                rows.append(
                    {
                        "task": task,
                        "selection": selection,
                        "interaction": interaction,
                        "num_seeds": len(runs),
                        "grasps_mean": grasps.mean(),
                        "grasps_std": grasps.std(),
                        "successes_mean": successes.mean(),
                        "successes_std": successes.std(),
                    }
                )
    return pd.DataFrame(rows)


_STATS = ("grasps_mean", "grasps_std", "successes_mean", "successes_std")


@dataclass(frozen=True)
class _Entry:
    """One grasps / traj pair of cells of a table row, and whether its traj is bold."""

    grasps: tuple[float, float]
    successes: tuple[float, float]
    bold: bool = False


def _table_rows(
    cells: pd.DataFrame, config: StudyDesign
) -> tuple[dict[str, list[tuple[str, list[_Entry]]]], list[_Entry]]:
    """Per task, ``(selection, [entry per interaction..., row mean])``; then the column-mean row
    (one entry per interaction, then the grand mean). Marginals: module docstring."""

    def entry(frame: pd.DataFrame) -> _Entry:
        means = frame[list(_STATS)].mean()
        return _Entry((means.grasps_mean, means.grasps_std), (means.successes_mean, means.successes_std))

    def bolded(entries: list[_Entry], best: float) -> list[_Entry]:
        return [dataclasses.replace(e, bold=np.isclose(e.successes[0], best)) for e in entries]

    blocks = {}
    for task in config.tasks:
        in_task = cells[cells.task == task]
        rows = []
        for selection in config.selections:
            in_row = in_task[in_task.selection == selection]
            rows.append(
                (selection, [entry(in_row[in_row.interaction == i]) for i in config.interactions] + [entry(in_row)])
            )
        best_cell = max(e.successes[0] for _, entries in rows for e in entries[:-1])
        best_row = max(entries[-1].successes[0] for _, entries in rows)
        blocks[task] = [(s, bolded(entries[:-1], best_cell) + bolded(entries[-1:], best_row)) for s, entries in rows]
    columns = [entry(cells[cells.interaction == i]) for i in config.interactions]
    columns = bolded(columns, max(e.successes[0] for e in columns)) + [entry(cells)]
    return blocks, columns


def _caption(config: StudyDesign) -> str:
    seeds = ",".join(str(s) for s in config.seeds)
    return (
        f"{config.generations} generations x {config.batch_size} evaluations per run, robot {config.robot}, "
        f"{config.sim_backend}, seeds {seeds} ({len(config.seeds)}). Each cell: mean ± std over seeds of the final "
        f"archive's grasping elites (grasps) and successful ones, fitness >= {SUCCESS_THRESHOLD} (traj); "
        "row and column means: mean of the cells' means ± mean of their stds."
    )


def markdown_table(cells: pd.DataFrame, config: StudyDesign) -> str:
    """Table I as a markdown document: one table, a row per task and selection, then the column means."""

    def value(pair: tuple[float, float], bold: bool = False) -> str:
        text = f"{pair[0]:.1f} ± {pair[1]:.1f}"
        return f"**{text}**" if bold else text

    def cells_of(entries: list[_Entry]) -> list[str]:
        return [text for e in entries for text in (value(e.grasps), value(e.successes, e.bold))]

    blocks, columns = _table_rows(cells, config)
    header = ["task", "selection"] + [
        f"{i} {kind}" for i in (*config.interactions, "row mean") for kind in ("grasps", "traj")
    ]
    lines = [
        "# QDTraj comparison study (the paper's Table I)",
        "",
        _caption(config),
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join([":---", ":---"] + ["---:"] * (len(header) - 2)) + "|",
    ]
    for task, rows in blocks.items():
        lines += ["| " + " | ".join([task, selection, *cells_of(entries)]) + " |" for selection, entries in rows]
    lines.append("| " + " | ".join(["**column mean**", "", *cells_of(columns)]) + " |")
    return "\n".join(lines) + "\n"


def latex_table(cells: pd.DataFrame, config: StudyDesign) -> str:
    """Table I as a LaTeX ``tabular`` in the paper's layout (booktabs; no cell colours)."""

    def value(pair: tuple[float, float], bold: bool = False) -> str:
        mean = rf"\mathbf{{{pair[0]:.1f}}}" if bold else f"{pair[0]:.1f}"
        return rf"${mean}\,{{\scriptstyle\pm {pair[1]:.1f}}}$"

    def row(label: str, entries: list[_Entry]) -> str:
        return (
            " & ".join([label] + [text for e in entries for text in (value(e.grasps), value(e.successes, e.bold))])
            + r" \\"
        )

    def escape(text: str) -> str:
        return re.sub(r"([_&%$#{}])", r"\\\1", text)

    blocks, columns = _table_rows(cells, config)
    width = 1 + 2 * (len(config.interactions) + 1)
    names = [INTERACTION_LABELS.get(i, i) for i in config.interactions] + ["Row Mean"]
    lines = [
        f"% qdtraj study: {_caption(config)}",
        r"\begin{tabular}{l" + "cc" * (len(names)) + "}",
        r"\toprule",
        r"\textbf{Method} & " + " & ".join(rf"\multicolumn{{2}}{{c}}{{\textbf{{{name}}}}}" for name in names) + r" \\",
        " ".join(rf"\cmidrule(lr){{{2 + 2 * k}-{3 + 2 * k}}}" for k in range(len(names))),
        " & " + " & ".join([r"\textbf{nbr grasps} & \textbf{nbr traj}"] * len(names)) + r" \\",
    ]
    for task, rows in blocks.items():
        title = PAPER_TASK_LABELS.get(task, "")
        title = f"{title}: {escape(task)}" if title else escape(task)
        lines += [r"\midrule", rf"\multicolumn{{{width}}}{{c}}{{\textbf{{{title}}}}} \\"]
        lines += [row(SELECTION_LABELS.get(selection, selection), entries) for selection, entries in rows]
    lines += [r"\midrule", row(r"\textbf{Column Mean}", columns), r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def filling_curve_lines(config: StudyDesign) -> tuple[str, list[tuple[str, tuple[str, str]]]]:
    """What the filling-curve figure draws (module docstring): the setting all its lines share,
    and per line its legend label and ``(selection, interaction)``."""
    if len(config.interactions) == 1:
        interaction = config.interactions[0]
        return interaction, [(SELECTION_LABELS.get(s, s), (s, interaction)) for s in config.selections]
    selection = FIGURE_SELECTION if FIGURE_SELECTION in config.selections else config.selections[0]
    return selection, [(INTERACTION_LABELS.get(i, i), (selection, i)) for i in config.interactions]


def plot_filling_curves(runs: Sequence[PlannedRun], config: StudyDesign, path: str | os.PathLike) -> Path:
    """The filling-curve figure (module docstring) from the runs' ``history.csv``; written atomically.

    Returns:
        ``path`` as a ``Path``.
    """
    figure = Figure(figsize=(5.0 * len(config.tasks), 4.0), dpi=110)
    FigureCanvasAgg(figure)
    axes_row = figure.subplots(1, len(config.tasks), squeeze=False)[0]
    fixed, lines = filling_curve_lines(config)
    for axes, task in zip(axes_row, config.tasks):
        for line_label, (selection, interaction) in lines:
            histories = [
                pd.read_csv(run.run_dir / HISTORY_FILE)
                for run in runs
                if (run.config.task, run.config.selection, run.config.interaction) == (task, selection, interaction)
            ]
            generations = histories[0].generation.to_numpy()
            successes = np.stack([h.num_successes.to_numpy(float) for h in histories])
            mean, std = successes.mean(axis=0), successes.std(axis=0)
            (line,) = axes.plot(generations, mean, label=line_label)
            # Clipped at 0: the band shows spread, and a count below zero is not one.
            axes.fill_between(
                generations, np.maximum(mean - std, 0.0), mean + std, color=line.get_color(), alpha=0.2, linewidth=0
            )
        label = PAPER_TASK_LABELS.get(task)
        axes.set_title(f"{label}: {task} ({fixed})" if label else f"{task} ({fixed})", fontsize=9)
        axes.set_xlabel("generation")
        axes.set_ylabel(f"successful trajectories (f >= {SUCCESS_THRESHOLD})")
        axes.grid(alpha=0.3)
        axes.legend(loc="upper left", fontsize=8)
    figure.suptitle(f"Archive filling, mean ± std over {len(config.seeds)} seeds", fontsize=10)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return atomic_write_bytes(path, buffer.getvalue())
