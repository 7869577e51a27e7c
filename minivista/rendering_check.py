"""Does headless rendering work on this machine? Find out by rendering, not by looking for files.

`python -m minivista.rendering_check` renders the capsule body's rest pose at 16x16 through the
renderer's own path (pyvista's off-screen Plotter on VTK's EGL window, Mesa's software rasteriser)
and checks that the body's pixels came out. It prints one line and exits 0 when rendering works,
1 when it does not, naming the Debian packages that headless rendering needs.

Why a render and not a library search: a list of shared objects can be present and still not
render (a missing DRI driver, an EGL vendor file pointing nowhere), or render from paths that a
fixed list does not name. The render runs in a child process because a broken GL stack may crash
the process that tries it (VTK aborts when EGL cannot give it a display) rather than raise.
`scripts/setup_env.sh` runs this check after installing the Python packages, and only where it
fails does it ask for (or, as root, install) the system packages.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

# What a fresh Debian (12) box needs for VTK's EGL window on Mesa's software rasteriser.
SYSTEM_PACKAGES = ("libegl1", "libgl1", "libegl-mesa0", "libgl1-mesa-dri")
CHECK_SIZE = 16  # pixels: big enough that the rest pose covers several, small enough to be instant
TIMEOUT_S = 120  # a hung GL stack is a failure too


def render_rest_pose() -> int:
    """Render the body's rest pose once; return how many pixels differ from the background."""
    import numpy as np

    from .config import RenderConfig
    from .render import Renderer
    from .skeleton import rest_joints

    config = RenderConfig(resolution=CHECK_SIZE)
    rest = rest_joints()[None]                                                   # (1, 22, 3)
    rest[..., 1] -= rest[..., 1].min()  # feet on the floor, where every motion of the world stands
    with Renderer(config) as renderer:
        frame = renderer.render(rest, "front", stride=1)[0]                      # (H, W, 3)
    background = np.round(np.asarray(config.background) * 255)
    return int((np.abs(frame.astype(float) - background).max(axis=-1) > 24).sum())


def vtk_messages(stderr: str) -> list[str]:
    """The text of each line of VTK's log (colour codes and time stamps taken off).

    VTK falls back to OSMesa when EGL fails and then asks for OSMesa to be installed; that advice
    is left out, since the renderer uses EGL and OSMesa would not help it.
    """
    plain = re.sub(r"\x1b\[[0-9;]*m", "", stderr)
    lines = [line.split("| ", 1)[-1].strip() for line in plain.splitlines()]
    return list(dict.fromkeys(line for line in lines if line and "OSMesa" not in line))  # each once, in order


def check() -> tuple[bool, str]:
    """(works, one line that says so or says what to install)."""
    env = dict(os.environ, VTK_DEFAULT_OPENGL_WINDOW=os.environ.get("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow"))
    command = [sys.executable, "-c", "from minivista.rendering_check import render_rest_pose; print(render_rest_pose())"]
    try:
        child = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT_S, env=env)
    except subprocess.TimeoutExpired:
        child = None
    lines = (child.stdout.strip().splitlines() if child else []) or [""]
    if child is not None and child.returncode == 0 and lines[-1].isdigit() and int(lines[-1]) > 0:
        return True, f"headless rendering works (a {CHECK_SIZE}x{CHECK_SIZE} off-screen render drew {lines[-1]} body pixels)"
    if child is None:
        why = f"the test render hung for {TIMEOUT_S} s"
    elif child.returncode == 0:
        why = "the test render came out blank"
    else:
        how = f"crashed (signal {-child.returncode})" if child.returncode < 0 else f"failed (exit {child.returncode})"
        why = f"the test render {how}" + "".join(f"; {line}" for line in vtk_messages(child.stderr)[:2])
    return False, (f"headless rendering does not work here: {why}. It needs Mesa's EGL and its software rasteriser, "
                   f"the Debian packages {' '.join(SYSTEM_PACKAGES)}: sudo apt-get install {' '.join(SYSTEM_PACKAGES)} "
                   "(or ask your administrator), then run the command again")


if __name__ == "__main__":
    works, message = check()
    print(message, file=sys.stdout if works else sys.stderr)
    sys.exit(0 if works else 1)
