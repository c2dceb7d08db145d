"""Time one control tick of a 10-neuron controller (the humanoid's size, docs/thesis.md section 4)
through nervo._nvcore, for `nervo bench tick`.

Three feeds: none (every program NULL), a small program per neuron (7 instructions), and a
complete tree of the thesis's height 10 per neuron (1023 instructions, table 5.1). Each is timed
as a C-side loop (Controller.run with record=False: the tick alone) and through Controller.tick
from Python (adds the call and the array conversion). A benchmark, not a test.
"""
from __future__ import annotations

import time

import numpy as np

from nervo.host.gait.cpg import make_controller

N_NEURONS = 10
N_TERMINALS = 36   # the humanoid's terminal count (docs/thesis.md section 2)

OP_PUSH_TERM, OP_PUSH_CONST, OP_ADD, OP_SUB, OP_MUL = 0x01, 0x02, 0x10, 0x11, 0x12


def small_program(i: int) -> bytes:
    """(t_a + t_b) - (t_c * const_0): 7 instructions."""
    a, b, c = i % N_TERMINALS, (i + 7) % N_TERMINALS, (i + 13) % N_TERMINALS
    return bytes([OP_PUSH_TERM, a, OP_PUSH_TERM, b, OP_ADD,
                  OP_PUSH_TERM, c, OP_PUSH_CONST, 0, OP_MUL, OP_SUB])


def tree_program(height: int, rng: np.random.Generator) -> bytes:
    """A complete binary tree of the given height in postfix: 2^(h-1) leaves (terminals or
    constants), 2^(h-1) - 1 binary functions. Stack depth = height."""
    out = bytearray()

    def emit(level: int) -> None:
        if level == 1:
            if rng.random() < 0.9:
                out.extend([OP_PUSH_TERM, int(rng.integers(N_TERMINALS))])
            else:
                out.extend([OP_PUSH_CONST, int(rng.integers(4))])
            return
        emit(level - 1)
        emit(level - 1)
        out.append(int(rng.choice([OP_ADD, OP_SUB, OP_MUL])))

    emit(height)
    return bytes(out)


def build(programs):
    rng = np.random.default_rng(1)
    tau = rng.uniform(0.05, 0.2, N_NEURONS)
    T = tau * rng.uniform(2.0, 10.0, N_NEURONS)          # 0.1 T <= tau <= 0.5 T (thesis 3.3.4)
    w = rng.integers(0, 4, (N_NEURONS, N_NEURONS)) * 0.5 * (rng.random((N_NEURONS, N_NEURONS)) < 0.5)
    np.fill_diagonal(w, 0.0)
    for j in range(N_NEURONS // 2):
        w[2 * j, 2 * j + 1] = w[2 * j + 1, 2 * j] = 2.0
    return make_controller(step_s=0.001, tau_s=tau, T_s=T, w=w, b=2.5, u0=1.0,
                           consts=[0.5, -0.3, 1.2, 0.01], programs=programs,
                           n_terminals=N_TERMINALS)


def time_c_loop(ctrl, terminals, n_ticks: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        ctrl.run(n_ticks, terminals, record=False)
        best = min(best, time.perf_counter() - t0)
    return best / n_ticks


def time_python_tick(ctrl, terminals, n_ticks: int) -> float:
    tick = ctrl.tick
    t0 = time.perf_counter()
    for _ in range(n_ticks):
        tick(terminals)
    return (time.perf_counter() - t0) / n_ticks


def measure(ticks: int = 100_000) -> list[dict]:
    """Time one tick of a 10-neuron controller for three program sizes; microseconds."""
    rng = np.random.default_rng(2)
    terminals = (rng.uniform(-1, 1, N_TERMINALS) * 65536).astype(np.int32)
    cases = [
        ("feed programs NULL", None),
        ("7-instruction program per neuron", [small_program(i) for i in range(N_NEURONS)]),
        ("height-10 tree per neuron (1023 instr.)",
         [tree_program(10, rng) for _ in range(N_NEURONS)]),
    ]
    rows = []
    for name, programs in cases:
        ctrl = build(programs)
        n = ticks if programs is None or len(programs[0]) < 100 else max(ticks // 20, 1000)
        rows.append({"case": name,
                     "c_loop_us_per_tick": time_c_loop(ctrl, terminals, n, repeats=5) * 1e6,
                     "python_tick_us_per_call": time_python_tick(ctrl, terminals, min(n, 20_000)) * 1e6})
    return rows
