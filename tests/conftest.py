import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
FIXTURES = Path(__file__).resolve().parent / "fixtures" / "humanml3d"  # real HumanML3D files, MIT (its LICENSE)


@pytest.fixture(scope="session")
def humanml3d_fixture():
    if not (FIXTURES / "new_joint_vecs_012314.npy").exists():
        pytest.fail(f"HumanML3D fixture not found at {FIXTURES}: it ships in the repository, restore it with git checkout")
    return {name: np.load(FIXTURES / f"{name}.npy") for name in ("new_joint_vecs_012314", "new_joints_012314", "Mean", "Std")}


@pytest.fixture(scope="session")
def ci_world(tmp_path_factory):
    from data_synth import build_datasets
    out = tmp_path_factory.mktemp("world")
    build_datasets(out, "ci", seed=0)
    return out
