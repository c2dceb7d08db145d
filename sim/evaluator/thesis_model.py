"""The "thesis" sensor/actuator model of PopulationEvaluator (sim/evaluator/batch_eval.py): the
five thesis bodies (docs/thesis.md).

Every control step is a physics step of h = 1 ms (docs/thesis.md section 1: controller and
physics share the step):
    sensordata (all sims) -> ThesisTerminals.q16 (numpy, no loop over individuals)
    -> CtrlBatch.tick -> joint targets, Q16 rad
    -> ctrl = targets (the bodies' position actuators, the thesis's PD muscle).

An individual stops after `steps` steps (thesis: 10,000 of 1 ms = 10 s) or at the step where it
is first seen fallen (sim/world/fall.py; thesis 5.1). The energy term (docs/thesis.md section 5,
"future work") is the sum over steps and joints of |ctrl change| (rad), which charges jumpy
gaits.

Trials (the default preset asks for 3): trial k is perturbed by a Perturbation drawn from
(batch.trial_seed, k) alone -- the same trials for every individual of the batch --. A perturbed
trial moves every joint of the start pose and gives it a small start velocity, and scales every
body's mass (and inertia) and every geom's sliding friction by a few per cent (docs/evaluate.md
says why these ranges). Trial 0 of a 1-trial batch is not perturbed: the start pose exactly, the
nominal model (the thesis: one deterministic evaluation). Masses and frictions go through
mujoco.batch's per-simulation fields (Batch.expand, then set_const), never through copies of the
model.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from nervo.host.fixed import ONE
from nervo.sim.evaluator import episode_kernel
from nervo.sim.evaluator.episode import row_sum

THESIS_STEPS = 10_000          # thesis table 5.1: 10,000 steps of h = 1 ms
_TRIAL_TAG = 0x7E1A            # mixed into the trial seed: thesis-body trials


@dataclass(frozen=True)
class Perturbation:
    """The ranges a perturbed trial of a thesis body is drawn from (docs/evaluate.md).

    joint_rad: each joint of the start pose moved by U(-a, a) rad (inside its limits).
    joint_velocity_rad_s: each joint starts with a velocity U(-a, a) rad/s.
    mass_scale: every body's mass, and its inertia, x U(lo, hi), per body.
    friction_scale: every geom's sliding friction x U(lo, hi), one factor per trial (MuJoCo
        takes the larger of two geoms' frictions, so a factor per geom would be masked).
    """

    joint_rad: float = 0.02
    joint_velocity_rad_s: float = 0.05
    mass_scale: tuple[float, float] = (0.97, 1.03)
    friction_scale: tuple[float, float] = (0.95, 1.05)

    def __post_init__(self):
        if not (math.isfinite(self.joint_rad) and self.joint_rad >= 0 and
                math.isfinite(self.joint_velocity_rad_s) and self.joint_velocity_rad_s >= 0):
            raise ValueError("joint_rad and joint_velocity_rad_s must be finite and >= 0")
        for name in ("mass_scale", "friction_scale"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ValueError(f"perturbation {name} must be a range 0 < lo <= hi, got "
                                 f"({lo}, {hi})")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Trials:
    """K perturbed trials' parameters, as drawn (arrays with K rows)."""

    joint_rad: np.ndarray             # (K, J) start-pose offsets
    joint_velocity_rad_s: np.ndarray  # (K, J) start velocities
    mass_scale: np.ndarray            # (K, nbody), the world body's 1
    friction_scale: np.ndarray        # (K,)


class ThesisModel:
    """The thesis bodies' part of PopulationEvaluator: MuJoCo sensors, a tick every physics
    step, the joint map straight to the actuators, Perturbation trials.

    Args:
      steps: steps of 1 ms per evaluation (thesis 10,000).
      perturbation: the ranges of a perturbed trial (batches of 2 or more trials); None keeps
        every trial nominal.
    """

    DEFAULT_TIME_SCALE = 1.0      # the thesis's time constants as decoded

    name = "thesis"

    def __init__(self, *, steps: int = THESIS_STEPS,
                 perturbation: Perturbation | None = Perturbation()):
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        self.steps = int(steps)
        self.perturbation = perturbation

    def load(self, ev) -> dict:
        """The lazy part the model owns: the body, its terminals and fall rule, the period."""
        from nervo.sim.world.body import load_body
        from nervo.sim.world.fall import FallRule
        from nervo.sim.world.terminals import ThesisTerminals

        body = load_body(ev.body_name, ev.terrains[0], **ev.terrain_options)
        return {"body": body, "terminals": ThesisTerminals(body), "fall": FallRule(body),
                "control_period_us": int(round(body.model.opt.timestep * 1e6)), "nstep": 1}

    def ticks(self, lazy) -> int:
        return self.steps

    def draw_trials(self, lazy, trial_seed: int, trials: int) -> Trials | None:
        """K perturbed trials from (trial_seed, k) alone; None for a single trial or no
        perturbation (the thesis: one deterministic evaluation)."""
        p = self.perturbation
        if trials == 1 or p is None:
            return None
        m = lazy["body"].model
        nj = lazy["body"].manifest.n_joints
        out = {k: [] for k in ("q", "v", "m", "f")}
        for k in range(trials):
            rng = np.random.default_rng([int(trial_seed) & 0xFFFFFFFFFFFFFFFF, _TRIAL_TAG, k])
            out["q"].append(rng.uniform(-p.joint_rad, p.joint_rad, size=nj))
            out["v"].append(rng.uniform(-p.joint_velocity_rad_s, p.joint_velocity_rad_s,
                                        size=nj))
            ms = rng.uniform(*p.mass_scale, size=m.nbody)
            ms[0] = 1.0
            out["m"].append(ms)
            out["f"].append(rng.uniform(*p.friction_scale))
        return Trials(np.array(out["q"]), np.array(out["v"]), np.array(out["m"]),
                      np.array(out["f"]))

    def nominal_trials(self, lazy, n: int):
        """(trials, trial_of) of a run given no trials: the nominal start and model."""
        return None, None

    def apply_trials(self, lazy, b, trials: Trials | None, trial_of) -> None:
        """Each simulation's masses and frictions: its trial's (trial_of[s] of trials), or the
        nominal model's when trials is None (a cached Batch may hold an earlier call's)."""
        nom = lazy["nominal"]
        if trials is None:
            if b.expanded("body_mass") is None:
                return                      # never perturbed: the shared model's fields
            ms = np.ones((b.nsim, nom["body_mass"].shape[0]))
            fs = np.ones(b.nsim)
        else:
            ms = trials.mass_scale[trial_of]
            fs = trials.friction_scale[trial_of]
        b.expand("body_mass")[:] = nom["body_mass"][None] * ms
        b.expand("body_inertia")[:] = nom["body_inertia"][None] * ms[:, :, None]
        fr = b.expand("geom_friction")
        fr[:] = nom["geom_friction"][None]
        fr[:, :, 0] = nom["geom_friction"][None, :, 0] * fs[:, None]
        b.set_const()

    def admit(self, lazy, images):
        """(images, refused): CtrlBatch(expect_body=...) checks every image and raises."""
        return images, None

    def prepare(self, lazy, ctrl_batch, images) -> None:
        return None

    def run_kernel(self, ev, images, trials, trial_of, ticks, prep, refused, profile):
        return episode_kernel.run_thesis(ev, images, trials, trial_of, ticks, profile)

    def start(self, ev, lazy, b, trials, trial_of, prep, refused, trace):
        return _ThesisRun(ev, lazy, b, trials, trial_of)


class _ThesisRun:
    """One episode of the thesis model inside PopulationEvaluator's loop."""

    def __init__(self, ev, lazy, b, trials, trial_of):
        import mujoco

        body = lazy["body"]
        man = body.manifest
        self._terms, self._fall = lazy["terminals"], lazy["fall"]
        self._nthread = ev.nthread
        n = b.nsim if trial_of is None else len(trial_of)
        b.reset(keyframe=np.zeros(n, dtype=np.int32), stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos, ctrl = b.bind("qpos"), b.bind("ctrl")
        # the start pose inside the joint limits, the actuators holding it (a trial's offsets
        # and start velocities on top)
        q = qpos[:, body.joint_qpos_adr]
        if trials is not None:
            q = q + trials.joint_rad[trial_of]
            b.bind("qvel")[:, body.joint_dof_adr] = trials.joint_velocity_rad_s[trial_of]
        q = np.clip(q, np.asarray(man.joint_lo_rad), np.asarray(man.joint_hi_rad))
        qpos[:, body.joint_qpos_adr] = q
        ctrl[:, :] = q
        b.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
        self.qpos, self.ctrl = qpos, ctrl
        self.sd = b.bind("sensordata")
        self._prev = ctrl.copy()
        self.step_kw = {"stage": mujoco.mjtStage.mjSTAGE_VEL}

    def seen_fallen(self):
        """(seen, diverged): the fall rule's flags; a non-finite state is a fall here."""
        return self._fall.fell(self.sd, self.qpos), None

    def sense(self, k, active, trace):
        """(terminals Q16, the simulations the controller ticks)."""
        return self._terms.q16(self.sd), active

    def actuate(self, targets, active, trace) -> None:
        # every row, stopped ones too (they are not stepped): no fancy-indexed copy
        np.multiply(targets, 1.0 / ONE, out=self.ctrl)

    def energy(self, active) -> np.ndarray:
        """This step's energy term of the active simulations: sum |ctrl change| (rad)."""
        e = row_sum(np.abs(self.ctrl[active] - self._prev[active]))
        self._prev[active] = self.ctrl[active]
        return e


__all__ = ["Perturbation", "THESIS_STEPS", "ThesisModel", "Trials"]
