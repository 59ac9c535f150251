"""A clip as a style of a synergy model: what lets the online CPG walk in a user's gait (BVH or DeepMimic)."""

from __future__ import annotations

from dataclasses import replace

from .anechoic import refit
from .mocap import Clip
from .synergy_model import SynergyModel


def with_style(model: SynergyModel, clip: Clip, seed: int = 0) -> tuple[SynergyModel, str, float, float]:
    """(model with the clip added as a style, the style's name, Q, EV): the clip's means, weights
    and delays refitted onto the model's fixed sources (:func:`anechoic.refit`). A name already
    in the model gets the suffix ``_refit`` (a user's file named like a model style stays its own style)."""
    style, q, ev = refit(model, clip, seed=seed)
    if style.name in model.styles:
        style = replace(style, name=f"{style.name}_refit")
    return replace(model, styles={**model.styles, style.name: style}), style.name, q, ev
