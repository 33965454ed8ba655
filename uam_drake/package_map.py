"""The ``package://uam_drake/`` map for Drake parsers.

The model files are in the repository's top-level ``models/`` folder, which
is installed as the ``uam_drake.models`` package data, so the same lookup
works from a source checkout and from an installed wheel.
"""

from importlib.resources import files
from pathlib import Path

from pydrake.multibody.parsing import PackageMap, Parser

PACKAGE_NAME = "uam_drake"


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
