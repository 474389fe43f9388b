"""Link health: heartbeat age, message rates, sequence loss, bytes/s, and lost/recovered events.

No I/O and no clock: times are the caller's in seconds (monotonic when live, the log's clock when
replaying). LinkStats is a mutable record updated in place once per message (see gcs.model for why the
state is mutable). Only valid, decoded messages from the vehicle count as activity; corrupt frames
and unknown message ids are counted apart and never refresh the link.
"""

from dataclasses import dataclass, field

from sitl.mav.protocol import HEARTBEAT_TIMEOUT_S

SIGNATURE_DROP_REASON = "Invalid signature"
"""pymavlink's reason for a frame its signature check dropped."""
MAVLINK2_MAGIC = 0xFD
MAVLINK2_SIGNED_FLAG = 0x01
"""incompat_flags bit of a signed MAVLink 2 frame (byte 2 of the frame)."""
RATE_WINDOW_S = 1.0
"""Rates are counts over windows of at least this length (s)."""


@dataclass(slots=True)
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
    signed: int = 0
    """Valid messages that carried a signature checked against our key (--signing-key)."""
    unsigned_dropped: int = 0
    """Frames dropped by our signature check because they were not signed (MAVLink 1 included)."""
    bad_signature_dropped: int = 0
    """Frames dropped by our signature check: signed with another key, changed, replayed or stale."""
    vehicle_dropped: int | None = None
    """Frames the vehicle says it dropped (SYS_STATUS.errors_comm: bad CRC or signature), None unknown."""
    lost: bool = False
    lost_events: int = 0
    recoveries: int = 0
    last_seq: dict[tuple[int, int], int] = field(default_factory=dict)
    """(system, component) -> sequence number of its last frame."""
    counts: dict[str, int] = field(default_factory=dict)
    window_start_s: float | None = None
    window_counts: dict[str, int] = field(default_factory=dict)
    window_bytes: int = 0
    rates_hz: dict[str, float] = field(default_factory=dict)
    """Replaced (not changed) when a window closes, so a reference to it stays a consistent picture."""
    bytes_per_s: float = 0.0


def count_message(stats: LinkStats, msg_type: str, source: tuple[int, int], seq: int, size_bytes: int,
                  now_s: float) -> None:
    """Count one valid message from the vehicle (source = (system, component))."""
    last = stats.last_seq.get(source)
    if last is not None:
        stats.seq_lost += (seq - last - 1) % 256
    stats.last_seq[source] = seq
    counts = stats.counts
    counts[msg_type] = counts.get(msg_type, 0) + 1
    window = stats.window_counts
    window[msg_type] = window.get(msg_type, 0) + 1
    stats.messages += 1
    stats.bytes += size_bytes
    stats.window_bytes += size_bytes
    start_s, last_s = stats.window_start_s, stats.last_heartbeat_s
    if start_s is None or now_s - start_s >= RATE_WINDOW_S or \
            (not stats.lost and last_s is not None and now_s - last_s > HEARTBEAT_TIMEOUT_S):
        tick(stats, now_s)  # only when it has something to do: a message is counted in about 1 us


def count_bad_frame(stats: LinkStats, reason: str, frame: bytes) -> None:
    """A frame that did not decode: a signature-check drop (unsigned or badly signed) or garbage."""
    if reason != SIGNATURE_DROP_REASON:
        stats.bad_frames += 1
    elif len(frame) > 2 and frame[0] == MAVLINK2_MAGIC and frame[2] & MAVLINK2_SIGNED_FLAG:
        stats.bad_signature_dropped += 1
    else:
        stats.unsigned_dropped += 1


def count_heartbeat(stats: LinkStats, now_s: float) -> None:
    """A vehicle heartbeat: the link is alive (again)."""
    if stats.lost:
        stats.recoveries += 1
        stats.lost = False
    if stats.first_heartbeat_s is None:
        stats.first_heartbeat_s = now_s
    stats.heartbeats += 1
    stats.last_heartbeat_s = now_s


def heartbeat_age_s(stats: LinkStats, now_s: float) -> float | None:
    """Seconds since the last vehicle heartbeat, or None before the first."""
    return None if stats.last_heartbeat_s is None else max(0.0, now_s - stats.last_heartbeat_s)


def tick(stats: LinkStats, now_s: float) -> None:
    """Advance time: close a rate window when due, and declare the link lost after the timeout.

    A link declared lost forgets its sequence numbers, so a restarted vehicle's fresh count is no loss.
    """
    if stats.window_start_s is None:
        stats.window_start_s = now_s
    elapsed_s = now_s - stats.window_start_s
    if elapsed_s >= RATE_WINDOW_S:
        stats.rates_hz = {name: n / elapsed_s for name, n in stats.window_counts.items()}
        stats.bytes_per_s = stats.window_bytes / elapsed_s
        stats.window_start_s, stats.window_counts, stats.window_bytes = now_s, {}, 0
    last_s = stats.last_heartbeat_s
    if not stats.lost and last_s is not None and now_s - last_s > HEARTBEAT_TIMEOUT_S:
        stats.lost = True
        stats.lost_events += 1
        stats.last_seq = {}


def total_rate_hz(stats: LinkStats) -> float:
    """All vehicle messages per second over the last window."""
    return sum(stats.rates_hz.values())


def loss_percent(stats: LinkStats) -> float:
    """Share of vehicle frames lost on the way, from sequence gaps (%)."""
    expected = stats.messages + stats.seq_lost
    return 100.0 * stats.seq_lost / expected if expected else 0.0
