"""pymavlink as the reference of gcs.fastwire's tlog path: the same records of a tlog, message for message.

The reference is gcs.tlog.read_tlog with every frame decoded by pymavlink's MAVLink.decode (no
decode_types), so a corrupted frame of any type is pymavlink's BAD_DATA there.
"""

from collections import Counter
from pathlib import Path
import struct

from gcs.fastwire import read_tlog_fast
from gcs.model import USED_TYPES
from gcs.tlog import HeaderOnly, read_tlog


def same_value(ours, theirs) -> bool:
    """Equal and of the same type, arrays element by element (a FastMessage's are tuples where
    pymavlink gives lists), floats bit for bit (NaN included)."""
    if isinstance(theirs, list):
        return isinstance(ours, (list, tuple)) and len(ours) == len(theirs) and all(map(same_value, ours, theirs))
    if isinstance(theirs, float):
        return type(ours) is float and struct.pack("<d", ours) == struct.pack("<d", theirs)
    return type(ours) is type(theirs) and ours == theirs


def header(msg) -> tuple:
    return (msg.get_type(), msg.get_msgId(), msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq(),
            bytes(msg.get_msgbuf()), msg.get_signed())


def assert_same_records(path, decode_types=USED_TYPES) -> Counter:
    """Every record of the log through gcs.fastwire and through pymavlink: the same time, type,
    header and field values (of every field fastwire decodes; all of them for the messages it hands
    to pymavlink). Returns how many of each kind it saw ("fast TYPE", "header only", "pymavlink TYPE")."""
    ours, theirs = list(read_tlog_fast(str(path), decode_types)), list(read_tlog(str(path)))
    assert len(ours) == len(theirs)
    kinds: Counter = Counter()
    for index, ((our_s, our_msg), (their_s, their_msg)) in enumerate(zip(ours, theirs)):
        where = f"record {index} ({their_msg.get_type()})"
        assert our_s == their_s, where
        assert our_msg.get_type() == their_msg.get_type(), where
        if their_msg.get_type() == "BAD_DATA":
            assert (our_msg.reason, bytes(our_msg.data)) == (their_msg.reason, bytes(their_msg.data)), where
            kinds["pymavlink BAD_DATA"] += 1
            continue
        assert header(our_msg) == header(their_msg), where
        if isinstance(our_msg, tuple):
            for name, value in our_msg.fields().items():
                theirs_value = getattr(their_msg, name)
                assert same_value(value, theirs_value), f"{where}.{name}: {value} != {theirs_value}"
            kinds[f"fast {our_msg.get_type()}"] += 1
        elif isinstance(our_msg, HeaderOnly):
            assert our_msg.get_type() not in decode_types, where
            kinds["header only"] += 1
        else:
            ours_dict, theirs_dict = our_msg.to_dict(), their_msg.to_dict()
            assert ours_dict.keys() == theirs_dict.keys(), where
            assert all(same_value(ours_dict[k], theirs_dict[k]) for k in theirs_dict), where
            kinds[f"pymavlink {our_msg.get_type()}"] += 1
    return kinds


def pymavlink_everything(path, decode_types):
    """A ReplaySource reader with every frame decoded by pymavlink (the reference replay)."""
    return read_tlog(path)


def replay_summary(path, reader, summary_path) -> str:
    """The text of the headless summary of a whole replay of path through reader, as gcs-monitor
    --replay path --summary-json writes it."""
    from gcs.runner import Monitor, RunOptions, run_headless
    from gcs.sources import ReplaySource
    source = ReplaySource(str(path), speed=None, reader=reader)
    monitor = Monitor(source, RunOptions(title="replay", connect=str(path), headless=True, replay=True,
                                         summary_path=str(summary_path)))
    run_headless(monitor)
    source.close()
    return Path(summary_path).read_text()
