"""The learned synergy model and its artifact format (``.npz`` arrays + JSON metadata, no pickle).

Model (SEED-DIGEST eq. 4.1): ``x_i(t) = m_i + sum_j w_ij s_j(t - tau_ij)`` with sources shared by
every style and means, weights and delays per style.

Sampling convention: every source is stored on one common grid of ``n_samples`` points.
A periodic source spans one gait cycle (sample k at phase ``k / n_samples``, circular); a
non-periodic source spans the one-shot window it was learned on (sample k at time
``k * window / n_samples``, zero outside). Delays are in **samples of that grid** (continuous,
not integers); a style's cycle duration ``period_s`` converts them to seconds:
``tau_s = tau * period_s / n_samples``, and the phase-plane rotation of the online CPG is
``phi = -2 pi tau / n_samples``.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ModelArtifactError

ARTIFACT_KIND = "synergait.synergy_model"
ARTIFACT_VERSION = 1


@dataclass(frozen=True)
class Style:
    """Per-style parameters. means (D,) [rad]; weights (D, J); delays (D, J) [samples]; period_s [s]."""

    name: str
    means: np.ndarray
    weights: np.ndarray
    delays: np.ndarray
    period_s: float
    periodic: bool = True


@dataclass(frozen=True)
class SynergyModel:
    """Shared sources plus styles.

    sources: array (J, N), unit RMS per source. source_periodic: (J,) bool.
    channels: channel names (D of them). styles: name -> Style.
    method: "anechoic" | "pca" | "ica" | "nmf". extras: more named arrays that travel with the
    artifact (e.g. the fitted phase-plane maps of the online CPG), saved and loaded verbatim.
    info: JSON-able metadata (fit settings, Q per clip, ...).
    """

    sources: np.ndarray
    source_periodic: np.ndarray
    channels: tuple[str, ...]
    styles: dict[str, Style]
    method: str = "anechoic"
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def n_sources(self) -> int:
        return int(self.sources.shape[0])

    @property
    def n_samples(self) -> int:
        return int(self.sources.shape[1])

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    def style(self, name: str) -> Style:
        try:
            return self.styles[name]
        except KeyError:
            raise ModelArtifactError(f"model has no style {name!r} (styles: {', '.join(self.styles)})") from None

    def validate(self, where: str = "model") -> None:
        """Check every shape against every other; raise ModelArtifactError naming the mismatch."""
        J, N = self.sources.shape if self.sources.ndim == 2 else (None, None)
        if J is None:
            raise ModelArtifactError(f"{where}: sources must be 2-D (J, N), got shape {self.sources.shape}")
        if self.source_periodic.shape != (J,):
            raise ModelArtifactError(f"{where}: source_periodic has shape {self.source_periodic.shape}, expected ({J},)")
        D = len(self.channels)
        for s in self.styles.values():
            for label, arr, shape in (("means", s.means, (D,)), ("weights", s.weights, (D, J)),
                                      ("delays", s.delays, (D, J))):
                if arr.shape != shape:
                    raise ModelArtifactError(f"{where}: style {s.name!r}: {label} has shape {arr.shape}, "
                                             f"expected {shape}")
                if not np.all(np.isfinite(arr)):
                    raise ModelArtifactError(f"{where}: style {s.name!r}: {label} contains NaN or infinity")
        if not np.all(np.isfinite(self.sources)):
            raise ModelArtifactError(f"{where}: sources contain NaN or infinity")

    # -- artifact I/O ------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz): arrays plus a JSON ``meta`` entry. Loadable with allow_pickle=False."""
        self.validate()
        path = Path(path)
        arrays: dict[str, np.ndarray] = {
            "sources": np.asarray(self.sources, dtype=float),
            "source_periodic": np.asarray(self.source_periodic, dtype=bool),
        }
        style_meta = []
        for k, s in enumerate(self.styles.values()):
            arrays[f"style{k}_means"] = s.means
            arrays[f"style{k}_weights"] = s.weights
            arrays[f"style{k}_delays"] = s.delays
            style_meta.append({"name": s.name, "period_s": float(s.period_s), "periodic": bool(s.periodic)})
        for key, arr in self.extras.items():
            arrays[f"extra_{key}"] = np.asarray(arr)
        meta = {
            "kind": ARTIFACT_KIND,
            "version": ARTIFACT_VERSION,
            "method": self.method,
            "channels": list(self.channels),
            "styles": style_meta,
            "extras": list(self.extras),
            "info": self.info,
        }
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path, expect_channels: tuple[str, ...] | None = None) -> "SynergyModel":
        """Read an artifact written by :meth:`save`; clear errors for corrupt or mismatched files."""
        path = Path(path)
        if not path.is_file():
            raise ModelArtifactError(f"{path}: no such model file")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
            raise ModelArtifactError(f"{path}: not a readable .npz model artifact ({exc})") from None
        if "meta" not in data:
            raise ModelArtifactError(f"{path}: no 'meta' entry: not a synergait model artifact")
        try:
            meta = json.loads(bytes(data["meta"].astype(np.uint8)).decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ModelArtifactError(f"{path}: corrupt metadata ({exc})") from None
        if meta.get("kind") != ARTIFACT_KIND:
            raise ModelArtifactError(f"{path}: artifact kind {meta.get('kind')!r}, expected {ARTIFACT_KIND!r}")
        if meta.get("version") != ARTIFACT_VERSION:
            raise ModelArtifactError(f"{path}: artifact version {meta.get('version')!r}, this synergait reads "
                                     f"version {ARTIFACT_VERSION}")
        try:
            styles = {}
            for k, s in enumerate(meta["styles"]):
                styles[s["name"]] = Style(s["name"], data[f"style{k}_means"], data[f"style{k}_weights"],
                                          data[f"style{k}_delays"], float(s["period_s"]), bool(s["periodic"]))
            model = cls(
                sources=data["sources"],
                source_periodic=data["source_periodic"].astype(bool),
                channels=tuple(meta["channels"]),
                styles=styles,
                method=meta["method"],
                extras={key: data[f"extra_{key}"] for key in meta.get("extras", [])},
                info=meta.get("info", {}),
            )
        except KeyError as exc:
            raise ModelArtifactError(f"{path}: missing entry {exc.args[0]!r}") from None
        model.validate(str(path))
        if expect_channels is not None and tuple(expect_channels) != model.channels:
            raise ModelArtifactError(f"{path}: model channels {model.channels[:3]}... ({model.n_channels}) do not "
                                     f"match the expected {tuple(expect_channels)[:3]}... ({len(expect_channels)})")
        return model
