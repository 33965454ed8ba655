"""Pure functions of the autopilot link: mode decoding, set-points, the
state machine."""

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware import mavlink_link as ml

from hardware.fakes import (
    ARMED, CUSTOM, PX4_OFFBOARD, PX4_POSCTL, _run_machine, link_config)


def test_mode_decoding():
    assert ml.decode_mode("px4", (6 << 16) | (2 << 24)) == (6, 2)
    assert ml.in_control_mode("px4", CUSTOM | ARMED, PX4_OFFBOARD)
    assert not ml.in_control_mode("px4", CUSTOM, PX4_POSCTL)
    assert not ml.in_control_mode("px4", 0, PX4_OFFBOARD)
    assert ml.decode_mode("ardupilot", 4) == (4, 0)
    assert ml.in_control_mode("ardupilot", CUSTOM, 4)
    assert not ml.in_control_mode("ardupilot", CUSTOM, 5)   # LOITER
    assert ml.set_mode_params("px4") == (1.0, 6.0, 0.0)
    assert ml.set_mode_params("ardupilot") == (1.0, 4.0, 0.0)
    assert ml.is_armed(ARMED) and not ml.is_armed(CUSTOM)




def test_px4_sequence_streams_before_switching_then_arms():
    config = link_config(preflight_stream=1.5)
    fresh = lambda t: dict(heartbeat_time=t, attitude_time=t,
                           streams_ok=True)
    script = [(0.0, dict(heartbeat_time=0.0, attitude_time=None)),
              (0.1, fresh(0.1)), (1.0, fresh(1.0)), (1.59, fresh(1.59)),
              (1.61, fresh(1.61)), (1.7, fresh(1.7)),
              (2.62, fresh(2.62)),                              # retried
              (2.7, dict(fresh(2.7), in_mode=True, custom_mode=PX4_OFFBOARD)),
              (2.8, dict(fresh(2.8), in_mode=True, armed=True))]
    out, state = _run_machine(config, script)
    phases = [p for _, p, _ in out]
    assert phases[:2] == [ml.CONNECTING, ml.PREFLIGHT]
    # No mode request before 1.5 s of streaming (preflight began at 0.1 s).
    assert all(ml.SET_MODE not in a for t, _, a in out if t < 1.6)
    assert out[4][1] == ml.ENGAGING and out[4][2] == [ml.SET_MODE]
    assert out[5][2] == []                      # not before COMMAND_RETRY
    assert out[6][2] == [ml.SET_MODE]
    assert out[7][2] == [ml.ARM]                # offboard → arm
    assert state.phase == ml.ENGAGED


def test_ardupilot_sequence_guided_arm_takeoff_then_handover():
    config = link_config(autopilot="ardupilot")
    f = lambda t, **kw: dict(heartbeat_time=t, attitude_time=t,
                             streams_ok=True, **kw)
    script = [(0.0, f(0.0)), (1.1, f(1.1)),
              (1.2, f(1.2, in_mode=True)),
              (1.3, f(1.3, in_mode=True, armed=True)),
              (1.4, f(1.4, in_mode=True, armed=True,
                      takeoff_result=mavlink.MAV_RESULT_ACCEPTED)),
              (2.0, f(2.0, in_mode=True, armed=True, takeoff_result=0,
                      climbed=0.5)),
              (3.0, f(3.0, in_mode=True, armed=True, takeoff_result=0,
                      climbed=0.85))]
    out, state = _run_machine(config, script, takeoff_altitude=1.0)
    assert out[1][1] == ml.ENGAGING and out[1][2] == [ml.SET_MODE]
    assert out[2][2] == [ml.ARM]
    assert out[3][2] == [ml.TAKEOFF]
    assert out[4][1] == ml.ENGAGING
    # From the take-off request on nothing is streamed (any set-point,
    # zero too, would cancel it), not even in the tick of the request
    # before its ACK.
    states = []
    s = ml.LinkState()
    for now, kwargs in script:
        s, _ = ml.link_step(s, ml.LinkObservation(now=now, **kwargs), config)
        states.append(s)
    assert states[2].streaming
    assert not states[3].streaming and not states[4].streaming
    assert not states[5].streaming
    assert states[6].phase == ml.ENGAGED and states[6].streaming
    assert state.phase == ml.ENGAGED


def test_mode_taken_away_disengages_for_good():
    config = link_config()
    f = lambda t, **kw: dict(heartbeat_time=t, attitude_time=t,
                             streams_ok=True, **kw)
    state = ml.LinkState(phase=ml.ENGAGED, established=True)
    state, actions = ml.link_step(state, ml.LinkObservation(
        now=1.0, **f(1.0, armed=True, in_mode=False,
                      custom_mode=PX4_POSCTL)), config)
    assert state.phase == ml.DISENGAGED and "main 3" in state.reason
    for t in np.arange(1.1, 20.0, 0.5):   # back in offboard: no re-engage
        state, actions = ml.link_step(state, ml.LinkObservation(
            now=t, **f(t, armed=True, in_mode=True)), config)
        assert state.phase == ml.DISENGAGED
        assert not {ml.SET_MODE, ml.ARM, ml.TAKEOFF} & set(actions)


def test_pilot_overriding_while_engaging_disengages_without_fighting():
    """ArduPilot: GUIDED and armed seen, take-off accepted; the pilot
    switches mode (then disarms): the link disengages at once and never
    re-requests the mode or arming."""
    config = link_config(autopilot="ardupilot")
    f = lambda t, **kw: dict(heartbeat_time=t, attitude_time=t,
                             streams_ok=True, **kw)
    accepted = dict(takeoff_result=mavlink.MAV_RESULT_ACCEPTED)
    script = [(0.0, f(0.0)), (1.1, f(1.1)),
              (1.2, f(1.2, in_mode=True)),
              (1.3, f(1.3, in_mode=True, armed=True)),
              (1.4, f(1.4, in_mode=True, armed=True, **accepted)),
              (4.0, f(4.0, in_mode=False, armed=True, **accepted)),
              (5.1, f(5.1, in_mode=False, armed=True, **accepted)),
              (6.2, f(6.2, in_mode=False, armed=False, **accepted))]
    out, state = _run_machine(config, script, takeoff_altitude=1.0)
    assert out[4][1] == ml.ENGAGING
    assert out[5][1] == ml.DISENGAGED and "while engaging" in state.reason
    assert all(not {ml.SET_MODE, ml.ARM, ml.TAKEOFF} & set(a)
               for _, _, a in out[5:])
    # Disarmed after arming was seen (mode still ours): disengaged too.
    script = [(0.0, f(0.0)), (1.1, f(1.1)),
              (1.2, f(1.2, in_mode=True)),
              (1.3, f(1.3, in_mode=True, armed=True)),
              (1.4, f(1.4, in_mode=True, armed=False))]
    out, state = _run_machine(config, script, takeoff_altitude=1.0)
    assert state.phase == ml.DISENGAGED and "disarmed" in state.reason
    assert ml.ARM not in out[-1][2]


def test_slow_ardupilot_takeoff_is_timed_from_its_acceptance():
    config = link_config(autopilot="ardupilot")
    f = lambda t, **kw: dict(heartbeat_time=t, attitude_time=t,
                             streams_ok=True, **kw)
    flying = dict(in_mode=True, armed=True,
                  takeoff_result=mavlink.MAV_RESULT_ACCEPTED)
    script = [(0.0, f(0.0)), (1.1, f(1.1)), (1.2, f(1.2, in_mode=True)),
              (1.3, f(1.3, in_mode=True, armed=True)),
              (1.4, f(1.4, **flying)),
              (17.5, f(17.5, climbed=0.5, **flying))]
    out, state = _run_machine(config, script, takeoff_altitude=1.0)
    # Past ENGAGE_TIMEOUT from the start of engaging, but within the
    # take-off's own timeout: still climbing, not failed.
    assert 17.5 - out[1][0] > ml.ENGAGE_TIMEOUT
    assert state.phase == ml.ENGAGING and state.takeoff_accepted_time == 1.4


def test_health_loss_fails_the_link_for_good():
    config = link_config()
    state = ml.LinkState(phase=ml.ENGAGED, established=True)
    ok = dict(armed=True, in_mode=True, streams_ok=True)
    state, _ = ml.link_step(state, ml.LinkObservation(
        now=10.0, heartbeat_time=7.1, attitude_time=10.0, **ok), config)
    assert state.phase == ml.ENGAGED
    state, _ = ml.link_step(state, ml.LinkObservation(
        now=10.0, heartbeat_time=6.9, attitude_time=10.0, **ok), config)
    assert state.phase == ml.FAILED and "heartbeat" in state.reason
    state, actions = ml.link_step(state, ml.LinkObservation(
        now=11.0, heartbeat_time=11.0, attitude_time=11.0, **ok), config)
    assert state.phase == ml.FAILED and actions == []
    state, _ = ml.link_step(ml.LinkState(phase=ml.ENGAGED, established=True),
                            ml.LinkObservation(now=5.0, heartbeat_time=5.0,
                                               attitude_time=4.7, **ok),
                            config)
    assert state.phase == ml.FAILED and "ATTITUDE" in state.reason


def test_heartbeat_limit_grows_with_the_measured_loss():
    """The limit is (n + 1/2) s with n the shortest run of lost heartbeats
    whose chance lossⁿ is at most 1e-4, between heartbeat_timeout and
    heartbeat_timeout_max (values by hand: 0.2⁵ = 3.2e-4 > 1e-4 ≥ 0.2⁶ =
    6.4e-5; 0.1⁴ = 1e-4 exactly; 0.05³ = 1.25e-4 > 0.05⁴; 0.03² = 9e-4 >
    0.03³ = 2.7e-5; 0.01² = 1e-4; 0.4¹⁰ = 1.05e-4 > 1e-4)."""
    config = link_config()                  # 3 s, at most 10 s
    for loss, limit in ((0.0, 3.0), (float("nan"), 3.0), (0.006, 3.0),
                        (0.01, 3.0), (0.03, 3.5), (0.05, 4.5), (0.1, 4.5),
                        (0.15, 5.5), (0.2, 6.5), (0.3, 8.5), (0.4, 10.0),
                        (0.9, 10.0), (1.0, 10.0)):
        assert ml.heartbeat_limit(config, loss) == limit, loss
    # A longer base timeout is kept; a maximum under it is the base.
    assert ml.heartbeat_limit(link_config(heartbeat_timeout=6.0), 0.2) == 6.5
    assert ml.heartbeat_limit(link_config(heartbeat_timeout=7.0), 0.2) == 7.0
    assert ml.heartbeat_limit(link_config(heartbeat_timeout=12.0), 0.5) == \
        12.0
    # The state machine fails the link past the limit at the observed loss.
    ok = dict(armed=True, in_mode=True, streams_ok=True, attitude_time=10.0)
    engaged = ml.LinkState(phase=ml.ENGAGED, established=True)
    for loss, beat, phase in ((0.0, 6.9, ml.FAILED), (0.2, 6.9, ml.ENGAGED),
                              (0.2, 3.6, ml.ENGAGED), (0.2, 3.4, ml.FAILED)):
        state, _ = ml.link_step(engaged, ml.LinkObservation(
            now=10.0, heartbeat_time=beat, message_loss=loss, **ok), config)
        assert state.phase == phase, (loss, beat, state.reason)
    assert "6.5 s at 20 % message loss" in state.reason


def test_sequence_loss_counts_the_gaps_of_the_sequence_number():
    from uam_drake.hardware.mavlink_loss import SequenceLoss
    counter = SequenceLoss(window=10.0)
    assert counter.loss(0.0) == 0.0
    # 250 … 255, 0 … 3 (the 8-bit number wraps): nothing lost.
    for k, seq in enumerate(list(range(250, 256)) + list(range(4))):
        counter.add(seq, 0.1 * k)
    assert counter.loss(1.0) == 0.0 and counter.received == 10
    # 4, 5 lost; 6 arrives, then 9 (7, 8 lost): 4 of 4 + 12 sent.
    counter.add(6, 1.1)
    counter.add(9, 1.2)
    assert counter.lost == 4 and counter.loss(1.3) == pytest.approx(4 / 16)
    # 8 arrives late (overtaken by 9): one of the gap found.
    counter.add(8, 1.3)
    assert counter.lost == 3 and counter.loss(1.4) == pytest.approx(3 / 16)
    # 9 again (the same number: no new message) changes nothing.
    counter.add(9, 1.4)
    assert counter.received == 13
    # The window forgets what is older than 10 s: 10 (at 12.5 s) alone.
    counter.add(10, 12.5)
    assert counter.loss(12.5) == 0.0
    assert counter.total_loss == pytest.approx(3 / 17)


def test_setpoint_is_velocity_and_yaw_rate_in_the_heading_frame():
    assert ml.TYPE_MASK_VELOCITY_YAW_RATE == 1479 == (
        0b111 | 0b111 << 6 | 1 << 10)
    assert ml.FRAME == 8
    # Level, heading 30° (NED yaw): body FLU (1, 0.5, 0.2), ω_z 0.3 →
    # heading-frame FRD (1, −0.5, −0.2), yaw rate −0.3 (NED yaw is
    # clockwise).
    frame, mask, vx, vy, vz, r = ml.setpoint([1.0, 0.5, 0.2, 0.3],
                                             (0.0, 0.0, np.deg2rad(30)))
    assert (frame, mask) == (8, 1479)
    np.testing.assert_allclose([vx, vy, vz, r], [1.0, -0.5, -0.2, -0.3],
                               atol=1e-12)
    # Pitched nose-down by 10° (NED pitch −10°): a forward body command
    # gains a downward heading-frame component: v_H = (cos θ, 0, −sin θ)
    # in FRD with θ = −10° → (0.985, 0, 0.174).
    theta = np.deg2rad(-10.0)
    _, _, vx, vy, vz, _ = ml.setpoint([1.0, 0.0, 0.0, 0.0], (0.0, theta, 1.0))
    np.testing.assert_allclose([vx, vy, vz],
                               [np.cos(theta), 0.0, -np.sin(theta)],
                               atol=1e-12)
    # Rolled right by 20° (NED roll +20°, right side down): the body's up
    # axis (its thrust) leans right, heading-frame FRD (0, sin φ, −cos φ);
    # the yaw rate is ω_z cos φ / cos θ, negated for NED.
    phi = np.deg2rad(20.0)
    _, _, vx, vy, vz, r = ml.setpoint([0.0, 0.0, 1.0, 0.5], (phi, 0.0, 0.0))
    np.testing.assert_allclose([vx, vy, vz, r],
                               [0.0, np.sin(phi), -np.cos(phi),
                                -0.5 * np.cos(phi)], atol=1e-12)


def test_choose_setpoint_gates_on_phase_watchdog_and_finiteness():
    rpy = (0.0, 0.0, 0.0)
    c = [0.5, 0.0, 0.0, 0.0]
    assert ml.choose_setpoint(ml.PREFLIGHT, c, 0.0, rpy, 0.1, 0.3)[1] == \
        "not engaged"
    sp, why = ml.choose_setpoint(ml.ENGAGED, c, 0.0, rpy, 0.29, 0.3)
    assert why == "" and sp[2] == pytest.approx(0.5)
    assert ml.choose_setpoint(ml.ENGAGED, c, 0.0, rpy, 0.31, 0.3) == (
        ml.ZERO_SETPOINT, "watchdog")
    assert ml.choose_setpoint(ml.ENGAGED, [np.nan, 0, 0, 0], 0.0, rpy, 0.1,
                              0.3)[1] == "non-finite command"
    assert ml.choose_setpoint(ml.FAILED, c, 0.0, rpy, 0.1, 0.3)[0] == \
        ml.ZERO_SETPOINT


def test_command_acks_for_someone_else_are_ignored():
    """A ground station's NAV_TAKEOFF ack (addressed to it) is not ours;
    one addressed to us, or with the target fields left out (0: all), is."""
    config = link_config()
    link = ml.AutopilotLink(config)
    ack = lambda system, component: mavlink.MAVLink_command_ack_message(
        mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_RESULT_ACCEPTED, 0, 0,
        system, component)
    link._handle(ack(255, 190), 0.0)
    assert link._takeoff_result is None
    link._handle(ack(config.source_system, 190), 0.0)
    assert link._takeoff_result is None     # our system, another component
    link._handle(ack(config.source_system, config.source_component), 0.0)
    assert link._takeoff_result == mavlink.MAV_RESULT_ACCEPTED
    link._takeoff_result = None
    link._handle(ack(0, 0), 0.0)
    assert link._takeoff_result == mavlink.MAV_RESULT_ACCEPTED
