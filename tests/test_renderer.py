"""The renderer keys (``station.renderer``, ``free_camera.renderer``): their
validation, gl's refusal where it cannot make its context (the environment
controlled here, not read from the machine), the CLI's exit 2 before any
diagram is built, one window system per process, and, where this machine
can render gl, gl's detected corners against vtk's and the true
projection."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from uam_drake import cli
from uam_drake.scenario import LoadScenario, ScenarioError
from uam_drake.sensors import renderer
from uam_drake.sensors.renderer import (
    GlUnavailable, MakeRenderEngine, ResolveRenderer)

ROOT = Path(__file__).resolve().parents[1]


def _free_display_number() -> int:
    """A display number with no local X server socket."""
    n = 987
    while Path(f"/tmp/.X11-unix/X{n}").exists():
        n += 1
    return n


@pytest.mark.parametrize("key", ["station.renderer", "free_camera.renderer"])
def test_the_keys_take_the_three_engines_and_refuse_others(key):
    section, name = key.split(".")
    for value in ("auto", "vtk", "gl"):
        # Whether gl can run is the machine's question, not the file's.
        scenario = LoadScenario(text=f"{section}: {{{name}: {value}}}")
        assert getattr(getattr(scenario, section), name) == value
    with pytest.raises(ScenarioError) as error:
        LoadScenario(text=f"{section}: {{{name}: opengl}}")
    assert f"'{key}'" in str(error.value)
    assert "auto, vtk, gl" in str(error.value) and "opengl" in str(error.value)


def test_the_default_is_auto():
    scenario = LoadScenario()
    assert scenario.station.renderer == "auto"
    assert scenario.free_camera.renderer == "auto"


def test_gl_without_display_names_the_key_and_the_fix(caplog, monkeypatch):
    monkeypatch.setattr(renderer, "_logged", set())
    assert "DISPLAY is not set" in GlUnavailable(environ={})
    assert "DISPLAY is not set" in GlUnavailable(environ={"DISPLAY": ""})
    with pytest.raises(ScenarioError) as error:
        ResolveRenderer("gl", "station.renderer", environ={})
    message = str(error.value)
    assert message.startswith("'station.renderer': gl cannot render here")
    assert "xvfb-run" in message and "station.renderer: vtk" in message
    assert "\n" not in message
    # auto falls back to vtk and says why; vtk never asks.
    with caplog.at_level("INFO", logger="uam_drake.sensors.renderer"):
        assert ResolveRenderer("auto", "station.renderer", environ={}) \
            == "vtk"
    assert "station.renderer auto: vtk (it needs an X display" in caplog.text
    caplog.clear()
    with caplog.at_level("INFO", logger="uam_drake.sensors.renderer"):
        ResolveRenderer("auto", "station.renderer", environ={})
    assert caplog.text == ""        # said once a process
    assert ResolveRenderer("vtk", "station.renderer", environ={}) == "vtk"


def test_the_summary_names_the_engine_that_drew_the_frames(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    # Features not rendered: no engine, whatever the key asks.
    assert renderer.RendererUsed("ground_truth", "gl", "station.renderer") \
        is None
    assert renderer.RendererUsed("rendered", "auto",
                                 "station.renderer") == "vtk"
    with pytest.raises(ScenarioError, match="free_camera.renderer"):
        renderer.RendererUsed("rendered", "gl", "free_camera.renderer")


def test_gl_with_a_display_that_does_not_open():
    display = f":{_free_display_number()}"
    reason = GlUnavailable(environ={"DISPLAY": display})
    if renderer._LibX11() is None:
        assert "libX11" in reason
    else:
        assert reason == f"the X display DISPLAY={display} does not open"
    with pytest.raises(ScenarioError, match="xvfb-run"):
        ResolveRenderer("gl", "free_camera.renderer",
                        environ={"DISPLAY": display})


def test_one_window_system_per_process(monkeypatch, caplog):
    # A display taken as open (the probe's cache), so that only the
    # process's window systems decide.
    monkeypatch.setitem(renderer._open_displays, ":fake", 1)
    environ = {"DISPLAY": ":fake"}
    monkeypatch.setattr(renderer, "_window_systems", set())
    assert GlUnavailable(environ) == ""
    assert ResolveRenderer("gl", "station.renderer", environ) == "gl"
    assert ResolveRenderer("auto", "station.renderer", environ) == "gl"
    monkeypatch.setattr(renderer, "_window_systems", {"egl"})
    monkeypatch.setattr(renderer, "_logged", set())
    with pytest.raises(ScenarioError, match="process of its own"):
        ResolveRenderer("gl", "station.renderer", environ)
    with caplog.at_level("INFO", logger="uam_drake.sensors.renderer"):
        assert ResolveRenderer("auto", "station.renderer", environ) == "vtk"
    assert "already renders with vtk through EGL" in caplog.text
    # vtk follows the process: EGL (its default) first, GLX after a gl.
    monkeypatch.setattr(renderer, "MakeRenderEngineVtk", lambda params: params)
    monkeypatch.setattr(renderer, "_window_systems", set())
    assert MakeRenderEngine("vtk", "station.renderer").backend == ""
    assert renderer._window_systems == {"egl"}
    monkeypatch.setattr(renderer, "_window_systems", {"glx"})
    assert MakeRenderEngine("vtk", "station.renderer").backend == "GLX"


@pytest.mark.parametrize("verb, text, key", [
    ("simulate", "vision: {feature_source: rendered}\ntarget: {kind: rig}\n"
                 "station: {renderer: gl}\n", "station.renderer"),
    ("free-camera", "vision: {feature_source: rendered}\n"
                    "target: {kind: rig}\nfree_camera: {renderer: gl}\n",
     "free_camera.renderer"),
])
def test_cli_refuses_gl_without_display_before_building(
        verb, text, key, tmp_path, monkeypatch, capsys):
    import uam_drake.free_camera.diagram as free_camera_diagram
    import uam_drake.mission.diagram as mission_diagram

    def _never(*args, **kwargs):
        raise AssertionError("a diagram was built")

    monkeypatch.setattr(mission_diagram, "RunMission", _never)
    monkeypatch.setattr(free_camera_diagram, "RunFreeCamera", _never)
    monkeypatch.delenv("DISPLAY", raising=False)
    scenario = tmp_path / "gl.yaml"
    scenario.write_text(text)
    out = tmp_path / "out"
    assert cli.main([verb, str(scenario), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"uam-drake: error: {scenario}: '{key}': gl "
                               "cannot render here")
    assert "xvfb-run" in lines[0] and f"{key}: vtk" in lines[0]
    assert not out.exists()


def test_cli_does_not_ask_for_a_renderer_it_does_not_use(
        tmp_path, monkeypatch):
    # Ground-truth features switch the camera off: gl is never made.
    monkeypatch.delenv("DISPLAY", raising=False)
    scenario = tmp_path / "gl.yaml"
    scenario.write_text("station: {renderer: gl}\n")
    loaded = cli._load(str(scenario), "ground-truth")
    assert loaded.station.renderer == "gl"
    assert not loaded.station.render_camera


# The gl side of the comparison: a process of its own (this one may already
# render with vtk through EGL), given the display tests/conftest.py took
# from the suite. Prints {"unavailable": reason} or the rendered views'
# detections and engines.
_GL_SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    from pydrake.math import RigidTransform
    from uam_drake.sensors.renderer import GlUnavailable
    reason = GlUnavailable()
    if reason:
        print(json.dumps(dict(unavailable=reason)))
        sys.exit(0)
    from uam_drake.sensors.rig_camera import RENDERER, RigRenderer
    from uam_drake.vision.config import CameraIntrinsics
    from uam_drake.vision.marker_detector import detect_features

    def engine(rig):
        scene_graph = rig._diagram.GetSubsystemByName("scene_graph")
        return (scene_graph.GetRendererTypeName(RENDERER),
                scene_graph.GetRendererParameterYaml(RENDERER))

    poses = [RigidTransform(np.array(X)) for X in json.loads(sys.stdin.read())]
    rig = RigRenderer(CameraIntrinsics(), renderer="gl")
    out = []
    for X in poses:
        d = detect_features(rig.Render(X))
        out.append(dict(uv=d.uv.tolist(), visible=d.visible.tolist()))
    # A vtk engine after gl in this process: on VTK's GLX backend.
    vtk = RigRenderer(CameraIntrinsics(), renderer="vtk")
    vtk_image = vtk.Render(poses[0])
    print(json.dumps(dict(detections=out, gl_engine=engine(rig),
                          vtk_engine=engine(vtk),
                          vtk_mean=float(vtk_image.mean()))))
""")


def _views():
    """Six cameras 0.5–1.2 m from the rig, 15–60° above it, aimed at its
    centre (X_TC)."""
    from uam_drake.vision.target import RandomRigView
    rng = np.random.default_rng(5)
    return [RandomRigView(rng, jitter=False) for _ in range(6)]


def test_gl_frames_detect_the_corners_vtk_frames_do():
    from uam_drake.sensors.rig_camera import RigRenderer
    from uam_drake.vision.config import CameraIntrinsics
    from uam_drake.vision.image_jacobian import project
    from uam_drake.vision.marker_detector import detect_features
    from uam_drake.vision.target import RigPoints

    intrinsics = CameraIntrinsics()
    display = os.environ.get("UAM_DRAKE_TEST_DISPLAY")
    if not display:
        pytest.skip("no X display for gl (tests/conftest.py keeps DISPLAY "
                    "as UAM_DRAKE_TEST_DISPLAY; run the tests under "
                    "xvfb-run -a to include gl)")
    views = _views()
    run = subprocess.run(
        [sys.executable, "-c", _GL_SCRIPT], cwd=ROOT, text=True,
        capture_output=True, timeout=300,
        env=dict(os.environ, DISPLAY=display),
        input=json.dumps([X.GetAsMatrix4().tolist() for X in views]))
    assert run.returncode == 0, run.stderr
    gl = json.loads(run.stdout.strip().splitlines()[-1])
    if "unavailable" in gl:
        pytest.skip(f"gl cannot render on this machine: {gl['unavailable']}")
    assert "RenderEngineGl" in gl["gl_engine"][0]
    assert "RenderEngineVtk" in gl["vtk_engine"][0]
    assert "backend: GLX" in gl["vtk_engine"][1]
    vtk = RigRenderer(intrinsics, renderer="vtk")
    # vtk on GLX draws what vtk on EGL (this process's) draws.
    assert abs(gl["vtk_mean"] - vtk.Render(views[0]).mean()) < 0.5
    gaps, gl_errors = [], []
    for X_TC, g in zip(views, gl["detections"]):
        d = detect_features(vtk.Render(X_TC))
        uv, visible = np.array(g["uv"]), np.array(g["visible"])
        # The same markers, their corners where vtk's are and where the
        # rig's corners project.
        np.testing.assert_array_equal(visible, d.visible)
        gaps.extend(np.linalg.norm(uv - d.uv, axis=1)[visible])
        truth = project(X_TC.inverse().multiply(RigPoints().T).T,
                        intrinsics.focal_length, intrinsics.principal_point)
        gl_errors.extend(np.linalg.norm(uv - truth, axis=1)[visible])
    assert len(gaps) >= 100
    assert np.median(gaps) < 0.4 and np.percentile(gaps, 90) < 1.0
    assert np.median(gl_errors) < 0.3
