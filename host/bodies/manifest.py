"""Body manifests: read one by body name or path, a thesis body's or a servo body's
(docs/bodies.md). The fields every manifest has are parsed in host/bodies/manifest_base.py, a servo
body's own in host/bodies/servo_manifest.py; this module never imports mujoco.
"""
from __future__ import annotations

import json
from pathlib import Path

from nervo.host.bodies.manifest_base import (available_bodies, BODIES_DIR, FALL_RULES, Manifest,
                                      MANIFEST_FILE, MANIFEST_FORMAT, ManifestError, MAX_JOINTS,
                                      MAX_TERMINALS, N_CONSTANTS, parse_body_spec,
                                      parse_manifest, resolve_manifest_path, TERMINAL_SETS,
                                      thesis_terminal_names)
from nervo.host.bodies.servo_manifest import _read_json, is_servo_manifest, parse_servo_manifest

SENSOR_MODELS = TERMINAL_SETS   # "thesis": MuJoCo sensors; "onboard": a servo body's registers


def sensor_model(name_or_path) -> str:
    """The body's sensor model, "thesis" or "onboard" (a servo body: its manifest's terminal_set
    is "onboard", or it is a variant of one). The one place that decides whether a body is a
    servo body: the evaluator, the body loader and every command ask here. Raises
    ManifestError for a body that is not there or a malformed "name:variant" spec."""
    text, _ = parse_body_spec(name_or_path)
    return "onboard" if is_servo_manifest(_read_json(resolve_manifest_path(text))) else "thesis"


def is_servo_body(name_or_path) -> bool:
    """sensor_model(...) == "onboard"; False for a body that cannot be read (the thesis path
    then reports what is wrong with it)."""
    try:
        return sensor_model(name_or_path) == "onboard"
    except (ManifestError, OSError, ValueError):
        return False


def load_manifest(name_or_path: str | Path) -> Manifest:
    """Read and validate a manifest, by body name or path; raises ManifestError.

    A servo body's manifest (terminal_set "onboard") is read by nervo.host.bodies.servo_manifest
    and its common part returned, with the onboard terminal names.
    """
    path = resolve_manifest_path(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{path}: cannot read: {exc}") from None
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno} "
                            f"column {exc.colno}") from None
    if isinstance(raw, dict) and is_servo_manifest(raw):
        # A servo robot (or a variant of one): the servo map, board and onboard terminals are
        # parsed there, on top of the fields every manifest has.
        return parse_servo_manifest(raw, path)
    return parse_manifest(raw, path)


__all__ = ["BODIES_DIR", "FALL_RULES", "MANIFEST_FILE", "MANIFEST_FORMAT", "MAX_JOINTS",
           "MAX_TERMINALS", "Manifest", "ManifestError", "N_CONSTANTS", "SENSOR_MODELS", "TERMINAL_SETS",
           "available_bodies", "is_servo_body", "load_manifest", "sensor_model", "parse_body_spec", "parse_manifest",
           "resolve_manifest_path",
           "thesis_terminal_names"]
