"""The cameras' render engine, by name: Drake's RenderEngineVtk ("vtk") or
RenderEngineGl ("gl"), and "auto", which takes gl where it can run.

RenderEngineGl makes its OpenGL context through GLX only: it opens the X
display of ``DISPLAY`` (``XOpenDisplay(0)``) and throws when there is none
(Drake's geometry/render_gl/internal_opengl_context.cc and
internal_loaders.cc, ``GladLoaderLoadGlx``). EGL is the headless backend
of RenderEngineVtk, not of RenderEngineGl, so on a machine without a
display gl needs a virtual one (``xvfb-run``). :func:`GlUnavailable` asks
the same question Drake will, by opening and closing ``DISPLAY`` with
libX11 itself, so a run that cannot render with gl stops before its
diagram is built; Drake keeps the display it opened first for the rest of
the process, so its own answer would not follow a changed ``DISPLAY``.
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

__all__ = ["GlUnavailable", "MakeRenderEngine", "ResolveRenderer",
           "RENDERERS"]

_log = logging.getLogger(__name__)
_libx11 = None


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
            lib.XCloseDisplay.argtypes = [ctypes.c_void_p]
        _libx11 = lib
    return _libx11 or None


def GlUnavailable(environ=None) -> str:
    """Why RenderEngineGl cannot make its context with the environment
    ``environ`` (default ``os.environ``), or "" when it can: this Drake
    has no RenderEngineGl (macOS), ``DISPLAY`` is unset or empty, libX11
    is missing, or the display does not open."""
    if not kHasRenderEngineGl:
        return "this build of Drake has no RenderEngineGl"
    display = (os.environ if environ is None else environ).get("DISPLAY")
    if not display:
        return "it needs an X display and DISPLAY is not set"
    lib = _LibX11()
    if lib is None:
        return "it needs an X display and libX11 is not installed"
    handle = lib.XOpenDisplay(display.encode())
    if not handle:
        return f"the X display DISPLAY={display} does not open"
    lib.XCloseDisplay(handle)
    return ""


def _Unavailable(key: str, reason: str) -> ScenarioError:
    fix = ("" if "no RenderEngineGl" in reason
           else "run under xvfb-run (a virtual X display) or ")
    return ScenarioError(f"'{key}': gl cannot render here: {reason}; {fix}"
                         f"set {key}: vtk")


def ResolveRenderer(name: str, key: str, environ=None) -> str:
    """The engine ``name`` ("auto", "vtk" or "gl", the value of scenario
    key ``key``) stands for with ``environ`` (default ``os.environ``):
    "vtk" or "gl". "auto" is gl where :func:`GlUnavailable` finds no
    reason against it, else vtk (the reason logged at info).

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
    if reason:
        _log.info("%s auto: vtk (%s)", key, reason)
        return "vtk"
    _log.info("%s auto: gl", key)
    return "gl"


def MakeRenderEngine(name: str, key: str):
    """A new render engine for ``name`` (resolved by
    :func:`ResolveRenderer` first; ``key`` names the scenario key in its
    errors): RenderEngineVtk or RenderEngineGl with Drake's default
    parameters.

    Raises:
        ScenarioError: as :func:`ResolveRenderer`, or Drake could not make
            the GL context after all (the display went away).
    """
    if ResolveRenderer(name, key) == "vtk":
        return MakeRenderEngineVtk(RenderEngineVtkParams())
    try:
        return MakeRenderEngineGl(RenderEngineGlParams())
    except RuntimeError as e:
        raise _Unavailable(key, " ".join(str(e).split())) from None
