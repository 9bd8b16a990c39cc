"""Replay a recording through the robot runtime (:class:`runtime.pipeline.Pipeline`): tracks CSV, BEV images, latency.

Usage::

    python -m datasets.replay --export-dir outputs/export --sequence data/robot/seq_000 --out outputs/replay
    python -m datasets.replay --export-dir outputs/export --bag run.bag --out outputs/replay --frames 200 --lidar-only
    python -m datasets.replay --export-dir outputs/export --sequence SEQ --out OUT --mcap OUT/run.mcap   # ROS 2 bag
    python -m datasets.replay --export-dir outputs/export --sequence SEQ --out OUT --live --realtime   # Foxglove

Input: a robot-format sequence folder (:mod:`datasets.robot_format`; its own ``calib/rig.json`` is the rig unless
``--rig`` is given) or a rosbag, first converted into ``OUT/bag_import/<bag name>`` by
:mod:`datasets.rosbag_import`. This path imports numpy, OpenCV, ``rosbags`` (bags only), ``datasets``' readers and
``runtime``, never torch or open3d (a test checks it with those imports blocked), so it runs on the robot.
Outputs: see :mod:`runtime.replay` (``tracks.csv``, ``bev/``, ``summary.json``); the latency table is printed.
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import time
from pathlib import Path
from typing import Iterator, Sequence

from datasets.robot_format import RobotSequence
from datasets.rosbag_import import RosbagImportConfig
from datasets.rosbag_import import import_bag as _import
from runtime.calib import RigCalib
from runtime.pipeline import Frame, Pipeline, format_latency
from runtime.replay import replay

__all__ = ["read_sequence", "import_bag", "main"]

logger = logging.getLogger(__name__)


def read_sequence(path: str | Path, frames: int | None = None, load_images: bool = True,
                  load_depth: bool = True) -> tuple[RigCalib, Iterator[tuple[str, Frame]]]:
    """A robot-format sequence -> ``(its rig, iterator of (frame_id, Frame))`` over the first ``frames`` frames."""
    seq = RobotSequence(path, load_images=load_images, load_depth=load_depth)
    n = len(seq) if frames is None else min(int(frames), len(seq))

    def frames_iter() -> Iterator[tuple[str, Frame]]:
        for i in range(n):
            sample = seq[i]
            yield sample.frame_id, Frame.from_sample(sample)

    logger.info("replay: %s, %d of %d frames, cameras %s", path, n, len(seq), seq.rig.names)
    return seq.rig, frames_iter()


def import_bag(bag: str | Path, out_root: str | Path, rig: str | Path | None = None,
               lidar_topic: str | None = None, odom_topic: str | None = None) -> Path:
    """Convert a rosbag into ``out_root/<bag stem>`` (robot format) unless already there; returns that folder.

    Topics: ``datasets.rosbag_import.RosbagImportConfig``'s defaults, ``lidar_topic`` / ``odom_topic`` replaced
    when given (``odom_topic=""``: no odometry, identity poses).
    """
    bag = Path(bag)
    name = bag.stem.replace(" ", "_") or "bag"
    dest = Path(out_root) / name
    if (dest / "meta.json").is_file():
        logger.info("replay: reusing the import of %s in %s", bag, dest)
        return dest
    cfg = RosbagImportConfig()
    if lidar_topic is not None:
        cfg.lidar_topic = lidar_topic
    if odom_topic is not None:
        cfg.odom_topic = odom_topic or None
    stats = _import(bag, out_root, name, cfg, rig=None if rig is None else RigCalib.load(rig))
    logger.info("replay: imported %s -> %s (%d frames, skipped %s)", bag, dest, stats.frames, dict(stats.skipped))
    return dest




def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m datasets.replay", description=__doc__.split("\n\n")[0])
    ap.add_argument("--export-dir", required=True, type=Path, help="export.py output (runtime.json + ONNX files)")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--sequence", type=Path, help="robot-format sequence folder")
    src.add_argument("--bag", type=Path, help="ROS 1 .bag or ROS 2 bag folder (imported into OUT/bag_import)")
    ap.add_argument("--out", required=True, type=Path, help="output folder")
    ap.add_argument("--frames", type=int, default=None, help="replay only the first N frames")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--lidar-only", action="store_true")
    mode.add_argument("--camera-only", action="store_true")
    ap.add_argument("--rig", type=Path, default=None, help="rig JSON (default: the sequence's calib/rig.json; for a "
                    "bag: the Jackal rig with the bag's CameraInfo intrinsics)")
    ap.add_argument("--lidar-topic", default=None, help="bag only: PointCloud2 topic (default /ouster/points)")
    ap.add_argument("--odom-topic", default=None, help="bag only: Odometry topic (default /odometry/filtered; "
                    "'' for none)")
    ap.add_argument("--video", action="store_true", help="write OUT/bev.mp4 instead of PNGs")
    ap.add_argument("--no-bev", action="store_true", help="write no images")
    ap.add_argument("--bev-range", type=float, default=12.0, help="half-width of the BEV view (m)")
    ap.add_argument("--mcap", type=Path, default=None,
                    help="also write a ROS 2 bag in MCAP (folder OUT, file OUT/OUT.mcap; 'run.mcap' -> run/run.mcap): "
                         "cloud, detection and track markers, typed tracks, TF, camera images (docs/robot.md)")
    ap.add_argument("--live", action="store_true", help="serve the same channels live to Foxglove (WebSocket)")
    ap.add_argument("--live-port", type=int, default=8765, help="--live: port on 127.0.0.1 (0: a free one)")
    ap.add_argument("--live-host", default="127.0.0.1", help="--live: address to bind (0.0.0.0 for other machines)")
    ap.add_argument("--realtime", action="store_true", help="pace the frames at their timestamps (for --live)")
    ap.add_argument("--log-level", default="INFO")
    return ap.parse_args(argv)


def _paced(frames: Iterator[tuple[str, Frame]]) -> Iterator[tuple[str, Frame]]:
    """Yield the frames no faster than their timestamps (wall clock), as a live sensor would."""
    t0 = s0 = None
    for fid, f in frames:
        if t0 is None:
            t0, s0 = time.monotonic(), f.timestamp
        wait = (f.timestamp - s0) - (time.monotonic() - t0)
        if wait > 0:
            time.sleep(wait)
        yield fid, f


def main(argv: Sequence[str] | None = None) -> int:
    args = _parse(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    seq_dir = args.sequence if args.sequence is not None else import_bag(
        args.bag, args.out / "bag_import", args.rig, args.lidar_topic, args.odom_topic)
    rig, frames = read_sequence(seq_dir, args.frames, load_images=not args.lidar_only,
                                load_depth=not args.lidar_only)
    if args.rig is not None:
        rig = RigCalib.load(args.rig)
    lidar = True if args.lidar_only else (False if args.camera_only else None)
    camera = True if args.camera_only else (False if args.lidar_only else None)
    with contextlib.ExitStack() as stack:
        pipeline = stack.enter_context(Pipeline.from_export(args.export_dir, rig=rig, enable_lidar=lidar,
                                                            enable_camera=camera))
        sinks = []
        if args.mcap is not None:
            from runtime.viz.sinks import McapBag

            sinks.append(stack.enter_context(McapBag(args.mcap, rig)))
        if args.live:
            from runtime.viz.sinks import LiveView

            sinks.append(stack.enter_context(LiveView(rig, port=args.live_port, host=args.live_host)))
        if args.realtime:
            frames = _paced(frames)
        summary = replay(frames, pipeline, args.out, bev=not args.no_bev, video=args.video,
                         bev_range=args.bev_range, sinks=sinks)
    sys.stdout.write(format_latency(summary["latency_ms"]) + "\n")
    sys.stdout.write(f"{summary['frames']} frames, {summary['track_rows']} track rows, skips {summary['skips']}; "
                     f"wrote {args.out}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
