"""--sitl: start the vehicle simulator as a child process, as ArduPilot's sim_vehicle.py does.

The child is a separate program (`sitl-quad`, found on PATH or beside this Python); the ground
station never imports its code. Its output goes to a log file, so it cannot disturb the screen. It is
stopped by its PID when the monitor exits, and on Linux it also gets SIGTERM if the monitor dies.
"""

import logging
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

log = logging.getLogger(__name__)

SITL_PROGRAM = "sitl-quad"
STOP_TIMEOUT_S = 3.0
PR_SET_PDEATHSIG = 1


def sitl_command(override: str | None = None) -> list[str]:
    """The command that starts the simulator: override (shell words), sitl-quad on PATH or beside python."""
    if override:
        return shlex.split(override)
    found = shutil.which(SITL_PROGRAM) or shutil.which(SITL_PROGRAM, path=str(Path(sys.executable).parent))
    if found:
        return [found]
    return [sys.executable, "-c", "import sys; from sitl.cli import main; sys.exit(main())"]


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


def udp_port_in(args: list[str]) -> int | None:
    """The --udp PORT the user gave the simulator, if any (as `--udp P` or `--udp=P`)."""
    for i, arg in enumerate(args):
        if arg == "--udp" and i + 1 < len(args) and args[i + 1].isdigit():
            return int(args[i + 1])
        if arg.startswith("--udp=") and arg[6:].isdigit():
            return int(arg[6:])
    return None


def _die_with_parent() -> None:
    """In the child before exec: ask Linux to send SIGTERM when the monitor dies."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


class SitlChild:
    """A running simulator: start() it, poll() it, stop() it by PID."""

    def __init__(self, command: list[str]):
        self.command = command
        self.process: subprocess.Popen | None = None
        fd, self.log_path = tempfile.mkstemp(prefix="sitl-quad-", suffix=".log")
        os.close(fd)

    def start(self) -> None:
        env = dict(os.environ, MAVLINK20="1", OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
        with open(self.log_path, "wb") as output:
            self.process = subprocess.Popen(self.command, stdin=subprocess.DEVNULL, stdout=output,
                                            stderr=subprocess.STDOUT, env=env, start_new_session=True,
                                            preexec_fn=_die_with_parent if sys.platform == "linux" else None)
        log.info("started %s (pid %d), output in %s", " ".join(self.command), self.process.pid, self.log_path)

    def exit_code(self) -> int | None:
        """The child's exit code once it has ended, else None."""
        return None if self.process is None else self.process.poll()

    def stop(self) -> None:
        if self.process is None or self.process.poll() is not None:
            return
        self.process.terminate()
        try:
            self.process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(STOP_TIMEOUT_S)
        log.info("stopped simulator pid %d", self.process.pid)
