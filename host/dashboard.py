"""A live page for evolution runs and a robot: the server behind `nervo dashboard`
(host/dashboard_cli.py).

    nervo dashboard runs/                        # every run directory under runs/
    nervo dashboard runs/quad --port 8050        # one run
    nervo dashboard --robot-port /dev/ttyACM0    # a robot (or the virtual robot's link pty)

Served on 127.0.0.1 only (never on another interface), by the standard library's http.server:
the page (host/dashboard_static/) is plain HTML and JavaScript with one vendored chart library,
uPlot (MIT), so nothing is built and nothing else is installed. docs/dashboard.md says why.

Runs: a run directory is one holding log.jsonl (nervo evolve, any body); the page
polls /api/run, which reads log.jsonl, checkpoint.npz's meta (target generations, preset,
seed), best.json (the best gait's formulas), run.json (the run's settings and versions),
heldout_*.json (nervo evaluate's held-out trials, where the run has them) and the newest
GIF in the directory. Files are read as the run writes them: the engine appends whole lines to
log.jsonl and replaces the others atomically, so a read never sees half a file.

Robot: one LinkClient (nervo.host.robot.link) on the port, as `nervo robot` opens it
(robot_port.connect). A thread streams TELEMETRY (nervo robot telemetry's records, parsed by
telemetry.parse_telemetry) and asks STATUS twice a second; START, STOP and ESTOP from the
page's buttons go over the same client under the same lock, so requests and the stream never
interleave on the line. Joints are named from the manifest of the body the robot's gait names.
"""
from __future__ import annotations

import collections
import json
import mimetypes
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

from nervo.host.cognitive import evolution
from nervo.host.robot.telemetry import parse_telemetry, state_name
from nervo.host.bodies.manifest import load_manifest
from nervo.host.robot import link, robot_port

STATIC = Path(__file__).resolve().parent / "dashboard_static"
HOST = "127.0.0.1"
DEFAULT_PORT = 8050
TELEMETRY_PERIOD_MS = 50       # the stream the dashboard asks for: 20 samples a second
KEEP_SAMPLES = 600             # telemetry samples kept for the page (30 s at 50 ms)
STATUS_EVERY_S = 0.5
RUN_FILES = ("best.json", "run.json", "first_gait.json")


# ---- runs ---------------------------------------------------------------------------------

def find_runs(root: Path) -> list[str]:
    """Run directories (holding log.jsonl) at root or below it, as paths relative to root
    ("." for root itself), sorted."""
    root = Path(root)
    if not root.is_dir():
        return []
    found = {str(p.parent.relative_to(root)) for p in root.rglob(evolution.LOG)}
    return sorted(found)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def read_log(path: Path) -> tuple[dict | None, list[dict]]:
    """(header, generation entries) of a log.jsonl (evolution.read_log), or (None, []) while
    there is none."""
    try:
        return evolution.read_log(path)
    except OSError:
        return None, []


def _checkpoint_meta(run: Path) -> dict | None:
    try:
        meta, _ = evolution.load_checkpoint(run)
    except (evolution.RunDirError, OSError, ValueError):
        return None
    return meta


def run_state(root: Path, name: str) -> dict:
    """What the page shows of one run: the log, the rate and ETA, the best gait, settings."""
    run = resolve_run(root, name)
    header, log = read_log(run / evolution.LOG)
    meta = _checkpoint_meta(run)
    run_json = _read_json(run / "run.json") or {}
    best = _read_json(run / "best.json")
    target = None
    if meta is not None:
        target = meta.get("target_generations")
    if target is None:
        target = run_json.get("generations") or (best or {}).get("generations")
    per = evolution.seconds_per_generation(log)
    heldout = {}
    for p in sorted(run.glob("heldout_*.json")):
        d = _read_json(p)
        if isinstance(d, dict) and "mean_m" in d:
            heldout[p.stem[len("heldout_"):]] = {
                k: d.get(k) for k in ("mean_m", "median_m", "worst_m", "trials", "terrain",
                                      "seed")}
    gifs = sorted(run.glob("*.gif"), key=lambda p: p.stat().st_mtime)   # replaced, not removed
    settings = {}
    if meta is not None:
        settings.update({"seed": meta.get("seed"), "preset": meta.get("preset"),
                         "evaluations": meta.get("evaluations")})
    settings.update({k: v for k, v in run_json.items() if k != "versions"})
    if best and isinstance(best.get("options"), dict):
        settings.setdefault("options", best["options"])
    return {
        "name": name,
        "log": log,
        "generations_done": len(log),
        "target_generations": target,
        "s_per_generation": per,
        "generations_per_min": 60.0 / per if per else None,
        "eta_s": evolution.eta_s(log, target),
        "eta": evolution.format_duration(evolution.eta_s(log, target)) if target else None,
        "best": None if best is None else {
            k: best.get(k) for k in ("body", "selected", "best_fitness", "best_generation",
                                     "generations", "feed", "neurons", "terminals",
                                     "constants")},
        "heldout": heldout,
        "gif": f"/file/{name}/{gifs[-1].name}?t={int(gifs[-1].stat().st_mtime)}"
        if gifs else None,
        "settings": settings,
        "versions": run_json.get("versions") or (header or {}).get("versions"),
        "updated_s": _newest_mtime(run),
    }


def _newest_mtime(run: Path) -> float | None:
    newest = None
    for p in run.iterdir():
        try:
            t = p.stat().st_mtime
        except OSError:         # a temporary file replaced meanwhile
            continue
        newest = t if newest is None else max(newest, t)
    return newest


def resolve_run(root: Path, name: str) -> Path:
    """root/name, refused (ValueError) if it leaves root or is not a run directory."""
    root = Path(root).resolve()
    p = (root / name).resolve()
    if p != root and root not in p.parents:
        raise ValueError(f"{name!r} is outside {root}")
    if not (p / evolution.LOG).is_file():
        raise ValueError(f"{name!r} is not a run directory (no {evolution.LOG})")
    return p


# ---- robot --------------------------------------------------------------------------------

class RobotSession:
    """One robot's link: telemetry on a thread, commands from the page, STATUS polled.

    connect: a callable returning a robot_port.Robot (robot_port.connect by default)."""

    def __init__(self, port: str, baud: int, *, connect=None, period_ms: int = TELEMETRY_PERIOD_MS):
        self.port = port
        self.baud = baud
        self._connect = connect or (lambda: robot_port.connect(port, baud, timeout_s=1.0))
        self.period_ms = period_ms
        self.lock = threading.Lock()           # one request or one read at a time on the line
        self.data_lock = threading.Lock()      # the page's copy below
        self.samples: collections.deque = collections.deque(maxlen=KEEP_SAMPLES)
        self.imu: collections.deque = collections.deque(maxlen=KEEP_SAMPLES)
        self.stops: list[dict] = []
        self.seq = 0                           # records taken, for the page's "since"
        self.status: dict | None = None
        self.info: dict | None = None
        self.joint_names: list[str] = []
        self.error: str | None = None
        self.events: list[dict] = []           # commands done, with their answer
        self.robot = None
        self._pending = 0                      # commands waiting for the lock: they go first
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- connection
    def open(self) -> None:
        self.robot = self._connect()
        self.info = robot_port.info_dict(self.robot.info)
        self.joint_names = joint_names_for(self.info.get("body"), self.info.get("joints", 0))
        with self.lock:
            self.robot.client.set_telemetry(self.period_ms)
        self._thread = threading.Thread(target=self._loop, name="nervo-dashboard-robot",
                                        daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self.robot is not None:
            try:
                with self.lock:
                    self.robot.client.set_telemetry(0)
            except (link.LinkTimeout, link.RemoteError, OSError):
                pass     # the stream ends when the board resets
            self.robot.close()
            self.robot = None

    # -- the thread
    def _take(self, payloads: list[bytes]) -> None:
        with self.data_lock:
            for p in payloads:
                try:
                    rec = parse_telemetry(p)
                except ValueError:
                    continue
                self.seq += 1
                rec["seq"] = self.seq
                rec["wall_s"] = time.time()
                if rec["kind"] == "sample":
                    self.samples.append(rec)
                elif rec["kind"] == "imu":
                    self.imu.append(rec)
                else:
                    self.stops.append(rec)

    def _poll_status(self) -> None:
        st = self.robot.client.status()
        self.status = {
            "run_state": state_name(st.run_state),
            "stop_reason": robot_port.STOP_REASONS.get(st.stop_reason,
                                                       f"reason {st.stop_reason}"),
            "stop_text": st.text, "stop_servo_id": st.stop_servo_id, "ticks": st.ticks,
            "wall_s": time.time()}

    def _loop(self) -> None:
        next_status = 0.0
        while not self._stop.is_set():
            if self._pending:
                time.sleep(0.005)      # a command from the page waits for the line: it goes first
                continue
            try:
                with self.lock:
                    payloads = self.robot.client.read_telemetry(0.05)
                    if time.monotonic() >= next_status:
                        self._poll_status()
                        next_status = time.monotonic() + STATUS_EVERY_S
                self._take(payloads)
                self.error = None
            except (link.LinkTimeout, link.RemoteError, ValueError) as exc:
                self.error = str(exc)
                time.sleep(0.2)
            except OSError as exc:      # the port went away (unplugged, robot closed)
                self.error = f"{self.port}: {exc}"
                time.sleep(0.5)
            time.sleep(0.005)

    # -- commands
    def command(self, name: str) -> dict:
        """START, STOP or ESTOP; the state after it (INFO), or the firmware's refusal."""
        methods = {"start": "start", "stop": "stop", "estop": "estop"}
        if name not in methods:
            raise ValueError(f"unknown command {name!r}: start, stop or estop")
        with self.data_lock:
            self._pending += 1
        try:
            with self.lock:
                with self.data_lock:
                    self._pending -= 1
                getattr(self.robot.client, methods[name])()
                self._poll_status()
            out = {"ok": True, "command": name, **self.status}
        except link.RemoteError as exc:
            out = {"ok": False, "command": name, "error": robot_port.remote_error_text(exc)}
        except link.LinkTimeout:
            out = {"ok": False, "command": name,
                   "error": robot_port.no_answer_text(self.port, self.baud, name.upper())}
        self.events.append({**out, "wall_s": time.time()})
        return out

    def snapshot(self, since: int = 0) -> dict:
        with self.data_lock:
            samples = [r for r in self.samples if r["seq"] > since]
            imu = [r for r in self.imu if r["seq"] > since]
            stops = list(self.stops[-5:])
            seq = self.seq
        return {"port": self.port, "info": self.info, "joint_names": self.joint_names,
                "status": self.status, "error": self.error, "seq": seq, "samples": samples,
                "imu": imu, "stops": stops, "events": self.events[-10:]}


def joint_names_for(body: str | None, n_joints: int) -> list[str]:
    """The manifest's joint names of the robot's body, else "joint 0", "joint 1", ..."""
    if body:
        try:
            names = list(load_manifest(body).joint_names)
            if len(names) == n_joints:
                return names
        except Exception:       # a body this nervo does not know: numbers will do
            pass
    return [f"joint {j}" for j in range(n_joints)]


# ---- the server ---------------------------------------------------------------------------

class Dashboard:
    """The HTTP server with its runs directory and robot session. serve_forever() blocks;
    start() serves on a thread (tests), shutdown() ends either."""

    def __init__(self, runs_dir: str | None, port: int = DEFAULT_PORT,
                 robot: RobotSession | None = None):
        self.runs_dir = Path(runs_dir) if runs_dir else None
        self.robot = robot
        handler = type("Handler", (_Handler,), {"dashboard": self})
        self.httpd = ThreadingHTTPServer((HOST, port), handler)
        self.httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/"

    def start(self) -> "Dashboard":
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True,
                                        name="nervo-dashboard-http")
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        self.httpd.serve_forever()

    def shutdown(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(5.0)
        if self.robot is not None:
            self.robot.close()


class _Handler(BaseHTTPRequestHandler):
    dashboard: Dashboard
    server_version = "nervo-dashboard"

    def log_message(self, format, *args):   # noqa: A002 - http.server's name
        pass                                # quiet: the page polls several times a second

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, obj, code: int = 200) -> None:
        self._send(code, json.dumps(obj, allow_nan=False, default=str).encode(),
                   "application/json")

    def _file(self, path: Path) -> None:
        try:
            body = path.read_bytes()
        except OSError:
            self._json({"error": f"{path.name}: not found"}, HTTPStatus.NOT_FOUND)
            return
        ctype = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
        self._send(200, body, ctype)

    def do_GET(self):  # noqa: N802 - http.server's name
        url = urlparse(self.path)
        q = parse_qs(url.query)
        d = self.dashboard
        try:
            if url.path in ("/", "/index.html"):
                return self._file(STATIC / "index.html")
            if url.path.startswith("/static/"):
                name = url.path[len("/static/"):]
                if "/" in name or name.startswith("."):
                    return self._json({"error": "no such file"}, HTTPStatus.NOT_FOUND)
                return self._file(STATIC / name)
            if url.path == "/api/overview":
                return self._json({
                    "runs_dir": str(d.runs_dir) if d.runs_dir else None,
                    "runs": find_runs(d.runs_dir) if d.runs_dir else [],
                    "robot": d.robot.port if d.robot else None})
            if url.path == "/api/run":
                if d.runs_dir is None:
                    return self._json({"error": "no RUNS_DIR given"}, HTTPStatus.NOT_FOUND)
                return self._json(_finite(run_state(d.runs_dir, q.get("name", ["."])[0])))
            if url.path.startswith("/file/") and d.runs_dir is not None:
                rel = url.path[len("/file/"):]
                run_name, _, fname = rel.rpartition("/")
                run = resolve_run(d.runs_dir, run_name or ".")
                if fname not in [p.name for p in run.iterdir()]:
                    return self._json({"error": "no such file"}, HTTPStatus.NOT_FOUND)
                return self._file(run / fname)
            if url.path == "/api/robot":
                if d.robot is None:
                    return self._json({"error": "no --robot-port given"}, HTTPStatus.NOT_FOUND)
                since = int(q.get("since", ["0"])[0])
                return self._json(_finite(d.robot.snapshot(since)))
        except ValueError as exc:
            return self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
        self._json({"error": f"no such page {url.path}"}, HTTPStatus.NOT_FOUND)

    def do_POST(self):  # noqa: N802
        url = urlparse(self.path)
        d = self.dashboard
        if url.path.startswith("/api/robot/") and d.robot is not None:
            try:
                return self._json(d.robot.command(url.path.rsplit("/", 1)[1]))
            except ValueError as exc:
                return self._json({"error": str(exc)}, HTTPStatus.BAD_REQUEST)
        self._json({"error": f"no such command {url.path}"}, HTTPStatus.NOT_FOUND)


def _finite(obj):
    """NaN and infinities as None: JSON has no such numbers and browsers refuse them."""
    if isinstance(obj, float):
        return obj if obj == obj and obj not in (float("inf"), float("-inf")) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj

