"""Onto the robot's middleware and into the viewers: a ROS 2 bag in MCAP (runtime.viz.sinks.McapBag), read back
with rosbags and with the mcap library, and the live Foxglove WebSocket view (runtime.viz.sinks.LiveView)."""
from __future__ import annotations

import dataclasses
import json
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from runtime.calib import default_jackal_rig
from runtime.config import RuntimeConfig
from runtime.pipeline import Frame, Pipeline

W, H = 160, 120


class Det3D:
    """Two people walking (LiDAR frame, moving with time)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self, points):
        x = 4.0 + 0.8 * self.t
        return np.array([[x, 1.0, -0.1, 0.6, 0.6, 1.7, 0.3], [6.0, -2.0 + 0.5 * self.t, -0.1, 0.6, 0.6, 1.7, 1.2]]), \
            np.array([0.9, 0.8])


class Det2D:
    def __call__(self, images):
        return [(np.array([[60.0, 20.0, 100.0, 110.0]]), np.array([0.9])) for _ in images]


def frames(n: int = 12):
    rng = np.random.default_rng(0)
    for k in range(n):
        cams = k % 3 == 0
        pose = np.eye(4)
        pose[0, 3] = 0.05 * k
        yield Frame(0.1 * k, rng.uniform(-5, 5, (2000, 4)).astype(np.float32),
                    [np.zeros((H, W, 3), np.uint8)] * 5 if cams else None,
                    [np.full((H, W), 3000, np.uint16)] * 5 if cams else None, pose)


def run(sinks=()):
    rig = default_jackal_rig(width=W, height=H)
    det = Det3D()
    out = []
    with Pipeline.from_config(dataclasses.asdict(RuntimeConfig()), rig, det, Det2D()) as p:
        for f in frames():
            det.t = f.timestamp
            before = p.last
            tr = p.step(f)
            out.append((f.timestamp, tr))
            for s in sinks:
                s.write_step(f, p.last if p.last is not before else None, tr)
    return rig, out


def test_mcap_round_trip_with_rosbags_and_the_mcap_reader(tmp_path: Path) -> None:
    pytest.importorskip("rosbags")
    mcap = pytest.importorskip("mcap.reader")
    from rosbags.rosbag2 import Reader

    from runtime.viz import ros2
    from runtime.viz.sinks import McapBag

    rig = default_jackal_rig(width=W, height=H)
    with McapBag(tmp_path / "run.mcap", rig) as bag:
        _, steps = run([bag])
    assert bag.path == tmp_path / "run" and bag.mcap_file.is_file()
    ts = ros2.make_typestore()
    got = []
    with Reader(bag.path) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics["/tracks"] == "jackal_ped_msgs/msg/TrackArray"
        assert {"/lidar/points", "/detections/markers", "/tracks/markers", "/tf", "/tf_static",
                "/cam0/image/compressed"} <= set(topics)
        for conn, stamp, raw in reader.messages(connections=[c for c in reader.connections if c.topic == "/tracks"]):
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            got.append((stamp, msg))
    assert len(got) == len(steps)
    n_tracks = 0
    for (stamp, msg), (t, tracks) in zip(got, steps):
        assert stamp == int(round(t * 1e9)) and msg.header.frame_id == "world"
        assert [m.id for m in msg.tracks] == tracks["id"].tolist()
        for m, tr in zip(msg.tracks, tracks):
            yaw = 2 * np.arctan2(m.pose.orientation.z, m.pose.orientation.w)
            box = [m.pose.position.x, m.pose.position.y, m.pose.position.z, m.size.x, m.size.y, m.size.z]
            np.testing.assert_allclose(box, tr["box"][:6], atol=1e-9)
            assert np.angle(np.exp(1j * (yaw - tr["box"][6]))) == pytest.approx(0.0, abs=1e-9)
            np.testing.assert_allclose([m.velocity.x, m.velocity.y, m.velocity.z], tr["velocity"], atol=1e-9)
            n_tracks += 1
    assert n_tracks >= 10
    with open(bag.mcap_file, "rb") as fh:  # the mcap library reads it too, schemas included
        summary = mcap.make_reader(fh).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()}
    assert counts["/tracks"] == 12 and counts["/tf_static"] == 1 and counts["/cam0/image/compressed"] == 4
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}


def _recv_json(ws, op: str, timeout: float = 5.0) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = ws.recv(timeout=timeout)
        if isinstance(m, str) and json.loads(m)["op"] == op:
            return json.loads(m)
    raise AssertionError(f"no {op} message")


def test_live_view_serves_every_channel_and_never_blocks(tmp_path: Path) -> None:
    pytest.importorskip("foxglove")
    ws_client = pytest.importorskip("websockets.sync.client")
    from runtime.viz.sinks import LiveView

    rig = default_jackal_rig(width=W, height=H)
    with LiveView(rig, port=0) as live:
        assert live.port > 0
        run([live])  # no client yet: nothing is built or queued
        assert live.skipped_no_client == 12 and live.published == 0
        with ws_client.connect(f"ws://127.0.0.1:{live.port}", subprotocols=["foxglove.sdk.v1",
                                                                           "foxglove.websocket.v1"]) as ws:
            _recv_json(ws, "serverInfo")
            adv = _recv_json(ws, "advertise")
            chans = {c["id"]: c["topic"] for c in adv["channels"]}
            assert set(chans.values()) == set(live.channels) and len(chans) == 11
            ws.send(json.dumps({"op": "subscribe",
                                "subscriptions": [{"id": i, "channelId": c} for i, c in enumerate(chans)]}))
            sub_topic = dict(enumerate(chans.values()))
            time.sleep(0.3)
            run([live])
            assert live.wait_idle()
            seen: dict[str, int] = {}
            end = time.monotonic() + 5.0
            while time.monotonic() < end and len(seen) < len(chans):
                try:
                    m = ws.recv(timeout=1.0)
                except TimeoutError:
                    break
                if isinstance(m, bytes) and m[0] == 1:  # message data: opcode, subscription id, log time, payload
                    topic = sub_topic[struct.unpack("<I", m[1:5])[0]]
                    seen[topic] = seen.get(topic, 0) + 1
            assert set(seen) == set(chans.values()), seen
        assert live.published + live.dropped == 12


def test_live_view_drops_instead_of_waiting() -> None:
    pytest.importorskip("foxglove")
    from runtime.viz.sinks import LiveView

    rig = default_jackal_rig(width=W, height=H)
    with LiveView(rig, port=0, queue_size=1) as live:
        live.has_client = lambda: True  # a client that reads nothing: the publisher thread is starved on purpose
        live._stop.set()
        live._thread.join()
        t0 = time.perf_counter()
        run([live])
        assert time.perf_counter() - t0 < 5.0
        assert live.dropped == 11  # the queue holds one step; the 11 before the last were dropped, counted
