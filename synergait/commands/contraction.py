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


def register(sub) -> None:
    p = sub.add_parser("contraction", help="contraction certificate (sync guarantee, minimum rate) of a coupling graph")
    p.add_argument("--graph", choices=["all-to-all", "chain", "ring", "star", "leader"], default="all-to-all")
    p.add_argument("--n", type=int, default=3, help="characters (followers for --graph leader) (default: %(default)s)")
    p.add_argument("--k", type=float, default=1.0, help="coupling gain k (group gain for leader) (default: %(default)s)")
    p.add_argument("--alpha", type=float, default=0.0, help="leader -> follower gain (leader graph) (default: %(default)s)")
    p.add_argument("--group", choices=["all-to-all", "chain", "ring", "star"], default="all-to-all",
                   help="followers' graph of a leader configuration (default: %(default)s)")
    p.add_argument("--adjacency", metavar="FILE", help="user gain matrix (CSV, .npy or JSON) instead of --graph")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_run)


def load_adjacency(path: str) -> np.ndarray:
    """A gain matrix from CSV (comma or whitespace separated), .npy or JSON (list of rows)."""
    f = Path(path)
    if not f.is_file():
        raise FileNotFoundError(f"adjacency matrix {path!r}: no such file")
    if f.suffix == ".npy":
        return np.load(f, allow_pickle=False)
    text = f.read_text()
    if f.suffix == ".json":
        return np.array(json.loads(text), dtype=float)
    delim = "," if "," in text else None
    return np.loadtxt(f, delimiter=delim, ndmin=2)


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
        print(json.dumps(d, indent=2))
    else:
        print(format_text(d))
    return 0
