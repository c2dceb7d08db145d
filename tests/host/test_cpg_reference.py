"""The fixed-point Matsuoka network (firmware/core/nv_cpg.c, through nervo._nvcore) against a
float64 RK4 of the same equations (docs/thesis.md section 1), written here independently.

Tolerances: the measured errors (docs/cpg.md) are a few 1e-6 relative on period and amplitude;
the asserts leave a margin of about 20x, and would catch e.g. dropping the sub-LSB carry of the
state (6 % period error at h = 1 ms) or a wrong coefficient format.
"""
from __future__ import annotations

import numpy as np
import pytest

from nervo.host.gait.cpg import make_controller, measure_oscillation, run_unit, unit_weights
from nervo.host.fixed import from_q16, to_q16


def rk4_reference(tau, T, w, b, u0, h, steps, feed=0.0):
    """float64 RK4 of tau dx/dt = -x - W y - b v + u0 + feed, T dv/dt = -v + y, y = max(0, x),
    from x[2j] = 0.1 (every extensor), feed constant. Returns x after each step, shape (steps,
    n)."""
    tau = np.asarray(tau, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    x = np.zeros(tau.size)
    v = np.zeros(tau.size)
    x[0::2] = 0.1

    def f(x, v):
        y = np.maximum(x, 0.0)
        return (-x - w @ y - b * v + u0 + feed) / tau, (y - v) / T

    out = np.empty((steps, tau.size))
    for k in range(steps):
        ax, av = f(x, v)
        bx, bv = f(x + 0.5 * h * ax, v + 0.5 * h * av)
        cx, cv = f(x + 0.5 * h * bx, v + 0.5 * h * bv)
        dx, dv = f(x + h * cx, v + h * cv)
        x = x + h / 6.0 * (ax + 2 * bx + 2 * cx + dx)
        v = v + h / 6.0 * (av + 2 * bv + 2 * cv + dv)
        out[k] = x
    return out


def unit_reference(*, tau, T, b, u0, w, h, seconds):
    steps = int(round(seconds / h))
    x = rk4_reference([tau, tau], [T, T], unit_weights(w), b, u0, h, steps)
    y = np.maximum(x, 0.0)
    t = np.arange(1, steps + 1) * h
    return t, y[:, 0] - y[:, 1]


FIG35 = dict(tau=1.0, T=12.0, b=2.5, u0=1.0)   # thesis figure 3.5, with w = 2 (not 12)


def test_figure_3_5_unit_matches_float64_over_400_s_at_h_10_ms():
    t, _y, out = run_unit(**FIG35, w=2.0, h=0.01, seconds=400)
    tr, out_r = unit_reference(**FIG35, w=2.0, h=0.01, seconds=400)
    got = measure_oscillation(t[1:], out[1:])
    ref = measure_oscillation(tr, out_r)
    assert ref.kind == "oscillates" and got.kind == "oscillates"
    print(f"unit h=10ms 400s: period {got.period_s:.6f} vs {ref.period_s:.6f} s "
          f"({got.period_s / ref.period_s - 1:+.2e}), amplitude {got.amplitude:.6f} vs "
          f"{ref.amplitude:.6f} ({got.amplitude / ref.amplitude - 1:+.2e}), "
          f"max |d out| {np.max(np.abs(out[1:] - out_r)):.1e}")
    assert abs(got.period_s / ref.period_s - 1) < 2e-5
    assert abs(got.amplitude / ref.amplitude - 1) < 5e-5
    # and sample by sample, over the whole run (a phase drift would show here first)
    assert np.max(np.abs(out[1:] - out_r)) < 2e-3
    # the reference itself: ~22.5 s with these parameters (an independent sanity anchor)
    assert 22.0 < ref.period_s < 23.0


def test_ten_neuron_network_matches_float64_at_h_1_ms():
    """Five units (w = 2 inside a unit) coupled in a ring, tau/T in 0.17-0.24, h = 1 ms as in
    the thesis: every joint's period and amplitude within tolerance of float64 over 30 s."""
    n = 10
    tau = np.array([0.10, 0.10, 0.12, 0.12, 0.15, 0.15, 0.11, 0.11, 0.13, 0.13])
    T = np.array([0.6, 0.6, 0.5, 0.5, 0.7, 0.7, 0.55, 0.55, 0.65, 0.65])
    w = np.zeros((n, n))
    for j in range(5):
        w[2 * j, 2 * j + 1] = w[2 * j + 1, 2 * j] = 2.0
        k = (j + 1) % 5
        w[2 * k, 2 * j] = w[2 * k + 1, 2 * j + 1] = 0.5
    h, steps = 0.001, 30_000
    ctrl = make_controller(step_s=h, tau_s=tau, T_s=T, w=w, b=2.5, u0=1.0)
    x, _v, _targets = ctrl.run(steps)
    y = from_q16(np.maximum(x, 0))
    yr = np.maximum(rk4_reference(tau, T, w, 2.5, 1.0, h, steps), 0.0)
    t = np.arange(1, steps + 1) * h
    for j in range(5):
        got = measure_oscillation(t, y[:, 2 * j] - y[:, 2 * j + 1])
        ref = measure_oscillation(t, yr[:, 2 * j] - yr[:, 2 * j + 1])
        assert ref.kind == "oscillates" and got.kind == "oscillates", j
        print(f"10 neurons h=1ms 30s, joint {j}: period {got.period_s / ref.period_s - 1:+.2e}, "
              f"amplitude {got.amplitude / ref.amplitude - 1:+.2e}")
        assert abs(got.period_s / ref.period_s - 1) < 1e-4, j
        assert abs(got.amplitude / ref.amplitude - 1) < 3e-4, j
    assert np.max(np.abs(y - yr)) < 5e-3


def test_above_matsuoka_bound_one_neuron_locks_as_in_float64():
    """w = 12, the figure's printed value, breaks w < 1 + b: neuron 1 wins and holds
    x1 = u0 / (1 + b) (rest of x1' = 0 with v1 = y1, y2 = 0), in C as in float64."""
    t, y, out = run_unit(**FIG35, w=12.0, h=0.01, seconds=200)
    tr, out_r = unit_reference(**FIG35, w=12.0, h=0.01, seconds=200)
    got = measure_oscillation(t, out)
    assert got.kind == "locked"
    assert measure_oscillation(tr, out_r).kind == "locked"
    assert out[-1] == pytest.approx(1.0 / 3.5, abs=1e-4)
    assert out[-1] == pytest.approx(out_r[-1], abs=1e-4)
    assert y[-1, 1] == 0.0


def test_below_matsuoka_bound_unit_decays_as_in_float64():
    """w = 1.05 < 1 + tau/T = 1.083: the swing dies out (slowly: docs/field_notes.md warns it looks
    sustained on short runs), in C and in float64, at the same rate."""
    t, _y, out = run_unit(**FIG35, w=1.05, h=0.01, seconds=400)
    tr, out_r = unit_reference(**FIG35, w=1.05, h=0.01, seconds=400)
    got = measure_oscillation(t, out)
    ref = measure_oscillation(tr, out_r)
    assert got.kind == "decays" and ref.kind == "decays"
    assert got.decay_ratio == pytest.approx(ref.decay_ratio, abs=0.02)
    assert np.max(np.abs(out[1:] - out_r)) < 2e-3
    # just inside the bound the same unit sustains its swing
    t, _y, out = run_unit(**FIG35, w=1.2, h=0.01, seconds=400)
    assert measure_oscillation(t, out).kind == "oscillates"


def test_run_starts_from_the_documented_state():
    t, y, out = run_unit(**FIG35, w=2.0, h=0.01, seconds=1)
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0)
    assert y[0, 0] == pytest.approx(0.1, abs=1 / 65536) and y[0, 1] == 0.0
    assert out[0] == y[0, 0]


def test_constant_feed_programs_match_float64():
    """feed_i from VM programs (PUSH_IMM of a Q16 literal) enters the equations as in float64:
    an asymmetric feed shifts the unit's mean and period the same way in both."""
    feed = np.array([0.3, -0.2])
    q = [int(v) for v in to_q16(feed)]
    programs = [bytes([0x03]) + v.to_bytes(4, "little", signed=True) for v in q]
    ctrl = make_controller(step_s=0.01, tau_s=[1, 1], T_s=[12, 12], w=unit_weights(2), b=2.5,
                           u0=1, programs=programs)
    steps = 20_000
    x, _v, _t = ctrl.run(steps)
    assert list(ctrl.feeds()) == q
    y = from_q16(np.maximum(x, 0))
    yr = np.maximum(rk4_reference([1, 1], [12, 12], unit_weights(2), 2.5, 1.0, 0.01, steps,
                                  from_q16(np.array(q))), 0.0)
    t = np.arange(1, steps + 1) * 0.01
    got = measure_oscillation(t, y[:, 0] - y[:, 1])
    ref = measure_oscillation(t, yr[:, 0] - yr[:, 1])
    assert got.kind == ref.kind == "oscillates"
    assert abs(got.period_s / ref.period_s - 1) < 2e-5
    assert got.mean == pytest.approx(ref.mean, abs=1e-4) and ref.mean > 0.05
    assert np.max(np.abs(y - yr)) < 2e-3
