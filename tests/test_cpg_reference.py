"""The synergy CPG as the physics walker's gait reference (controllers/cpg_reference.py)."""

import numpy as np
import pytest

from synergait.controllers.cpg_reference import CPGReference, load_default_model
from synergait.controllers.reference import ClipReference, GaitReferenceError
from synergait.learning import mocap


@pytest.fixture(scope="module")
def ref():
    return CPGReference()


def test_shipped_model_loads_with_maps_and_all_styles():
    model = load_default_model()
    assert model.channels == mocap.CHANNELS
    assert set(mocap.SHIPPED_GAITS) | {"punch"} <= set(model.styles)
    assert "cpg_params" in model.extras
    assert model.info["command"].startswith("synergait synergies learn")


def test_cycle_matches_the_clip_it_was_learned_from(ref):
    clip_ref = ClipReference(mocap.shipped_clip("walk"))
    phase = np.linspace(0.0, 1.0, 200, endpoint=False)
    rmse = np.sqrt(np.mean((ref.sample(phase)[0] - clip_ref.sample(phase)[0]) ** 2))
    spread = np.sqrt(np.mean((clip_ref.sample(phase)[0] - clip_ref.sample(phase)[0].mean(0)) ** 2))
    assert rmse < 0.05 and rmse < 0.3 * spread


def test_live_cpg_runs_on_the_limit_cycle_at_the_style_period(ref):
    dt = 0.01
    ref.begin(2, dt, phase01=[0.0, 0.5])
    phases = []
    for _ in range(int(3 * ref.period_s / dt)):
        q, qd, p = ref.advance()
        phases.append(p.copy())
    phases = np.unwrap(2 * np.pi * np.array(phases), axis=0)
    freq = (phases[-1] - phases[0]) / (2 * np.pi * dt * (len(phases) - 1))
    assert freq == pytest.approx(1.0 / ref.period_s, rel=0.03)
    # the targets of the live CPG equal the table's at the CPG's own phase
    q_table, _ = ref.sample(p)
    assert np.sqrt(np.mean((q - q_table) ** 2)) < 0.03
    assert q.shape == (2, len(mocap.HINGES)) and np.all(np.isfinite(qd))


def test_reset_phase_moves_only_the_selected_character(ref):
    ref.begin(2, 0.01, phase01=[0.1, 0.1])
    ref.reset_phase(np.array([1]), 0.6)
    _, qd, p = ref.advance()
    assert p[0] == pytest.approx(0.1 + 0.01 / ref.period_s, abs=0.01)
    assert p[1] == pytest.approx(0.6 + 0.01 / ref.period_s, abs=0.01)
    assert np.abs(qd).max() < 20.0  # no finite-difference spike from the jump


def test_unknown_style_is_named():
    with pytest.raises(GaitReferenceError, match="'moonwalk'"):
        CPGReference(style="moonwalk")


def test_live_cpg_drives_the_physics_humanoid_forward():
    from synergait.controllers.physics import PhysicsWalker

    walker = PhysicsWalker(CPGReference())
    result = walker.run(5.0)
    m = result.metrics
    assert not m["fell"] and m["seconds"] == pytest.approx(5.0)
    assert m["distance_m"] > 3.0  # about 0.8 m/s
    # the walker tracked the CPG's targets, not a clip's: they differ from the clip table
    assert m["tracking_rmse_rad"] < 0.2


def test_turn_styles_are_shifted_onto_the_walk_strikes(ref):
    """Each morphable style is shifted so that its two foot strikes straddle walk's: the worst foot's
    phase error after the shift is no larger than before, and the two errors balance."""
    wrap = lambda x: (x + 0.5) % 1.0 - 0.5  # noqa: E731
    assert set(ref.style_phase_shift) == set(ref.styles) - {"walk"}
    for name, shift in ref.style_phase_shift.items():
        sp = ClipReference(mocap.shipped_clip(name)).strike_phase
        before = [wrap(ref.strike_phase[f] - sp[f]) for f in ("left", "right")]
        after = [wrap(ref.strike_phase[f] - sp[f] - shift) for f in ("left", "right")]
        assert max(map(abs, after)) <= max(map(abs, before)) + 1e-9, name
        assert abs(after[0] + after[1]) < 1e-9, name
