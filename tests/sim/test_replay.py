"""`nervo replay`: JSON fields, a GIF with frames, errors; thesis bodies and servo bodies."""
import json
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

from nervo.host.cognitive import evolution, genome
from nervo.host.gait import gait_build
from nervo.cli import main
from nervo.host.bodies.manifest import load_manifest
from nervo.sim.evaluator.batch_eval import PopulationEvaluator
from nervo.sim.evaluator.servo_eval import ServoPopulationEvaluator


@pytest.fixture(scope="module")
def gait(tmp_path_factory):
    man = load_manifest("luxo")
    spec = genome.spec_for_body(man, 4)
    rng = np.random.Generator(np.random.PCG64(7))
    consts = genome.random_constants(rng)
    genes = genome.random_population(spec, 1, rng)[0]
    img, _ = gait_build.build_gait_image(spec, genes, consts, man)
    path = tmp_path_factory.mktemp("g") / "g.gait"
    img.save(path)
    batch = evolution.Batch(genes[None, :], np.arange(1), spec, consts)
    return path, batch


def test_json_fields_match_the_evaluator(gait, capsys):
    path, batch = gait
    assert main(["replay", str(path), "--seconds", "0.4", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert {"distance_m", "fell", "steps", "sim_time_s"} <= set(res)
    ep = PopulationEvaluator("luxo", steps=400).evaluate_info(batch)
    assert res["distance_m"] == ep[2][0] and res["fell"] == bool(ep[1][0])
    assert res["sim_time_s"] == pytest.approx(res["steps"] * 0.001)
    assert res["steps"] == 400 or res["fell"]


def test_render_gif_has_frames(gait, tmp_path, capsys):
    path, _ = gait
    out = tmp_path / "a.gif"
    assert main(["replay", str(path), "--seconds", "0.2", "--render", str(out), "--size",
                 "64x48", "--fps", "25", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    frames = imageio.mimread(out)
    assert len(frames) == res["frames"] >= 2
    assert frames[0].shape[:2] == (48, 64)
    assert any(np.asarray(f).std() > 0 for f in frames)   # something was drawn


def test_errors(gait, tmp_path, capsys):
    path, _ = gait
    assert main(["replay", str(tmp_path / "missing.gait")]) == 1
    assert "no such gait" in capsys.readouterr().err
    assert main(["replay", str(path), "--render", str(tmp_path / "x.png")]) == 2
    assert ".gif or .mp4" in capsys.readouterr().err
    assert main(["replay", str(path), "--body", "luxo2", "--seconds", "0.01"]) == 1
    assert "cannot replay" in capsys.readouterr().err


# --- servo bodies (sim/evaluator/servo_eval.py's evaluator) --------------------------------------

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results"
QUAD_GAIT = RESULTS / "quadruped_xl330" / "best.gait"
SERVO = "quadruped_xl330"


def _servo_run(capsys, *argv):
    assert main(["replay", str(QUAD_GAIT), "--json", *argv]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def quad_10s():
    """The evaluator's own figure for the shipped gait: one nominal trial of 10 s."""
    img = gait_build.load_gait(QUAD_GAIT).to_bytes()
    ev = ServoPopulationEvaluator(SERVO, "flat", randomization=None, nthread=1, duration_s=10.0,
                                  trials=1)
    ep = ev.run_images([img], ev.draw_trials(0, 1), [0])
    return ev, ep


def test_servo_replay_is_the_servo_evaluators_run(quad_10s, capsys):
    ev, ep = quad_10s
    res = _servo_run(capsys)
    assert res["distance_m"] == float(ep.distance_m[0])          # bit for bit
    assert res["fell"] == bool(ep.fell[0])
    assert res["ticks"] == int(ep.ticks[0]) == ev.ticks == 1000
    assert res["control_period_us"] == ev.control_period_us == 10_000
    assert res["steps"] == res["ticks"] * ev.body.physics_steps_per_tick
    assert res["sim_time_s"] == pytest.approx(10.0)
    assert res["body"] == SERVO and res["terrain"] == "flat"
    assert res["body_length_m"] == pytest.approx(ev.body.size_m, abs=1e-6)
    short = _servo_run(capsys, "--seconds", "2")
    assert short["ticks"] == 200 and short["distance_m"] < res["distance_m"]


def test_servo_slope_and_options(capsys):
    ramp = _servo_run(capsys, "--seconds", "4", "--terrain", "ramp")
    assert _servo_run(capsys, "--seconds", "4", "--terrain", "ramp", "--slope-deg", "5") == ramp
    steep = _servo_run(capsys, "--seconds", "4", "--terrain", "ramp", "--slope-deg", "15")
    assert steep["distance_m"] < ramp["distance_m"]
    fine = _servo_run(capsys, "--seconds", "0.5", "--timestep-ms", "1")
    assert fine["ticks"] == 50 and fine["steps"] == 500          # 10 physics steps a tick
    # the shipped gait reads angles and velocities: with --loads the firmware refuses it
    assert main(["replay", str(QUAD_GAIT), "--loads", "--seconds", "0.1"]) == 1
    assert "add or drop --loads" in capsys.readouterr().err


def test_servo_render_gif(tmp_path, capsys):
    out = tmp_path / "quad.gif"
    res = _servo_run(capsys, "--seconds", "1", "--render", str(out), "--size", "96x72",
                     "--fps", "25")
    frames = imageio.mimread(out)
    every = 4                                  # round(1 / (25 fps x 10 ms))
    assert len(frames) == res["frames"] == 1 + res["ticks"] // every == 26
    assert frames[0].shape[:2] == (72, 96)
    # the robot is drawn (orange) in every frame, and it moves
    orange = [((f[..., 0] > 150) & (f[..., 2] < 100)).mean() for f in map(np.asarray, frames)]
    assert min(orange) > 0.02
    assert not np.array_equal(frames[0], frames[-1])


def test_servo_refusals(tmp_path, capsys):
    thesis_gait = RESULTS / "luxo2" / "best.gait"
    assert main(["replay", str(thesis_gait), "--body", SERVO, "--seconds", "0.1"]) == 1
    err = capsys.readouterr().err
    assert "firmware would refuse" in err and "another body" in err and "luxo2" in err
    assert main(["replay", str(thesis_gait), "--loads", "--seconds", "0.1"]) == 2
    assert "only for servo bodies" in capsys.readouterr().err
    # a gait evolved on a variant names the variant's manifest: replayed on BASE:VARIANT
    from nervo.sim.evaluator.replay import body_of_image

    assert body_of_image("quadruped_ax12a") == "quadruped_xl330:ax12a"
    assert body_of_image("luxo2") == "luxo2" and body_of_image("nobody") == "nobody"
    # the evaluator's NaN for an image nv_gait refuses becomes its reason
    from nervo import _nvcore
    from nervo.host.gait.gait_image import GaitError
    from nervo.sim.evaluator.replay import GaitRefused, replay_servo, servo_evaluator

    bad = bytearray(QUAD_GAIT.read_bytes())
    bad[len(bad) // 2] ^= 0xFF
    with pytest.raises(GaitRefused) as info:
        replay_servo(bytes(bad), servo_evaluator(SERVO, seconds=0.1))
    assert info.value.code == GaitError.CRC
    assert info.value.text == _nvcore.gait_verify(bytes(bad))[1]


def test_servo_viewer_plays_the_recorded_run(monkeypatch, capsys):
    """--viewer on a servo body plays back the evaluator's poses, one per control tick."""
    import contextlib

    import mujoco.viewer

    n_ticks = 20
    synced = []

    class FakeViewer:
        def __init__(self, d):
            self.d = d

        def is_running(self):                     # "closed" once the run is played
            return len(synced) <= n_ticks

        def sync(self):
            synced.append(self.d.qpos.copy())

    @contextlib.contextmanager
    def fake_launch(m, d):
        yield FakeViewer(d)

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(mujoco.viewer, "launch_passive", fake_launch)
    res = _servo_run(capsys, "--seconds", "0.2", "--viewer")
    assert res["ticks"] == n_ticks
    assert len(synced) == n_ticks + 1                         # the start pose, then each tick
    assert not np.array_equal(synced[0], synced[-1])          # the robot moved


# --- what the frames show: checker floor, camera, overlay (drawing only) --------------------

def _orange_x(frame) -> float:
    """Mean column of the body's light-orange pixels (not the red start line)."""
    f = np.asarray(frame)[..., :3].astype(int)
    mask = (f[..., 0] > 150) & (f[..., 1] > 90) & (f[..., 1] < 190) & (f[..., 2] < 100)
    assert mask.mean() > 0.005, "no body drawn"
    return float(np.nonzero(mask)[1].mean())


def test_rendering_leaves_the_replay_bit_for_bit(gait, tmp_path, capsys):
    """The checker floor and the start line live in a render model only: a replay's numbers
    with --render are the same floats as without."""
    path, _ = gait
    assert main(["replay", str(path), "--seconds", "0.4", "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert main(["replay", str(path), "--seconds", "0.4", "--json", "--render",
                 str(tmp_path / "a.gif"), "--size", "64x48"]) == 0
    drawn = json.loads(capsys.readouterr().out)
    assert {k: drawn[k] for k in plain} == plain
    servo = _servo_run(capsys, "--seconds", "1")
    servo_drawn = _servo_run(capsys, "--seconds", "1", "--render", str(tmp_path / "q.gif"),
                             "--size", "64x48", "--fps", "10")
    assert {k: servo_drawn[k] for k in servo} == servo


def test_the_render_model_has_a_checker_floor_and_the_physics_model_has_not():
    import mujoco

    from nervo.sim.world.body import load_body
    from nervo.sim.evaluator.replay import checker_square_m, render_model

    b = load_body("luxo")
    before = b.model.geom_rgba.copy(), b.model.ngeom, b.model.nmat, b.model.ntex
    m = render_model(b, checker_square_m(b.size_m), 0.0)
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert m.geom_matid[floor] >= 0 and m.ntex == b.model.ntex + 1
    assert m.nq == b.model.nq and np.array_equal(m.jnt_qposadr, b.model.jnt_qposadr)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "nervo_start_line") >= 0
    assert (b.model.geom_rgba == before[0]).all()
    assert (b.model.ngeom, b.model.nmat, b.model.ntex) == before[1:]
    assert checker_square_m(0.18) == 0.05 and checker_square_m(1.0) == 0.5


def test_a_fixed_camera_shows_the_walk_and_the_overlay_says_how_far(tmp_path, capsys):
    """The shipped quadruped gait for 3 s: with the fixed camera the body crosses the picture
    (to the right, +x); with the tracking one it stays put while the checker passes. The
    overlay box is drawn in the top-left corner unless --no-overlay."""
    runs = {}
    for cam in ("fixed", "track"):
        out = tmp_path / f"{cam}.gif"
        _servo_run(capsys, "--seconds", "3", "--render", str(out), "--size", "160x120",
                   "--fps", "5", "--camera", cam)
        runs[cam] = imageio.mimread(out)
    fixed, track = runs["fixed"], runs["track"]
    assert _orange_x(fixed[-1]) - _orange_x(fixed[0]) > 20          # pixels, of 160
    assert abs(_orange_x(track[-1]) - _orange_x(track[0])) < 15
    # the tracked floor moves under the body: the bottom rows change
    assert np.abs(np.asarray(track[0])[-20:].astype(int) -
                  np.asarray(track[-1])[-20:].astype(int)).mean() > 5
    out = tmp_path / "plain.gif"
    _servo_run(capsys, "--seconds", "3", "--render", str(out), "--size", "160x120",
               "--fps", "5", "--no-overlay", "--camera", "fixed")
    plain = np.asarray(imageio.mimread(out)[0])[..., :3].astype(int)
    drawn = np.asarray(fixed[0])[..., :3].astype(int)
    assert np.abs(drawn[:20, :60] - plain[:20, :60]).mean() > 30     # the text box, top left
    assert np.abs(drawn[60:] - plain[60:]).mean() < 2                # the rest as it was
