#!/usr/bin/env bash
# Idempotent setup of .venv on a fresh machine (Python 3.11, no GPU).
# torch is installed first from the pinned CPU wheel; constraints.txt keeps every later
# resolver step from swapping it for a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip 2>&1 | grep -v "is ignored" || true
.venv/bin/python -m pip install -q -c constraints.txt torch==2.13.0 2>&1 | grep -v "is ignored" || true
.venv/bin/python -m pip install -q -c constraints.txt -e ".[test]" 2>&1 | grep -v "is ignored" || true
.venv/bin/python -c "import torch, rawslam_exp; assert not torch.version.cuda, 'a CUDA torch was installed'"
