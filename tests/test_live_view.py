"""The live view (``--foxglove``): the Foxglove SDK's WebSocket server on a
recording's context, watched by a ``websockets`` client speaking the
Foxglove WebSocket protocol ("foxglove.sdk.v1", the SDK's
rust/foxglove/src/websocket/handshake.rs): the channels advertised, and
the messages of a short ground-truth mission on three subscribed ones,
checked against the mission's own result (127.0.0.1, a free port)."""

import base64
import json
import struct
import time

import numpy as np
import pytest

websockets = pytest.importorskip("websockets")

from uam_drake.control.supervisor import PHASE_NAMES  # noqa: E402
from uam_drake.mission.diagram import RunMission  # noqa: E402
from uam_drake.mission.recording import MissionRecording  # noqa: E402
from uam_drake.scenario import LoadScenario, WithFeatureSource  # noqa: E402

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01      # the binary opcode of a message (the protocol)
TIMEOUT = 20.0           # [s] for any one wait


def _advertised(ws, topics) -> dict:
    """{topic: channel} of the advertise operations until ``topics`` are
    all in."""
    channels, deadline = {}, time.monotonic() + TIMEOUT
    while not set(topics) <= set(channels):
        assert time.monotonic() < deadline, sorted(channels)
        message = ws.recv(timeout=TIMEOUT)
        if isinstance(message, str):
            op = json.loads(message)
            if op["op"] == "advertise":
                channels.update({c["topic"]: c for c in op["channels"]})
    return channels


def _decoder(channel):
    """The payload decoder of an advertised channel (JSON, or protobuf
    with the FileDescriptorSet it advertised, through mcap-protobuf)."""
    if channel["encoding"] == "json":
        return json.loads
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory
    return DecoderFactory().decoder_for("protobuf", Schema(
        id=1, name=channel["schemaName"], encoding="protobuf",
        data=base64.b64decode(channel["schema"])))


def test_a_live_client_gets_the_advertised_channels_and_the_samples():
    from websockets.sync.client import connect
    scenario = WithFeatureSource(LoadScenario(None), "ground_truth")
    recording = MissionRecording(scenario, None, live=("127.0.0.1", 0))
    try:
        port = recording.live.port
        assert port > 0
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                     open_timeout=TIMEOUT) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            topics = (["/camera/image", "/camera/calibration",
                       "/camera/annotations", "/tf", "/scene",
                       "/mission/phase"]
                      + [f"/log/{name}" for name in recording.series])
            channels = _advertised(ws, topics)
            assert channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
            assert channels["/log/state"]["encoding"] == "json"
            wanted = {1: "/mission/phase", 2: "/log/state", 3: "/tf"}
            ws.send(json.dumps(dict(op="subscribe", subscriptions=[
                dict(id=i, channelId=channels[topic]["id"])
                for i, topic in wanted.items()])))
            # Subscribed once the channels have a sink (the file has none).
            sinks = [recording.phase, recording.json["state"].base,
                     recording.tf]
            deadline = time.monotonic() + TIMEOUT
            while not all(c.has_sinks() for c in sinks):
                assert time.monotonic() < deadline, "never subscribed"
                time.sleep(0.01)
            result = RunMission(scenario, duration=2.0, recording=recording)
            recording.recorder.Flush()
            n = len(result.time)
            decode = {i: _decoder(channels[t]) for i, t in wanted.items()}
            got = {i: [] for i in wanted}
            deadline = time.monotonic() + TIMEOUT
            while min(len(v) for v in got.values()) < n:
                assert time.monotonic() < deadline, {
                    wanted[i]: len(v) for i, v in got.items()}
                message = ws.recv(timeout=TIMEOUT)
                if isinstance(message, bytes) and message[0] == MESSAGE_DATA:
                    sub, stamp = struct.unpack_from("<IQ", message, 1)
                    got[sub].append((stamp, decode[sub](message[13:])))
    finally:
        recording.Close()
    stamps = np.round(result.time * 1e9).astype(np.int64).tolist()
    assert [s for s, _ in got[1]] == stamps
    assert [m for _, m in got[1]] == [
        dict(phase=int(p), name=PHASE_NAMES[int(p)]) for p in result.phase]
    state = np.array([list(m.values()) for _, m in got[2]], dtype=float)
    np.testing.assert_allclose(state, result.state, rtol=1e-12, atol=0)
    for (stamp, tf), x in zip(got[3], result.state):
        base = {t.child_frame_id: t for t in tf.transforms}["base_link"]
        assert base.parent_frame_id == "world"
        np.testing.assert_allclose(
            [base.translation.x, base.translation.y, base.translation.z],
            x[4:7], atol=1e-12)
