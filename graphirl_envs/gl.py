"""MuJoCo renderers that fail clearly, instead of hanging, in a forked process, and
that say why when MuJoCo was imported before its GL back end was chosen.

A GL (EGL/OSMesa) context does not survive ``fork``: a child forked from a process
that has already rendered hangs on its first render. The envs create renderers
lazily, so a fresh parent can fork workers (gymnasium's async vector env does by
default on Linux); this module turns the remaining case into an error that says
what to do.
"""

from __future__ import annotations

import os

import mujoco

_rendering_pid: int | None = None  # the process whose memory holds a GL context


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    global _rendering_pid
    if _rendering_pid is not None and _rendering_pid != os.getpid():
        raise RuntimeError(
            f"this process was forked from process {_rendering_pid}, which had already rendered with MuJoCo: "
            "a GL context does not survive a fork, and rendering here would hang. Start the workers fresh, "
            "e.g. gym.make_vec(..., vectorization_mode='async', vector_kwargs={'context': 'forkserver'}), "
            "or make the vector env before rendering anything in this process"
        )
    try:
        renderer = mujoco.Renderer(model, height, width)
    except mujoco.FatalError as exc:
        if "OpenGL platform library has not been loaded" not in str(exc):
            raise
        # MuJoCo chose its GL back end when it was first imported, before graphirl_envs could.
        raise RuntimeError(
            f"MuJoCo has no GL back end in this process (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} now, but "
            "mujoco reads it once, when first imported): import graphirl_envs before mujoco, or set MUJOCO_GL "
            "(egl for headless rendering) before starting Python"
        ) from exc
    _rendering_pid = os.getpid()
    return renderer
