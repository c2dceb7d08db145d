"""nervo.host.servo.servo_map (the codec) and servo_map_cli without a board: the payload against
docs/firmware.md's example and the firmware's own decoder, the map derived from a manifest,
overrides and refusals. The command against the posix firmware is in
tests/firmware/test_posix_firmware.py."""
import json
import math

import pytest

from nervo.host.servo import servo_map as smc
from nervo.cli import main
from nervo.host.bodies.manifest import load_manifest

# docs/firmware.md "Servo map": XL330s on IDs 1 and 2 at 1 Mbps, zero 2048, ticks [1024, 3072],
# hold, 3 rad/s, soft start 2 rad/s, 5 failures, 1000 ms
DOC_EXAMPLE = bytes.fromhex("01020000 00000300 00000200 0500E803 00000000"
                            "01010203 B0040008 0004000C 02010203 B0040008 0004000C")


def doc_map() -> smc.ServoMap:
    return smc.ServoMap([smc.ServoJoint(sid, 1, 2, 1200, 1_000_000, 2048, 1024, 3072)
                         for sid in (1, 2)], "hold", 3.0, 2.0, 5, 1000, 0)


def test_payload_is_the_documented_bytes_and_round_trips():
    assert doc_map().pack() == DOC_EXAMPLE
    assert smc.ServoMap.unpack(DOC_EXAMPLE) == doc_map()
    assert smc.from_dict(doc_map().to_dict()).pack() == DOC_EXAMPLE


def test_from_manifest_uses_the_documented_defaults():
    man = load_manifest("cheetah")
    m = smc.from_manifest(man)
    assert (m.stop_mode, m.max_speed_rad_s, m.soft_start_speed_rad_s) == ("hold", 4.0, 0.5)
    assert [j.servo_id for j in m.joints] == list(man.servo_ids)
    per_rad = 4096 / (2 * math.pi)
    for j, lo, hi in zip(m.joints, man.joint_lo_rad, man.joint_hi_rad):
        assert (j.model, j.protocol, j.baud_bps, j.direction, j.zero_ticks) == (
            1200, 2, 1_000_000, 1, 2048)
        # rounded outward: the gait's range always lies inside the tick limits
        assert j.min_ticks <= 2048 + lo * per_rad < j.min_ticks + 1
        assert j.max_ticks - 1 < 2048 + hi * per_rad <= j.max_ticks
    assert m.joints[0].min_ticks == 613 and m.joints[5].max_ticks == 3352


def test_overrides_by_name_and_a_mirrored_joint_rederives_its_limits():
    man = load_manifest("luxo")
    m = smc.from_manifest(man, {"stop_mode": "torque-off", "joints": {
        "b1_b2": {"direction": -1}, "b2_b3": {"servo_id": 9, "zero_ticks": 1000}}})
    j0, j1 = m.joints
    assert m.stop_mode == "torque-off"
    assert (j0.direction, j0.min_ticks, j0.max_ticks) == (-1, 2048, 2048 + 783)
    assert (j1.servo_id, j1.zero_ticks, j1.min_ticks) == (9, 1000, 1000)
    # an AX-12A takes its own units and centre unless told otherwise
    ax = smc.from_manifest(man, {"joints": [{"model": "AX-12A"}, {"model": 12}]})
    assert [(j.protocol, j.zero_ticks) for j in ax.joints] == [(1, 512), (1, 512)]
    assert ax.joints[1].max_ticks == math.ceil(512 + 2.2 * 1024 / math.radians(300))


@pytest.mark.parametrize("over, words", [
    ({"joints": {"nope": {"direction": 1}}}, "no such joint"),
    ({"joints": [{"direction": 0}, {}]}, "direction 0"),
    ({"joints": [{}]}, "lists 1 entries"),
    ({"joints": [{"servo_id": 2}, {}]}, "used twice"),
    ({"joints": [{"model": 77}, {}]}, "not one the firmware knows"),
    ({"joints": [{"baud_bps": 1_000_000}, {"baud_bps": 57600}]}, "one protocol and baud"),
    ({"soft_start_speed_rad_s": 9.0}, "soft_start_speed_rad_s"),
    ({"colour": 1}, "unknown field"),
    ({"joints": [{"min_ticks": 3000, "max_ticks": 2000}, {}]}, "below max_ticks"),
])
def test_bad_maps_are_refused_with_the_field_named(over, words):
    with pytest.raises(smc.ServoMapError, match=words):
        smc.from_manifest(load_manifest("luxo"), over)


def test_set_needs_a_source_and_reads_the_file_before_opening_the_port(tmp_path, capsys):
    assert main(["servo-map", "set", "--port", "/dev/nonexistent-nervo"]) == 2
    assert "--from-manifest BODY or --file" in capsys.readouterr().err
    bad = tmp_path / "m.json"
    bad.write_text(json.dumps({"joints": [{"servo_id": 300}]}))
    assert main(["servo-map", "set", "--port", "/dev/nonexistent-nervo", "--file", str(bad)]) == 1
    assert "servo_id 300" in capsys.readouterr().err


def test_a_servo_body_manifest_gives_its_servo_fields_as_written(monkeypatch, tmp_path, capsys):
    """A servo body (nervo.host.bodies.servo_manifest) names each joint's direction, zero and tick
    limits: --from-manifest must take them, not the defaults (a mirrored joint driven with +1
    would move the wrong way)."""
    import types

    from nervo.host.servo import servo_map_cli

    luxo = load_manifest("luxo")
    fields_ = {"return_delay_us": 0, "joints": [
        {"name": "b1_b2", "servo_id": 1, "direction": -1, "protocol": 2, "model": 1060,
         "baud_bps": 57600, "zero_ticks": 2000, "min_ticks": 2050, "max_ticks": 2750},
        {"name": "b2_b3", "servo_id": 2, "direction": 1, "protocol": 2, "model": 1060,
         "baud_bps": 57600, "zero_ticks": 2100, "min_ticks": 2150, "max_ticks": 3500}]}
    fake = types.SimpleNamespace(
        is_servo_manifest=lambda raw: raw.get("name") == "luxo",
        load_servo_manifest=lambda name: types.SimpleNamespace(
            base=luxo, servo_map_dict=lambda: fields_))
    monkeypatch.setattr(smc, "sm", fake)
    man, got = smc.load_body("luxo")
    assert man is luxo and got is fields_
    over = tmp_path / "o.json"
    over.write_text(json.dumps({"joints": {"b2_b3": {"max_ticks": 3400}}}))
    args = types.SimpleNamespace(from_manifest="luxo", file=str(over))
    m = servo_map_cli.build_map(args)
    j0, j1 = m.joints
    assert (j0.direction, j0.zero_ticks, j0.min_ticks, j0.max_ticks) == (-1, 2000, 2050, 2750)
    assert (j1.model, j1.baud_bps, j1.max_ticks) == (1060, 57600, 3400)
    # wider than the manifest's 0..2.2 rad (2100..3535 ticks at zero 2100): refused, named
    from nervo.host.errors import InputError

    over.write_text(json.dumps({"joints": {"b2_b3": {"max_ticks": 3600}}}))
    with pytest.raises(InputError, match=r"joint 1 \(b2_b3\): tick limits 2150..3600 are wider "
                                       r"than the manifest's joint limits 0..2.2 rad, 2100..3535"):
        servo_map_cli.build_map(args)
    assert m.return_delay_us == 0 and m.stop_mode == "hold"
