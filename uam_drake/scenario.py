"""Scenario configuration: :class:`Scenario` aggregates the configuration
types of the layers, each defined (with its validation) beside the systems
that read it:

- ``uam_drake.vision.config``: CameraIntrinsics, TargetConfig,
  FocalFilterConfig, VisionConfig, ZoomConfig;
- ``uam_drake.sensors.config``: NoiseConfig, FaultConfig;
- ``uam_drake.control.config``: ServoConfig;
- ``uam_drake.control.supervisor_config``: SuccessCriteria, MissionConfig
  (with FlightVolumeConfig);
- ``uam_drake.control.task_priority_config``: TaskPriorityConfig;
- ``uam_drake.plant.config``: StationConfig, ObstacleConfig,
  AttitudeLoopConfig, ArmServoConfig, FreeCameraConfig;
- ``uam_drake.hardware.config``: HardwareConfig, MavlinkConfig,
  ArmBusConfig, CameraCaptureConfig;
- ``uam_drake.geometry``: Pose.

A scenario file is YAML whose keys mirror these dataclasses; anything not
given keeps its default. :func:`LoadScenario` parses a file with Drake's
``yaml_load_typed``; unknown keys, values of the wrong type and values
out of range fail with a message that names the key (for example
``servo.gain``) — for a file ``yaml_load_typed`` refuses, whose messages
name no key, a second look on that error path finds it. A key given twice
in one mapping (which ``yaml_load_typed`` resolves by dropping the first)
fails too, found by a PyYAML pass that names both lines.

Every point the mission is sent to (take-off, waypoints, the servo's
goal, the return over the start) is checked against the ground, the
flight volume (``mission.flight_volume``), the rig and the static
obstacles before flight (:mod:`uam_drake.flight_bounds`).

One camera period: every system of a mission's controller half runs at
1/``station.camera_rate`` (the free camera at 1/``free_camera.camera_rate``);
no other key sets it.
"""

import dataclasses
import os
import typing
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from uam_drake.control.config import ServoConfig, ValidateServoConfig
from uam_drake.control.supervisor_config import (
    MissionConfig, SuccessCriteria, ValidateMissionConfig,
    ValidateSuccessCriteria)
from uam_drake.control.task_priority_config import (
    TaskPriorityConfig, ValidateTaskPriorityConfig)
from uam_drake.errors import CheckFinite, Require, ScenarioError
from uam_drake.flight_bounds import CheckFlightBounds
from uam_drake.hardware.config import HardwareConfig, ValidateHardwareConfig
from uam_drake.plant.config import (
    FreeCameraConfig, StationConfig, ValidateFreeCameraConfig,
    ValidateStationConfig)
from uam_drake.sensors.config import (
    FaultConfig, FaultOn, NoiseConfig, ValidateFaultConfig,
    ValidateNoiseConfig)
from uam_drake.vision.config import (
    CameraIntrinsics, TargetConfig, ValidateCameraIntrinsics,
    ValidateTargetConfig, ValidateVisionConfig, VisionConfig)

__all__ = ["LoadScenario", "Scenario", "ScenarioData", "ScenarioError",
           "ScenarioDirectory", "ShippedScenarios", "ValidateScenario",
           "WithFeatureSource"]

DEFAULT_SCENARIO = "default.yaml"

# Keys that are no longer keys: the camera rate sets them.
_CAMERA_PERIOD_KEYS = {
    "servo.period": "station.camera_rate (a mission) or "
                    "free_camera.camera_rate (the free camera)",
    "controller.period": "station.camera_rate",
    "mission.period": "station.camera_rate",
}


@dataclass
class Scenario:
    """The whole configuration of one run: the layers' configuration types,
    each beside its systems. The camera rate is the one period of a run:
    ``station.camera_rate`` for a mission, ``free_camera.camera_rate`` for
    the free camera (:meth:`MissionPeriod`, :meth:`FreeCameraPeriod`)."""

    # Seed of every random draw in the run (target points, pixel noise,
    # focal noise).
    seed: int = 0
    # The true camera intrinsics.
    camera: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    # The target points.
    target: TargetConfig = field(default_factory=TargetConfig)
    # Disturbances on the features.
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    # The servo law.
    servo: ServoConfig = field(default_factory=ServoConfig)
    # Convergence thresholds.
    success: SuccessCriteria = field(default_factory=SuccessCriteria)
    # The free-camera experiment.
    free_camera: FreeCameraConfig = field(default_factory=FreeCameraConfig)
    # The simulated UAM station.
    station: StationConfig = field(default_factory=StationConfig)
    # The feature source.
    vision: VisionConfig = field(default_factory=VisionConfig)
    # The mission supervisor.
    mission: MissionConfig = field(default_factory=MissionConfig)
    # The task-priority controller.
    controller: TaskPriorityConfig = field(default_factory=TaskPriorityConfig)
    # The hardware station and deployment (unused in simulation).
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    # Injected faults (simulation only; each off by default).
    faults: FaultConfig = field(default_factory=FaultConfig)

    def MissionPeriod(self) -> float:
        """The period [s] of the mission's controller half (feature source,
        estimator, task-priority controller, supervisor, loggers): the
        station camera's, 1/``station.camera_rate``."""
        return 1.0 / self.station.camera_rate

    def FreeCameraPeriod(self) -> float:
        """The period [s] of the free-camera experiment (camera, feature
        source, servo, loggers): 1/``free_camera.camera_rate``."""
        return 1.0 / self.free_camera.camera_rate



# ----------------------------------------------------------------------------
# Loading and validation.

def _Check(schema, data, path: str):
    """Walks parsed YAML ``data`` against the dataclass ``schema``, raising
    ScenarioError naming the first unknown key or mistyped value (the
    diagnosis of a text ``yaml_load_typed`` refused)."""
    hints = typing.get_type_hints(schema)
    if not isinstance(data, dict):
        raise ScenarioError(
            f"{path or 'scenario'}: expected a mapping of "
            f"{schema.__name__} fields, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(schema)}
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if where in _CAMERA_PERIOD_KEYS:
            raise ScenarioError(
                f"'{where}': is the camera period, not a key: set "
                f"{_CAMERA_PERIOD_KEYS[where]} [Hz] instead")
        if key not in names:
            raise ScenarioError(
                f"unknown key '{where}' (known keys of {schema.__name__}: "
                f"{', '.join(sorted(names))})")
        _CheckValue(hints[key], value, where)


def _CheckValue(kind, value, where):
    if dataclasses.is_dataclass(kind):
        _Check(kind, value, where)
    elif typing.get_origin(kind) is list:
        if not isinstance(value, list):
            raise ScenarioError(f"'{where}': expected a list, got {value!r}")
        (item,) = typing.get_args(kind)
        for i, v in enumerate(value):
            _CheckValue(item, v, f"{where}[{i}]")
    elif kind is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"'{where}': expected true or false, "
                                f"got {value!r}")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"'{where}': expected an integer, "
                                f"got {value!r}")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"'{where}': expected a number, got {value!r}")
    elif kind is str:
        if not isinstance(value, str):
            raise ScenarioError(f"'{where}': expected a string, "
                                f"got {value!r}")


def ValidateScenario(s: Scenario, *, flight: bool = True) -> Scenario:
    """Checks ranges and choices of every section, and the choices that
    span sections; raises ScenarioError naming the key. With ``flight``
    (false only for the free camera, which flies no UAM) also the points
    the mission is sent to (:mod:`uam_drake.flight_bounds`). Returns
    ``s``."""
    Require(isinstance(s.seed, int) and not isinstance(s.seed, bool)
            and s.seed >= 0, "seed", f"must be an integer ≥ 0, got "
            f"{s.seed!r}")
    ValidateCameraIntrinsics(s.camera)
    ValidateTargetConfig(s.target)
    ValidateNoiseConfig(s.noise)
    ValidateServoConfig(s.servo)
    ValidateSuccessCriteria(s.success)
    ValidateFreeCameraConfig(s.free_camera)
    ValidateStationConfig(s.station)
    ValidateVisionConfig(s.vision)
    if s.vision.feature_source != "ground_truth":
        Require(s.target.kind == "rig", "target.kind",
                f"the '{s.vision.feature_source}' feature source sees the "
                "ArUco rig: set target.kind: rig")
    if s.vision.feature_source == "planar_marker":
        from uam_drake.vision.target import RigMarkerIds
        ids = RigMarkerIds()
        Require(s.vision.planar_marker_id in ids, "vision.planar_marker_id",
                f"the rig has no marker {s.vision.planar_marker_id} (its "
                f"markers: {', '.join(map(str, ids))})")
    ValidateHardwareConfig(s.hardware)
    ValidateFaultConfig(s.faults)
    _ValidateMarkerFaults(s)
    ValidateMissionConfig(s.mission)
    ValidateTaskPriorityConfig(s.controller, "controller")
    # Last: the points the mission is sent to, from the sections above.
    if flight:
        CheckFlightBounds(s)
    return s


def _ValidateMarkerFaults(s: Scenario):
    """The faults that name rig markers need the rig's features, and
    markers it has."""
    faults = s.faults
    named = []
    if FaultOn(faults.hidden_markers):
        named += [("faults.hidden_markers.ids", faults.hidden_markers.ids)]
    if FaultOn(faults.false_detection):
        named += [("faults.false_detection.marker_id",
                   [faults.false_detection.marker_id])]
    if not named:
        return
    key = named[0][0]
    Require(s.target.kind == "rig", key,
            f"names rig markers: needs target.kind: rig, got "
            f"'{s.target.kind}'")
    Require(s.vision.feature_source != "planar_marker", key,
            "names rig markers; the planar_marker source sees one marker's "
            "virtual points")
    from uam_drake.vision.target import RigMarkerIds
    ids = RigMarkerIds()
    for key, markers in named:
        for marker in markers:
            Require(marker in ids, key,
                    f"the rig has no marker {marker} (its markers: "
                    f"{', '.join(map(str, ids))})")


def ScenarioDirectory() -> Path:
    """The folder of the scenario files shipped with the package."""
    return Path(str(files("uam_drake.scenarios")))


def LoadScenario(filename=None, *, text: str = None) -> Scenario:
    """Loads a scenario from ``filename`` or from YAML ``text``; with
    neither, the shipped default. Keys not given keep their defaults. A
    bare file name that is not in the working folder is looked up among
    the shipped scenarios.

    Raises:
        ScenarioError: the file is missing or unreadable, is not YAML, or
            has an unknown key or a bad value; the message names the file
            (when there is one) and the key.
    """
    if filename is not None and text is not None:
        raise ValueError("give filename or text, not both")
    if filename is None and text is None:
        filename = ScenarioDirectory() / DEFAULT_SCENARIO
    source = None
    if filename is not None:
        if not isinstance(filename, (str, os.PathLike)):
            raise ScenarioError(f"a scenario file name or path, got "
                                f"{type(filename).__name__} {filename!r}")
        path = Path(filename)
        if not path.is_file():
            shipped = ScenarioDirectory() / path.name
            if path.parent == Path(".") and shipped.is_file():
                path = shipped
            elif path.is_dir():
                raise ScenarioError(f"{filename}: is a folder, not a "
                                    "scenario file")
            else:
                names = ", ".join(p.name for p in ShippedScenarios())
                raise ScenarioError(f"{filename}: no such scenario file "
                                    f"(shipped: {names})")
        source = str(filename)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            reason = getattr(e, "strerror", None) or str(e)
            raise ScenarioError(f"{filename}: cannot read: {reason}"
                                ) from None
    try:
        return _ParseScenario(text)
    except ScenarioError as e:
        if source is None:
            raise
        raise ScenarioError(f"{source}: {e}") from None


def _ParseScenario(text: str) -> Scenario:
    """The scenario of YAML ``text``: parsed by ``yaml_load_typed`` (keys
    not given keep the defaults of ``Scenario()``). Its messages do not
    name the key, so a text it refuses is diagnosed again on that path
    alone (:func:`_Diagnose`); a text it takes is checked for repeated keys
    (:func:`_CheckUniqueKeys`)."""
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text or "{}",
                                   defaults=Scenario())
    except Exception as e:            # noqa: BLE001 — any refusal
        scenario = _Diagnose(text, e)
    CheckFinite(scenario)
    _CheckUniqueKeys(text)
    return ValidateScenario(scenario)


def _Diagnose(text: str, error: Exception) -> Scenario:
    """Why ``yaml_load_typed`` refused ``text``, as a ScenarioError naming
    the line (bad YAML) or the key (unknown key, wrong type): the text is
    parsed with ``yaml.safe_load`` and walked against the schema. Returns
    the defaults for a document that holds nothing (only comments)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = (f"line {mark.line + 1}, column {mark.column + 1}: "
                 if mark is not None else "")
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ScenarioError(f"{where}not valid YAML: {problem}") from None
    if data is None:                  # only comments: the defaults
        return Scenario()
    _Check(Scenario, data, "")
    raise ScenarioError(" ".join(str(error).split())) from None


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping
    (YAML leaves that to the reader; ``yaml_load_typed`` keeps the last
    block whole, silently dropping the first)."""

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise ScenarioError(
                    f"line {key_node.start_mark.line + 1}: key '{key}' "
                    f"given twice in one mapping (first on line "
                    f"{seen[key] + 1})")
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def _CheckUniqueKeys(text: str):
    """ScenarioError naming the line of a key given twice in a mapping."""
    yaml.load(text or "{}", Loader=_UniqueKeyLoader)


def ScenarioData(scenario: Scenario) -> dict:
    """``scenario`` as the plain nested dict a scenario file holds
    (``LoadScenario(text=yaml.safe_dump(ScenarioData(s)))`` gives ``s``
    back): every field, except the periods the camera rate sets."""
    data = dataclasses.asdict(scenario)
    for key in _CAMERA_PERIOD_KEYS:
        section, name = key.split(".")
        data[section].pop(name, None)
    return data


def WithFeatureSource(scenario: Scenario, feature_source: str = None
                      ) -> Scenario:
    """Sets ``vision.feature_source`` when given ("ground-truth" is read as
    "ground_truth") and, when the source is ground truth, switches the
    station camera off: nothing reads its image then; a source given that
    reads images switches it on. A source given is checked against the
    rest of the scenario as a file's would be (ScenarioError). Returns the
    scenario (changed in place)."""
    if feature_source is not None:
        scenario.vision.feature_source = feature_source.replace("-", "_")
        ValidateScenario(scenario)
        scenario.station.render_camera = True
    if scenario.vision.feature_source == "ground_truth":
        scenario.station.render_camera = False
    return scenario


def ShippedScenarios() -> list[Path]:
    """Every scenario file shipped in ``uam_drake/scenarios``."""
    return sorted(ScenarioDirectory().glob("*.yaml"))
