"""How posekit gets an OpenGL context to render with.

MuJoCo renders offscreen through EGL, OSMesa or GLFW. A ``MUJOCO_GL`` the
user set is used as it is (``egl``, ``osmesa``, ``glfw`` or ``glx``; no fallback, and an error
that names the variable if it cannot render). Otherwise posekit tries EGL first and falls back to
OSMesa where EGL cannot create a context (no libEGL, no EGL device), and exports the choice as
``MUJOCO_GL`` so child processes inherit it; if neither works a :class:`PosekitError` says what
each one answered and what to install (Debian: ``libegl1`` + ``libegl-mesa0`` for EGL,
``libosmesa6`` for OSMesa). The trial runs in a fresh Python process, because PyOpenGL binds
one platform per process when it is first imported (a failed EGL attempt in this process
would rule OSMesa out). posekit creates its GL context from ``mujoco.egl`` / ``mujoco.osmesa``
/ ``mujoco.glfw`` directly rather than through :class:`mujoco.Renderer`, whose context class is
fixed when ``mujoco`` is first imported (``gym.make`` of a MuJoCo env imports it, picking GLFW
when ``MUJOCO_GL`` is unset). Software rendering (Mesa's llvmpipe through EGL or OSMesa) gives
the same pixels on every run on one machine; GPUs and other Mesa versions may differ slightly.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import threading
from collections.abc import Callable, Mapping
from typing import Any

from posekit.errors import PosekitError

#: MUJOCO_GL values posekit renders with, and the module whose ``GLContext`` each one uses
#: (mujoco itself maps ``glx`` to GLFW on Linux)
GL_BACKENDS: dict[str, str] = {
    "egl": "mujoco.egl",
    "osmesa": "mujoco.osmesa",
    "glfw": "mujoco.glfw",
    "glx": "mujoco.glfw",
}


#: what posekit tries, in order, when the user set no MUJOCO_GL
AUTO_BACKENDS = ("egl", "osmesa")


_INSTALL_HINT = (
    "install Mesa's EGL (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri) or OSMesa (Debian: "
    "libosmesa6), or set MUJOCO_GL to a backend that works on this machine"
)


_PROBE = """
import os, sys
try:
    import mujoco
    backend = sys.argv[1]
    module = __import__("mujoco." + backend, fromlist=["GLContext"])
    context = module.GLContext(16, 16)
    context.make_current()
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value).free()
    context.free()
except Exception as err:
    print(f"{type(err).__name__}: {err}", file=sys.stderr, flush=True)
    os._exit(1)  # no finalizers: their complaints about the half-made context would come last
"""
_chosen: str | None = None
_choice_lock = threading.Lock()


def choose_gl_backend(environ: Mapping[str, str], probe: Callable[[str], str | None]) -> str:
    """The OpenGL backend to render with, given the environment and a way to try a backend.

    A ``MUJOCO_GL`` in ``environ`` is returned as it is (validated, never probed). Otherwise
    each of :data:`AUTO_BACKENDS` is tried in order (only the one ``PYOPENGL_PLATFORM`` names,
    if that is set) and the first that works is returned.

    :param probe: ``probe(backend)`` returns ``None`` if the backend can create a context, else
        a one-line reason
    :raises PosekitError: if the user's MUJOCO_GL is not one posekit renders with, or if no
        backend works (the message lists each one's reason)

    Example:
        >>> choose_gl_backend({}, lambda b: None if b == "osmesa" else "no EGL device")
        'osmesa'
        >>> choose_gl_backend({"MUJOCO_GL": "egl"}, lambda b: "never asked")
        'egl'
    """
    user = environ.get("MUJOCO_GL", "").strip().lower()
    if user:
        if user not in GL_BACKENDS:
            raise PosekitError(
                f"MUJOCO_GL={environ['MUJOCO_GL']!r} cannot render offscreen frames; set it to "
                f"one of {', '.join(GL_BACKENDS)} or unset it (posekit then tries "
                f"{' and '.join(AUTO_BACKENDS)})"
            )
        return user
    candidates: tuple[str, ...] = AUTO_BACKENDS
    platform = environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if platform:
        if platform not in AUTO_BACKENDS:
            raise PosekitError(
                f"PYOPENGL_PLATFORM={environ['PYOPENGL_PLATFORM']!r} rules out EGL and OSMesa; "
                "unset it, or set MUJOCO_GL=glfw to render through it"
            )
        candidates = (platform,)
    reasons: dict[str, str] = {}
    for backend in candidates:
        reason = probe(backend)
        if reason is None:
            return backend
        reasons[backend] = reason
    said = "; ".join(f"{b}: {r}" for b, r in reasons.items())
    raise PosekitError(
        f"no OpenGL backend can render offscreen frames here ({said}); {_INSTALL_HINT}"
    )


def probe_gl_backend(backend: str, timeout: float = 120.0) -> str | None:
    """Try ``backend`` in a fresh Python process: ``None`` if it creates a GL and MuJoCo
    context, else the last line of what it printed (the error)."""
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        done = subprocess.run(
            [sys.executable, "-c", _PROBE, backend],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return f"no context within {timeout:g} s"
    if done.returncode == 0:
        return None
    lines = [line.strip() for line in done.stderr.splitlines() if line.strip()]
    return lines[-1] if lines else f"exit code {done.returncode}"


def gl_backend() -> str:
    """The OpenGL backend this process renders with, chosen once (:func:`choose_gl_backend`
    with :func:`probe_gl_backend`) and exported as ``MUJOCO_GL`` for child processes."""
    global _chosen
    with _choice_lock:
        if _chosen is None:
            _chosen = choose_gl_backend(os.environ, probe_gl_backend)
            os.environ["MUJOCO_GL"] = _chosen
        return _chosen


def _no_op(self: object) -> None:
    pass


def _gl_context(backend: str, width: int, height: int) -> Any:
    """A current GL context of ``backend``, at least ``width`` x ``height``."""
    where = f"MUJOCO_GL={backend}"
    if backend in ("egl", "osmesa"):
        platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
        if platform and platform != backend:
            raise PosekitError(
                f"{where} needs PYOPENGL_PLATFORM={backend} (or unset), but it is {platform!r}"
            )
        os.environ["PYOPENGL_PLATFORM"] = backend
    try:
        module = importlib.import_module(GL_BACKENDS[backend])
        # the renderer frees its context; the backend's own __del__ would run again at
        # interpreter exit, after PyOpenGL's globals are gone (mujoco.Renderer does the same)
        owned = type(f"Owned{module.GLContext.__name__}", (module.GLContext,), {"__del__": _no_op})
        context = owned(width, height)
        context.make_current()
    except Exception as err:  # ImportError, RuntimeError, OpenGL errors: all mean "cannot"
        raise PosekitError(
            f"{where} cannot create an OpenGL context: {err}; {_INSTALL_HINT}"
        ) from err
    return context
