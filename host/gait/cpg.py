"""The C controller (firmware/core/nv_ctrl.h) from Python: build it from real values, run a unit,
measure an oscillation.

Every computation of the network is in the C core (nervo._nvcore); this module converts real
parameters to Q16.16 with nervo.host.fixed.to_q16 and reads the results. docs/cpg.md describes
the model and the accuracy of the fixed-point integration.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nervo.host.fixed import from_q16, to_q16
from nervo import _nvcore


def make_controller(
    *,
    step_s: float,
    tau_s,
    T_s,
    w,
    b: float,
    u0: float,
    lo_rad=None,
    hi_rad=None,
    gain=None,
    consts=None,
    programs=None,
    n_terminals: int = 0,
):
    """A `nervo._nvcore` Controller from real-valued parameters.

    Args:
        step_s: integration step h = control period, seconds (rounded to whole microseconds).
        tau_s, T_s: time constants per neuron, seconds, shape (n,).
        w: inhibitory weights, shape (n, n), w[i][j] >= 0 inhibits neuron i by y_j, zero diagonal.
        b, u0: adaptation gain and tonic input.
        lo_rad, hi_rad, gain: joint map per joint, shape (n/2,); defaults -1, 1 and 1.
        consts: the 4 gait constants, or None for zeros.
        programs: n items, each VM bytecode (bytes) or None for feed 0; None for all feed 0.
        n_terminals: sensor terminals each tick passes.

    Raises:
        ValueError: the C core refused a parameter (the message says which rule).
    """
    tau = np.atleast_1d(np.asarray(tau_s, dtype=np.float64))
    n = tau.size
    step_us = int(round(step_s * 1e6))
    if step_us <= 0:
        raise ValueError(f"step {step_s} s rounds to {step_us} us; the step must be >= 1 us")
    nj = n // 2
    lo = np.full(nj, -1.0) if lo_rad is None else lo_rad
    hi = np.full(nj, 1.0) if hi_rad is None else hi_rad
    g = np.full(nj, 1.0) if gain is None else gain
    return _nvcore.Controller(
        step_us=step_us,
        tau_s=to_q16(tau),
        T_s=to_q16(np.atleast_1d(np.asarray(T_s, dtype=np.float64))),
        w=to_q16(np.asarray(w, dtype=np.float64)).ravel(),
        b=to_q16(float(b)),
        u0=to_q16(float(u0)),
        lo_rad=to_q16(np.atleast_1d(np.asarray(lo, dtype=np.float64))),
        hi_rad=to_q16(np.atleast_1d(np.asarray(hi, dtype=np.float64))),
        gain=to_q16(np.atleast_1d(np.asarray(g, dtype=np.float64))),
        consts=None if consts is None else to_q16(np.asarray(consts, dtype=np.float64)),
        programs=programs,
        n_terminals=n_terminals,
    )


def unit_weights(w: float) -> np.ndarray:
    """The (2, 2) weights of one oscillator unit: each neuron inhibits the other with w."""
    return np.array([[0.0, w], [w, 0.0]])


def run_unit(*, tau: float, T: float, b: float, u0: float, w: float, h: float, seconds: float):
    """One two-neuron unit through the C core, from the documented start (x1 = 0.1), feed 0.

    Returns:
        (t, y, out): t (steps + 1,) seconds, from 0 (the initial state) to `seconds`; y (steps +
        1, 2) firing rates y1, y2; out = y1 - y2. Floats converted from Q16.
    """
    ctrl = make_controller(step_s=h, tau_s=[tau, tau], T_s=[T, T], w=unit_weights(w), b=b, u0=u0)
    steps = int(round(seconds / h))
    x0, _v0 = ctrl.state()
    x, _v, _targets = ctrl.run(steps)
    x = np.vstack([x0[None, :], x])
    y = from_q16(np.maximum(x, 0))
    t = np.arange(steps + 1) * (int(round(h * 1e6)) * 1e-6)
    return t, y, y[:, 0] - y[:, 1]


@dataclass(frozen=True)
class Oscillation:
    """What a signal does over the measured window."""

    kind: str                   # "oscillates", "decays" (to rest, or slowly), "locked" (constant)
    period_s: float | None      # mean time between upward crossings of the mean
    amplitude: float            # (max - min) / 2 over the window
    mean: float
    decay_ratio: float | None   # amplitude of the window's 2nd half / its 1st half
    window_s: tuple[float, float]


def measure_oscillation(t, s, *, last_fraction: float = 0.5, min_amplitude: float = 1e-3):
    """Period and amplitude of s(t) over its last `last_fraction` of samples.

    Kinds: "oscillates" needs at least 3 upward crossings of the window's mean, an amplitude
    (max - min) / 2 above min_amplitude and an amplitude that does not shrink (2nd half of the
    window / 1st half >= 0.98). "decays": the amplitude shrinks, or is gone with s near 0 (the
    unit's rest). "locked": s settles at a non-zero constant (one neuron won). "too_short": a
    large, steady swing with fewer than 3 crossings: run longer.
    """
    t = np.asarray(t, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    k0 = int(len(s) * (1.0 - last_fraction))
    tw, sw = t[k0:], s[k0:]
    window = (float(tw[0]), float(tw[-1]))
    amp = float((sw.max() - sw.min()) / 2)
    mean = float(sw.mean())
    settled = "locked" if abs(sw[-1]) >= min_amplitude else "decays"
    if amp < min_amplitude:
        return Oscillation(settled, None, amp, mean, None, window)
    half = len(sw) // 2
    a1 = (sw[:half].max() - sw[:half].min()) / 2
    a2 = (sw[half:].max() - sw[half:].min()) / 2
    ratio = float(a2 / a1) if a1 > 0 else 0.0
    d = sw - mean
    idx = np.nonzero((d[:-1] < 0) & (d[1:] >= 0))[0]
    # linear interpolation of each upward crossing between samples idx and idx + 1
    tc = tw[idx] - d[idx] * (tw[idx + 1] - tw[idx]) / (d[idx + 1] - d[idx])
    if len(tc) < 3:
        return Oscillation(settled if ratio < 0.98 else "too_short", None, amp, mean, ratio,
                           window)
    period = float(np.mean(np.diff(tc)))
    return Oscillation("oscillates" if ratio >= 0.98 else "decays", period, amp, mean, ratio,
                       window)


def matsuoka_condition(*, tau: float, T: float, b: float, w: float) -> tuple[float, float]:
    """Matsuoka's bounds for a two-neuron unit to oscillate: (1 + tau/T, 1 + b); w must lie
    strictly between them (docs/field_notes.md, docs/thesis.md section 1)."""
    return 1.0 + tau / T, 1.0 + b


def matsuoka_period_estimate(*, tau: float, T: float, b: float, w: float) -> float | None:
    """Matsuoka (2011)'s frequency estimate as a period, seconds: good to ~1 % at tau/T of 0.4-0.5,
    ~27 % short at tau/T = 0.1 (docs/field_notes.md). None where the formula has no real root."""
    arg = ((tau + T) * b - tau * w) / (tau * w)
    if arg <= 0:
        return None
    return float(2 * np.pi / (np.sqrt(arg) / T))


