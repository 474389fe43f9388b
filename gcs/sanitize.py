"""Text from the wire made safe to show: the one function every vehicle-supplied string goes through.

Whatever is on the link controls the bytes of STATUSTEXT, parameter ids and the other char[] fields.
Shown raw, an ESC sequence would recolour or clear the terminal, an OSC sequence could retitle it or
write the clipboard, and binary text would reach the log as mojibake. safe_text() keeps printable
ASCII (space to '~') and writes everything else as a Python-style escape: ESC as the four characters
`\\x1b`, a byte 0xff as `\\xff`, a non-ASCII character given as str as `\\u00e9`; a backslash becomes
`\\\\`, so an escape in the output always stands for a byte the vehicle really sent.

The model stores only escaped text (gcs.model), so the screen, the event log and the summary never
see a raw byte. The screen also never parses vehicle text as rich markup: gcs.view builds rich Text
objects, so `[red]` in a STATUSTEXT is shown as the five characters `[red]`.
"""

PRINTABLE_LOW, PRINTABLE_HIGH = 0x20, 0x7E


def _escape(char: str) -> str:
    code = ord(char)
    if char == "\\":
        return "\\\\"
    if PRINTABLE_LOW <= code <= PRINTABLE_HIGH:
        return char
    if code <= 0xFF:
        return f"\\x{code:02x}"
    if code <= 0xFFFF:
        return f"\\u{code:04x}"
    return f"\\U{code:08x}"


def safe_text(value: str | bytes | bytearray) -> str:
    """value with every byte or character outside printable ASCII escaped (see the module docstring).

    bytes are a C string: they end at the first NUL, and each other byte stands for itself.
    """
    if isinstance(value, (bytes, bytearray)):
        value = bytes(value).split(b"\0", 1)[0].decode("latin-1")
    if value.isascii() and value.isprintable() and "\\" not in value:
        return value
    return "".join(map(_escape, value))


def wire_text(msg, field: str) -> str:
    """The char[] field of a pymavlink message, escaped, from its raw bytes when pymavlink kept them.

    pymavlink decodes char[] as ASCII with U+FFFD for other bytes and keeps the bytes as `_<field>_raw`;
    the bytes give the exact escape (`\\xff` rather than `\\ufffd`).
    """
    raw = getattr(msg, f"_{field}_raw", None)
    return safe_text(raw if isinstance(raw, (bytes, bytearray)) else str(getattr(msg, field)))
