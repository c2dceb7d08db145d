"""nervo._nvcore.Controller: the binding of firmware/core/nv_ctrl.h (parameters, errors, tick,
run, state) - thin, so these check that Python sees exactly what the C core does."""
from __future__ import annotations

import gc
import os
import time

import numpy as np
import pytest

from nervo import _nvcore
from nervo.host.gait.cpg import make_controller, unit_weights
from nervo.host.fixed import to_q16

ONE = 65536


def q16_unit(**over):
    kw = dict(step_us=10_000, tau_s=[ONE, ONE], T_s=[12 * ONE, 12 * ONE],
              w=[0, 2 * ONE, 2 * ONE, 0], b=to_q16(2.5), u0=ONE, lo_rad=[-ONE], hi_rad=[ONE],
              gain=[ONE])
    kw.update(over)
    return kw


def test_state_coefficients_and_reset():
    c = _nvcore.Controller(**q16_unit())
    assert (c.n_neurons, c.n_joints, c.n_terminals) == (2, 1, 0)
    x, v = c.state()
    assert x.dtype == np.int32 and list(x) == [6554, 0] and list(v) == [0, 0]
    h_tau, h_T = c.coefficients()
    assert list(h_tau) == [10737418, 10737418] and list(h_T) == [894785, 894785]
    for _ in range(500):
        c.tick()
    assert list(c.state()[0]) != [6554, 0]
    c.reset()
    assert list(c.state()[0]) == [6554, 0]
    assert isinstance(c, _nvcore.controller_type())


def test_run_is_repeated_tick_bit_for_bit():
    a = _nvcore.Controller(**q16_unit(w=[[0, 2 * ONE], [2 * ONE, 0]]))   # nested w works too
    b = _nvcore.Controller(**q16_unit())
    xs, vs, ts = a.run(3000)
    assert xs.shape == (3000, 2) and ts.shape == (3000, 1)
    for k in range(3000):
        t = b.tick()
        if k % 500 == 499:
            x, v = b.state()
            assert np.array_equal(x, xs[k]) and np.array_equal(v, vs[k])
            assert np.array_equal(t, ts[k])
    assert np.array_equal(a.state()[0], b.state()[0])
    assert a.run(10, record=False) is None


def test_programs_feed_the_neurons():
    # feed_0 = terminal 1, feed_1 = constant 2; kept alive by the controller after del
    progs = [bytes([0x01, 1]), bytes([0x02, 2])]
    c = _nvcore.Controller(**q16_unit(), consts=[0, 0, -ONE // 4, 0], programs=progs,
                           n_terminals=3)
    del progs
    gc.collect()
    terms = np.array([5, 3 * ONE, 7], dtype=np.int32)
    c.tick(terms)
    assert list(c.feeds()) == [3 * ONE, -ONE // 4]
    c.tick([1, 2, 3])                  # a list of ints works as well
    assert list(c.feeds()) == [2, -ONE // 4]
    with pytest.raises(ValueError, match="3 values"):
        c.tick([1, 2])
    # a large feed drives neuron 0 up compared with an unfed twin
    fed = _nvcore.Controller(**q16_unit(), programs=[bytes([0x01, 0]), None], n_terminals=1)
    unfed = _nvcore.Controller(**q16_unit())
    for _ in range(50):
        fed.tick([2 * ONE])
        unfed.tick()
    assert fed.state()[0][0] > unfed.state()[0][0] + ONE // 2


@pytest.mark.parametrize("over, code, text", [
    (dict(tau_s=[ONE] * 3, T_s=[ONE] * 3, w=[0] * 9), 1, "even"),
    (dict(tau_s=[0, ONE]), 2, "tau"),
    (dict(T_s=[ONE, -ONE]), 2, "tau"),
    (dict(step_us=0), 3, "step_us"),
    (dict(step_us=2_000_000), 3, "step_us"),
    (dict(w=[0, -1, ONE, 0]), 4, "weights"),
    (dict(w=[ONE, ONE, ONE, 0]), 4, "self-weight"),
    (dict(lo_rad=[ONE], hi_rad=[ONE]), 5, "lo_rad"),
    (dict(n_terminals=129), 6, "NV_MAX_TERMINALS"),
])
def test_refused_parameters_raise_with_the_core_code(over, code, text):
    with pytest.raises(ValueError, match=text) as info:
        _nvcore.Controller(**q16_unit(**over))
    assert info.value.code == code


def test_refused_program_names_the_neuron_and_the_verifier_error():
    with pytest.raises(ValueError, match=r"programs\[1\]") as info:
        _nvcore.Controller(**q16_unit(), programs=[None, bytes([0x01, 9])], n_terminals=2)
    assert info.value.code == 7
    with pytest.raises(ValueError):
        _nvcore.Controller(**q16_unit(), programs=[None], n_terminals=2)   # wrong count
    with pytest.raises(TypeError):
        _nvcore.Controller(**q16_unit(), programs=[None, "PUSH"], n_terminals=2)


def test_bad_values_are_errors_not_crashes():
    with pytest.raises(ValueError, match="outside Q16"):
        _nvcore.Controller(**q16_unit(tau_s=[2**31, ONE]))
    with pytest.raises(TypeError, match="to_q16"):
        _nvcore.Controller(**q16_unit(tau_s=[1.0, 1.0]))
    with pytest.raises(ValueError, match="hold 4 values"):
        _nvcore.Controller(**q16_unit(w=[0, 1, 1]))


def test_make_controller_converts_reals():
    c = make_controller(step_s=0.01, tau_s=[1, 1], T_s=[12, 12], w=unit_weights(2), b=2.5, u0=1)
    d = _nvcore.Controller(**q16_unit())
    assert np.array_equal(c.run(200)[0], d.run(200)[0])


def test_tick_batch_is_each_controller_ticked_alone():
    progs = [bytes([0x01, 0]), None]
    batch = [_nvcore.Controller(**q16_unit(), programs=progs, n_terminals=1) for _ in range(3)]
    alone = [_nvcore.Controller(**q16_unit(), programs=progs, n_terminals=1) for _ in range(3)]
    terms = np.array([[0], [ONE // 2], [-ONE]], dtype=np.int32)
    for _ in range(100):
        targets = _nvcore.tick_batch(batch, terms)
        assert targets.shape == (3, 1)
        for i, c in enumerate(alone):
            assert np.array_equal(c.tick(terms[i]), targets[i])
    assert len({int(c.state()[0][0]) for c in batch}) == 3    # different feeds, different states
    with pytest.raises(ValueError, match="shape"):
        _nvcore.tick_batch(batch, np.zeros((2, 1), dtype=np.int32))
    with pytest.raises(ValueError, match="share"):
        _nvcore.tick_batch(batch + [_nvcore.Controller(**q16_unit())], None)
    with pytest.raises(TypeError):
        _nvcore.tick_batch([object()])


# --- CtrlBatch.tick(nthread > 1): the batch's worker pool (bind_gait.c) ---------------------
def _random_batch_images(n: int, seed: int = 4) -> list[bytes]:
    from nervo.sim.evaluator.bench_eval import random_images

    return random_images("luxo2", n, 6, seed)[0]


def _threads_of_this_process() -> int:
    return len(os.listdir("/proc/self/task"))


def _threads_once_reaped(expected: int) -> int:
    """The thread count, waiting (up to 5 s) for it to fall to expected: pthread_join returns
    when the kernel clears the thread's tid, a moment before the task leaves /proc/self/task,
    and on a loaded machine that moment shows (this test saw 3 threads for 2 once)."""
    import time

    deadline = time.monotonic() + 5.0
    n = _threads_of_this_process()
    while n > expected and time.monotonic() < deadline:
        time.sleep(0.01)
        n = _threads_of_this_process()
    return n


def test_pool_ticks_repeatedly_bit_exact_with_one_thread():
    images = _random_batch_images(24)
    one, pooled = _nvcore.CtrlBatch(images), _nvcore.CtrlBatch(images)
    rng = np.random.default_rng(8)
    active = np.ones(one.n, dtype=bool)
    drop = iter(rng.permutation(one.n))
    moved = 0
    for step in range(300):
        terms = rng.integers(-2 * ONE, 2 * ONE, size=(one.n, one.n_terminals), dtype=np.int32)
        if step % 10 == 9 and active.any():   # controllers drop out, to fewer than 4, to none
            active[next(drop)] = False
        nthread = (2, 3, 2, 64)[step // 75]   # a new nthread remakes the pool
        want = one.tick(terms, active=active, nthread=1)
        got = pooled.tick(terms, active=active, nthread=nthread)
        assert np.array_equal(got, want)
        assert np.array_equal(pooled.feeds(), one.feeds())
        moved += int(np.any(want != 0))
    assert not active.any() and moved > 100     # the targets were not all zero
    assert np.array_equal(pooled.unit_outputs(), one.unit_outputs())


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux /proc")
def test_dealloc_joins_a_live_pool():
    images = _random_batch_images(8)
    terms = np.zeros((8, _nvcore.CtrlBatch(images[:1]).n_terminals), dtype=np.int32)
    before = _threads_of_this_process()
    batch = _nvcore.CtrlBatch(images)
    batch.tick(terms, nthread=4)
    assert _threads_of_this_process() == before + 3     # 3 workers sleep between ticks
    batch.tick(terms, nthread=4)
    assert _threads_of_this_process() == before + 3     # the same ones, not new ones
    del batch
    gc.collect()
    assert _threads_once_reaped(before) == before
    for _ in range(20):                                  # no thread left behind by many batches
        _nvcore.CtrlBatch(images).tick(terms, nthread=3)
    assert _threads_once_reaped(before) == before


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_pool_inherited_through_fork_is_replaced_not_waited_on():
    images = _random_batch_images(8)
    pooled, one = _nvcore.CtrlBatch(images), _nvcore.CtrlBatch(images)
    terms = np.full((8, one.n_terminals), ONE // 3, dtype=np.int32)
    assert np.array_equal(pooled.tick(terms, nthread=2), one.tick(terms))
    pid = os.fork()
    if pid == 0:                    # the child: its copy of the pool has no threads
        ok = all(np.array_equal(pooled.tick(terms, nthread=2), one.tick(terms)) for _ in range(5))
        os._exit(0 if ok else 1)
    deadline = time.monotonic() + 30
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            pytest.fail("a tick in the forked child waited forever on the parent's workers")
        time.sleep(0.01)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
