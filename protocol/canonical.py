"""Canonical datagrams decoded in a few calls: sensor reports and motor commands in the encoder's order.

Where the install built it, a canonical report is read by the C parser (``protocol/_speedups.c``,
:func:`report_parser`) to its values, and its :class:`SensorReport` is built from them here
(:func:`compiled_report_decoder`). The Python path below decodes the same reports, and is the
reference the tests hold the parser to.

A datagram the encoder could have written (fields in the canonical order) is recognised by its
*skeleton*: the datagram with every digit, '.' and '-' deleted, e.g. ``Sq:e/:b:G//:T//:R//``.
Each canonical skeleton gets, on first sight, a small decoder generated for it (as
:mod:`dataclasses` generates ``__init__``): straight-line code that unpacks the tokens, checks
every bound with constant comparisons and fills the frozen message's slots. The skeleton fixes
the letters and separators but not what lies between them, so two checks restore the full
grammar of SPEC.md §2 before any value is used:

* **adjacency** — the datagram with every digit turned into '0', every letter, '/' and '.'
  turned into '_' (the leading 'S' into '0') and every ':' and '-' deleted must parse as a Python
  number with digit-group underscores, which holds exactly when each of those marks has a digit
  on both sides. That rejects ``.5``, ``5.``, ``-.5``, an empty number and a letter that does not
  start its field;
* **values** — with letters turned into spaces and ':' into '/', every token must parse with
  ``int()`` (the ``q``, ``e`` and ``b`` fields) or ``float()`` (sensor values). Past the two
  checks above only ``-?DIGIT+("." DIGIT+)?`` reaches them; ``int()`` still refuses a '.',
  a negative integer fails its bound, and a zero is checked for a '-' ("-0").

A valid report in another field order is sorted into the canonical order and decoded the same
way (:func:`decode_report_reordered`). Anything the fast path does not accept returns ``None``
and goes to the general path, which names the error (or accepts what the fast path does not
handle). The tests run both paths on the same fuzzed datagrams and require equal results.
"""

from __future__ import annotations

import functools
import importlib
import re
from collections.abc import Callable
from types import ModuleType
from typing import Any, cast

from protocol.limits import (
    MAX_BATTERY_PCT,
    MAX_DATAGRAM_BYTES,
    MAX_HELD_MS,
    MAX_MOTOR_PCT,
    MAX_SEQ,
    MOTOR_COUNTS,
)
from protocol.messages import Echo, MotorCommand, SensorReport
from protocol.sensors import SENSORS

ReportDecoder = Callable[[list[bytes]], SensorReport | None]


class _ReportDraft:
    """Same slots as :class:`SensorReport`, not frozen: filled, then given its real class.

    Setting nine slots through a frozen dataclass's ``__init__`` (``object.__setattr__`` per
    field) costs several times more than plain attribute stores; assigning ``__class__``
    between two classes with identical slots is ordinary Python and yields a true, frozen
    ``SensorReport``.
    """

    __slots__ = SensorReport.__slots__


class _EchoDraft:
    __slots__ = Echo.__slots__


class _MotorDraft:
    __slots__ = MotorCommand.__slots__
    motors_pct: tuple[float, ...]
    seq: int | None


_NUMBER_BYTES = b"0123456789.-"
_FIELD_LETTERS = bytes(ord(spec.letter) for spec in SENSORS) + b"qeb"
#: The fields before the sensors, in canonical order: (letter, value names, value maxima).
_META_FIELDS = (
    ("q", ("seq",), (MAX_SEQ,)),
    ("e", ("echo_seq", "echo_held_ms"), (MAX_SEQ, MAX_HELD_MS)),
    ("b", ("battery_pct",), (MAX_BATTERY_PCT,)),
)


def _table(mapping: dict[bytes, bytes]) -> bytes:
    table = bytearray(range(256))
    for sources, target in mapping.items():
        for byte in sources:
            table[byte] = target[0]
    return bytes(table)


_VALUES = _table({b"S" + _FIELD_LETTERS: b" ", b":": b"/"})
_ADJACENCY = _table({_FIELD_LETTERS + b"/.": b"_", b"S0123456789": b"0"})
_ADJACENCY_DELETE = b":-"

#: A canonical skeleton's parts, each with its rank in the canonical order.
_PARTS: dict[bytes, tuple[int, str, int]] = {
    **{
        (letter + "/" * (len(names) - 1)).encode("ascii"): (rank, letter, len(names))
        for rank, (letter, names, _) in enumerate(_META_FIELDS)
    },
    **{
        (spec.letter + "/" * (arity - 1)).encode("ascii"): (len(_META_FIELDS) + rank, spec.letter, arity)
        for rank, spec in enumerate(SENSORS)
        for arity in spec.arities
    },
}
#: The rank of each field letter in the canonical order, for reordering a report's fields.
_RANK = {part[:1]: rank for part, (rank, _, _) in _PARTS.items()}
_SPEC_BY_LETTER = {spec.letter: spec for spec in SENSORS}
#: Decoders of the canonical skeletons met so far (at most one per skeleton, 760 in all).
_DECODERS: dict[bytes, ReportDecoder] = {}
#: Skeletons found not canonical, remembered (up to a bound) so they are judged only once.
_REFUSED: set[bytes] = set()
_REFUSED_LIMIT = 4096


def decode_report_fast(data: bytes) -> SensorReport | None:
    """Decode a canonical sensor report, or return ``None`` to leave ``data`` to the general path."""
    skeleton = data.translate(None, _NUMBER_BYTES)
    decoder = _DECODERS.get(skeleton) or _decoder_for(skeleton)
    if decoder is None:
        return None
    try:
        float(data.translate(_ADJACENCY, _ADJACENCY_DELETE))
        return decoder(data.translate(_VALUES).split(b"/"))
    except ValueError:
        return None


def decode_report_reordered(data: bytes) -> SensorReport | None:
    """Decode a valid report whose fields are not in canonical order by sorting them first.

    Each field stands alone, so the order carries no meaning; a report that still fails (a
    repeated or unknown letter, a malformed field) returns ``None`` for the general path.
    """
    parts = data[1:].split(b":")
    ordered = sorted(parts, key=lambda part: _RANK.get(part[:1], len(_RANK)))
    if ordered == parts:
        return None
    return decode_report_fast(b"S" + b":".join(ordered))


def _decoder_for(skeleton: bytes) -> ReportDecoder | None:
    """Generate (once) the decoder of a canonical skeleton; ``None`` for any other skeleton."""
    if skeleton in _REFUSED or skeleton[:1] != b"S":
        return None
    parts = [_PARTS.get(part) for part in skeleton[1:].split(b":")]
    fields = [part for part in parts if part is not None]
    ranks = [rank for rank, _, _ in fields]
    if len(fields) != len(parts) or ranks != sorted(set(ranks)) or ranks[-1] < len(_META_FIELDS):
        if len(_REFUSED) < _REFUSED_LIMIT:
            _REFUSED.add(skeleton)
        return None
    decoder = _generate([(letter, arity) for _, letter, arity in fields])
    _DECODERS[skeleton] = decoder
    return decoder


def _generate(fields: list[tuple[str, int]]) -> ReportDecoder:
    ints: list[str] = []
    floats: list[str] = []
    checks: list[str] = []
    values: dict[str, str] = {}
    for letter, meta_names, maxima in _META_FIELDS:
        if any(letter == field for field, _ in fields):
            for name, top in zip(meta_names, maxima, strict=True):
                # int() reads "-0" as 0: a zero is checked for a sign in its token.
                checks.append(f'0 <= {name} <= {top} and ({name} or b"-" not in tokens[{len(ints)}])')
                ints.append(name)
    values.update({name: name for name in ("seq", "battery_pct") if name in ints})
    if "echo_seq" in ints:
        values["echo"] = "echo"
    for letter, arity in fields:
        spec = _SPEC_BY_LETTER.get(letter)
        if spec is not None:
            names = [f"{letter}{index}" for index in range(arity)]
            floats.extend(names)
            bounds = zip(names, spec.bounds, strict=False)
            checks.extend(f"{low!r} <= {name} <= {high!r}" for name, (low, high) in bounds)
            values[spec.field] = names[0] if spec.arities == (1,) else "(" + ", ".join(names) + ",)"
    return _compile(ints, floats, checks, values)


def _compile(ints: list[str], floats: list[str], checks: list[str], values: dict[str, str]) -> ReportDecoder:
    lines = ["def decode(tokens):"]
    if ints:
        lines.append(f"    ({', '.join(ints)},) = map(int, tokens[:{len(ints)}])")
    lines.append(f"    ({', '.join(floats)},) = map(float, tokens[{len(ints)}:])")
    lines.append(f"    if not ({' and '.join(checks)}):")
    lines.append("        return None")
    if "echo_seq" in ints:
        lines.append("    echo = new(EchoDraft)")
        lines.append("    echo.command_seq = echo_seq")
        lines.append("    echo.held_ms = echo_held_ms")
        lines.append("    echo.__class__ = Echo")
    lines.append("    report = new(ReportDraft)")
    lines.extend(f"    report.{name} = {values.get(name, 'None')}" for name in SensorReport.__slots__)
    lines.append("    report.__class__ = SensorReport")
    lines.append("    return report")
    namespace: dict[str, object] = {
        "new": object.__new__, "SensorReport": SensorReport, "ReportDraft": _ReportDraft,
        "Echo": Echo, "EchoDraft": _EchoDraft,
    }
    # The source holds names and constants of this package only, never bytes from a peer.
    exec("\n".join(lines), namespace)
    return cast(ReportDecoder, namespace["decode"])


_MOTOR = rb"([0-9]{1,3}(?:\.[0-9]{1,4})?)"
#: One pattern per motor count, found by the number of '/' (count - 1).
_MOTOR_RE_BY_SLASHES = {
    count - 1: re.compile(rb"M" + rb"/".join([_MOTOR] * count) + rb"(?::q([0-9]+))?\Z")
    for count in MOTOR_COUNTS
}


def decode_motors_fast(data: bytes) -> MotorCommand | None:
    """Decode a valid motor command, or return ``None`` to leave ``data`` to the general path."""
    pattern = _MOTOR_RE_BY_SLASHES.get(data.count(b"/"))
    match = pattern.match(data) if pattern is not None else None
    if match is None:
        return None
    *raw, seq_raw = match.groups()
    motors = tuple(map(float, raw))
    if max(motors) > MAX_MOTOR_PCT:
        return None
    seq = None
    if seq_raw is not None:
        seq = int(seq_raw)
        if seq > MAX_SEQ:
            return None
    command: Any = _MotorDraft()
    command.motors_pct = motors
    command.seq = seq
    command.__class__ = MotorCommand
    return cast(MotorCommand, command)


@functools.cache
def report_parser() -> ModuleType | None:
    """``protocol._speedups`` (the C report parser) configured with this package's sensor table and
    limits, or ``None`` where the install could not build it (no C compiler)."""
    if tuple(spec.field for spec in SENSORS) != _SENSOR_FIELDS:
        return None  # _report_of writes these fields
    try:
        module = importlib.import_module("protocol._speedups")
    except ImportError:
        return None
    table = tuple((spec.letter, spec.arities, spec.bounds, spec.arities == (1,)) for spec in SENSORS)
    module.configure(table, (MAX_DATAGRAM_BYTES, MAX_SEQ, MAX_HELD_MS, MAX_BATTERY_PCT))
    return module


#: The sensor fields in the table's order, as :func:`_report_of` writes them.
_SENSOR_FIELDS = ("gyro_rad_s", "accel_m_s2", "baro_atm", "gps", "position_m", "rotation_rad")


def _report_of(values: tuple[Any, ...]) -> SensorReport:
    """The :class:`SensorReport` of the C parser's ``report_values`` (see :class:`_ReportDraft`)."""
    seq, echo_seq, held_ms, battery_pct, gyro, accel, baro, gps, position, rotation = values
    report: Any = _new(_ReportDraft)
    report.gyro_rad_s, report.accel_m_s2, report.baro_atm = gyro, accel, baro
    report.gps, report.position_m, report.rotation_rad = gps, position, rotation
    report.seq, report.battery_pct, report.echo = seq, battery_pct, None
    if echo_seq is not None:
        echo: Any = _new(_EchoDraft)
        echo.command_seq, echo.held_ms = echo_seq, held_ms
        echo.__class__ = Echo
        report.echo = echo
    report.__class__ = SensorReport
    return cast(SensorReport, report)


_new = object.__new__


def compiled_report_decoder() -> Callable[[bytes], SensorReport | None] | None:
    """The report of a canonical datagram from the C parser's numbers (``protocol/_speedups.c``),
    None for anything else; ``None`` where the parser was not built: the Python paths then decode
    the same reports, slower."""
    module = report_parser()
    if module is None:
        return None
    values_of = module.report_values

    def decode(data: bytes) -> SensorReport | None:
        values = values_of(data)
        return _report_of(values) if values is not None else None

    return decode


#: ``(motors, seqs, rows, columns, tie_margin)``: C-contiguous float64 and int64 buffers.
MotorRowsEncoder = Callable[[Any, Any, int, int, float], list[bytes | None]]


@functools.cache
def compiled_motor_encoder() -> MotorRowsEncoder | None:
    """``encode(motors, seqs, rows, columns, tie_margin)``: the motor command ``M…[:q<seq>]`` of
    every row of ``motors`` (percent, rows × columns float64), ``seqs`` (int64, −1: none); ``None``
    for a row with a value outside [0, 100] or within ``tie_margin`` of a rounding tie at four
    decimals, or a sequence number the wire cannot carry — the caller encodes those with the codec.
    ``None`` where the install could not build ``protocol/_motors.c``."""
    try:
        module = importlib.import_module("protocol._motors")
    except ImportError:
        return None
    encode_motor_rows = cast(Callable[..., list[bytes | None]], module.encode_motor_rows)

    def encode(motors: Any, seqs: Any, rows: int, columns: int, tie_margin: float) -> list[bytes | None]:
        return encode_motor_rows(motors, seqs, rows, columns, tie_margin, MAX_SEQ)

    return encode
