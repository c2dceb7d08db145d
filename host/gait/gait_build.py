"""Decoded chromosome -> gait image (nervo.host.gait.gait_image.GaitImage): CPG parameters from the
genome codec, joint map and servo IDs from the body's manifest, programs from the GP compiler.

    image, sizes = build_gait_image(spec, genes, consts, manifest, step_us=1000)
    image, sizes = gait_from_run("runs/humanoid", manifest)    # the run's best individual
    image = run_gait("runs/quad")          # a run's best gait, built with its run.json settings
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from nervo.host import fixed
from nervo.host.cognitive import genome as gn
from nervo.host.cognitive.gp_compiler import ProgramSize, compile_program
from nervo.host.bodies.manifest import load_manifest
from nervo.host.bodies.servo_manifest import evolved_manifest, load_servo_manifest
from nervo.host.cognitive.evolution import load_checkpoint
from nervo.host.errors import InputError
from nervo.host.gait.gait_image import GaitImage
from nervo.host.gait.run_settings import RUN_FILE, read_run_settings


def _gait_image_cls():
    return GaitImage


def compile_programs(spec: gn.GenomeSpec, genes, consts) -> tuple[list[bytes], list[ProgramSize]]:
    """Every neuron's program compiled with the run's constants folded in."""
    d = gn.decode(spec, genes)
    consts_q16 = [int(v) for v in fixed.to_q16(np.asarray(consts, dtype=np.float64))]
    codes, sizes = [], []
    for prog in d.programs:
        cp = compile_program(prog, spec.functions, spec.n_terminals, consts_q16)
        codes.append(cp.code)
        sizes.append(cp.size)
    return codes, sizes


def build_gait_image(spec: gn.GenomeSpec, genes, consts, manifest, *, step_us: int = 1000):
    """A GaitImage for `manifest`'s body from one chromosome of `spec` and the run's constants.

    Raises ValueError if the genome does not fit the body (neuron or terminal count).
    """
    if spec.n_neurons != manifest.n_neurons:
        raise ValueError(f"genome has {spec.n_neurons} neurons, body {manifest.name!r} needs "
                         f"{manifest.n_neurons}")
    if spec.n_terminals != manifest.n_terminals_gp:
        raise ValueError(f"genome has {spec.n_terminals} GP terminals, body {manifest.name!r} "
                         f"has {manifest.n_terminals_gp} (sensor terminals + 4 constants)")
    d = gn.decode(spec, genes)
    codes, sizes = compile_programs(spec, genes, consts)
    GaitImage = _gait_image_cls()
    image = GaitImage(
        body_name=manifest.name,
        servo_ids=list(manifest.servo_ids),
        n_terminals=spec.n_sensor_terminals,
        step_us=int(step_us),
        tau_s=[float(v) for v in d.tau_s],
        T_s=[float(v) for v in d.T_s],
        w=[[float(v) for v in row] for row in d.w],
        b=float(d.b),
        u0=float(d.u0),
        joint_lo_rad=list(manifest.joint_lo_rad),
        joint_hi_rad=list(manifest.joint_hi_rad),
        joint_gain=list(manifest.joint_gain),
        consts=[float(v) for v in consts],
        programs=codes,
    )
    return image, sizes


def gait_from_run(run_dir, manifest, *, step_us: int = 1000):
    """The gait image of the best individual in an evolution run's checkpoint."""
    meta, arrays = load_checkpoint(run_dir)
    spec = gn.GenomeSpec.from_dict(meta["spec"])
    return build_gait_image(spec, arrays["best_genes"], arrays["consts"], manifest,
                            step_us=step_us)


def scale_time_constants(image, time_scale: float):
    """A gait's CPG time constants x time_scale (sim/evaluator/batch_eval.py, --time-scale),
    in place, T kept >= 4 h and tau in [max(0.1 T, 2 h), 0.5 T] with h the image's step (h/tau <=
    0.5: the RK4 step stays accurate). Returns the image."""
    if time_scale == 1.0:
        return image
    T = scaled_T(image.T_s, time_scale, image.step_us)
    tau = scaled_tau(image.tau_s, T, time_scale, image.step_us)
    image.T_s = [float(v) for v in T]
    image.tau_s = [float(v) for v in tau]
    return image


def scaled_T(T_s, time_scale: float, step_us: int) -> np.ndarray:
    """T x time_scale, kept >= 4 h (scale_time_constants; arrays of any shape). Unchanged at
    time_scale 1."""
    T_s = np.asarray(T_s, dtype=np.float64)
    if time_scale == 1.0:
        return T_s
    return np.maximum(T_s * time_scale, 4.0 * int(step_us) * 1e-6)


def scaled_tau(tau_s, T_scaled_s, time_scale: float, step_us: int) -> np.ndarray:
    """tau x time_scale in [max(0.1 T, 2 h), 0.5 T], T the scaled T (scale_time_constants;
    T_scaled_s broadcasts against tau_s). Unchanged at time_scale 1."""
    tau_s = np.asarray(tau_s, dtype=np.float64)
    if time_scale == 1.0:
        return tau_s
    T = np.asarray(T_scaled_s, dtype=np.float64)
    return np.clip(tau_s * time_scale, np.maximum(0.1 * T, 2.0 * int(step_us) * 1e-6), 0.5 * T)


def run_gait(run_dir):
    """The gait image a run (nervo evolve, any body) would write as best.gait now: its best
    individual (the best upright one when the best ever fell), built as the run's evaluator
    builds it -- its body and terminal set, control period and time scale, from its run.json
    (host/gait/run_settings.py; an earlier release's evolve-servo record too). ValueError names
    what is missing."""
    p = Path(run_dir)
    rs = read_run_settings(p)
    if rs is None:
        raise ValueError(f"{p}: no {RUN_FILE}: not a run directory of this release's nervo "
                         f"evolve (or an older thesis-body run: give --body BODY)")
    meta, arrays = load_checkpoint(p)
    spec = gn.GenomeSpec.from_dict(meta["spec"])
    genes = arrays["best_genes"]
    up = p / "best_upright.npz"
    if up.is_file():
        with np.load(up) as z:
            if float(z["fitness"]) < float(meta["best_fitness"]):
                genes = z["genes"].copy()     # the best ever fell: as nervo evolve picks
    image = build_gait_image(spec, genes, arrays["consts"], run_manifest(rs),
                             step_us=int(rs.control_period_us))[0]
    return scale_time_constants(image, float(rs.time_scale))


def run_manifest(rs):
    """The manifest a run's gaits are built for: a servo body's with the run's terminal set."""
    if rs.servo:
        return evolved_manifest(load_servo_manifest(rs.body), loads=rs.loads, imu=rs.imu)
    return load_manifest(rs.body)


def load_gait(path):
    """Read a gait image file; InputError (message and fix) when it is missing or invalid."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such gait image file (build one with nervo evolve or "
                         f"nervo compile RUN_DIR --body BODY --out FILE)")
    try:
        return _gait_image_cls().load(p)
    except ImportError as exc:
        raise InputError(f"gait images are not readable in this build: {exc}") from None
    except (ValueError, OSError) as exc:
        raise InputError(f"{p}: not a valid gait image: {exc}") from None


def consts_float(image) -> list[float]:
    """The image's 4 constants as floats (whatever form the image keeps them in)."""
    vals = list(image.consts)
    if vals and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in vals) \
            and any(abs(int(v)) > 64 for v in vals):
        return [fixed.from_q16(int(v)) for v in vals]  # stored as Q16
    return [float(v) for v in vals]


def terminal_names_for(image) -> list[str]:
    """Names of the GP terminal set for an image's body: the manifest's sensor terminal names
    (t0, t1, ... when the body has no manifest here), then c0..c3 for the constants."""
    names = [f"t{k}" for k in range(image.n_terminals)]
    try:
        m = load_manifest(image.body_name)
        if len(m.terminal_names) == image.n_terminals:
            names = list(m.terminal_names)
    except Exception:  # a body unknown here: the generic names still read
        pass
    return names + [f"c{k}" for k in range(gn.N_CONSTS)]
