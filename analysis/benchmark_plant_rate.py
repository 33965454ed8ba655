"""What the plant-rate levers of issue 29 pay on the default ground-truth
mission: the simulator's step times, the cost of one more step, the
schedule with every arm-servo update on the plant's grid, and (with
``--compare DIR``, another checkout of the package, e.g. one whose
attitude loop runs in Drake's C++) the attitude loop's cost per update and
the mission's real-time factor of that checkout against this one, measured
alternately in the same run. Writes JSON beside the machine's speed
reference (``uam_drake.analysis.machine``); ratios, not absolute speeds,
are what compare across runs.

    python analysis/benchmark_plant_rate.py [--out out/plant_rate.json]
        [--compare DIR] [--rounds 3] [--duration S]
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from uam_drake.analysis.machine import MachineInfo, WriteMeasured

# Two step times closer than this [s] are one instant split by rounding
# (Drake computes each event time as offset + k·period in floating point).
SPLIT = 1e-9

# The snippets the --compare runs execute in either checkout (the same
# public API in both: RunMission, AttitudeLoop).
_MISSION = """
import json, time
from uam_drake.mission.diagram import RunMission
from uam_drake.scenario import LoadScenario, WithFeatureSource
scenario = WithFeatureSource(LoadScenario(None), "ground_truth")
wall, cpu = time.perf_counter(), time.process_time()
result = RunMission(scenario)
wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
summary = result.summary()
print(json.dumps(dict(wall=wall, cpu=cpu, simulated=float(result.time[-1]),
                      summary=summary)))
"""

_LOOP = """
import json, time, numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LinearSystem
from uam_drake.plant.attitude_loop import AttitudeLoop
from uam_drake.plant.attitude_loop_math import mixer_matrix
from uam_drake.plant.config import AttitudeLoopConfig, RotorConfig
P_BR = [(0.21, 0, 0.05), (0, 0.21, 0.05), (-0.21, 0, 0.05), (0, -0.21, 0.05)]
MIXER = mixer_matrix(np.array(P_BR), np.array([1.0, -1.0, 1.0, -1.0]), 0.016)
STEPS = 3000

def harness():
    # A C++ discrete system of the same period and input: what the loop
    # costs beyond is the loop's.
    builder = DiagramBuilder()
    hold = builder.AddSystem(LinearSystem(
        A=np.zeros((9, 9)), B=np.zeros((9, 25)), C=np.eye(9),
        D=np.zeros((9, 25)), time_period=0.002))
    builder.ExportInput(hold.get_input_port(), "uam_state")
    diagram = builder.Build()
    return diagram, diagram.GetInputPort("uam_state"), None

def loop(rotors):
    system = AttitudeLoop(AttitudeLoopConfig(), mass=1.24,
                          inertia=np.diag([0.01, 0.01, 0.02]), mixer=MIXER,
                          num_arm_joints=6, rotors=rotors)
    return (system, system.get_uam_state_input_port(),
            system.get_base_velocity_command_input_port())

def per_step(case):
    system, state, command = case
    context = system.CreateDefaultContext()
    if command is not None:
        command.FixValue(context, [0.1, 0.0, 0.0, 0.0])
    simulator = Simulator(system, context)
    simulator.Initialize()
    x = np.zeros(25)
    x[0], x[6] = 1.0, 1.0
    rng = np.random.default_rng(0)
    start = time.process_time()
    for k in range(STEPS):
        x[13:19] = rng.normal(size=6) * 0.1     # a new state every step
        state.FixValue(context, x)
        simulator.AdvanceTo((k + 1) * 0.002)
    return (time.process_time() - start) / STEPS * 1e6

cases = dict(harness=harness(), ideal=loop(None),
             motor_lag=loop(RotorConfig(dynamics=True)))
best = {name: min(per_step(case) for _ in range(3))
        for name, case in cases.items()}
print(json.dumps(dict(
    harness_us=best["harness"],
    ideal_us=best["ideal"] - best["harness"],
    motor_lag_us=best["motor_lag"] - best["harness"])))
"""


def _scenario(servo_period=None):
    from uam_drake.scenario import LoadScenario, WithFeatureSource
    scenario = WithFeatureSource(LoadScenario(None), "ground_truth")
    if servo_period is not None:
        scenario.station.arm_servo.period = servo_period
    return scenario


def StepTimes(scenario, duration=None) -> dict:
    """The default mission's simulator step times per simulated second, by
    what stops the simulator there: the plant's grid (k·time_step), an
    arm-servo update off the grid, another off-grid update (the
    controller half's offsets), and instants split by rounding."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import EventStatus

    from uam_drake.assembly.mission_diagram import MakeMissionDiagram
    built = MakeMissionDiagram(scenario)
    simulator = Simulator(built.diagram)
    times = []

    def monitor(context):
        times.append(context.get_time())
        return EventStatus.Succeeded()
    simulator.set_monitor(monitor)
    simulator.Initialize()
    end = duration or 40.5
    simulator.AdvanceTo(end)
    t = np.array(times)
    h = scenario.station.time_step
    servo = scenario.station.arm_servo.period
    split = np.concatenate(([False], np.diff(t) < SPLIT))
    on_grid = np.abs(t / h - np.round(t / h)) < 1e-6
    on_servo = np.abs(t / servo - np.round(t / servo)) < 1e-6
    counts = dict(
        plant_grid=int(np.sum(on_grid & ~split)),
        servo_off_grid=int(np.sum(~on_grid & on_servo & ~split)),
        other_off_grid=int(np.sum(~on_grid & ~on_servo & ~split)),
        rounding_splits=int(np.sum(split)))
    return dict(simulated_seconds=end, steps=len(t),
                steps_per_second=len(t) / end,
                per_second={k: v / end for k, v in counts.items()},
                discrete_updates=simulator.get_num_discrete_updates(),
                unrestricted_updates=simulator.get_num_unrestricted_updates(),
                publishes=simulator.get_num_publishes())


def ExtraStepCost(rounds: int, start=2.0, end=5.0) -> dict:
    """CPU time of one more simulator step [µs]: the mission diagram from
    ``start`` to ``end`` with and without a C++ no-op event half a plant
    step off the grid (one more step each plant step), alternately,
    fastest of ``rounds``."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, ZeroOrderHold

    from uam_drake.assembly.mission_diagram import MakeMissionDiagram
    scenario = _scenario()
    h = scenario.station.time_step

    def run(extra):
        builder = DiagramBuilder()
        builder.AddSystem(MakeMissionDiagram(scenario).diagram)
        if extra:
            source = builder.AddSystem(ConstantVectorSource(np.zeros(1)))
            hold = builder.AddSystem(ZeroOrderHold(h, 1, 0.5 * h))
            builder.Connect(source.get_output_port(), hold.get_input_port())
        simulator = Simulator(builder.Build())
        simulator.Initialize()
        simulator.AdvanceTo(start)
        steps = simulator.get_num_steps_taken()
        cpu = time.process_time()
        simulator.AdvanceTo(end)
        return (time.process_time() - cpu,
                simulator.get_num_steps_taken() - steps)

    cpu = {False: [], True: []}
    steps = {}
    for _ in range(rounds):
        for extra in (False, True):
            seconds, n = run(extra)
            cpu[extra].append(seconds)
            steps[extra] = n
    extra_steps = steps[True] - steps[False]
    return dict(
        window_seconds=[start, end], steps=steps[False],
        steps_with_extra=steps[True], cpu_seconds=min(cpu[False]),
        cpu_seconds_with_extra=min(cpu[True]),
        us_per_extra_step=(min(cpu[True]) - min(cpu[False]))
        / extra_steps * 1e6,
        us_per_step_of_the_mission=min(cpu[False]) / steps[False] * 1e6)


def ServoOnGrid(rounds: int, duration: float = None) -> dict:
    """The arm servo at 4 ms (every update on the 2 ms plant grid) against
    its default 5 ms: step times, the ground-truth mission's CPU real-time
    factor (fastest of ``rounds``, alternately) and the summary keys whose
    values differ (a different servo period is a different servo, so they
    may)."""
    from uam_drake.mission.diagram import RunMission
    out, summaries = {}, {}
    cpu = {"default": [], "servo_4ms": []}
    periods = {"default": None, "servo_4ms": 0.004}
    for _ in range(rounds):
        for name, period in periods.items():
            scenario = _scenario(period)
            start = time.process_time()
            result = RunMission(scenario, duration=duration)
            cpu[name].append(time.process_time() - start)
            summaries[name] = result.summary()
            out.setdefault(name, {})["simulated_seconds"] = float(
                result.time[-1])
    for name in periods:
        out[name]["cpu_real_time_factor"] = \
            out[name]["simulated_seconds"] / min(cpu[name])
        out[name]["steps"] = StepTimes(_scenario(periods[name]), duration)
    out["real_time_factor_ratio"] = (out["servo_4ms"]["cpu_real_time_factor"]
                                     / out["default"]["cpu_real_time_factor"])
    a, b = summaries["default"], summaries["servo_4ms"]
    out["summary_keys_changed"] = sorted(
        k for k in a if json.dumps(a[k]) != json.dumps(b.get(k)))
    out["success"] = [bool(a["success"]), bool(b["success"])]
    return out


def _run(tree: Path, code: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    done = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree,
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def Compare(this: Path, other: Path, rounds: int) -> dict:
    """The attitude loop's CPU cost per update and the default
    ground-truth mission's real-time factor, in ``this`` checkout and in
    ``other``, alternately in fresh processes (fastest of ``rounds``)."""
    trees = dict(this=this, other=other)
    loops = {k: [] for k in trees}
    missions = {k: [] for k in trees}
    for _ in range(rounds):
        for name, tree in trees.items():
            loops[name].append(_run(tree, _LOOP))
            missions[name].append(_run(tree, _MISSION))
    out = {}
    for name, tree in trees.items():
        best = missions[name][int(np.argmin([m["cpu"] for m in
                                             missions[name]]))]
        out[name] = dict(
            tree=str(tree), commit=_commit(tree),
            attitude_loop_us=min(r["ideal_us"] for r in loops[name]),
            attitude_loop_motor_lag_us=min(r["motor_lag_us"]
                                           for r in loops[name]),
            mission_cpu_seconds=best["cpu"],
            mission_wall_seconds=min(m["wall"] for m in missions[name]),
            simulated_seconds=best["simulated"],
            cpu_real_time_factor=best["simulated"] / best["cpu"])
        out[name]["summary"] = best["summary"]
    a, b = out["this"]["summary"], out["other"]["summary"]
    out["summary_differences"] = {
        k: [a[k], b.get(k)] for k in a if json.dumps(a[k]) !=
        json.dumps(b.get(k))}
    for name in trees:
        del out[name]["summary"]
    out["real_time_factor_ratio_other_over_this"] = (
        out["other"]["cpu_real_time_factor"]
        / out["this"]["cpu_real_time_factor"])
    out["attitude_loop_cost_ratio_other_over_this"] = (
        out["other"]["attitude_loop_us"] / out["this"]["attitude_loop_us"])
    return out


def _commit(tree: Path) -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"],
                              cwd=tree, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/plant_rate.json")
    parser.add_argument("--compare", default=None,
                        help="another checkout of the package to time "
                        "against this one")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds per mission (a toy run for "
                             "analysis/reproduce.py --smoke; default: the "
                             "whole mission)")
    args = parser.parse_args()
    this = Path(__file__).resolve().parents[1]
    results = dict(machine=MachineInfo(), commit=_commit(this))
    results["step_times"] = StepTimes(_scenario(), args.duration)
    print(f"steps per simulated second: "
          f"{results['step_times']['steps_per_second']:.1f} "
          f"{results['step_times']['per_second']}")
    results["extra_step"] = ExtraStepCost(args.rounds)
    print(f"one more step: {results['extra_step']['us_per_extra_step']:.2f}"
          f" µs CPU (a mission step: "
          f"{results['extra_step']['us_per_step_of_the_mission']:.1f} µs)")
    results["servo_on_grid"] = ServoOnGrid(args.rounds, args.duration)
    print(f"servo on the grid: real-time factor ×"
          f"{results['servo_on_grid']['real_time_factor_ratio']:.3f}")
    if args.compare:
        results["compare"] = Compare(this, Path(args.compare).resolve(),
                                     args.rounds)
        c = results["compare"]
        print(f"other/this: attitude loop cost ×"
              f"{c['attitude_loop_cost_ratio_other_over_this']:.2f}, "
              f"mission real-time factor ×"
              f"{c['real_time_factor_ratio_other_over_this']:.3f}")
    WriteMeasured(results, args.out)


if __name__ == "__main__":
    main()
