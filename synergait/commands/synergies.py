"""``synergait synergies learn | refit | compare``: anechoic synergies from mocap clips.

* ``learn --clips CLIP... --sources N --out MODEL.npz``: fit shared sources (default clips: the
  shipped gaits; a clip is a shipped name or a file), make the styles canonical (every (weight, delay)
  ambiguity at an extremum of a source's autocorrelation resolved consistently across the styles,
  :func:`~synergait.learning.anechoic.canonicalize`; eq. 5.3 generalised) unless
  ``--no-ambiguity-correction``, and save the model artifact.
* ``refit [--model MODEL.npz] --clip CLIP [--json]``: fit means, weights and delays of one clip to
  the model's sources (default: the shipped model); prints Q and the explained variance.

A clip is a shipped name, a DeepMimic file or a BVH file (rig, units and up axis detected;
``--mapping FILE.toml`` for other rigs). A BVH walk is used as a gait: its best loop
(``--cycle auto``), or ``--cycle auto:N`` (N loops averaged), ``--cycle START:END`` (frames or
seconds, ``1.2s:2.3s``), ``--cycle none`` (the whole file as a one-shot clip).
* ``compare [--clips CLIP...] [--max-sources N] [--json] [--plot FILE.png]``: Q vs the number of
  sources for anechoic, PCA, ICA, NMF on the same matrix.
"""

from __future__ import annotations

import sys
from dataclasses import replace

from synergait.learning import mocap
from synergait.output import to_json


def _clip_options(p) -> None:
    from synergait import cli_types as ct

    p.add_argument("--mapping", type=ct.input_file("mapping file", text=True), default=None, metavar="FILE.toml",
                   help="joint mapping for BVH rigs that are not recognised (default: detect the rig)")
    p.add_argument("--cycle", type=ct.cycle_spec(), default=None, metavar="SPEC",
                   help="which part of a BVH file is the gait: auto (default: the best loop), auto:N (N loops "
                        "averaged), START:END[,...] in frames or seconds (1.2s:2.3s), none (the whole file)")


def register(sub) -> None:
    from synergait import cli_types as ct

    parser = sub.add_parser("synergies", help="learn, refit and compare movement synergies")
    ssub = parser.add_subparsers(dest="synergies_command", metavar="SUBCOMMAND", required=True)

    p = ssub.add_parser("learn", help="fit anechoic sources to clips and save the model")
    p.add_argument("--clips", nargs="+", type=ct.clip(), default=list(mocap.SHIPPED_GAITS), metavar="CLIP",
                   help="shipped clip names or clip files (default: the shipped gaits)")
    p.add_argument("--sources", type=ct.integer(1, MAX_SOURCES), default=3, help="number of sources J (default 3)")
    p.add_argument("--out", required=True, type=ct.output_file(".npz"), metavar="MODEL.npz", help="where to write the model artifact")
    p.add_argument("--samples", type=ct.integer(MIN_SAMPLES, MAX_SAMPLES), default=None, help="common grid length N (default 64)")
    p.add_argument("--harmonics", type=ct.integer(1, MAX_SAMPLES // 2 - 1), default=10, help="harmonics kept per periodic source (default 10)")
    p.add_argument("--restarts", type=ct.integer(1, 100), default=3, help="restarts (harmonic, PCA, random...; default 3)")
    p.add_argument("--seed", type=ct.seed, default=0, help="seed of the random restarts")
    p.add_argument("--no-ambiguity-correction", action="store_true",
                   help="keep the raw delays (skip making the styles canonical)")
    p.add_argument("--canonical-rounds", type=int, default=15,
                   help="alternation rounds with canonical styles (default 15)")
    p.add_argument("--raw-rows-margin", type=ct.real(0.0, 1.0), default=None,
                   help="after the canonical rounds a looping row keeps the raw fit's pairs where they fit better by "
                        "this share of its energy (default 0.01; 0: every row canonical, as the shipped model)")
    p.add_argument("--cpg-maps", action="store_true",
                   help="also fit the online CPG's phase-plane maps (SVR per source) into the artifact")
    p.add_argument("--json", action="store_true", help="print the fit summary as JSON")
    _clip_options(p)
    p.set_defaults(func=_learn, check=_check_learn)

    p = ssub.add_parser("refit", help="fit one clip's means, weights and delays to a model's sources")
    p.add_argument("--model", default=None, type=ct.input_file("model file"), metavar="MODEL.npz",
                   help="model artifact (default: the shipped model)")
    p.add_argument("--clip", required=True, type=ct.clip(), metavar="CLIP",
                   help="shipped clip name or clip file (.txt, .bvh)")
    p.add_argument("--json", action="store_true", help="print {q, explained_variance} as JSON")
    _clip_options(p)
    p.set_defaults(func=_refit)

    p = ssub.add_parser("compare", help="Q vs number of sources: anechoic vs PCA / ICA / NMF")
    p.add_argument("--clips", nargs="+", type=ct.clip(), default=None, metavar="CLIP",
                   help="clips for one block 'clips' (default: blocks 'gaits' and 'with_one_shots')")
    p.add_argument("--max-sources", type=ct.integer(1, MAX_SOURCES), default=6, help="largest J (default 6)")
    p.add_argument("--seed", type=ct.seed, default=0)
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.add_argument("--plot", type=ct.output_file(".png", ".pdf", ".svg"), metavar="FILE.png",
                   help="write Q vs J per method, one panel per block")
    _clip_options(p)
    p.set_defaults(func=_compare)


MAX_SOURCES = 20
MIN_SAMPLES, MAX_SAMPLES = 8, 4096


def _check_learn(args) -> None:
    """Harmonics below the grid's Nyquist limit (UsageError names both options)."""
    from synergait.errors import UsageError

    n = args.samples or 64
    if args.harmonics > n // 2 - 1:
        raise UsageError(f"--harmonics {args.harmonics} must be < {n // 2} (half of --samples {n})")


def _learn(args) -> int:
    from synergait.learning.anechoic import AnechoicSettings, canonicalize, fit_anechoic
    from synergait.learning.datasets import DEFAULT_N_SAMPLES, build_matrix, load_clips

    clips = load_clips(args.clips, mapping=args.mapping, cycle=args.cycle)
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
        model, report = canonicalize(model, data, settings=settings, rounds=args.canonical_rounds,
                                     raw_margin=args.raw_rows_margin)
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
    command += ["--raw-rows-margin", f"{args.raw_rows_margin:g}"] if args.raw_rows_margin is not None else []
    command += ["--cpg-maps"] if args.cpg_maps else []
    command += ["--mapping", str(args.mapping)] if args.mapping else []
    command += ["--cycle", str(args.cycle)] if args.cycle else []
    model = replace(model, info={**model.info, "command": " ".join(command)})
    path = model.save(args.out)
    summary["out"] = str(path)
    if args.json:
        print(to_json(summary))
    else:
        extra = (f" (before canonical styles {summary['q_before_ambiguity_correction']:.4f})"
                 if "q_before_ambiguity_correction" in summary else "")
        print(f"Q = {summary['q']:.4f}, explained variance = {summary['explained_variance']:.4f}{extra}")
        print(f"wrote {path}")
    return 0


def _refit(args) -> int:
    from synergait.learning.anechoic import refit
    from synergait.learning.clips import resolve_clip
    from synergait.learning.synergy_model import SynergyModel

    if args.model is None:
        from synergait.controllers.cpg_reference import default_model_path

        args.model = default_model_path()
    model = SynergyModel.load(args.model)
    clip = resolve_clip(args.clip, mapping=args.mapping, cycle=args.cycle, gait=True)
    style, q, ev = refit(model, clip)
    if args.json:
        print(to_json({"clip": clip.name, "q": q, "explained_variance": ev}, indent=None))
    else:
        print(f"{clip.name}: Q = {q:.4f}, explained variance = {ev:.4f}")
    return 0


def _compare(args) -> int:
    from synergait.learning import compare as cmp
    from synergait.learning.datasets import load_clips

    blocks = None if args.clips is None else {"clips": load_clips(args.clips, mapping=args.mapping, cycle=args.cycle)}
    result = cmp.compare(blocks, max_sources=args.max_sources, seed=args.seed, show_progress=sys.stderr.isatty())
    if args.plot:
        cmp.plot(result, args.plot)
    if args.json:
        print(to_json(result))
    else:
        print(cmp.format_table(result), end="")
        if args.plot:
            print(f"wrote {args.plot}")
    return 0
