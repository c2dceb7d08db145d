"""A host-only install (`pip install nervo`, no MuJoCo: docs/install.md, docs/architecture.md):
every nervo.host module imports, `nervo --help` lists the simulator's commands with what to
install, running one says so in one line, and `nervo servo-map set`, `nervo upload` and
`nervo robot` drive the virtual robot as they would a board.

The host side runs in a subprocess where `import mujoco` fails (a meta-path blocker in a
sitecustomize on PYTHONPATH); the virtual robot runs in this process, which has MuJoCo.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT_S = 120
BLOCKER = textwrap.dedent('''
    import sys

    class NoMujoco:
        """`import mujoco` fails, as on an install without the simulator."""

        def find_spec(self, name, path=None, target=None):
            if name == "mujoco" or name.startswith("mujoco."):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return None

    sys.meta_path.insert(0, NoMujoco())
''')


@pytest.fixture(scope="module")
def host_env(tmp_path_factory):
    d = tmp_path_factory.mktemp("no_mujoco")
    (d / "sitecustomize.py").write_text(BLOCKER)
    env = dict(os.environ)
    env.pop("NERVO_DEBUG", None)
    env["PYTHONPATH"] = os.pathsep.join([str(d), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def run_py(env, code: str):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=TIMEOUT_S, env=env, cwd=ROOT)


def nervo(env, *argv):
    return subprocess.run([sys.executable, "-m", "nervo", *map(str, argv)], capture_output=True,
                          text=True, timeout=TIMEOUT_S, env=env, cwd=ROOT)


def test_the_blocker_blocks(host_env):
    r = run_py(host_env, "import mujoco")
    assert r.returncode == 1 and "No module named 'mujoco'" in r.stderr, r.stderr


def test_every_nervo_host_module_imports_without_mujoco(host_env):
    names = sorted(".".join(("nervo", *p.relative_to(ROOT).with_suffix("").parts))
                   .removesuffix(".__init__") for p in (ROOT / "host").rglob("*.py"))
    assert len(names) > 30
    r = run_py(host_env, textwrap.dedent(f"""
        import importlib, sys
        for name in {names!r}:
            importlib.import_module(name)
        import nervo.cli
        nervo.cli.build_parser()
        assert "mujoco" not in sys.modules
        assert not [m for m in sys.modules if m.startswith("nervo.sim")], sorted(sys.modules)
        print("imported", len({names!r}))
    """))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"imported {len(names)}"


def test_simulator_commands_say_what_to_install(host_env):
    r = nervo(host_env, "--help")
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())    # argparse wraps the help
    assert "evolve evolve a gait for a body in MuJoCo (needs the simulator: pip install " \
           "'nervo[sim]')" in text
    assert "upload check a gait image" in text
    for argv, words in ((["evolve", "luxo", "--out", "runs/x"], "evolve"),
                        (["replay", "docs/results/luxo2/best.gait", "--json"], "replay"),
                        (["bench", "eval", "luxo"], "bench eval")):
        r = nervo(host_env, *argv)
        assert r.returncode == 1, (argv, r.stderr)
        assert r.stderr.strip() == (f"nervo: error: nervo {words} needs the simulator: "
                                    "pip install 'nervo[sim]'"), r.stderr
    r = nervo(host_env, "bodies", "--json")      # a host command runs
    assert r.returncode == 0 and json.loads(r.stdout), r.stderr


def test_upload_from_a_host_only_install_to_the_virtual_robot(host_env, firmware, tmp_path):
    from nervo.host.gait.gait_image import GaitImage
    from nervo.sim.robot.demo_gait import demo_gait
    from nervo.sim.robot.virtual_robot import VirtualRobot

    body = "luxo2"
    gait = tmp_path / "gait.bin"
    gait.write_bytes(demo_gait(body))
    image = GaitImage.from_bytes(gait.read_bytes())
    with open(tmp_path / "bus.jsonl", "w") as log, open(tmp_path / "fw.stderr", "w") as fw_err:
        vr = VirtualRobot(body, firmware=str(firmware), bus_log=log, speed=0.0,
                          firmware_stderr=fw_err)
        path = vr.start()
        vr.run_in_background()
        try:
            r = nervo(host_env, "servo-map", "set", "--port", path, "--from-manifest", body,
                      "--json")
            assert r.returncode == 0, r.stderr
            r = nervo(host_env, "upload", gait, "--port", path, "--json")
            assert r.returncode == 0, r.stderr
            r = nervo(host_env, "robot", "info", "--port", path, "--json")
            assert r.returncode == 0, r.stderr
            info = json.loads(r.stdout)
            assert info["body"] == body and info["active_slot"] is not None
            assert info["body_hash"] == f"0x{image.body_hash:08X}"
            assert vr.loop_error is None, vr.loop_error
        finally:
            vr.stop_background()
            vr.close()
