"""The virtual robot's world: a body's MuJoCo world on its terrain, its servo map, and one
simulated DYNAMIXEL servo per joint whose plant is the MuJoCo joint (sim/robot/virtual_robot.py).
"""
from __future__ import annotations

from nervo.host.errors import InputError
from nervo.host.bodies.manifest import ManifestError
from nervo.host.servo.servo_map import (MODELS as MAP_MODELS, ServoMapError, from_manifest,
                                        load_body as load_map_body)
from nervo.sim.bus.dxl_control_table import BY_MODEL_NUMBER
from nervo.sim.bus.dxl_servo import DxlServo
from nervo.sim.world.onboard_terminals import OnboardTerminals


def load_world_body(body: str, terrain: str = "flat", timestep_s: float | None = None):
    """(compiled body, its servo map) for any body (sim/world/body.py load_body: a thesis body, or
    a servo body with its servos modelled). The map is what `nervo servo-map set
    --from-manifest BODY` sends."""
    from nervo.sim.world.body import BodyError

    try:
        manifest, servo_fields = load_map_body(body)
        smap = from_manifest(manifest, servo_fields)
    except (ManifestError, OSError, ValueError, ServoMapError) as exc:
        raise InputError(f"body {body}: {exc}") from None
    try:
        from nervo.sim.world.body import load_body

        b = load_body(body, terrain, timestep_s=timestep_s)
    except (BodyError, ManifestError, ValueError) as exc:
        raise InputError(f"body {body}: {exc}") from None
    return b, smap


def build_servos(b, smap, *, overload_after_s: float = 1.0, hold_until_armed: bool = False):
    """(ServoWorld, [DxlServo]) for a compiled body and its servo map: one servo per joint, on
    the map's ID, model and baud, with the map's return delay, and a MuJoCo plant on actuator
    k (sim/world/body.py and sim/world/servo_body.py: actuator k drives manifest joint k).
    hold_until_armed: the body stays at its start pose until every servo's torque is on
    (sim/robot/mujoco_plant.py, "Held start")."""
    import numpy as np

    from nervo.sim.robot.mujoco_plant import ServoWorld

    data = b.make_data()
    world = ServoWorld(b.model, data, root_x_adr=int(np.atleast_1d(b.root_qpos_adr)[0]),
                       hold_until_armed=hold_until_armed)
    servos = []
    for k, j in enumerate(smap.joints):
        model = BY_MODEL_NUMBER.get(j.model)
        if model is None:
            simulated = ", ".join(f"{n} ({m.name})" for n, m in sorted(BY_MODEL_NUMBER.items()))
            raise InputError(f"joint {k} ({j.name}): servo model {j.model} is not simulated; the "
                           f"simulated models are {simulated}")
        mm = MAP_MODELS[j.model]
        zero_rad = (j.zero_ticks - mm.center_ticks) / mm.ticks_per_rad
        plant = world.plant(k, direction=j.direction, zero_offset_rad=zero_rad)
        s = DxlServo(model, j.servo_id, baud_bps=j.baud_bps, plant=plant,
                     overload_after_s=overload_after_s)
        # a robot set up for its map: Return Delay Time in 2 us units (e-manual)
        s.set("return_delay_time", min(254, smap.return_delay_us // 2))
        servos.append(s)
    return world, servos


def body_imu(b):
    """OnboardTerminals of a servo body whose manifest declares an IMU, else None (a thesis
    body, or a servo body without one: the firmware is told `none`)."""
    man = getattr(b, "manifest", None)
    if getattr(man, "imu", None) is None or not hasattr(man, "servos"):
        return None

    return OnboardTerminals(b)
