"""Open-loop characterization of the simulated station: hover drift, the
body-velocity step (rise time, overshoot), the yaw-rate step and the base
attitude disturbance from a shoulder motion, with the ideal rotors, with
the rotor model (motor lag, limits, rotor drag) and with the rotor model
and realistic.yaml's wind-tuned velocity loop; and the ideal station with
a 1 ms plant step and a 1 kHz attitude loop against the default 2 ms /
500 Hz (``fine_step``: each response and its relative difference, and the
digits to which all agree). Writes JSON.

    python analysis/station_characterization.py [--out out/station.json]
        [--smoke]

``--smoke`` (analysis/reproduce.py --smoke) characterizes the ideal
station only, on a scenario text whose station is the same.
"""

import argparse
import contextlib
import math
from pathlib import Path

from uam_drake.analysis import station_response
from uam_drake.analysis.station_response import Characterize
from uam_drake.logfile import JsonText

#: The station with a 1 ms MultibodyPlant step and a 1 kHz attitude loop.
FINE = ("station: {start: hovering, render_camera: false, time_step: 0.001, "
        "attitude_loop: {period: 0.001}}")


@contextlib.contextmanager
def _Hover(text):
    """Characterize() reads the ideal station's text from the module's
    HOVER; this swaps it for the duration."""
    saved = station_response.HOVER
    station_response.HOVER = text
    try:
        yield
    finally:
        station_response.HOVER = saved


def Agreement(coarse: dict, fine: dict) -> dict:
    """Per response, |fine − coarse| / max(|fine|, |coarse|) (0 when both
    are 0), the largest of them, and the number of significant digits to
    which every response agrees (⌊−log10(largest)⌋, capped at 15)."""
    relative = {}
    for key, a in coarse.items():
        b = fine[key]
        scale = max(abs(a), abs(b))
        relative[key] = abs(b - a) / scale if scale > 0 else 0.0
    largest = max(relative.values())
    digits = 15 if largest == 0 else min(15, math.floor(-math.log10(largest)))
    return dict(relative_difference=relative, largest=largest,
                digits=digits)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/station_characterization.json")
    parser.add_argument("--smoke", action="store_true",
                        help="the ideal station only (a toy run)")
    args = parser.parse_args()
    results = {"ideal": Characterize()}
    if not args.smoke:
        results["rotor_model"] = Characterize(rotor_model=True)
        results["rotor_model_wind_tuned_loop"] = Characterize(
            rotor_model=True, wind_tuned=True)
        with _Hover(FINE):
            fine = Characterize()
        results["fine_step"] = dict(
            station=FINE, responses=fine,
            **Agreement(results["ideal"], fine))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(JsonText(results))
    cases = [k for k in ("ideal", "rotor_model",
                         "rotor_model_wind_tuned_loop") if k in results]
    print(f"{'':32s}" + "".join(f" {c:>28s}" for c in cases))
    for key in results["ideal"]:
        print(f"{key:32s}" + "".join(f" {results[c][key]:28.4g}"
                                     for c in cases))
    if "fine_step" in results:
        f = results["fine_step"]
        print(f"1 ms / 1 kHz against 2 ms / 500 Hz: largest relative "
              f"difference {f['largest']:.2e} ({f['digits']} digits)")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
