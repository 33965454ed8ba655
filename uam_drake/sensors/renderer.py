"""The cameras' render engine, by name: Drake's RenderEngineVtk ("vtk") or
RenderEngineGl ("gl"), and "auto", which takes gl where it can run.

RenderEngineGl makes its OpenGL context through GLX only: it opens the X
display of ``DISPLAY`` (``XOpenDisplay(0)``) and throws when there is none
(Drake's geometry/render_gl/internal_loaders.cc, ``GladLoaderLoadGlx``,
called by internal_opengl_context.cc). EGL is the headless backend of
RenderEngineVtk (its default on Linux: geometry/render_vtk/
render_engine_vtk_params.cc), not of RenderEngineGl (drake issue #21050
asks for it), so on a machine without a display gl needs a virtual one
(``xvfb-run``). :func:`GlUnavailable` asks the question Drake will, by
opening ``DISPLAY`` with libX11 itself, so a run that cannot render with
gl stops before its diagram is built (Drake keeps the display it opened
first for the rest of the process, so its own answer would not follow a
changed ``DISPLAY``).

One process renders through one OpenGL window system: with Mesa, once an
EGL context has been current in a process, GLX refuses to make its own
current (an X error, ``BadAccess`` on ``X_GLXMakeCurrent``, that ends the
process; pyvista/pyvista#8817 meets the same). So after a gl engine, vtk
engines of the same process render through VTK's GLX backend (which
shares the display); after a vtk engine through EGL, gl is refused with a
clear error and "auto" takes vtk.
"""

import ctypes
import ctypes.util
import logging
import os

from pydrake.geometry import (
    MakeRenderEngineGl, MakeRenderEngineVtk, RenderEngineGlParams,
    RenderEngineVtkParams, kHasRenderEngineGl)

from uam_drake.errors import ScenarioError
from uam_drake.sensors.config import RENDERERS, ValidateRenderer

__all__ = ["GlUnavailable", "MakeRenderEngine", "RendererUsed",
           "ResolveRenderer",
           "RENDERERS"]

_log = logging.getLogger(__name__)
_libx11 = None
_open_displays = {}   # DISPLAY → the probe's open connection
# The OpenGL window systems this process's engines use: "egl" (a vtk
# engine on VTK's EGL backend), "glx" (a gl engine).
_window_systems = set()
_logged = set()       # the "auto" choices logged


def _LibX11():
    """libX11 (loaded once), or None where it is not installed."""
    global _libx11
    if _libx11 is None:
        name = "libX11.so.6"
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            found = ctypes.util.find_library("X11")
            try:
                lib = ctypes.CDLL(found) if found else False
            except OSError:
                lib = False
        if lib:
            lib.XOpenDisplay.argtypes = [ctypes.c_char_p]
            lib.XOpenDisplay.restype = ctypes.c_void_p
        _libx11 = lib
    return _libx11 or None


def GlUnavailable(environ=None) -> str:
    """Why RenderEngineGl cannot make its context with the environment
    ``environ`` (default ``os.environ``) in this process, or "" when it
    can: this Drake has no RenderEngineGl (macOS), ``DISPLAY`` is unset or
    empty, libX11 is missing, the display does not open, or this process
    already renders with vtk through EGL."""
    if not kHasRenderEngineGl:
        return "this build of Drake has no RenderEngineGl"
    display = (os.environ if environ is None else environ).get("DISPLAY")
    if not display:
        return "it needs an X display and DISPLAY is not set"
    lib = _LibX11()
    if lib is None:
        return "it needs an X display and libX11 is not installed"
    if display not in _open_displays:
        handle = lib.XOpenDisplay(display.encode())
        if not handle:
            return f"the X display DISPLAY={display} does not open"
        # Kept open: an X server resets when its last client leaves (Xvfb
        # under xvfb-run does), and Drake's own XOpenDisplay right after a
        # closed probe can meet that reset and fail.
        _open_displays[display] = handle
    if "egl" in _window_systems:
        return ("this process already renders with vtk through EGL, and "
                "GLX cannot follow EGL in one process")
    return ""


def _Unavailable(key: str, reason: str) -> ScenarioError:
    if "no RenderEngineGl" in reason:
        fix = ""
    elif "EGL" in reason:
        fix = "render gl in a process of its own or "
    else:
        fix = "run under xvfb-run (a virtual X display) or "
    return ScenarioError(f"'{key}': gl cannot render here: {reason}; {fix}"
                         f"set {key}: vtk")


def ResolveRenderer(name: str, key: str, environ=None) -> str:
    """The engine ``name`` ("auto", "vtk" or "gl", the value of scenario
    key ``key``) stands for with ``environ`` (default ``os.environ``) in
    this process: "vtk" or "gl". "auto" is gl where
    :func:`GlUnavailable` finds no reason against it, else vtk (the choice
    and its reason logged at info, once a process).

    Raises:
        ScenarioError: ``name`` is not an engine, or is "gl" where gl
            cannot render (naming the key, the reason and the fix).
    """
    ValidateRenderer(name, key)
    if name == "vtk":
        return "vtk"
    reason = GlUnavailable(environ)
    if name == "gl":
        if reason:
            raise _Unavailable(key, reason)
        return "gl"
    choice = "vtk" if reason else "gl"
    message = f"{key} auto: {choice}" + (f" ({reason})" if reason else "")
    if message not in _logged:      # once a process, not once a run
        _logged.add(message)
        _log.info("%s", message)
    return choice


def RendererUsed(feature_source: str, renderer: str, key: str):
    """The render engine that drew the detector's frames ("vtk" or "gl",
    "auto" resolved as the run resolved it), or None when the features
    were not rendered."""
    if feature_source != "rendered":
        return None
    return ResolveRenderer(renderer, key)


def MakeRenderEngine(name: str, key: str):
    """A new render engine for ``name`` (resolved by
    :func:`ResolveRenderer` first; ``key`` names the scenario key in its
    errors), with Drake's default parameters: RenderEngineGl, or
    RenderEngineVtk on its default EGL backend (on GLX once this process
    has a gl engine: see the module docstring).

    Raises:
        ScenarioError: as :func:`ResolveRenderer`, or Drake could not make
            the GL context after all (the display went away).
    """
    if ResolveRenderer(name, key) == "vtk":
        if "glx" in _window_systems:
            return MakeRenderEngineVtk(RenderEngineVtkParams(backend="GLX"))
        _window_systems.add("egl")
        return MakeRenderEngineVtk(RenderEngineVtkParams())
    try:
        engine = MakeRenderEngineGl(RenderEngineGlParams())
    except RuntimeError as e:
        raise _Unavailable(key, " ".join(str(e).split())) from None
    _window_systems.add("glx")
    return engine
