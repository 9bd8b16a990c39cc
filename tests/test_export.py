"""``python export.py`` (deploy/) and the torch-free runtime detectors (runtime/detector3d.py, detector2d.py,
onnx_meta.py).

Once per module: two tiny checkpoints in the trainer's format (a narrow TANet-ped on a 64 x 64 grid and a
1-class YOLOv4-tiny at 160 px, random weights: nothing is trained), then ``export.py`` as a subprocess. The
score thresholds of the export are picked from the PyTorch outputs so that a few dozen detections come out, far
from any tie. The exported files are then run in a child interpreter where importing torch fails.
"""
from __future__ import annotations

from _isolation import block_prelude

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Dict, Iterator, Tuple

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import configs
from deploy.checkpoints import TANET_NAMES, YOLO_NAMES, find_latest
from deploy.parity import ParityError, ParityResult, camera_batches, max_diff, simulate_val_frames

REPO = Path(__file__).resolve().parents[1]
#: Narrow TANet-ped on a 64 x 64 pillar grid.
TANET_OVERRIDES = ["detector=tanet_ped", "detector.arch.ta_boost_channels=8", "detector.arch.pillar_channels=8",
                   "detector.arch.layer_nums=[1,2,2]", "detector.arch.num_filters=[8,16,32]",
                   "detector.arch.upsample_filters=16", "detector.arch.psa_reduce_channels=4",
                   "detector.max_points_per_pillar=32", "detector.max_pillars=3000",
                   "detector.point_cloud_range=[-6.4,-6.4,-0.6,6.4,6.4,2.4]"]
# Non-default anchors, to show that detector.anchors travel into the ONNX metadata.
YOLO_OVERRIDES = ["detector=yolo_person_tiny", "detector.input_size=160",
                  "detector.anchors=[8,38,8,38,17,73,30,119,52,201,95,295]"]
N_FRAMES = 2  # export.parity_samples

# Blocks torch / open3d in the child (as tests/test_runtime_isolation.py), then runs the robot's detectors.
_CHILD = block_prelude() + r"""
import json
import numpy as np
from runtime.detector2d import Detector2D
from runtime.detector3d import Detector3D
from runtime.onnx_meta import ModelFileError
tanet, yolo, inputs, out, bad_dir = sys.argv[1:6]
d3 = Detector3D.from_onnx(tanet, intra_op_threads=1, inter_op_threads=1)
d2 = Detector2D.from_onnx(yolo, intra_op_threads=1, inter_op_threads=1)
data = np.load(inputs)
res = {}
n = int(data["n"])
for i in range(n):
    b, s = d3(data[f"cloud{i}"])
    res[f"boxes3d_{i}"], res[f"scores3d_{i}"] = b, s
    assert b.dtype == np.float64 and b.shape == (len(s), 7)
images = [data[f"image{k}"] for k in range(int(data["n_images"]))]
for k, (b, s) in enumerate(d2(images)):
    res[f"boxes2d_{k}"], res[f"scores2d_{k}"] = b, s
report = {"n3d": n, "n2d": len(images)}
e_b, e_s = d3(np.zeros((0, 4), np.float32))
nan_b, nan_s = d3(np.full((500, 4), np.nan, np.float32))
far_b, far_s = d3(np.array([[100.0, 0.0, 0.0, 1.0]], np.float32))
report["empty_3d"] = [list(e_b.shape), list(e_s.shape), list(nan_b.shape), list(nan_s.shape), list(far_b.shape)]
report["empty_2d"] = d2([])
def err(fn):
    try:
        fn()
    except Exception as e:
        return [type(e).__name__, str(e), isinstance(e, ModelFileError), isinstance(e, ValueError)]
    return None
report["channels"] = err(lambda: d2([images[0], images[0][:, :, :2]]))
report["bad_points"] = err(lambda: d3(np.zeros((10, 3), np.float32)))
report["yolo_as_3d"] = err(lambda: Detector3D.from_onnx(yolo))
report["tanet_as_2d"] = err(lambda: Detector2D.from_onnx(tanet))
for name in ("missing.onnx", "corrupt.onnx", "truncated.onnx", "nometa.onnx"):
    report[name] = err(lambda: Detector3D.from_onnx(f"{bad_dir}/{name}"))
report["modules"] = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "open3d", "models", "datasets"))
np.savez(out, **res)
print("REPORT" + json.dumps(report))
"""


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _env() -> Dict[str, str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
               OMP_NUM_THREADS="1")
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        env.pop(k, None)
    return env


def _save_checkpoint(cfg: Any, model: torch.nn.Module, path: Path, step: int) -> str:
    """``last.pt`` as the trainer writes it (the keys export.py reads)."""
    from training.checkpoint import FORMAT_VERSION, atomic_save, config_hash

    plain = OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)
    h = config_hash(plain)
    atomic_save({"format_version": FORMAT_VERSION, "step": step, "model": model.state_dict(), "config": plain,
                 "config_hash": h}, path)
    return h


def _threshold(scores: np.ndarray, k: int) -> float:
    """A threshold with about ``k`` scores above it, in the widest gap near rank ``k``."""
    s = np.sort(np.asarray(scores, np.float64).ravel())[::-1]
    lo, hi = max(k // 2, 1), min(2 * k, len(s) - 1)
    gaps = s[lo - 1:hi - 1] - s[lo:hi]
    i = lo + int(np.argmax(gaps))
    return float(0.5 * (s[i - 1] + s[i]))


def _tanet_reference(model: Any, det: Any, points: np.ndarray) -> Dict[str, torch.Tensor]:
    """Training's validation path (filter_range -> prepare_sample -> collate -> model)."""
    from datasets.augment import filter_range
    from datasets.sample import Boxes3D
    from models.tanet import build_grid, collate_samples, prepare_sample

    pts, _ = filter_range(points, Boxes3D.create(), det.point_cloud_range)
    batch = collate_samples([prepare_sample(pts, build_grid(det), None)])
    with torch.no_grad():
        return model(*batch.as_args())


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Dict[str, Any]:
    """Checkpoints, the export.py run and the inputs of the runtime checks."""
    from scipy.special import expit

    from models.tanet import build_tanet_from_config
    from models.yolo import build_yolo
    from models.yolo.loss import init_head_biases
    from runtime.yolo_post import YoloParams, decode_heads, preprocess_batch
    from training.tanet_task import build_arch

    tmp = tmp_path_factory.mktemp("export")
    work, data = tmp / "work", tmp / "data"
    common = ["trainer=smoke", f"work_dir={work}", f"data_root={data}"]
    torch.manual_seed(0)
    # TANet-ped
    cfg3 = configs.compose_config([*common, *TANET_OVERRIDES])
    conf3 = configs.to_dataclass(cfg3)
    det3 = conf3.detector
    tanet = build_tanet_from_config(det3, build_arch(det3)).eval()
    hash3 = _save_checkpoint(cfg3, tanet, work / "train" / "tanet_ped" / "unit" / "last.pt", step=7)
    frames = simulate_val_frames(conf3.dataset, N_FRAMES, with_cameras=True)
    clouds = [f.points for f in frames]
    ref0 = _tanet_reference(tanet, det3, clouds[0])
    thr3 = _threshold(expit(ref0["cls_fine"].numpy()), 40)
    # YOLOv4-tiny
    cfg2 = configs.compose_config([*common, *YOLO_OVERRIDES])
    det2 = configs.to_dataclass(cfg2).detector
    yolo = build_yolo(det2.variant, det2.num_classes)
    params2 = YoloParams.for_variant(det2.variant, **det2.params_overrides())  # the config's anchors
    init_head_biases(yolo, params2)
    yolo.eval()
    hash2 = _save_checkpoint(cfg2, yolo, work / "train" / "yolo_person_tiny" / "unit" / "last.pt", step=5)
    images = [im for b in camera_batches(frames) for im in b]
    batch, _ = preprocess_batch(images, det2.input_size)
    with torch.no_grad():
        _, scores = decode_heads([o.numpy() for o in yolo(torch.from_numpy(batch))], params2)
    thr2 = _threshold(scores, 12)
    # export.py
    cmd = [sys.executable, str(REPO / "export.py"), f"work_dir={work}", f"data_root={data}",
           f"export.parity_samples={N_FRAMES}", f"runtime.lidar_score_threshold={thr3:.9f}",
           f"runtime.camera_score_threshold={thr2:.9f}", "runtime.tracker.n_init=2"]
    res = subprocess.run(cmd, cwd=tmp, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stdout[-6000:]
    out = work / "export"
    inputs = tmp / "inputs.npz"
    np.savez(inputs, n=len(clouds), n_images=len(images), **{f"cloud{i}": c for i, c in enumerate(clouds)},
             **{f"image{k}": im for k, im in enumerate(images)})
    return {"tmp": tmp, "work": work, "out": out, "log": res.stdout, "tanet": tanet, "det3": det3, "yolo": yolo,
            "det2": det2, "clouds": clouds, "images": images, "thr3": thr3, "thr2": thr2, "hash3": hash3,
            "hash2": hash2, "inputs": inputs, "cfg3": cfg3}


# ------------------------------------------------------------------------------------------------ export.py


def test_export_writes_models_runtime_json_and_report(exported: Dict[str, Any]) -> None:
    import onnx

    out = exported["out"]
    for name in ("tanet_ped.onnx", "yolo_person.onnx", "runtime.json", "export_report.json"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*.tmp")) and not list(out.glob("*parity_failed*"))
    for name in ("tanet_ped.onnx", "yolo_person.onnx"):
        model = onnx.load(str(out / name))
        onnx.checker.check_model(model, full_check=True)
        assert {o.domain: o.version for o in model.opset_import}.get("", 18) == 18
    runtime = json.loads((out / "runtime.json").read_text())
    expected = OmegaConf.to_container(configs.compose_config(["runtime.tracker.n_init=2"]).runtime, resolve=True)
    expected["lidar_score_threshold"] = pytest.approx(exported["thr3"], abs=1e-8)
    expected["camera_score_threshold"] = pytest.approx(exported["thr2"], abs=1e-8)
    assert runtime == expected and runtime["tracker"]["n_init"] == 2
    report = json.loads((out / "export_report.json").read_text())
    assert set(report["models"]) == {"tanet_ped", "yolo_person"} and report["skipped"] == []
    for key, h in (("tanet_ped", exported["hash3"]), ("yolo_person", exported["hash2"])):
        entry = report["models"][key]
        p = entry["parity"]
        assert entry["config_hash"] == h and p["passed"] and p["samples"] >= N_FRAMES
        assert p["raw_max_abs"] < 1e-4 and p["scores_max_abs"] < 1e-5 and p["boxes_max_scaled"] < 1e-4
        assert p["detections_match"] and p["detections_torch"] > 0 and p["detections_max_abs"] < 1e-3
    assert report["models"]["tanet_ped"]["step"] == 7 and report["models"]["yolo_person"]["variant"] == "yolov4-tiny"


def test_metadata_round_trip(exported: Dict[str, Any]) -> None:
    from models.tanet import build_anchor_spec, build_grid
    from runtime.onnx_meta import PREFIX, MetaKey, TANetMeta, YoloMeta, read_metadata
    from runtime.yolo_post import YoloParams

    det3, det2 = exported["det3"], exported["det2"]
    raw3 = read_metadata(exported["out"] / "tanet_ped.onnx")
    assert all(k.startswith(PREFIX) for k in MetaKey.TANET + MetaKey.YOLO) and set(MetaKey.TANET) <= set(raw3)
    m3 = TANetMeta.from_metadata(raw3, "tanet_ped.onnx")
    assert m3.to_metadata() == {k: v for k, v in raw3.items() if k.startswith(PREFIX)}
    assert m3.grid == build_grid(det3) and m3.anchor_spec == build_anchor_spec(det3) and m3.anchor_stride == 1
    assert m3.grid.nx == 64 and m3.grid.max_points_per_pillar == 32 and m3.grid.max_pillars == 3000
    p = m3.postprocess
    assert p.score_threshold == pytest.approx(exported["thr3"], abs=1e-8)
    assert (p.nms_iou, p.pre_nms_top_k, p.max_detections, p.dir_offset, p.num_dir_bins) == (
        det3.nms_iou, det3.pre_nms_top_k, det3.max_detections, det3.dir_offset, det3.num_dir_bins)
    assert m3.class_names == ("Pedestrian",) and m3.input_names == ("features", "mask", "means", "coords")
    assert m3.export.config_hash == exported["hash3"] and m3.export.opset == 18 and m3.export.step == 7
    m2 = YoloMeta.from_metadata(read_metadata(exported["out"] / "yolo_person.onnx"), "yolo_person.onnx")
    anchors = tuple(zip(det2.anchors[0::2], det2.anchors[1::2]))  # detector.anchors travel in the metadata
    assert anchors and anchors != YoloParams.yolov4_tiny().anchors
    assert m2.params == YoloParams.yolov4_tiny(num_classes=1, input_size=160, conf_threshold=m2.params.conf_threshold,
                                               nms_iou=det2.nms_iou, anchors=anchors)
    assert m2.params.conf_threshold == pytest.approx(exported["thr2"], abs=1e-8)
    assert m2.output_names == ("head_s16", "head_s32") and m2.class_names == ("person",)
    assert m2.export.config_hash == exported["hash2"] and m2.export.detector_name == "yolo_person_tiny"


# ------------------------------------------------------------------------------------------ runtime, no torch


def _bad_files(folder: Path, exported: Dict[str, Any]) -> None:
    import onnx

    folder.mkdir(exist_ok=True)
    good = (exported["out"] / "tanet_ped.onnx").read_bytes()
    (folder / "corrupt.onnx").write_bytes(b"this is not an onnx protobuf \x00\xff" * 50)
    (folder / "truncated.onnx").write_bytes(good[: len(good) // 3])
    model = onnx.load(str(exported["out"] / "tanet_ped.onnx"))
    del model.metadata_props[:]
    onnx.save(model, str(folder / "nometa.onnx"))


@pytest.fixture(scope="module")
def child(exported: Dict[str, Any]) -> Tuple[Dict[str, Any], Dict[str, np.ndarray]]:
    bad = exported["tmp"] / "bad"
    _bad_files(bad, exported)
    out = exported["tmp"] / "child_out.npz"
    res = subprocess.run([sys.executable, "-c", _CHILD, str(exported["out"] / "tanet_ped.onnx"),
                          str(exported["out"] / "yolo_person.onnx"), str(exported["inputs"]), str(out), str(bad)],
                         cwd=REPO, env=_env(), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-4000:]
    report = json.loads(res.stdout.split("REPORT", 1)[1])
    with np.load(out) as z:
        arrays = {k: z[k] for k in z.files}
    return report, arrays


def test_runtime_detectors_match_torch_predict(exported: Dict[str, Any], child: Tuple[Dict[str, Any], Dict]) -> None:
    """Detector3D / Detector2D (torch blocked) == training's predict paths, on the simulated val frames."""
    from models.tanet import build_anchors, predict
    from runtime.postprocess3d import PostProcess3DParams
    from training.tanet_task import build_arch
    from training.yolo_task import predict as yolo_predict
    from runtime.yolo_post import YoloParams

    report, arrays = child
    assert report["modules"] == []
    det3 = exported["det3"]
    params3 = PostProcess3DParams(score_threshold=exported["thr3"], nms_iou=det3.nms_iou,
                                  pre_nms_top_k=det3.pre_nms_top_k, max_detections=det3.max_detections,
                                  dir_offset=det3.dir_offset, num_dir_bins=det3.num_dir_bins, vote_iou=det3.vote_iou,
                                  iou_alpha=det3.iou_score_alpha)
    anchors = build_anchors(det3, build_arch(det3))
    total = 0
    for i, cloud in enumerate(exported["clouds"]):
        boxes, scores = predict(_tanet_reference(exported["tanet"], det3, cloud), anchors, params3)[0]
        got_b, got_s = arrays[f"boxes3d_{i}"], arrays[f"scores3d_{i}"]
        assert got_b.shape == boxes.shape
        np.testing.assert_allclose(got_s, scores, atol=1e-5)
        np.testing.assert_allclose(got_b, boxes, atol=1e-3)
        total += len(boxes)
    assert total > 0
    det2 = exported["det2"]
    params2 = YoloParams.for_variant(det2.variant, conf_threshold=exported["thr2"], **det2.params_overrides())
    refs = yolo_predict(exported["yolo"], exported["images"], params2)
    assert report["n2d"] == len(refs) and sum(len(r) for r in refs) > 0
    for k, ref in enumerate(refs):
        xyxy = np.column_stack([ref[:, :2], ref[:, :2] + ref[:, 2:4]]).reshape(-1, 4)
        np.testing.assert_allclose(arrays[f"boxes2d_{k}"], xyxy, atol=1e-2)
        np.testing.assert_allclose(arrays[f"scores2d_{k}"], ref[:, 4], atol=1e-5)
        h, w = exported["images"][k].shape[:2]
        b = arrays[f"boxes2d_{k}"]
        assert np.all(b[:, [0, 2]] <= w) and np.all(b[:, [1, 3]] <= h) and np.all(b >= 0)


def test_runtime_degenerate_inputs(child: Tuple[Dict[str, Any], Dict]) -> None:
    report, _ = child
    assert report["empty_3d"] == [[0, 7], [0], [0, 7], [0], [0, 7]]
    assert report["empty_2d"] == []
    name, msg, is_model_err, is_value_err = report["channels"]
    assert is_value_err and "image 1" in msg and "3 channels" in msg
    assert report["bad_points"][3] and "(N, 4)" in report["bad_points"][1]


def test_runtime_bad_model_files_name_the_file(exported: Dict[str, Any], child: Tuple[Dict[str, Any], Dict]) -> None:
    report, _ = child
    bad = exported["tmp"] / "bad"
    for name, words in (("missing.onnx", "no such"), ("corrupt.onnx", "not a loadable ONNX"),
                        ("truncated.onnx", "not a loadable ONNX"), ("nometa.onnx", "no jackal_ped metadata")):
        typ, msg, is_model_err, is_value_err = report[name]
        assert typ == "ModelFileError" and is_model_err and is_value_err, (name, report[name])
        assert str(bad / name) in msg and words in msg, (name, msg)
    typ, msg, is_model_err, _ = report["yolo_as_3d"]
    assert is_model_err and "yolo_person.onnx" in msg and "'yolo_person' model, expected a 'tanet_ped'" in msg
    typ, msg, is_model_err, _ = report["tanet_as_2d"]
    assert is_model_err and "tanet_ped.onnx" in msg and "expected a 'yolo_person'" in msg


# -------------------------------------------------------------------------------------------- in-process units


def test_find_latest_and_nothing_to_export(tmp_path: Path) -> None:
    from deploy.export_all import resolve_checkpoints
    from deploy.checkpoints import CheckpointError

    def touch(rel: str, mtime: float) -> Path:
        p = tmp_path / "train" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"x")
        os.utime(p, (mtime, mtime))
        return p

    assert find_latest(tmp_path, YOLO_NAMES)[0] is None
    touch("yolo_person/a/last.pt", 1000)
    newest = touch("yolo_person_tiny/b/last.pt", 2000)
    touch("yolo_person/c/best.pt", 3000)  # not a last.pt
    assert find_latest(tmp_path, YOLO_NAMES)[0] == newest
    conf = configs.to_dataclass(configs.compose_config([f"work_dir={tmp_path}"]))
    assert resolve_checkpoints(conf) == (None, newest)  # TANet-ped skipped
    empty = configs.to_dataclass(configs.compose_config([f"work_dir={tmp_path / 'none'}"]))
    with pytest.raises(FileNotFoundError, match="nothing to export") as e:
        resolve_checkpoints(empty)
    assert all(str(tmp_path / "none" / "train" / n) in str(e.value) for n in TANET_NAMES + YOLO_NAMES)
    given = configs.to_dataclass(configs.compose_config([f"work_dir={tmp_path}", "export.tanet_ckpt=/no/such.pt"]))
    with pytest.raises(CheckpointError, match="export.tanet_ckpt='/no/such.pt'"):
        resolve_checkpoints(given)


def test_parity_figures_and_failure() -> None:
    a = np.array([[0.0, 1.0, 400.0, np.inf]])
    assert max_diff(a, a) == (0.0, 0.0)
    b = a + np.array([[1e-3, 0.0, 0.4, 0.0]])
    abs_, scaled = max_diff(b, a)
    assert abs_ == pytest.approx(0.4) and scaled == pytest.approx(1e-3)
    assert max_diff(b, a, scale="row")[1] == pytest.approx(1e-3)  # row scale 400: 0.4 / 400
    assert max_diff(a[:, :3] + 0.2, a[:, :3], scale="tensor")[1] == pytest.approx(0.2 / 400)
    assert max_diff(np.array([1.0, np.nan]), np.array([1.0, 2.0]))[0] == float("inf")
    ok = ParityResult(model="m", samples=1, tolerance=1e-3, raw_max_scaled=1e-4)
    assert ok.check().passed and ok.to_dict()["passed"]
    with pytest.raises(ParityError, match="export.parity_tolerance=0.001"):
        ParityResult(model="m", samples=1, tolerance=1e-3, boxes_max_scaled=2e-3).check()


def test_onnx_mish_is_mish() -> None:
    """YOLOv4 is exported with Mish rewritten for ONNX Runtime (deploy/export_yolo.py): same function."""
    from deploy.export_yolo import OnnxMish, onnx_friendly
    from models.yolo.layers import CSPStage

    x = torch.linspace(-80.0, 80.0, 20001, dtype=torch.float32)
    ref = torch.nn.functional.mish(x)
    assert torch.allclose(OnnxMish()(x), ref, rtol=1e-6, atol=1e-6) and torch.isfinite(OnnxMish()(x)).all()
    stage = CSPStage(8, 16, 1, first=True).eval()
    friendly = onnx_friendly(stage)
    assert any(isinstance(m, torch.nn.Mish) for m in stage.modules())
    assert not any(isinstance(m, torch.nn.Mish) for m in friendly.modules())
    inp = torch.randn(1, 8, 16, 16)
    with torch.no_grad():
        assert torch.allclose(friendly(inp), stage(inp), atol=1e-5)


# ------------------------------------------------------------------------------------- INT8 / FP16 variants


@pytest.fixture(scope="module")
def quantized(exported: Dict[str, Any]) -> Dict[str, Any]:
    """``export.py export.quantize=int8+fp16`` on the same checkpoints, into its own folder."""
    out = exported["tmp"] / "export_q"
    cmd = [sys.executable, str(REPO / "export.py"), f"work_dir={exported['work']}",
           f"data_root={exported['tmp'] / 'data'}", "export.parity_samples=1", "export.quantize=int8+fp16",
           "export.int8.calibration_frames=4", f"export.out_dir={out}",
           f"runtime.lidar_score_threshold={exported['thr3']:.9f}",
           f"runtime.camera_score_threshold={exported['thr2']:.9f}"]
    res = subprocess.run(cmd, cwd=exported["tmp"], env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-6000:]
    return {"out": out, "log": res.stdout, "cmd": cmd}


def test_quantized_variants_carry_the_metadata_and_a_report(quantized: Dict[str, Any]) -> None:
    import onnx

    from deploy.quantize import PRECISION_KEY
    from runtime.onnx_meta import PREFIX, read_metadata

    out = quantized["out"]
    for name in ("tanet_ped", "yolo_person"):
        fp32 = {k: v for k, v in read_metadata(out / f"{name}.onnx").items() if k.startswith(PREFIX)}
        for v in ("int8", "fp16"):
            path = out / f"{name}.{v}.onnx"
            meta = {k: x for k, x in read_metadata(path).items() if k.startswith(PREFIX)}
            precision = json.loads(meta.pop(PRECISION_KEY))
            assert meta == fp32 and precision["variant"] == v, (name, v)
        model = onnx.load(str(out / f"{name}.int8.onnx"))
        ops = {n.op_type for n in model.graph.node}
        assert {"QuantizeLinear", "DequantizeLinear"} <= ops and "If" not in ops
        assert any(t.data_type == onnx.TensorProto.INT8 and len(t.dims) == 4 for t in model.graph.initializer)
    report = json.loads((out / "quantize_report.json").read_text())
    assert report["variants"] == ["int8", "fp16"]
    for name, keys in (("tanet_ped", ("ap3d@0.25/roi10", "ap3d@0.50/roi10", "ms_per_sweep")),
                       ("yolo_person", ("AP50", "ms_batch1", "ms_batch5"))):
        assert set(report["accuracy"][name]) == {"fp32", "int8", "fp16"}
        for v, figs in report["accuracy"][name].items():
            assert all(k in figs for k in keys), (name, v, figs)
            assert figs["ms_per_sweep" if name == "tanet_ped" else "ms_batch1"] > 0
    assert report["models"]["tanet_ped"]["int8"]["calibration_samples"] >= 1


def test_int8_detectors_follow_the_fp32_ones(exported: Dict[str, Any], quantized: Dict[str, Any]) -> None:
    """Random weights quantise worse than trained ones, so only a coarse agreement is asserted here; the accuracy
    on trained models is what quantize_report.json measures."""
    from runtime.detector2d import Detector2D
    from runtime.detector3d import Detector3D

    out = quantized["out"]
    d32, d8 = (Detector3D.from_onnx(out / f, intra_op_threads=1) for f in ("tanet_ped.onnx", "tanet_ped.int8.onnx"))
    for cloud in exported["clouds"]:
        a, b = d32.raw(cloud)["cls_fine"].ravel(), d8.raw(cloud)["cls_fine"].ravel()
        assert np.corrcoef(a, b)[0, 1] > 0.9
    y32, y8 = (Detector2D.from_onnx(out / f, intra_op_threads=1) for f in ("yolo_person.onnx", "yolo_person.int8.onnx"))
    from runtime.yolo_post import preprocess_batch

    batch, _ = preprocess_batch(exported["images"][:2], y32.input_size)
    for a, b in zip(y32.raw(batch), y8.raw(batch)):
        assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.9


def test_pipeline_and_eval_pick_the_variant(exported: Dict[str, Any], quantized: Dict[str, Any]) -> None:
    from evaluation.run_eval import EvalInputError, load_pipeline_parts
    from runtime.pipeline import Frame, Pipeline

    out = quantized["out"]
    pipe = Pipeline.from_export(out, variant="int8", overrides={"pipeline": {"camera_mode": "async"}})
    with pipe:
        assert pipe.det3d.path.endswith("tanet_ped.int8.onnx") and pipe.det2d.path.endswith("yolo_person.int8.onnx")
        assert pipe.params.camera_mode == "async"
        pipe.step(Frame(timestamp=0.0, points=exported["clouds"][0]))
    cfg = json.loads((out / "runtime.json").read_text())
    cfg["onnx"]["variant_lidar"] = "fp16"
    (out / "runtime.json").write_text(json.dumps(cfg))
    with Pipeline.from_export(out, enable_camera=False) as p:
        assert p.det3d.path.endswith("tanet_ped.fp16.onnx")
    _, d3, d2 = load_pipeline_parts(out, variant="int8")
    assert d3.path.endswith("tanet_ped.int8.onnx") and d2.path.endswith("yolo_person.int8.onnx")
    with pytest.raises(EvalInputError, match="export.quantize=int8"):
        load_pipeline_parts(exported["out"], variant="int8")  # the plain export has no INT8 files


def test_reexport_without_quantize_removes_stale_variants(quantized: Dict[str, Any]) -> None:
    out = quantized["out"]
    cmd = [c for c in quantized["cmd"] if not c.startswith("export.quantize=")] + ["export.parity_samples=0"]
    res = subprocess.run(cmd, cwd=out.parent, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-4000:]
    assert not list(out.glob("*.int8.onnx")) and not list(out.glob("*.fp16.onnx")) and "removed" in res.stdout
    assert not (out / "quantize_report.json").exists() or "variants" in (out / "quantize_report.json").read_text()


def test_camera_recall_runs_the_exported_yolo(exported: Dict[str, Any], tmp_path: Path) -> None:
    """evaluation.camera_recall on a COCO json whose people are the exported model's own detections plus one
    box no detection is near: every detection finds its person, none is false, the extra box is missed."""
    from dataclasses import replace

    from evaluation.camera_recall import run
    from runtime.detector2d import Detector2D
    from test_camera_recall import write_coco

    det = Detector2D.from_onnx(exported["out"] / "yolo_person.onnx", intra_op_threads=1)
    lo = 0.5 * exported["thr2"]
    det.params = replace(det.params, conf_threshold=lo)
    images = exported["images"][:3]
    found = [boxes for boxes, _ in det(images)]
    h, w = images[0].shape[:2]
    extra = np.array([[w - 4.0, h - 9.0, w - 1.0, h - 1.0]])  # 3 x 8 px in a corner
    gts = [np.vstack([b, extra]) if k == 0 else b for k, b in enumerate(found)]
    rep = run(exported["out"], write_coco(tmp_path / "split", images, [g.tolist() for g in gts]), [lo, 1.0])
    n = sum(len(b) for b in found)
    assert n > 0 and rep["images"] == 3 and rep["people"] == n + 1
    assert rep["recall@0.5"][f"{lo:g}"] == pytest.approx(n / (n + 1))
    assert rep["recall@0.5"]["1"] == 0.0
    assert rep["false_per_image"][f"{lo:g}"] == 0.0
    assert rep["by_size"]["small"]["people"] >= 1
