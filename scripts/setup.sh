#!/usr/bin/env bash
# The set-up on a fresh machine: .venv with this package (editable), the CPU build of torch and
# everything the tests use. pip byte-compiles what it installs one file at a time, so it is told
# not to, and the files are compiled afterwards on every core.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install --no-compile torch==2.13.0 -e ".[test]"
# A few installed files need a newer Python (torch's py312 test helpers): they stay uncompiled.
.venv/bin/python -m compileall -q -j 0 .venv/lib > /dev/null || true
