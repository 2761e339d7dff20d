"""Backbones named by the paper's tables that are not built yet. Selecting one composes (so every sweep
composes today) and its runs fail at run time with "not implemented", recorded like any failure."""
from __future__ import annotations

from backbones import Backbone


class NotImplementedBackbone(Backbone):
    def __init__(self, cfg, scene_info, seed):
        raise NotImplementedError(f"backbone {cfg.backbone.name!r} is not implemented yet")

    def process(self, frame):  # pragma: no cover - never constructed
        raise NotImplementedError

    def result(self, render_indices=()):  # pragma: no cover
        raise NotImplementedError
