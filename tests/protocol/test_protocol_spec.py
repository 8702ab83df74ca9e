"""SPEC.md cannot drift from the code: its tables are read and checked against the codec."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import re

import pytest

from protocol import SENSOR_BY_LETTER, SENSORS, DecodeError, Message, decode, encode, link
from protocol.budget import report_budget
from protocol.codec import decode_general
from tests.protocol.spec_tables import Row, code, datagram, spec_text, table
from tests.protocol.strategies import MESSAGE_TYPES

VALID = table("vectors:valid")
INVALID = table("vectors:invalid")


def plain(message: Message) -> dict[str, object]:
    """The decoded message as the spec's JSON: non-null fields, vectors as lists, enums as values."""

    def convert(value: object) -> object:
        if isinstance(value, enum.Enum):
            return value.value
        if isinstance(value, tuple | list):
            return [convert(item) for item in value]
        if isinstance(value, dict):
            return {key: convert(item) for key, item in value.items() if item is not None}
        return value

    converted = convert(dataclasses.asdict(message))
    assert isinstance(converted, dict)
    return converted


def _row_id(row: Row) -> str:
    return f"line{row.line}"


@pytest.mark.parametrize("row", VALID, ids=_row_id)
def test_valid_vector_decodes_to_the_stated_fields(row: Row) -> None:
    data = datagram(row.cells[0])
    message = decode(data)
    assert type(message).__name__ == row.cells[1]
    assert plain(message) == json.loads(code(row.cells[2]))
    assert decode_general(data) == message


@pytest.mark.parametrize("row", VALID, ids=_row_id)
def test_valid_vector_re_encodes_to_an_equal_message(row: Row) -> None:
    data = datagram(row.cells[0])
    message = decode(data)
    again = encode(message)
    assert decode(again) == message
    assert len(again) <= len(data)


@pytest.mark.parametrize("row", INVALID, ids=_row_id)
def test_invalid_vector_raises_the_stated_error(row: Row) -> None:
    data = datagram(row.cells[0])
    expected = code(row.cells[1])
    for decoder in (decode, decode_general):
        with pytest.raises(DecodeError) as caught:
            decoder(data)
        assert expected in str(caught.value), f"{data!r}: {caught.value}"


def test_vectors_include_every_dissertation_example_and_every_kind() -> None:
    valid = {datagram(row.cells[0]) for row in VALID}
    for example in (
        b"ST10.2/8.3/20.8:R0.1/2.212/-3.001",
        b"SG10.2/3.51/18.055:A0.1/-0.3/-0.8:P70.2321/50.23012/801.32",
        b"N",
        b"OK",
        b"L",
        b"M51.234/50/49.5/50.0001",
    ):
        assert example in valid
    kinds = {row.cells[1] for row in VALID}
    assert kinds == {type_.__name__ for type_ in MESSAGE_TYPES}
    invalid_first_bytes = {datagram(row.cells[0])[:1] for row in INVALID}
    assert {b"S", b"M", b"N", b"O", b"L", b"D", b""} <= invalid_first_bytes
    assert len(VALID) >= 30 and len(INVALID) >= 80


def _numbers(text: str) -> list[float]:
    return [float(item) for item in re.findall(r"-?[0-9]+(?:\.[0-9]+)?", text)]


def _per_value(cell: str, arity: int) -> list[list[float]]:
    parts = [part.strip() for part in cell.split(";")]
    items = [_numbers(part.replace("..", " ")) for part in parts]
    return items * arity if len(items) == 1 else items


def test_sensor_table_matches_the_codec_table() -> None:
    rows = table("sensors")
    assert [code(row.cells[0]) for row in rows] == [spec.letter for spec in SENSORS]
    for row in rows:
        spec = SENSOR_BY_LETTER[code(row.cells[0])]
        arity_text = row.cells[2].split(":")[0]
        assert tuple(int(n) for n in re.findall(r"[0-9]", arity_text)) == spec.arities
        arity = max(spec.arities)
        assert [tuple(pair) for pair in _per_value(row.cells[5], arity)] == list(spec.bounds[:arity])
        resolutions = [values[0] for values in _per_value(row.cells[6], arity)]
        assert resolutions == list(spec.resolution[:arity])


def _quantity(cell: str) -> float:
    return float(cell.split()[0])


def test_timings_table_matches_protocol_link() -> None:
    rows = table("timings")
    assert len(rows) == 7
    for row in rows:
        assert getattr(link, code(row.cells[2])) == _quantity(row.cells[1]), row.cells


def test_byte_budget_fields_match_the_computation() -> None:
    rows = table("budget:fields")
    fields = report_budget().fields
    assert [code(row.cells[0]) for row in rows] == [field.letter for field in fields]
    for row, field in zip(rows, fields, strict=True):
        assert code(row.cells[1]) == field.text
        assert int(row.cells[2]) == field.size_bytes == len(field.text)


def test_byte_budget_reports_match_the_computation() -> None:
    rows = table("budget:reports")
    assert len(rows) == 6
    for row in rows:
        letters = row.cells[2]
        missing = "".join(spec.letter for spec in SENSORS if spec.letter not in letters.upper())
        budget = report_budget(row.cells[1] == "yes", gps_altitude="p" not in letters, without=missing)
        assert int(row.cells[3]) == budget.size_bytes, row.cells


def test_budget_conclusions_in_the_text_hold() -> None:
    assert report_budget().size_bytes > 180
    assert report_budget(gps_altitude=False).size_bytes > 180
    assert report_budget(without="P").size_bytes <= 180 < report_budget(gps_altitude=False).size_bytes
    assert report_budget(without="PB").size_bytes <= 160 < report_budget(without="P").size_bytes
    assert report_budget(version2=False).size_bytes <= 180
    assert report_budget(version2=False, gps_altitude=False).size_bytes <= 160


def _motors() -> dict[str, list[tuple[str, float, int]]]:
    layout: dict[str, list[tuple[str, float, int]]] = {}
    for row in table("motors"):
        airframe, label, angle, spin = row.cells
        layout.setdefault(airframe, []).append((label, float(angle), 1 if spin == "cw" else -1))
    return layout


def _reading_order(motor: tuple[str, float, int]) -> tuple[float, float]:
    """Front to back (forward component descending), then left to right."""
    angle = math.radians(motor[1])
    return (-round(math.cos(angle), 9), math.sin(angle))


def test_motor_table_is_balanced_alternating_and_in_reading_order() -> None:
    layout = _motors()
    assert {name: len(motors) for name, motors in layout.items()} == {"quad": 4, "hexa": 6, "octo": 8}
    for motors in layout.values():
        labels = [label for label, _, _ in motors]
        assert labels == [chr(ord("A") + i) for i in range(len(motors))]
        reading = sorted(motors, key=_reading_order)
        assert [m[0] for m in reading] == labels
        around = [spin for _, _, spin in sorted(motors, key=lambda m: m[1] % 360)]
        assert all(a == -b for a, b in zip(around, around[1:] + around[:1], strict=True))
        assert abs(sum(math.cos(math.radians(a)) for _, a, _ in motors)) < 1e-9
        assert abs(sum(math.sin(math.radians(a)) for _, a, _ in motors)) < 1e-9


def test_quad_mixer_table_follows_from_the_motor_table_and_the_mixer_rule() -> None:
    sign = {"+": 1, "−": -1}
    quad = {label: (angle, spin) for label, angle, spin in _motors()["quad"]}
    rows = table("mixer:quad")
    assert [row.cells[0] for row in rows] == ["A", "B", "C", "D"]
    for row in rows:
        angle, spin = quad[row.cells[0]]
        phi = math.radians(angle)
        expected = (spin, math.copysign(1, math.cos(phi)), math.copysign(1, -math.sin(phi)), 1)
        assert tuple(sign[cell] for cell in row.cells[1:]) == expected


def test_spec_cites_only_sections_it_has() -> None:
    text = spec_text()
    headings = set(re.findall(r"^#{2,3} ([0-9]+(?:\.[0-9]+)?)\.", text, flags=re.MULTILINE))
    numbered = set(re.findall(r"^([0-9]+\.[0-9]+(?:\.[0-9]+)?)\. ", text, flags=re.MULTILINE))
    dissertation = {"6.1.1"}
    cited = set(re.findall(r"§([0-9]+(?:\.[0-9]+)*)", text)) - dissertation
    assert len(cited) > 20
    assert cited <= headings | numbered, sorted(cited - headings - numbered)
