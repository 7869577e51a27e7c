#!/usr/bin/env bash
# The main job: build the synthetic world, render some clips, write an animation and a summary.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
export VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow
.venv/bin/python -m minivista main --scale "${MINIVISTA_SCALE:-small}" --seed "${SEED:-0}" --out "${OUT:-outputs}"
