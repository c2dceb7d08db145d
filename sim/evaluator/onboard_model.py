"""The "onboard" sensor/actuator model of PopulationEvaluator (sim/evaluator/batch_eval.py): the
servo bodies (docs/servo_evolution.md).

The controller runs at the board's rate, the physics faster: every control tick (the manifest's
board.control_period_us, 10 ms on the OpenRB-150) the physics advances period / timestep steps
(2 ms by default: 5 steps), and

    sensordata -> servo registers (OnboardTerminals.registers: ticks, 0.229 rpm units, with the
                  trial's sensor noise added before quantizing, as an encoder would)
    -> BusDelay (the trial's latency, 1 or 2 ticks) -> the firmware's Q16 conversion
    -> CtrlBatch.tick -> targets (Q16 rad)
    -> the firmware's safety rules (firmware/app/nv_app_loop.c control_tick): clamp to the
       joint range, move the goal at most max_speed_rad_s * period per tick, to Goal Position
       ticks clamped to the tick limits
    -> backlash: the goal the motor side sees trails the written goal by up to half the
       trial's dead band (a play operator, see Randomization.backlash_deg)
    -> ctrl of the servo actuators (sim/world/servo_model.py) -> Batch.step(nstep=period / dt).

The gait image's CPG step is the control period (build_gait_image(..., step_us=period)).

The start, as the firmware makes it (nv_app_loop.c nv_app_start, control_tick; docs/firmware.md
"Soft start"): the body stands at its start pose and the servos arm there on the first tick
(goal = the pose read). Then the goal moves toward the gait's initial pose (what the reset
network commands, clamped to the joint range) at soft_start_speed_rad_s, and the controller is
not ticked; on the tick after the goal reaches that pose the oscillators start. The trial's
duration counts from the first tick, soft start included, as `nervo virtual-robot` counts it
from the moment the firmware armed the servos (sim/robot/mujoco_plant.py "Held start").

A fall is the manifest's fall rule with the torso tilt (sim/world/fall.py) or a non-finite state;
an image the firmware would refuse (nv_gait_load) is not run (NaN distance, counted fallen). The
energy term is sum |torque x velocity| x dt (J).

Domain randomization (Randomization): per trial k, drawn from (batch.trial_seed, k) only, so the
same trials are shared by every individual of a batch and an individual evaluated alone gets
bit-for-bit its fitness in any batch. Everything physical goes through mujoco.batch per-
simulation fields (Batch.expand: body_mass, body_inertia, geom_friction, actuator_gainprm,
actuator_biasprm; then set_const), never through copies of a model file.

The terminal set: by default angles and velocities only (2 x joints terminals); loads=True
adds the manifest's loads (3 x joints), imu=True the IMU's 4 (a manifest with an imu). The
firmware builds all of them (nv_app_loop.c control_tick), the IMU where the board has one.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from nervo import _nvcore
from nervo.host import fixed
from nervo.host.bodies.manifest import parse_body_spec
from nervo.host.bodies.servo_manifest import (_read_json, evolved_manifest, load_servo_manifest,
                                              resolve_manifest_path)
from nervo.host.servo.servo_map import DEFAULT_MAX_SPEED_RAD_S as MAX_SPEED_RAD_S
from nervo.host.servo.servo_map import DEFAULT_SOFT_START_RAD_S as SOFT_START_RAD_S
from nervo.sim.evaluator import episode_kernel
from nervo.sim.evaluator.episode import row_sum
from nervo.sim.world.counter_rng import VELOCITY_LANE, trial_noise
from nervo.sim.world.onboard_terminals import BusDelay, OnboardTerminals, mul_q32_to_q16

DURATION_S = 10.0
TIMESTEP_S = 0.002                 # physics step; implicitfast is stable here (docs/field_notes.md)
# MAX_SPEED_RAD_S, SOFT_START_RAD_S: the servo map's defaults (docs/servo_map.md)
_SEED_TAG = 0x5E7A0


def step_per_tick_q16(speed_rad_s: float, control_period_us: int) -> int:
    """nv_app_loop.c step_per_tick: the servo map's speed (Q16, as SERVO_MAP_SET packs it)
    times the period, in Q16 rad per tick, at least one LSB."""
    return max(1, int(round(speed_rad_s * 65536)) * int(control_period_us) // 1_000_000)


def initial_pose_q16(ctrl_batch, images: list[bytes]) -> np.ndarray:
    """(n, J) Q16: each image's initial pose, the joint targets of its network at reset (the
    firmware's init_rad before the range clamp; nv_app_start). ctrl_batch must be fresh."""
    outs = np.asarray(ctrl_batch.unit_outputs(), dtype=np.int64)
    pose = np.empty_like(outs)
    maps: dict = {}
    for k, img in enumerate(images):
        key = bytes(img)
        if key not in maps:
            d = _nvcore.gait_decode(key)
            maps[key] = list(zip(d["joint_lo_rad"], d["joint_hi_rad"], d["joint_gain"]))
        for j, (lo, hi, gain) in enumerate(maps[key]):
            pose[k, j] = _nvcore.joint_target_rad(lo, hi, gain, int(outs[k, j]))
    return pose


@dataclass(frozen=True)
class Randomization:
    """Ranges of the domain randomization, each drawn per trial (item 5).

    mass_scale: every body's mass (and inertia, the same shape) x U(lo, hi), per body.
    friction: sliding friction of every geom U(lo, hi). MuJoCo takes the larger of the two
        geoms' frictions for a contact, so the feet get the floor's value too: randomizing
        only the floor would be masked by the feet's 1.0.
    kp_scale: every servo's P gain x U(lo, hi), per servo (actuator gainprm / biasprm).
    latency_ticks: the bus latency, an integer in lo..hi control ticks (BusDelay).
    angle_noise_ticks: std of the noise on the encoder before quantizing (ticks).
    velocity_noise_rad_s: std of the noise on the reported velocity (rad/s). Both noises are
        near-Gaussian (a sum of four uniforms, sim/world/counter_rng.py), drawn from (trial seed,
        trial, tick, joint) alone.
    backlash_deg: each servo's gear play U(lo, hi) degrees. The XL330 reads its position on
        the output horn, so the play sits between the motor and the horn where the loop cannot
        see it: after a reversal the horn lags the motor by up to the play. It is modelled as a
        play operator on the goal the actuator tracks (the goal moves only once the written
        goal leaves a band of +- half the play around it), which gives that lag and the dead
        band, at the control rate. A dead band on the reported position instead would make
        the servo hunt, which the real loop, closed on the horn, does not.
    """

    mass_scale: tuple[float, float] = (0.9, 1.1)
    friction: tuple[float, float] = (0.5, 1.0)
    kp_scale: tuple[float, float] = (0.8, 1.2)
    latency_ticks: tuple[int, int] = (1, 2)
    angle_noise_ticks: float = 1.0
    velocity_noise_rad_s: float = 0.05
    backlash_deg: tuple[float, float] = (0.0, 2.0)

    @classmethod
    def off(cls, latency_ticks: int = 1) -> "Randomization":
        """No randomization: nominal model, the manifest's latency, no noise or play."""
        return cls((1.0, 1.0), (1.0, 1.0), (1.0, 1.0), (latency_ticks, latency_ticks), 0.0,
                   0.0, (0.0, 0.0))

    def __post_init__(self):
        for name in ("mass_scale", "friction", "kp_scale", "backlash_deg", "latency_ticks"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(f"randomization {name} must be a range 0 <= lo <= hi, got "
                                 f"({lo}, {hi})")
        if self.mass_scale[0] <= 0 or self.kp_scale[0] <= 0:
            raise ValueError("mass_scale and kp_scale must be > 0")
        if not 0 <= self.latency_ticks[0] <= self.latency_ticks[1] <= 3 or \
                any(int(v) != v for v in self.latency_ticks):
            raise ValueError(f"latency_ticks must be whole ticks in 0..3, got {self.latency_ticks}")
        if self.angle_noise_ticks < 0 or self.velocity_noise_rad_s < 0:
            raise ValueError("sensor noise must be >= 0")

    def to_dict(self) -> dict:
        return asdict(self)

    def with_(self, **changes) -> "Randomization":
        return replace(self, **changes)

    @classmethod
    def from_manifest(cls, name_or_path) -> "Randomization":
        """The defaults, overridden by the manifest's optional "randomization" object (keys
        as the fields: {"friction": [0.4, 1.0], "backlash_deg": [0, 3]}); ValueError names a
        bad key or value."""
        text, _ = parse_body_spec(name_or_path)
        path = resolve_manifest_path(text)
        raw = _read_json(path).get("randomization") or {}
        if not isinstance(raw, dict):
            raise ValueError(f"{path}: randomization must be an object")
        known = set(cls.__dataclass_fields__)
        bad = sorted(set(raw) - known)
        if bad:
            raise ValueError(f"{path}: randomization.{bad[0]}: unknown; known: "
                             f"{', '.join(sorted(known))}")
        vals = {k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()}
        try:
            return cls(**vals)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: randomization: {exc}") from None


@dataclass
class TrialParams:
    """The randomized parameters of K trials, as drawn (arrays with K rows)."""

    mass_scale: np.ndarray        # (K, nbody): world body (0) always 1
    friction: np.ndarray          # (K,)
    kp_scale: np.ndarray          # (K, J)
    latency_ticks: np.ndarray     # (K,) int
    backlash_rad: np.ndarray      # (K, J)
    angle_noise_ticks: np.ndarray   # (K, ticks, J)
    velocity_noise_rad_s: np.ndarray  # (K, ticks, J)
    # the noise's source (sim/world/counter_rng.py): the arrays above are
    # std x unit_noise(trial_seed, k, tick, lane), which the C kernel computes as it goes
    trial_seed: int = 0
    angle_noise_std: float = 0.0
    velocity_noise_std: float = 0.0


class OnboardModel:
    """The servo bodies' part of PopulationEvaluator: the board's control period, the onboard
    terminals (register quantisation, bus latency, noise), the firmware's clamps and soft start,
    the servo model, Randomization trials.

    Args:
      duration_s: simulated time per trial (10 s).
      timestep_s: the physics step; the control period must be a whole number of them.
      randomization: a Randomization, or None for none (nominal).
      loads, imu: add the manifest's load / IMU terminals (off: angles and velocities).
      max_speed_rad_s: the servo map's max joint speed (firmware goal rate limit).
      soft_start_speed_rad_s: the servo map's soft start speed (the start, module doc).
    """

    # PopulationEvaluator's time_scale when none is given, and the command line's default: with
    # the thesis's time constants (median tau 4.8 s) a 10 s trial never sees a step
    # (docs/servo_evolution.md)
    DEFAULT_TIME_SCALE = 0.1

    name = "onboard"

    def __init__(self, *, duration_s: float = DURATION_S, timestep_s: float = TIMESTEP_S,
                 randomization: Randomization | None = Randomization(), loads: bool = False,
                 imu: bool = False, max_speed_rad_s: float = MAX_SPEED_RAD_S,
                 soft_start_speed_rad_s: float = SOFT_START_RAD_S):
        if not duration_s > 0 or not timestep_s > 0:
            raise ValueError("duration_s and timestep_s must be > 0")
        if not 0 < soft_start_speed_rad_s <= max_speed_rad_s:
            raise ValueError(f"need 0 < soft_start_speed_rad_s ({soft_start_speed_rad_s}) <= "
                             f"max_speed_rad_s ({max_speed_rad_s}), as the servo map does")
        self.duration_s = float(duration_s)
        self.timestep_s = float(timestep_s)
        self.randomization = randomization
        self.loads = bool(loads)
        self.imu = bool(imu)
        self.max_speed_rad_s = float(max_speed_rad_s)
        self.soft_start_speed_rad_s = float(soft_start_speed_rad_s)

    def load(self, ev) -> dict:
        """The lazy part the model owns: the body (its manifest declaring only the evolved
        terminals), the onboard terminals, the fall rule, the firmware's constants."""
        from nervo.sim.world.body import load_body
        from nervo.sim.world.fall import FallRule

        full = load_body(ev.body_name, ev.terrains[0], timestep_s=self.timestep_s,
                         **ev.terrain_options)
        man = full.manifest
        # the evolved set: the genome and the gait image read exactly these terminals
        eman = evolved_manifest(man, loads=self.loads, imu=self.imu)
        body = replace(full, manifest=eman)
        terms = OnboardTerminals(body)
        fall = FallRule(full)        # the full body: the tilt sensor is named from it
        control_period_us = man.board.control_period_us
        nstep = int(round(control_period_us * 1e-6 / self.timestep_s))
        # the firmware's joint range: the gait's range inside the servo's tick limits (Q16)
        d = terms.direction
        t0 = mul_q32_to_q16(d * (terms.min_ticks - terms.zero_ticks), terms.rad_per_tick_q32)
        t1 = mul_q32_to_q16(d * (terms.max_ticks - terms.zero_ticks), terms.rad_per_tick_q32)
        glo = np.asarray(fixed.to_q16(np.asarray(eman.joint_lo_rad)), dtype=np.int64)
        ghi = np.asarray(fixed.to_q16(np.asarray(eman.joint_hi_rad)), dtype=np.int64)
        lo_q16 = np.maximum(glo, np.minimum(t0, t1).astype(np.int64))
        hi_q16 = np.minimum(ghi, np.maximum(t0, t1).astype(np.int64))
        return {
            "body": body, "terminals": terms, "fall": fall, "nstep": nstep,
            "control_period_us": control_period_us, "lo_q16": lo_q16, "hi_q16": hi_q16,
            "step_q16": step_per_tick_q16(self.max_speed_rad_s, control_period_us),
            "soft_step_q16": step_per_tick_q16(self.soft_start_speed_rad_s, control_period_us),
        }

    def ticks(self, lazy) -> int:
        return int(round(self.duration_s * 1e6 / int(lazy["control_period_us"])))

    def nominal_trials(self, lazy, n: int):
        """(trials, trial_of) of a run given no trials: one trial, randomization off."""
        return self.draw_trials(lazy, 0, 1, nominal=True), np.zeros(n, dtype=np.int64)

    def draw_trials(self, lazy, trial_seed: int, trials: int, *,
                    nominal: bool = False) -> TrialParams:
        """K trials' parameters from (trial_seed, k) alone (nominal: randomization off)."""
        body = lazy["body"]
        nb, nj, nt = body.model.nbody, body.manifest.n_joints, self.ticks(lazy)
        r = (None if nominal else self.randomization) or \
            Randomization.off(body.manifest.board.bus_latency_ticks)
        out = {k: [] for k in ("m", "f", "kp", "lat", "bl")}
        seed = int(trial_seed) & 0xFFFFFFFFFFFFFFFF
        for k in range(trials):
            rng = np.random.default_rng([seed, _SEED_TAG, k])
            m = rng.uniform(*r.mass_scale, size=nb)
            m[0] = 1.0
            out["m"].append(m)
            out["f"].append(rng.uniform(*r.friction))
            out["kp"].append(rng.uniform(*r.kp_scale, size=nj))
            out["lat"].append(rng.integers(int(r.latency_ticks[0]), int(r.latency_ticks[1]) + 1))
            out["bl"].append(np.radians(rng.uniform(*r.backlash_deg, size=nj)))
        # sensor noise: counter-based (sim/world/counter_rng.py), so that the C kernel draws the
        # same value for (trial, tick, joint) without these arrays
        an = trial_noise(seed, trials, nt, nj, 0) * r.angle_noise_ticks
        vn = trial_noise(seed, trials, nt, nj, VELOCITY_LANE) * r.velocity_noise_rad_s
        return TrialParams(np.array(out["m"]), np.array(out["f"]), np.array(out["kp"]),
                           np.array(out["lat"], dtype=np.int64), np.array(out["bl"]), an, vn,
                           seed, float(r.angle_noise_ticks), float(r.velocity_noise_rad_s))

    def apply_trials(self, lazy, b, params: TrialParams, trial_of) -> None:
        """Write each simulation's trial parameters into the Batch's per-simulation fields."""
        nom = lazy["nominal"]
        act = lazy["body"].actuators
        mass = b.expand("body_mass")
        inertia = b.expand("body_inertia")
        fr = b.expand("geom_friction")
        gain = b.expand("actuator_gainprm")
        bias = b.expand("actuator_biasprm")
        ms = params.mass_scale[trial_of]
        mass[:] = nom["body_mass"][None] * ms
        inertia[:] = nom["body_inertia"][None] * ms[:, :, None]
        fr[:] = nom["geom_friction"][None]
        fr[:, :, 0] = params.friction[trial_of][:, None]
        kp, bkp, bkd = act.actuator_arrays(params.kp_scale[trial_of])
        gain[:, :, 0] = kp
        bias[:, :, 1] = bkp
        bias[:, :, 2] = bkd
        b.set_const()

    def admit(self, lazy, images):
        """(images, refused): an image the firmware would refuse (nv_gait_load) is not run --
        NaN fitness, so one bad child cannot stop a generation --; its place is taken by an
        accepted image (refused all: images None)."""
        man = lazy["body"].manifest
        refused = np.array([_nvcore.gait_verify(bytes(img), man)[0] != 0 for img in images])
        if refused.all():
            return None, refused
        ok_img = images[int(np.flatnonzero(~refused)[0])]
        return [ok_img if r else img for r, img in zip(refused, images)], refused

    def prepare(self, lazy, ctrl_batch, images):
        """The gait's initial pose in the firmware's range (Q16): the soft start's target."""
        return np.clip(initial_pose_q16(ctrl_batch, images), lazy["lo_q16"], lazy["hi_q16"])

    def run_kernel(self, ev, images, params, trial_of, ticks, init_q16, refused, profile):
        return episode_kernel.run_servo(ev, images, params, trial_of, init_q16, refused, ticks,
                                        profile)

    def start(self, ev, lazy, b, params, trial_of, init_q16, refused, trace):
        return _OnboardRun(lazy, b, params, trial_of, init_q16, trace)


class _OnboardRun:
    """One episode of the onboard model inside PopulationEvaluator's loop."""

    def __init__(self, lazy, b, params, trial_of, init_q16, trace):
        import mujoco

        body = lazy["body"]
        man = body.manifest
        n = len(trial_of)
        b.reset(keyframe=np.zeros(n, dtype=np.int32), stage=mujoco.mjtStage.mjSTAGE_VEL)
        self.qpos, self.qvel, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self.sd = b.bind("sensordata")
        self._terms, self._fall = lazy["terminals"], lazy["fall"]
        self._qd_cols = np.array([body.sensor_adr[f"{j}.qdot"][0] for j in man.joint_names])
        self._f_cols = np.array([body.sensor_adr[f"{j}.force"][0] for j in man.joint_names])
        self._delay = BusDelay(self._terms, params.latency_ticks[trial_of])
        self._half_play = 0.5 * params.backlash_rad[trial_of]
        self._an = params.angle_noise_ticks[trial_of]          # (n, ticks, J)
        self._vn = params.velocity_noise_rad_s[trial_of]
        self._control_period_s = lazy["control_period_us"] * 1e-6
        self._nj = man.n_joints
        self._lo, self._hi, self._step = lazy["lo_q16"], lazy["hi_q16"], lazy["step_q16"]
        self._soft = lazy["soft_step_q16"]
        self._init_q16 = init_q16
        self._trace = trace
        # the start (module doc): armed at the pose read on the first tick, then the soft
        # start to the initial pose; `running` once it is there
        self._goal_q16 = None
        self._running = np.zeros(n, dtype=bool)
        self._run = self._running
        self._motor_goal = self.ctrl.copy()
        self.step_kw = {"nstep": lazy["nstep"], "stage": mujoco.mjtStage.mjSTAGE_VEL}

    def seen_fallen(self):
        """(seen, diverged): the fall rule (with the tilt), or a non-finite state."""
        bad = ~np.isfinite(self.qpos).all(axis=1) | ~np.isfinite(self.qvel).all(axis=1)
        return self._fall.fell(self.sd, self.qpos) | bad, bad

    def sense(self, k, active, trace):
        """(terminals Q16 as the controller gets them: noisy, quantised, delayed; the
        simulations the controller ticks: past their soft start)."""
        terms = self._terms
        sdn = self.sd.copy()
        sdn[:, self._qd_cols] += self._vn[:, k]
        regs = terms.registers(sdn, angle_noise_ticks=self._an[:, k])
        tq = terms.q16(self._delay.push(regs))
        if trace is not None:
            trace.setdefault("fresh_q16", []).append(terms.q16(regs))
            trace.setdefault("terminals_q16", []).append(tq.copy())
        if self._goal_q16 is None:
            self._goal_q16 = tq[:, :self._nj].astype(np.int64)        # armed where it stands
        self._run = active & self._running
        return tq, self._run

    def actuate(self, targets, active, trace) -> None:
        # nv_app_loop.c control_tick: soft start toward the initial pose; then clamp the
        # target and step_toward it by at most max_step_rad
        run, running, goal_q16 = self._run, self._running, self._goal_q16
        init_q16, soft = self._init_q16, self._soft
        if run.any():
            t = np.clip(targets.astype(np.int64), self._lo, self._hi)
            g = np.clip(t, goal_q16 - self._step, goal_q16 + self._step)
            goal_q16 = np.where(run[:, None], g, goal_q16)
        starting = active & ~running
        if starting.any():
            g = np.clip(init_q16, goal_q16 - soft, goal_q16 + soft)
            goal_q16 = np.where(starting[:, None], g, goal_q16)
            running |= starting & (goal_q16 == init_q16).all(axis=1)
        self._goal_q16 = goal_q16
        terms = self._terms
        goal = terms.goal_ctrl(terms.goal_ticks(goal_q16))
        # backlash: a play operator between the written goal and the motor's
        self._motor_goal = np.clip(self._motor_goal, goal - self._half_play,
                                   goal + self._half_play)
        self.ctrl[active] = self._motor_goal[active]
        if trace is not None:
            trace.setdefault("running", []).append(run.copy())
            trace.setdefault("goal_q16", []).append(goal_q16.copy())
            trace.setdefault("ctrl", []).append(self.ctrl.copy())

    def energy(self, active) -> np.ndarray:
        """This tick's energy of the active simulations: sum |torque x velocity| x dt (J)."""
        p = row_sum(np.abs(self.sd[:, self._f_cols] * self.sd[:, self._qd_cols]))
        return p[active] * self._control_period_s


def terminal_set_of(n_terminals: int, body) -> tuple[bool, bool]:
    """(loads, imu): the onboard terminal set a gait image reading n_terminals was evolved on,
    for a servo body (name, "name:variant" or manifest path): 2J angles and velocities, + J
    loads, + 4 IMU terminals (host/bodies/servo_manifest.py onboard_terminal_names). ValueError
    when no set of the body has that many, or two have (4 joints: 3J = 2J + 4), naming the
    choices."""
    man = load_servo_manifest(body)
    nj = man.n_joints
    sets = [(False, False)]
    if man.onboard_load:
        sets.append((True, False))
    if man.imu is not None:
        sets.append((False, True))
        if man.onboard_load:
            sets.append((True, True))
    size = {k: 2 * nj + nj * k[0] + 4 * k[1] for k in sets}
    match = [k for k in sets if size[k] == n_terminals]

    def say(k):
        return " ".join(["angles, velocities"] + ["+ loads"] * k[0] + ["+ IMU"] * k[1]) + \
            f" ({size[k]})"
    if len(match) == 1:
        return match[0]
    known = "; ".join(say(k) for k in sets)
    if not match:
        raise ValueError(f"a gait reading {n_terminals} terminals was not evolved for "
                         f"{man.name}, whose onboard sets are: {known}")
    raise ValueError(f"{n_terminals} terminals fit two onboard sets of {man.name} ({known}): "
                     f"say which with --loads or --imu")


__all__ = ["DURATION_S", "MAX_SPEED_RAD_S", "OnboardModel", "Randomization", "SOFT_START_RAD_S",
           "TIMESTEP_S", "TrialParams", "initial_pose_q16", "step_per_tick_q16",
           "terminal_set_of"]
