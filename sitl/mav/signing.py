"""MAVLink 2 message signing for the vehicle, with pymavlink's implementation (its MAVLinkSigning
state, its sign_packet and check_signature; no HMAC written here).

One signing state per vehicle, shared by every link (as ArduPilot's GCS_Signing: one key in
storage, one stream table for all channels): every endpoint's encoder signs with it, and every
parser (one per UDP datagram, one per TCP client) checks against it. So a SETUP_SIGNING on any link
re-keys all of them, and a frame recorded on one link cannot be replayed on another: the stream
(link id, system, component) and its last timestamp are known to all links.

What is accepted once a key is set (https://mavlink.io/en/guide/message_signing.html):

- a frame signed with the key whose timestamp is newer than the last one of its stream;
- the first frame of a new stream when its timestamp is at most one minute behind the vehicle's;
- unsigned RADIO_STATUS (as ArduPilot and MAVProxy: a radio cannot sign).

Everything else is dropped before any handler sees it and counted by cause (`Drop`): unsigned
(MAVLink 1 included), bad signature (another key, a changed byte), replayed (timestamp not newer than
its stream's), stale (a new stream more than a minute old). pymavlink records a stream's
timestamp before it compares the signature; `SigningParser.check_signature` puts it back when the
signature is wrong, so a forged frame can neither lock a stream out nor grow the table.

Who may set the key (the guide: "over a secure link", USB on PX4 and ArduPilot): an unsigned
SETUP_SIGNING only on a secure link (the TCP server, the SITL's wired port) unless the operator
chose `--signing-setup any`; one signed with the current key on any link (rotation, or the
all-zero key to switch off); never while armed. A refused one is counted (`Drop.INSECURE_SETUP`).

A fleet (`sitl-quad --count`, `FleetSigning`) has one key for all its vehicles and one signing
state per (vehicle, link): each vehicle's own state signs what it sends (its own timestamp, its
drop counters, the stream table of its API port), and each network's shared ground-station socket
has its verifier (`FleetSigning.network`): every frame arriving there is checked once, against the
stream table of that network's senders (link id, system, component), and then handed to the
vehicles it is for; a frame it drops is counted by each of them (`SigningParser.parse_char` marks
the BAD_DATA with its cause, `Signing.record`). A SETUP_SIGNING accepted by one vehicle sets the
key of the whole fleet.

Timestamps are in 10 us units since 2015-01-01 UTC. The vehicle's own starts at the larger of the
wall clock and the stored one, follows the wall clock (`tick`), goes one up per frame sent and up to
any newer timestamp accepted (pymavlink). The key, that timestamp and the streams' timestamps are
kept in the store file (`--signing-store`): written at once on SETUP_SIGNING, every SAVE_INTERVAL_S
of wall time while signing, and on exit.
"""

from __future__ import annotations

import enum
import json
import logging
import os
import struct
import time
from collections import Counter
from pathlib import Path
from typing import Callable, NamedTuple

from sitl.mav.mavlink import mavlink
from sitl.mav.protocol import SIGNING_KEY_BYTES as KEY_BYTES
from sitl.mav.protocol import signing_key_from_text as key_from_text

__all__ = ["Drop", "FleetSigning", "SetupPolicy", "Signing", "SigningParser", "Store", "Stored", "key_from_text"]

log = logging.getLogger(__name__)
logging.getLogger(mavlink.__name__).setLevel(logging.WARNING)
"""pymavlink logs every rejected signature and every new stream at INFO: a flood of unsigned frames
must not become a flood of log lines (the drops are counted here, and the first of each cause logged)."""

EPOCH_2015_UNIX_S = 1420070400
"""The signing epoch, 2015-01-01 00:00:00 UTC, in Unix seconds."""
TICKS_PER_S = 100_000
"""Signing timestamps count 10 us ticks."""
NEW_STREAM_MAX_AGE_TICKS = 60 * TICKS_PER_S
"""A new stream whose first timestamp is more than this behind ours is stale (the spec's minute)."""
SAVE_INTERVAL_S = 30.0
"""The timestamp is written to the store at least this often (s of wall time; the spec asks for
at least once a minute, ArduPilot writes every 30 s)."""
MAX_STORED_STREAMS = 256
"""Streams kept in the store (the newest); more are kept in memory."""
ACCEPTED_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
"""Message ids accepted unsigned while signing (ArduPilot's accept list, minus RADIO, which
common.xml does not have)."""
INVALID_SIGNATURE = "Invalid signature"
"""pymavlink's reason in the BAD_DATA placeholder of a dropped frame."""
FLEET_TICK_INTERVAL_S = 1.0
"""A fleet's vehicles' timestamps are brought up to the wall clock this often (s of wall time;
one vehicle does it every period): a thousand vehicles are not walked every period, and a
vehicle sending 1000 frames a second (10 ms of timestamp) stays ahead of the clock between."""


class Drop(enum.Enum):
    """Why a frame was dropped: by the signature check, or (INSECURE_SETUP) an unsigned
    SETUP_SIGNING from a link that may not set the key."""

    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"
    REPLAYED = "replayed"
    STALE = "stale"
    INSECURE_SETUP = "unsigned SETUP_SIGNING on an insecure link"


class SetupPolicy(enum.Enum):
    """Where an unsigned SETUP_SIGNING may set the key (`--signing-setup`)."""

    SECURE = "secure"
    """Only from a secure source (link.Endpoint.secure_source: a TCP client on this machine)."""
    ANY = "any"
    """On any link (a closed test network, as the operator decides)."""


def ticks_from_unix(unix_s: float) -> int:
    """A signing timestamp (10 us ticks since 2015) for a Unix time (s)."""
    return int((max(unix_s, EPOCH_2015_UNIX_S) - EPOCH_2015_UNIX_S) * TICKS_PER_S)


def frame_timestamp(msgbuf: bytes) -> int:
    """The 48-bit timestamp of a signed frame's signature block (little-endian, bytes -12..-7)."""
    low, high = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
    return low | (high << 32)


class Stored(NamedTuple):
    """What the store file holds: the key (None: signing off), our timestamp, and the last
    timestamp of each stream (link id, system, component)."""

    key: bytes | None
    timestamp: int
    streams: dict[tuple[int, int, int], int]


class Store:
    """The --signing-store file: JSON, written whole to a temporary file, then renamed over."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def load(self) -> Stored | None:
        """The stored state, None when the file does not exist; ValueError naming the file when it
        cannot be read or is not a signing store."""
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read {self.path}: {exc}") from None
        try:
            key = None if data["key"] is None else bytes.fromhex(data["key"])
            if key is not None and len(key) != KEY_BYTES:
                raise ValueError(f"the key is {len(key)} bytes, not {KEY_BYTES}")
            streams = {(int(s["link_id"]), int(s["system"]), int(s["component"])): int(s["timestamp"])
                       for s in data.get("streams", [])}
            return Stored(key, int(data["timestamp"]), streams)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{self.path} is not a signing store ({exc})") from None

    def save(self, stored: Stored) -> None:
        newest = sorted(stored.streams.items(), key=lambda item: -item[1])[:MAX_STORED_STREAMS]
        data = {"key": None if stored.key is None else stored.key.hex(), "timestamp": stored.timestamp,
                "streams": [{"link_id": k[0], "system": k[1], "component": k[2], "timestamp": ts}
                            for k, ts in newest]}
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        os.chmod(tmp, 0o600)
        os.replace(tmp, self.path)


class Signing:
    """The vehicle's signing: pymavlink's state shared by every encoder and parser, the drop
    counters, the store. `key` None and nothing stored: off (every frame accepted, nothing signed)
    until a SETUP_SIGNING. `clock` gives Unix seconds (the signing timestamps follow it)."""

    def __init__(self, key: bytes | None = None, store: Store | None = None,
                 clock: Callable[[], float] = time.time, link_id: int = 0,
                 setup: SetupPolicy = SetupPolicy.SECURE):
        self.setup = setup
        self.state = mavlink.MAVLinkSigning()
        self.state.link_id = link_id
        self.state.allow_unsigned_callback = self._allow_unsigned
        self.store = store
        self.clock = clock
        self.drops: Counter[Drop] = Counter()
        self._dropped = 0
        self.last_drop: tuple[Drop, int] | None = None
        """(cause, message id) of the last frame dropped."""
        self._logged: set[Drop] = set()
        self.fleet: FleetSigning | None = None
        """The fleet this vehicle's (or network's) state belongs to: a new key is the fleet's."""
        self._saved_at = clock()
        stored = store.load() if store is not None else None
        timestamp = ticks_from_unix(clock())
        if stored is not None:
            timestamp = max(timestamp, stored.timestamp)
            self.state.stream_timestamps.update(stored.streams)
            if key is None:
                key = stored.key
        self.state.timestamp = timestamp
        self._set(key)

    # ----- state -------------------------------------------------------------------------------------
    @property
    def enabled(self) -> bool:
        return self.state.secret_key is not None

    @property
    def dropped(self) -> int:
        """Frames dropped, all causes (the sum of drops, kept as it counts: read every period)."""
        return self._dropped

    def _set(self, key: bytes | None) -> None:
        self.state.secret_key = key
        self.state.sign_outgoing = key is not None

    def may_set_key(self, signed: bool, secure_link: bool) -> bool:
        """May a SETUP_SIGNING set the key? Signed with the current key (the parser checked it):
        yes; unsigned: only on a secure link or with SetupPolicy.ANY. A refusal is counted."""
        if (self.enabled and signed) or secure_link or self.setup is SetupPolicy.ANY:
            return True
        self._count(Drop.INSECURE_SETUP, mavlink.MAVLINK_MSG_ID_SETUP_SIGNING)
        return False

    def set_key(self, key: bytes, initial_timestamp: int) -> None:
        """SETUP_SIGNING: a new key (all zero with timestamp 0: signing off), our timestamp at least
        initial_timestamp; the stream table starts again when the key changed (it belonged to the
        old key). Saved at once. In a fleet, every vehicle and network takes the key (FleetSigning)."""
        if self.fleet is not None:
            self.fleet.set_key(key, initial_timestamp)
            return
        self.rekey(key, initial_timestamp)
        self.save()

    def rekey(self, key: bytes, initial_timestamp: int) -> None:
        """set_key's change of this state alone (not saved)."""
        off = not any(key) and initial_timestamp == 0
        if (None if off else bytes(key)) != self.state.secret_key:
            self.state.stream_timestamps.clear()  # a replay of the same key's frames stays a replay
        self.state.timestamp = max(self.state.timestamp, ticks_from_unix(self.clock()), int(initial_timestamp))
        self._set(None if off else bytes(key))

    def tick(self) -> None:
        """Once per period: our timestamp follows the wall clock; saved every SAVE_INTERVAL_S.
        Nothing while signing is off (set_key brings the timestamp up to the clock)."""
        if self.state.secret_key is None:
            return
        now = self.clock()
        self.state.timestamp = max(self.state.timestamp, ticks_from_unix(now))
        if self.enabled and now - self._saved_at >= SAVE_INTERVAL_S:
            self.save()

    def save(self) -> None:
        """Write the store (if any); an error is logged, never raised (the vehicle flies on)."""
        self._saved_at = self.clock()
        if self.store is None:
            return
        try:
            self.store.save(Stored(self.state.secret_key, self.state.timestamp, dict(self.state.stream_timestamps)))
        except OSError as exc:
            log.error("--signing-store %s: cannot write (%s); signing goes on", self.store.path, exc.strerror or exc)

    # ----- wiring ------------------------------------------------------------------------------------
    def parser(self) -> "SigningParser":
        return SigningParser(self)

    def attach(self, mav: mavlink.MAVLink) -> None:
        """Make an encoder sign with this state (when a key is set)."""
        mav.signing = self.state

    # ----- drops -------------------------------------------------------------------------------------
    def _allow_unsigned(self, mav: "SigningParser", msg_id: int) -> bool:
        """pymavlink's callback for every frame that failed the check (unsigned or badly signed)."""
        cause = mav.pending_drop or Drop.UNSIGNED
        mav.pending_drop = None
        if cause is Drop.UNSIGNED and msg_id in ACCEPTED_UNSIGNED:
            return True
        self._count(cause, msg_id)
        mav.dropped = (cause, msg_id)
        return False

    def record(self, cause: Drop, msg_id: int) -> None:
        """Count a drop without a log line: a frame a fleet network's verifier dropped, counted by
        each vehicle it was for (the verifier logged the first of each cause)."""
        self.drops[cause] += 1
        self._dropped += 1
        self.last_drop = (cause, msg_id)

    def _count(self, cause: Drop, msg_id: int) -> None:
        self.record(cause, msg_id)
        if cause not in self._logged:
            self._logged.add(cause)
            log.warning("signing: dropped a %s frame (message id %d); later ones are counted, not logged",
                        cause.value, msg_id)


class SigningParser(mavlink.MAVLink):
    """A robust parser checking signatures against the shared state; it tells the drop's cause."""

    def __init__(self, owner: Signing):
        super().__init__(None)
        self.robust_parsing = True
        self.signing = owner.state
        self.pending_drop: Drop | None = None
        self.dropped: tuple[Drop, int] | None = None
        """(cause, message id) of the frame just dropped, until parse_char marks its BAD_DATA."""

    def parse_char(self, c):
        """pymavlink's, and the BAD_DATA of a frame the signature check dropped carries its cause
        and message id as `signing_drop` (a fleet counts it on each vehicle the frame was for)."""
        m = super().parse_char(c)
        if m is not None and self.dropped is not None and getattr(m, "reason", "") == INVALID_SIGNATURE:
            m.signing_drop, self.dropped = self.dropped, None
        return m

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        streams = self.signing.stream_timestamps
        stream = (msgbuf[-13], srcSystem, srcComponent)
        before = streams.get(stream)
        if super().check_signature(msgbuf, srcSystem, srcComponent):
            return True
        timestamp = frame_timestamp(msgbuf)
        if before is not None and timestamp <= before:
            self.pending_drop = Drop.REPLAYED
        elif before is None and timestamp + NEW_STREAM_MAX_AGE_TICKS < self.signing.timestamp:
            self.pending_drop = Drop.STALE
        else:
            self.pending_drop = Drop.BAD_SIGNATURE
        if before is None:
            streams.pop(stream, None)  # pymavlink stored it before comparing the signature
        else:
            streams[stream] = before
        return False


class FleetSigning:
    """A fleet's signing (sitl-quad --count): one key, one store file, the SETUP_SIGNING policy;
    a Signing per vehicle (`vehicle()`) and a verifier per network socket (`network()`), all
    re-keyed together. The store keeps the key and the newest of the vehicles' timestamps; the
    stream tables start empty after a restart (the new-stream minute still bounds a replay)."""

    def __init__(self, key: bytes | None = None, store: Store | None = None,
                 clock: Callable[[], float] = time.time, setup: SetupPolicy = SetupPolicy.SECURE):
        self.store = store
        self.clock = clock
        self.setup = setup
        stored = store.load() if store is not None else None
        self.timestamp = ticks_from_unix(clock())
        if stored is not None:
            self.timestamp = max(self.timestamp, stored.timestamp)
            if key is None:
                key = stored.key
        self.key = key
        self.members: list[Signing] = []
        self._ticked_at = clock()
        self._saved_at = self._ticked_at

    @property
    def enabled(self) -> bool:
        return self.key is not None

    def _member(self) -> Signing:
        member = Signing(self.key, None, self.clock, setup=self.setup)
        member.state.timestamp = max(member.state.timestamp, self.timestamp)
        member.fleet = self
        self.members.append(member)
        return member

    def vehicle(self) -> Signing:
        """A vehicle's own state: signs its frames, checks its API port, counts its drops."""
        return self._member()

    def network(self) -> Signing:
        """A network socket's verifier: checks each frame arriving there once."""
        return self._member()

    def set_key(self, key: bytes, initial_timestamp: int) -> None:
        """SETUP_SIGNING accepted by one vehicle: every vehicle and network takes the key; saved."""
        for member in self.members:
            member.rekey(key, initial_timestamp)
        self.key = None if not any(key) and initial_timestamp == 0 else bytes(key)
        self.save()

    def tick(self) -> None:
        """Called every period: every FLEET_TICK_INTERVAL_S the members' timestamps follow the
        wall clock; saved every SAVE_INTERVAL_S. Nothing while signing is off."""
        if self.key is None:
            return
        now = self.clock()
        if now - self._ticked_at < FLEET_TICK_INTERVAL_S:
            return
        self._ticked_at = now
        ticks = ticks_from_unix(now)
        for member in self.members:
            if member.state.timestamp < ticks:
                member.state.timestamp = ticks
        if now - self._saved_at >= SAVE_INTERVAL_S:
            self.save()

    def save(self) -> None:
        """Write the store (if any): the key and the newest timestamp; an error is logged, never raised."""
        self._saved_at = self.clock()
        if self.store is None:
            return
        timestamp = max([self.timestamp] + [m.state.timestamp for m in self.members])
        try:
            self.store.save(Stored(self.key, timestamp, {}))
        except OSError as exc:
            log.error("--signing-store %s: cannot write (%s); signing goes on", self.store.path, exc.strerror or exc)
