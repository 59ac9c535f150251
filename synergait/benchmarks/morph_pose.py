"""``synergait bench morph_pose``: does the eq. 5.4 midpoint of two styles move as much as they do?

For every pair (a, b) of looping styles of a model artifact, each style's channels are synthesized
from the artifact alone, ``x_i(t) = m_i + sum_j w_ij s_j(t - tau_ij)`` on the model's grid (one
cycle), and so is the midpoint of eq. 5.4 at eta = 0.5: means, weights and delays averaged
(``(m_a + m_b) / 2``, ``(w_a + w_b) / 2``, ``(tau_a + tau_b) / 2``, delays as stored). Its
amplitude ratio is the RMS movement of the midpoint (RMS over channels and samples of the synthesis
minus its means) over the mean of the two endpoints' RMS movements. Where two styles represent one
channel's share of a source by two different but equivalent (weight, delay) pairs (a delay ambiguity,
e.g. ``(w, tau)`` and ``(-w, tau + N/2)`` for a sinusoid-like source), the blend cancels and the ratio
drops well below 1. Also reported per pair: the knee range (max - min over the cycle, mean of both
knees) of the midpoint and of both endpoints.
"""

from __future__ import annotations

import itertools

import numpy as np

NAME = "morph_pose"
HELP = "RMS movement of the eq. 5.4 midpoint of every pair of looping styles over its endpoints'"


def add_arguments(parser) -> None:
    parser.add_argument("--model", default=None,
                        help="model artifact (.npz; default: the shipped synergait/data/synergy_model.npz)")


def midpoint_style(a, b, eta: float = 0.5):
    """The eq. 5.4 blend ``eta * a + (1 - eta) * b`` of two styles (means, weights, delays, period)."""
    from synergait.learning.synergy_model import Style

    mix = lambda x, y: eta * np.asarray(x, dtype=float) + (1.0 - eta) * np.asarray(y, dtype=float)  # noqa: E731
    return Style(f"{a.name}+{b.name}", mix(a.means, b.means), mix(a.weights, b.weights), mix(a.delays, b.delays),
                 float(mix(a.period_s, b.period_s)), True)


def pair_ratios(model) -> list[dict]:
    """[{"a", "b", "amplitude_ratio", "knee_range": {"a", "b", "mid"}}] for every pair of looping styles."""
    from synergait.learning.anechoic import reconstruct

    names = [n for n, s in model.styles.items() if s.periodic]
    knees = [k for k, c in enumerate(model.channels) if "knee" in c.lower()]

    def rms(style) -> float:
        return float(np.sqrt(np.mean(reconstruct(model, style, centred=True) ** 2)))

    def knee_range(style) -> float:
        if not knees:
            return float("nan")
        x = reconstruct(model, style)[knees]
        return float(np.mean(x.max(axis=1) - x.min(axis=1)))

    out = []
    for na, nb in itertools.combinations(names, 2):
        a, b = model.style(na), model.style(nb)
        mid = midpoint_style(a, b)
        ends = 0.5 * (rms(a) + rms(b))
        out.append({"a": na, "b": nb, "amplitude_ratio": round(rms(mid) / ends, 4) if ends > 0 else 1.0,
                    "knee_range": {"a": round(knee_range(a), 4), "b": round(knee_range(b), 4),
                                   "mid": round(knee_range(mid), 4)}})
    return out


def run(args) -> dict:
    from synergait.learning.synergy_model import SynergyModel
    from synergait.paths import DATA_DIR

    path = args.model or DATA_DIR / "synergy_model.npz"
    model = SynergyModel.load(path)
    pairs = pair_ratios(model)
    ratios = [p["amplitude_ratio"] for p in pairs]
    return {"model": str(path), "method": model.method, "sources": model.n_sources,
            "canonical_styles": bool(model.info.get("canonical_styles", False)),
            "pairs": pairs, "min_amplitude_ratio": min(ratios) if ratios else None,
            "worst_pair": pairs[int(np.argmin(ratios))] if ratios else None}


def format_text(result: dict) -> str:
    lines = [f"eq. 5.4 midpoint amplitude ratio ({result['model']}, {result['method']}, {result['sources']} sources)"]
    for p in result["pairs"]:
        kr = p["knee_range"]
        lines.append(f"  {p['a']:>14} + {p['b']:<14} {p['amplitude_ratio']:.4f}   knee range "
                     f"{kr['a']:.3f} / {kr['b']:.3f} -> mid {kr['mid']:.3f} rad")
    lines.append(f"min amplitude ratio {result['min_amplitude_ratio']:.4f}")
    return "\n".join(lines) + "\n"
