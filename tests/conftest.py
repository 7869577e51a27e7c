import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
FIXTURES = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "humanml3d"


@pytest.fixture(scope="session")
def humanml3d_fixture():
    if not (FIXTURES / "new_joint_vecs_012314.npy").exists():
        pytest.skip(f"HumanML3D fixture not found at {FIXTURES} (it ships in ../shared/, absent in a user's clone)")
    return {name: np.load(FIXTURES / f"{name}.npy") for name in ("new_joint_vecs_012314", "new_joints_012314", "Mean", "Std")}


@pytest.fixture(scope="session")
def ci_world(tmp_path_factory):
    from data_synth import build_datasets
    out = tmp_path_factory.mktemp("world")
    build_datasets(out, "ci", seed=0)
    return out
