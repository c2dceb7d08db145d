"""The servo-body population evaluator (sim/evaluator/servo_eval.py): randomization read back from
the Batch, latency in the loop, the firmware's goal clamps, batch == alone, a tiny evolution."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from nervo.host.cognitive import genome as gn
from nervo.host.cognitive.evolution import Batch
from nervo.sim.evaluator.servo_eval import Randomization, ServoPopulationEvaluator, is_servo_body

BODY = "quadruped_xl330"


@pytest.fixture(scope="module")
def ev():
    return ServoPopulationEvaluator(BODY, duration_s=0.5, nthread=1)


@pytest.fixture(scope="module")
def pop(ev):
    spec = gn.spec_for_body(ev.manifest, 4)
    rng = np.random.default_rng(3)
    return spec, gn.random_population(spec, 4, rng), gn.random_constants(rng)


def _images(ev, pop, k=None):
    spec, genes, consts = pop
    idx = range(len(genes)) if k is None else k
    return [ev.image_for(spec, genes[i], consts) for i in idx]


def test_default_terminals_are_the_firmwares(ev):
    man = ev.manifest
    assert len(man.terminal_names) == 2 * man.n_joints        # angles then velocities
    assert man.terminal_names[0].endswith(".angle")
    assert man.terminal_names[man.n_joints].endswith(".velocity")
    with_loads = ServoPopulationEvaluator(BODY, loads=True)
    assert len(with_loads.manifest.terminal_names) == 3 * man.n_joints
    assert is_servo_body(BODY) and not is_servo_body("luxo2")


def test_randomization_ranges_read_back_from_the_batch(ev):
    r = Randomization()
    trials = 6
    params = ev.draw_trials(1234, trials)
    trial_of = np.repeat(np.arange(trials), 2)
    b = ev._batch(len(trial_of))
    ev.apply_params(b, params, trial_of)
    m = ev.body.model
    mass = b.expanded("body_mass")[:, 1:] / m.body_mass[None, 1:]
    fr = b.expanded("geom_friction")[:, :, 0]
    kp = b.expanded("actuator_gainprm")[:, :, 0] / ev.body.actuators.kp_nm_per_rad[None]
    bias = b.expanded("actuator_biasprm")[:, :, 1]
    inertia = b.expanded("body_inertia")[:, 1:] / m.body_inertia[None, 1:]
    assert np.all((mass >= r.mass_scale[0]) & (mass <= r.mass_scale[1]))
    assert np.allclose(inertia, mass[:, :, None])           # inertia follows the mass
    assert np.all((fr >= r.friction[0]) & (fr <= r.friction[1]))
    assert np.all((kp >= r.kp_scale[0]) & (kp <= r.kp_scale[1]))
    assert np.allclose(bias, -b.expanded("actuator_gainprm")[:, :, 0])
    # the subtree mass (set_const) follows the drawn masses
    assert np.allclose(b.expanded("body_subtreemass")[:, 1], b.expanded("body_mass")[:, 1:].sum(1))
    # the two simulations of a trial share it; the trials differ
    assert np.array_equal(mass[0::2], mass[1::2]) and np.array_equal(fr[0::2], fr[1::2])
    assert len(np.unique(fr[0::2, 0])) == trials
    assert set(params.latency_ticks.tolist()) <= {1, 2}
    assert np.all(np.degrees(params.backlash_rad) <= r.backlash_deg[1])
    # seeded: the same seed, the same trials; another seed, others
    again = ev.draw_trials(1234, trials)
    assert np.array_equal(again.mass_scale, params.mass_scale)
    assert not np.array_equal(ev.draw_trials(1235, trials).friction, params.friction)


def test_latency_delays_the_terminals(ev, pop):
    img = _images(ev, pop, [0])
    params = ev.draw_trials(5, 2)
    params.latency_ticks[:] = [1, 2]
    trace = {}
    ev.run_images(img * 2, params, [0, 1], trace=trace)
    fresh = np.array(trace["fresh_q16"])      # (ticks, sims, n)
    seen = np.array(trace["terminals_q16"])
    assert len(fresh) > 10
    for s, lat in enumerate((1, 2)):
        assert np.array_equal(seen[lat:, s], fresh[:-lat, s])
        assert not np.array_equal(seen[lat:, s], fresh[lat:, s])   # the robot moved


def test_goals_obey_the_firmware_clamps(ev, pop):
    lazy = ev._setup()
    params = ev.draw_trials(9, 1)
    trace = {}
    ev.run_images(_images(ev, pop), params, np.zeros(4, dtype=int), trace=trace)
    goal = np.array(trace["goal_q16"], dtype=np.int64)
    assert np.all(np.abs(np.diff(goal, axis=0)) <= lazy["step_q16"])
    assert np.all(goal >= lazy["lo_q16"]) and np.all(goal <= lazy["hi_q16"])
    # the play: the actuator's goal stays within half the trial's backlash of the written one
    ctrl = np.array(trace["ctrl"])
    written = lazy["terminals"].goal_ctrl(lazy["terminals"].goal_ticks(goal))
    assert np.all(np.abs(ctrl - written) <= 0.5 * params.backlash_rad[0] + 1e-12)


def test_the_start_is_the_firmwares_soft_start(pop):
    """Armed where it stands, then the goal walks to the initial pose at the soft start speed
    with the controller idle; the oscillators start fresh on the tick after (nv_app_loop.c)."""
    from nervo import _nvcore
    from nervo.sim.evaluator.servo_eval import initial_pose_q16

    slow = ServoPopulationEvaluator(BODY, duration_s=1.0, nthread=1, randomization=None,
                                    soft_start_speed_rad_s=0.5)
    lazy = slow._setup()
    lo, hi, soft, step = lazy["lo_q16"], lazy["hi_q16"], lazy["soft_step_q16"], lazy["step_q16"]
    assert soft < step
    img = _images(slow, pop, [1])
    trace = {}
    slow.run_images(img, slow.draw_trials(0, 1), [0], trace=trace)
    goal = np.array(trace["goal_q16"], dtype=np.int64)[:, 0]
    running = np.array(trace["running"])[:, 0]
    seen = np.array(trace["terminals_q16"], dtype=np.int64)[:, 0]
    nj = slow.manifest.n_joints
    init = np.clip(initial_pose_q16(_nvcore.CtrlBatch(img, expect_body=slow.manifest), img)[0],
                   lo, hi)
    start = seen[0, :nj]
    first = int(np.argmax(running))
    assert not running[0] and running[first] and running[first:].all()
    # tick 0 takes the first soft step; the tick that reaches the pose is the last idle one
    assert first == int(np.ceil(np.abs(init - start).max() / soft))
    assert np.array_equal(goal[0], np.clip(init, start - soft, start + soft))
    assert np.all(np.abs(np.diff(goal[:first], axis=0)) <= soft)
    assert np.array_equal(goal[first - 1], init)
    # the oscillators start from reset at the first running tick, on that tick's terminals
    fresh = _nvcore.CtrlBatch(img, expect_body=slow.manifest)
    target = np.clip(fresh.tick(seen[first][None].astype(np.int32)).astype(np.int64)[0], lo, hi)
    assert np.array_equal(goal[first], np.clip(target, init - step, init + step))
    # a faster soft start reaches the pose sooner
    fast = ServoPopulationEvaluator(BODY, duration_s=1.0, nthread=1, randomization=None,
                                    soft_start_speed_rad_s=2.0)
    t2 = {}
    fast.run_images(img, fast.draw_trials(0, 1), [0], trace=t2)
    assert int(np.argmax(np.array(t2["running"])[:, 0])) < first
    with pytest.raises(ValueError, match="soft_start_speed_rad_s"):
        ServoPopulationEvaluator(BODY, soft_start_speed_rad_s=5.0, max_speed_rad_s=4.0)


def test_a_batch_equals_each_alone(ev, pop):
    images = _images(ev, pop)
    f_all, d_all, fell_all = ev.evaluate_images(images, 77, 2)
    for k, img in enumerate(images):
        f, d, fell = ev.evaluate_images([img], 77, 2)
        assert np.array_equal(f[:, 0], f_all[:, k])
        assert np.array_equal(fell[:, 0], fell_all[:, k])
    clone = pickle.loads(pickle.dumps(ev))
    assert np.array_equal(clone.evaluate_images(images[:1], 77, 2)[0][:, 0], f_all[:, 0])


def test_aggregate_energy_and_options(pop):
    spec, genes, consts = pop
    b = Batch(genes, np.arange(len(genes)), spec, consts, trials=3, trial_seed=11)
    mean = ServoPopulationEvaluator(BODY, duration_s=0.3, nthread=1)
    worst = ServoPopulationEvaluator(BODY, duration_s=0.3, nthread=1, aggregate="worst")
    energy = ServoPopulationEvaluator(BODY, duration_s=0.3, nthread=1, energy_weight=1.0)
    fm, fw, fe = mean.evaluate(b), worst.evaluate(b), energy.evaluate(b)
    per = mean.evaluate_images(mean.images_for(b), 11, 3)[0]
    assert np.allclose(fm, per.mean(axis=0)) and np.array_equal(fw, per.min(axis=0))
    assert np.all(fe < fm)                     # a moving robot spends energy
    with pytest.raises(ValueError, match="aggregate"):
        ServoPopulationEvaluator(BODY, aggregate="median")
    with pytest.raises(ValueError, match="latency"):
        Randomization(latency_ticks=(1, 5))


def test_a_short_evolution_improves(tmp_path):
    from nervo.host.cognitive import evolution
    from nervo.host.cognitive.presets import get_preset

    ev = ServoPopulationEvaluator(BODY, duration_s=1.0, nthread=2)
    preset = get_preset("default").with_(population=16, height=4, trials=1)
    spec = gn.spec_for_body(ev.manifest, preset.height)
    res = evolution.run_evolution(ev, spec, preset, generations=5, seed=2, out_dir=tmp_path)
    h = res.history
    assert h[-1]["best_ever"] > h[0]["best"]
    assert h[-1]["mean"] > h[0]["mean"]


def test_manifest_randomization_section(tmp_path):
    import json
    import shutil
    from pathlib import Path

    import nervo

    src = Path(nervo.__file__).resolve().parent.parent / "bodies" / BODY
    if not src.is_dir():
        src = Path(__file__).resolve().parents[2] / "bodies" / BODY
    dst = tmp_path / BODY
    shutil.copytree(src, dst)
    raw = json.loads((dst / "manifest.json").read_text())
    raw["randomization"] = {"friction": [0.3, 0.4], "latency_ticks": [2, 2]}
    (dst / "manifest.json").write_text(json.dumps(raw))
    r = Randomization.from_manifest(dst / "manifest.json")
    assert r.friction == (0.3, 0.4) and r.latency_ticks == (2, 2)
    assert r.kp_scale == Randomization().kp_scale
    raw["randomization"] = {"frction": [0.3, 0.4]}
    (dst / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(ValueError, match="frction"):
        Randomization.from_manifest(dst / "manifest.json")


def test_cli_evolve_then_held_out_check(tmp_path, capsys):
    import json

    from nervo import cli
    from nervo.host.gait.gait_image import GaitImage

    run = tmp_path / "run"
    assert cli.main(["evolve-servo", BODY, "--out", str(run), "--population", "6",
                     "--generations", "1", "--duration", "0.3", "--trials", "1",
                     "--no-progress"]) == 0
    img = GaitImage.load(run / "best.gait")
    assert img.step_us == 10_000 and img.n_terminals == 16
    capsys.readouterr()
    assert cli.main(["evaluate-servo", str(run / "best.gait"), "--body", BODY, "--trials", "3",
                     "--duration", "0.3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["distance_m"]) == 3
    assert out["worst_m"] == pytest.approx(min(out["distance_m"]), abs=1e-4)
    assert cli.main(["evaluate-servo", str(run / "best.gait"), "--body", BODY, "--loads",
                     "--trials", "1", "--duration", "0.1"]) == 1
    assert "reads 16 terminals" in capsys.readouterr().err


def test_compile_of_a_servo_run_is_its_best_gait(tmp_path, capsys):
    """`nervo compile RUN_DIR --out G` on an evolve-servo run (while it runs, or after) builds
    the image as the run's evaluator does: its terminal set, control period and time scale
    (run.json), so G is byte for byte the best.gait the run writes."""
    import json

    from nervo import cli

    run = tmp_path / "run"
    assert cli.main(["evolve-servo", BODY, "--loads", "--out", str(run), "--population", "6",
                     "--generations", "1", "--duration", "0.2", "--trials", "1",
                     "--no-progress"]) == 0
    assert (run / "run.json").is_file()
    capsys.readouterr()
    assert cli.main(["compile", str(run), "--out", str(tmp_path / "c.gait")]) == 0
    assert (tmp_path / "c.gait").read_bytes() == (run / "best.gait").read_bytes()
    # evaluate-servo finds the terminal set by itself: from the image's terminal count, and
    # for the run directory (before best.gait exists) from run.json
    assert cli.main(["evaluate-servo", str(run / "best.gait"), "--body", BODY, "--trials", "1",
                     "--duration", "0.2", "--json"]) == 0
    (run / "best.gait").unlink()
    assert cli.main(["evaluate-servo", str(run), "--body", BODY, "--trials", "1",
                     "--duration", "0.2", "--json"]) == 0
    a, b = (json.loads(line) for line in capsys.readouterr().out.strip().splitlines()[-2:])
    assert a["distance_m"] == b["distance_m"]


def test_nervo_evolve_args_route_here(tmp_path, capsys):
    """The hook sim/evaluator/evolve_cli.py can call for a servo body: its own parsed options."""
    from nervo import cli
    from nervo.host.gait.gait_image import GaitImage
    from nervo.sim.evaluator.servo_eval_cli import evolve_from_evolve_args

    run = tmp_path / "run"
    args = cli.build_parser().parse_args(
        ["evolve", BODY, "--out", str(run), "--steps", "300", "--population", "6",
         "--generations", "1", "--no-progress", "--fall-penalty", "1"])
    assert evolve_from_evolve_args(args) == 0
    assert GaitImage.load(run / "best.gait").step_us == 10_000
    assert '"generations": 1' in capsys.readouterr().out


def test_a_refused_image_gets_nan_not_a_crash(ev, pop):
    good = _images(ev, pop, [0])[0]
    bad = bytearray(good)
    bad[len(bad) // 2] ^= 0xFF                     # the image's CRC no longer matches
    f, d, fell = ev.evaluate_images([good, bytes(bad)], 3, 1)
    assert np.isnan(f[0, 1]) and fell[0, 1]
    assert f[0, 0] == ev.evaluate_images([good], 3, 1)[0][0, 0]


def test_time_scale_scales_the_image_time_constants(pop):
    spec, genes, consts = pop
    one = ServoPopulationEvaluator(BODY, time_scale=1.0)
    tenth = ServoPopulationEvaluator(BODY, time_scale=0.1)
    a, b = one.gait_image(spec, genes[0], consts), tenth.gait_image(spec, genes[0], consts)
    assert a.step_us == b.step_us == 10_000
    h = 0.01
    T, tau = np.asarray(b.T_s), np.asarray(b.tau_s)
    assert np.all(T >= 4 * h - 1e-4) and np.all(tau >= 2 * h - 1e-4) and np.all(tau <= 0.5 * T + 1e-4)
    free = np.asarray(a.T_s) * 0.1 >= 4 * h
    assert np.allclose(T[free], np.asarray(a.T_s)[free] * 0.1, atol=1e-4)


def test_the_cli_defaults_are_the_evaluators_and_the_servo_maps():
    """servo_options keeps the timestep as a literal (its parser must not import the evaluator):
    they must be the evaluator's defaults, which are the servo map's (what the firmware will be
    sent)."""
    from nervo.host.servo import servo_map
    from nervo.sim.evaluator import servo_eval, servo_options

    assert servo_options.SERVO_MAX_SPEED_RAD_S == servo_eval.MAX_SPEED_RAD_S == \
        servo_map.DEFAULT_MAX_SPEED_RAD_S
    assert servo_options.SERVO_SOFT_START_RAD_S == servo_eval.SOFT_START_RAD_S == \
        servo_map.DEFAULT_SOFT_START_RAD_S
    assert servo_options.SERVO_TIMESTEP_MS * 1e-3 == servo_eval.TIMESTEP_S


def test_the_time_scale_defaults_to_the_command_lines():
    """One default time scale per sensor model, the library's and the command line's alike."""
    from nervo.sim.evaluator import servo_options
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator
    from nervo.sim.evaluator.onboard_model import OnboardModel

    assert servo_options.SERVO_TIME_SCALE == OnboardModel.DEFAULT_TIME_SCALE == 0.1
    assert PopulationEvaluator("quadruped_xl330").time_scale == servo_options.SERVO_TIME_SCALE
    assert PopulationEvaluator("luxo2").time_scale == 1.0
    assert PopulationEvaluator("quadruped_xl330", time_scale=0.5).time_scale == 0.5


def test_the_terminal_set_of_an_image_is_read_from_its_terminal_count(tmp_path, capsys):
    from nervo.cli import main
    from nervo.sim.evaluator.servo_eval import terminal_set_of

    assert terminal_set_of(16, BODY) == (False, False)
    assert terminal_set_of(24, BODY) == (True, False)
    # the biped (6 joints) has loads and an IMU: four sets
    assert [terminal_set_of(n, "biped_xl330") for n in (12, 18, 16, 22)] == \
        [(False, False), (True, False), (False, True), (True, True)]
    with pytest.raises(ValueError, match=r"angles, velocities \(16\); .*loads \(24\)"):
        terminal_set_of(17, BODY)
    # nervo replay of a gait evolved with --loads needs no --loads: the image says it
    ev = ServoPopulationEvaluator(BODY, loads=True, duration_s=0.5, nthread=1, randomization=None)
    spec = gn.spec_for_body(ev.manifest, 4)
    rng = np.random.default_rng(5)
    img = ev.image_for(spec, gn.random_population(spec, 1, rng)[0], gn.random_constants(rng))
    path = tmp_path / "loads.gait"
    path.write_bytes(img)
    capsys.readouterr()
    assert main(["replay", str(path), "--seconds", "0.5", "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["distance_m"] == ev.run_images([img], ev.draw_trials(0, 1), [0]).distance_m[0]
