"""``uam-drake sitl``: the SITL vehicle on the command line.

    uam-drake sitl [SCENARIO.yaml] [--autopilot px4]
                   [--offboard-port 14540] [--offboard-local-port 14580]
                   [--gcs-port 14550] [--gcs-local-port 18570]
                   [--mavlink udpout:HOST:PORT] [--camera-port 0]
                   [--write-hardware FILE] [--duration 0] [--no-render]
                   [--signing-key FILE] [--speedup N]
                   [--link-loss P] [--link-delay MS] [--link-jitter MS]
                   [--link-duplicate P] [--link-reorder P] [--link-seed N]

Links, as PX4 SITL (px4-rc.mavlink): the offboard/API link sends from
local port 14580 to 127.0.0.1:14540 and the ground-station link from 18570
to 127.0.0.1:14550, each answering the first peer that talks to it. The
flags move them (local port 0: a free one; ``--gcs-port 0``: no GCS link).
With ``--autopilot ardupilot`` (the ArduCopter personality,
:mod:`uam_drake.sitl.ardupilot`, docs/sitl_ardupilot.md) the defaults are
sim_vehicle.py's MAVProxy outputs instead: offboard to 127.0.0.1:14551,
GCS to 127.0.0.1:14550, both from free local ports.
``--mavlink udpout:HOST:PORT`` (or ``udpin:HOST:PORT``) names the offboard
link's target instead; its local port is then a free one unless
``--offboard-local-port`` says otherwise, and there is no GCS link unless
``--gcs-port`` is given.

Runs :class:`uam_drake.sitl.vehicle.SitlVehicle` in real time, logs one
line on stderr when every endpoint is up, and prints its statistics as JSON
on stdout when it stops. ``--write-hardware FILE``
writes, at that moment (atomically, so a script may wait for the file),
the scenario with a ``hardware:`` section pointing at this SITL — MAVLink
``udpin`` on the ``udpout`` target, the arm bus's pseudo-terminal, the
camera stream's URL, the local frame X_WL — for ``uam-drake deploy FILE``.
SIGINT and SIGTERM stop it cleanly.

``--link-loss``, ``--link-delay``, ``--link-jitter``, ``--link-duplicate``
and ``--link-reorder`` put a seeded fault shim
(:mod:`uam_drake.hardware.mavlink_faults`, ``--link-seed``) on every link,
both directions: a lossy, slow radio on the wall clock.

``--speedup N`` runs the simulated clock at N × the wall clock, as
ArduPilot SITL's ``--speedup`` and PX4's ``PX4_SIM_SPEED_FACTOR`` do: every
MAVLink timestamp, stream rate, timeout and failsafe timer of the
personality, the Dynamixel servos' watchdog and the camera's frames are on
the simulated time (uam_drake/sitl/vehicle.py); ``--duration`` counts
simulated seconds. The SITL answers the parameter SIM_SPEEDUP with N and
the written hardware file says ``speedup: N``, for ``uam-drake deploy
--speedup N`` (docs/hardware.md §7).

``--signing-key FILE`` (32 raw bytes or 64 hex digits, readable by its
owner only) turns on MAVLink 2 signing as the personality's autopilot
does it (uam_drake/sitl/vehicle.py): everything sent is signed, and a
message that is unsigned, wrongly signed, replayed or stale is dropped
unless the autopilot lets its id through unsigned (RADIO_STATUS and a
few more). The written hardware file then names the same key file.
"""

import argparse
import logging
import math
import os
import signal
import sys
import tempfile
import threading
from pathlib import Path

from uam_drake.errors import UsageError
from uam_drake.logfile import JsonText


_log = logging.getLogger(__name__)


def _port(text):
    """A UDP/TCP port number, 0–65535 (argparse error otherwise)."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(
            f"expected a port number 0-65535, got '{text}'")
    return port


def _connection(text):
    """``--mavlink``, checked by the vehicle's own parser (argparse error,
    exit 2, when it is not udpout:HOST:PORT or udpin:HOST:PORT)."""
    from uam_drake.sitl.vehicle import SITL_CONNECTION, ParseConnection
    try:
        _, (_, port) = ParseConnection(text, **SITL_CONNECTION)
        _port(str(port))
    except (ValueError, argparse.ArgumentTypeError) as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _speedup(text):
    """``--speedup``: a positive number (argparse error otherwise)."""
    from uam_drake.hardware.mavlink_clock import CheckSpeedup
    try:
        return CheckSpeedup(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _probability(text):
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (0.0 <= value < 1.0):
        raise argparse.ArgumentTypeError(
            f"expected a probability in [0, 1), got '{text}'")
    return value


def _milliseconds(text):
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (0.0 <= value <= 60000.0):
        raise argparse.ArgumentTypeError(
            f"expected milliseconds in [0, 60000], got '{text}'")
    return value


def SitlLinkFaults(args):
    """The :class:`~uam_drake.hardware.mavlink_faults.LinkFaults` of the
    ``--link-*`` flags (None: none asked)."""
    from uam_drake.hardware.mavlink_faults import LinkFaults
    faults = LinkFaults(
        loss=getattr(args, "link_loss", 0.0),
        delay=getattr(args, "link_delay", 0.0) / 1000.0,
        jitter=getattr(args, "link_jitter", 0.0) / 1000.0,
        duplicate=getattr(args, "link_duplicate", 0.0),
        reorder=getattr(args, "link_reorder", 0.0),
        seed=getattr(args, "link_seed", 0))
    return faults if faults.active() else None


def AddSitlArguments(parser: argparse.ArgumentParser):
    """Adds the ``sitl`` options to ``parser``."""
    parser.add_argument("scenario", nargs="?", default=None,
                        help="scenario YAML (a path or a shipped name); "
                             "default: the shipped default.yaml")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"),
                        default="px4",
                        help="the autopilot personality (default: "
                             "%(default)s)")
    parser.add_argument("--mavlink", default=None, type=_connection,
                        metavar="udpout:HOST:PORT",
                        help="the offboard link's target (it replies to "
                             "the first peer that talks to it, as PX4 "
                             "SITL); udpin:HOST:PORT listens instead; "
                             "given, the GCS link is off unless "
                             "--gcs-port is given (default: "
                             "udpout:127.0.0.1:OFFBOARD_PORT)")
    parser.add_argument("--offboard-port", type=_port, default=None,
                        metavar="PORT",
                        help="remote port of the offboard/API link on "
                             "127.0.0.1 (default 14540; ardupilot: 14551)")
    parser.add_argument("--offboard-local-port", "--mavlink-local-port",
                        type=_port, default=None, metavar="PORT",
                        dest="offboard_local_port",
                        help="local port of the offboard link (default "
                             "14580; with --mavlink a free one; 0: free)")
    parser.add_argument("--gcs-port", type=_port, default=None,
                        metavar="PORT",
                        help="remote port of the ground-station link on "
                             "127.0.0.1 (default 14550; 0: no GCS link)")
    parser.add_argument("--gcs-local-port", type=_port, default=None,
                        metavar="PORT",
                        help="local port of the ground-station link "
                             "(default 18570; 0: a free one)")
    parser.add_argument("--camera-port", type=_port, default=0,
                        help="TCP port of the MJPEG camera stream on "
                             "127.0.0.1 (default 0: a free one)")
    parser.add_argument("--write-hardware", default=None, metavar="FILE",
                        help="write the scenario plus a hardware: section "
                             "for `uam-drake deploy FILE` once every "
                             "endpoint is up")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="stop after this long [s of simulated time: "
                             "the wall clock × --speedup]; 0 runs until "
                             "interrupted (default)")
    parser.add_argument("--no-render", action="store_true",
                        help="stream a blank image instead of rendering "
                             "the camera (station.render_camera: false)")
    parser.add_argument("--signing-key", default=None, metavar="FILE",
                        help="MAVLink 2 signing key file (owner-only "
                             "permissions): sign everything, drop unsigned "
                             "or wrongly signed messages, as the autopilot "
                             "does (default: no signing)")
    parser.add_argument("--speedup", type=_speedup, default=1.0,
                        metavar="N",
                        help="run the simulated clock, and every timestamp, "
                             "rate, timeout and failsafe of the autopilot "
                             "on it, at N × real time (ArduPilot SITL's "
                             "--speedup); fly it with `uam-drake deploy "
                             "--speedup N` (default: %(default)s)")
    faults = parser.add_argument_group(
        "link faults (seeded; every link, both directions; "
        "uam_drake/hardware/mavlink_faults.py)")
    faults.add_argument("--link-loss", type=_probability, default=0.0,
                        metavar="P", help="datagrams lost (probability)")
    faults.add_argument("--link-delay", type=_milliseconds, default=0.0,
                        metavar="MS", help="one-way delay [ms]")
    faults.add_argument("--link-jitter", type=_milliseconds, default=0.0,
                        metavar="MS", help="uniform delay jitter, ± [ms]")
    faults.add_argument("--link-duplicate", type=_probability, default=0.0,
                        metavar="P", help="datagrams sent twice "
                        "(probability)")
    faults.add_argument("--link-reorder", type=_probability, default=0.0,
                        metavar="P", help="datagrams held back behind "
                        "the next (probability)")
    faults.add_argument("--link-seed", type=int, default=0, metavar="N",
                        help="seed of the fault draws")
    parser.add_argument("--step", type=float, default=0.005,
                        help="simulation step between command and state "
                             "exchanges [s] (default: %(default)s)")


def HardwareScenarioYaml(scenario, hardware: dict) -> str:
    """The YAML of ``scenario`` with its ``hardware`` section updated by
    ``hardware`` (nested dict), loadable by ``LoadScenario``."""
    import yaml
    from uam_drake.scenario import ScenarioData

    data = ScenarioData(scenario)
    section = data.setdefault("hardware", {})
    for key, values in hardware.items():
        if isinstance(values, dict):
            section.setdefault(key, {}).update(values)
        else:
            section[key] = values
    header = ("# Written by `uam-drake sitl`: the scenario with the hardware "
              "endpoints of the\n# running SITL vehicle. Use it with "
              "`uam-drake deploy FILE --engage` while the SITL runs.\n")
    return header + yaml.safe_dump(data, sort_keys=False,
                                   default_flow_style=None)


def _write_atomically(path: Path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def SitlLinks(args) -> dict:
    """The links of ``args``: offboard connection and local port, GCS
    connection (None: none) and local port (see the module docstring)."""
    from uam_drake.sitl import vehicle as v
    if getattr(args, "autopilot", "px4") == "ardupilot":
        # ArduPilot SITL as sim_vehicle.py runs it: MAVProxy's outputs
        # 127.0.0.1:14550 (the GCS) and :14551 (here the offboard link),
        # sent from free ports.
        offboard_remote, offboard_local_default = 14551, 0
        gcs_remote, gcs_local_default = 14550, 0
    else:
        offboard_remote = v.PX4_OFFBOARD_REMOTE_PORT
        offboard_local_default = v.PX4_OFFBOARD_LOCAL_PORT
        gcs_remote, gcs_local_default = (v.PX4_GCS_REMOTE_PORT,
                                         v.PX4_GCS_LOCAL_PORT)
    if args.mavlink is not None:
        offboard = args.mavlink
        offboard_local = (0 if args.offboard_local_port is None
                          else args.offboard_local_port)
        gcs_port = args.gcs_port
    else:
        remote = (offboard_remote if args.offboard_port is None
                  else args.offboard_port)
        offboard = f"udpout:127.0.0.1:{remote}"
        offboard_local = (offboard_local_default
                          if args.offboard_local_port is None
                          else args.offboard_local_port)
        gcs_port = gcs_remote if args.gcs_port is None else args.gcs_port
    gcs = None if not gcs_port else f"udpout:127.0.0.1:{gcs_port}"
    gcs_local = (gcs_local_default if args.gcs_local_port is None
                 else args.gcs_local_port)
    if args.mavlink is not None and args.gcs_local_port is None:
        gcs_local = 0
    return dict(mavlink=offboard, mavlink_bind_port=offboard_local,
                gcs=gcs, gcs_bind_port=gcs_local)


def _Recording(args, vehicle):
    """The vehicle's run.mcap in ``args.out`` and/or live server
    (:mod:`uam_drake.sitl.recording`); None when the arguments ask for
    neither (``--no-mcap`` without ``--foxglove``, or arguments without
    these options)."""
    mcap = not getattr(args, "no_mcap", True)
    port = getattr(args, "foxglove", None)
    if not mcap and port is None:
        return None
    from uam_drake.sitl.recording import SitlRecording
    path = None
    if mcap:
        out = Path(args.out)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UsageError(f"--out {args.out}: {e.strerror or e}") from None
        path = out / "run.mcap"
    return SitlRecording(vehicle, path, live=None if port is None else (
        args.foxglove_host, port))


def RunSitl(args) -> int:
    """Runs the SITL vehicle of ``args`` (see :func:`AddSitlArguments`);
    returns the exit code."""
    from uam_drake.scenario import LoadScenario
    from uam_drake.sitl.vehicle import SitlVehicle

    scenario = LoadScenario(args.scenario)
    sitl_scenario = LoadScenario(args.scenario)
    if args.no_render:
        sitl_scenario.station.render_camera = False
    links = SitlLinks(args)
    try:
        vehicle = SitlVehicle(sitl_scenario, links["mavlink"],
                              camera_port=args.camera_port, step=args.step,
                              mavlink_bind_port=links["mavlink_bind_port"],
                              gcs=links["gcs"],
                              gcs_bind_port=links["gcs_bind_port"],
                              autopilot=args.autopilot,
                              signing_key_file=args.signing_key,
                              speedup=getattr(args, "speedup", 1.0),
                              link_faults=SitlLinkFaults(args))
    except OSError as e:
        # A port in use or not ours to bind: the user's to change.
        raise UsageError(f"sitl: cannot open its endpoints: "
                         f"{e.strerror or e}") from None
    stop = threading.Event()
    stats = vehicle.stats

    def _stop(signum, frame):
        stop.set()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _stop)
    recording = None
    try:
        recording = _Recording(args, vehicle)
        vehicle.start()
        endpoints = vehicle.endpoints()
        if args.write_hardware:
            _write_atomically(Path(args.write_hardware), HardwareScenarioYaml(
                scenario, endpoints))
        described = " | ".join(
            f"{name} {link.connection} (from {link.local_address[0]}:"
            f"{link.local_address[1]})"
            for name, link in vehicle.mavlink.links.items())
        p = vehicle.X_WL.translation()
        _log.info(
            "sitl: %s %s%s%s | arm bus %s | camera %s%s | "
            "X_WL p=[%.3f, %.3f, %.3f]%s", args.autopilot, described,
            " | signed" if args.signing_key else "",
            f" | speed-up {vehicle.speedup:g}" if vehicle.speedup != 1
            else "",
            vehicle.arm_bus.device_path, vehicle.camera.url,
            "" if sitl_scenario.station.render_camera else " (blank)",
            p[0], p[1], p[2],
            f" | wrote {args.write_hardware}" if args.write_hardware else "")
        stats = vehicle.run(duration=args.duration, stop_event=stop,
                            on_step=None if recording is None
                            else recording.OnStep)
    finally:
        vehicle.stop()
        if recording is not None:
            recording.Close()
    _log.info("sitl: stopped after %.1f s, simulated %.1f s (real-time "
              "factor %.2f), %s frames, mode %s, %s", stats["wall_time"],
              stats["sim_time"], stats["realtime_factor"], stats["frames"],
              vehicle.commander.mode_name,
              "armed" if vehicle.commander.armed else "disarmed")
    signing = vehicle.mavlink.signing
    sys.stdout.write(JsonText(dict(
        stats, signing=None if signing is None else signing.snapshot(),
        mode=vehicle.commander.mode_name,
        armed=bool(vehicle.commander.armed))))
    sys.stdout.flush()
    return 0
