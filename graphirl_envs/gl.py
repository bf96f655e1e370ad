"""MuJoCo renderers that fail clearly, instead of hanging, in a forked process, and
that say why when MuJoCo was imported before its GL back end was chosen.

A GL (EGL/OSMesa/GLX) context does not survive ``fork``: a child forked from a process
that has already rendered hangs on its first render. The envs create renderers
lazily, so a fresh parent can fork workers (gymnasium's async vector env does by
default on Linux). For the remaining case, a hook run at every ``os.fork`` notes in
the parent whether it holds any GL state, this package's or not (an initialised
MuJoCo EGL display, as any ``mujoco.Renderer`` leaves, a current EGL/GLX/OSMesa
context, a loaded Mesa driver), and a renderer asked for in the child raises an
error that says what to do instead of hanging.
"""

from __future__ import annotations

import ctypes
import os
import sys

import mujoco

_rendering_pid: int | None = None  # the process whose memory holds this package's GL context
_at_fork: str | None = None  # in the parent, during a fork: the GL state it holds
_inherited: tuple[int, str] | None = None  # in a forked child: (parent pid, the GL state it held)

# Current-context queries of the GL libraries, asked only of those already loaded.
_CURRENT_CONTEXT = (("libEGL.so", "eglGetCurrentContext"), ("libGL.so", "glXGetCurrentContext"),
                    ("libGLX.so", "glXGetCurrentContext"), ("libOSMesa.so", "OSMesaGetCurrentContext"))
# Mesa loads its hardware or software driver when a GL display is initialised.
_DRIVER_MARKS = ("_dri.so",)


def gl_state() -> str | None:
    """A description of the GL state this process holds, or None if it holds none."""
    if _rendering_pid == os.getpid():
        return "this package's MuJoCo renderers"
    egl = sys.modules.get("mujoco.egl")
    if egl is not None and getattr(egl, "EGL_DISPLAY", None) is not None:
        return "an initialised MuJoCo EGL display (left by any mujoco.Renderer, even a closed one)"
    loaded = _loaded_libraries()
    for name, query in _CURRENT_CONTEXT:
        for path in (p for p in loaded if os.path.basename(p).startswith(name)):
            try:
                function = getattr(ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY), query)
            except (OSError, AttributeError):
                continue
            function.restype = ctypes.c_void_p
            if function():
                return f"a current GL context ({query} in {os.path.basename(path)})"
    drivers = sorted({os.path.basename(p) for p in loaded if any(mark in p for mark in _DRIVER_MARKS)})
    if drivers:
        return f"an initialised GL driver ({', '.join(drivers)})"
    return None


def _loaded_libraries() -> list[str]:
    try:
        with open("/proc/self/maps") as maps:
            return sorted({line.split(maxsplit=5)[5].strip() for line in maps if line.count(" ") >= 5 and "/" in line})
    except (OSError, IndexError):
        return []


def _before_fork() -> None:
    global _at_fork
    try:
        _at_fork = _inherited[1] if _inherited else gl_state()
    except Exception:  # a probe that fails must never stop a fork
        _at_fork = None


def _after_fork_in_parent() -> None:
    global _at_fork
    _at_fork = None


def _after_fork_in_child() -> None:
    global _inherited, _at_fork
    if _at_fork is not None:
        _inherited = (os.getppid(), _at_fork)
    _at_fork = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_before_fork, after_in_parent=_after_fork_in_parent,
                        after_in_child=_after_fork_in_child)


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    global _rendering_pid
    held = _inherited or (
        (_rendering_pid, "this package's MuJoCo renderers")
        if _rendering_pid is not None and _rendering_pid != os.getpid() else None)
    if held is not None:
        raise RuntimeError(
            f"this process was forked from process {held[0]}, which held {held[1]}: a GL context does not "
            "survive a fork, and rendering here would hang. Start the workers fresh, "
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
