"""Hydra registration and in-process composition of the app's config (app layer).

``rawslam_exp.config`` holds the schemas of the switch groups and comes first in the data flow; the
backbones' own schemas (``backbones.schemas``) come later, so the two are registered together here, where
both are below. ``compose`` is what tests, notebooks and benchmarks use to get the exact config the CLI would.
"""
from __future__ import annotations

from hydra.core.config_store import ConfigStore

from backbones.schemas import SCHEMAS
from rawslam_exp.config import CONF_DIR, normalize_overrides
from rawslam_exp.config import register_configs as register_switch_schemas


def register_configs() -> None:
    """Register every schema in Hydra's ConfigStore: the switch groups' and one per backbone."""
    register_switch_schemas()
    cs = ConfigStore.instance()
    for name, node in SCHEMAS.items():
        cs.store(group="backbone", name=name, node=node)


def compose(overrides: list[str] | None = None, *, return_hydra_config: bool = False):
    """Compose the app's config in-process (tests, notebooks, benchmarks) exactly as the CLI would."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=normalize_overrides(list(overrides or [])),
                             return_hydra_config=return_hydra_config)
