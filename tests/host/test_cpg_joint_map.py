"""The joint map (docs/joint_map.md), the C function nv_joint_target_rad through nervo._nvcore:
target = lo + (hi - lo) (1 + clamp(gain * signal, -1, 1)) / 2, always inside [lo, hi]."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervo import _nvcore
from nervo.host.gait.cpg import make_controller
from nervo.host.fixed import Q16_MAX, Q16_MIN, from_q16, to_q16

q16 = st.integers(min_value=Q16_MIN, max_value=Q16_MAX)


def float_map(lo, hi, gain, signal):
    s = np.clip(gain * signal, -1.0, 1.0)
    return (lo + hi) / 2 + (hi - lo) / 2 * s


@settings(max_examples=400, deadline=None)
@given(lo=q16, hi=q16, gain=q16, signal=q16)
def test_target_always_inside_limits(lo, hi, gain, signal):
    if lo >= hi:
        with pytest.raises(ValueError):
            _nvcore.joint_target_rad(lo, hi, gain, signal)
        return
    t = _nvcore.joint_target_rad(lo, hi, gain, signal)
    assert lo <= t <= hi


@settings(max_examples=300, deadline=None)
@given(lo=st.floats(-3.0, 3.0), span=st.floats(0.01, 4.0), gain=st.floats(-20.0, 20.0),
       signal=st.floats(-2.0, 2.0))
def test_target_matches_the_real_formula(lo, span, gain, signal):
    """Within a few LSB of mid + half * clamp(gain * signal, -1, 1) in real arithmetic (the
    inputs are rounded to Q16 first; gain * signal rounds once more in nv_q16_mul)."""
    qlo, qhi, qg, qs = (to_q16(v) for v in (lo, lo + span, gain, signal))
    want = float_map(from_q16(qlo), from_q16(qhi), from_q16(qg), from_q16(qs))
    got = from_q16(_nvcore.joint_target_rad(qlo, qhi, qg, qs))
    assert got == pytest.approx(want, abs=span / 65536 + 2 / 65536)


def test_known_points():
    one = 65536
    lo, hi = to_q16(0.1), to_q16(2.5)    # the humanoid's knee (docs/thesis.md section 4)
    assert _nvcore.joint_target_rad(lo, hi, one, 0) == (lo + hi) // 2
    assert _nvcore.joint_target_rad(lo, hi, one, one) == hi
    assert _nvcore.joint_target_rad(lo, hi, one, 5 * one) == hi
    assert _nvcore.joint_target_rad(lo, hi, one, -one) == lo
    assert _nvcore.joint_target_rad(lo, hi, -one, one) == lo   # a negative gain flips the joint
    assert _nvcore.joint_target_rad(-one, one, one // 2, one) == one // 2


def test_controller_targets_are_the_map_of_the_unit_outputs():
    lo, hi, gain = [-1.5, 0.1], [1.5, 2.5], [3.0, 0.8]
    w = np.array([[0, 2, 0, 0], [2, 0, 0.4, 0], [0, 0, 0, 2], [0.4, 0, 2, 0]], dtype=float)
    ctrl = make_controller(step_s=0.002, tau_s=[0.1] * 4, T_s=[0.5] * 4, w=w, b=2.5, u0=1.0,
                           lo_rad=lo, hi_rad=hi, gain=gain)
    qlo, qhi, qg = to_q16(np.array(lo)), to_q16(np.array(hi)), to_q16(np.array(gain))
    seen_lo = seen_hi = False
    for _ in range(2000):
        targets = ctrl.tick()
        outs = ctrl.unit_outputs()
        for j in range(2):
            assert targets[j] == _nvcore.joint_target_rad(int(qlo[j]), int(qhi[j]), int(qg[j]),
                                                          int(outs[j]))
            assert qlo[j] <= targets[j] <= qhi[j]
        seen_lo |= bool(targets[0] == qlo[0])
        seen_hi |= bool(targets[0] == qhi[0])
    assert seen_lo and seen_hi   # gain 3 on a ~0.5 swing drives joint 0 to both limits
