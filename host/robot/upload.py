"""`nervo upload GAIT --port PORT [--json] [--baud B]`: send a gait image to the robot and make
it the running gait (docs/upload.md walks through a first upload).

Order, so that nothing is lost on a failure:
  1. the file is checked here with every check of the firmware (GaitImage.from_bytes and
     GaitImage.verify); a corrupt file is refused before a byte is sent;
  2. INFO: the link version and the robot's body signature; a gait for another body is refused;
  3. UPLOAD_BEGIN, UPLOAD_CHUNK (each acknowledged with the next offset; a lost frame or reply
     is sent again with the same sequence number and the same bytes, which the firmware answers
     without writing twice, docs/host_link.md), UPLOAD_COMMIT: the firmware writes the slot
     that is neither the running gait's nor the boot slot, verifies it, and seals it as stored;
  4. ACTIVATE that slot (only ACTIVATE changes the boot gait; refused while the robot moves),
     and INFO again to show what runs now.
The upload never writes the running gait's slot or the boot slot (docs/storage.md), so a
failure at any step leaves the running gait running and the boot gait as it was.
"""
from __future__ import annotations

import struct

from nervo.host.robot import link, robot_port
from nervo.host.errors import DeviceError, InputError


def _boot_text(info: link.Info) -> str:
    return ("no slot is the boot gait" if info.boot_slot == 0xFF
            else f"slot {info.boot_slot} stays the boot gait")


def _running_text(info: link.Info) -> str:
    if info.active_slot == 0xFF:
        return "the robot has no gait loaded"
    return (f"the running gait (slot {info.active_slot}, CRC-32 0x{info.active_crc:08X}) keeps "
            "running")


def _previous_text(info: link.Info) -> str:
    """What a failed upload left as it was: the firmware never writes the running gait's slot
    nor the boot slot during an upload (docs/storage.md), so this holds whatever failed."""
    return f"nothing is lost: {_running_text(info)}, and {_boot_text(info)}"


def _body_text(name: str | None, h: int, joints: int, terminals: int) -> str:
    who = f"body {name!r}" if name else "an unknown body"
    return f"{who} (hash 0x{h:08X}, {joints} joints, {terminals} sensor terminals)"


def check_body(image, info: link.Info, port: str) -> str | None:
    """InputError if the robot's body signature differs from the gait's; a warning text when the
    robot cannot tell (no gait loaded), else None."""

    if info.body_name_hash == 0:
        return (f"the robot on {port} has no gait loaded, so it cannot say which body it is: "
                f"make sure this gait (body {image.body_name!r}) is for it")
    if (info.body_name_hash, info.n_joints, info.n_terminals) != (
            image.body_hash, image.n_joints, image.n_terminals):
        robot = _body_text(robot_port.body_name_for_hash(info.body_name_hash),
                           info.body_name_hash, info.n_joints, info.n_terminals)
        gait = _body_text(image.body_name, image.body_hash, image.n_joints, image.n_terminals)
        raise InputError(f"body signature mismatch: the gait is for {gait}, the robot on {port} "
                       f"runs {robot}. Build the gait for the robot's body (nervo compile RUN "
                       f"--body BODY --out FILE). Nothing was sent; {_previous_text(info)}")
    return None


# Frames the firmware refused because the line changed or cut them: sending the upload again
# from UPLOAD_BEGIN is safe (the idle slot is rewritten, the running one is not touched).
LINE_ERRORS = (link.Err.CRC, link.Err.TRUNCATED, link.Err.LENGTH, link.Err.OVERSIZE,
               link.Err.MAGIC)


def upload(robot: robot_port.Robot, data: bytes, *, progress=None, restarts: int = 2) -> dict:
    """Steps 3-4 on an open robot; a DeviceError saying what failed and that the old gait stays
    (DeviceError).

    A frame the firmware refuses as damaged on the line (LINE_ERRORS) restarts the upload from
    UPLOAD_BEGIN, at most `restarts` times; lost frames are retried inside LinkClient."""

    before = robot.info
    keep = _previous_text(before)
    done = [0]

    def on_progress(off: int, total: int) -> None:
        if progress:
            progress(off - done[0])
        done[0] = off

    attempt = 0
    while True:
        try:
            slot, seq = robot.client.upload(data, progress=on_progress)
            break
        except (link.LinkTimeout, link.PortError) as exc:
            silent = robot_port.link_failure(exc, robot.port_name, robot.baud, "an upload frame")
            raise DeviceError(f"upload stopped at byte {done[0]} of {len(data)}: {silent}. "
                           f"{keep}; run the upload again") from None
        except link.RemoteError as exc:
            if exc.code in LINE_ERRORS and attempt < restarts:
                attempt += 1
                robot_port.warn(f"frame damaged on the line at byte {done[0]} "
                                f"({link.Err(exc.code).name}): starting the upload again")
                if progress:
                    progress(-done[0])
                done[0] = 0
                # the refused frame's sequence number was never accepted by the firmware:
                # reopen the session (sequence 0 always does, docs/host_link.md)
                robot.client.seq = None
                continue
            raise DeviceError(f"upload refused at byte {done[0]} of {len(data)}: "
                           f"{robot_port.remote_error_text(exc)}. {keep}") from None
        except (ValueError, struct.error) as exc:
            raise DeviceError(f"upload failed at byte {done[0]} of {len(data)}: the firmware answered "
                           f"something unexpected ({exc}). {keep}; run the upload again") from None
    try:
        robot.client.activate(slot)
    except (link.LinkTimeout, link.RemoteError, link.PortError) as exc:
        why = robot_port.link_failure(exc, robot.port_name, robot.baud, "ACTIVATE")
        busy = isinstance(exc, link.RemoteError) and exc.code == link.Err.BUSY
        fix = (f"stop the robot (nervo robot stop --port {robot.port_name}) and run this upload "
               "again to activate it" if busy else "run this upload again to activate it")
        raise DeviceError(f"the gait is stored and verified in slot {slot} (sequence {seq}) but "
                       f"not activated: {why}. A stored gait is not booted: "
                       f"{_running_text(before)}, and {_boot_text(before)}; {fix}") from None
    try:
        after = robot.client.info()
    except (link.LinkTimeout, link.RemoteError, link.PortError, ValueError):
        after = None
    crc = struct.unpack("<I", data[-4:])[0] if len(data) >= 4 else 0
    if after is not None and (after.active_slot != slot or after.active_crc != crc):
        running = ("no gait" if after.active_slot == 0xFF else
                   f"slot {after.active_slot} with CRC-32 0x{after.active_crc:08X}")
        raise DeviceError(f"ACTIVATE of slot {slot} was answered, but INFO names {running} as the "
                       f"running gait, not this one (CRC-32 0x{crc:08X}): check with nervo robot "
                       f"info --port {robot.port_name} and run the upload again")
    if after is not None and after.slots[slot].valid:
        seq = after.slots[slot].seq   # ACTIVATE sealed it again, bootable, with the next number
    return {
        "slot": slot,
        "sequence": seq,
        "restarts": attempt,
        "active_slot": None if after is None or after.active_slot == 0xFF else after.active_slot,
        "previous_active_slot": None if before.active_slot == 0xFF else before.active_slot,
        "boot_slot": None if after is None or after.boot_slot == 0xFF else after.boot_slot,
        "firmware_body_hash": None if after is None else f"0x{after.body_name_hash:08X}",
    }
