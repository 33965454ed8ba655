"""Timing of the vision core and one estimator step.

Times ``solve_upnp``, ``refine_upnp``, ``image_jacobian`` and one
``UibvsEstimator`` discrete update (raw UPnP, and with refinement and
filter), for N = 10, 20, 50 points; median and p95 in µs. Run it with
``uam-drake benchmark`` or ``python analysis/benchmark_vision.py``.
"""

import logging
import time
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from uam_drake.analysis.machine import MachineInfo, Remeasure
from uam_drake.control.estimator import UibvsEstimator
from uam_drake.control.uibvs import uibvs_step
from uam_drake.control.config import ServoConfig
from uam_drake.logfile import JsonText
from uam_drake.vision.image_jacobian import image_jacobian, project
from uam_drake.vision.upnp import prepare_target, refine_upnp, solve_upnp

PP = np.array([319.5, 239.5])

_log = logging.getLogger(__name__)


def _time(function, repeats):
    samples = np.empty(repeats)
    for _ in range(min(50, repeats)):
        function()
    for i in range(repeats):
        start = time.perf_counter_ns()
        function()
        samples[i] = (time.perf_counter_ns() - start) / 1e3
    return dict(median_us=float(np.median(samples)),
                p95_us=float(np.percentile(samples, 95)), repeats=repeats)


def _estimator_step(p_T, uv, refine, focal_filter):
    config = ServoConfig(refine=refine, focal_filter=focal_filter,
                         assumed_focal_length=960.0)
    system = UibvsEstimator(p_T, PP, config, period=0.1)
    context = system.CreateDefaultContext()
    system.get_features_input_port().FixValue(context, uv.reshape(-1))
    system.get_features_valid_input_port().FixValue(context, [1.0])
    values = system.AllocateDiscreteVariables()

    def step():
        system.CalcForcedDiscreteVariableUpdate(context, values)
        context.SetDiscreteState(values)
    return step


def Benchmark(repeats=2000) -> dict:
    machine = MachineInfo()
    rng = np.random.default_rng(0)
    results = {}
    for n in (10, 20, 50):
        p_T = rng.uniform(-0.1, 0.1, (n, 3))
        X_CT = RigidTransform(RollPitchYaw(np.pi - 0.1, 0.1, 0.4),
                              [0.02, 0.01, 0.6])
        uv = project(X_CT.multiply(p_T.T).T, 800.0, PP) + rng.normal(
            0.0, 1.0, (n, 2))
        target = prepare_target(p_T)
        solution = solve_upnp(target, uv, PP)
        X_CdT = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, 0.5])
        c_Cd = X_CdT.multiply(target.control_points_T.T).T
        results[str(n)] = dict(
            solve_upnp=_time(lambda: solve_upnp(target, uv, PP), repeats),
            refine_upnp=_time(lambda: refine_upnp(target, uv, PP, solution),
                              repeats),
            image_jacobian_4=_time(
                lambda: image_jacobian(solution.control_points_C, 800.0),
                repeats),
            image_jacobian_n=_time(
                lambda: image_jacobian(solution.points_C, 800.0), repeats),
            uibvs_math_step=_time(lambda: uibvs_step(
                solve_upnp(target, uv, PP).control_points_C,
                solution.focal_length, PP, c_Cd), repeats),
            estimator_step_raw=_time(
                _estimator_step(p_T, uv, False, False), repeats),
            estimator_step_refined_filtered=_time(
                _estimator_step(p_T, uv, True, True), repeats))
    return dict(machine=Remeasure(machine), units="microseconds",
                results=results)


def WriteBenchmark(results: dict, path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(JsonText(results))
    for n, rows in results["results"].items():
        for name, r in rows.items():
            _log.info("N=%3s %-34s median %8.1f µs  p95 %8.1f µs", n, name,
                      r["median_us"], r["p95_us"])
    _log.info("wrote %s", out)
    return out
