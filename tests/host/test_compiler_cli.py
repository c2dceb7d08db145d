"""Decoded chromosome -> gait image -> `nervo compile` and `nervo gp show`."""
import json

import numpy as np
import pytest

from nervo import _nvcore
from nervo.host.cognitive import evolution, genome, gp_tree, presets
from nervo.host import fixed
from nervo.host.gait import gait_build
from nervo.cli import main
from nervo.host.gait.gait_image import GaitImage
from nervo.host.bodies.manifest import load_manifest


@pytest.fixture(scope="module")
def humanoid():
    m = load_manifest("humanoid")
    spec = genome.GenomeSpec(m.n_neurons, m.n_terminals_gp, 6)
    rng = np.random.default_rng(0)
    genes = genome.random_population(spec, 1, rng)[0]
    consts = genome.random_constants(rng)
    return m, spec, genes, consts


def test_gait_image_from_a_chromosome_verifies_and_programs_match_the_trees(humanoid, tmp_path):
    m, spec, genes, consts = humanoid
    image, sizes = gait_build.build_gait_image(spec, genes, consts, m, step_us=1000)
    image.verify()  # the C core's checks: parameters and every program
    back = GaitImage.from_bytes(image.to_bytes())
    assert back == image
    d = genome.decode(spec, genes)
    assert np.allclose(image.tau_s, d.tau_s, atol=1e-4) and image.servo_ids == list(m.servo_ids)
    rng = np.random.default_rng(1)
    terms = rng.integers(-2 << 16, 2 << 16, (16, spec.n_sensor_terminals)).astype(np.int32)
    cq = [int(v) for v in fixed.to_q16(np.array(image.consts))]
    full = np.concatenate([terms, np.tile(cq, (16, 1))], axis=1)
    for k, prog in enumerate(d.programs):
        ref = gp_tree.eval_full_tree_q16(prog, spec.functions, full)
        assert np.array_equal(_nvcore.vm_run_many(image.programs[k], terms, cq), ref)
        assert sizes[k].bytes == len(image.programs[k])


def test_build_refuses_a_genome_of_another_body(humanoid):
    m, _, _, consts = humanoid
    spec = genome.GenomeSpec(4, 25, 3)
    genes = genome.random_population(spec, 1, np.random.default_rng(0))[0]
    with pytest.raises(ValueError, match="neurons"):
        gait_build.build_gait_image(spec, genes, consts, m)


def test_compile_cli_reports_bytes_and_ops(humanoid, tmp_path, capsys):
    m, spec, genes, consts = humanoid
    image, sizes = gait_build.build_gait_image(spec, genes, consts, m)
    path = tmp_path / "g.nvg"
    image.save(path)
    assert main(["compile", str(path), "--target", "cortex-m0plus", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["image_bytes"] == len(image.to_bytes())
    assert rep["ops_per_program"] == [s.ops for s in sizes]
    assert rep["worst_case_ops_per_tick"] == sum(s.ops for s in sizes)
    assert main(["compile", str(path), "--target", "z80"]) == 2
    assert "invalid choice" in capsys.readouterr().err


def test_compile_cli_builds_a_run_directory_image(tmp_path, capsys):
    m = load_manifest("humanoid")
    spec = genome.GenomeSpec(m.n_neurons, m.n_terminals_gp, 4)
    from toy_evaluator import ToyEvaluator
    evolution.run_evolution(ToyEvaluator(spec, programs=False), spec,
                            presets.THESIS.with_(population=6, height=4), generations=2, seed=1,
                            out_dir=tmp_path / "run")
    out = tmp_path / "best.nvg"
    assert main(["compile", str(tmp_path / "run"), "--body", "humanoid", "--out", str(out),
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert out.is_file() and rep["before"]["full_tree_ops"] == 10 * 15
    assert rep["program_bytes"] <= rep["before"]["dead_code_removed_bytes"]


def test_gp_show_prints_the_formula_over_named_terminals(tmp_path, capsys):
    m = load_manifest("humanoid")
    spec = genome.GenomeSpec(m.n_neurons, m.n_terminals_gp, 3)
    genes = genome.random_population(spec, 1, np.random.default_rng(2))[0]
    # neuron 1's program: leaves foot_l.pos_x (0), c0 (32), t5, t5; functions '*', '-', root '+'
    genes[spec.program_slice(1)] = [0, 32, 5, 5, 2, 1, 0]
    consts = np.array([0.5, -0.25, 0.125, 1.0])
    image, _ = gait_build.build_gait_image(spec, genes, consts, m)
    path = tmp_path / "g.nvg"
    image.save(path)
    assert main(["gp", "show", str(path), "--neuron", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    # foot_l.pos_x * c0 + (t5 - t5) simplifies to foot_l.pos_x * c0 (c0 printed by name)
    assert out["expression"] in ("foot_l.pos_x * c0", "c0 * foot_l.pos_x")
    assert out["constants"]["c0"] == 0.5
    assert main(["gp", "show", str(path), "--neuron", "10"]) == 1
    assert "--neuron" in capsys.readouterr().err
    assert main(["gp", "show", str(tmp_path / "missing.nvg"), "--neuron", "0"]) == 1


def test_gp_show_refuses_a_program_that_expands_exponentially(humanoid, tmp_path, capsys):
    m, spec, genes, consts = humanoid
    image, _ = gait_build.build_gait_image(spec, genes, consts, m)
    # t0, then 20 times: TEE 0, LOAD 0, MUL -> x^(2^20) as a tree of 2^21 nodes, 3 + 20*5 bytes
    code = bytes([0x01, 0]) + bytes([0x20, 0, 0x21, 0, 0x12]) * 20
    assert _nvcore.vm_verify(code, image.n_terminals)[0] == 0
    image.programs[0] = code
    path = tmp_path / "g.nvg"
    image.save(path)
    assert main(["gp", "show", str(path), "--neuron", "0"]) == 1
    assert "too large to print" in capsys.readouterr().err
