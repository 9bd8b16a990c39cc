"""Hydra configuration: composition, overrides, schema validation, group options, docs coverage."""
import dataclasses
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

import configs
from configs.schema import (
    Config, DatasetKind, Split, TANetPedConfig, TrainerConfig, RuntimeConfig, YoloPersonConfig,
)

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _no_global_hydra_left():
    assert not GlobalHydra.instance().is_initialized()
    yield
    assert not GlobalHydra.instance().is_initialized(), "a test left GlobalHydra initialized"


def _error_text(exc: BaseException) -> str:
    """The message of an exception and of everything it was raised from."""
    parts = []
    while exc is not None:
        parts.append(str(exc))
        exc = exc.__cause__ or exc.__context__
    return "\n".join(parts)


def _fails_naming(overrides, key, exc_types=(ConfigCompositionException, OmegaConfBaseException)):
    with pytest.raises(exc_types) as info:
        configs.compose_config(overrides)
    text = _error_text(info.value)
    assert key in text, text
    return text


# ------------------------------------------------------------------------------------------- composition


def test_import_registers_nothing():
    code = ("import configs\n"
            "from hydra.core.config_store import ConfigStore\n"
            "from hydra.core.global_hydra import GlobalHydra\n"
            "assert 'base_config.yaml' not in ConfigStore.instance().repo, 'registered at import'\n"
            "assert 'schema' not in ConfigStore.instance().repo, 'registered at import'\n"
            "assert not GlobalHydra.instance().is_initialized()\n")
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)


def test_default_composes():
    cfg = configs.compose_config()
    assert isinstance(cfg, DictConfig) and OmegaConf.is_struct(cfg)
    assert "hydra" not in cfg
    assert cfg.seed == 0 and cfg.split == "train" and cfg.work_dir == "outputs" and cfg.data_root == "data_cache"
    assert cfg.dataset.name == "sim" and cfg.dataset.kind == DatasetKind.sim
    assert cfg.detector.name == "tanet_ped"
    assert OmegaConf.get_type(cfg.detector) is TANetPedConfig
    assert OmegaConf.get_type(cfg.trainer) is TrainerConfig
    assert OmegaConf.get_type(cfg.runtime) is RuntimeConfig
    assert list(cfg.detector.voxel_size) == [0.2, 0.2, 3.0]
    assert list(cfg.detector.point_cloud_range) == [-10.0, -10.0, -0.6, 10.0, 10.0, 2.4]
    assert cfg.detector.max_points_per_pillar == 100 and cfg.detector.max_pillars == 12000
    assert (cfg.detector.anchor.l, cfg.detector.anchor.w, cfg.detector.anchor.h) == (0.8, 0.6, 1.73)
    assert list(cfg.detector.anchor.rotations) == [0.0, 1.5707963]
    assert (cfg.detector.matched_threshold, cfg.detector.unmatched_threshold) == (0.5, 0.35)
    assert cfg.trainer.batch_size == 2 and cfg.trainer.device == "auto"


def test_to_dataclass_typed_and_resolved():
    conf = configs.to_dataclass(configs.compose_config(["data_root=/data"]))
    assert isinstance(conf, Config)
    assert isinstance(conf.detector, TANetPedConfig)
    assert conf.split is Split.train and conf.split == "train" and f"{conf.split}" == "train"
    assert conf.dataset.root == "/data/sim" and conf.dataset.kitti.root == "/data/kitti"
    with pytest.raises(TypeError):
        configs.to_dataclass({"seed": 0})


def test_anchor_z_centre_is_derived_from_lidar_height():
    det = configs.to_dataclass(configs.compose_config()).detector
    assert det.floor_z == pytest.approx(-0.5)
    assert det.anchor_z_centre == pytest.approx(-0.5 + 1.73 / 2)
    assert det.grid_size == [100, 100, 1]
    assert "anchor_z_centre" not in configs.compose_config().detector  # never a stored key
    det = configs.to_dataclass(configs.compose_config(["detector.lidar_height=0.4"])).detector
    assert det.anchor_z_centre == pytest.approx(-0.4 + 1.73 / 2)


def test_dataclasses_construct_without_hydra():
    det = TANetPedConfig()
    assert det.anchor_z_centre == pytest.approx(0.365)
    assert YoloPersonConfig().num_classes == 1
    assert TrainerConfig().batch_size == 2
    assert RuntimeConfig().tracker.n_init == 3


# --------------------------------------------------------------------------------------------- overrides


@pytest.mark.parametrize("detector, schema", [("tanet_ped", TANetPedConfig), ("yolo_person", YoloPersonConfig),
                                              ("yolo_person_tiny", YoloPersonConfig)])
def test_detector_override(detector, schema):
    cfg = configs.compose_config([f"detector={detector}"])
    assert cfg.detector.name == detector
    assert OmegaConf.get_type(cfg.detector) is schema
    assert isinstance(configs.to_dataclass(cfg).detector, schema)


def test_yolo_options():
    full = configs.to_dataclass(configs.compose_config(["detector=yolo_person"])).detector
    tiny = configs.to_dataclass(configs.compose_config(["detector=yolo_person_tiny"])).detector
    assert (full.variant, tiny.variant) == ("yolov4", "yolov4-tiny")
    for d in (full, tiny):
        assert d.input_size == 416 and d.class_names == ["person"] and d.num_classes == 1


@pytest.mark.parametrize("split", ["train", "val", "test"])
def test_split_override(split):
    cfg = configs.compose_config([f"split={split}"])
    assert cfg.split == split
    assert configs.to_dataclass(cfg).split is Split[split]


def test_trainer_override():
    cfg = configs.compose_config(["trainer=smoke"])
    assert cfg.trainer.steps == 20 and cfg.trainer.num_workers == 0
    assert cfg.trainer.batch_size == 2  # inherited from the schema default
    cpu = configs.compose_config(["trainer=cpu"])
    assert cpu.trainer.device == "cpu"


def test_smoke_selects_the_tiny_simulated_dataset_unless_one_is_given():
    assert configs.compose_config(["trainer=smoke"]).dataset.name == "sim_smoke"
    for name in ("sim", "kitti_agv"):
        assert configs.compose_config([f"dataset={name}", "trainer=smoke"]).dataset.name == name
    sim = configs.to_dataclass(configs.compose_config(["trainer=smoke"])).dataset.simulator_config()
    assert sim.generation.splits["train"].sequences == 2 and sim.generation.workers == 1


def test_tanet_cpu_preset_narrows_tanet_only():
    conf = configs.to_dataclass(configs.compose_config(["detector=tanet_ped", "trainer=tanet_cpu"]))
    assert conf.trainer.device == "cpu" and conf.detector.arch.num_filters is not None
    assert conf.trainer.num_threads == 1  # one intra-op thread beside the DataLoader worker on two cores
    over = configs.to_dataclass(configs.compose_config(["trainer=tanet_cpu", "detector.arch.num_filters=[8,8,8]"]))
    assert over.detector.arch.num_filters == [8, 8, 8]  # the command line wins over the preset
    assert conf.detector.max_points_per_pillar == 32 and conf.detector.arch.layer_strides == [1, 2, 2]
    # TANet-only keys: with another detector composition fails naming the first of them
    _fails_naming(["detector=yolo_person", "trainer=tanet_cpu"], "detector.max_points_per_pillar")


def test_tanet_cpu_long_is_tanet_cpu_at_twice_the_steps():
    short = configs.to_dataclass(configs.compose_config(["detector=tanet_ped", "trainer=tanet_cpu"]))
    long = configs.to_dataclass(configs.compose_config(["detector=tanet_ped", "trainer=tanet_cpu_long"]))
    assert (long.trainer.steps, long.trainer.eval_every) == (2 * short.trainer.steps, short.trainer.eval_every)
    assert long.detector == short.detector
    same_schedule = dataclasses.replace(long.trainer, steps=short.trainer.steps, eval_every=short.trainer.eval_every)
    assert same_schedule == short.trainer


def test_sim_overrides_fail_naming_the_key():
    with pytest.raises(ValueError, match=r"dataset\.sim\.crowd\.cuont"):
        configs.compose_config(["+dataset.sim.crowd.cuont=[2,5]"])
    with pytest.raises(ValueError, match=r"dataset\.sim\.generation\.splits\.train\.frames"):
        configs.compose_config(["+dataset.sim.generation.splits.train.frames=many"])
    sim = configs.to_dataclass(configs.compose_config(["+dataset.sim.crowd.count=[2,5]"])).dataset.simulator_config()
    assert sim.crowd.count == (2.0, 5.0)


def test_combined_overrides_and_values():
    cfg = configs.compose_config(["detector=tanet_ped", "split=test", "trainer=smoke", "dataset=kitti_agv",
                                  "detector.nms_iou=0.4", "runtime.tracker.n_init=2", "seed=7"])
    assert (cfg.split, cfg.trainer.steps, cfg.dataset.kind, cfg.seed) == ("test", 20, DatasetKind.kitti_agv, 7)
    assert cfg.detector.nms_iou == 0.4 and cfg.runtime.tracker.n_init == 2


@pytest.mark.parametrize("dataset", ["sim", "sim_smoke", "kitti_agv", "robot"])
@pytest.mark.parametrize("detector", ["tanet_ped", "yolo_person", "yolo_person_tiny"])
@pytest.mark.parametrize("trainer", ["default", "smoke", "cpu"])
def test_every_combination_validates(dataset, detector, trainer):
    conf = configs.to_dataclass(configs.compose_config([f"dataset={dataset}", f"detector={detector}",
                                                        f"trainer={trainer}"]))
    assert conf.dataset.name == dataset and conf.detector.name == detector


def test_runtime_defaults():
    rt = configs.to_dataclass(configs.compose_config()).runtime
    assert (rt.fusion.thresh_vol, rt.fusion.r_dist, list(rt.fusion.lidar_range), rt.fusion.thresh_lidar) == \
        (0.25, 0.40, [3.0, 10.0], 0.5)
    c = rt.conversion
    assert (c.bins, c.depth_min, c.depth_max, c.l_offset, c.h_fix, c.l_fix, c.range_max) == \
        (100, 0.0, 5.0, 0.2, 1.8, 0.4, 5.0)
    t = rt.tracker  # the runtime's default tracker is the robot preset (configs/runtime/tracker/robot.yaml)
    assert (t.n_init, t.n_term, t.iou_threshold, t.metric, t.matcher, t.mode, t.lost_max_age_s, t.two_stage_score) == \
        (3, 3, 0.0, "giou_3d", "hungarian", "3d", 1.5, 0.6)
    assert len(t.noise_q) == 10 and len(t.noise_r) == 7
    thesis = configs.to_dataclass(configs.compose_config(["runtime/tracker=thesis"])).runtime.tracker
    assert (thesis.n_init, thesis.n_term, thesis.iou_threshold, thesis.metric, thesis.matcher, thesis.mode) == \
        (3, 3, 0.25, "iou_3d", "hungarian", "3d")
    assert thesis == type(thesis)()  # the thesis preset is the schema defaults


def test_tracker_presets_compose_and_build_trackers():
    from runtime.tracker import Tracker, TrackerParams, params_from_config

    assert set(configs.group_options("runtime/tracker")) >= {"thesis", "ab3dmot", "kitti_ped", "robot"}
    assert params_from_config(configs.tracker_preset("ab3dmot"))["*"] == TrackerParams.ab3dmot_pedestrian()
    assert params_from_config(configs.tracker_preset("thesis"))["*"] == TrackerParams.thesis()
    for name in ("kitti_ped", "robot"):
        Tracker.from_config(configs.tracker_preset(name)).step(np.zeros((0, 7)), np.zeros(0), 0.0)


def test_kitti_defaults():
    k = configs.to_dataclass(configs.compose_config(["dataset=kitti_agv"])).dataset.kitti
    assert k.height_shift == 1.23 and k.rotations_deg == [72.0, 144.0, 216.0, 288.0] and k.val_fraction == 0.5


# ------------------------------------------------------------------------------------------ bad configs


@pytest.mark.parametrize("override, key", [
    ("detector.voxel_sizee=[0.2,0.2,3]", "detector.voxel_sizee"),
    ("+detector.foo=1", "detector.foo"),
    ("++detector.anchor.hh=1.7", "detector.anchor.hh"),
    ("+seeed=1", "seeed"),
    ("trainer.stepz=5", "trainer.stepz"),
    ("runtime.tracker.n_initt=2", "runtime.tracker.n_initt"),
])
def test_unknown_key_fails_naming_it(override, key):
    _fails_naming([override], key)


def test_key_of_other_detector_fails():
    _fails_naming(["detector=yolo_person", "detector.voxel_size=[0.2,0.2,3.0]"], "detector.voxel_size")


@pytest.mark.parametrize("override, key", [
    ("detector.max_points_per_pillar=abc", "detector.max_points_per_pillar"),
    ("detector.voxel_size=abc", "detector.voxel_size"),
    ("trainer.lr=fast", "trainer.lr"),
    ("seed=zero", "seed"),
    ("split=tset", "split"),
    ("dataset.kind=nuscenes", "dataset.kind"),
    ("runtime.onnx.intra_op_threads=1.5", "runtime.onnx.intra_op_threads"),
])
def test_wrong_type_fails_naming_it(override, key):
    _fails_naming([override], key)


@pytest.mark.parametrize("overrides, key", [
    (["detector=yolo_person", "detector.variant=yolov5"], "detector.variant"),
    (["detector=yolo_person", "detector.input_size=400"], "detector.input_size"),
    (["detector.voxel_size=[0.3,0.2,3.0]"], "detector.voxel_size"),
    (["detector.point_cloud_range=[-10,-10,0.0,10,10,3.0]"], "detector.point_cloud_range"),
    (["detector.unmatched_threshold=0.6"], "detector.unmatched_threshold"),
    (["trainer.device=gpu"], "trainer.device"),
    (["runtime.tracker.matcher=auction"], "runtime.tracker.matcher"),
    (["runtime.fusion.lidar_range=[10,3]"], "runtime.fusion.lidar_range"),
    (["dataset=kitti_agv", "detector.lidar_height=0.6"], "dataset.kitti.height_shift"),
])
def test_semantic_checks_name_the_key(overrides, key):
    with pytest.raises(ValueError) as info:
        configs.compose_config(overrides)
    assert key in str(info.value)
    configs.compose_config(overrides, validate=False)  # types are fine: only the semantic check objects


def test_kitti_height_shift_follows_lidar_height():
    configs.compose_config(["dataset=kitti_agv", "detector.lidar_height=0.6", "dataset.kitti.height_shift=1.13"])


def _copy_configs(tmp_path: Path) -> Path:
    dst = tmp_path / "configs"
    for src in configs.CONFIG_DIR.rglob("*.yaml"):
        out = dst / src.relative_to(configs.CONFIG_DIR)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(src.read_text())
    return dst


@pytest.mark.parametrize("body, key", [
    ("voxel_sizee: [0.2, 0.2, 3.0]\n", "voxel_sizee"),
    ("max_points_per_pillar: lots\n", "max_points_per_pillar"),
    ("anchor:\n  hh: 1.7\n", "hh"),
])
def test_bad_yaml_file_fails_at_compose_naming_the_key(tmp_path, body, key):
    cdir = _copy_configs(tmp_path)
    (cdir / "detector" / "bad.yaml").write_text("defaults:\n  - /schema/detector/tanet_ped@_here_\n  - _self_\n\n"
                                                "name: bad\n" + body)
    with pytest.raises((ConfigCompositionException, OmegaConfBaseException)) as info:
        configs.compose_config(["detector=bad"], config_dir=cdir, validate=False)
    assert key in _error_text(info.value)


def test_unknown_option_lists_the_valid_ones():
    text = _fails_naming(["detector=tanet"], "detector")
    assert "tanet_ped" in text and "yolo_person" in text


# ----------------------------------------------------------------------------------------- group options


@pytest.mark.parametrize("group, expected", [
    ("dataset", ["kitti_agv", "robot", "sim", "sim_demo", "sim_smoke"]),
    ("detector", ["tanet_ped", "yolo_person", "yolo_person_tiny"]),
    ("trainer", ["cpu", "default", "smoke", "tanet_cpu", "tanet_cpu_long", "yolo_cpu"]),
    ("runtime", ["default"]),
    ("schema/detector", ["tanet_ped", "yolo_person"]),
])
def test_group_options(group, expected):
    assert configs.group_options(group) == expected


def test_compose_inside_an_initialized_hydra_restores_it(tmp_path):
    from hydra import initialize_config_dir

    cdir = _copy_configs(tmp_path)
    with initialize_config_dir(config_dir=str(cdir), version_base=configs.VERSION_BASE, job_name="outer"):
        outer = GlobalHydra.instance().hydra
        assert configs.compose_config(["split=val"]).split == "val"
        assert GlobalHydra.instance().hydra is outer


# ---------------------------------------------------------------------------------------- hydra.main app


APP = textwrap.dedent('''
    import hydra
    import configs

    @hydra.main(version_base=configs.VERSION_BASE, config_path=str(configs.CONFIG_DIR), config_name="config")
    def main(cfg):
        conf = configs.to_dataclass(cfg)
        print("RESULT", conf.split, conf.detector.name, conf.trainer.steps, type(conf.detector).__name__)

    if __name__ == "__main__":
        configs.register_configs()
        main()
''')


def _run_app(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess:
    (tmp_path / "app.py").write_text(APP)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "app.py", f"work_dir={tmp_path / 'out'}", *overrides],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)


def test_cli_like_the_entry_points(tmp_path):
    res = _run_app(tmp_path, "split=test", "detector=tanet_ped", "trainer=smoke")
    assert res.returncode == 0, res.stderr
    assert "RESULT test tanet_ped 20 TANetPedConfig" in res.stdout
    runs = list((tmp_path / "out" / "logs" / "app").iterdir())  # hydra.run.dir = ${work_dir}/logs/<job>/<time>
    assert len(runs) == 1 and (runs[0] / ".hydra" / "config.yaml").exists()


def test_cli_rejects_added_key(tmp_path):
    res = _run_app(tmp_path, "+detector.foo=1")
    assert res.returncode != 0 and "detector.foo" in res.stderr


# ----------------------------------------------------------------------------------------------- docs


def _leaf_keys(node, prefix=""):
    if isinstance(node, DictConfig):
        for k in node.keys():
            yield from _leaf_keys(node._get_node(k), f"{prefix}{k}.")
    else:  # a value or a list: documented as one key
        yield prefix[:-1]


def test_docs_list_every_key():
    doc = (REPO / "docs" / "config.md").read_text()
    missing = set()
    for det in configs.group_options("detector"):
        for key in _leaf_keys(configs.compose_config([f"detector={det}"])):
            if f"`{key}`" not in doc:
                missing.add(key)
    assert not missing, f"docs/config.md does not document: {sorted(missing)}"
