"""Open-loop characterization of the simulated station: hover drift, the
body-velocity step (rise time, overshoot), the yaw-rate step and the base
attitude disturbance from a shoulder motion, with the ideal rotors, with
the rotor model (motor lag, limits, rotor drag) and with the rotor model
and realistic.yaml's wind-tuned velocity loop. Writes JSON.

    python analysis/station_characterization.py [--out out/station.json]
"""

import argparse
from pathlib import Path

from uam_drake.analysis.station_response import Characterize
from uam_drake.logfile import JsonText


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/station_characterization.json")
    args = parser.parse_args()
    results = {"ideal": Characterize(),
               "rotor_model": Characterize(rotor_model=True),
               "rotor_model_wind_tuned_loop": Characterize(
                   rotor_model=True, wind_tuned=True)}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(JsonText(results))
    print(f"{'':32s} {'ideal':>10s} {'rotor model':>12s} "
          f"{'+ wind-tuned loop':>18s}")
    for key, value in results["ideal"].items():
        print(f"{key:32s} {value:10.4g} {results['rotor_model'][key]:12.4g}"
              f" {results['rotor_model_wind_tuned_loop'][key]:18.4g}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
