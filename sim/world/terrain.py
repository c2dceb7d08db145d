"""Terrains: the world geoms a body walks on (item 2).

A terrain is added to a body's MJCF tree before it is compiled (sim/world/body.py). Every terrain
has the flat floor, a plane at z = 0; ramp and rough add a feature that starts ahead of the body,
so every run starts on flat ground (the thesis's ramp test: a gait evolved on flat ground then
meets an incline, docs/thesis.md section 5).

Terrain geoms collide with the body's geoms and with nothing else: contype 1, conaffinity 0
here, contype 0, conaffinity 1 on the body (floor-only collisions, docs/field_notes.md).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

TERRAINS = ("flat", "ramp", "rough")

# Geom attributes of every terrain geom: collide with body geoms only (see module doc).
_TERRAIN_COLLISION = {"contype": "1", "conaffinity": "0", "condim": "3", "friction": "1 0.005 0.0001"}


@dataclass(frozen=True)
class Terrain:
    """A terrain's parameters. start_m: where the ramp or the rough patch begins (world x, m).

    kind: "flat", "ramp" or "rough".
    slope_deg: the ramp's incline (degrees, uphill toward +x).
    length_m: extent of the ramp or of the rough patch along x.
    amplitude_m: the rough patch's peak-to-valley height.
    cell_m: the rough patch's grid spacing along x.
    seed: the rough patch's random seed (numpy.random.default_rng).
    """

    kind: str = "flat"
    start_m: float = 1.0
    slope_deg: float = 5.0
    length_m: float = 60.0
    amplitude_m: float = 0.03
    cell_m: float = 0.05
    seed: int = 0

    def __post_init__(self):
        _check_terrain(self)


def _check_terrain(t: Terrain) -> None:
    if t.kind not in TERRAINS:
        raise ValueError(f"unknown terrain {t.kind!r}: choose one of {', '.join(TERRAINS)}")
    if not math.isfinite(t.start_m):
        raise ValueError(f"terrain start_m must be finite, got {t.start_m}")
    if not -45.0 < t.slope_deg < 45.0:
        raise ValueError(f"ramp slope_deg must be within (-45, 45) degrees, got {t.slope_deg}")
    if not t.length_m > 0:
        raise ValueError(f"terrain length_m must be > 0, got {t.length_m}")
    if not t.amplitude_m > 0:
        raise ValueError(f"rough amplitude_m must be > 0, got {t.amplitude_m}")
    if not t.cell_m > 0 or t.length_m / t.cell_m > 100_000:
        raise ValueError(f"rough cell_m must be > 0 and give at most 100000 cells, "
                         f"got {t.cell_m} over {t.length_m} m")


def rough_profile(t: Terrain) -> np.ndarray:
    """The rough patch's heights along x (ncol values in [0, 1], scaled by amplitude_m).

    White noise smoothed by a 5-cell moving average, so bumps are a few cells wide rather than
    single spikes (capsules on heightfield prisms: MuJoCo's docs ask for features large compared
    to the geoms). The first and last cells are 0 so the patch meets the floor without a step.
    """
    rng = np.random.default_rng(t.seed)
    ncol = max(8, int(round(t.length_m / t.cell_m)) + 1)
    noise = rng.random(ncol + 4)
    smooth = np.convolve(noise, np.ones(5) / 5.0, mode="valid")[:ncol]
    smooth -= smooth.min()
    peak = smooth.max()
    prof = smooth / peak if peak > 0 else smooth
    # ramp in over the first and last 5 cells
    taper = np.minimum(1.0, np.minimum(np.arange(ncol), np.arange(ncol)[::-1]) / 5.0)
    return prof * taper


def height_at(t: Terrain, x_m) -> np.ndarray:
    """Terrain height (m) under world x (array ok): what a foot standing there touches."""
    x = np.asarray(x_m, dtype=np.float64)
    if t.kind == "flat":
        return np.zeros_like(x)
    if t.kind == "ramp":
        d = np.clip(x - t.start_m, 0.0, t.length_m)
        return d * math.tan(math.radians(t.slope_deg))
    prof = rough_profile(t) * t.amplitude_m
    cols = np.linspace(t.start_m, t.start_m + t.length_m, len(prof))
    return np.interp(x, cols, prof, left=0.0, right=0.0)


def add_terrain(mujoco_el: ET.Element, t: Terrain) -> None:
    """Add the terrain's assets and world geoms to an MJCF <mujoco> element, in place."""
    world = mujoco_el.find("worldbody")
    if world is None:  # sim/world/body.py checks this first; keep the error for direct callers
        raise ValueError("MJCF has no <worldbody>")
    floor = ET.Element("geom", {"name": "floor", "type": "plane", "size": "0 0 0.05",
                                "rgba": "0.8 0.85 0.8 1", **_TERRAIN_COLLISION})
    world.insert(0, floor)
    if t.kind == "ramp":
        a = math.radians(t.slope_deg)
        thick = 0.2
        half = t.length_m / 2.0
        # The box's top face passes through (start_m, 0) and rises at the slope; its centre sits
        # half a thickness below the top face's centre, along the face normal (-sin a, 0, cos a).
        cx = t.start_m + half * math.cos(a) + (thick / 2.0) * math.sin(a)
        cz = half * math.sin(a) - (thick / 2.0) * math.cos(a)
        world.insert(1, ET.Element("geom", {
            "name": "ramp", "type": "box", "size": f"{half:.9g} 1 {thick / 2:.9g}",
            "pos": f"{cx:.9g} 0 {cz:.9g}", "euler": f"0 {-a:.12g} 0",
            "rgba": "0.7 0.7 0.85 1", **_TERRAIN_COLLISION}))
    elif t.kind == "rough":
        prof = rough_profile(t)
        nrow = 2  # identical rows: the profile varies along x only (planar bodies)
        elevation = " ".join(f"{v:.6g}" for v in np.tile(prof, nrow))
        asset = mujoco_el.find("asset")
        if asset is None:
            asset = ET.SubElement(mujoco_el, "asset")
        half = t.length_m / 2.0
        asset.append(ET.Element("hfield", {
            "name": "rough", "nrow": str(nrow), "ncol": str(len(prof)),
            "size": f"{half:.9g} 1 {t.amplitude_m:.9g} 0.1", "elevation": elevation}))
        world.insert(1, ET.Element("geom", {
            "name": "rough", "type": "hfield", "hfield": "rough",
            "pos": f"{t.start_m + half:.9g} 0 0", "rgba": "0.75 0.7 0.6 1",
            **_TERRAIN_COLLISION}))
