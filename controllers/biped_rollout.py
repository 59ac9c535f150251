"""Headless rollouts of the servo biped by reference name (its own stepping pattern, a retargeted clip,
or the retargeted humanoid synergy CPG). Lives apart from :mod:`.biped` so the walker does not
depend on the retargeting that depends on it."""

from __future__ import annotations

from .biped import BipedConfig, BipedWalker, FeedbackGains, GaitParams, Push, Reference, StepPattern
from .retarget import ClipRetargetReference, pca_cpg_reference, synergy_cpg_reference


def rollout(seconds: float = 30.0, seed: int | None = 0, reference: str | Reference = "pattern",
            params: GaitParams = GaitParams(), gains: FeedbackGains = FeedbackGains(),
            config: BipedConfig = BipedConfig(), stop_on_fall: bool = True, push: Push | None = None) -> dict:
    """Headless rollout of the servo biped; returns the metrics dict (keys include ``fell``,
    ``distance_m``, ``mean_speed_mps``, ``seconds``).

    reference: ``"pattern"`` (the biped's own :class:`StepPattern`), ``"walk"`` or another shipped
    clip name (the humanoid clip retargeted by :mod:`synergait.controllers.retarget`), ``"cpg"`` (the
    humanoid's online synergy CPG on the shipped anechoic model, retargeted), ``"pca_cpg"`` (the same
    CPG on the PCA stand-in model), or a callable.
    push: an optional test disturbance on the torso (:class:`Push`).
    """
    if isinstance(reference, str):
        if reference == "pattern":
            ref = StepPattern(params)
        elif reference == "cpg":
            ref = synergy_cpg_reference(params, config.control_period)
        elif reference == "pca_cpg":
            ref = pca_cpg_reference(params, config.control_period)
        else:
            ref = ClipRetargetReference.from_clip(reference, params=params)
        name = reference
    else:
        ref, name = reference, getattr(reference, "__name__", type(reference).__name__)
    walker = BipedWalker(ref, params, gains, config, seed=seed)
    result = walker.run(seconds, stop_on_fall=stop_on_fall, push=push)
    out = dict(result.metrics)
    out["reference"] = name
    out["seed"] = seed
    return out
