"""RenderEngineVtk against RenderEngineGl in one run: the time of one
640×480 colour frame of the rig, the marker detector's corner error on
each engine's frames against the true projection, how far the two engines'
detected corners lie apart, and (``--mission``) the default rendered
mission's wall time and summary with each. Writes JSON beside the
machine's speed reference (uam_drake.analysis.machine).

RenderEngineGl needs an X display; on a machine without one run it under
a virtual display:

    xvfb-run -a python analysis/benchmark_renderer.py \\
        [--out analysis/results/renderer/benchmark_renderer.json] [--mission]

Each engine renders in a process of its own (one process renders
through one OpenGL window system: uam_drake.sensors.renderer), so vtk is
measured on its default EGL backend. The rounds alternate the engines so
that a change in the machine's speed during the run reaches both alike; a
frame's time is the median over its round's poses, the figure the median
over rounds.
"""

import argparse
import multiprocessing
import sys
import time

import numpy as np
from pydrake.math import RigidTransform

from uam_drake.analysis.machine import MachineInfo, WriteMeasured
from uam_drake.sensors.renderer import GlUnavailable
from uam_drake.sensors.rig_camera import RigRenderer
from uam_drake.vision.config import CameraIntrinsics
from uam_drake.vision.image_jacobian import project
from uam_drake.vision.marker_detector import detect_features, make_detector
from uam_drake.vision.target import RandomRigView, RigPoints

ENGINES = ("vtk", "gl")
# The summary keys compared between the engines' missions.
MISSION_KEYS = ("success", "time_to_target", "mission_time",
                "final_position_error", "final_orientation_error",
                "focal_length_estimate", "min_obstacle_distance")


class EngineProcess:
    """A process of its own for one engine (one process renders through one
    OpenGL window system: uam_drake.sensors.renderer), holding a
    RigRenderer and answering :meth:`Times`, :meth:`Corners` and
    :meth:`Mission`."""

    def __init__(self, engine: str):
        context = multiprocessing.get_context("spawn")
        self._pipe, child = context.Pipe()
        self._process = context.Process(target=_Serve, args=(engine, child),
                                        daemon=True)
        self._process.start()
        self.first_frame_ms = self._call("ready")

    def _call(self, *request):
        self._pipe.send(request)
        ok, answer = self._pipe.recv()
        if not ok:
            raise RuntimeError(answer)
        return answer

    def Times(self, views) -> list:
        """ms of each view's colour frame."""
        return self._call("times", views)

    def Corners(self, views) -> list:
        """(uv, visible, marker count, valid) of each view's detection."""
        return self._call("corners", views)

    def StationTimes(self, frames: int) -> list:
        """ms of each of ``frames`` colour frames of the station camera."""
        return self._call("station_times", frames)

    def Mission(self) -> dict:
        return self._call("mission")

    def close(self):
        self._pipe.send(("stop",))
        self._process.join(timeout=30)


def _Serve(engine: str, pipe):
    renderer = None
    while True:
        request = pipe.recv()
        try:
            if request[0] == "stop":
                return
            if request[0] == "ready":
                start = time.perf_counter()
                renderer = RigRenderer(CameraIntrinsics(), renderer=engine)
                renderer.Render(RandomRigView(np.random.default_rng(0)))
                answer = (time.perf_counter() - start) * 1e3
            elif request[0] == "times":
                answer = []
                for X_TC in request[1]:
                    start = time.perf_counter()
                    renderer.Render(X_TC)
                    answer.append((time.perf_counter() - start) * 1e3)
            elif request[0] == "corners":
                detector = make_detector()
                answer = []
                for X_TC in request[1]:
                    d = detect_features(renderer.Render(X_TC),
                                        detector=detector)
                    answer.append((d.uv, d.visible, len(d.ids),
                                   bool(d.valid)))
            elif request[0] == "station_times":
                answer = StationFrameTimes(engine, request[1])
            elif request[0] == "mission":
                answer = Mission(engine)
            pipe.send((True, answer))
        except Exception as e:            # noqa: BLE001 — to the parent
            pipe.send((False, f"{engine}: {type(e).__name__}: {e}"))


def FrameTimes(engines: dict, views, rounds: int) -> dict:
    """{engine: [median ms per frame of each round]}: each round renders
    every view once with each engine (the engines' order alternating)."""
    times = {name: [] for name in engines}
    for k in range(rounds):
        order = list(engines) if k % 2 == 0 else list(engines)[::-1]
        for name in order:
            times[name].append(float(np.median(engines[name].Times(views))))
    return times


def Accuracy(engines: dict, views, intrinsics) -> dict:
    """Per engine: the detected corners' error against the true projection
    (median, p90, max [px]), corners and markers seen, frames whose
    detection is valid; and between the engines: the distance of the same
    corner detected in both [px]."""
    p_T = RigPoints()
    truth = [project(X_TC.inverse().multiply(p_T.T).T,
                     intrinsics.focal_length, intrinsics.principal_point)
             for X_TC in views]
    out, uv = {}, {}
    for name, engine in engines.items():
        detections = engine.Corners(views)
        errors = np.concatenate([
            np.linalg.norm(d_uv - t, axis=1)[visible]
            for (d_uv, visible, _, _), t in zip(detections, truth)])
        uv[name] = np.concatenate([
            np.where(visible[:, None], d_uv, np.nan)
            for d_uv, visible, _, _ in detections])
        out[name] = dict(
            corner_error_median_px=float(np.median(errors)),
            corner_error_p90_px=float(np.percentile(errors, 90)),
            corner_error_max_px=float(np.max(errors)),
            corners=len(errors),
            markers_per_frame=float(np.mean([d[2] for d in detections])),
            valid_fraction=float(np.mean([d[3] for d in detections])),
            frames=len(views))
    a, b = (uv[name] for name in engines)
    both = ~np.isnan(a[:, 0]) & ~np.isnan(b[:, 0])
    gap = np.linalg.norm(a[both] - b[both], axis=1)
    out["between_engines"] = dict(
        corner_gap_median_px=float(np.median(gap)),
        corner_gap_p90_px=float(np.percentile(gap, 90)),
        corner_gap_max_px=float(np.max(gap)), corners=int(both.sum()),
        detected_by_one_only=int((np.isnan(a[:, 0])
                                  != np.isnan(b[:, 0])).sum()))
    return out


def StationFrameTimes(engine: str, frames: int) -> list:
    """ms of each of ``frames`` colour renders of the station's on-arm
    camera (the default scenario's scene: the UAM, the rig, the ground),
    the base moved 2 mm toward the rig between frames."""
    from uam_drake.assembly.station import MakeUamStation
    from uam_drake.scenario import LoadScenario

    scenario = LoadScenario()
    scenario.station.renderer = engine
    station = MakeUamStation(scenario)
    context = station.CreateDefaultContext()
    plant = station.parts.plant
    plant_context = plant.GetMyContextFromRoot(context)
    sensor = station.GetSubsystemByName("camera_sensor")
    sensor_context = sensor.GetMyContextFromRoot(context)
    image = sensor.color_image_output_port()
    body = plant.GetBodyByName("base_link", station.parts.uam)
    X_WB = station.parts.X_WB_initial
    image.Eval(sensor_context)
    times = []
    for k in range(frames):
        plant.SetFreeBodyPose(plant_context, body, RigidTransform(
            X_WB.rotation(), X_WB.translation() + [0.002 * k, 0.0, 1.0]))
        start = time.perf_counter()
        image.Eval(sensor_context)
        times.append((time.perf_counter() - start) * 1e3)
    return times


def Mission(engine: str) -> dict:
    """The default rendered mission with ``engine``: wall and CPU time (of
    this process and its threads), real-time factor and the summary's
    :data:`MISSION_KEYS`."""
    from uam_drake.mission.diagram import RunMission
    from uam_drake.scenario import LoadScenario, WithFeatureSource

    scenario = WithFeatureSource(LoadScenario(), "rendered")
    scenario.station.renderer = engine
    start, cpu = time.perf_counter(), time.process_time()
    result = RunMission(scenario)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    summary = result.summary()
    simulated = float(result.time[-1])
    return dict(wall_seconds=wall, cpu_seconds=cpu,
                simulated_seconds=simulated,
                real_time_factor=simulated / wall,
                summary={key: summary[key] for key in MISSION_KEYS})


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out", default="analysis/results/renderer/benchmark_renderer.json")
    parser.add_argument("--views", type=int, default=40,
                        help="camera poses (timed and detected) per engine")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--mission", action="store_true",
                        help="also fly the default rendered mission with "
                             "each engine")
    args = parser.parse_args()
    reason = GlUnavailable()
    if reason:
        sys.exit(f"benchmark_renderer: gl cannot render here: {reason}; run "
                 "under xvfb-run -a")
    results = dict(machine=MachineInfo())
    intrinsics = CameraIntrinsics()
    rng = np.random.default_rng(20261213)
    views = [RandomRigView(rng) for _ in range(args.views)]
    engines = {name: EngineProcess(name) for name in ENGINES}
    try:
        results["first_frame_ms"] = {
            name: e.first_frame_ms for name, e in engines.items()}
        times = FrameTimes(engines, views, args.rounds)
        size = f"{intrinsics.width}x{intrinsics.height}"
        results["frame_ms"] = {
            name: dict(median=float(np.median(t)), rounds=t, size=size,
                       views=len(views)) for name, t in times.items()}
        results["gl_over_vtk_frame_time"] = (
            results["frame_ms"]["gl"]["median"]
            / results["frame_ms"]["vtk"]["median"])
        results["accuracy"] = Accuracy(engines, views, intrinsics)
        for name in ENGINES:
            print(f"{name}: {results['frame_ms'][name]['median']:.2f} ms "
                  f"per {size} colour frame, corner error median "
                  f"{results['accuracy'][name]['corner_error_median_px']:.3f}"
                  " px")
        station = {name: [] for name in engines}
        for k in range(args.rounds):
            order = list(engines) if k % 2 == 0 else list(engines)[::-1]
            for name in order:
                station[name].append(float(np.median(
                    engines[name].StationTimes(args.views))))
        results["station_frame_ms"] = {
            name: dict(median=float(np.median(t)), rounds=t, size=size,
                       frames=args.views) for name, t in station.items()}
        for name in ENGINES:
            print(f"{name}: {results['station_frame_ms'][name]['median']:.2f}"
                  f" ms per {size} colour frame of the station camera")
        if args.mission:
            # vtk, gl, gl, vtk: each engine once early and once late.
            runs = {name: [] for name in engines}
            for name in ENGINES + ENGINES[::-1]:
                runs[name].append(engines[name].Mission())
            results["mission"] = {
                name: dict(runs=r, median_wall_seconds=float(np.median(
                    [m["wall_seconds"] for m in r])),
                    median_cpu_seconds=float(np.median(
                        [m["cpu_seconds"] for m in r])))
                for name, r in runs.items()}
            for name, m in results["mission"].items():
                print(f"{name}: default rendered mission "
                      f"{m['median_wall_seconds']:.1f} s wall, "
                      f"{m['median_cpu_seconds']:.1f} s CPU (median of "
                      f"{len(m['runs'])})")
    finally:
        for e in engines.values():
            e.close()
    WriteMeasured(results, args.out)


if __name__ == "__main__":
    main()
