"""``synergait contraction``: the contraction certificate of a coupling configuration.

    synergait contraction --graph all-to-all|chain|ring|star|leader --n N --k K [--alpha A] [--json]
    synergait contraction --adjacency gains.csv [--json]

For ``leader``, N is the number of followers (N + 1 characters) and ``--group`` the followers'
graph (default all-to-all). ``--adjacency`` takes any weighted matrix K (CSV, .npy or JSON list of
rows; ``K[i, j]`` = gain of the pull of character i towards j).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from synergait.output import to_json


def register(sub) -> None:
    from synergait import cli_types as ct

    p = sub.add_parser("contraction", help="contraction certificate (sync guarantee, minimum rate) of a coupling graph")
    p.add_argument("--graph", choices=["all-to-all", "chain", "ring", "star", "leader"], default=None,
                   help="graph type (default: all-to-all)")
    p.add_argument("--n", type=ct.integer(1, MAX_N), default=None,
                   help="characters (followers for --graph leader) (default: 3)")
    p.add_argument("--k", type=ct.real(-MAX_GAIN, MAX_GAIN), default=None,
                   help="coupling gain k (group gain for leader) (default: 1.0)")
    p.add_argument("--alpha", type=ct.real(-MAX_GAIN, MAX_GAIN), default=None,
                   help="leader -> follower gain (leader graph only) (default: 0.0)")
    p.add_argument("--group", choices=["all-to-all", "chain", "ring", "star"], default=None,
                   help="followers' graph of a leader configuration (default: all-to-all)")
    p.add_argument("--adjacency", metavar="FILE", type=ct.input_file("adjacency matrix"),
                   help="user gain matrix (CSV, .npy or JSON list of rows) instead of --graph, --n, --k, --alpha")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_run, check=check_args)


MAX_N = 2000  # characters: the certificate takes the eigenvalues of (n, n) matrices
MAX_GAIN = 1e6
_DEFAULTS = {"graph": "all-to-all", "n": 3, "k": 1.0, "alpha": 0.0, "group": "all-to-all"}


def check_args(args) -> None:
    """--adjacency replaces the graph options; --alpha and --group are for --graph leader only;
    a graph other than leader needs --n >= 2. Fills the defaults of options left out."""
    from synergait.errors import UsageError

    given = [n for n in _DEFAULTS if getattr(args, n) is not None]
    if args.adjacency and given:
        raise UsageError(f"--adjacency gives the whole gain matrix; it cannot be combined with "
                         f"{', '.join('--' + n for n in given)}")
    for name, value in _DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    if args.adjacency:
        return
    if args.graph != "leader":
        for name in ("alpha", "group"):
            if name in given:
                raise UsageError(f"--{name} is for --graph leader only (got --graph {args.graph})")
        if args.n < 2:
            raise UsageError(f"--n {args.n}: --graph {args.graph} needs at least 2 characters")


def load_adjacency(path: str) -> np.ndarray:
    """A gain matrix (n, n) from CSV (comma or whitespace separated), .npy or JSON (list of rows).
    CouplingError names the file for anything that is not a numeric matrix."""
    from synergait.controllers.coupling import CouplingError

    f = Path(path)
    if not f.is_file():
        raise FileNotFoundError(f"adjacency matrix {path!r}: no such file")
    what = f"adjacency matrix {path}"
    if f.suffix.lower() == ".npy":
        try:
            m = np.load(f, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise CouplingError(f"{what}: not a readable .npy array of numbers ({str(exc).splitlines()[0]})") from None
        if m.dtype.kind not in "biuf":
            raise CouplingError(f"{what}: array of dtype {m.dtype}, expected numbers")
        return m.astype(float)
    try:
        text = f.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CouplingError(f"{what}: not UTF-8 text (byte {exc.start}); give CSV, JSON or a .npy file") from None
    if f.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CouplingError(f"{what}: not valid JSON ({exc})") from None
        if not isinstance(doc, list) or not all(isinstance(row, list) for row in doc):
            raise CouplingError(f"{what}: JSON must be a list of rows (a list of lists of numbers), "
                                f"got {type(doc).__name__}")
        if len({len(row) for row in doc}) > 1:
            raise CouplingError(f"{what}: JSON rows of different lengths {[len(r) for r in doc]}")
        for i, row in enumerate(doc):
            for j, v in enumerate(row):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise CouplingError(f"{what}: entry [{i}, {j}] = {v!r} is not a number")
        return np.array(doc, dtype=float).reshape(len(doc), -1)
    delim = "," if "," in text else None
    try:
        return np.loadtxt(text.splitlines(), delimiter=delim, ndmin=2)
    except ValueError as exc:
        raise CouplingError(f"{what}: not a numeric CSV / whitespace table ({exc})") from None


def certificate_dict(args) -> dict:
    from synergait.controllers import contraction, coupling

    if args.adjacency:
        graph = coupling.from_adjacency(load_adjacency(args.adjacency), source=f"adjacency matrix {args.adjacency}")
    else:
        graph = coupling.make_graph(args.graph, args.n, args.k, args.alpha, args.group)
    cert = contraction.certify(graph)
    out = {"graph": graph.name, "n_characters": graph.n}
    if graph.name == "leader":
        out.update({"followers": graph.n - 1, "group": graph.group})
    out.update(cert.as_dict())
    out.pop("n", None)
    if not args.adjacency:
        lam_name = args.group if graph.name == "leader" else graph.name
        n_lam = graph.n - 1 if graph.name == "leader" else graph.n
        if n_lam >= 2:
            out["closed_form_lambda_plus"] = contraction.closed_form_lambda_plus(lam_name, n_lam)
            out["k_threshold"] = contraction.k_threshold(graph.name, n_lam, args.alpha, args.group, cert.jacobian_bound)
        out["closed_form_bound"] = contraction.closed_form_bound(graph)
    return out


def format_text(d: dict) -> str:
    lines = [f"graph {d['graph']}" + (f" ({d['followers']} followers, {d['group']} group)" if d["graph"] == "leader" else "")
             + f", {d['n_characters']} characters, k = {d['k']}" + (f", alpha = {d['alpha']}" if d["graph"] == "leader" else "")]
    lp = d["lambda_plus"]
    lines.append(f"  lambda_L+ (smallest non-zero Laplacian eigenvalue): {lp:.6g}" if lp is not None else "  lambda_L+: -")
    if "closed_form_lambda_plus" in d:
        lines.append(f"  closed form: {d['closed_form_lambda_plus']:.6g}")
    lines.append(f"  coupling bound lambda_min(V L V^T): {d['coupling_bound']:.6g}" if d["coupling_bound"] is not None
                 else "  coupling bound: -")
    lines.append(f"  oscillator bound sup lambda_max(J_s): {d['jacobian_bound']:.6g} (computed)")
    state = "CONTRACTING" if d["contracting"] else ("VIOLATED" if d["violated"] else "MARGINAL (bound = 0)")
    lines.append(f"  certificate: {state}; guaranteed minimum rate {round(d['min_rate'], 12) + 0.0:.6g} [1/s]"
                 if d["min_rate"] is not None else f"  certificate: {state}")
    if d.get("k_threshold") is not None:
        lines.append(f"  sync guaranteed for k > {d['k_threshold']:.6g}")
    if d.get("leader_bound") is not None:
        lines.append(f"  onto the leader itself: lambda_min(k L_G + alpha I) = {d['leader_bound']:.6g} -> "
                     + ("certified" if d["tracks_leader"] else
                        ("not certified (phase-locking onto the leader is still expected for alpha > 0)" if d["alpha"] > 0
                         else "no leader coupling (alpha = 0)")))
    if d.get("note"):
        lines.append(f"  note: {d['note']}")
    return "\n".join(lines)


def _run(args) -> int:
    from synergait.controllers.coupling import CouplingError

    try:
        d = certificate_dict(args)
    except (CouplingError, ValueError) as exc:
        print(f"synergait: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(to_json(d))
    else:
        print(format_text(d))
    return 0
