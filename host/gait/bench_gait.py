"""The default gait of `nervo bench firmware`: a random quadruped-sized chromosome, compiled.

8 joints (16 neurons, like a 4-legged robot with 2 servos a leg) and the thesis's terminal rule
t = 7q + 2b + 10 with q = 8 joints and b = 4 feet: 74 GP terminals, 70 sensor terminals and the
run's 4 constants (docs/thesis.md section 2). The programs are random height-h trees through the
real GP compiler (host/cognitive/gp_compiler.py via host/gait/gait_build.py), so their size after
dead-code removal, folding and sharing is what evolution produces, not a hand-made worst case.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nervo.host.cognitive import genome as gn
from nervo.host.gait import gait_build
from nervo.host.gait.gait_image import GaitImageError

N_JOINTS = 8
N_FEET = 4
N_TERMINALS_GP = 7 * N_JOINTS + 2 * N_FEET + 10   # 74, docs/thesis.md section 2
BODY_NAME = "bench-quadruped-8j"


@dataclass(frozen=True)
class _BenchBody:
    """The few manifest fields build_gait_image reads, for a body that has no MJCF here."""

    name: str
    servo_ids: tuple[int, ...]
    joint_lo_rad: tuple[float, ...]
    joint_hi_rad: tuple[float, ...]
    joint_gain: tuple[float, ...]
    n_terminals_gp: int

    @property
    def n_neurons(self) -> int:
        return 2 * len(self.servo_ids)


def bench_body() -> _BenchBody:
    return _BenchBody(BODY_NAME, tuple(range(1, N_JOINTS + 1)), (-0.8,) * N_JOINTS,
                      (0.8,) * N_JOINTS, (1.0,) * N_JOINTS, N_TERMINALS_GP)


def bench_gait(*, height: int = 10, seed: int = 0, step_us: int = 5000, tries: int = 50):
    """(GaitImage, program sizes) of a random chromosome for the bench body.

    A random chromosome may have a time constant too short for the step (nv_ctrl_init refuses
    h/tau >= 2); the next draw of the same generator is taken then, up to `tries` times, so the
    result depends only on (height, seed, step_us).
    """
    body = bench_body()
    spec = gn.GenomeSpec(body.n_neurons, body.n_terminals_gp, height)
    rng = np.random.default_rng(seed)
    last = None
    for _ in range(tries):
        genes = gn.random_population(spec, 1, rng)[0]
        consts = gn.random_constants(rng)
        image, sizes = gait_build.build_gait_image(spec, genes, consts, body, step_us=step_us)
        try:
            image.verify()
        except GaitImageError as exc:
            last = exc
            continue
        return image, sizes
    raise ValueError(f"no verifiable random gait in {tries} draws (last: {last})")
