"""The numbers README.md and docs/*.md quote from the results, generated
from the results files.

A quoted figure sits between markers::

    <!-- results:NAME -->9.7–9.9 s<!-- /results -->

(invisible in rendered Markdown); ``QUOTES[NAME]`` makes the text between
them from the files under ``analysis/results/``. ``python analysis/quote.py``
(or ``python analysis/reproduce.py --text``) rewrites every block;
``--check`` only lists the blocks whose text differs from their files and
exits 1 if any does. tests/test_quoted_numbers.py runs the check, so a
result changed without its text, or a text changed without its result,
fails.

Each quote is a function of ``read``, a reader of a results file (path
relative to ``analysis/results/`` → parsed JSON), so a test can hand it
changed results.
"""

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "analysis" / "results"
DOCS = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
BLOCK = re.compile(r"<!-- results:([A-Za-z0-9_.\-]+) -->(.*?)<!-- /results -->",
                   re.S)


def ReadResult(relative: str):
    """The parsed JSON file ``analysis/results/<relative>``."""
    return json.loads((RESULTS / relative).read_text())


def _pm(stat, scale=1.0, digits=1):
    """'mean ± std' of a summary statistic."""
    return (f"{stat['mean'] * scale:.{digits}f} ± "
            f"{stat['std'] * scale:.{digits}f}")


def _sweep(read, folder):
    return read(f"{folder}/summary.json")["default"]


def _successes(s):
    return round(s["success_rate"] * s["runs"])


def _stability_timing(read):
    d = read("stability/stability.json")
    t = d["timing"]
    return (f"About {t['total_s']:.0f} s on 2 cores (the rendered mission "
            f"{t['mission_s']:.1f} s, the linearization "
            f"{t['linearization_s']:.1f} s, of which the SDP "
            f"{d['linearization']['seconds']['sdp_s']:.1f} s; `timing` in "
            "stability.json)")


def _paper_uam_times(read):
    d = read("paper_uam/results.json")
    times = [d[k]["time_mean"] for k in
             ("S", "S+G", "S+G+L", "weighted_sum", "hierarchical")]
    return f"{min(times):.1f}–{max(times):.1f} s"


def _paper_uam_all_converged(read):
    d = read("paper_uam/results.json")
    rates = [d[k]["success_rate"] for k in
             ("S", "S+G", "S+G+L", "weighted_sum", "hierarchical")]
    return "in all runs" if min(rates) == 1.0 else \
        f"in {min(rates):.0%}–{max(rates):.0%} of the runs"


def _paper_uam_fig7(read):
    """Fig. 7: the arm's gravity torque on the base without and with the
    CoG task (paper_uam_experiments.py, means over 8–9 s of servo)."""
    d = read("paper_uam/results.json")["fig7"]
    return f"{d['torque_S']:.3f} → {d['torque_SG']:.3f} N m"


def _paper_uam_fig8(read):
    """Fig. 8: σ_L without and with the joint-limit task."""
    d = read("paper_uam/results.json")["fig8"]
    return f"{d['sigma_l_SG']:.3f} → {d['sigma_l_SGL']:.3f}"


def _fig3_run(read, case, reading):
    return next(r for r in read("fig3/results.json")["runs"]
                if r["case"] == case and r["reading"] == reading)


def _fig3_outcome(run, prefix):
    s = run["summary"]
    return (f"{prefix} in {s['time_to_target']:.1f} s"
            if s["supervisor_success"] else "aborts")


def _fig3_paper(read):
    """Fig. 3's paper case, default reading (analysis/fig3_safety.py)."""
    r = _fig3_run(read, "paper", "direction")
    base = read("fig3/results.json")["baseline"]
    return (f"{100 * r['blocked_share_first'][1]:.0f} % body y when the "
            "task is first fully active "
            f"({100 * r['blocked_share_mean'][1]:.0f} % on average while "
            "fully active), B is pushed out, the task releases after "
            f"{r['active_seconds']:.2f} s of the servo (the paper's servo is "
            "held up for about 10 s) and the servo "
            + _fig3_outcome(r, "completes")
            + f" against {base['time_to_target']:.1f} s without the "
            "obstacle")


def _fig3_per_axis(read):
    return _fig3_outcome(_fig3_run(read, "paper", "per_axis"), "completes")


def _fig3_head_on(read):
    r = _fig3_run(read, "head_on", "direction")
    return (_fig3_outcome(r, "converges") + " with the default reading, B "
            f"never closer than {r['min_distance_present']:.2f} m")


def _paper_uam_fig3(read):
    """paper_uam_experiments.py's head-on Fig. 3 run."""
    d = read("paper_uam/results.json")["fig3"]
    outcome = (f"converges in {d['time_to_target']:.1f} s"
               if d["success"] else "fails")
    return (f"{outcome} ({d['time_to_target_without']:.1f} s without the "
            f"pole), B never closer than {d['min_distance']:.2f} m to it")


def _approach(read):
    s = _sweep(read, "sweep_obstacle_approach")
    return (f"{_successes(s)} of {s['runs']} runs succeed, time to target "
            f"{_pm(s['time_to_target'])} s, final error "
            f"{_pm(s['final_position_error'], 1000)} mm / "
            f"{_pm(s['final_orientation_error'], 1000)} mrad, B never "
            f"closer than {s['min_obstacle_distance']['min']:.2f} m to the "
            "pole in any phase")


def _servo(read):
    s = _sweep(read, "sweep_obstacle_servo")
    return (f"{_successes(s)} of {s['runs']} runs succeed "
            f"({s['skipped']} more seeds skipped), time to target "
            f"{_pm(s['time_to_target'])} s, final error "
            f"{_pm(s['final_position_error'], 1000)} mm / "
            f"{_pm(s['final_orientation_error'], 1000)} mrad, closest "
            f"{s['min_obstacle_distance']['min']:.3f} m")


def _no_obstacle_time(read):
    return _pm(_sweep(read, "sweep_no_obstacle/after")["time_to_target"])


def _hold(read):
    c = _sweep(read, "precision_hold/sweep_default")
    a = _sweep(read, "precision_hold/sweep_adaptive_gain")
    collided = a["runs_with_collisions"]
    tail = (", every run successful" if a["success_rate"] == 1.0 else
            f", {_successes(a)} of {a['runs']} runs successful")
    if collided:
        tail += (f" (and {collided} of {a['runs']} with a contact: the "
                 "sweep ran before the safe landing, see "
                 "docs/precision_hold.md §4)")
    return (f"leaves the camera {_pm(c['final_position_error'], 1000, 0)} mm "
            f"from the goal (ground truth, {c['runs']} random missions); in "
            "the 5 s precision hold that follows settling the camera is held "
            f"at {_pm(c['hold_rms_position_error'], 1000)} mm RMS and "
            f"{c['hold_rms_orientation_error']['mean'] * 1000:.2f} mrad RMS "
            "with the paper-style constant gain, and at "
            f"{_pm(a['hold_rms_position_error'], 1000)} mm with the "
            "ViSP-style adaptive gain of `adaptive_gain.yaml`, which also "
            f"reaches the target in {_pm(a['time_to_target'])} s instead of "
            f"{_pm(c['time_to_target'])} s{tail}")


def _hold_table_of(read, relative):
    """precision_hold.py's table of the hold results in ``relative``."""
    import sys
    sys.path.insert(0, str(ROOT / "analysis"))
    from precision_hold import Table
    return "\n" + "\n".join(Table(read(relative))) + "\n"


def _hold_table(read):
    """precision_hold.py's table of the default rendered mission's hold."""
    return _hold_table_of(read, "precision_hold/results.json")


def _hold_default(read):
    """The default rendered mission's hold, constant and adaptive gain."""
    rows = read("precision_hold/results.json")
    c, a = rows["rendered, constant gain"], rows["rendered, adaptive gain"]
    return (f"holds at {1000 * c['hold_rms_position_error']:.1f} mm / "
            f"{1000 * c['hold_rms_orientation_error']:.2f} mrad RMS "
            f"(adaptive: {1000 * a['hold_rms_position_error']:.1f} mm / "
            f"{1000 * a['hold_rms_orientation_error']:.2f} mrad)")


def _hold_landing(read):
    """The default rendered mission's time to target, settling and
    landing (precision_hold.py)."""
    c = read("precision_hold/results.json")["rendered, constant gain"]
    return (f"({c['time_to_target']:.2f} s) with the same final errors "
            f"({1000 * c['final_position_error']:.1f} mm, "
            f"{1000 * c['final_orientation_error']:.1f} mrad), "
            f"but it lands at {c['mission_time']:.1f} s "
            f"({c['hold_settle_time']:.2f} s settling and the "
            f"{c['hold_duration']:.0f} s hold")


def _realistic_sweep(read):
    s = _sweep(read, "sweep_realistic")
    return (f"succeeds in {_successes(s)} of {s['runs']} runs")


def _realistic_sweep_numbers(read):
    s = _sweep(read, "sweep_realistic")
    return (f"time to target {_pm(s['time_to_target'])} s, precision hold "
            f"at {_pm(s['hold_rms_position_error'], 1000)} mm and "
            f"{_pm(s['hold_rms_orientation_error'], 1000)} mrad RMS")


def _fine_step(read):
    """The 1 ms / 1 kHz station against the default 2 ms / 500 Hz."""
    f = read("station_characterization.json")["fine_step"]
    rel = f["relative_difference"]
    attitude = ("hover_attitude_max_rad", "arm_still_attitude_max_rad")
    steps = max(v for k, v in rel.items() if k not in attitude)
    still = max(rel[k] for k in attitude)
    return (f"a 1 ms step with a 1 kHz attitude loop changes the step and "
            f"disturbance responses by at most {100 * steps:.1f} % and the "
            f"sub-milliradian hover attitude excursions by up to "
            f"{100 * still:.0f} %")


def _lens_step(read):
    """One estimator step, estimate against centre (lens_study.py
    --estimator-step)."""
    d = read("lens/estimator_step.json")["lens"]
    return (f"{d['ratio_estimate_to_centre']:.2f}× the `centre` step "
            f"({d['estimator_step_estimate']['median_us']:.0f} against "
            f"{d['estimator_step_centre']['median_us']:.0f} µs")


def _lens_sweep(read):
    """`sweep --lens random` against the real-lens targets."""
    d = read("lens/sweep_random/targets.json")
    w = d["within"]
    return (f"{d['runs']} ground-truth seeds: success "
            f"{100 * d['success_rate']:.1f} %, {d['collisions']} "
            f"collisions; at the end of the hold the principal point within "
            f"2 px in {100 * w['principal_point']:.1f} %, k1 within 0.02 in "
            f"{100 * w['k1']:.1f} %, α within 0.5 % in "
            f"{100 * w['alpha']:.1f} %, all three in "
            f"{100 * d['within_all']:.1f} % (worst "
            f"{d['worst']['principal_point_px']:.2f} px, "
            f"{d['worst']['k1']:.3f}, "
            f"{100 * d['worst']['alpha_fraction']:.2f} %)")


def _lens_cameras(read):
    """The shipped real cameras with `estimate` (lens_study.py
    --cameras)."""
    rows = [r for r in read("lens/cameras.json")["rows"]
            if r["mode"] == "estimate"]
    parts = []
    for r in rows:
        missed = [k for k, ok in r["targets_met"].items() if not ok]
        verdict = ("every target met" if r["all_targets_met"] else
                   "misses " + ", ".join(missed))
        parts.append(
            f"{r['camera'].removesuffix('.yaml')}: "
            f"{'success' if r['success'] else 'failure'}, hold "
            f"{1000 * r['hold_rms_position_error']:.1f} mm / "
            f"{1000 * r['hold_rms_orientation_error']:.2f} mrad, α "
            f"{100 * r['alpha_error_fraction']:+.2f} %, (u0, v0) "
            f"{r['principal_point_error_px']:.2f} px, k1 "
            f"{r['k1_error']:+.3f}, {verdict}")
    return "; ".join(parts)


def _lens_render_accuracy(read):
    """The detector's median corner error on the shipped cameras' renders
    (lens_study.py --render-accuracy), the range over the cameras."""
    rows = read("lens/render_accuracy.json")["rows"]

    def span(kind):
        values = [r["median_error_px"] for r in rows
                  if r["image"].startswith(kind)]
        return f"{min(values):.2f}–{max(values):.2f} px"
    return (f"{span('lens, warped')} with the lens warped at the image's "
            f"resolution, {span('pinhole')} for the pinhole and "
            f"{span('lens, 2x')} rendered twice as fine")


def _lens_tum_ground_truth(read):
    """The TUM Kinect's k1 with `estimate` on ground-truth corners."""
    row = next(r for r in read("lens/cameras_ground_truth.json")["rows"]
               if r["mode"] == "estimate"
               and r["camera"].startswith("tum_freiburg1_kinect"))
    return (f"k1 {row['k1_error']:+.3f} off and the principal point "
            f"{row['principal_point_error_px']:.2f} px")


def _lens_grid(read):
    """The lens grid summarized per source and mode (lens_study.py)."""
    rows = read("lens/results.json")["rows"]
    lines = ["", "| features | mode | success | hold RMS, worst [mm / mrad] "
             "| principal point error, worst [px] | k1 error, worst | "
             "α error, worst |", "|---|---|---|---|---|---|---|"]
    given = {"centre": "assumed", "known": "given"}
    for source in ("ground_truth", "rendered"):
        for mode in ("centre", "estimate", "known"):
            mine = [r for r in rows
                    if r["source"] == source and r["mode"] == mode]
            if not mine:
                continue
            worst = lambda k: max(abs(r[k]) for r in mine)  # noqa: E731
            pp, k1 = worst("principal_point_error_px"), worst("k1_error")
            if mode in given:
                pp_text = f"{pp:.0f} ({given[mode]})"
                k1_text = f"{k1:.1f} ({given[mode]})" if mode == "centre" \
                    else f"{k1:.0f} ({given[mode]})"
            else:
                pp_text, k1_text = f"{pp:.2f}", f"{k1:.3f}"
            lines.append(
                f"| {source.replace('_', ' ')} | `{mode}` | "
                f"{sum(r['success'] for r in mine)} of {len(mine)} | "
                f"{1000 * worst('hold_rms_position_error'):.1f} / "
                f"{1000 * worst('hold_rms_orientation_error'):.2f} | "
                f"{pp_text} | {k1_text} | "
                f"{100 * worst('alpha_error_fraction'):.2f} % |")
    return "\n".join(lines) + "\n"


def _lens_ideal(read):
    """The ideal lens on rendered pixels: estimate against centre."""
    rows = read("lens/results.json")["rows"]
    pick = {r["mode"]: r for r in rows if r["source"] == "rendered"
            and r["offset_px"] == 0 and r["k1"] == 0}
    e, c = pick["estimate"], pick["centre"]
    return (f"the hold is {1000 * e['hold_rms_position_error']:.1f} mm / "
            f"{1000 * e['hold_rms_orientation_error']:.2f} mrad against "
            f"`centre`'s {1000 * c['hold_rms_position_error']:.1f} mm / "
            f"{1000 * c['hold_rms_orientation_error']:.2f} mrad, and the "
            f"time to target {e['time_to_target']:.2f} s against "
            f"{c['time_to_target']:.2f} s "
            f"({100 * (e['time_to_target'] / c['time_to_target'] - 1):+.1f} %)")


def _span(values, digits=1, unit=""):
    """'a–b' over ``values`` at ``digits`` decimals, one figure when both
    ends read the same."""
    low, high = (f"{v:.{digits}f}" for v in (min(values), max(values)))
    return (low if low == high else f"{low}–{high}") + unit


def _now_before(read, name):
    """A benchmark JSON of the last run and of the code before issue 17."""
    return read(name), read(f"throughput/before/{name}")


def _seconds(read, name, features):
    return read(name)[features]["simulated_seconds"]


def _before_factor(read, name, features):
    return (read(f"throughput/before/{name}")[features]
            ["real_time_factor"])


def _speed_default_seconds(read):
    seconds = _seconds(read, "benchmark_mission.json", "ground_truth")
    return f"{seconds:.1f} s simulated"


def _speed_before_default(read):
    factor = _before_factor(read, "benchmark_mission.json", "ground_truth")
    return f"{factor:.1f}×"


def _speed_rendered_seconds(read):
    return f"{_seconds(read, 'benchmark_mission.json', 'rendered'):.1f} s"


def _speed_before_rendered(read):
    factor = _before_factor(read, "benchmark_mission.json", "rendered")
    return f"{factor:.1f}×"


def _speed_realistic_seconds(read):
    seconds = _seconds(read, "benchmark_mission_realistic.json",
                       "ground_truth")
    return f"{seconds:.1f} s"


def _speed_before_realistic(read):
    return " / ".join(
        f"{_before_factor(read, 'benchmark_mission_realistic.json', f):.1f}×"
        for f in ("ground_truth", "rendered"))


def _speed_sweep(read):
    now, before = _now_before(read, "benchmark_mission.json")
    return (f"(about {now['sweep']['real_time_factor']:.0f}× real time) | "
            f"{before['sweep']['missions_per_minute']:.0f}")


def _speed_detector(read):
    def cell(d):
        return (f"{d['640x480']['edges']['median_ms']:.2f} ms "
                f"({d['1280x960']['edges']['median_ms']:.2f} ms)")
    return " | ".join(map(cell, _now_before(read, "benchmark_detector.json")))


def _speed_estimator(read):
    def cell(d):
        s = d["results"]["20"]
        return (f"{s['estimator_step_raw']['median_us']:.0f} µs / "
                f"{s['estimator_step_refined_filtered']['median_us']:.0f} µs")
    return " | ".join(map(cell, _now_before(read, "benchmark_vision.json")))


def _speed_controller(read):
    def cell(d):
        c = d["cases"]
        return " / ".join(
            f"{c[f'hierarchical_ISGL_safety_{k}']['median_us']:.0f} µs"
            for k in ("inactive", "engaged"))
    return " | ".join(map(cell,
                          _now_before(read, "benchmark_controller.json")))


def _speed_pipeline(read):
    return " | ".join(f"{d['pixels_to_command_median_us'] / 1000:.1f} ms"
                      for d in _now_before(read, "benchmark_pipeline.json"))


def _speed_station(read):
    return " | ".join(f"{d['without_rendering']['real_time_factor']:.0f}× / "
                      f"{d['with_rendering']['real_time_factor']:.1f}×"
                      for d in _now_before(read, "benchmark_station.json"))


def _profile_plant_step(read):
    """The airborne MultibodyPlant step alone (profile_mission.py)."""
    step = read("profile/profile.json")["plant_step"]["airborne"]
    return f"{step['us_per_step']:.0f} µs"


def _slow_day(read):
    """2026-12-22's runs of unchanged code (throughput/2026-12-22/)."""
    day = "throughput/2026-12-22"
    raw = [read(f"{day}/{run}/benchmark_vision.json")["results"]["20"]
           ["estimator_step_raw"]["median_us"]
           for run in ("base_686ecff_1", "base_686ecff_2")]
    now = read("benchmark_vision.json")["results"]["20"]
    realistic = [r["realistic"] for r in
                 read(f"{day}/missions_interleaved.json")["/work/base"]]
    return (f"the estimator step in {_span(raw, 0)} µs instead of "
            f"{now['estimator_step_raw']['median_us']:.0f}, the realistic "
            f"ground-truth mission at {_span(realistic)}×")


def _slow_day_detector(read):
    d = read("throughput/2026-12-22/new_1/benchmark_detector.json")
    return f"{d['640x480']['edges']['median_ms']:.2f} ms"


def _slow_day_rendered_realistic(read):
    d = read("throughput/2026-12-22/new_1/benchmark_mission_realistic.json")
    return f"{d['rendered']['real_time_factor']:.2f}×"


def _machine_reference_spread(read):
    """The Python loop of the machine reference over with_reference/."""
    times = []
    for name in ("controller", "detector", "mission", "mission_realistic",
                 "pipeline", "station", "vision"):
        m = read(f"throughput/2026-12-22/with_reference/benchmark_{name}"
                 ".json")["machine"]
        times += [m[k]["python_floats"]
                  for k in ("reference_us", "reference_us_after")]
    return _span(times, 0, " µs")


def _render_ceiling(profile):
    """1 / (camera rate × colour render time)."""
    return 1 / (20.0 * profile["render"]["ms_per_frame"] / 1000)


def _floors(read):
    """The floors of profile_mission.py on 2026-12-22 against 2026-12-15."""
    f = read("throughput/2026-12-22/floors/profile.json")
    p = read("profile/profile.json")
    gt = p["missions"][0]
    remainder = gt["profile"]["Drake C++ (plant, contact, geometry, "
                              "rendering, loggers)"]["seconds"]
    return (f"one 640×480 colour render took {f['render']['color_ms']:.0f} "
            f"ms ({p['render']['ms_per_frame']:.1f} ms on 2026-12-15). So 20 "
            "frames a simulated second cap a rendered mission at "
            f"{f['floors']['rendered_ceiling']:.1f}×, against the 3× aimed "
            "at. The C++ remainder of a ground-truth mission capped it at "
            f"{f['floors']['ground_truth_cpp_remainder_ceiling']:.1f}× "
            f"({gt['simulated_seconds'] / remainder:.1f}× on 2026-12-15)")


def _half_plant_factor(read):
    """Twice the plant's time per step, against the plant's."""
    step = read("profile/profile.json")["plant_step"]["airborne"][
        "us_per_step"]
    return f"about {2 * step:.0f} µs against the plant's {step:.0f} µs"


def _symbolic_loop(read):
    d = read("throughput/plant_rate/plant_rate.json")["compare"]
    return f"{d['attitude_loop_cost_ratio_other_over_this']:.1f} times slower"


def _rendered_against_ceiling(read):
    p = read("profile/profile.json")
    return (f"a real-time factor of {p['missions'][1]['real_time_factor']:.1f}"
            f" against a {_render_ceiling(p):.1f} ceiling")


def _renderer_load(read):
    """The 1-minute load average before and after the benchmark."""
    m = read("renderer/benchmark_renderer.json")["machine"]
    return _span([m["load_average"][0], m["load_average_after"][0]], 0)


def _renderer_frame_row(read, key):
    """A frame-time row of benchmark_renderer.py: vtk | gl | gl / vtk."""
    d = read("renderer/benchmark_renderer.json")[key]
    vtk, gl = d["vtk"]["median"], d["gl"]["median"]
    return f"{vtk:.1f} ms | {gl:.1f} ms | {gl / vtk:.2f}"


def _renderer_rig_frames(read):
    return _renderer_frame_row(read, "frame_ms")


def _renderer_station_frames(read):
    return _renderer_frame_row(read, "station_frame_ms")


def _renderer_accuracy(read):
    a = read("renderer/benchmark_renderer.json")["accuracy"]
    v, g, b = a["vtk"], a["gl"], a["between_engines"]
    return (f"on those {v['frames']} views the corners' error against the "
            "true projection has a median of "
            f"{v['corner_error_median_px']:.3f} px on vtk's frames and "
            f"{g['corner_error_median_px']:.3f} px on gl's (90th percentile "
            f"{v['corner_error_p90_px']:.2f} / "
            f"{g['corner_error_p90_px']:.2f} px), the same corner found on "
            f"both lies a median {b['corner_gap_median_px']:.2f} px apart, "
            f"and {b['detected_by_one_only']} of about "
            f"{round(b['corners'], -1)} corners were found on one engine's "
            "frame only")


def _renderer_mission(read):
    m = read("renderer/benchmark_renderer.json")["mission"]
    first = {e: m[e]["runs"][0]["summary"] for e in ("vtk", "gl")}
    failed = [e for e in m if not all(r["summary"]["success"]
                                      for r in m[e]["runs"])]
    verdict = ("succeeds with both" if not failed else
               "fails with " + " and ".join(failed))
    return (f"{verdict} and reaches the target at "
            f"{first['vtk']['time_to_target']:.3f} s (vtk) and "
            f"{first['gl']['time_to_target']:.3f} s (gl), its "
            f"final_position_error "
            f"{1000 * first['vtk']['final_position_error']:.1f} mm and "
            f"{1000 * first['gl']['final_position_error']:.1f} mm; its CPU "
            f"time was {m['vtk']['median_cpu_seconds']:.1f} s (vtk) and "
            f"{m['gl']['median_cpu_seconds']:.1f} s (gl), medians of two, "
            "while its wall time on the loaded machine "
            f"({m['vtk']['median_wall_seconds']:.1f} s and "
            f"{m['gl']['median_wall_seconds']:.1f} s)")


def _recording_cost(read):
    """analysis/benchmark_recording.py: run.mcap's cost to a mission."""
    d = read("recording/benchmark.json")
    g, r = d["ground_truth"], d["rendered"]

    def cpu(x, digits):
        off, on = (x[f"cpu_ms_per_period_mcap_{k}"] for k in ("off", "on"))
        return (f"{off:.{digits}f} → {on:.{digits}f} ms",
                f"{100 * (on / off - 1):+.0f} %")
    (g_cpu, g_rel), (r_cpu, r_rel) = cpu(g, 2), cpu(r, 1)
    return (f"with the ground-truth features {g_cpu} of CPU per control "
            f"period ({g_rel}), {g['file_mb_per_minute']:.1f} MB a minute of "
            f"flight; with the rendered camera {r_cpu} of CPU ({r_rel}, "
            "mostly the JPEG encoding, which runs beside the simulation: the "
            "wall time per period grows by "
            f"{100 * r['wall_overhead_fraction']:.0f} %), "
            f"{r['file_mb_per_minute']:.0f} MB a minute")


def _live_view(read):
    """analysis/benchmark_live_view.py: the live server's cost."""
    d = read("recording/live_view.json")
    runs = [d[k] for k in ("mcap", "mcap_server_no_client",
                           "mcap_server_client")]
    got = d["mcap_server_client"]["client_received"]
    counts = [f"{r['messages']:,}".replace(",", " ") for r in got]
    received = (f"{counts[0]} messages in each of its {len(got)} runs"
                if len(set(counts)) == 1 else
                f"{min(counts)} to {max(counts)} messages")
    load = [d["machine"][k][0] for k in ("load_average", "load_average_after")]

    def three(key, digits, unit):
        a, b, c = (f"{r[key]:.{digits}f}" for r in runs)
        return f"{a}, {b} and {c} {unit}"
    w = [f"{r['wall_ms_per_period_p50']:.2f} ms" for r in runs]
    return (f"a 2-core machine at a load of {_span(load, 0)}"
            f"): per control period, the median wall time {w[0]} with "
            f"run.mcap alone, {w[1]} with the server and no client, {w[2]} "
            f"with a client subscribed to all {got[0]['channels']} channels "
            f"(it got {received}); the simulating "
            f"process's CPU {three('cpu_ms_per_period_best', 2, 'ms')}; the "
            f"95th percentile {three('wall_ms_per_period_p95', 1, 'ms')}")


def _default_mission_wall(read):
    """The default rendered mission's length and wall time on the runs
    of 2026-12-15 and on the slower 2026-12-22."""
    now = read("benchmark_mission.json")["rendered"]
    profiled = read("profile/profile.json")["missions"][1]
    slow = [read(f"throughput/2026-12-22/{run}/benchmark_mission.json")
            ["rendered"]["wall_seconds"]
            for run in ("new_1", "with_reference")]
    return (f"{now['simulated_seconds']:.1f} s of mission, "
            f"{_span([now['wall_seconds'], profiled['wall_seconds']], 0)} s "
            "at the real-time factors in "
            "`analysis/results/benchmark_mission.json` and "
            f"`analysis/results/profile/`, {_span(slow, 0)} s on the slower "
            "day of docs/speed.md")


def _hold_mission_time(read):
    """When the default rendered mission lands, precision hold included."""
    c = read("precision_hold/results.json")["rendered, constant gain"]
    return f"{c['mission_time']:.1f} s"


def _fig2_lens(read):
    """The free-camera Monte Carlo with the lens estimated, against the
    same with the distortion held at zero (free_camera_study.py)."""
    mc = read("fig2/results.json")["monte_carlo"]
    noise = mc["success_by_pixel_noise"]
    full, held = noise["uibvs_refined_filtered"], \
        noise["uibvs_principal_point"]
    keys = sorted(full, key=float)
    top = keys[-1]
    pp = mc["principal_point_by_pixel_noise"]
    f, h = pp["uibvs_refined_filtered"][top], pp["uibvs_principal_point"][top]
    rates = ", ".join(f"{100 * full[k]:.0f} %" for k in keys)
    held_rates = ", ".join(f"{100 * held[k]:.0f} %" for k in keys)
    return (
        "converges in "
        f"{100 * mc['overall']['uibvs_refined_filtered']['success_rate']:.0f}"
        f" % of the Monte Carlo ({rates} at "
        + ", ".join(f"{float(k):g}" for k in keys) + " px of pixel noise); "
        "with the distortion held at zero and only α and the principal "
        "point estimated, in "
        f"{100 * mc['overall']['uibvs_principal_point']['success_rate']:.0f}"
        f" % ({held_rates}). At {float(top):g} px the principal point ends "
        f"{f['error_median']:.1f} px from the truth (median) while the filter "
        f"states {f['std_median']:.1f} px, against {h['error_median']:.1f} px "
        f"(stated {h['std_median']:.1f}) with the distortion held")


def _lens_grid_summary(read):
    """The lens grid in one sentence: centre against estimate, worst
    cases (lens_study.py)."""
    rows = read("lens/results.json")["rows"]

    def pick(source, mode):
        return [r for r in rows if r["source"] == source
                and r["mode"] == mode]
    centre = pick("ground_truth", "centre")
    estimate = pick("ground_truth", "estimate") + pick("rendered",
                                                       "estimate")
    rendered = pick("rendered", "estimate")
    worst = lambda rs, k: max(abs(r[k]) for r in rs)  # noqa: E731
    return (
        f"{sum(r['success'] for r in centre)} of {len(centre)} "
        "ground-truth grid points succeed, up to "
        f"{1000 * worst(centre, 'hold_rms_position_error'):.0f} mm / "
        f"{1000 * worst(centre, 'hold_rms_orientation_error'):.0f} mrad "
        "over the hold); estimating α, the principal point and the "
        "distortion in the loop (`estimate`, the default) succeeds in "
        f"{sum(r['success'] for r in estimate) - len(rendered)} of "
        f"{len(estimate) - len(rendered)} and in "
        f"{sum(r['success'] for r in rendered)} of {len(rendered)} rendered "
        "ones, at most "
        f"{1000 * worst(estimate, 'hold_rms_position_error'):.1f} mm / "
        f"{1000 * worst(estimate, 'hold_rms_orientation_error'):.2f} mrad, "
        "the principal point within "
        f"{worst(estimate, 'principal_point_error_px'):.2f} px and k1 within "
        f"{worst(estimate, 'k1_error'):.3f} at the end of the hold")


def _free_camera_rendered(read):
    """The free camera on rendered pixels (free_camera_rendered.py)."""
    d = read("free_camera_rendered/results.json")
    r = d["rendered (UIBVS, refined + filtered)"]
    zoom = d["rendered, zoom step ×1.25 at 25 s"]
    planar = d["planar marker + virtual features (the paper's mode)"]
    alpha = r["focal_length_final"] / r["focal_length_true_final"] - 1.0
    return (
        f"reaches the goal in {r['time_to_target']:.1f} s and ends "
        f"{1000 * r['final_position_error']:.1f} mm off with α̂ "
        f"{100 * alpha:+.2f} % off at the end "
        f"({100 * r['focal_error_late']:.2f} % over the last 5 s); the "
        f"detector's corners are {r['detection_error_median_px']:.2f} px "
        "(median) from the true projection. It follows an unaccounted "
        f"×1.25 zoom step (α̂ {100 * zoom['focal_error_late']:.2f} % off "
        "over the last 5 s). The paper's planar-marker mode with the same "
        f"20 % error keeps α̂ at the guess and misses the goal by "
        f"{100 * planar['final_position_error']:.0f} cm")


def _hold_realistic_table(read):
    """precision_hold.py's table of the hold in realistic.yaml's wind."""
    return _hold_table_of(read, "precision_hold/realistic/results.json")


def _hold_realistic(read):
    """The hold in realistic.yaml's wind, read from its table's rows."""
    rows = read("precision_hold/realistic/results.json")
    mm = lambda r, k: 1000 * r[k]  # noqa: E731
    adaptive = [rows[f"{f}, adaptive gain"] for f in ("rendered",
                                                      "ground_truth")]
    constant = [rows[f"{f}, constant gain"] for f in ("rendered",
                                                      "ground_truth")]
    loose = [rows[f"{f}, adaptive gain, no settling"]
             for f in ("rendered", "ground_truth")]
    every = [r for r in rows.values() if isinstance(r, dict)
             and "rms_estimate_minus_true" in r]
    return (
        "holds "
        f"{_span([mm(r, 'hold_rms_position_error') for r in adaptive])} mm "
        "RMS (under the 2 cm target of issue 16) and "
        f"{_span([mm(r, 'hold_rms_orientation_error') for r in adaptive], 2)}"
        " mrad, on rendered pixels and ground truth alike; the constant "
        "gain 0.3 holds "
        f"{_span([mm(r, 'hold_rms_position_error') for r in constant])} mm "
        "RMS with a largest error of "
        f"{max(mm(r, 'hold_max_position_error') for r in constant):.1f} mm"
        ", inside the 5 cm box. Settling hardly matters in the gusts ("
        f"{_span([mm(r, 'hold_rms_position_error') for r in loose])} mm "
        "without it)" + (
            "" if not every else
            ". The pixels are not the limit here either (estimate − true "
            f"{_span([mm(r, 'rms_estimate_minus_true') for r in every])} mm RMS)"))


def _realistic_seed0(read):
    """realistic.yaml from seed 0 against calm air and the default loop
    (realistic_flight.py)."""
    d = read("realistic/results.json")
    gt, rd = d["ground_truth"], d["rendered"]
    calm = [gt["calm"]["hold_rms_position_error"],
            rd["calm"]["hold_rms_position_error"]]
    return (
        "holds at "
        f"{1000 * gt['shipped']['hold_rms_position_error']:.1f} mm RMS on "
        "ground truth and "
        f"{1000 * rd['shipped']['hold_rms_position_error']:.1f} mm on "
        f"rendered pixels, against {_span([1000 * c for c in calm])} mm "
        "in calm air")


def _stability_max_re(read):
    """The largest real part of the closed-loop task-error matrix's
    eigenvalues along the servo (corrected Eq. 29)."""
    d = read("stability/stability.json")
    return f"max Re λ {d['max_real_eigenvalue']:.3f}".replace("-", "−")


QUOTES = {
    "stability.timing": _stability_timing,
    "stability.max_re": _stability_max_re,
    "paper_uam.times": _paper_uam_times,
    "paper_uam.converged": _paper_uam_all_converged,
    "paper_uam.fig7": _paper_uam_fig7,
    "paper_uam.fig8": _paper_uam_fig8,
    "paper_uam.fig3": _paper_uam_fig3,
    "fig3.paper": _fig3_paper,
    "fig3.per_axis": _fig3_per_axis,
    "fig3.head_on": _fig3_head_on,
    "sweep_obstacle_approach": _approach,
    "sweep_obstacle_servo": _servo,
    "sweep_no_obstacle.time": _no_obstacle_time,
    "precision_hold.sweeps": _hold,
    "sweep_realistic.success": _realistic_sweep,
    "sweep_realistic.numbers": _realistic_sweep_numbers,
    "station.fine_step": _fine_step,
    "lens.estimator_step": _lens_step,
    "lens.sweep": _lens_sweep,
    "lens.cameras": _lens_cameras,
    "lens.tum_ground_truth": _lens_tum_ground_truth,
    "lens.render_accuracy": _lens_render_accuracy,
    "precision_hold.table": _hold_table,
    "precision_hold.default": _hold_default,
    "precision_hold.landing": _hold_landing,
    "lens.grid": _lens_grid,
    "lens.ideal": _lens_ideal,
    "speed.default_seconds": _speed_default_seconds,
    "speed.before.default": _speed_before_default,
    "speed.rendered_seconds": _speed_rendered_seconds,
    "speed.before.rendered": _speed_before_rendered,
    "speed.realistic_seconds": _speed_realistic_seconds,
    "speed.before.realistic": _speed_before_realistic,
    "speed.sweep": _speed_sweep,
    "speed.detector": _speed_detector,
    "speed.estimator": _speed_estimator,
    "speed.controller": _speed_controller,
    "speed.pipeline": _speed_pipeline,
    "speed.station": _speed_station,
    "profile.plant_step": _profile_plant_step,
    "profile.half_plant_factor": _half_plant_factor,
    "profile.rendered_ceiling": _rendered_against_ceiling,
    "throughput.slow_day": _slow_day,
    "throughput.slow_day_detector": _slow_day_detector,
    "throughput.slow_day_rendered_realistic": _slow_day_rendered_realistic,
    "throughput.machine_reference": _machine_reference_spread,
    "throughput.floors": _floors,
    "throughput.symbolic_loop": _symbolic_loop,
    "renderer.load": _renderer_load,
    "renderer.rig_frames": _renderer_rig_frames,
    "renderer.station_frames": _renderer_station_frames,
    "renderer.accuracy": _renderer_accuracy,
    "renderer.mission": _renderer_mission,
    "recording.cost": _recording_cost,
    "recording.live_view": _live_view,
    "outputs.default_mission": _default_mission_wall,
    "outputs.hold_landing": _hold_mission_time,
    "fig2.lens": _fig2_lens,
    "precision_hold.realistic_table": _hold_realistic_table,
    "precision_hold.realistic": _hold_realistic,
    "realistic.seed0": _realistic_seed0,
    "lens.grid_summary": _lens_grid_summary,
    "free_camera_rendered.summary": _free_camera_rendered,
}


def Render(text: str, read=ReadResult) -> str:
    """``text`` with every block's content regenerated; an unknown NAME
    is a KeyError naming it."""
    def one(match):
        name = match.group(1)
        if name not in QUOTES:
            raise KeyError(f"no quote named {name!r} (analysis/quote.py "
                           "QUOTES)")
        return (f"<!-- results:{name} -->{QUOTES[name](read)}"
                "<!-- /results -->")
    return BLOCK.sub(one, text)


def Differences(read=ReadResult, docs=DOCS) -> list:
    """[(file, NAME, quoted, generated)] for every block that differs."""
    out = []
    for path in docs:
        text = path.read_text()
        for match in BLOCK.finditer(text):
            name, quoted = match.group(1), match.group(2)
            generated = QUOTES[name](read) if name in QUOTES else None
            if quoted != generated:
                out.append((path, name, quoted, generated))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="list the blocks that differ; change nothing")
    args = parser.parse_args(argv)
    if args.check:
        diffs = Differences()
        for path, name, quoted, generated in diffs:
            print(f"{path.relative_to(ROOT)}: {name}: quoted {quoted!r}, "
                  f"the results give {generated!r}")
        return 1 if diffs else 0
    for path in DOCS:
        text = path.read_text()
        new = Render(text)
        if new != text:
            path.write_text(new)
            print(f"rewrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
