"""The GP compiler: a feed_i() program's genes become bytecode for the VM of firmware/core/nv_vm.h.

Passes, each exact in saturating Q16.16 (so the compiled program gives the full tree's value bit
for bit on any terminals; tests/host/test_gp_compiler.py checks it through the C VM):

1. dead code: the right subtree under H and Max is never built (they take the LEFT argument);
2. simplification (nervo.host.cognitive.gp_tree.simplify): the run's constants are known at compile
time,
   so subtrees of constants fold in nervo.host.fixed's arithmetic (the VM's), plus identities
   that hold under saturation (x+0, x*1, x*0, x-x, H and Max of values known >= 0), and + and *
   operands in a canonical order;
3. sharing: equal subtrees are one DAG node; a node used more than once is computed once, kept
   with TEE and re-pushed with LOAD when that saves bytes, at most NV_VM_SLOTS nodes;
4. emission in post-order; a literal equal to one of the run's constants is emitted as the
   2-byte PUSH_CONST instead of the 5-byte PUSH_IMM.

Terminal indices: the GP terminal set has t values whose last 4 are the run's constants, so a
leaf k < t-4 is PUSH_TERM k and k >= t-4 is PUSH_CONST (k - (t-4)).
"""
from __future__ import annotations

import struct
from dataclasses import asdict, dataclass

import numpy as np

from nervo.host.cognitive import gp_tree
from nervo.host.cognitive.genome import N_CONSTS
from nervo.host.errors import InputError

OP_PUSH_TERM = 0x01
OP_PUSH_CONST = 0x02
OP_PUSH_IMM = 0x03
OP_TEE = 0x20
OP_LOAD = 0x21
FUNCTION_OPCODES = {"+": 0x10, "-": 0x11, "*": 0x12, "H": 0x13, "Max": 0x14}
VM_SLOTS = 16        # NV_VM_SLOTS
VM_STACK_MAX = 32    # NV_VM_STACK_MAX
VM_MAX_BYTES = 4096  # NV_VM_MAX_BYTES


class CompileError(InputError):
    """The program does not fit the VM's limits (nv_vm.h)."""


@dataclass(frozen=True)
class ProgramSize:
    """Size of one program at three stages: the full tree as encoded in the genes, after dead
    code removal only (the naive program), and compiled."""

    full_ops: int
    full_bytes: int
    naive_ops: int
    naive_bytes: int
    ops: int
    bytes: int
    max_depth: int
    slots: int

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class CompiledProgram:
    code: bytes
    size: ProgramSize


def _leaf_code(k: int, n_terminals: int) -> bytes:
    n_sensor = n_terminals - N_CONSTS
    if k < n_sensor:
        return bytes((OP_PUSH_TERM, k))
    return bytes((OP_PUSH_CONST, k - n_sensor))


def _emit(expr: gp_tree.Expr, n_terminals: int, consts_q16,
          shared: set[int]) -> tuple[bytes, int, int, int]:
    """Post-order code for expr, computing `shared` nodes once. Returns code, ops, depth, slots."""
    dag = expr.dag
    const_index = {}
    if consts_q16 is not None:
        for k, v in enumerate(consts_q16):
            const_index.setdefault(int(v), k)
    out = bytearray()
    slot_of: dict[int, int] = {}
    ops = 0
    depth = 0
    max_depth = 0

    def push() -> None:
        nonlocal depth, max_depth
        depth += 1
        max_depth = max(max_depth, depth)

    def emit(nid: int) -> None:
        nonlocal ops, depth
        if nid in slot_of:
            out.extend((OP_LOAD, slot_of[nid]))
            ops += 1
            push()
            return
        node = dag.nodes[nid]
        op = node[0]
        if op == "term":
            out.extend(_leaf_code(node[1], n_terminals))
            push()
        elif op == "imm":
            v = node[1]
            if v in const_index:
                out.extend((OP_PUSH_CONST, const_index[v]))
            else:
                out.append(OP_PUSH_IMM)
                out.extend(struct.pack("<i", v))
            push()
        else:
            for c in node[1:]:
                emit(c)
            out.append(FUNCTION_OPCODES[op])
            depth -= len(node) - 2  # binary pops 2 pushes 1; unary pops 1 pushes 1
        ops += 1
        if nid in shared:
            slot = len(slot_of)
            slot_of[nid] = slot
            out.extend((OP_TEE, slot))
            ops += 1

    emit(expr.root)
    return bytes(out), ops, max_depth, len(slot_of)


def _choose_shared(expr: gp_tree.Expr) -> set[int]:
    """Greedy: repeatedly share the node that saves the most bytes given the choices so far."""
    dag = expr.dag
    order = expr.topo_order()  # children first
    shared: set[int] = set()
    while len(shared) < VM_SLOTS:
        # bytes to compute each node once, a shared child costing a 2-byte LOAD
        size: dict[int, int] = {}
        for nid in order:
            node = dag.nodes[nid]
            if node[0] == "term":
                size[nid] = 2
            elif node[0] == "imm":
                size[nid] = 5
            else:
                size[nid] = 1 + sum(2 if c in shared else size[c] for c in node[1:])
        # times each node is computed given the shared set
        uses = {expr.root: 1}
        for nid in reversed(order):
            contrib = 1 if nid in shared else uses.get(nid, 0)
            for c in dag.children(nid):
                uses[c] = uses.get(c, 0) + contrib
        best, best_gain = None, 0
        for nid in order:
            if nid in shared or not dag.children(nid):
                continue
            gain = (uses.get(nid, 0) - 1) * (size[nid] - 2) - 2  # LOADs instead of copies, one TEE
            if gain > best_gain:
                best, best_gain = nid, gain
        if best is None:
            break
        shared.add(best)
    return shared


def naive_program(genes, functions, n_terminals: int) -> bytes:
    """The tree with only its dead subtrees removed: no folding, no sharing."""
    expr = gp_tree.decode_tree(genes, functions, n_terminals)
    return _emit(expr, n_terminals, None, set())[0]


def compile_program(genes, functions, n_terminals: int, consts_q16=None, *,
                    share: bool = True) -> CompiledProgram:
    """Compile one program.

    Args:
        genes: (p,) program genes (p = 2^h - 1).
        functions: function names in gene order, e.g. ("+", "-", "*", "H", "Max").
        n_terminals: t, the GP terminal count including the 4 constants.
        consts_q16: the run's 4 constants in Q16, enabling constant folding; None keeps every
            constant as PUSH_CONST and folds nothing that depends on one.
        share: compute repeated subtrees once (TEE/LOAD).
    Raises:
        CompileError if the result exceeds the VM's byte, stack or slot limits.
    """
    if consts_q16 is not None and len(consts_q16) != N_CONSTS:
        raise ValueError(f"consts_q16 must hold {N_CONSTS} values, got {len(consts_q16)}")
    g = np.asarray(genes, dtype=np.int64)
    h = gp_tree.height_for_genes(g.size)
    leaves = 1 << (h - 1)
    raw = gp_tree.decode_tree(g, functions, n_terminals)
    naive_code, naive_ops, _, _ = _emit(raw, n_terminals, None, set())
    n_sensor = n_terminals - N_CONSTS
    known = {} if consts_q16 is None else {n_sensor + k: int(v) for k, v in enumerate(consts_q16)}
    expr = gp_tree.simplify(raw, known)
    code, ops, depth, slots = _emit(expr, n_terminals, consts_q16, set())
    if share:
        cand = _emit(expr, n_terminals, consts_q16, _choose_shared(expr))
        if len(cand[0]) < len(code):  # share only where it pays
            code, ops, depth, slots = cand
    if len(code) > VM_MAX_BYTES:
        raise CompileError(f"compiled program is {len(code)} bytes, the VM takes at most "
                           f"{VM_MAX_BYTES}: use a lower tree height")
    if depth > VM_STACK_MAX:
        raise CompileError(f"program needs a stack of {depth}, the VM has {VM_STACK_MAX}")
    size = ProgramSize(full_ops=g.size, full_bytes=2 * leaves + (leaves - 1),
                       naive_ops=naive_ops, naive_bytes=len(naive_code),
                       ops=ops, bytes=len(code), max_depth=depth, slots=slots)
    return CompiledProgram(code, size)


def disassemble(code: bytes, terminal_names: list[str] | None = None) -> list[str]:
    """One text line per instruction (for `nervo compile --listing` and debugging)."""
    names = {v: k for k, v in FUNCTION_OPCODES.items()}
    lines, i = [], 0
    while i < len(code):
        op = code[i]
        if op in (OP_PUSH_TERM, OP_PUSH_CONST, OP_TEE, OP_LOAD) and i + 1 < len(code):
            arg = code[i + 1]
            label = {OP_PUSH_TERM: "PUSH_TERM", OP_PUSH_CONST: "PUSH_CONST", OP_TEE: "TEE",
                     OP_LOAD: "LOAD"}[op]
            extra = ""
            if op == OP_PUSH_TERM and terminal_names and arg < len(terminal_names):
                extra = f"  ; {terminal_names[arg]}"
            lines.append(f"{i:4d}  {label} {arg}{extra}")
            i += 2
        elif op == OP_PUSH_IMM and i + 4 < len(code):
            (v,) = struct.unpack_from("<i", code, i + 1)
            lines.append(f"{i:4d}  PUSH_IMM {v}  ; {v / 65536:.6g}")
            i += 5
        elif op in names:
            lines.append(f"{i:4d}  {names[op]}")
            i += 1
        else:
            lines.append(f"{i:4d}  ?? 0x{op:02x}")
            i += 1
    return lines


def decompile(code: bytes, n_sensor_terminals: int) -> gp_tree.Expr:
    """Bytecode back to an expression (for `nervo gp show`): PUSH_TERM k is terminal k,
    PUSH_CONST k is GP terminal n_sensor_terminals + k, TEE/LOAD become shared nodes.
    Raises ValueError on bytes the VM's verifier would refuse."""
    dag = gp_tree.Dag()
    stack: list[int] = []
    slots: dict[int, int] = {}
    names = {v: k for k, v in FUNCTION_OPCODES.items()}
    i = 0

    def need(n: int) -> None:
        if len(stack) < n:
            raise ValueError(f"byte {i}: stack underflow")

    while i < len(code):
        op = code[i]
        if op in (OP_PUSH_TERM, OP_PUSH_CONST, OP_TEE, OP_LOAD):
            if i + 1 >= len(code):
                raise ValueError(f"byte {i}: operand missing")
            arg = code[i + 1]
            if op == OP_PUSH_TERM:
                stack.append(dag.add(("term", arg)))
            elif op == OP_PUSH_CONST:
                stack.append(dag.add(("term", n_sensor_terminals + arg)))
            elif op == OP_TEE:
                need(1)
                slots[arg] = stack[-1]
            else:
                if arg not in slots:
                    raise ValueError(f"byte {i}: LOAD of slot {arg} before any TEE")
                stack.append(slots[arg])
            i += 2
        elif op == OP_PUSH_IMM:
            if i + 4 >= len(code):
                raise ValueError(f"byte {i}: operand missing")
            stack.append(dag.add(("imm", struct.unpack_from("<i", code, i + 1)[0])))
            i += 5
        elif op in names:
            f = names[op]
            if f in gp_tree.UNARY:
                need(1)
                stack.append(dag.add((f, stack.pop())))
            else:
                need(2)
                b, a = stack.pop(), stack.pop()
                stack.append(dag.add((f, a, b)))
            i += 1
        else:
            raise ValueError(f"byte {i}: unknown opcode 0x{op:02x}")
    if len(stack) != 1:
        raise ValueError(f"program leaves {len(stack)} values on the stack, not 1")
    return gp_tree.Expr(dag, stack[0])
