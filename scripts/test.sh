#!/usr/bin/env bash
# The whole test suite: unit tests, then the notebooks under nbval at the CI scale.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
export VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow MINIVISTA_SCALE="${MINIVISTA_SCALE:-ci}"
.venv/bin/python -m pytest tests
.venv/bin/python -m pytest --nbval-lax notebooks
