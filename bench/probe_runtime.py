"""Reliability probes of the robot runtime, as a new user would try them: bad clouds, depth units, poses,
timestamps, a long sensor gap, broken runtime.json and ONNX files. Prints one Markdown table (probe, behaviour,
verdict).

    .venv/bin/python bench/probe_runtime.py --export-dir outputs/export
"""
import argparse
import io
import json
import logging
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from runtime.pipeline import Pipeline, Frame
from runtime.config import RuntimeConfigError
buf = io.StringIO(); h = logging.StreamHandler(buf); logging.getLogger().addHandler(h); logging.getLogger().setLevel(logging.WARNING)
ap = argparse.ArgumentParser(description='Reliability probes of the robot runtime (issue 17): prints a Markdown table.')
ap.add_argument('--export-dir', type=Path, default=Path('outputs/export'))
EXP = ap.parse_args().export_dir
rows = []
def rec(probe, behaviour, ok):
    rows.append((probe, behaviour, "ok" if ok else "PROBLEM"))
def lastlog():
    s = buf.getvalue().strip().split('\n'); buf.truncate(0); buf.seek(0); return s[-1][:160] if s and s[0] else ''
rng = np.random.default_rng(0)
def cloud(n=60000):
    return np.column_stack([rng.uniform(-10, 10, (n, 2)), rng.uniform(-0.5, 1.2, n), rng.uniform(0, 1, n)]).astype(np.float32)
def depths(v=3000): return [np.full((480, 640), v, np.uint16) for _ in range(5)]
def imgs(): return [np.zeros((480, 640, 3), np.uint8) for _ in range(5)]
with Pipeline.from_export(EXP, overrides={"pipeline": {"parallel": False}}) as p:
    p.step(Frame(0.0, cloud()[:, :3])); rec("(N, 3) cloud", f"LiDAR runs, skips={dict(p.skips)}; log: {lastlog()}", p.skips.get("no_intensity") == 1)
    p.reset(); p.step(Frame(0.0, cloud(), imgs(), depths(3))); rec("depth in metres cast to uint16", f"skips={dict(p.skips)}; log: {lastlog()}", p.skips.get("implausible_depth") == 5)
    p.reset(); p.step(Frame(0.0, cloud(), imgs(), depths(32600))); rec("depth in 0.1 mm units", f"skips={dict(p.skips)}; log: {lastlog()}", p.skips.get("implausible_depth") == 5)
    p.reset(); big = cloud(2_000_000); t0 = time.perf_counter(); p.step(Frame(0.0, big)); dt = time.perf_counter() - t0
    rec("2,000,000-point cloud", f"{dt*1000:.0f} ms, skips={dict(p.skips)}; log: {lastlog()}", p.skips.get("too_many_points") == 1 and dt < 2)
    p.reset(); T = np.eye(4); T[0, 3] = 5.0; p.step(Frame(0.0, cloud(), pose=T)); p.step(Frame(0.1, cloud(), pose=None))
    rec("pose missing mid-run", f"skips={dict(p.skips)}; log: {lastlog()}", p.skips.get("pose_missing") == 1)
    p.reset(); p.step(Frame(1.0, cloud())); out = p.step(Frame(0.5, cloud())); rec("timestamp backwards", f"frame ignored, skips={dict(p.skips)}", p.skips.get("timestamp_backwards") == 1)
    try: p.step(Frame(float('nan'), cloud())); rec("NaN timestamp", "no error", False)
    except ValueError as e: rec("NaN timestamp", f"ValueError: {e}", True)
    try: p.step(Frame(2.0, cloud(), imgs()[:3], depths()[:3])); rec("3 images for a 5-camera rig", "no error", False)
    except ValueError as e: rec("3 images for a 5-camera rig", f"ValueError: {str(e)[:100]}", True)
    p.reset(); p.step(Frame(0.0, np.full((1000, 4), np.nan, np.float32))); rec("all-NaN cloud", f"skips={dict(p.skips)}", p.skips.get("empty_points") == 1)
    p.reset(); p.step(Frame(0.0, cloud(), imgs(), depths(0))); rec("depth all zeros (no measurement)", f"skips={dict(p.skips)} (not judged: nothing measured)", True)
# tracker gap
from runtime.tracker import Tracker, TrackerParams
tr = Tracker(TrackerParams.thesis())
for k in range(20): tr.step(np.array([[2 + 0.1 * k, 0, -0.6, 0.6, 0.6, 1.7, 0]]), [0.9], 0.1 * k)
out = tr.step(np.zeros((0, 7)), [], 1.9 + 10); rec("10 s sensor gap (thesis tracker)", f"{len(out)} tracks reported after the gap; log: {lastlog()}", len(out) == 0)
# runtime.json
d = Path(tempfile.mkdtemp()); 
for f in EXP.iterdir(): shutil.copy(f, d / f.name)
rt = json.loads((EXP / 'runtime.json').read_text())
def try_json(name, text):
    (d / 'runtime.json').write_text(text)
    try:
        Pipeline.from_export(d).close(); rec(name, "loaded", name.startswith("runtime.json without"))
    except (RuntimeConfigError, FileNotFoundError, ValueError) as e:
        rec(name, f"{type(e).__name__}: {str(e)[:150]}", True)
try_json("runtime.json truncated", json.dumps(rt)[:300])
r2 = dict(rt); r2.pop('tracker'); try_json("runtime.json without the tracker section (defaults)", json.dumps(r2))
r3 = json.loads(json.dumps(rt)); r3['lidar_score_threshold'] = -5; try_json("runtime.json lidar_score_threshold=-5", json.dumps(r3))
r4 = json.loads(json.dumps(rt)); r4['lidar_score_threshold'] = "0.5"; try_json("runtime.json threshold as a string", json.dumps(r4))
r5 = json.loads(json.dumps(rt)); r5['tracker']['n_term'] = 0; try_json("runtime.json tracker.n_term=0", json.dumps(r5))
(d / 'runtime.json').write_text(json.dumps(rt)); (d / 'tanet_ped.onnx').write_bytes(b'garbage' * 100)
try:
    Pipeline.from_export(d).close(); rec("corrupt tanet_ped.onnx", "loaded", False)
except Exception as e: rec("corrupt tanet_ped.onnx", f"{type(e).__name__}: {str(e)[:150]}", True)
print("| probe | behaviour | verdict |\n|---|---|---|")
for r in rows: print("| " + " | ".join(x.replace("|", "/") for x in r) + " |")
