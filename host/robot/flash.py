"""`nervo flash --board openrb150|teensy41 [--port P] [--image FILE]`: put the firmware on a board.

Builds the board's image with `make board-<board>` (boards.mk: the vendors' own cores) unless
--image or --no-build says otherwise, then hands it to the board's own loader:
- OpenRB-150 (SAMD21, ROBOTIS' SAM-BA bootloader): the "1200-baud touch" (open the board's USB
  serial port at 1200 baud and close it: the core's CDC code resets into the bootloader), wait
  for the bootloader's port, then `bossac --port=P -U -i -e -w -v --offset=0x2000 nervo.bin -R`
  (platform.txt's pattern; Debian's bossac 1.9 needs the offset of the 8 KB bootloader, which
  the Arduino build of bossac 1.7 assumed).
- Teensy 4.1: the 134-baud touch (the Teensy core reboots into its HalfKay bootloader when the
  host sets 134 baud), then `teensy_loader_cli --mcu=TEENSY41 -w -v nervo.hex`, which waits for
  the bootloader (press the board's button if the touch could not reach it).

The port is found by the board's USB VID:PID (OpenRB-150 2F5D:2202, Teensy USB serial
16C0:0483) unless --port names it. docs/boards/openrb150.md and teensy41.md, "Flashing".
"""
from __future__ import annotations

import errno
import os
import shutil
import subprocess
import termios
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Board:
    name: str
    title: str
    usb: tuple[int, int]          # VID, PID of the running firmware's USB serial port
    touch_baud: int               # the baud rate whose setting resets it into its bootloader
    loader: str
    apt: str
    image: str                    # file under build/boards/<name>/


BOARDS = {
    "openrb150": Board("openrb150", "ROBOTIS OpenRB-150", (0x2F5D, 0x2202), 1200, "bossac",
                       "bossa-cli", "nervo.bin"),
    "teensy41": Board("teensy41", "Teensy 4.1", (0x16C0, 0x0483), 134, "teensy_loader_cli",
                      "teensy-loader-cli", "nervo.hex"),
}
# The SAMD21's bootloader takes the first 8 KB of flash: the image is linked at 0x2000
# (variants/OpenRB-150/linker_scripts/gcc/flash_with_bootloader.ld).
OPENRB_APP_OFFSET = 0x2000
BAUD_CONST = {1200: termios.B1200, 134: termios.B134}


class FlashError(RuntimeError):
    """Something is missing or failed; the text says what to do."""


def find_port(board: Board) -> str:
    """The one serial port whose USB VID:PID is the board's."""
    from serial.tools import list_ports

    vid, pid = board.usb
    found = [p.device for p in list_ports.comports() if p.vid == vid and p.pid == pid]
    if not found:
        raise FlashError(f"no {board.title} found (USB {vid:04X}:{pid:04X}): plug it in, or give "
                         "its port with --port")
    if len(found) > 1:
        raise FlashError(f"{len(found)} {board.title} boards found ({', '.join(found)}): choose "
                         "one with --port")
    return found[0]


def touch(port: str, baud: int) -> None:
    """Open the port at `baud` with DTR low and close it: the board's reset-to-bootloader signal.

    termios directly rather than pyserial, so a pty (the tests) takes it too; a port that has no
    modem lines (a pty) only loses the DTR step."""
    try:
        fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        raise FlashError(f"cannot open {port} for the {baud}-baud touch: {exc.strerror}") from None
    try:
        attr = termios.tcgetattr(fd)
        attr[4] = attr[5] = BAUD_CONST[baud]
        termios.tcsetattr(fd, termios.TCSANOW, attr)
        try:
            import fcntl
            import struct

            fcntl.ioctl(fd, termios.TIOCMBIC, struct.pack("I", termios.TIOCM_DTR))
        except OSError as exc:
            if exc.errno not in (errno.ENOTTY, errno.EINVAL):
                raise
    finally:
        os.close(fd)


def wait_for_port(port: str | None, board: Board, timeout_s: float) -> str:
    """After the touch: the port the bootloader shows up on (the same name, or the board's)."""
    deadline = time.monotonic() + timeout_s
    time.sleep(min(0.5, timeout_s))   # let the board drop off the bus first
    while True:
        if port is not None and os.path.exists(port):
            return port
        if port is None:
            try:
                return find_port(board)
            except FlashError:
                pass
        if time.monotonic() >= deadline:
            raise FlashError(f"the {board.title} bootloader did not show up within {timeout_s:g} s "
                             "after the touch: double-press its reset button and try again with "
                             "--port")
        time.sleep(0.1)


def build_image(board: Board) -> Path:
    if not (ROOT / "boards.mk").is_file():
        raise FlashError("no boards.mk here: nervo flash builds from a source checkout; give a "
                         "built image with --image")
    r = subprocess.run(["make", "-C", str(ROOT), f"board-{board.name}"], capture_output=True,
                       text=True)
    if r.returncode != 0:
        tail = (r.stdout + r.stderr).strip().splitlines()[-5:]
        raise FlashError(f"make board-{board.name} failed:\n" + "\n".join(tail))
    return ROOT / "build" / "boards" / board.name / board.image


def loader_exe(board: Board) -> str:
    exe = shutil.which(board.loader)
    if exe is None:
        raise FlashError(f"{board.loader} not found. Install it with: apt-get install -y "
                         f"{board.apt}")
    return exe


def loader_command(board: Board, image: Path, port: str | None) -> list[str]:
    exe = loader_exe(board)
    if board.name == "openrb150":
        return [exe, f"--port={port}", "-U", "-i", "-e", "-w", "-v",
                f"--offset=0x{OPENRB_APP_OFFSET:x}", str(image), "-R"]
    return [exe, "--mcu=TEENSY41", "-w", "-v", str(image)]


def flash(board_name: str, *, port: str | None = None, image: Path | None = None,
          build: bool = True, wait_s: float = 10.0) -> list[str]:
    """Flash and return the loader command that ran."""
    board = BOARDS[board_name]
    if image is None:
        built = ROOT / "build" / "boards" / board.name / board.image
        image = build_image(board) if build else built
    image = Path(image)
    want = Path(board.image).suffix
    if image.suffix != want:
        raise FlashError(f"{image}: the {board.title} loader takes a {want} image "
                         f"(build/boards/{board.name}/{board.image})")
    if not image.is_file():
        raise FlashError(f"{image} not found: build it with make board-{board.name}, or drop "
                         "--no-build")
    loader_exe(board)   # a missing loader fails before the board is reset
    found_by_usb = port is None
    try:
        p = find_port(board) if found_by_usb else port
    except FlashError:
        if board.name != "teensy41":
            raise
        p = None   # a Teensy already in its bootloader has no serial port: the loader waits
    if p is not None:
        touch(p, board.touch_baud)
    if board.name == "openrb150":
        p = wait_for_port(None if found_by_usb else p, board, wait_s)
    cmd = loader_command(board, image, p)
    r = subprocess.run(cmd)
    if r.returncode != 0:
        raise FlashError(f"{board.loader} failed (exit {r.returncode}): {' '.join(cmd)}")
    return cmd
