"""The facts of the UAM model, each stated once: where the model files are
(the ``package://uam_drake/`` map for Drake parsers), how one is loaded
(:func:`AddModel`), the arm's joint and rotor names, the height of the base
when landed and the start pose of the base (:func:`InitialBasePose`).

The model files are in the repository's top-level ``models/`` folder, which
is installed as the ``uam_drake.models`` package data, so the same lookup
works from a source checkout and from an installed wheel.
"""

from importlib.resources import files
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import PackageMap, Parser

PACKAGE_NAME = "uam_drake"
# The arm's joints, base to wrist, and the four rotor bodies (models/uam.urdf).
ARM_JOINTS = [f"arm_joint_{i}" for i in range(1, 7)]
ROTORS = [f"rotor_{i}" for i in range(4)]
# Height of B above the ground when standing on the feet [m].
LANDED_HEIGHT = 0.21


def ModelsDirectory() -> Path:
    """Returns the folder holding ``package.xml`` and the model files."""
    path = Path(str(files("uam_drake.models")))
    if not (path / "package.xml").is_file():
        raise FileNotFoundError(
            f"uam_drake models folder {path} has no package.xml; "
            "is the package installed with its model data?")
    return path


def AddUamDrakePackage(package_map: PackageMap) -> None:
    """Registers ``package://uam_drake/`` on ``package_map`` (idempotent)."""
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(ModelsDirectory() / "package.xml"))


def ConfigureParser(parser: Parser) -> Parser:
    """Registers the uam_drake package on ``parser`` and returns it."""
    AddUamDrakePackage(parser.package_map())
    return parser


def ResolveModelUrl(url: str) -> str:
    """Resolves a ``package://uam_drake/...`` URL to a file path."""
    package_map = PackageMap()
    AddUamDrakePackage(package_map)
    return package_map.ResolveUrl(url)


def AddModel(parser: Parser, url: str) -> list:
    """Adds the model at ``url`` — a ``package://uam_drake/…`` URL or a
    file path — to ``parser`` (configured for the package); returns its
    model instances."""
    ConfigureParser(parser)
    if url.startswith("package://"):
        return parser.AddModels(url=url)
    return parser.AddModels(file_name=url)


def InitialBasePose(station) -> RigidTransform:
    """X_WB at the start of a mission from the station configuration
    (``scenario.station``): ``initial_base_position`` and
    ``initial_yaw_deg``, standing on the feet (z = :data:`LANDED_HEIGHT`)
    when ``start`` is "landed". Simulated and hardware stations alike."""
    p = np.array(station.initial_base_position, dtype=float)
    if station.start == "landed":
        p[2] = LANDED_HEIGHT
    return RigidTransform(RollPitchYaw(0.0, 0.0,
                                       np.deg2rad(station.initial_yaw_deg)),
                          p)
