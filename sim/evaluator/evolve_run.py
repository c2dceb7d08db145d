"""A run directory of `nervo evolve` (every body): the gaits watched while it runs, best.gait and
best.json, fitness.png, the progress line, and best.gait chosen by held-out trials
(docs/evolve.md, docs/servo_evolution.md, README.md).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from nervo.host import fixed
from nervo.host.gait import gait_build
from nervo.host.cognitive import genome, gp_tree
from nervo.host.cognitive import operators as ops
from nervo.host.atomic import atomic_path, write_atomic
from nervo.host.cli_args import int_range
from nervo.host.cognitive.evolution import RunDirError
from nervo.host.versions import versions
from nervo.sim.evaluator.held_out import summary

QUICK = {"population": 40, "generations": 6, "steps": 4000, "height": 5}


class GaitWatch:
    """An in-process executor that also records each generation's best upright individual.

    It evaluates with PopulationEvaluator.evaluate_info (same fitness as evaluate) and keeps
    the fall flags the engine never sees.
    """

    def __init__(self, size_m: float, t0: float, out: Path):
        self.size_m = size_m
        self.t0 = t0
        self.out = out
        self.records: list[dict] = []
        self.best_upright: tuple[float, np.ndarray] | None = None
        self.first: dict | None = None
        # kept across --resume: the engine's checkpoint does not know about falls
        up = out / "best_upright.npz"
        fg = out / "first_gait.json"
        try:
            if up.exists():
                with np.load(up) as z:
                    self.best_upright = (float(z["fitness"]), z["genes"].copy())
            if fg.exists():
                self.first = json.loads(fg.read_text())
                if not isinstance(self.first, dict):
                    raise ValueError("not a JSON object")
        except Exception as exc:  # a damaged file of the run: input, not a bug
            bad = fg if up.exists() and self.best_upright is not None else up
            raise RunDirError(f"{bad} is damaged ({exc}); delete it to resume without it (the "
                              f"run then forgets which individual was the best upright one)"
                              ) from None
        self.evals = 0
        self.eval_wall_s = 0.0

    def start(self, evaluator) -> None:
        self._ev = evaluator

    def close(self) -> None:
        pass

    def evaluate(self, batch):
        t = time.perf_counter()
        fitness, fell, dist = self._ev.evaluate_info(batch)
        self.eval_wall_s += time.perf_counter() - t
        self.evals += len(batch) * int(self._ev.trials or batch.trials or 1)
        upright = ~fell
        rec = {"generation": int(batch.generation), "upright": int(upright.sum())}
        if upright.any():
            k = int(np.flatnonzero(upright)[np.argmax(fitness[upright])])
            rec["best_upright_m"] = float(fitness[k])
            rec["best_upright_distance_m"] = float(dist[k])
            if self.best_upright is None or fitness[k] > self.best_upright[0]:
                self.best_upright = (float(fitness[k]), batch.genes[k].copy())
                with atomic_path(self.out / "best_upright.npz") as tmp:
                    np.savez(tmp, fitness=np.array(fitness[k]), genes=batch.genes[k],
                             generation=np.array(batch.generation))
            gait = bool(dist[k] >= self.size_m)
            gaits = upright & (dist >= self.size_m)
            rec["gaits"] = int(gaits.sum())
            if gaits.any() and self.first is None:
                self.first = {"generation": int(batch.generation),
                              "wall_s": round(time.perf_counter() - self.t0, 3),
                              "eval_wall_s": round(self.eval_wall_s, 3),
                              "distance_m": float(dist[gaits].max()),
                              "body_length_m": self.size_m}
                write_atomic(self.out / "first_gait.json", json.dumps(self.first, indent=1))
            rec["gait"] = gait or bool(gaits.any())
        self.records.append(rec)
        return fitness


def _formulas(spec, genes, consts, manifest) -> list[str]:
    names = list(manifest.terminal_names) + [f"c{k}" for k in range(4)]
    known = {spec.n_sensor_terminals + k: int(fixed.to_q16(float(c)))
             for k, c in enumerate(consts)}
    d_programs = [np.asarray(genes[spec.program_slice(i)], dtype=np.int64)
                  for i in range(spec.n_neurons)]
    out = []
    for prog in d_programs:
        expr = gp_tree.simplify(gp_tree.decode_tree(prog, spec.functions, spec.n_terminals),
                                known)
        out.append(gp_tree.format_expr(expr, names))
    return out


def write_best(out: Path, spec, genes, consts, manifest, info: dict, *, image=None) -> None:
    """best.gait and best.json of one chromosome (image: the gait image to save, by default
    the chromosome's with a 1 ms step)."""
    built, sizes = gait_build.build_gait_image(spec, genes, consts, manifest)
    (built if image is None else image).save(out / "best.gait")
    d = genome.decode(spec, genes)
    doc = dict(info)
    doc["versions"] = info.get("versions") or versions()   # the run's (nervo.host.versions)
    doc.update({
        "body": manifest.name,
        "neurons": [f"joint {j} {manifest.joint_names[j]} {'extensor' if i % 2 == 0 else 'flexor'}"
                    for i in range(spec.n_neurons) for j in [i // 2]],
        "cpg": {"tau_s": [float(v) for v in d.tau_s], "T_s": [float(v) for v in d.T_s],
                "w": [[float(v) for v in row] for row in d.w], "u0": d.u0, "b": d.b},
        "constants": {f"c{k}": float(v) for k, v in enumerate(consts)},
        "feed": _formulas(spec, genes, consts, manifest),
        "program_ops": [int(s.ops) for s in sizes],
        "program_bytes": [int(s.bytes) for s in sizes],
    })
    write_atomic(out / "best.json", json.dumps(doc, indent=1) + "\n")


def write_best_of(out: Path, ev, spec, genes, consts, info: dict) -> None:
    """best.gait as the evaluator builds it (its CPG step = the control period, its time
    scale) and best.json; for a servo body best.json also says the period, the time scale, the
    image's time constants and the terminals."""
    image = ev.gait_image(spec, genes, consts)
    write_best(out, spec, genes, consts, ev.manifest, info, image=image)
    if ev.sensor_model != "onboard":
        return
    doc = json.loads((out / "best.json").read_text())
    doc["control_period_us"] = ev.control_period_us   # (step_us in records of earlier releases)
    doc["time_scale"] = ev.time_scale
    doc["cpg"]["tau_s"] = [float(v) for v in image.tau_s]       # what the image runs
    doc["cpg"]["T_s"] = [float(v) for v in image.T_s]
    doc["terminals"] = list(ev.manifest.terminal_names)
    write_atomic(out / "best.json", json.dumps(doc, indent=1) + "\n")


def note_older_name(args, name: str) -> None:
    """One line on stderr when a command ran under its older name (evolve-servo,
    evaluate-servo: kept as aliases for this release), once it has done its work (a failing
    command's error stays the one line on stderr)."""
    older = getattr(args, "older_name", None)
    if older:
        print(f"note: `nervo {older}` is the older name of `nervo {name}`, which takes every "
              f"body; it goes away in a later release", file=sys.stderr)


def held_out_brief(held_out: dict | None) -> dict | None:
    """The summary line's share of the held-out figures (not every candidate's)."""
    if held_out is None:
        return None
    return {k: held_out[k] for k in ("trials", "falls", "worst_m", "median_m")
            if k in held_out}

FITNESS_PNG_EVERY = 5     # generations between two rewrites of fitness.png while a run goes on


def plot_fitness(history: list[dict], path: Path, title: str) -> None:
    """Best, mean, worst (logs that have it) and best-ever fitness per generation, written
    atomically (nervo.host.atomic): a viewer never sees half a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    g = [h["generation"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    ax.plot(g, [h["best"] for h in history], label="best")
    ax.plot(g, [h["mean"] for h in history], label="mean")
    if history and all("worst" in h for h in history):
        ax.plot(g, [h["worst"] for h in history], alpha=0.6, label="worst")
    ax.plot(g, [h["best_ever"] for h in history], ":", label="best ever")
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (m forward)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)

SELECT_SEED = 20_261_213       # held-out trials that choose best.gait (not evaluate's seed)


def add_selection_arguments(p) -> None:
    g = p.add_argument_group("choosing best.gait by held-out perturbed trials")
    g.add_argument("--select-trials", type=int_range(0, 1000), default=None, metavar="K",
                   help="perturbed trials each candidate runs before one is shipped as "
                        "best.gait (default 10, --quick 4; 0: ship the best by training "
                        "fitness)")
    g.add_argument("--select-top", type=int_range(1, 1000), default=None, metavar="N",
                   help="candidates: the best ever, the best upright and the final "
                        "generation's N best (default 8, --quick 4)")


def select_by_held_out(ev, spec, consts, candidates: list[tuple[str, np.ndarray]],
                       trials: int, seed: int = SELECT_SEED):
    """The candidate to ship: each of them (label, genes) runs the same `trials` perturbed
    trials, drawn from a seed that neither training nor `nervo evaluate` uses; the one with the
    fewest falls wins, then the best worst trial, then the best median. Returns (label, genes,
    the winner's figures, every candidate's figures)."""
    images = [ev.image_for(spec, g, consts) for _, g in candidates]
    _, dist, fell = ev.evaluate_images(images, seed, trials)
    table = []
    for k, (label, _) in enumerate(candidates):
        ok = np.isfinite(dist[:, k]).all()
        fig = summary(dist[:, k], fell[:, k], ev.body.size_m) if ok else None
        table.append({"candidate": label, **(fig or {"trials": trials, "falls": trials})})
    def key(k):
        f = table[k]
        return (-f["falls"], f.get("worst_m", -np.inf), f.get("median_m", -np.inf))
    win = max(range(len(candidates)), key=key)
    return candidates[win][0], candidates[win][1], table[win], table


def candidates_of(result, watch, top: int) -> list[tuple[str, np.ndarray]]:
    """(label, genes): the best ever, the best upright so far, and the last generation's `top`
    best by fitness, each once."""
    out = [("best ever", result.best_genes)]
    if watch is not None and watch.best_upright is not None:
        out.append(("best upright", watch.best_upright[1]))
    order = np.argsort(-ops.clean_fitness(result.fitness), kind="stable")[:top]
    out += [(f"last generation #{r + 1}", result.population[i]) for r, i in enumerate(order)]
    seen, unique = set(), []
    for label, g in out:
        key = np.asarray(g).tobytes()
        if key not in seen:
            seen.add(key)
            unique.append((label, np.asarray(g)))
    return unique


def choose_best(args, ev, spec, result, watch):
    """(genes, which, held_out figures or None): best.gait's chromosome. With --select-trials
    0, the best by training fitness (the best upright one when the best ever fell)."""
    quick = bool(getattr(args, "quick", False))
    trials = args.select_trials if args.select_trials is not None else (4 if quick else 10)
    top = args.select_top if args.select_top is not None else (4 if quick else 8)
    if trials > 0:
        label, genes, fig, table = select_by_held_out(ev, spec, result.consts,
                                                      candidates_of(result, watch, top),
                                                      trials)
        return genes, f"{label}, chosen by {trials} held-out perturbed trials", \
            {"seed": SELECT_SEED, **fig, "candidates": table}
    genes, which = result.best_genes, "best ever"
    if watch is not None and watch.best_upright is not None and \
            watch.best_upright[0] < result.best_fitness:
        # the best ever fell (else it would be the best upright): ship the best upright one
        genes, which = watch.best_upright[1], "best upright (the best ever fell)"
    return genes, which, None


def start_from_gait(path, ev, spec) -> tuple[tuple[np.ndarray, np.ndarray], dict]:
    """`nervo evolve --from GAIT`: ((chromosomes (1, genes), the run's constants), the record
    for run.json) of a gait image, found again from its bytes
    (host/cognitive/genome_from_image.py) for this run's body, terminal set, control period
    and time scale. InputError says what does not fit and what to change."""
    import hashlib

    from nervo.host.cognitive.genome_from_image import NotAGenome, genome_of_image
    from nervo.host.errors import InputError

    image = gait_build.load_gait(path)
    man = ev.manifest
    if image.body_name != man.name:
        raise InputError(f"--from {path}: the gait is for body {image.body_name!r}, this run's "
                         f"is {man.name!r}")
    if int(image.step_us) != int(ev.control_period_us):
        raise InputError(f"--from {path}: the gait steps every {image.step_us} us, this run "
                         f"every {ev.control_period_us} us")
    if image.n_terminals != spec.n_sensor_terminals:
        hint = " (give the gait's terminal set: --imu, --loads)" if ev.model.name == "onboard" \
            else ""
        raise InputError(f"--from {path}: the gait reads {image.n_terminals} terminals, this "
                         f"run's genome {spec.n_sensor_terminals}{hint}")
    try:
        genes, consts, exact = genome_of_image(spec, image, man, time_scale=ev.time_scale,
                                               step_us=int(ev.control_period_us))
    except NotAGenome as exc:
        raise InputError(f"--from {path}: no chromosome of this run's genome (tree height "
                         f"{spec.height}, time scale {ev.time_scale:g}) builds the gait: "
                         f"{exc}") from None
    data = Path(path).read_bytes()
    record = {"gait": str(path), "sha256": hashlib.sha256(data).hexdigest(),
              "byte_for_byte": bool(exact)}
    return (genes[None, :], consts), record

