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


def _hold_table(read):
    """precision_hold.py's table of the default rendered mission's hold."""
    import sys
    sys.path.insert(0, str(ROOT / "analysis"))
    from precision_hold import Table
    return "\n" + "\n".join(Table(read("precision_hold/results.json"))) \
        + "\n"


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


QUOTES = {
    "stability.timing": _stability_timing,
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
