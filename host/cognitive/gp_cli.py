"""`nervo gp eval` and `nervo gp show`: read an evolved reflex as a formula.

    nervo gp eval --genes 3,0,1,3,0,2,1 --terminals 5,1,0,4,7 --functions "+,-,*" --json
    nervo gp show GAIT --neuron K [--json]
"""
from __future__ import annotations

import json

import numpy as np
from nervo.host.errors import InputError
from nervo.host import fixed
from nervo.host.cli_args import float_list, int_list, nonneg_int
from nervo.host.cognitive import gp_compiler, gp_tree
from nervo.host.gait import gait_build

MAX_PRINT_NODES = 100_000


def cmd_eval(args) -> int:
    genes, terms = args.genes, args.terminals
    try:
        functions = gp_tree.parse_functions(args.functions)
        gp_tree.height_for_genes(len(genes))
        q = fixed.to_q16(np.asarray(terms, dtype=np.float64))
        value = gp_tree.eval_full_tree_q16(genes, functions, q)
        expr = gp_tree.decode_tree(genes, functions, len(terms))
    except ValueError as exc:
        raise InputError(f"{exc} (the height follows from the gene count: 2^h - 1 genes, the "
                       f"first 2^(h-1) terminal indices, then function indices)") from None
    if args.simplify:
        expr = gp_tree.simplify(expr)
    names = [s.strip() for s in args.names.split(",")] if args.names else None
    text = gp_tree.format_expr(expr, names)
    result = {"value": fixed.from_q16(value), "expression": text}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{text} = {result['value']:.6g}")
    return 0


def cmd_show(args) -> int:
    image = gait_build.load_gait(args.gait)
    n = len(image.programs)
    if not 0 <= args.neuron < n:
        raise InputError(f"--neuron must be in [0, {n - 1}]: the gait has {n} neurons")
    code = bytes(image.programs[args.neuron])
    names = gait_build.terminal_names_for(image)
    if not code:
        expr_text, ops = "0", 0
    else:
        try:
            expr = gp_compiler.decompile(code, image.n_terminals)
        except ValueError as exc:
            raise InputError(f"{args.gait}: program {args.neuron} is not valid bytecode: "
                           f"{exc}") from None
        expr = gp_tree.simplify(expr)
        # LOADs of LOADs can make a short foreign program expand exponentially: refuse to print
        # what no one could read (a compiled height-10 tree expands to at most 1023 nodes)
        if expr.tree_size() > MAX_PRINT_NODES:
            raise InputError(f"program {args.neuron} expands to {expr.tree_size()} nodes, more than "
                           f"{MAX_PRINT_NODES}: too large to print as a formula")
        expr_text = gp_tree.format_expr(expr, names)
        ops = len(gp_compiler.disassemble(code))
    consts = {f"c{k}": float(v) for k, v in enumerate(gait_build.consts_float(image))}
    if args.json:
        print(json.dumps({"neuron": args.neuron, "expression": expr_text, "constants": consts,
                          "ops": ops, "bytes": len(code)}))
    else:
        print(f"feed{args.neuron} = {expr_text}")
        print("  " + ", ".join(f"{k} = {v:.6g}" for k, v in consts.items()))
        print(f"  ({ops} ops, {len(code)} bytes)")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("gp", help="read GP reflex programs (feed_i) as formulas")
    sub = p.add_subparsers(dest="gp_command", metavar="GP_COMMAND", required=True)
    e = sub.add_parser("eval", help="decode and evaluate one program's genes (thesis 3.3.4)")
    e.add_argument("--genes", required=True, type=int_list,
                   help="2^h - 1 comma-separated genes: leaf terminal indices, then functions")
    e.add_argument("--terminals", required=True, type=float_list,
                   help="comma-separated terminal values, e.g. -1.4,0.5")
    e.add_argument("--functions", default="+,-,*,H,Max",
                   help="function set in gene-index order (default %(default)s)")
    e.add_argument("--names", help="comma-separated terminal names for the expression")
    e.add_argument("--simplify", action="store_true",
                   help="print the simplified formula (exact in Q16.16)")
    e.add_argument("--json", action="store_true", help='print {"value": ..., "expression": ...}')
    e.set_defaults(func=cmd_eval)
    s = sub.add_parser("show", help="print a gait's feed_i() as a simplified formula")
    s.add_argument("gait", metavar="GAIT", help="gait image file")
    s.add_argument("--neuron", type=nonneg_int, required=True, help="neuron index K (0-based)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_show)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
