"""A tiny task suite on the built-in box (two objects named apart, so the chart has two groups)
plus a task whose PartNet object is missing, and a reader of the suite table."""

from __future__ import annotations

from pathlib import Path

import yaml

from qdtraj_maniskill.experiments.suite import SUITE_TABLE_FILE, SuiteConfig

BOX = {"urdf": "builtin:experimental_box", "pose": [0, 0, 0, 1, 0, 0, 0]}
TASKS = {
    "box_a_hinge_close": {
        "object": {**BOX, "name": "box_a"},
        "joint": "door_hinge",
        "s_init": "90deg",
        "s_target": "0deg",
    },
    "box_a_slider_open": {
        "object": {**BOX, "name": "box_a"},
        "joint": "drawer_slider",
        "s_init": "0cm",
        "s_target": "20cm",
    },
    "box_b_hinge_open": {
        "object": {**BOX, "name": "box_b"},
        "joint": "door_hinge",
        "s_init": "0deg",
        "s_target": "90deg",
    },
    "missing_lid_open": {"object": {"partnet": 424242}, "joint": "joint_0", "s_init": "0%", "s_target": "50%"},
}
RAN = ("box_a_hinge_close", "box_a_slider_open", "box_b_hinge_open")


def write_suite(tmp_path: Path) -> tuple[Path, Path]:
    """The test suite's YAML and an empty PartNet folder (so the PartNet task fails to build)."""
    path = tmp_path / "tiny_suite.yaml"
    path.write_text(yaml.safe_dump({"tasks": TASKS}, sort_keys=False))
    partnet_dir = tmp_path / "partnet"
    partnet_dir.mkdir()
    return path, partnet_dir


def tiny_config(tmp_path: Path, **changes) -> SuiteConfig:
    path, partnet_dir = write_suite(tmp_path)
    settings = dict(
        suite=str(path), partnet_dir=str(partnet_dir), generations=2, batch_size=16, out=str(tmp_path / "out")
    )
    return SuiteConfig(**{**settings, **changes})


def table_rows(out: Path) -> dict[str, dict[str, str]]:
    """``task -> {header: cell}`` of suite_table.md."""
    lines = [line for line in (out / SUITE_TABLE_FILE).read_text().splitlines() if line.startswith("|")]
    split = [[cell.strip() for cell in line.strip("|").split(" | ")] for line in lines]
    header, rows = split[0], split[2:]
    return {row[0]: dict(zip(header, row)) for row in rows}
