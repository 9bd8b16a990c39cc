"""Hydra configuration of jackal-ped: the schemas (:mod:`configs.schema`) and composition helpers.

Importing this package loads no config and touches no Hydra state. The entry points use::

    @hydra.main(version_base=configs.VERSION_BASE, config_path="configs", config_name="config")
    def main(cfg: DictConfig) -> None:
        conf = configs.to_dataclass(cfg)   # typed, semantically validated
        ...

    if __name__ == "__main__":
        configs.register_configs()
        main()

Tests and library code compose without an application::

    cfg = configs.compose_config(["detector=yolo_person", "split=test"])
"""
from pathlib import Path
import dataclasses
from typing import Any, List, Sequence, Union

from configs.schema import Config, register_configs

__all__ = ["CONFIG_DIR", "CONFIG_NAME", "VERSION_BASE", "Config", "register_configs", "compose_config",
           "to_dataclass", "group_options", "tracker_preset"]

#: Absolute path of this folder (the Hydra primary config directory).
CONFIG_DIR: Path = Path(__file__).resolve().parent
CONFIG_NAME = "config"
#: Hydra's ``version_base``: 1.3 defaults (no chdir into the run directory, ...).
VERSION_BASE = "1.3"


class _initialize:
    """``initialize_config_dir`` that also works while another Hydra is initialized (e.g. inside an app
    started by ``@hydra.main``): the outer one is set aside and put back on exit. Leaves no global state."""

    def __init__(self, config_dir: Union[str, Path, None]) -> None:
        self.config_dir = str(Path(config_dir).resolve()) if config_dir is not None else str(CONFIG_DIR)

    def __enter__(self) -> None:
        from hydra import initialize_config_dir
        from hydra.core.global_hydra import GlobalHydra

        register_configs()
        gh = GlobalHydra.instance()
        self._outer = gh.hydra if gh.is_initialized() else None
        if self._outer is not None:
            gh.clear()
        self._ctx = initialize_config_dir(config_dir=self.config_dir, version_base=VERSION_BASE,
                                          job_name="compose")
        self._ctx.__enter__()

    def __exit__(self, *exc: Any) -> None:
        from hydra.core.global_hydra import GlobalHydra

        self._ctx.__exit__(*exc)
        if self._outer is not None:
            GlobalHydra.instance().initialize(self._outer)


def compose_config(overrides: Sequence[str] = (), *, config_name: str = CONFIG_NAME,
                   config_dir: Union[str, Path, None] = None, validate: bool = True,
                   return_hydra_config: bool = False) -> Any:
    """Compose the config like the entry points do, with command-line style ``overrides``.

    Args:
        overrides: e.g. ``["detector=yolo_person", "trainer.lr=1e-3", "split=test"]``.
        config_name: primary config (``config``).
        config_dir: config folder, default :data:`CONFIG_DIR` (tests point it at a modified copy).
        validate: also run the semantic checks of the schemas (:func:`to_dataclass`); unknown keys, wrong
            types and bad enum values always fail at compose time.
        return_hydra_config: keep the ``hydra`` node.

    Returns:
        The composed ``omegaconf.DictConfig`` (struct mode: reading or writing an unknown key raises).

    Raises:
        hydra.errors.ConfigCompositionException, omegaconf.errors.ConfigKeyError / ValidationError: a bad
        override or config file; the message (or its ``__cause__``) names the full key.
        ValueError: a semantic check failed (``validate=True``); the message names the full key.
    """
    from hydra import compose

    with _initialize(config_dir):
        cfg = compose(config_name=config_name, overrides=list(overrides),
                      return_hydra_config=return_hydra_config)
    if validate:
        to_dataclass(cfg)
    return cfg


def to_dataclass(cfg: Any) -> Config:
    """The composed config as the typed root dataclass (:class:`configs.schema.Config`), interpolations
    resolved and ``__post_init__`` checks run; ``cfg.detector`` is a ``TANetPedConfig`` or a
    ``YoloPersonConfig``. A ``hydra`` node, if present, is ignored."""
    from omegaconf import DictConfig, OmegaConf, open_dict

    if not isinstance(cfg, DictConfig):
        raise TypeError(f"expected a composed DictConfig, got {type(cfg).__name__}")
    if "hydra" in cfg:
        cfg = cfg.copy()
        with open_dict(cfg):
            del cfg["hydra"]
    _check_known_keys(cfg, "")
    obj = OmegaConf.to_object(cfg)
    if not isinstance(obj, Config):
        raise TypeError(f"the config was not built on the {Config.__name__} schema (got {type(obj).__name__}); "
                        "compose it from configs/config.yaml")
    return obj


def _check_known_keys(node: Any, prefix: str) -> None:
    """Reject keys a schema does not declare. OmegaConf's struct mode already rejects them in the YAML files
    and in plain ``key=value`` overrides, but Hydra's ``+key=value`` / ``++key=value`` force-add past it, and
    ``OmegaConf.to_object`` would silently keep them as stray attributes."""
    from omegaconf import DictConfig, ListConfig, OmegaConf
    from omegaconf.errors import ConfigKeyError

    if isinstance(node, DictConfig):
        object_type = OmegaConf.get_type(node)
        if dataclasses.is_dataclass(object_type):
            known = {f.name for f in dataclasses.fields(object_type)}
            for key in node.keys():
                if key not in known:
                    raise ConfigKeyError(
                        f"Key '{key}' not in '{object_type.__name__}' (valid keys: {', '.join(sorted(known))})"
                        f"\n    full_key: {prefix}{key}")
        for key in node.keys():
            if not OmegaConf.is_missing(node, key):
                _check_known_keys(node._get_node(key), f"{prefix}{key}.")
    elif isinstance(node, ListConfig):
        for i in range(len(node)):
            if not OmegaConf.is_missing(node, i):
                _check_known_keys(node._get_node(i), f"{prefix[:-1]}[{i}].")


def group_options(group: str, config_dir: Union[str, Path, None] = None) -> List[str]:
    """Sorted option names of a config group, e.g. ``group_options("detector")``."""
    from hydra.core.global_hydra import GlobalHydra

    with _initialize(config_dir):
        return sorted(GlobalHydra.instance().config_loader().get_group_options(group))


def tracker_preset(name: str) -> dict:
    """The ``runtime.tracker`` section of the preset ``configs/runtime/tracker/<name>.yaml`` as a plain dict (the
    schema defaults with the preset's values, composed like ``runtime/tracker=<name>``)."""
    from omegaconf import OmegaConf

    cfg = compose_config([f"runtime/tracker={name}"])
    return OmegaConf.to_container(cfg.runtime.tracker, resolve=True)
