"""``synergait synergies learn | refit | compare``: anechoic synergies from mocap clips.

* ``learn --clips CLIP... --sources N --out MODEL.npz``: fit shared sources (default clips: the
  shipped gaits; a clip is a shipped name or a file), make the styles canonical (every (weight, delay)
  ambiguity at an extremum of a source's autocorrelation resolved consistently across the styles,
  :func:`~synergait.learning.anechoic.canonicalize`; eq. 5.3 generalised) unless
  ``--no-ambiguity-correction``, and save the model artifact.
* ``refit --model MODEL.npz --clip CLIP [--json]``: fit means, weights and delays of one clip to
  the model's sources; prints Q and the explained variance.
* ``compare [--clips CLIP...] [--max-sources N] [--json] [--plot FILE.png]``: Q vs the number of
  sources for anechoic, PCA, ICA, NMF on the same matrix.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

from synergait.learning import mocap


def register(sub) -> None:
    parser = sub.add_parser("synergies", help="learn, refit and compare movement synergies")
    ssub = parser.add_subparsers(dest="synergies_command", metavar="SUBCOMMAND", required=True)

    p = ssub.add_parser("learn", help="fit anechoic sources to clips and save the model")
    p.add_argument("--clips", nargs="+", default=list(mocap.SHIPPED_GAITS), metavar="CLIP",
                   help="shipped clip names or clip files (default: the shipped gaits)")
    p.add_argument("--sources", type=int, default=3, help="number of sources J (default 3)")
    p.add_argument("--out", required=True, metavar="MODEL.npz", help="where to write the model artifact")
    p.add_argument("--samples", type=int, default=None, help="common grid length N (default 64)")
    p.add_argument("--harmonics", type=int, default=10, help="harmonics kept per periodic source (default 10)")
    p.add_argument("--restarts", type=int, default=3, help="restarts (harmonic, PCA, random...; default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random restarts")
    p.add_argument("--no-ambiguity-correction", action="store_true",
                   help="keep the raw delays (skip making the styles canonical)")
    p.add_argument("--canonical-rounds", type=int, default=25,
                   help="alternation rounds with canonical styles (default 25)")
    p.add_argument("--cpg-maps", action="store_true",
                   help="also fit the online CPG's phase-plane maps (SVR per source) into the artifact")
    p.add_argument("--json", action="store_true", help="print the fit summary as JSON")
    p.set_defaults(func=_learn)

    p = ssub.add_parser("refit", help="fit one clip's means, weights and delays to a model's sources")
    p.add_argument("--model", required=True, metavar="MODEL.npz")
    p.add_argument("--clip", required=True, metavar="CLIP", help="shipped clip name or clip file")
    p.add_argument("--json", action="store_true", help="print {q, explained_variance} as JSON")
    p.set_defaults(func=_refit)

    p = ssub.add_parser("compare", help="Q vs number of sources: anechoic vs PCA / ICA / NMF")
    p.add_argument("--clips", nargs="+", default=None, metavar="CLIP",
                   help="clips for one block 'clips' (default: blocks 'gaits' and 'with_one_shots')")
    p.add_argument("--max-sources", type=int, default=6, help="largest J (default 6)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="write Q vs J per method, one panel per block")
    p.set_defaults(func=_compare)


def _learn(args) -> int:
    from synergait.learning.anechoic import AnechoicSettings, canonicalize, fit_anechoic
    from synergait.learning.datasets import DEFAULT_N_SAMPLES, build_matrix, load_clips

    clips = load_clips(args.clips)
    data = build_matrix(clips, args.samples or DEFAULT_N_SAMPLES)
    settings = AnechoicSettings(n_harmonics=args.harmonics, restarts=args.restarts)
    print(f"fitting {args.sources} sources to {len(clips)} clips ({data.values.shape[0]} rows x "
          f"{data.n_samples} samples)...", file=sys.stderr)
    fit = fit_anechoic(data, args.sources, settings=settings, seed=args.seed)
    model = fit.model
    summary = {"sources": args.sources, "clips": list(data.clip_names), "q": fit.q,
               "explained_variance": fit.explained_variance, "n_iter": fit.n_iter, "converged": fit.converged}
    if not args.no_ambiguity_correction:
        print("making the styles canonical...", file=sys.stderr)
        model, report = canonicalize(model, data, settings=settings, rounds=args.canonical_rounds)
        summary.update({"q_before_ambiguity_correction": report["q_before"], "q": report["q_after"],
                        "explained_variance": report["explained_variance_after"],
                        "ambiguity_lags": report["ambiguity_lags"]})
    if args.cpg_maps:
        from synergait.learning.primitive_maps import attach_maps, fit_primitive_maps

        print("fitting the CPG phase-plane maps...", file=sys.stderr)
        model = attach_maps(model, fit_primitive_maps(model))
    command = ["synergait", "synergies", "learn", "--clips", *map(str, args.clips), "--sources", str(args.sources),
               "--harmonics", str(args.harmonics), "--restarts", str(args.restarts), "--seed", str(args.seed)]
    command += ["--samples", str(args.samples)] if args.samples else []
    command += ["--no-ambiguity-correction"] if args.no_ambiguity_correction else \
        ["--canonical-rounds", str(args.canonical_rounds)]
    command += ["--cpg-maps"] if args.cpg_maps else []
    model = replace(model, info={**model.info, "command": " ".join(command)})
    path = model.save(args.out)
    summary["out"] = str(path)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        extra = (f" (before delay-ambiguity correction {summary['q_before_ambiguity_correction']:.4f})"
                 if "q_before_ambiguity_correction" in summary else "")
        print(f"Q = {summary['q']:.4f}, explained variance = {summary['explained_variance']:.4f}{extra}")
        print(f"wrote {path}")
    return 0


def _refit(args) -> int:
    from synergait.learning.anechoic import refit
    from synergait.learning.synergy_model import SynergyModel

    model = SynergyModel.load(args.model)
    clip = mocap.load_clip(args.clip)
    style, q, ev = refit(model, clip)
    if args.json:
        print(json.dumps({"clip": clip.name, "q": q, "explained_variance": ev}))
    else:
        print(f"{clip.name}: Q = {q:.4f}, explained variance = {ev:.4f}")
    return 0


def _compare(args) -> int:
    from synergait.learning import compare as cmp
    from synergait.learning.datasets import load_clips

    blocks = None if args.clips is None else {"clips": load_clips(args.clips)}
    result = cmp.compare(blocks, max_sources=args.max_sources, seed=args.seed, show_progress=sys.stderr.isatty())
    if args.plot:
        cmp.plot(result, args.plot)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(cmp.format_table(result), end="")
        if args.plot:
            print(f"wrote {args.plot}")
    return 0
