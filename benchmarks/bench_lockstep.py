"""A real `sitl-quad --lockstep --paper 4.1` process, every default stream encoded and sent to a
live UDP listener: how fast it runs against real time (issue 8's headline measure).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_lockstep.py [--periods 3000] [--rounds 3]

The listener (this process) drains its socket in a thread and counts what arrives; `step N` is
written to the vehicle's stdin and the wall time to its `stepped` answer is the cost of N periods
(T = 0.02 s). Printed per round, then the median and spread, as x real time, by the wall clock
and by the vehicle's own CPU time (/proc: what a stall of the shared machine does not inflate).
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import threading
import time

import bench_start

PERIOD_S = 0.02


class Listener:
    """A loopback UDP socket that receives and counts datagrams until closed."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.datagrams = 0
        self._stop = False
        self.thread = threading.Thread(target=self._drain, daemon=True)
        self.thread.start()

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def _drain(self) -> None:
        while not self._stop:
            try:
                self.sock.recv(65535)
                self.datagrams += 1
            except socket.timeout:
                continue

    def close(self) -> None:
        self._stop = True
        self.thread.join()
        self.sock.close()


def _answer(proc: subprocess.Popen) -> str:
    """The vehicle's next `stepped` line (its `ready` line before the first is skipped)."""
    while True:
        line = proc.stdout.readline()
        if line.startswith("stepped"):
            return line
        if not line:
            raise RuntimeError(f"sitl-quad exited ({proc.poll()}) before answering")


def cpu_s(pid: int) -> float:
    """User + system CPU time (s) the process has used so far (Linux /proc/PID/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def one_round(periods: int) -> tuple[float, float, int]:
    """(wall seconds for `periods` lock-step periods, the vehicle's CPU seconds for them,
    datagrams received meanwhile)."""
    listener = Listener()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen(bench_start._command() + ["--lockstep", "--paper", "4.1", "--udp", str(listener.port)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        proc.stdin.write("step 50\n")  # warm: kernels loaded, the listener known
        proc.stdin.flush()
        _answer(proc)
        before = listener.datagrams
        cpu0 = cpu_s(proc.pid)
        start = time.perf_counter()
        proc.stdin.write(f"step {periods}\n")
        proc.stdin.flush()
        _answer(proc)
        elapsed = time.perf_counter() - start
        return elapsed, cpu_s(proc.pid) - cpu0, listener.datagrams - before
    finally:
        proc.stdin.close()  # end of input: sitl-quad --lockstep stops
        bench_start.reap(proc)
        listener.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--periods", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    speeds, cpu_speeds = [], []
    for r in range(args.rounds):
        elapsed, cpu, got = one_round(args.periods)
        speeds.append(args.periods * PERIOD_S / elapsed)
        cpu_speeds.append(args.periods * PERIOD_S / max(cpu, 1e-3))
        print(f"round {r}: {args.periods} periods in {elapsed:.2f} s = {speeds[-1]:.0f}x real time "
              f"({cpu:.2f} CPU s = {cpu_speeds[-1]:.0f}x), {got} datagrams received")
    print(f"sitl-quad --lockstep --paper 4.1, one live UDP listener: median {statistics.median(speeds):.0f}x "
          f"real time [{min(speeds):.0f}..{max(speeds):.0f}] (T = {PERIOD_S} s); per CPU second of the vehicle "
          f"{statistics.median(cpu_speeds):.0f}x [{min(cpu_speeds):.0f}..{max(cpu_speeds):.0f}] "
          f"(clock ticks of {1e3 / os.sysconf('SC_CLK_TCK'):.0f} ms)")


if __name__ == "__main__":
    main()
