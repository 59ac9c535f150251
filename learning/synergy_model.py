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
        _check_is_npz(path)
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
        except (TypeError, ValueError, AttributeError) as exc:
            raise ModelArtifactError(f"{path}: malformed metadata ({exc})") from None
        _check_arrays(data, str(path))
        model.validate(str(path))
        _check_against_metadata(model, str(path))
        if expect_channels is not None and tuple(expect_channels) != model.channels:
            raise ModelArtifactError(f"{path}: model channels {model.channels[:3]}... ({model.n_channels}) do not "
                                     f"match the expected {tuple(expect_channels)[:3]}... ({len(expect_channels)})")
        return model


# -- load-time checks of an artifact (beyond :meth:`SynergyModel.validate`) ---------------------


def _check_is_npz(path: Path) -> None:
    """A .npz artifact is a zip archive; anything else gets a message that says what it is."""
    if zipfile.is_zipfile(path):
        return
    with open(path, "rb") as fh:
        head = fh.read(64)
    if head.startswith(b"PK"):
        kind = "a damaged or truncated zip archive"
    elif head.startswith(b"\x93NUMPY"):
        kind = "a single .npy array"
    elif not head:
        kind = "an empty file"
    elif b"\x00" not in head and all(32 <= c < 127 or c in (9, 10, 13) for c in head):
        kind = f"a text file (it starts with {head[:24].decode('ascii')!r})"
    else:
        kind = f"a binary file that is not a zip archive (it starts with {head[:8]!r})"
    raise ModelArtifactError(f"{path}: not a readable .npz model artifact (a zip of arrays written by "
                             f"SynergyModel.save): {kind}")


def _check_arrays(data: dict, where: str) -> None:
    """Every array but the metadata is numeric (or bool) and finite."""
    for key, arr in data.items():
        if key == "meta":
            continue
        if arr.dtype.kind not in "biuf":
            raise ModelArtifactError(f"{where}: array {key!r} has dtype {arr.dtype}, expected numbers")
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise ModelArtifactError(f"{where}: array {key!r} has a non-finite value at index {tuple(bad.tolist())}")


def _check_against_metadata(model: "SynergyModel", where: str) -> None:
    """Shapes against what the metadata says: the grid length, periods, the CPG maps' inputs."""
    J, N = model.sources.shape
    n_meta = model.info.get("n_samples") if isinstance(model.info, dict) else None
    if n_meta is not None and n_meta != N:
        raise ModelArtifactError(f"{where}: array 'sources' has {N} samples per source, the metadata says "
                                 f"n_samples = {n_meta}")
    for s in model.styles.values():
        if not (np.isfinite(s.period_s) and s.period_s > 0):
            raise ModelArtifactError(f"{where}: style {s.name!r}: period_s = {s.period_s} must be a finite number > 0")
    if any(not isinstance(c, str) for c in model.channels) or len(set(model.channels)) != len(model.channels):
        raise ModelArtifactError(f"{where}: metadata 'channels' must be distinct names")
    ex = model.extras
    if "cpg_params" not in ex:
        return
    params, pidx = np.asarray(ex["cpg_params"]), np.asarray(ex.get("cpg_periodic_index", []))
    if params.shape != (12,) or pidx.ndim != 1:
        raise ModelArtifactError(f"{where}: extras 'cpg_params' {params.shape} / 'cpg_periodic_index' {pidx.shape}: "
                                 f"expected (12,) and (P,)")
    periodic = np.flatnonzero(model.source_periodic)
    if pidx.dtype.kind not in "iu" or not set(pidx.tolist()) <= set(periodic.tolist()):
        raise ModelArtifactError(f"{where}: extras 'cpg_periodic_index' {pidx.tolist()} must name periodic sources "
                                 f"(periodic: {periodic.tolist()})")
    one = int(params[11])
    if one >= J or (one >= 0 and model.source_periodic[one]):
        raise ModelArtifactError(f"{where}: extras 'cpg_params' names source {one} as the one-shot source "
                                 f"(sources: {J}, periodic: {periodic.tolist()})")
    dims = [2] * len(pidx) + ([1] if one >= 0 else [])  # phase plane (x, y) per periodic map; time for the one-shot
    for k, d in enumerate(dims):
        sup, dual, sc = (ex.get(f"cpg_svr{k}_{n}") for n in ("support", "dual", "scalars"))
        if sup is None or dual is None or sc is None:
            raise ModelArtifactError(f"{where}: extras of CPG map {k} (cpg_svr{k}_support, _dual, _scalars) missing")
        if sup.ndim != 2 or sup.shape[1] != d or sup.shape[0] == 0:
            raise ModelArtifactError(f"{where}: extras 'cpg_svr{k}_support' has shape {sup.shape}, expected (n_sv, {d})")
        if dual.shape != (sup.shape[0],):
            raise ModelArtifactError(f"{where}: extras 'cpg_svr{k}_dual' has shape {dual.shape}, expected "
                                     f"({sup.shape[0]},) (one per support vector)")
        if sc.shape != (2,) or not sc[0] > 0:
            raise ModelArtifactError(f"{where}: extras 'cpg_svr{k}_scalars' must be (gamma > 0, intercept), got {sc}")
