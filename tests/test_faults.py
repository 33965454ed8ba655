"""Injected faults (the scenario's ``faults`` section, docs/faults.md):
each fault's configuration checks, the fault systems against what they
were asked for, and each fault's safe response on a short scripted
ground-truth mission (no precision hold), with the mission's safety: no
contact, finite commands, B outside the inflation radius."""

import math

import numpy as np
import pytest
import yaml
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from uam_drake.control import supervisor as sv
from uam_drake.control.attitude_gate import (
    angle_difference, gate_attitude, predicted_attitude)
from uam_drake.control.estimator import (
    FREEZE_ECHO_FRAMES, STATUS_OK, STATUS_REPEATED_FRAME, UibvsEstimator)
from uam_drake.control.supervisor import (
    HOLD, LAND, LANDED, SERVO, TAKEOFF, MissionState)
from uam_drake.control.supervisor_config import (
    MissionConfig, SuccessCriteria)
from uam_drake.geometry import quaternion_to_rotation, roll_pitch_yaw
from uam_drake.mission.diagram import MakeMissionDiagram, RunMission
from uam_drake.mission.outputs import FailureReasons
from uam_drake.scenario import (
    LoadScenario, ScenarioDirectory, ScenarioError)
from uam_drake.sensors.config import FaultConfig, FrameDropFault
from uam_drake.sensors.faults import (
    AttitudeSpikes, FeatureFaults, false_detection_pixels)
from uam_drake.sensors.ground_truth import observe_points
from uam_drake.vision.camera_knowledge import ControllerCamera
from uam_drake.vision.outliers import (
    OUTLIER_FLOOR, outlier_points, reprojection_residuals, screening_threshold)
from uam_drake.vision.self_calibration import pinhole_pixels
from uam_drake.vision.target import RigMarkerIds, RigPoints

PERIOD = 0.05


def scenario(faults=None, **sections):
    """The default mission on ground truth, no precision hold, with
    ``faults`` and the other sections' keys patched in."""
    data = yaml.safe_load((ScenarioDirectory() / "default.yaml").read_text())
    data["vision"]["feature_source"] = "ground_truth"
    data["station"]["render_camera"] = False
    data["mission"]["hold_duration"] = 0.0
    if faults:
        data["faults"] = faults
    for key, patch in sections.items():
        data.setdefault(key, {}).update(patch)
    return LoadScenario(text=yaml.safe_dump(data))


def check_safe(result, s):
    """No contact, finite commands, B outside r_I (an obstacle or none),
    landed."""
    summary = result.summary()
    assert summary["collisions"] == 0, summary["collision_events"]
    assert np.isfinite(result.base_command).all()
    assert np.isfinite(result.arm_command).all()
    assert summary["min_obstacle_distance"] >= (
        s.controller.safety.inflation_radius)
    assert result.phase[-1] == LANDED
    return summary


def window(result, start, duration):
    return (result.time >= start) & (result.time < start + duration)


# -- configuration -----------------------------------------------------------

def test_every_fault_is_off_by_default_and_builds_no_fault_system():
    s = scenario()
    assert s.faults == FaultConfig()
    names = {sys.get_name() for sys in
             MakeMissionDiagram(s).diagram.GetSystems()}
    assert not names & {"FeatureFaults", "OdometryGap", "AttitudeSpikes"}
    on = scenario({"frame_drops": {"start": 1.0, "duration": 1.0,
                                   "rate": 0.5},
                   "odometry_gap": {"start": 1.0, "duration": 1.0},
                   "attitude_spikes": {"start": 1.0, "duration": 1.0,
                                       "rate": 0.5}})
    station = MakeMissionDiagram(on).station
    names = {sys.get_name() for sys in
             MakeMissionDiagram(on).diagram.GetSystems()}
    assert "FeatureFaults" in names
    inner = {sys.get_name() for sys in station.GetSystems()}
    assert {"OdometryGap", "AttitudeSpikes"} <= inner


@pytest.mark.parametrize("faults, key", [
    ({"frame_drops": {"start": 1.0, "duration": 0.0, "rate": 0.2}},
     "faults.frame_drops.duration"),
    ({"frame_drops": {"start": 1.0, "duration": 1.0, "rate": 0.0}},
     "faults.frame_drops.rate"),
    ({"frame_drops": {"start": 1.0, "duration": 1.0, "rate": 1.5}},
     "faults.frame_drops.rate"),
    ({"frame_freeze": {"start": 0.0, "duration": -1.0}},
     "faults.frame_freeze.duration"),
    ({"frame_freeze": {"start": float("nan"), "duration": 1.0}},
     "faults.frame_freeze.start"),
    ({"hidden_markers": {"start": 1.0, "duration": 1.0, "ids": []}},
     "faults.hidden_markers.ids"),
    ({"hidden_markers": {"start": 1.0, "duration": 1.0, "ids": [1, 1]}},
     "faults.hidden_markers.ids"),
    ({"hidden_markers": {"start": 1.0, "duration": 1.0, "ids": [99]}},
     "faults.hidden_markers.ids"),
    ({"false_detection": {"start": 1.0, "duration": 1.0,
                          "marker_id": 42}},
     "faults.false_detection.marker_id"),
    ({"false_detection": {"kind": "mirror"}}, "faults.false_detection.kind"),
    ({"false_detection": {"pixels": 0.0}}, "faults.false_detection.pixels"),
    ({"odometry_gap": {"start": 2.0, "duration": 0.0}},
     "faults.odometry_gap.duration"),
    ({"attitude_spikes": {"start": 2.0, "duration": 1.0, "rate": 0.1,
                          "magnitude": 4.0}},
     "faults.attitude_spikes.magnitude"),
    ({"attitude_spikes": {"start": 2.0, "duration": 1.0, "rate": -0.1}},
     "faults.attitude_spikes.rate"),
    ({"odometry_gaps": {"start": 2.0}}, "faults.odometry_gaps"),
])
def test_a_bad_fault_is_refused_naming_its_key(faults, key):
    with pytest.raises(ScenarioError, match=f"'{key}'"):
        scenario(faults)


def test_marker_faults_need_the_rig_and_faults_are_not_deployed():
    from uam_drake.deploy.deploy import CheckDeployScenario
    hidden = {"hidden_markers": {"start": 1.0, "duration": 1.0, "ids": [1]}}
    with pytest.raises(ScenarioError, match="'faults.hidden_markers.ids'.*"
                       "target.kind"):
        scenario(hidden, target={"kind": "random"})
    with pytest.raises(ScenarioError, match="'faults.hidden_markers.ids'.*"
                       "planar_marker"):
        scenario(hidden, vision={"feature_source": "planar_marker"},
                 station={"render_camera": True})
    s = scenario(hidden)
    s.vision.feature_source = "rendered"
    with pytest.raises(ScenarioError, match="'faults.hidden_markers.start'"):
        CheckDeployScenario(s)
    s.faults.hidden_markers.start = -1.0
    CheckDeployScenario(s)


# -- the fault systems ------------------------------------------------------

def _feature_faults(config, n=36):
    p_T = RigPoints()[:n]
    marker_points = {m: [4 * i + k for k in range(4)]
                     for i, m in enumerate(RigMarkerIds())}
    system = FeatureFaults(p_T, config, marker_points=marker_points,
                           width=640, height=480, period=PERIOD,
                           offset=0.0015, seed=5)
    return system, system.CreateDefaultContext()


def _tick(system, context, t, uv, visible):
    context.SetTime(t)
    system.GetInputPort("features").FixValue(context, uv.reshape(-1))
    system.GetInputPort("visibility").FixValue(context,
                                               visible.astype(float))
    system.GetInputPort("features_valid").FixValue(context, [1.0])
    values = system.AllocateDiscreteVariables()
    system.CalcForcedDiscreteVariableUpdate(context, values)
    context.SetDiscreteState(values)
    return (system.GetOutputPort("features").Eval(context).reshape(-1, 2),
            system.GetOutputPort("visibility").Eval(context) > 0.5,
            system.GetOutputPort("features_valid").Eval(context)[0])


def test_dropped_frames_repeat_the_previous_frame_at_the_asked_rate():
    config = FaultConfig(frame_drops=FrameDropFault(start=1.0, duration=50.0,
                                                    rate=0.3))
    system, context = _feature_faults(config)
    rng = np.random.default_rng(0)
    visible = np.ones(36, dtype=bool)
    dropped, frames, previous = 0, 0, None
    for k in range(1200):
        t = k * PERIOD + 0.0015
        uv = rng.uniform(0, 400, (36, 2))
        out, _, _ = _tick(system, context, t, uv, visible)
        if 1.0 <= t < 51.0:
            frames += 1
            if not np.array_equal(out, uv):
                assert np.array_equal(out, previous)     # the frame again
                dropped += 1
        else:
            assert np.array_equal(out, uv)
        previous = out
    # 1000 frames at p = 0.3: the count within 4 binomial σ (14.5).
    assert frames == 1000
    assert abs(dropped - 300) < 4 * math.sqrt(1000 * 0.3 * 0.7)


def test_hidden_markers_and_false_detections_change_only_their_points():
    config = FaultConfig()
    config.hidden_markers.start, config.hidden_markers.duration = 0.0, 1.0
    config.hidden_markers.ids = [0, 1, 2]
    system, context = _feature_faults(config)
    uv = np.random.default_rng(1).uniform(50, 400, (36, 2))
    visible = np.ones(36, dtype=bool)
    out, seen, valid = _tick(system, context, 0.5, uv, visible)
    assert not seen[:12].any() and seen[12:].all() and valid == 1.0
    assert np.array_equal(out[12:], uv[12:]) and not out[:12].any()
    # Markers 0-5 (the two front faces) hidden leaves the top face: one
    # plane, still a usable set; hiding two of its markers too leaves
    # four corners, too few.
    config.hidden_markers.ids = [0, 1, 2, 3, 4, 5]
    system, context = _feature_faults(config)
    assert _tick(system, context, 0.5, uv, visible)[2] == 1.0
    config.hidden_markers.ids = [0, 1, 2, 3, 4, 5, 7, 8]
    system, context = _feature_faults(config)
    assert _tick(system, context, 0.5, uv, visible)[2] == 0.0
    points = np.arange(8, 12)
    fault = config.false_detection
    fault.pixels = 25.0
    shifted, seen = false_detection_pixels(uv, visible, points, fault,
                                           640, 480, seed=5)
    moved = shifted[points] - uv[points]
    assert np.allclose(np.linalg.norm(moved, axis=1), 25.0)
    assert np.allclose(moved, moved[0])              # one direction
    assert np.array_equal(np.delete(shifted, points, 0),
                          np.delete(uv, points, 0))
    fault.kind = "phantom"
    visible[points] = False
    phantom, seen = false_detection_pixels(uv, visible, points, fault,
                                           640, 480, seed=5)
    assert seen[points].all()
    square = phantom[points]
    sides = np.linalg.norm(np.roll(square, -1, axis=0) - square, axis=1)
    assert np.allclose(sides, 25.0)
    # Top-left, top-right, bottom-right, bottom-left (v down).
    assert square[1, 0] > square[0, 0] and square[2, 1] > square[1, 1]


def test_the_attitude_gate_passes_readings_the_gyro_explains_only():
    # The prediction against the rotation itself: R(t + dt) = R exp(ω dt).
    rpy = np.array([0.1, -0.2, 3.1])
    w_B = np.array([0.4, -0.3, 0.8])
    dt = 1e-3
    turn = RotationMatrix(AngleAxis(np.linalg.norm(w_B) * dt,
                                    w_B / np.linalg.norm(w_B)))
    truth = RollPitchYaw(RollPitchYaw(rpy).ToRotationMatrix().multiply(
        turn)).vector()
    predicted = predicted_attitude(rpy, w_B, dt)
    assert np.abs(angle_difference(predicted, truth)).max() < 1e-6
    assert np.abs(angle_difference(predicted, rpy)).max() > 5e-4
    # Across ±π in yaw the difference wraps.
    reading = np.array([0.1, -0.2, -3.14])
    taken, ok = gate_attitude(reading, [0.1, -0.2, 3.14], 0, 0.05, 10)
    assert ok and np.array_equal(taken, reading)
    spiked = np.array([0.4, -0.2, 3.1])
    used, ok = gate_attitude(spiked, rpy, 0, 0.05, 10)
    assert not ok and np.array_equal(used, rpy)
    assert gate_attitude(spiked, rpy, 10, 0.05, 10)[1]      # resync
    assert not gate_attitude([np.nan, 0, 0], rpy, 99, 0.05, 10)[1]


def test_outlier_points_condemn_the_worst_group_only():
    r = np.array([0.4, 0.6, 0.5, 0.7, 30.0, 28.0, 0.5, 9.0])
    assert outlier_points(r, 10.0).tolist() == [False] * 4 + [True] * 2 \
        + [False] * 2
    assert not outlier_points(r, 0.0).any()
    assert not outlier_points(np.full(8, 12.0), 10.0).any()
    p_C = np.array([[0.1, 0.0, 1.0], [0.0, 0.0, -1.0]])
    uv = np.array([[400.0, 240.0], [0.0, 0.0]])
    residuals = reprojection_residuals(p_C, uv, 800.0, (320.0, 240.0))
    assert residuals[0] == pytest.approx(0.0) and residuals[1] == np.inf


def _rig_estimator(s):
    """The scenario's UibvsEstimator on the rig (markers as point groups)
    and a context of it."""
    system = UibvsEstimator(RigPoints(), ControllerCamera(
        s.camera, s.servo.intrinsics), s.servo, period=PERIOD,
        point_groups=np.arange(36) // 4)
    return system, system.CreateDefaultContext()


def _step(system, context, uv, visible):
    """One estimator update on the frame (uv, visible); its status."""
    system.get_features_input_port().FixValue(context, uv.reshape(-1))
    system.get_visibility_input_port().FixValue(context,
                                                visible.astype(float))
    system.get_features_valid_input_port().FixValue(context, [1.0])
    values = system.AllocateDiscreteVariables()
    system.CalcForcedDiscreteVariableUpdate(context, values)
    context.SetDiscreteState(values)
    return system.GetOutputPort("status").Eval(context)[0]


def _estimate(s, uv, visible, threshold=None):
    if threshold is not None:
        s.servo.outlier_threshold = threshold
    system, context = _rig_estimator(s)
    status = _step(system, context, uv, visible)
    c_C = system.GetOutputPort("control_points_C").Eval(context)
    return status, c_C


def test_an_unchanged_frame_is_frozen_after_motion_and_an_echo_after_a_hold():
    """The same frame again, bit for bit: used as it is for the first
    FREEZE_ECHO_FRAMES - 1 updates after a zero twist (a camera told to
    stop shows the same image), then frozen: a zero twist and
    STATUS_REPEATED_FRAME, latched while the frame stays the same though
    the held twist is zero; a new frame ends it."""
    s = scenario()
    system, context = _rig_estimator(s)
    uv, visible = _rig_view(s)

    def step(frame):
        return (_step(system, context, frame, visible),
                system.GetOutputPort("camera_twist").Eval(context).copy())

    statuses = []
    for _ in range(FREEZE_ECHO_FRAMES + 3):
        status, twist = step(uv)
        statuses.append(status)
        assert twist.any() == (status == STATUS_OK)
    assert statuses == [STATUS_OK] * FREEZE_ECHO_FRAMES \
        + [STATUS_REPEATED_FRAME] * 3
    moved = uv + 0.5
    assert step(moved)[0] == STATUS_OK
    # Unchanged again right after motion resumed: one commanding update
    # only, so an echo, used.
    assert step(moved)[0] == STATUS_OK


@pytest.mark.parametrize("kind", ["shift", "phantom"])
def test_a_false_detection_is_left_out_of_the_estimate(kind):
    """The frame with one marker detected wrongly gives the estimate of
    the frame without that marker (the screening found it); unscreened,
    the same frame gives another estimate (or none)."""
    s = scenario()
    X_WT = s.station.target_pose.ToRigidTransform()
    X_TC = RigidTransform(RollPitchYaw(np.deg2rad([-150, 25, 40])),
                          [0.45, -0.05, 0.7])
    X_CT = X_TC.inverse()
    del X_WT
    p_C = X_CT.multiply(RigPoints().T).T
    uv, visible, valid = observe_points(p_C, s.camera.focal_length, s.camera,
                                        0.3, np.random.default_rng(2))
    assert valid and visible.sum() >= 24
    marker = np.flatnonzero(visible)[0] // 4
    points = np.arange(4 * marker, 4 * marker + 4)
    fault = FaultConfig().false_detection
    fault.kind, fault.pixels = kind, 40.0
    bad, bad_visible = false_detection_pixels(uv, visible, points, fault,
                                              s.camera.width,
                                              s.camera.height, seed=3)
    without = visible.copy()
    without[points] = False
    status, reference = _estimate(scenario(), uv, without)
    assert status == STATUS_OK
    status, screened = _estimate(scenario(), bad, bad_visible)
    assert status == STATUS_OK
    assert np.allclose(screened, reference, atol=1e-9)
    status, unscreened = _estimate(scenario(), bad, bad_visible, 0.0)
    assert status != STATUS_OK or np.abs(
        unscreened - reference).max() > 1e-3


def _rig_view(s, rpy_deg=(-150, 25, 40), p=(0.45, -0.05, 0.7)):
    X_TC = RigidTransform(RollPitchYaw(np.deg2rad(rpy_deg)), list(p))
    p_C = X_TC.inverse().multiply(RigPoints().T).T
    uv, visible, valid = observe_points(p_C, s.camera.focal_length, s.camera,
                                        0.3, np.random.default_rng(2))
    assert valid and visible.sum() >= 24
    return uv, visible


@pytest.mark.parametrize("k1, nth, pixels, seed", [(-0.2, 0, 40.0, 3),
                                                   (0.0, 2, 80.0, 5)])
def test_a_phantom_that_spoils_the_lens_fit_is_left_out(k1, nth, pixels,
                                                        seed):
    """Through the lens model with the lens estimated, a phantom can pull
    pose, α and distortion so far that every residual is large and none
    stands out: that fit is refused (its median residual is over the
    threshold), and the frame gives the estimate without the phantom."""
    def lens_scenario():
        s = scenario(servo={"intrinsics": "estimate"})
        s.camera.distortion = [k1, 0.0, 0.0, 0.0, 0.0]
        return s
    s = lens_scenario()
    uv, visible = _rig_view(s)
    marker = np.unique(np.flatnonzero(visible) // 4)[nth]
    points = np.arange(4 * marker, 4 * marker + 4)
    fault = FaultConfig().false_detection
    fault.kind, fault.pixels = "phantom", pixels
    bad, bad_visible = false_detection_pixels(uv, visible, points, fault,
                                              s.camera.width,
                                              s.camera.height, seed=seed)
    _assert_screened_as_without(lens_scenario, uv, visible, bad,
                                bad_visible, points)


def _assert_screened_as_without(make_scenario, uv, visible, bad,
                                bad_visible, points):
    """The estimate from the false detection ``bad`` equals the estimate
    from the true view without the detection's ``points``."""
    without = visible.copy()
    without[points] = False
    status, reference = _estimate(make_scenario(), uv, without)
    assert status == STATUS_OK
    status, screened = _estimate(make_scenario(), bad, bad_visible)
    assert status == STATUS_OK
    assert np.allclose(screened, reference, atol=1e-9)


@pytest.mark.parametrize("intrinsics", ["estimate", "known"])
def test_a_quad_off_by_pixels_is_screened_against_the_measured_noise(
        intrinsics):
    """One corner of a marker 5 px off on corners steady to 0.3 px: under
    the fixed 10 px bound, but 17 times the noise the lens filter measures.
    With the lens estimated the detection is left out (the estimate of the
    view without it); without a measured noise (known intrinsics, or the
    noise factor 0) the fixed bound lets it through and it moves the
    estimate."""
    def make(noise_factor=None):
        s = scenario(servo={"intrinsics": intrinsics})
        s.camera.distortion = [-0.2, 0.05, 0.0, 0.0, 0.0]
        s.servo.lens.initial_pixel_std = 0.3
        if noise_factor is not None:
            s.servo.outlier_noise_factor = noise_factor
        return s
    s = make()
    uv, visible = _rig_view(s)
    marker = np.unique(np.flatnonzero(visible) // 4)[1]
    points = np.arange(4 * marker, 4 * marker + 4)
    assert visible[points].all()
    bad = uv.copy()
    bad[points[2]] += [3.0, -4.0]
    without = visible.copy()
    without[points] = False
    status, reference = _estimate(make(), uv, without)
    assert status == STATUS_OK
    status, fixed = _estimate(make(0.0), bad, visible)
    assert status == STATUS_OK
    assert np.abs(fixed - reference).max() > 1e-4
    if intrinsics == "estimate":
        _assert_screened_as_without(make, uv, visible, bad, visible, points)
    else:
        status, estimate = _estimate(make(), bad, visible)
        assert status == STATUS_OK
        assert np.allclose(estimate, fixed, atol=1e-12)


def test_screening_threshold_follows_the_measured_noise():
    assert screening_threshold(10.0, None, 10.0) == 10.0
    assert screening_threshold(10.0, 0.3, 10.0) == pytest.approx(3.0)
    assert screening_threshold(10.0, 0.05, 10.0) == OUTLIER_FLOOR
    assert screening_threshold(10.0, 2.0, 10.0) == 10.0
    assert screening_threshold(10.0, 0.3, 0.0) == 10.0
    assert screening_threshold(0.0, 0.3, 10.0) == 0.0


def test_a_detection_beyond_the_lens_fold_is_left_out():
    """A wide lens with strong barrel distortion images nothing beyond a
    radius (its fold); a false detection with three corners there and one
    elsewhere is fitted without the three (they have no pinhole pixel) and
    screened out by the fourth's residual: the estimate without it."""
    def wide():
        s = scenario(servo={"intrinsics": "known"})
        s.camera.distortion = [-0.4, 0.0, 0.0, 0.0, 0.0]
        s.camera.focal_length = 450.0
        return s
    s = wide()
    uv, visible = _rig_view(s)
    marker = np.flatnonzero(visible)[0] // 4
    points = np.arange(4 * marker, 4 * marker + 4)
    bad = uv.copy()
    bad[points] = [[590.0, 440.0], [630.0, 440.0], [630.0, 475.0],
                   [300.0, 200.0]]
    lens = np.r_[s.camera.principal_point, s.camera.distortion]
    assert np.isnan(pinhole_pixels(bad[points[:3]], 450.0, lens)).all()
    _assert_screened_as_without(wide, uv, visible, bad, visible, points)


def test_blind_steps_hover_then_land_where_the_vehicle_is():
    """mission_step with an unchanged odometry reading: the phase waits
    once odometry_timeout has passed, lands (aborted) after lost_timeout
    more, skips the return, and descends for the last known height at the
    landing speed plus TOUCHDOWN_TIME."""
    config = MissionConfig(waypoints=[[1.0, 0.0, 1.0]], lost_timeout=1.0)
    p = np.array([0.5, 0.2, 1.2])
    s = MissionState(phase=sv.APPROACH, start_z=0.2, last_z=1.2)
    step = dict(t=0.0, p_WB=p, rpy=np.zeros(3), servo_ok=False,
                camera_error=None, controller_ok=True, config=config,
                criteria=SuccessCriteria(), period=PERIOD,
                odometry_fresh=False)
    times = []
    for k in range(200):
        s = sv.mission_step(s, **step)
        times.append((k + 1) * PERIOD)
        blind = sv.odometry_lost(s, p, config)
        assert blind == (s.blind_time >= config.odometry_timeout - 1e-9)
        if s.phase == LAND:
            break
    assert s.aborted and s.blind_landing
    assert times[-1] == pytest.approx(config.lost_timeout, abs=PERIOD + 1e-9)
    assert not sv.blind_command(s, np.zeros(3), config).any()   # stowing
    s = sv.mission_step(s, **step)                         # arm stowed
    assert s.land_stage == sv.DESCEND and (s.hold_x, s.hold_y) == (0.5, 0.2)
    assert sv.blind_command(s, np.zeros(3), config)[2] == -0.3
    descent = 0
    while s.phase == LAND:
        s = sv.mission_step(s, **step)
        descent += 1
    assert s.phase == LANDED
    assert descent * PERIOD == pytest.approx(1.0 / 0.3 + sv.TOUCHDOWN_TIME,
                                             abs=PERIOD + 1e-9)
    # On the ground before lift-off an unchanged reading is no gap.
    ground = MissionState(phase=TAKEOFF, start_z=0.2, blind_time=5.0)
    assert not sv.odometry_lost(ground, [0.0, 0.0, 0.2], config)


# -- the safe responses on missions --------------------------------------

def test_a_frozen_camera_holds_and_the_servo_resumes():
    s = scenario({"frame_freeze": {"start": 7.0, "duration": 2.0}})
    result = RunMission(s)
    summary = check_safe(result, s)
    assert summary["success"], summary
    frozen = window(result, 7.0 + PERIOD, 2.0 - PERIOD)
    # The estimator saw the repeated frames and the supervisor held.
    assert (result.status[frozen] == STATUS_REPEATED_FRAME).all()
    held = result.phase == HOLD
    assert abs(held.sum() * PERIOD - 2.0) <= 0.1
    assert (result.phase[frozen] == HOLD).all()
    p = result.state[held, 4:7]
    assert np.linalg.norm(p - p[0], axis=1).max() < 0.05
    assert (result.phase[result.time > 9.2] == SERVO).any()


def test_dropped_frames_cost_time_but_the_servo_goes_on():
    s = scenario({"frame_drops": {"start": 5.0, "duration": 8.0,
                                  "rate": 0.3}})
    result = RunMission(s)
    summary = check_safe(result, s)
    assert summary["success"], summary
    drops = window(result, 5.0, 8.0) & np.isin(result.phase, (SERVO, HOLD))
    repeated = result.status == STATUS_REPEATED_FRAME
    ok = result.status == STATUS_OK
    # A dropped frame after FREEZE_ECHO_FRAMES updates that commanded
    # motion is found (a frame of hold each, and there were many); one
    # sooner after a hold is used, or continues a drop already found.
    after_motion = np.zeros_like(ok)
    after_motion[FREEZE_ECHO_FRAMES:] = np.all(
        [ok[FREEZE_ECHO_FRAMES - j - 1:len(ok) - j - 1]
         for j in range(FREEZE_ECHO_FRAMES)], axis=0)
    continued = np.r_[False, repeated[:-1]]
    assert not (repeated & ~after_motion & ~continued).any()
    assert repeated[drops & after_motion].mean() == pytest.approx(
        0.3, abs=0.12)
    assert not (repeated & ~window(result, 5.0, 8.1)).any()
    assert (result.phase[drops & repeated] == HOLD).all()


def test_hidden_markers_are_servoed_around():
    s = scenario({"hidden_markers": {"start": 6.0, "duration": 3.0,
                                     "ids": [0, 1, 2, 3]}})
    result = RunMission(s)
    summary = check_safe(result, s)
    assert summary["success"], summary
    before = window(result, 5.5, 0.5)
    during = window(result, 6.0 + PERIOD, 3.0 - PERIOD)
    assert result.visibility[before][:, :16].any()     # they were seen
    assert not result.visibility[during][:, :16].any()
    assert (result.status[during] == STATUS_OK).all()
    assert not (result.phase == HOLD).any()


def test_a_phantom_marker_is_ignored():
    s = scenario({"false_detection": {"start": 6.0, "duration": 3.0,
                                      "marker_id": 8, "kind": "phantom",
                                      "pixels": 60.0}})
    result = RunMission(s)
    summary = check_safe(result, s)
    assert summary["success"], summary
    during = window(result, 6.0 + PERIOD, 3.0 - PERIOD)
    assert result.visibility[during][:, 32:].all()     # reported
    assert (result.status[during] == STATUS_OK).all()
    assert not (result.phase == HOLD).any()


def test_an_odometry_gap_in_the_climb_hovers_and_the_mission_resumes():
    s = scenario({"odometry_gap": {"start": 2.0, "duration": 1.5}})
    result = RunMission(s)
    summary = check_safe(result, s)
    assert summary["success"], summary
    gap = window(result, 2.0, 1.5)
    z = result.state[:, 6]
    # Without the hover the climb would run on at the cruise speed (0.4
    # m/s: 0.6 m over the gap); it stops within the odometry timeout.
    assert z[gap].max() - z[gap][0] < 0.15
    blind = result.mission_state[:, MissionState.FIELDS.index("blind_time")]
    # Unchanged from the last sample before the gap to the last in it.
    assert 1.5 - 2 * PERIOD - 1e-9 <= blind[gap].max() <= 1.5
    assert (result.phase[gap] == TAKEOFF).all()


def test_a_long_odometry_gap_lands_where_it_is_clear_of_rig_and_pole():
    from uam_drake.analysis.sweep import _pole
    s = scenario({"odometry_gap": {"start": 7.0, "duration": 100.0}},
                 mission={"lost_timeout": 2.0})
    s.station.obstacles = [_pole([0.7, -0.75])]
    result = RunMission(s, duration=30.0)
    summary = check_safe(result, s)
    assert summary["aborted"] and not summary["success"]
    final = MissionState.from_vector(result.mission_state[-1])
    assert final.blind_landing
    assert any("odometry" in r for r in FailureReasons(result, s, summary))
    # Down where the gap began (the horizontal drift of the hover and the
    # descent under 10 cm), on the ground, the arm stowed, off the rig.
    p_gap = result.state[np.searchsorted(result.time, 7.0), 4:7]
    p_end = result.state[-1, 4:7]
    assert np.linalg.norm(p_end[:2] - p_gap[:2]) < 0.10
    assert p_end[2] == pytest.approx(result.state[0, 6], abs=0.02)
    X_WT = s.station.target_pose.ToRigidTransform()
    rig = X_WT.multiply(RigPoints().T).T
    assert np.linalg.norm(rig[:, :2] - p_end[:2], axis=1).min() > 0.3
    assert np.abs(result.state[-1, 7:13] - result.state[0, 7:13]).max() \
        < 0.03
    landing = result.phase == LAND
    assert summary["min_obstacle_distance"] < 1.0          # it was near
    assert result.obstacle_distance[landing].min() >= (
        s.controller.safety.inflation_radius)


def test_attitude_spikes_never_reach_the_controller():
    s = scenario({"attitude_spikes": {"start": 5.0, "duration": 6.0,
                                      "rate": 0.3, "magnitude": 0.3}})
    result = RunMission(s)
    summary = check_safe(result, s)
    assert summary["success"], summary
    spikes = AttitudeSpikes(s.faults.attitude_spikes, period=PERIOD,
                            seed=s.seed)
    drawn = [np.linalg.norm(spikes.spike(k * PERIOD)) > 0
             for k in range(int(round(5.0 / PERIOD)),
                            int(round(11.0 / PERIOD)))]
    assert 0.2 < np.mean(drawn) < 0.4
    truth = np.array([roll_pitch_yaw(quaternion_to_rotation(x[0:4]))
                      for x in result.state])
    error = np.abs(angle_difference(result.attitude, truth)).max(axis=1)
    assert error.max() < s.mission.attitude_tolerance
