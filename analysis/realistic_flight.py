"""The realistic scenario (uam_drake/scenarios/realistic.yaml) and what each
of its parts costs: the mission as shipped, with the estimator ignoring
the camera latency, without camera latency, in calm air, and with the
default (not wind-tuned) velocity loop and constant gain. Per case:
success, time to target, the precision hold's errors and the mean wind
speed. Writes JSON and a Markdown table.

    python analysis/realistic_flight.py [--features ground_truth rendered]
        [--cases shipped ignore_latency ...] [--jobs 2]
        [--out analysis/results/realistic]
"""

import argparse
import multiprocessing
from pathlib import Path

from uam_drake.analysis.sweep import ApplyPatch
from uam_drake.scenario import LoadScenario, WithFeatureSource
from uam_drake.logfile import JsonText

CASES = {
    "shipped": {},
    "ignore_latency": {"servo": {"latency_compensation": False}},
    "no_camera_latency": {"station": {"camera_latency": 0.0}},
    "calm": {"station": {"wind": {"mean_velocity": [0.0, 0.0, 0.0],
                                  "turbulence": "none"}}},
    "default_loop_and_gain": {
        "servo": {"adaptive_gain": {"enabled": False}},
        "station": {"attitude_loop": {"velocity_kp": [2.5, 2.5, 4.0],
                                      "velocity_ki": [1.0, 1.0, 2.0]}}},
}
KEYS = ("success", "time_to_target", "final_position_error",
        "hold_rms_position_error", "hold_max_position_error",
        "hold_rms_orientation_error", "wind_speed_mean", "mission_time")


def _run(args):
    features, case = args
    from uam_drake.mission.diagram import RunMission
    scenario = ApplyPatch(WithFeatureSource(
        LoadScenario("realistic.yaml"), features), CASES[case])
    summary = RunMission(scenario).summary()
    return features, case, {k: (bool(summary[k]) if k == "success"
                                else float(summary[k])) for k in KEYS}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--features", nargs="*",
                        default=["ground_truth", "rendered"])
    parser.add_argument("--cases", nargs="*", default=list(CASES))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default="out/realistic")
    args = parser.parse_args()
    work = [(f, c) for f in args.features for c in args.cases]
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        rows = pool.map(_run, work)
    results = {}
    for features, case, row in rows:
        results.setdefault(features, {})[case] = row
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(JsonText(results))
    lines = ["| features | case | success | time to target [s] | "
             "hold RMS pos. [mm] | hold max pos. [mm] | hold RMS orient. "
             "[mrad] | mean wind [m/s] |", "|---|---|---|---|---|---|---|---|"]
    for features, cases in results.items():
        for case, r in cases.items():
            lines.append(
                f"| {features} | {case} | {'yes' if r['success'] else 'no'} "
                f"| {r['time_to_target']:.1f} | "
                f"{1000 * r['hold_rms_position_error']:.1f} | "
                f"{1000 * r['hold_max_position_error']:.1f} | "
                f"{1000 * r['hold_rms_orientation_error']:.1f} | "
                f"{r['wind_speed_mean']:.2f} |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out}/results.json, table.md")


if __name__ == "__main__":
    main()
