"""The virtual robot driven from here as `nervo upload` and `nervo robot` would drive a board,
compared with `nervo replay` of the same gait, and the comparison plotted
(docs/servo_evolution.md).
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

from nervo.host.atomic import atomic_path
from nervo.host.errors import DeviceError, InputError
from nervo.sim.robot.virtual_robot import VirtualRobot
from nervo import _nvcore
from nervo.host.robot import link
from nervo.sim.evaluator.held_out import HELD_OUT_SEED
from nervo.sim.evaluator.replay import GaitRefused, replay_servo, servo_evaluator
from nervo.sim.evaluator.servo_eval import Randomization, ServoPopulationEvaluator, terminal_set_of


def drive(vr: VirtualRobot, gait: bytes, *, seconds: float | None, stop: list,
          sample_every_s: float | None = None) -> dict:
    """Be the host on the robot's link, as `nervo servo-map set`, `nervo upload` and
    `nervo robot start` would: store the servo map, upload and activate the gait, START,
    then let it run `seconds` of simulated time (None: until a signal). vr.run() must be
    running on another thread. Returns what happened, from the firmware's STATUS.

    The walk is timed in simulated time, on the loop (VirtualRobot.at), never by this thread's
    clock: from the moment the held body is let go (the firmware's first tick after START has
    armed every servo), or from START's answer with limp_start. `distance_since_start_m` is
    the root's x, `com_distance_m` the centre of mass's, as `nervo replay` measures it.
    sample_every_s: also record, on the loop at that simulated period from the start, the
    time, the root's x and the joint angles (the result's "samples", for --plot)."""
    marks: dict = {}
    ended = threading.Event()

    def mark_end(v):
        marks.update(t1_ns=v.now_ns, x1=v.world.root_x_m, c1=v.world.com_x_m)
        ended.set()

    samples: list = []
    jadr = vr.body.joint_qpos_adr

    def sample(v):
        if "t1_ns" in marks:
            return
        d = v.world.data
        samples.append([(v.now_ns - marks["t0_ns"]) * 1e-9, v.world.root_x_m - marks["x0"],
                        *(float(q) for q in d.qpos[jadr])])
        v.at(v.now_ns + int(round(sample_every_s * 1e9)), sample)

    def give_up(v):
        if "t1_ns" in marks:
            return
        if "t0_ns" not in marks:
            marks.update(t0_ns=v.now_ns, x0=v.world.root_x_m, c0=v.world.com_x_m,
                         never_started=True)
        mark_end(v)

    def mark_start(v):
        if "t0_ns" in marks:
            return
        marks.update(t0_ns=v.now_ns, x0=v.world.root_x_m, c0=v.world.com_x_m)
        if seconds is not None:
            v.at(v.now_ns + int(round(seconds * 1e9)), mark_end)
        if sample_every_s:
            sample(v)

    ser = link.open_serial(vr.link_path)
    try:
        client = link.LinkClient(ser, timeout_s=2.0, retries=3)
        try:
            client.servo_map_set(vr.servo_map.pack())
            slot, _ = client.upload(gait)
            client.activate(slot)
            if not vr.limp_start:
                vr.on_release(mark_start)
            client.start()
            if vr.limp_start:
                vr.at(vr.now_ns, mark_start)
            if seconds is not None:
                # a bound in simulated time whatever happens: a firmware that stops before it
                # arms the servos (a fault, an overload at once) never lets the body go
                vr.at(vr.now_ns + int(round((seconds + ARM_GRACE_S) * 1e9)), give_up)
        except link.RemoteError as exc:
            raise DeviceError(f"the firmware refused: {exc}") from None
        except link.LinkTimeout as exc:
            raise DeviceError(f"the firmware did not answer on its link: {exc}") from None
        polled = time.monotonic()
        while not stop and vr.error is None and vr.loop_error is None \
                and not ended.wait(0.01):
            if "t0_ns" not in marks and seconds is not None and \
                    time.monotonic() - polled > STATUS_POLL_S:
                # not armed yet: a firmware that stopped instead (a servo fault) never will
                polled = time.monotonic()
                try:
                    if client.status().run_state in STOPPED_STATES:
                        vr.at(vr.now_ns, give_up)
                except (link.LinkTimeout, link.RemoteError, ValueError):
                    pass
        if "t1_ns" not in marks:
            # a signal, an error, or no --seconds: what the world shows now (the loop may
            # still be stepping, so this end is not to the tick)
            for k, v in (("t0_ns", vr.now_ns), ("x0", vr.world.root_x_m),
                         ("c0", vr.world.com_x_m)):
                marks.setdefault(k, v)
            marks.update(t1_ns=vr.now_ns, x1=vr.world.root_x_m, c1=vr.world.com_x_m)
        t0_ns, t1_ns = marks["t0_ns"], marks["t1_ns"]
        x0, x1 = marks["x0"], marks["x1"]
        try:
            st = client.status() if vr.error is None else None
        except (link.LinkTimeout, link.RemoteError, ValueError):
            st = None   # the firmware is gone or mute: the summary says what is known
        return {"started_at_s": round((t0_ns - vr._t0_ns) * 1e-9, 6),
                "ran_s": round((t1_ns - t0_ns) * 1e-9, 6),
                "distance_since_start_m": round(x1 - x0, 6),
                "com_distance_m": round(marks["c1"] - marks["c0"], 6),
                "run_state": None if st is None else st.run_state,
                "stop_reason": None if st is None else st.stop_reason,
                "stop_text": "no STATUS from the firmware" if st is None else st.text,
                "ticks": None if st is None else st.ticks,
                "started": not marks.get("never_started", False),
                **({"samples": samples} if sample_every_s else {})}
    finally:
        ser.close()

COMPARE_TRIALS = 10

# simulated seconds after START the firmware has to arm the servos (its soft start walks the
# goals to the gait's first pose) before a run with --seconds gives up on it
ARM_GRACE_S = 10.0

STATUS_POLL_S = 0.25           # wall seconds between STATUS polls until the servos are armed

STOPPED_STATES = (3, 4)        # link.Info.RUN_STATES: stopped, e-stopped


def compare_with_replay(vr: VirtualRobot, gait: bytes, driven: dict, seconds: float,
                        trials: int = COMPARE_TRIALS) -> dict:
    """`nervo replay` of the same image on the same body and terrain for as long, with the
    servo map's speeds: what the simulation says beside what the firmware did; and the spread
    of `trials` randomized trials (the manifest's domain randomization, evaluate-servo's
    held-out seed), which says how much the simulation itself expects a run to vary: a gait
    whose walk hangs on its feedback diverges from replay after a few steps on any small
    difference (here the firmware reads the servos about 1 ms into the tick), and the gap is
    then best read against that spread ("gap_of_spread_pct"). Returns
    {"replay_m", "firmware_m", "difference_pct", "replay_fell", "replay_s" (where replay ended:
    a fall ends it early, as it ends a trial in evolution; the firmware has no fall rule and
    walks on), "replay": (t_s, root x, joints) per tick}."""
    import numpy as np

    try:
        loads, imu = terminal_set_of(_nvcore.gait_decode(bytes(gait))["n_terminals"],
                                     vr.body_name)
        ev = servo_evaluator(vr.body_name, vr.terrain, seconds,
                             max_speed_rad_s=vr.servo_map.max_speed_rad_s,
                             soft_start_speed_rad_s=vr.servo_map.soft_start_speed_rad_s,
                             loads=loads, imu=imu)
        res, _, poses = replay_servo(gait, ev, keep_all=True)
    except (ValueError, GaitRefused) as exc:
        raise InputError(f"--compare: cannot replay this gait on {vr.body_name}: {exc}") from None
    period_s = ev.control_period_us * 1e-6
    x_adr = int(np.atleast_1d(ev.body.root_qpos_adr)[0])
    jadr = ev.body.joint_qpos_adr
    trace = [[k * period_s, float(q[x_adr] - poses[0][x_adr]), *(float(v) for v in q[jadr])]
             for k, q in enumerate(poses)]
    fw = driven["com_distance_m"]
    sim = res["distance_m"]
    pct = 100.0 * (fw - sim) / abs(sim) if sim else float("nan")
    out = {"replay_m": round(sim, 6), "firmware_m": fw, "difference_pct": round(pct, 2),
           "replay_fell": res["fell"], "replay_s": res["sim_time_s"], "replay": trace}
    if trials:
        rev = ServoPopulationEvaluator(
            vr.body_name, vr.terrain, duration_s=seconds, nthread=2, loads=loads, imu=imu,
            randomization=Randomization.from_manifest(vr.body_name),
            max_speed_rad_s=vr.servo_map.max_speed_rad_s,
            soft_start_speed_rad_s=vr.servo_map.soft_start_speed_rad_s)
        _, dist, fell = rev.evaluate_images([gait], HELD_OUT_SEED, trials)
        d = dist[:, 0]
        out["randomized"] = {"trials": trials, "seed": HELD_OUT_SEED,
                             "min_m": round(float(d.min()), 6),
                             "median_m": round(float(np.median(d)), 6),
                             "max_m": round(float(d.max()), 6), "fell": int(fell[:, 0].sum())}
        width = float(d.max() - d.min())
        out["randomized"]["gap_of_spread_pct"] = round(100.0 * abs(fw - sim) / width, 1) \
            if width > 0 else None
    return out


def plot_comparison(path: str, body, cmp: dict, samples: list, title: str) -> None:
    """Root x and every joint's angle over time: nervo replay (lines) and the firmware on the
    virtual robot (dots), one figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    sim = np.asarray(cmp["replay"], dtype=float)
    fw = np.asarray(samples, dtype=float)
    names = list(body.manifest.joint_names)
    fig, (ax_x, ax_q) = plt.subplots(2, 1, figsize=(9, 7), sharex=True,
                                     gridspec_kw={"height_ratios": [1, 1.6]})
    ax_x.plot(sim[:, 0], sim[:, 1], color="tab:blue", label="nervo replay (simulation)")
    ax_x.plot(fw[:, 0], fw[:, 1], color="tab:orange", ls="--",
              label="firmware on the virtual robot")
    ax_x.set_ylabel("root x from start (m)")
    fell = f", replay fell at {cmp['replay_s']:.2f} s" if cmp["replay_fell"] else ""
    r = cmp.get("randomized")
    if r:
        ax_x.axhspan(r["min_m"], r["max_m"], xmin=0.97, xmax=1.0, color="0.6", alpha=0.5,
                     label=f"{r['trials']} randomized trials: range at the end (centre of mass)")
    ax_x.set_title(f"{title}\nreplay {cmp['replay_m']:+.3f} m, firmware {cmp['firmware_m']:+.3f} "
                   f"m (centre of mass, {cmp['difference_pct']:+.1f} %{fell})")
    ax_x.legend(loc="upper left", fontsize=8)
    colors = plt.cm.tab10(np.linspace(0, 1, 10))
    for j, name in enumerate(names):
        c = colors[j % 10]
        ax_q.plot(sim[:, 0], sim[:, 2 + j], color=c, lw=1.0, label=name)
        ax_q.plot(fw[:, 0], fw[:, 2 + j], color=c, lw=0, marker=".", ms=1.5)
    ax_q.set_ylabel("joint angle (rad)")
    ax_q.set_xlabel("simulated time from the first tick (s)")
    ax_q.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=7,
                ncol=min(len(names), 8), title="lines: replay, dots: firmware", title_fontsize=7)
    ax_x.grid(alpha=0.3)
    ax_q.grid(alpha=0.3)
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=Path(path).suffix[1:].lower())
    finally:
        plt.close(fig)


def gait_step_s(gait: bytes) -> float:
    """The image's CPG step, which the firmware runs as its control period (s)."""
    return _nvcore.gait_decode(bytes(gait))["step_us"] * 1e-6
