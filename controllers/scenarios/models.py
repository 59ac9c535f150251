"""The synergy models that drive scenario characters.

Every kinematic scenario runs on the shipped anechoic model (``synergait/data/synergy_model.npz``,
``[model] file = "shipped"``), on another artifact file (``file = "path.npz"`` with CPG maps), or on
a model the scenario file learns from named clips with the anechoic method (``[model] learn =
["walk", "walk_forward", ...]`` and ``sources``; delay ambiguity corrected, maps fitted; cached per
process). ``pca_vs_sources`` also builds the PCA model of the thesis' comparison
(:func:`pca_model`). :func:`model_info` is what every ``crowd`` JSON reports under ``"model"``.
"""

from __future__ import annotations

import functools
from pathlib import Path

from .config import ScenarioError


@functools.lru_cache(maxsize=4)
def _shipped():
    from synergait.controllers.cpg_reference import load_default_model

    return load_default_model()


@functools.lru_cache(maxsize=4)
def _from_file(path: str):
    from synergait.learning import mocap
    from synergait.learning.synergy_model import SynergyModel

    return SynergyModel.load(path, expect_channels=mocap.CHANNELS)


@functools.lru_cache(maxsize=4)
def learned_model(clips: tuple[str, ...], sources: int, seed: int = 0):
    """An anechoic model of the shipped clips ``clips`` with ``sources`` sources, the eq. 5.3
    delay ambiguity corrected and the CPG's phase-plane maps attached (as ``synergies learn
    --cpg-maps`` builds the shipped artifact)."""
    from synergait.learning.anechoic import correct_delay_ambiguity, fit_anechoic
    from synergait.learning.datasets import DEFAULT_N_SAMPLES, build_matrix, load_clips
    from synergait.learning.primitive_maps import attach_maps, fit_primitive_maps

    data = build_matrix(load_clips(list(clips)), DEFAULT_N_SAMPLES)
    model = fit_anechoic(data, int(sources), seed=seed).model
    model, _ = correct_delay_ambiguity(model, data)
    return attach_maps(model, fit_primitive_maps(model))


@functools.lru_cache(maxsize=4)
def pca_model(components: int, gaits: tuple[str, ...]):
    """The PCA model of ``gaits`` with ``components`` periodic components (zero delays, one
    oscillator per component) and its fitted maps: the thesis' PCA-driven character."""
    from synergait.learning.primitive_maps import attach_maps, fit_primitive_maps, pca_cpg_model

    m = pca_cpg_model(n_periodic=int(components), gaits=tuple(gaits), one_shot=None)
    return attach_maps(m, fit_primitive_maps(m))


def model_file(cfg) -> str:
    """What the ``"file"`` of :func:`model_info` names for a scenario's model."""
    mc = cfg.model
    if mc.learn:
        return f"learned from clips {', '.join(mc.learn)} ({mc.sources} sources, anechoic)"
    if mc.file == "shipped":
        from synergait.controllers.cpg_reference import default_model_path

        return str(default_model_path())
    return mc.file


def scenario_model(cfg):
    """The model of a scenario's ``[model]`` table (see the module docstring); checks that every
    style the scenario names is a periodic style of it (ScenarioError names the key)."""
    mc = cfg.model
    if mc.learn:
        model = learned_model(tuple(mc.learn), mc.sources, int(cfg.seed))
    elif mc.file == "shipped":
        model = _shipped()
    else:
        p = Path(mc.file)
        if not p.is_absolute():
            p = Path(cfg.source).parent / p
        if not p.is_file():
            raise ScenarioError(f"{cfg.source}: key 'model.file' = {mc.file!r}: no such file")
        model = _from_file(str(p))
    for g in mc.gaits:
        require_style(cfg, model, g, "model.gaits")
    return model


def require_style(cfg, model, style: str, key: str) -> None:
    st = model.styles.get(style)
    if st is None or not st.periodic:
        ok = [s.name for s in model.styles.values() if s.periodic]
        raise ScenarioError(f"{cfg.source}: key {key!r} = {style!r} is not a periodic style of the model "
                            f"({model_file(cfg)}; styles: {', '.join(ok)})")


def model_info(model, file: str) -> dict:
    """``{"method", "sources", "non_periodic_sources", "file"}``: ``sources`` counts the periodic
    sources (one oscillator each) that drive the gait."""
    periodic = int(model.source_periodic.sum())
    return {"method": model.method, "sources": periodic, "non_periodic_sources": int(model.n_sources - periodic),
            "file": file}
