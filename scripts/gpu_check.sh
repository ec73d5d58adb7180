#!/usr/bin/env bash
# The GPU check in one command, on a machine with a CUDA device, from the repository root:
#   scripts/gpu_check.sh [--out runs/gpu_check/summary.md] [--budget-s 480] [--skip-tests|--skip-bench]
# Runs the gpu tests (tests/envs/test_gpu.py, a process of their own) and
# `qdtraj bench --sim-backend physx_cuda` at 1,024 and 4,096 sub-scenes with reconfiguration_freq
# 0 and 1, and writes one Markdown summary. Exit status: 0 all passed and the throughput target
# met, 1 something failed or missed it, 3 no CUDA device (nothing run). PYTHON picks the
# interpreter (default: .venv/bin/python if present, else python3).
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ -z "${PYTHON:-}" ]]; then
    if [[ -x .venv/bin/python ]]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
exec "$PYTHON" scripts/gpu_check.py --python "$PYTHON" "$@"
