#!/usr/bin/env bash
# The main job: build the synthetic world, render the paper's styles, train what is missing end to end
# (frozen ViViT, Stage 1, Stage 2) and sample three prompts in three styles; it prints where the GIFs are.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
export VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow
.venv/bin/python -m minivista main --scale "${MINIVISTA_SCALE:-small}" --seed "${SEED:-0}" --out "${OUT:-outputs}"
