"""What recording run.mcap costs a simulated mission: the wall and CPU time
per control period (one log sample, the camera period) with and without
the recording, and the file's size per minute of flight, for the
ground-truth and the rendered feature source. Each case runs once
untimed (warm-up), then ``--repeats`` times alternating with and
without; the fastest of each is kept (the least disturbed by other load).
Writes JSON beside the machine's speed reference.

    python analysis/benchmark_recording.py [--out analysis/results/recording/benchmark.json]
"""

import argparse
import tempfile
import time
from pathlib import Path

from uam_drake.analysis.machine import MachineInfo, WriteMeasured
from uam_drake.logfile import JsonText
from uam_drake.mission.diagram import RunMission
from uam_drake.mission.recording import MissionRecording
from uam_drake.recording.read import ReadMcap
from uam_drake.scenario import LoadScenario, WithFeatureSource


def _run(scenario, duration, path=None):
    """(wall [s], cpu [s], samples, recording stats) of one mission."""
    recording = None if path is None else MissionRecording(scenario, path)
    start, cpu = time.perf_counter(), time.process_time()
    result = RunMission(scenario, duration=duration, recording=recording)
    stats = recording.Close() if recording is not None else None
    return (time.perf_counter() - start, time.process_time() - cpu,
            len(result.time), float(result.time[-1]), stats)


def _topic_bytes(path) -> dict:
    """{topic: uncompressed message bytes} of a recording."""
    contents = ReadMcap(path)
    out = {}
    for topic, messages in contents.messages.items():
        size = 0
        for _, m in messages:
            size += (len(m.SerializeToString()) if hasattr(
                m, "SerializeToString") else len(JsonText(m)))
        out[topic] = size
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out",
                        default="analysis/results/recording/benchmark.json")
    parser.add_argument("--duration", type=float, default=30.0,
                        help="simulated seconds per mission")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    results = dict(machine=MachineInfo(), duration=args.duration)
    with tempfile.TemporaryDirectory() as tmp:
        for features in ("ground_truth", "rendered"):
            scenario = WithFeatureSource(LoadScenario(None), features)
            path = Path(tmp) / f"{features}.mcap"
            _run(scenario, 3.0, path)                 # warm-up
            runs = dict(off=[], on=[])
            for _ in range(max(args.repeats, 1)):
                runs["off"].append(_run(scenario, args.duration))
                runs["on"].append(_run(scenario, args.duration, path))
            best = {k: min(v, key=lambda r: r[0]) for k, v in runs.items()}
            size = path.stat().st_size
            simulated = best["on"][3]
            entry = dict(simulated_seconds=simulated,
                         samples=best["on"][2],
                         file_bytes=size,
                         file_mb_per_minute=size / 1e6 * 60.0 / simulated,
                         recording_stats=best["on"][4])
            for key, (wall, cpu, samples, _, _) in best.items():
                entry[f"wall_ms_per_period_mcap_{key}"] = 1e3 * wall / samples
                entry[f"cpu_ms_per_period_mcap_{key}"] = 1e3 * cpu / samples
            entry["wall_overhead_fraction"] = (
                entry["wall_ms_per_period_mcap_on"]
                / entry["wall_ms_per_period_mcap_off"] - 1.0)
            topics = _topic_bytes(path)
            entry["uncompressed_mb_per_minute_by_topic"] = {
                t: b / 1e6 * 60.0 / simulated for t, b in sorted(
                    topics.items(), key=lambda kv: -kv[1])}
            results[features] = entry
            print(f"{features:12s} {entry['file_mb_per_minute']:.2f} MB/min, "
                  f"{entry['wall_ms_per_period_mcap_off']:.2f} → "
                  f"{entry['wall_ms_per_period_mcap_on']:.2f} ms per period")
    WriteMeasured(results, args.out)


if __name__ == "__main__":
    main()
