"""Where a mission's wall time goes: a ground-truth and a rendered default
mission, each run once untimed (warm-up), once timed and once under
cProfile; writes JSON and a Markdown table.

    python analysis/profile_mission.py [--out analysis/results/profile]

For each mission it reports the wall time of the diagram build, of the
simulation and of the result's post-processing, and splits the simulation
by who spends it: every Python callback that Drake's simulator calls
(a LeafSystem's update or output function) is charged with its cumulative
time, grouped by its module; what remains inside ``Simulator.AdvanceTo`` is
Drake's own C++ (the MultibodyPlant step with its contact solve, the scene
graph, rendering, the loggers and primitives). cProfile slows Python down
more than C++, so the shares are of the profiled run; the unprofiled wall
time is reported beside them.

Two measurements split the C++ part further: one discrete plant step of the
station's MultibodyPlant alone (no Python systems) in the air and resting
on its feet, and one 640×480 render of the on-arm camera, in each of
RenderEngineVtk's three pipelines (the colour image the detector reads;
depth and label images of the same scene, which skip the colour
pipeline's lighting and anti-aliasing passes).

From those it writes the *floors*: the real-time factor a mission could
not exceed on this machine even if every Python system cost nothing —
rendered, 1 / (camera rate × one colour render); on ground truth, 1 /
(plant steps per simulated second × one airborne plant step), and the
simulated time over the profiled mission's C++ remainder — and the
real-time factor per process a sweep of default missions needs for a
given number of missions a minute on the machine's cores.
"""

import argparse
import cProfile
import os
import pstats
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from uam_drake.analysis.machine import MachineInfo, Remeasure
from uam_drake.logfile import JsonText
from uam_drake.assembly.mission_diagram import MakeMissionDiagram
from uam_drake.mission.diagram import RunMission
from uam_drake.scenario import LoadScenario, WithFeatureSource


def _group(filename: str, name: str) -> str:
    """The module (``uam_drake/...`` path without .py) or library a
    callback belongs to."""
    if "/uam_drake/" in filename:
        return filename.split("/uam_drake/", 1)[1].removesuffix(".py")
    if "pydrake" in filename or "pydrake" in name:
        return "pydrake (Python side)"
    return filename.rsplit("/", 1)[-1] or name


def _callbacks(stats: pstats.Stats) -> tuple:
    """(C++ self time of AdvanceTo [s], {module: (calls, seconds)}) from the
    profile: every function called directly by AdvanceTo is a callback."""
    advance = [f for f in stats.stats if f[2].endswith("AdvanceTo>")
               or f[2] == "<built-in method pydrake.systems.analysis.AdvanceTo>"]
    cpp_self = sum(stats.stats[f][2] for f in advance)
    groups = defaultdict(lambda: [0, 0.0])
    for func, (_, _, _, _, callers) in stats.stats.items():
        for caller in advance:
            if caller in callers:
                calls, _, _, cumulative = callers[caller][:4]
                group = _group(func[0], func[2])
                groups[group][0] += calls
                groups[group][1] += cumulative
    return cpp_self, {k: tuple(v) for k, v in groups.items()}


CPP = "Drake C++ (plant, contact, geometry, rendering, loggers)"


def ProfileMission(features: str, duration: float = None) -> dict:
    scenario = WithFeatureSource(LoadScenario(), features)
    RunMission(scenario, duration=duration)    # warm-up (VTK, imports)
    start = time.perf_counter()
    MakeMissionDiagram(scenario)
    build = time.perf_counter() - start
    start = time.perf_counter()
    result = RunMission(scenario, duration=duration)
    total = time.perf_counter() - start
    simulated = float(result.time[-1])
    profiler = cProfile.Profile()
    profiler.enable()
    RunMission(scenario, duration=duration)
    profiler.disable()
    stats = pstats.Stats(profiler)
    advance = [f for f in stats.stats if "AdvanceTo" in f[2]]
    simulate_profiled = sum(stats.stats[f][3] for f in advance)
    cpp_self, groups = _callbacks(stats)
    rows = sorted(groups.items(), key=lambda kv: -kv[1][1])
    share = {CPP: dict(calls=None, seconds=cpp_self,
                  share=cpp_self / simulate_profiled)}
    for name, (calls, seconds) in rows:
        share[name] = dict(calls=int(calls), seconds=seconds,
                           us_per_call=1e6 * seconds / max(calls, 1),
                           share=seconds / simulate_profiled)
    return dict(features=features, simulated_seconds=simulated,
                wall_seconds=total, build_seconds=build,
                real_time_factor=simulated / total,
                profiled_simulate_seconds=simulate_profiled,
                profile=share)


def PlantStep() -> dict:
    """µs per discrete step of the station's MultibodyPlant alone (no
    Python system in the loop): in the air, a vertical force at the UAM's
    centre of mass balancing its weight and the arm's actuators holding it
    against gravity (as in flight: no contact, no joint at a limit); in the
    air with the arm unactuated, so it falls onto its joint limits (SAP
    then solves limit constraints every step); and standing on its feet
    (four foot contacts)."""
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import ExternallyAppliedSpatialForce
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from uam_drake.plant.uam_plant import AddUamPlant
    out = {}
    for case, start, lift, hold_arm in (
            ("airborne", "hovering", 1.0, True),
            ("airborne_arm_on_limits", "hovering", 1.0, False),
            ("on_ground", "landed", 0.0, True)):
        scenario = LoadScenario(text=f"station: {{start: {start}}}")
        builder = DiagramBuilder()
        parts = AddUamPlant(builder, scenario.station)
        plant = parts.plant
        diagram = builder.Build()
        simulator = Simulator(diagram)
        context = plant.GetMyMutableContextFromRoot(
            simulator.get_mutable_context())
        u = np.zeros(plant.num_actuated_dofs())
        if hold_arm:
            # B u = −τ_g on the arm's joints (least squares over B).
            tau_g = plant.CalcGravityGeneralizedForces(context)
            B = plant.MakeActuationMatrix()
            u = np.linalg.lstsq(B[6:], -tau_g[6:], rcond=None)[0]
        plant.get_actuation_input_port().FixValue(context, u)
        force = ExternallyAppliedSpatialForce()
        base = plant.GetBodyByName("base_link")
        force.body_index = base.index()
        # At the centre of mass of the whole UAM, so it hovers level.
        force.p_BoBq_B = plant.CalcCenterOfMassPositionInWorld(
            context, [parts.uam]) - plant.EvalBodyPoseInWorld(
                context, base).translation()
        force.F_Bq_W = SpatialForce(np.zeros(3), [
            0, 0, lift * 9.81 * plant.CalcTotalMass(context, [parts.uam])])
        plant.get_applied_spatial_force_input_port().FixValue(
            context, [force])
        simulator.AdvanceTo(0.2)
        steps = 2000
        samples = []
        for _ in range(3):   # the best of three: the least disturbed
            start_time = time.perf_counter()
            simulator.AdvanceTo(context.get_time()
                                + steps * scenario.station.time_step)
            samples.append(time.perf_counter() - start_time)
        contacts = plant.get_contact_results_output_port().Eval(
            context).num_point_pair_contacts()
        q_arm = np.array([j.get_angle(context) for j in parts.arm_joints])
        at_limit = int(np.sum((q_arm <= parts.arm_lower + 1e-3)
                              | (q_arm >= parts.arm_upper - 1e-3)))
        out[case] = dict(us_per_step=1e6 * min(samples) / steps,
                         contacts_at_end=int(contacts),
                         arm_joints_at_limit=at_limit)
    return out


def RenderFrame(renders: int = 300) -> dict:
    """ms per 640×480 render of the station's camera (the RgbdSensor's
    colour image, re-rendered after each small move of the base), and the
    same for its depth and label images: the median of ``renders`` renders
    each, and for the colour image also the 5th percentile (the machine's
    speed moves within seconds; this is about the fastest it gives)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.sensors import RgbdSensor

    from uam_drake.assembly.station import MakeUamStation
    scenario = LoadScenario(text="station: {start: hovering}")
    station = MakeUamStation(scenario)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    for name in ("base_velocity_command", "arm_velocity_command"):
        port = station.GetInputPort(name)
        port.FixValue(context, np.zeros(port.size()))
    (sensor,) = [s for s in station.GetSystems() if isinstance(s, RgbdSensor)]
    sensor_context = sensor.GetMyContextFromRoot(context)
    plant = station.parts.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    out = dict(camera_rate=scenario.station.camera_rate,
               width=scenario.camera.width,
               height=scenario.camera.height)
    for name, image in (
            ("color", sensor.color_image_output_port()),
            ("depth", sensor.depth_image_32F_output_port()),
            ("label", sensor.label_image_output_port())):
        image.Eval(sensor_context)
        q = plant.GetPositions(plant_context)
        samples = []
        for _ in range(renders):
            q[6] += 1e-6
            plant.SetPositions(plant_context, q)
            start = time.perf_counter()
            image.Eval(sensor_context)
            samples.append(time.perf_counter() - start)
        out[f"{name}_ms"] = 1e3 * float(np.median(samples))
        if name == "color":
            out["color_ms_p5"] = 1e3 * float(np.percentile(samples, 5))
    return out


SWEEP_TARGET = 140.0  # missions a minute (the throughput issue's target)


def Floors(results: dict) -> dict:
    """The ceilings the measured C++ costs put on the real-time factor, and
    the factor per process a sweep of the default ground-truth mission
    needs for :data:`SWEEP_TARGET` missions a minute on this machine's
    cores (``os.cpu_count()`` processes)."""
    render = results["render"]
    step = results["plant_step"]["airborne"]["us_per_step"] * 1e-6
    time_step = LoadScenario().station.time_step
    (ground_truth,) = [m for m in results["missions"]
                       if m["features"] == "ground_truth"]
    processes = os.cpu_count() or 1
    mission = ground_truth["simulated_seconds"]
    def rendered(ms):       # 1 / (frames a simulated second × one frame)
        return 1.0 / (render["camera_rate"] * ms * 1e-3)
    return dict(
        rendered_ceiling=rendered(render["color_ms"]),
        rendered_ceiling_fastest=rendered(render["color_ms_p5"]),
        ground_truth_ceiling=time_step / step,
        ground_truth_cpp_remainder_ceiling=mission
        / ground_truth["profile"][CPP]["seconds"],
        sweep_processes=processes,
        default_mission_seconds=mission,
        sweep_target_per_minute=SWEEP_TARGET,
        sweep_needs_real_time_factor=SWEEP_TARGET * mission
        / (60.0 * processes),
        sweep_at_measured_factor=60.0 * processes
        * ground_truth["real_time_factor"] / mission)


def _markdown(results: dict) -> str:
    lines = ["# Mission profile", "",
             f"Machine: Python {results['machine']['python']}, "
             f"{results['machine']['system']}.", ""]
    for m in results["missions"]:
        lines += [f"## {m['features']} mission", "",
                  f"Simulated {m['simulated_seconds']:.2f} s in "
                  f"{m['wall_seconds']:.2f} s wall (real-time factor "
                  f"{m['real_time_factor']:.1f}); diagram build "
                  f"{m['build_seconds']:.2f} s of it. Profiled simulation: "
                  f"{m['profiled_simulate_seconds']:.2f} s.", "",
                  "| spent in | calls | s (profiled) | µs/call | share |",
                  "|---|---:|---:|---:|---:|"]
        for name, r in m["profile"].items():
            if r["share"] < 0.005:
                continue
            calls = "" if r["calls"] is None else str(r["calls"])
            per = "" if r["calls"] is None else f"{r['us_per_call']:.0f}"
            lines.append(f"| {name} | {calls} | {r['seconds']:.3f} | {per} | "
                         f"{100 * r['share']:.1f} % |")
        lines.append("")
    p, r, f = results["plant_step"], results["render"], results["floors"]
    lines += ["## Drake's share, measured apart", "",
              f"- One plant step (MultibodyPlant alone, 2 ms): "
              f"{p['airborne']['us_per_step']:.1f} µs in the air with the "
              f"arm held, "
              f"{p['airborne_arm_on_limits']['us_per_step']:.1f} µs with "
              f"the arm resting on its joint limits "
              f"({p['airborne_arm_on_limits']['arm_joints_at_limit']} "
              f"joints), "
              f"{p['on_ground']['us_per_step']:.1f} µs on its feet "
              f"({p['on_ground']['contacts_at_end']} contact points).",
              f"- One 640×480 render: {r['color_ms']:.1f} ms for the colour"
              f" image ({r['depth_ms']:.1f} ms depth, {r['label_ms']:.1f} ms"
              " label, of the same scene).", "",
              "## Floors on this machine", "",
              f"- Rendered: at most {f['rendered_ceiling']:.2f}× real time "
              f"with every Python system free ({r['camera_rate']:g} colour "
              f"renders a simulated second at {r['color_ms']:.1f} ms; "
              f"{f['rendered_ceiling_fastest']:.2f}× at the fastest 5 % of "
              f"renders, {r['color_ms_p5']:.1f} ms).",
              f"- Ground truth: at most {f['ground_truth_ceiling']:.1f}× real"
              " time from the airborne plant step alone; at most "
              f"{f['ground_truth_cpp_remainder_ceiling']:.1f}× from the "
              "whole C++ remainder of the profiled mission (the plant with "
              "its contacts, the framework around every step, the "
              "logger, and pybind11's calls into the Python systems, which "
              "cProfile cannot tell apart from the C++).",
              f"- Sweep: the default mission simulates "
              f"{f['default_mission_seconds']:.1f} s, so "
              f"{f['sweep_target_per_minute']:g} missions a minute on "
              f"{f['sweep_processes']} processes need "
              f"{f['sweep_needs_real_time_factor']:.1f}× real time per "
              f"process; the measured ground-truth factor gives "
              f"{f['sweep_at_measured_factor']:.1f} a minute.", ""]
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="analysis/results/profile")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds per mission (a toy run for "
                             "analysis/reproduce.py --smoke; default: "
                             "until it lands)")
    args = parser.parse_args()
    results = dict(
        machine=MachineInfo(),
        missions=[ProfileMission("ground_truth", args.duration),
                  ProfileMission("rendered", args.duration)],
        plant_step=PlantStep(),
        render=RenderFrame(10 if args.duration else 300))
    results["floors"] = Floors(results)
    Remeasure(results["machine"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "profile.json").write_text(JsonText(results))
    (out / "profile.md").write_text(_markdown(results))
    print(_markdown(results))


if __name__ == "__main__":
    main()
