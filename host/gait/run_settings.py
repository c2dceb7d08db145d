"""RunSettings: the settings of one evolution run, written once as RUN_DIR/run.json.

`nervo evolve` writes the record when a run starts (every body: thesis and servo), and the
commands that rebuild or re-run a run's gait read it rather than re-deriving the settings:
`nervo compile RUN_DIR`, `nervo replay`, `nervo evaluate`, `nervo evolve --resume` and
`nervo virtual-robot` (given a run directory, or a gait file with run.json beside it).

One name per quantity: control_period_us is the controller's period, which is also the gait
image's CPG step (1000 for a thesis body, whose controller ticks every 1 ms physics step; the
board's control period for a servo body).

run.json files of earlier releases (written by `nervo evolve-servo` only, the shipped
docs/results/*/run.json among them) hold {"kind", "manifest", "loads", "imu", "step_us",
"time_scale"} and perhaps "generations", "options" and "versions": from_dict reads them too.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from nervo.host.errors import InputError

RUN_FILE = "run.json"
FORMAT = 2                      # 1: the evolve-servo record of earlier releases (no "format")
SENSOR_MODELS = ("thesis", "onboard")


class RunSettingsError(InputError):
    """A run.json that cannot be read as a run's settings (an InputError, so a ValueError)."""


@dataclass(frozen=True)
class RunSettings:
    """What a run's evaluator was built with (sim/evaluator/batch_eval.py PopulationEvaluator).

    body: the body as given (a name, "name:variant" or a manifest path).
    sensor_model: "thesis" or "onboard" (the manifest's, nervo.host.bodies.manifest).
    control_period_us: the controller's period = the gait image's CPG step.
    time_scale: the factor on the genome's CPG time constants in the image.
    soft_start_speed_rad_s, max_speed_rad_s: the servo map's speeds (servo bodies; None else).
    timestep_s: the physics step.
    loads, imu, terminals: the terminal set the gait reads (servo bodies: the onboard set's
        optional loads and IMU; terminals: the names, in order).
    trials, aggregate: trials per individual and how they make one fitness.
    perturbation, randomization: the trials' ranges (a thesis body's Perturbation, a servo
        body's Randomization, as their to_dict(); None: nominal trials).
    terrain: "flat", "ramp" or "rough".
    steps, duration_s: control ticks per trial and the simulated seconds they make.
    energy_weight, fall_penalty: the fitness's terms (fall_penalty None: an earlier record that
        did not say).
    generations: the generations asked for; options: the rest of the command line's settings
        (preset, population, height, seed, command); versions: nervo.host.versions at the start.
    """

    body: str
    sensor_model: str
    control_period_us: int
    time_scale: float = 1.0
    soft_start_speed_rad_s: float | None = None
    max_speed_rad_s: float | None = None
    timestep_s: float | None = None
    loads: bool = False
    imu: bool = False
    terminals: tuple[str, ...] = ()
    trials: int | None = None
    aggregate: str = "mean"
    perturbation: dict | None = None
    randomization: dict | None = None
    terrain: str = "flat"
    steps: int | None = None
    duration_s: float | None = None
    energy_weight: float = 0.0
    fall_penalty: float | None = 0.0
    generations: int | None = None
    kind: str = "evolve"
    options: dict = field(default_factory=dict)
    versions: dict | None = None

    def __post_init__(self):
        if self.sensor_model not in SENSOR_MODELS:
            raise ValueError(f"run settings: sensor_model must be one of {SENSOR_MODELS}, got "
                             f"{self.sensor_model!r}")
        if int(self.control_period_us) < 1:
            raise ValueError(f"run settings: control_period_us must be >= 1, got "
                             f"{self.control_period_us}")
        object.__setattr__(self, "terminals", tuple(self.terminals))

    @property
    def servo(self) -> bool:
        return self.sensor_model == "onboard"

    def to_dict(self) -> dict:
        d = {"format": FORMAT, **asdict(self)}
        d["terminals"] = list(self.terminals)
        return d

    @classmethod
    def from_dict(cls, raw: dict, where: str = RUN_FILE) -> "RunSettings":
        """A run.json's record, this release's or an earlier one's; ValueError names what is
        missing or wrong."""
        if not isinstance(raw, dict):
            raise RunSettingsError(f"{where}: must be a JSON object")
        if "format" not in raw:
            return cls._from_v1(raw, where)
        known = {f.name for f in fields(cls)}
        vals = {k: v for k, v in raw.items() if k in known}
        try:
            return cls(**vals)
        except (TypeError, ValueError) as exc:
            raise RunSettingsError(f"{where}: {exc}") from None

    @classmethod
    def _from_v1(cls, raw: dict, where: str) -> "RunSettings":
        """The evolve-servo record of earlier releases (kind "evolve-servo")."""
        try:
            body, period = str(raw["manifest"]), int(raw["step_us"])
        except (KeyError, TypeError, ValueError):
            raise RunSettingsError(f"{where}: neither this release's run settings nor an earlier "
                             f"evolve-servo record (needs manifest and step_us)") from None
        opts = dict(raw.get("options") or {})
        duration = opts.get("duration_s")
        return cls(body=body, sensor_model="onboard", control_period_us=period,
                   time_scale=float(raw.get("time_scale", 1.0)),
                   loads=bool(raw.get("loads", False)), imu=bool(raw.get("imu", False)),
                   terminals=tuple(opts.get("terminals") or ()),
                   trials=opts.get("trials"), aggregate=opts.get("aggregate", "mean"),
                   randomization=opts.get("randomization"),
                   terrain=opts.get("terrain", "flat"),
                   duration_s=None if duration is None else float(duration),
                   steps=None if duration is None else
                   int(round(float(duration) * 1e6 / period)),
                   fall_penalty=None if opts.get("fall_penalty") is None
                   else float(opts["fall_penalty"]),
                   generations=raw.get("generations"), kind=str(raw.get("kind", "evolve-servo")),
                   options=opts, versions=raw.get("versions"))

    def write(self, run_dir) -> Path:
        """RUN_DIR/run.json, atomically."""
        from nervo.host.atomic import write_atomic

        path = Path(run_dir) / RUN_FILE
        write_atomic(path, json.dumps(self.to_dict(), indent=1) + "\n")
        return path


def read_run_settings(path) -> RunSettings | None:
    """The RunSettings of a run directory, or of the run a gait file sits in (run.json beside
    it); None when there is no run.json there. RunSettingsError for a run.json that cannot be
    read."""
    p = Path(path)
    run = p / RUN_FILE if p.is_dir() else p.parent / RUN_FILE
    if not run.is_file():
        return None
    try:
        raw = json.loads(run.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunSettingsError(f"{run}: cannot read the run's settings: {exc}") from None
    return RunSettings.from_dict(raw, str(run))


__all__ = ["FORMAT", "RUN_FILE", "RunSettings", "RunSettingsError", "read_run_settings"]
