"""Opening the robot's host link for `nervo upload` and `nervo robot`: the serial port, the first
INFO, and errors that say what is wrong and how to fix it (docs/upload.md lists them).

The link itself (frames, COBS, sequence numbers, retries) is nervo.host.robot.link.
"""
from __future__ import annotations

import errno
import sys
from dataclasses import dataclass

from nervo.host.robot import link
from nervo.host.errors import DependencyError, DeviceError
from nervo.host.bodies.manifest import available_bodies, load_manifest
from nervo.host.gait.gait_image import body_hash

DEFAULT_BAUD = 115200
_VERSION_FIX = ("Install the nervo release that matches the firmware, or flash the firmware "
                "built from this nervo (docs/upload.md)")

STOP_REASONS = {0: "none", 1: "STOP from the host", 2: "ESTOP from the host",
                3: "a servo set its hardware-error bit", 4: "a servo stopped answering",
                5: "watchdog: a tick came too late", 6: "the IMU stopped answering"}


def _available_ports() -> list[str]:
    try:
        from serial.tools import list_ports

        return sorted(p.device for p in list_ports.comports())
    except Exception:  # listing is a hint only
        return []


def port_holders(port: str) -> list[str]:
    """The processes that have `port` open, as "pid N (command)", where /proc tells (Linux);
    empty elsewhere or when nothing can be read. This process is left out."""
    import os

    try:
        target = os.path.realpath(port)
        pids = [d for d in os.listdir("/proc") if d.isdigit()]
    except OSError:
        return []
    out = []
    for pid in pids:
        if int(pid) == os.getpid():
            continue
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                if os.readlink(f"/proc/{pid}/fd/{fd}") != target:
                    continue
            except OSError:
                continue
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    cmd = f.read().replace(b"\0", b" ").decode("utf-8", "replace").strip()
            except OSError:
                cmd = ""
            out.append(f"pid {pid} ({cmd[:60] or '?'})")
            break
    return out


def _busy_text(port: str) -> str:
    holders = port_holders(port)
    who = (f"{', '.join(holders)} holds it" if holders else
           "another program holds it (a serial monitor, the Arduino IDE, another nervo)")
    return f"{port} is busy: {who}. Close it and try again"


def port_open_error(port: str, exc: BaseException) -> str:
    """The user's message for a failure to open `port` (pyserial's SerialException/OSError)."""
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code == errno.ENOENT or "No such file" in text or "could not find" in text.lower():
        ports = _available_ports()
        seen = f"serial ports here: {', '.join(ports)}" if ports else "no serial ports are visible"
        return (f"serial port {port} not found ({seen}). Plug the board in, check the cable "
                "carries data, and give --port (e.g. /dev/ttyACM0 on Linux, COM3 on Windows)")
    if code in (errno.EACCES, errno.EPERM) or "Permission denied" in text:
        return (f"permission denied on {port}: your user may not open serial ports. On Linux add "
                "yourself to the dialout group (sudo usermod -aG dialout $USER), then log out "
                "and in again")
    if (code in (errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK) or "busy" in text.lower()
            or "exclusively lock" in text):
        return _busy_text(port)
    if "Inappropriate ioctl" in text or code == errno.ENOTTY:
        return f"{port} is not a serial port: give the board's port with --port"
    return f"cannot open {port}: {text}"


def open_port(port: str, baud: int = DEFAULT_BAUD, *, opener=None):
    """A pyserial port; DeviceError with a fix when it cannot be opened."""

    opener = opener or link.open_serial
    try:
        return opener(port, baud)
    except ImportError:
        raise DependencyError("pyserial is not installed: pip install pyserial") from None
    except (OSError, ValueError) as exc:   # SerialException is an OSError
        raise DeviceError(port_open_error(port, exc)) from None


def no_answer_text(port: str, baud: int, what: str = "INFO") -> str:
    return (f"no answer to {what} from {port} at {baud} baud: wrong port or baud rate, or the "
            "board is not running Nervo firmware (reset it, or flash it: docs/upload.md)")


def remote_error_text(exc: link.RemoteError) -> str:
    """A firmware error reply as the user's message, with what to do."""
    hint = {
        link.Err.VERSION: "install the nervo that matches the firmware, or flash the firmware "
                          "of this nervo",
        link.Err.BUSY: "stop the robot first: nervo robot stop --port PORT",
        link.Err.SEQUENCE: "the board restarted during the session, or another program talks "
                           "on the same port: run the command again",
        link.Err.STORAGE: "the board's storage failed: try again; if it repeats, the storage "
                          "may be worn",
        link.Err.IMAGE: "the gait was refused by the firmware's checks: rebuild it with nervo "
                        "compile for this body",
    }.get(exc.code) if exc.code in link.Err._value2member_map_ else None
    return f"{exc}" + (f". {hint}" if hint else "")


@dataclass
class Robot:
    """An open link with the INFO it answered first."""

    port_name: str
    baud: int
    client: link.LinkClient
    info: link.Info
    serial: object

    def close(self) -> None:
        close = getattr(self.serial, "close", None)
        if close:
            close()


def connect(port: str, baud: int = DEFAULT_BAUD, *, timeout_s: float = 1.0, retries: int = 3,
            opener=None) -> Robot:
    """Open the port and ask INFO; DeviceError (port, no answer, version) with a fix."""

    ser = open_port(port, baud, opener=opener)
    client = link.LinkClient(ser, timeout_s=timeout_s, retries=retries)
    try:
        info = client.info()
    except link.PortError as exc:
        _close(ser)
        raise DeviceError(f"{port}: {exc}") from None
    except link.LinkTimeout:
        _close(ser)
        # A firmware of another protocol version answers in its own version, which this
        # decoder refuses: that is a version mismatch, not silence.
        other = [r.version for r in client.refused
                 if r.code == link.Err.VERSION and r.header_known]
        if other:
            raise DeviceError(f"link protocol version mismatch on {port}: the firmware speaks "
                           f"{other[-1]}, this nervo speaks {link.VERSION}. "
                           f"{_VERSION_FIX}") from None
        if client.refused:
            raise DeviceError(f"{port} sends bytes that are not Nervo link frames "
                           f"({client.refused[-1].code.name}): wrong baud rate, or another "
                           "program runs on the board (flash the Nervo firmware: "
                           "docs/upload.md)") from None
        raise DeviceError(no_answer_text(port, baud)) from None
    except link.RemoteError as exc:
        _close(ser)
        if exc.code == link.Err.VERSION:
            raise DeviceError(f"link protocol version mismatch on {port}: {exc.text} (this nervo "
                           f"speaks link protocol {link.VERSION}). {_VERSION_FIX}") from None
        raise DeviceError(remote_error_text(exc)) from None
    except ValueError as exc:
        _close(ser)
        raise DeviceError(f"{port} answered INFO with something this nervo cannot read ({exc}): is "
                       "it running Nervo firmware of this version?") from None
    if info.link_version != link.VERSION:
        _close(ser)
        raise DeviceError(f"link protocol version mismatch on {port}: the firmware speaks "
                       f"{info.link_version}, this nervo speaks {link.VERSION}. {_VERSION_FIX}")
    return Robot(port, baud, client, info, ser)


def _close(ser) -> None:
    close = getattr(ser, "close", None)
    if close:
        close()


def body_name_for_hash(h: int) -> str | None:
    """The body under bodies/ whose name hashes to h (the body signature's hash), if any."""
    try:
        names = available_bodies()
    except Exception:
        return None
    for name in names:
        if body_hash(name) == h:
            return name
        try:
            full = load_manifest(name).name   # the manifest's name, which the gait carries
        except Exception:
            continue
        if body_hash(full) == h:
            return full
    return None


def info_dict(info: link.Info) -> dict:
    state = (info.RUN_STATES[info.run_state] if info.run_state < len(info.RUN_STATES)
             else f"state {info.run_state}")
    return {
        "board": info.board,
        "firmware": f"{info.fw_major}.{info.fw_minor}.{info.fw_patch}",
        "link_version": info.link_version,
        "run_state": state,
        "stop_reason": STOP_REASONS.get(info.stop_reason, f"reason {info.stop_reason}"),
        "active_slot": None if info.active_slot == 0xFF else info.active_slot,
        "active_crc32": f"0x{info.active_crc:08X}" if info.active_slot != 0xFF else None,
        "boot_slot": None if info.boot_slot == 0xFF else info.boot_slot,
        "body_hash": f"0x{info.body_name_hash:08X}",
        "body": body_name_for_hash(info.body_name_hash) if info.body_name_hash else None,
        "joints": info.n_joints,
        "terminals": info.n_terminals,
        "slots": [{"slot": k, "valid": s.valid, "state": link.SLOT_STATES[s.state],
                   "sequence": s.seq, "bytes": s.len, "crc32": f"0x{s.crc:08X}"}
                  for k, s in enumerate(info.slots)],
        "max_chunk": info.max_chunk,
    }


def link_failure(exc: BaseException, port: str, baud: int, what: str) -> str:
    """The user's one line for a request that failed: an error reply, no reply, or a port
    that failed under it (link.PortError)."""
    if isinstance(exc, link.RemoteError):
        return remote_error_text(exc)
    if isinstance(exc, link.PortError):
        return f"{port}: {exc}"
    return no_answer_text(port, baud, what)


def warn(text: str) -> None:
    print(f"nervo: warning: {text}", file=sys.stderr)
