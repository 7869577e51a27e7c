"""Rendering speed at 64x64, posing included, on one core; and the speed-up over a Plotter per frame.

    python benchmarks/bench_render.py [--frames 2000]

Budget (issue 2): at least 1,000 frames per second. Last line: render_fps=<number>.
"""

import argparse
import os
import time

os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core, before any library starts threads
os.environ.update(OMP_NUM_THREADS="1", LP_NUM_THREADS="1", VTK_DEFAULT_OPENGL_WINDOW="vtkEGLRenderWindow")

import numpy as np  # noqa: E402

from data_synth import ACTIONS, perform  # noqa: E402
from minivista.config import RenderConfig  # noqa: E402
from minivista.render import Renderer  # noqa: E402


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--naive-frames", type=int, default=60)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    joints = perform([("walk", ACTIONS["walk"].sample(rng))], "single", "Robot", rng)
    clip = np.concatenate([joints] * int(np.ceil(args.frames / len(joints))))[: args.frames]
    config = RenderConfig(resolution=64, frame_stride=1)
    print(f"cores used: {len(os.sched_getaffinity(0))}, resolution {config.resolution}x{config.resolution}, {len(clip)} frames")

    with Renderer(config) as renderer:
        renderer.render(clip[:20])  # warm up the GL context and shaders
        start = time.perf_counter()
        frames = renderer.render(clip)
        reused = len(frames) / (time.perf_counter() - start)
    print(f"one reused Plotter, points written in place: {reused:8.1f} frames/s")

    start = time.perf_counter()
    for t in range(args.naive_frames):  # what a first attempt does: a new Plotter for every frame
        with Renderer(config) as renderer:
            renderer.render(clip[t:t + 1])
    naive = args.naive_frames / (time.perf_counter() - start)
    print(f"a new Plotter per frame:                    {naive:8.1f} frames/s")
    print(f"speed-up of reuse: {reused / naive:.0f}x; budget 1000 frames/s: {'met' if reused >= 1000 else 'MISSED'}")
    print(f"render_fps={reused:.1f}")


if __name__ == "__main__":
    main()
