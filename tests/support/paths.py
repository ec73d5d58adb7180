"""Where the tests find the repository, its folders and the PartNet-Mobility objects."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from qdtraj_maniskill.partnet import PARTNET_DIR_ENV

REPO = Path(__file__).resolve().parents[2]
TESTS = REPO / "tests"
EXAMPLES = REPO / "examples"
SCRIPTS = REPO / "scripts"
SAMPLE_DIR = Path(os.environ.get(PARTNET_DIR_ENV) or REPO.parent / "shared" / "partnet-mobility")
"""The PartNet-Mobility objects: $QDTRAJ_PARTNET_DIR, else ../shared/partnet-mobility beside the checkout."""

FULL_TRAVEL_TOLERANCE = 1e-4
"""How far below 1.0 a fitness that followed the whole motion may stop: PhysX builds for other
CPUs stop the joint a few micro-units short of the target (0.99999887 on an AMD EPYC)."""

needs_sample = pytest.mark.skipif(
    not (SAMPLE_DIR / "45213" / "mobility.urdf").is_file(),
    reason=f"PartNet-Mobility sample objects not found in {SAMPLE_DIR} (set {PARTNET_DIR_ENV} to the dataset folder)",
)
"""Skips a test without the sample suite's objects (the 10 objects of partnet_sample.yaml)."""

needs_dev = pytest.mark.skipif(
    not (SAMPLE_DIR / "11178" / "mobility.urdf").is_file(),
    reason=f"the 24 PartNet-Mobility development objects not found in {SAMPLE_DIR} (set {PARTNET_DIR_ENV})",
)
"""Skips a test without the development suite's 24 objects (partnet_dev.yaml)."""
