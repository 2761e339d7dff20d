"""The Hydra task: validate the composed configuration, show it, and run it."""
from __future__ import annotations

from omegaconf import DictConfig, OmegaConf
from rich.tree import Tree

from rawslam_exp.config import alpha_threshold_for_bits
from rawslam_exp.console import console


def config_tree(cfg: DictConfig) -> Tree:
    """The composed config as a rich tree, one branch per top-level key."""
    tree = Tree("[bold]config[/bold]")

    def add(node, branch):
        for key, value in node.items():
            if OmegaConf.is_dict(value):
                add(value, branch.add(f"[cyan]{key}[/cyan]"))
            else:
                branch.add(f"[cyan]{key}[/cyan]: {value.value if hasattr(value, 'value') else value}")

    add(cfg, tree)
    return tree


def validate_config(cfg: DictConfig) -> None:
    """Checks a schema cannot express: cross-key consistency. Errors name the key and the expected value."""
    bits = cfg.bitdepth.bits
    expected = alpha_threshold_for_bits(bits)
    if abs(cfg.bitdepth.alpha_threshold - expected) > 1e-12:
        raise ValueError(f"bitdepth.alpha_threshold: expected {expected} for bitdepth.bits={bits}, "
                         f"got {cfg.bitdepth.alpha_threshold}")
    if cfg.engine.width < 16:
        raise ValueError(f"engine.width: expected at least 16 pixels, got {cfg.engine.width}")
    if not cfg.seeds:
        raise ValueError("seeds: expected at least one seed, got an empty list")
    if cfg.scene.stride < 1:
        raise ValueError(f"scene.stride: expected >= 1, got {cfg.scene.stride}")


def run_job(cfg: DictConfig) -> None:
    validate_config(cfg)
    console.print(config_tree(cfg))
    from rawslam_exp.data.scene import open_scene

    scene = open_scene(cfg.scene, bitdepth=cfg.bitdepth.bits, width=cfg.engine.width,
                       height=cfg.engine.height, cache_dir=cfg.engine.cache_dir)
    n = 0
    for _frame in scene.frames:
        n += 1
    console.print(f"loaded and validated {n} frames of {scene.dataset}/{scene.name} "
                  f"at {scene.width}x{scene.height}, {scene.bitdepth}-bit")
