"""Link health: heartbeat age, message rates, sequence loss, bytes/s, and lost/recovered events.

Pure functions on a frozen dataclass; times are the caller's clock in seconds (monotonic when live,
the log's clock when replaying). Only valid, decoded messages from the vehicle count as activity;
corrupt frames and unknown message ids are counted apart and never refresh the link.
"""

from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Mapping

from sitl.mav.protocol import HEARTBEAT_TIMEOUT_S

RATE_WINDOW_S = 1.0
"""Rates are counts over windows of at least this length (s)."""

EMPTY: Mapping = MappingProxyType({})


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of the vehicle link. Rates are per second over the last completed window."""

    first_heartbeat_s: float | None = None
    last_heartbeat_s: float | None = None
    heartbeats: int = 0
    messages: int = 0
    bytes: int = 0
    seq_lost: int = 0
    bad_frames: int = 0
    """Frames that failed to decode (bad CRC, garbage) or carried an unknown message id."""
    other_messages: int = 0
    """Valid messages from systems other than the vehicle (other ground stations, or before lock)."""
    lost: bool = False
    lost_events: int = 0
    recoveries: int = 0
    last_seq: Mapping[tuple[int, int], int] = field(default_factory=lambda: EMPTY)
    counts: Mapping[str, int] = field(default_factory=lambda: EMPTY)
    window_start_s: float | None = None
    window_counts: Mapping[str, int] = field(default_factory=lambda: EMPTY)
    window_bytes: int = 0
    rates_hz: Mapping[str, float] = field(default_factory=lambda: EMPTY)
    bytes_per_s: float = 0.0


def _seq_gap(last_seq: int | None, seq: int) -> int:
    """Frames missing between last_seq and seq (sequence numbers wrap at 256)."""
    return 0 if last_seq is None else (seq - last_seq - 1) % 256


def count_message(stats: LinkStats, msg_type: str, source: tuple[int, int], seq: int, size_bytes: int,
                  now_s: float) -> LinkStats:
    """Count one valid message from the vehicle (source = (system, component))."""
    last_seq = dict(stats.last_seq)
    gap = _seq_gap(last_seq.get(source), seq)
    last_seq[source] = seq
    counts = dict(stats.counts)
    counts[msg_type] = counts.get(msg_type, 0) + 1
    window_counts = dict(stats.window_counts)
    window_counts[msg_type] = window_counts.get(msg_type, 0) + 1
    stats = replace(stats, messages=stats.messages + 1, bytes=stats.bytes + size_bytes,
                    seq_lost=stats.seq_lost + gap, last_seq=MappingProxyType(last_seq),
                    counts=MappingProxyType(counts), window_counts=MappingProxyType(window_counts),
                    window_bytes=stats.window_bytes + size_bytes)
    return tick(stats, now_s)


def count_heartbeat(stats: LinkStats, now_s: float) -> LinkStats:
    """A vehicle heartbeat: the link is alive (again)."""
    recovered = stats.lost
    return replace(stats, heartbeats=stats.heartbeats + 1, last_heartbeat_s=now_s,
                   first_heartbeat_s=now_s if stats.first_heartbeat_s is None else stats.first_heartbeat_s,
                   lost=False, recoveries=stats.recoveries + recovered)


def heartbeat_age_s(stats: LinkStats, now_s: float) -> float | None:
    """Seconds since the last vehicle heartbeat, or None before the first."""
    return None if stats.last_heartbeat_s is None else max(0.0, now_s - stats.last_heartbeat_s)


def tick(stats: LinkStats, now_s: float) -> LinkStats:
    """Advance time: close a rate window when due, and declare the link lost after the timeout.

    A link declared lost forgets its sequence numbers, so a restarted vehicle's fresh count is no loss.
    """
    if stats.window_start_s is None:
        stats = replace(stats, window_start_s=now_s)
    elapsed_s = now_s - stats.window_start_s
    if elapsed_s >= RATE_WINDOW_S:
        rates = {name: n / elapsed_s for name, n in stats.window_counts.items()}
        stats = replace(stats, window_start_s=now_s, window_counts=EMPTY, window_bytes=0,
                        rates_hz=MappingProxyType(rates), bytes_per_s=stats.window_bytes / elapsed_s)
    age_s = heartbeat_age_s(stats, now_s)
    if not stats.lost and age_s is not None and age_s > HEARTBEAT_TIMEOUT_S:
        stats = replace(stats, lost=True, lost_events=stats.lost_events + 1, last_seq=EMPTY)
    return stats


def total_rate_hz(stats: LinkStats) -> float:
    """All vehicle messages per second over the last window."""
    return sum(stats.rates_hz.values())


def loss_percent(stats: LinkStats) -> float:
    """Share of vehicle frames lost on the way, from sequence gaps (%)."""
    expected = stats.messages + stats.seq_lost
    return 100.0 * stats.seq_lost / expected if expected else 0.0
