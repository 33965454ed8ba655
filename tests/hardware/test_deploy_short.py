"""A short deploy against the fake autopilot, the Dynamixel emulator and a
frame source."""

import json
import os
import socket
import threading
import time

import cv2
import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink

from uam_drake.hardware import mavlink_link as ml
from uam_drake.deploy.deploy import RunDeploy
from uam_drake.hardware.station import (
    STATUS, HardwareStation)
from uam_drake.scenario import (
    LoadScenario, ScenarioDirectory)

from hardware.fakes import (
    ARMED, PX4_ARMING_DENIED, PX4_OFFBOARD, PX4_POSCTL, FakeAutopilot,
    _engage_commands, _frames, _fuzz_datagrams, context, wait_for)

sitl = pytest.importorskip("uam_drake.sitl.dynamixel_server")


def _fuzz_when_engaged(station, datagrams, report):
    """Sends ``datagrams`` at the link's port once it is engaged (50 per
    2 ms), recording the link's health and mode along the way."""
    if not wait_for(lambda: station.link.latest().engaged, 6.0):
        return
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = ("127.0.0.1", station.link.transport.local_address[1])
    try:
        for i in range(0, len(datagrams), 50):
            for d in datagrams[i:i + 50]:
                attacker.sendto(d, target)
            time.sleep(0.002)
            s = station.link.latest()
            report.append((s.healthy, s.engaged, s.custom_mode))
    finally:
        attacker.close()


class DeployRig:
    """A deploy against the fake PX4 (started with the link, so it sends
    to the link's ephemeral port), the Dynamixel emulator and a replayed
    640×480 video."""

    def __init__(self, tmp_path, script=None, engage=True, **fake_options):
        video = str(tmp_path / "camera.avi")
        writer = cv2.VideoWriter(video, cv2.VideoWriter_fourcc(*"MJPG"),
                                 20.0, (640, 480))
        for f in _frames(10, 640, 480):
            writer.write(f)
        writer.release()
        self.server = sitl.DynamixelBusServer([1, 2, 3, 4, 5, 6],
                                              kinematic=True)
        self.server.start()
        self.server.set_present([0.0, 1.17, 1.0, 0.0, 0.0, 0.0])
        data = yaml.safe_load(
            (ScenarioDirectory() / "default.yaml").read_text())
        data["hardware"] = dict(
            mavlink=dict(connection="udpin:127.0.0.1:0",
                         preflight_stream=1.0),
            arm_bus=dict(device=self.server.device_path),
            camera=dict(source=video, loop=True))
        if engage is not None:
            data["hardware"]["mavlink"]["engage"] = engage
        self.data = data
        self.scenario = LoadScenario(text=yaml.safe_dump(data))
        assert self.scenario.vision.feature_source == "rendered"
        self.station = HardwareStation(self.scenario)
        self.fake = None
        original_start = self.station.link.start
        options = dict(attitude_rate=50.0, position_rate=20.0)
        options.update(fake_options)

        def start_with_fake():
            original_start()
            fake = FakeAutopilot(
                self.station.link.transport.local_address[1], "px4",
                **options)
            fake.p_NED = [0.0, 0.0, -0.21]      # B 0.21 m up on its feet
            if script is not None:
                script(fake)
            self.fake = fake.__enter__()
        self.station.link.start = start_with_fake

    def run(self, **kwargs):
        try:
            summary = RunDeploy(self.scenario, station=self.station,
                                **kwargs)
            self.goals = self.server.goals()
            return summary
        finally:
            if self.fake is not None:
                self.fake.__exit__()
            self.server.stop()


def test_deploy_engages_takes_off_and_survives_fuzzing(tmp_path):
    """The deploy side end to end: engage, the supervisor's take-off on
    the wire, 10 000 garbage datagrams on the link's port meanwhile (no
    crash, no mode change, healthy throughout), a summary JSON."""
    rig = DeployRig(tmp_path)
    datagrams = _fuzz_datagrams(np.random.default_rng(80), 10_000, 1, 1)
    report = []
    fuzzer = threading.Thread(target=_fuzz_when_engaged,
                              args=(rig.station, datagrams, report))
    lines = []
    fuzzer.start()
    try:
        summary = rig.run(duration=5.0, status=lines.append,
                          out=tmp_path / "out", status_period=0.5)
    finally:
        fuzzer.join(10.0)
    assert summary["exit_code"] == 0, summary
    assert summary["exit_reason"] == "duration"
    # The fuzz ran while engaged and changed nothing.
    assert len(report) == 200
    assert all(healthy and engaged and mode == PX4_OFFBOARD
               for healthy, engaged, mode in report)
    assert summary["link"]["rejected"] >= 9000
    assert summary["link"]["final_phase"] == "engaged"
    assert summary["link"]["healthy"] and not summary["failed"]
    assert not [e for e in summary["health_events"]
                if "disengaged" in e[1] or "failed" in e[1]]
    assert summary["phase_reached"] == "takeoff" and not summary[
        "servo_reached"]
    # Paced, never faster than real time (a bound a loaded machine cannot
    # break: load only slows the run); how close to 1.0 it keeps is
    # measured by analysis/benchmark_hardware.py, not here.
    timing = summary["timing"]
    why = (summary["realtime_rate"], timing.get("latch_period_ms"),
           summary["health_events"], context())
    assert 0.0 < summary["realtime_rate"] <= 1.05, why
    assert timing["latch_period_ms"]["p50"] == pytest.approx(50.0,
                                                             abs=25.0), why
    written = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert written["phase_reached"] == "takeoff"
    # The log: one sample per period, every array named column by column
    # (the controller half's outputs among them), the chunks consolidated.
    from uam_drake.logfile import LoadLog
    arrays, columns = LoadLog(tmp_path / "out" / "log.npz")
    assert not (tmp_path / "out" / "log.chunks").exists()
    assert written["log"]["samples"] == summary["periods"] == \
        len(arrays["time"])
    assert written["log"]["chunks"] >= 5          # 5 s, one per 0.5 s
    for name, value in arrays.items():
        assert len(columns[name]) == (1 if value.ndim == 1
                                      else value.shape[1]), name
    for name in ("features", "visibility", "focal_length", "status",
                 "diagnostics", "task_velocities", "base_command",
                 "hardware_status", "autopilot_clock", "event_text"):
        assert name in arrays, name
    assert arrays["features"].shape[1] == 2 * arrays["visibility"].shape[1]
    assert np.isfinite(arrays["focal_length"]).all()
    assert written["tlog"]["messages_received"] >= summary["link"]["received"]
    assert written["tlog"]["messages_sent"] == \
        summary["link"]["messages_sent"] > 0
    assert lines and "phase=takeoff" in lines[-1] and "link=engaged" in \
        lines[-1]
    # The supervisor's take-off command (up in B) reached the autopilot as
    # an upward (NED −z) velocity once engaged.
    fake = rig.fake
    assert any(m.vz < -0.05 for _, m in fake.setpoints)
    # Shut down: a final zero, the arm holding with torque on.
    assert fake.setpoints[-1][1].vz == 0.0
    torque, _, goal_velocity, _ = rig.goals
    assert torque.all() and not goal_velocity.any()


def test_sigterm_and_sigint_stop_like_ctrl_c_then_the_handlers_return():
    import signal

    from uam_drake.deploy.deploy import StopOnSignals
    previous = signal.getsignal(signal.SIGTERM)
    stop, signals = threading.Event(), dict(name=None, stopping=False)
    with StopOnSignals(stop, signals):
        signal.raise_signal(signal.SIGTERM)      # the first: a clean stop
        assert stop.is_set() and signals["name"] == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):  # the second: abort
            signal.raise_signal(signal.SIGINT)
        signals["stopping"] = True               # the shutdown: ignored
        signal.raise_signal(signal.SIGTERM)
        signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is previous
    # Off the main thread nothing is installed (signals go to the main
    # thread only).
    seen = []
    thread = threading.Thread(target=lambda: seen.append(
        StopOnSignals(stop, signals).__enter__()._previous))
    thread.start()
    thread.join(5.0)
    assert seen == [{}]


def test_a_previous_run_in_the_output_folder_is_moved_aside(tmp_path):
    from uam_drake.deploy.deploy import SetAsidePreviousRun
    out = tmp_path / "out"
    out.mkdir()
    assert SetAsidePreviousRun(out) is None
    (out / "summary.json").write_text("{}")
    (out / "log.chunks").mkdir()
    (out / "log.chunks" / "chunk_000000.npz").write_bytes(b"x")
    (out / "notes.txt").write_text("mine")
    first = SetAsidePreviousRun(out)
    assert first.parent == out and first.name.startswith("previous-")
    assert (first / "summary.json").is_file()
    assert (first / "log.chunks" / "chunk_000000.npz").is_file()
    assert not (out / "summary.json").exists()
    assert (out / "notes.txt").is_file()        # not a run file: left alone
    (out / "flight.tlog").write_bytes(b"")
    same = (first / "summary.json").stat().st_mtime
    os.utime(out / "flight.tlog", (same, same))
    second = SetAsidePreviousRun(out)       # the same time: a new name
    assert second.name == first.name + "-2"
    assert (second / "flight.tlog").is_file()


def test_deploy_reports_the_autopilots_statustexts_and_refusals(tmp_path):
    """PX4 refuses arming once: summary.json's health events carry its
    STATUSTEXT and the refusal in its words, the link summary the
    refusal; the link then engages."""
    arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    rig = DeployRig(tmp_path, script=lambda fake: fake.refuse.update({arm: [
        (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, PX4_ARMING_DENIED,
         mavlink.MAV_SEVERITY_CRITICAL)]}))
    summary = rig.run(duration=4.0, status=None, out=tmp_path / "out")
    written = json.loads((tmp_path / "out" / "summary.json").read_text())
    words = "Arming denied: Resolve system health failures first"
    refusal = f"arming refused: {words} (TEMPORARILY_REJECTED)"
    texts = [text for _, text in written["health_events"]]
    assert f"AutopilotLink: STATUSTEXT CRITICAL: {words}" in texts
    assert f"AutopilotLink: {refusal}" in texts
    assert written["link"]["refusal"] == refusal
    assert written["link"]["statustexts"] == 1
    assert summary["link"]["engaged_ever"] and summary["exit_code"] == 0


def test_deploy_failsafe_on_stale_attitude(tmp_path):
    """Attitude lost while engaged: zero velocity, arm held, an unhealthy
    flag, no re-engage when it returns, exit code 1."""
    rig = DeployRig(tmp_path)
    seen = {}

    def lose_attitude():
        link = rig.station.link
        if wait_for(lambda: link.latest().engaged, 6.0):
            time.sleep(0.3)
            rig.fake.attitude_on = False
            wait_for(lambda: link.latest().phase == ml.FAILED, 1.0)
            time.sleep(0.2)
            seen["held"] = rig.station.arm_bus.latest().held
            rig.fake.attitude_on = True
            time.sleep(0.3)
            seen["phase_after_return"] = link.latest().phase
    saboteur = threading.Thread(target=lose_attitude)
    saboteur.start()
    try:
        summary = rig.run(duration=8.0, status=None, failsafe_exit=1.0,
                          out=tmp_path / "out")
    finally:
        saboteur.join(10.0)
    assert summary["exit_code"] == 1 and summary["failed"]
    assert summary["exit_reason"] == "link failed"
    assert summary["link"]["final_phase"] == "failed"
    assert "ATTITUDE stale" in summary["link"]["reason"]
    assert not summary["healthy_final"]
    assert seen["held"] and seen["phase_after_return"] == ml.FAILED
    # The unhealthy flag on the status port, logged each period.
    log = np.load(tmp_path / "out" / "log.npz")
    status = log["hardware_status"]
    healthy = status[:, STATUS["healthy"]]
    engaged = status[:, STATUS["engaged"]]
    assert healthy.max() == 1.0 and healthy[-1] == 0.0
    assert engaged[-1] == 0.0 and status[-1, STATUS["arm_held"]] == 1
    # After the failure: zero set-points only, and no mode/arm command.
    fake = rig.fake
    fail_time = next(t for t, text in rig.station.link.events
                     if "→ failed" in text)
    after = [m for t, m in fake.setpoints if t > fail_time + 0.06]
    assert after and all((m.vx, m.vy, m.vz, m.yaw_rate) == (0, 0, 0, 0)
                         for m in after)
    assert not [c for t, c, _ in fake.commands if t > fail_time
                and c != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
    torque, _, goal_velocity, _ = rig.goals
    assert torque.all() and not goal_velocity.any()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("engage", [False, True], ids=["default", "engage"])
def test_cli_deploy_arms_only_with_engage(tmp_path, capsys, engage):
    """`uam-drake deploy` on a hardware file that says nothing about
    engaging: by default it connects, streams zero set-points and sends no
    mode, arm or take-off command until --wait ends it (exit 0, the link
    healthy); with --engage it switches to offboard, arms and flies. Either
    way it says on stderr what it is about to do, and stdout is the
    summary JSON."""
    from uam_drake.cli import main
    rig = DeployRig(tmp_path, engage=None)
    port = _free_udp_port()
    rig.data["hardware"]["mavlink"]["connection"] = f"udpin:127.0.0.1:{port}"
    path = tmp_path / "hardware.yaml"
    path.write_text(yaml.safe_dump(rig.data))
    args = ["deploy", str(path), "--out", str(tmp_path / "out"), "--quiet"]
    args += ["--engage", "--duration", "4"] if engage else [
        "--wait", "2.5", "--duration", "30"]
    try:
        with FakeAutopilot(port, "px4", attitude_rate=50.0,
                           position_rate=20.0) as fake:
            fake.p_NED = [0.0, 0.0, -0.21]
            code = main(args)
    finally:
        rig.server.stop()
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert code == summary["exit_code"] == 0, summary
    assert summary["engage"] is engage
    commands = [c for c, _ in _engage_commands(fake)]
    if engage:
        assert "ENGAGING" in captured.err and "ARM" in captured.err
        assert summary["exit_reason"] == "duration"
        assert summary["link"]["engaged_ever"]
        assert commands[:2] == [mavlink.MAV_CMD_DO_SET_MODE,
                                mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
        assert fake.base_mode & ARMED
    else:
        assert "NOT engaging" in captured.err
        assert "--engage" in captured.err
        assert summary["exit_reason"] == "not engaged"
        assert not summary["link"]["engaged_ever"]
        assert summary["healthy_final"] and summary["link"]["healthy"]
        assert commands == []
        assert not fake.base_mode & ARMED
        assert fake.custom_mode == PX4_POSCTL
        assert len(fake.setpoints) > 20
        assert all((m.vx, m.vy, m.vz, m.yaw_rate) == (0, 0, 0, 0)
                   for _, m in fake.setpoints)
    assert any(("NOT engaging" in text) != engage
               for _, text in summary["health_events"])


def test_deploy_wait_without_a_healthy_link_fails(tmp_path):
    """The bounded wait of a disengaged deploy against an autopilot that
    never sends a heartbeat: it ends with "not engaged", and since the link
    never became healthy that is a failure (exit 1) with the reason in the
    events; no mode or arm command went out."""
    rig = DeployRig(tmp_path, engage=None,
                    script=lambda fake: setattr(fake, "heartbeat_on", False))
    summary = rig.run(duration=30.0, status=None, wait=1.5)
    assert summary["exit_reason"] == "not engaged"
    assert summary["failed"] and summary["exit_code"] == 1
    assert not summary["engage"] and not summary["link"]["engaged_ever"]
    assert any("not healthy" in text and "no autopilot heartbeat" in text
               for _, text in summary["health_events"])
    assert _engage_commands(rig.fake) == []


def test_cli_deploy_reports_a_failed_start(tmp_path, capsys):
    from uam_drake.cli import main
    path = tmp_path / "hardware.yaml"
    data = yaml.safe_load((ScenarioDirectory() / "default.yaml").read_text())
    data["hardware"] = dict(
        mavlink=dict(connection="udpin:127.0.0.1:0"),
        arm_bus=dict(device=str(tmp_path / "no-such-tty")))
    path.write_text(yaml.safe_dump(data))
    code = main(["deploy", str(path), "--duration", "1", "--out",
                 str(tmp_path / "out"), "--quiet"])
    assert code == 2
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert "no-such-tty" in summary["start_error"]
    assert summary["exit_code"] == 2


def test_slow_velocity_goals_average_to_the_rate_instead_of_rounding_to_zero():
    """0.008 rad/s is a third of the X series' velocity unit (0.024 rad/s):
    rounded, every write is 0 and the joint never moves (the servo stalls
    just short of its goal); dithered, the units written over 300 writes
    average to the rate, each write stays within one unit of it, and a zero
    rate writes exactly 0."""
    from uam_drake.hardware import dynamixel_table as dt
    qdot = np.array([0.008, -0.008, 0.0, 0.05, -0.3, 0.012])
    directions = np.array([1, -1, 1, 1, -1, 1])
    assert np.count_nonzero(dt.velocity_to_units(qdot, directions)[:2]) == 0
    residual = np.zeros(6)
    written = []
    for _ in range(300):
        units, residual = dt.velocity_to_units_dithered(qdot, directions,
                                                        residual)
        written.append(units)
        assert np.all(np.abs(residual) <= 0.5)
    written = np.array(written)
    mean_rate = dt.units_to_velocity(written.mean(axis=0), directions)
    assert mean_rate == pytest.approx(qdot, abs=1e-4)
    exact = directions * qdot / dt.RAD_S_PER_VELOCITY_UNIT
    assert np.all(np.abs(written - exact) <= 1.0)
    assert np.all(written[:, 2] == 0)


@pytest.mark.parametrize("autopilot, pilot", [
    ("px4", "the pilot arms and selects offboard."),
    ("ardupilot", "the pilot arms, selects GUIDED and takes off.")])
def test_deploy_intent_without_engage_names_what_the_pilot_does(
        autopilot, pilot):
    from uam_drake.deploy.deploy import DeployIntent
    from uam_drake.hardware.config import MavlinkConfig
    text = DeployIntent(MavlinkConfig(autopilot=autopilot, engage=False),
                        1.0)
    assert text.startswith("deploy: NOT engaging (")
    assert pilot in text and "UNSIGNED" in text
    assert "takes off)" not in text


def test_a_deploy_writes_run_mcap_with_its_log_and_frames(tmp_path):
    """run.mcap of a short deploy (not engaged), read back with mcap: each
    per-period log array a /log channel with log.npz's values, sample by
    sample; /tf's world → base_link the odometry the log holds; the
    health events' texts; every image one of the replayed video's frames
    (uniform grey levels 0, 10, …, 90) after JPEG."""
    from pydrake.math import RollPitchYaw

    from uam_drake.logfile import LoadLog
    from uam_drake.recording.read import DecodeJpeg, ReadMcap
    rig = DeployRig(tmp_path, engage=False)
    summary = rig.run(duration=2.0, status=None, out=tmp_path / "out")
    out = tmp_path / "out"
    arrays, _ = LoadLog(out / "log.npz")
    contents = ReadMcap(out / "run.mcap")
    assert contents.complete and summary["recording"]["errors"] == 0
    n = len(arrays["time"])
    assert n >= 10
    for name, value in arrays.items():
        if name in ("time", "event_time", "event_text"):
            continue
        messages = contents.messages[f"/log/{name}"]
        assert len(messages) == n, name
        np.testing.assert_allclose(
            np.array([t for t, _ in messages]) / 1e9, arrays["time"],
            atol=1e-9)
        got = np.array([_flat(m) for _, m in messages], dtype=float)
        np.testing.assert_allclose(got, value.reshape(n, -1), rtol=1e-12,
                                   equal_nan=True, err_msg=name)
    tf = contents.messages["/tf"]
    assert len(tf) == n
    for k in (0, n - 1):
        base = {t.child_frame_id: t for t in tf[k][1].transforms}[
            "base_link"]
        assert base.parent_frame_id == "world"
        p = [base.translation.x, base.translation.y, base.translation.z]
        np.testing.assert_allclose(p, arrays["base_position"][k],
                                   atol=1e-12)
        r = base.rotation
        R = RollPitchYaw(arrays["base_attitude"][k]).ToRotationMatrix()
        w, x, y, z = R.ToQuaternion().wxyz()
        assert abs(np.dot([r.w, r.x, r.y, r.z], [w, x, y, z])) == \
            pytest.approx(1.0, abs=1e-9)
    texts = sorted(m["text"] for _, m in contents.messages["/deploy/events"])
    assert texts == sorted(text for _, text in summary["health_events"])
    images = contents.messages["/camera/image"]
    assert n // 2 <= len(images) <= n + 1
    for _, image in images[::5]:
        grey = DecodeJpeg(image.data).astype(float)
        assert grey.shape == (480, 640, 3)
        level = np.median(grey)
        assert np.abs(grey - level).max() <= 3.0
        assert abs(level - 10 * round(level / 10)) <= 2.0
    annotations = contents.messages["/camera/annotations"]
    assert len(annotations) == n
    # The desired quadrilateral: the control points' image at the desired
    # pose, as simulate's plots draw it.
    from uam_drake.mission.outputs import ControlPointPixelsOf
    goal = ControlPointPixelsOf(np.zeros((0, 7)), rig.scenario)[1]
    desired = annotations[-1][1].points[-1].points
    np.testing.assert_allclose([[p.x, p.y] for p in desired], goal,
                               atol=1e-9)


def _flat(message) -> list:
    out = []
    for value in message.values():
        out += _flat(value) if isinstance(value, dict) else [
            np.nan if value is None else value]
    return out
