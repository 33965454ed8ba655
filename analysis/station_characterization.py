"""Open-loop characterization of the simulated station: hover drift, the
body-velocity step (rise time, overshoot), the yaw-rate step and the base
attitude disturbance from a shoulder motion. Writes JSON.

    python analysis/station_characterization.py [--out out/station.json]
"""

import argparse
import json
from pathlib import Path

from uam_drake.analysis.station_response import Characterize


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/station_characterization.json")
    args = parser.parse_args()
    results = Characterize()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    for key, value in results.items():
        print(f"{key:32s} {value:.4g}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
