"""Does the live Foxglove view slow the pipeline? Prints ONE JSON line.

    .venv/bin/python bench/bench_live.py --export-dir outputs/export --sequence data_cache/sim/<hash>/test/test_000 \\
        [--frames 300] [--realtime]

Runs the exported pipeline over the frames of a robot-format sequence three times, each with a
:class:`runtime.viz.sinks.LiveView` serving on a free loopback port: without a client, with a connected client that
subscribes to every channel and reads as fast as it can, and without the live view at all. Reports the pipeline's
frames per second (step time only, the sequence is read into memory first) and the publisher's published / dropped
steps. ``--realtime`` paces the frames at their timestamps (10 Hz) as on the robot, where the question is whether
the pipeline still keeps the sensor rate.
"""
from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from datasets.replay import read_sequence  # noqa: E402
from runtime.pipeline import Pipeline  # noqa: E402


def _client(port: int, stop: threading.Event, counts: dict) -> None:
    from websockets.sync.client import connect

    with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                 max_size=None) as ws:
        chans: dict[int, str] = {}
        while not chans:
            m = ws.recv(timeout=5)
            if isinstance(m, str) and json.loads(m)["op"] == "advertise":
                chans = {c["id"]: c["topic"] for c in json.loads(m)["channels"]}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": c}
                                                                 for i, c in enumerate(chans)]}))
        counts["subscribed"] = len(chans)
        while not stop.is_set():
            try:
                m = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(m, bytes) and m[0] == 1:
                counts["messages"] = counts.get("messages", 0) + 1
                counts["bytes"] = counts.get("bytes", 0) + len(m)
                struct.unpack("<I", m[1:5])


def run(export_dir: Path, frames: list, rig: Any, mode: str, realtime: bool) -> dict[str, Any]:
    from runtime.viz.sinks import LiveView

    out: dict[str, Any] = {"mode": mode}
    with Pipeline.from_export(export_dir, rig=rig) as pipe:
        live = LiveView(rig, port=0) if mode != "no_live_view" else None
        stop, counts = threading.Event(), {}
        th = None
        if mode == "client":
            th = threading.Thread(target=_client, args=(live.port, stop, counts), daemon=True)
            th.start()
            while "subscribed" not in counts:
                time.sleep(0.05)
            time.sleep(0.3)
        step_s, t_start = 0.0, time.monotonic()
        for k, (_, f) in enumerate(frames):
            if realtime:
                wait = (f.timestamp - frames[0][1].timestamp) - (time.monotonic() - t_start)
                if wait > 0:
                    time.sleep(wait)
            t0 = time.perf_counter()
            before = pipe.last
            tracks = pipe.step(f)
            if live is not None:
                live.write_step(f, pipe.last if pipe.last is not before else None, tracks)
            step_s += time.perf_counter() - t0
        wall = time.monotonic() - t_start
        if live is not None:
            live.wait_idle(10.0)
            out.update(published=live.published, dropped=live.dropped, no_client=live.skipped_no_client)
            stop.set()
            if th is not None:
                th.join(timeout=5)
            live.close()
        out.update(frames=len(frames), step_fps=round(len(frames) / step_s, 2), wall_fps=round(len(frames) / wall, 2),
                   client=counts)
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--export-dir", type=Path, required=True)
    ap.add_argument("--sequence", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--realtime", action="store_true")
    args = ap.parse_args(argv)
    rig, it = read_sequence(args.sequence, args.frames)
    frames = list(it)
    res: dict[str, Any] = {"bench": "live_view", "sequence": str(args.sequence), "realtime": args.realtime}
    rows = [run(args.export_dir, frames, rig, m, args.realtime) for m in ("no_client", "client", "no_live_view")]
    res["runs"] = rows
    base = rows[0]["step_fps"]
    res["client_vs_no_client_step_fps"] = round(rows[1]["step_fps"] / base, 4)
    res["client_vs_no_client_wall_fps"] = round(rows[1]["wall_fps"] / rows[0]["wall_fps"], 4)
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
