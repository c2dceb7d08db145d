"""`nervo genome-info BODY [--height H] [--json]`: the chromosome's size for a body (docs/thesis.md
sections 3 and 4)."""
from __future__ import annotations

import json
from nervo.host.errors import InputError
from nervo.host.cli_args import int_range
from nervo.host.cognitive import genome


def body_figures(body: str, height: int) -> dict:
    """genome_figures for a body: from its manifest when one exists, else from the thesis's own
    table of (neurons, terminals) for its five bodies."""
    source = None
    try:
        from nervo.host.bodies.manifest import ManifestError, load_manifest

        try:
            m = load_manifest(body)
            n, t, source = m.n_neurons, m.n_terminals_gp, f"manifest {m.path}"
        except ManifestError as exc:
            manifest_error = str(exc)
    except ImportError:  # manifest module absent: the thesis table still answers
        manifest_error = "no manifest support"
    if source is None:
        key = {"luxo2": "luxo-2"}.get(body, body)
        if key not in genome.THESIS_BODIES:
            raise InputError(f"{manifest_error}; thesis bodies: {', '.join(genome.THESIS_BODIES)}")
        (n, t), source = genome.THESIS_BODIES[key], "thesis table (docs/thesis.md section 4)"
    try:
        figures = genome.genome_figures(n, t, height)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    figures["body"] = body
    figures["source"] = source
    return figures


def cmd_genome_info(args) -> int:
    fig = body_figures(args.body, args.height)
    if args.json:
        print(json.dumps(fig))
    else:
        print(f"{fig['body']}: {fig['neurons']} neurons, {fig['terminals']} terminals "
              f"(4 constants included), tree height {fig['tree_height']}")
        print(f"  parameter genes {fig['param_genes']} (n*n + n + 5), program genes "
              f"{fig['program_genes']} each (2^h - 1), total {fig['total_genes']:,}")
        print(f"  from {fig['source']}")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("genome-info", help="chromosome size of a body (GA + GP genome)")
    p.add_argument("body", metavar="BODY", help="body name (bodies/NAME) or manifest path")
    p.add_argument("--height", type=int_range(1, 12), default=10,
                   help="program tree height (thesis: 10)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_genome_info)
