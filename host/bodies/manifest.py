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
from nervo.host.bodies.servo_manifest import parse_servo_manifest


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
    if isinstance(raw, dict) and (raw.get("terminal_set") == "onboard" or "variant_of" in raw):
        # A servo robot (or a variant of one): the servo map, board and onboard terminals are
        # parsed there, on top of the fields every manifest has.
        return parse_servo_manifest(raw, path)
    return parse_manifest(raw, path)


__all__ = ["BODIES_DIR", "FALL_RULES", "MANIFEST_FILE", "MANIFEST_FORMAT", "MAX_JOINTS",
           "MAX_TERMINALS", "Manifest", "ManifestError", "N_CONSTANTS", "TERMINAL_SETS",
           "available_bodies", "load_manifest", "parse_body_spec", "parse_manifest",
           "resolve_manifest_path",
           "thesis_terminal_names"]
