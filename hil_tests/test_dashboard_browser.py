"""`nervo dashboard` in a real browser: Debian's chromium, headless, driven by Selenium.

A run directory that a real (tiny) evolution writes while the page is open, and the virtual
robot (the posix firmware on simulated servos) on the dashboard's link. The page must show the
curves growing and the telemetry moving, and its STOP button must stop the robot: the robot's
own STATUS says so afterwards, asked over a fresh link once the dashboard has let go of it.

NERVO_WRITE_DOCS_IMG=1 also saves the screenshot as docs/img/dashboard.png (the one
docs/try_without_hardware.md shows). Wall-clock bounds only guard against a hang.
"""
from __future__ import annotations

import os
import shutil
import threading
import time
from pathlib import Path

import pytest

from nervo.host.cognitive import evolution, genome, presets
from nervo.host.robot import link
from nervo.host.dashboard import Dashboard, RobotSession
from nervo.host.bodies.manifest import load_manifest

from toy_evaluator import ToyEvaluator

pytest.importorskip("mujoco")
webdriver = pytest.importorskip("selenium.webdriver")

ROOT = Path(__file__).resolve().parent.parent
BODY = "quadruped_xl330"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
GUARD_S = 30.0
STOPPED, STOP_FROM_HOST = 3, 1


def _need(what: str, ok) -> None:
    if not ok:
        msg = f"{what} not found: apt-get install -y chromium chromium-driver (tools/system-deps)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


@pytest.fixture
def browser():
    _need("chromium", CHROMIUM)
    _need("chromedriver", CHROMEDRIVER)
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1280,1750"):
        opts.add_argument(a)
    drv = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    try:
        yield drv
    finally:
        drv.quit()


@pytest.fixture
def firmware():
    from nervo.host.errors import NervoError
    from nervo.sim.robot.firmware_build import find_firmware

    try:
        return find_firmware()
    except NervoError as exc:
        pytest.skip(f"no posix firmware: {exc}")


def wait_for(pred, what: str, guard_s: float = GUARD_S):
    end = time.monotonic() + guard_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


class SlowRun:
    """A tiny evolution of the body's genome on the toy evaluator, in a thread, one generation
    every ~0.25 s: the engine writes log.jsonl and checkpoint.npz as a real run does; best.json
    (the formulas, with evolve's write_best) after the third generation."""

    def __init__(self, out: Path, generations: int = 40):
        from nervo.sim.evaluator.evolve_run import write_best

        man = load_manifest(BODY)
        preset = presets.DEFAULT.with_(population=12, height=4)
        spec = genome.spec_for_body(man, preset.height)
        self.stop = threading.Event()
        self.error: BaseException | None = None

        def on_generation(entry):
            if entry["generation"] == 2:
                meta, arr = evolution.load_checkpoint(out)
                write_best(out, spec, arr["best_genes"], arr["consts"], man,
                           {"selected": "best ever", "best_fitness": meta["best_fitness"],
                            "best_generation": meta["best_generation"],
                            "generations": meta["generation"]})
            if self.stop.wait(0.25):
                raise KeyboardInterrupt       # ends run_evolution early

        def go():
            try:
                evolution.run_evolution(ToyEvaluator(spec, samples=4), spec, preset,
                                        generations=generations, seed=1, out_dir=out,
                                        on_generation=on_generation)
            except KeyboardInterrupt:
                pass
            except BaseException as exc:        # reported by the test
                self.error = exc

        self.thread = threading.Thread(target=go, daemon=True)
        self.thread.start()

    def close(self):
        self.stop.set()
        self.thread.join(10)


def prepare_robot(vr) -> None:
    """The servo map and a gait, as nervo servo-map set and nervo upload store them; not
    started: the page's START button does that."""
    from nervo.sim.robot.demo_gait import demo_gait

    ser = link.open_serial(vr.link_path)
    try:
        c = link.LinkClient(ser, timeout_s=2.0, retries=3)
        c.servo_map_set(vr.servo_map.pack())
        slot, _ = c.upload(demo_gait(vr.body_name))
        c.activate(slot)
    finally:
        ser.close()


def text(drv, id_: str) -> str:
    return drv.find_element("id", id_).text


def attr(drv, id_: str, name: str) -> str:
    return drv.find_element("id", id_).get_attribute(name) or ""


def test_the_page_follows_a_run_and_a_robot_and_its_stop_button_stops_the_robot(
        browser, firmware, tmp_path):
    from nervo.sim.robot.virtual_robot import VirtualRobot

    runs = tmp_path / "runs"
    out = runs / "quad_toy"
    run = SlowRun(out)
    fw_err = open(tmp_path / "firmware.stderr", "w")
    vr = VirtualRobot(BODY, firmware=str(firmware), speed=1.0, firmware_stderr=fw_err)
    path = vr.start()
    vr.run_in_background()
    dash = None
    try:
        prepare_robot(vr)
        wait_for(lambda: (out / evolution.LOG).is_file(), "the run's first generation")
        shutil.copy(ROOT / "docs/results/frog/frog.gif", out / "walk.gif")
        session = RobotSession(path, 115200)
        session.open()
        dash = Dashboard(str(runs), 0, session).start()
        browser.get(dash.url)

        # the curves grow while the run goes on
        n0 = wait_for(lambda: int(attr(browser, "fitness-chart", "data-points") or 0),
                      "the fitness curve's first points")
        wait_for(lambda: int(attr(browser, "fitness-chart", "data-points") or 0) >= n0 + 2,
                 "the fitness curve to grow by 2 generations")
        legend = browser.find_element("id", "fitness-chart").text
        assert all(s in legend for s in ("best", "mean", "worst", "best ever")), legend
        assert text(browser, "gen-done").endswith("/ 40")
        wait_for(lambda: "gen/min" in text(browser, "gen-rate"), "a generation rate")
        assert text(browser, "eta") not in ("", "-")
        wait_for(lambda: "joint 0 hip_fl extensor" in text(browser, "formulas"),
                 "the best gait's formulas (best.json)")
        assert browser.find_element("css selector", "#gif-box img").get_attribute(
            "src").endswith(("walk.gif", f"?t={int((out / 'walk.gif').stat().st_mtime)}"))

        # START from the page: the robot runs and its telemetry moves, joints by name
        browser.find_element("id", "btn-start").click()
        wait_for(lambda: text(browser, "robot-state") == "running", "state running")
        names = list(load_manifest(BODY).joint_names)
        wait_for(lambda: int(attr(browser, "joint-chart", "data-samples") or 0) >= 5,
                 "telemetry samples on the page")
        table0 = text(browser, "joint-table")
        tick0 = int(attr(browser, "joint-chart", "data-last-tick"))
        assert all(n in table0 for n in names), table0
        wait_for(lambda: int(attr(browser, "joint-chart", "data-last-tick")) > tick0 + 20,
                 "telemetry of 20 more ticks")
        wait_for(lambda: text(browser, "joint-table") != table0, "the joints to move")

        time.sleep(0.5)       # a little more curve for the picture
        png = browser.get_screenshot_as_png()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        if os.environ.get("NERVO_WRITE_DOCS_IMG"):
            (ROOT / "docs/img/dashboard.png").write_bytes(png)

        # STOP from the page
        browser.find_element("id", "btn-stop").click()
        wait_for(lambda: text(browser, "robot-state") == "stopped", "state stopped")
        assert "STOP from the host" in text(browser, "robot-stop")
        assert run.error is None, run.error
    finally:
        if dash is not None:
            dash.shutdown()        # lets go of the link (and stops its telemetry stream)
        run.close()

    try:
        # the robot's own word, over a fresh link
        ser = link.open_serial(path)
        try:
            st = link.LinkClient(ser, timeout_s=2.0, retries=3).status()
        finally:
            ser.close()
        assert st.run_state == STOPPED and st.stop_reason == STOP_FROM_HOST, st
        assert vr.loop_error is None, vr.loop_error
    finally:
        vr.stop_background()
        assert vr.close() == 0
        fw_err.close()
