"""Self-describing logs (uam_drake.logfile) and the shared column names
(uam_drake.log_columns)."""

import numpy as np
import pytest

from uam_drake import log_columns as C
from uam_drake.logfile import LOG_FORMAT, LoadLog, LogArrays, SaveLog


def test_log_arrays_rejects_an_array_without_columns():
    with pytest.raises(ValueError, match="'b' has no column names"):
        LogArrays(dict(a=np.zeros(3), b=np.zeros((3, 2))), dict(a=["a [m]"]))


@pytest.mark.parametrize("names", [[], ["x [m]"], ["x", "y", "z"]])
def test_log_arrays_rejects_a_wrong_column_count(names):
    with pytest.raises(ValueError, match="column names, axis 1 has 2"):
        LogArrays(dict(a=np.zeros((5, 2))), dict(a=names))


def test_log_arrays_rejects_a_1d_array_with_two_names():
    with pytest.raises(ValueError, match="axis 1 has 1"):
        LogArrays(dict(t=np.zeros(5)), dict(t=["t [s]", "extra"]))


def test_log_arrays_needs_axes_for_three_axes():
    with pytest.raises(ValueError, match="needs an axes description"):
        LogArrays(dict(a=np.zeros((5, 4, 2))), dict(a=["c1", "c2", "c3",
                                                       "c4"]))


def test_save_and_load_with_numpy_alone(tmp_path):
    path = SaveLog(tmp_path / "log.npz",
                   dict(time=np.arange(3.0), xy=np.ones((3, 2)),
                        cube=np.zeros((3, 2, 2))),
                   dict(time=C.TIME, xy=["x [m]", "y [m]"],
                        cube=["a", "b"]),
                   dict(cube="sample, a/b, (u, v) [px]"))
    with np.load(path, allow_pickle=False) as log:
        assert str(log["format"]) == LOG_FORMAT
        assert list(log["xy.columns"]) == ["x [m]", "y [m]"]
        assert list(log["time.columns"]) == ["time [s]"]
        assert str(log["cube.axes"]) == "sample, a/b, (u, v) [px]"
        assert log["xy.columns"].dtype.kind == "U"
    arrays, columns = LoadLog(path)
    assert sorted(arrays) == ["cube", "time", "xy"]
    assert columns["xy"] == ["x [m]", "y [m]"]


def test_shared_columns_match_the_systems_they_name():
    from uam_drake.control.mission import PHASE_NAMES, MissionState
    from uam_drake.control.task_priority import (
        DIAGNOSTICS_SIZE, TASK_VELOCITY_SLOTS, NUM_DOF)
    assert len(C.MISSION_STATE) == len(MissionState.FIELDS)
    assert len(C.DIAGNOSTICS) == DIAGNOSTICS_SIZE
    assert len(C.TASK_SLOTS) == len(TASK_VELOCITY_SLOTS)
    assert len(C.ACTUATOR_VELOCITIES) == NUM_DOF
    for i, name in enumerate(PHASE_NAMES):
        assert f"{i} {name}" in C.PHASE[0]
    # The diagnostics' global block ends with the fault flag, as
    # TaskPriorityController writes it.
    assert C.DIAGNOSTICS[-1].startswith("fault")
    assert C.DIAGNOSTICS[-10].startswith("law")
    # Every name within an array is unique.
    for names in (C.UAM_STATE, C.DIAGNOSTICS, C.MISSION_STATE,
                  C.Pose("WC"), C.CAMERA_TWIST):
        assert len(set(names)) == len(names)


def test_uam_state_columns_follow_the_plant_state_order():
    """The names of ``state`` against MultibodyPlant's own state names."""
    from pydrake.systems.framework import DiagramBuilder

    from uam_drake.plant.uam_plant import AddUamPlant
    from uam_drake.scenario import LoadScenario

    parts = AddUamPlant(DiagramBuilder(), LoadScenario().station)
    drake = parts.plant.GetStateNames(parts.uam,
                                      add_model_instance_prefix=False)
    assert len(drake) == len(C.UAM_STATE)
    expected = {"base_link_q": "quat_WB.", "base_link_w": "w_WB_W.",
                "base_link_v": "v_WB_W."}
    for ours, theirs in zip(C.UAM_STATE, drake):
        if theirs.startswith("arm_joint_"):
            joint = theirs.split("_")[2]
            kind = "q_" if theirs.endswith("_q") else "qdot_"
            assert ours.startswith(f"{kind}{joint} "), (ours, theirs)
        elif theirs[:-1] in expected:
            assert ours.startswith(expected[theirs[:-1]] + theirs[-1]), (
                ours, theirs)
        else:   # base_link_x/y/z: the position
            assert ours.startswith(f"p_WB.{theirs[-1]} "), (ours, theirs)


def test_target_point_names():
    from uam_drake.vision.target import RigMarkerIds, RigPoints
    names = C.TargetPointNames(RigPoints())
    first = RigMarkerIds()[0]
    assert names[:4] == [f"m{first}.tl", f"m{first}.tr", f"m{first}.br",
                         f"m{first}.bl"]
    assert len(set(names)) == len(names) == len(RigPoints())
    assert C.TargetPointNames(np.zeros((3, 3))) == ["p_1", "p_2", "p_3"]
    assert C.TargetPointNames(np.zeros((2, 3)), 7) == ["m7.virtual_1",
                                                       "m7.virtual_2"]
    features, visibility = C.FeatureNames(["a", "b"])
    assert features == ["a.u [px]", "a.v [px]", "b.u [px]", "b.v [px]"]
    assert visibility == ["a seen [0/1]", "b seen [0/1]"]


def test_json_text_is_strict_json():
    """NaN and ±inf (which Python's json writes as bare NaN/Infinity, a
    syntax error for JavaScript's, Go's or Rust's parsers) become null,
    through dicts, lists, tuples, numpy scalars and arrays; finite values
    keep every digit."""
    import json

    from uam_drake.logfile import JsonText

    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    data = dict(nan=float("nan"), inf=float("inf"), x=0.1 + 0.2,
                f32=np.float32(np.nan), i=np.int64(3), b=np.bool_(True),
                array=np.array([1.5, np.nan, -np.inf]),
                nested=[{"t": (np.float64(-np.inf), 2)}], none=None,
                text="NaN")
    text = JsonText(data)
    assert text.endswith("}\n")
    assert json.loads(text, parse_constant=refuse) == dict(
        nan=None, inf=None, x=0.30000000000000004, f32=None, i=3, b=True,
        array=[1.5, None, None], nested=[{"t": [None, 2]}], none=None,
        text="NaN")
