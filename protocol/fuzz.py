"""A coverage-guided fuzz target of the C report parser (``protocol/_speedups.c``), with atheris.

Each input goes through the C parser (``parse_reports``, as the server's intake calls it) and
through the pure-Python reference decoder (:func:`protocol.codec.decode_general`); where the C
parser reads a report, the reference must decode the same datagram to a report with the very same
numbers (NaN where absent), and where the reference refuses it, the C parser must too. The C
parser may leave a valid report to Python (one not in canonical order): that is no finding.

Run: ``python -m protocol.fuzz [CORPUS_DIR ...] [libFuzzer flags]``, e.g. ``make fuzz`` (the seed
corpus is tests/protocol/fuzz_corpus/, new finds are written to the first directory). atheris
guides the run by the coverage of the Python decoders it instruments; with a clang build of the C
module (``-fsanitize=fuzzer-no-link``) the C code's own edges count too. ``--seeds DIR`` writes
the seed corpus again.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from protocol.canonical import report_parser
from protocol.codec import decode_general
from protocol.errors import DecodeError
from protocol.messages import SensorReport
from protocol.reportnumbers import NOT_A_REPORT, REPORT_WIDTH, numbers_of


class Mismatch(AssertionError):
    """The C parser and the reference decoder disagree on a datagram."""


def check(data: bytes) -> None:
    """Raise :class:`Mismatch` where the C parser's numbers are not the reference decoder's."""
    parser = report_parser()
    if parser is None:
        raise RuntimeError("protocol._speedups is not built (python setup.py build_ext --inplace)")
    numbers, masks = np.empty((1, REPORT_WIDTH)), np.empty(1, dtype=np.int64)
    parser.parse_reports([data], 0, numbers, masks)
    try:
        reference = decode_general(data)
    except DecodeError:
        reference = None
    if masks[0] == NOT_A_REPORT:
        return
    if type(reference) is not SensorReport:
        raise Mismatch(f"C read a report from {data!r}; the reference decodes {reference!r}")
    expected = np.empty(REPORT_WIDTH)
    mask = numbers_of(reference, expected)
    same = all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(numbers[0], expected, strict=True))
    if mask != masks[0] or not same:
        raise Mismatch(f"{data!r}: C {masks[0]} {numbers[0].tolist()}, reference {mask} {expected.tolist()}")


def seeds() -> dict[str, bytes]:
    """The seed corpus: every kind of datagram, valid and not, a name each."""
    valid = {
        "n1": b"N", "n2": b"N/2/quad/4", "n3": b"N/3/whatever", "ok": b"OK/2/7", "no": b"NO/full",
        "l": b"L", "lqb": b"Lq5:b12", "d": b"D", "dq": b"Dq9", "m4": b"M10/20.5/30/40:q3",
        "m8": b"M1/2/3/4/5/6/7/8", "s_gps2": b"SP1.5/2", "s_b": b"SB0.99", "s_hover": b"Sq1:T0/0.05/0:R0/0/0",
        "s_all": b"Sq12:e11/40:b77:G0.01/-0.02/0.03:A0/9.81/0:B0.99:P1/2/3:T0.5/1.98/-0.25:R0.1/0/-3.14",
        "s_order": b"SR0/0/0:T0/2/0:q1", "s_sensors": b"SG1/2/3:A4/5/6:B1.01:P8/9:T10/11/12:R0.3/0.2/0.1",
        "s_neg0": b"ST-0/0.000/007", "s_long": b"ST" + b"1" * 60 + b"/2/3",
    }
    invalid = {
        "x_empty_field": b"S", "x_dup": b"SB1:B2", "x_exp": b"SB1e5", "x_plus": b"SB+1", "x_dot": b"SB.5",
        "x_nan": b"SBnan", "x_inf": b"SB-inf", "x_trail": b"ST1/2/3:", "x_q_big": b"Sq4294967296:B1",
        "x_b_big": b"Sb101:B1", "x_held": b"Se1/60001:B1", "x_gps1": b"SP1", "x_space": b"SB 1",
        "x_n_case": b"n", "x_air": b"N/2/tri/3", "x_over": b"S" + b"B1" * 100, "x_nul": b"SB1\x00",
        "x_high": b"SB1\xff", "x_m3": b"M1/2/3", "x_m_over": b"M101/0/0/0",
    }
    return {**valid, **invalid}


def write_seeds(directory: Path) -> int:
    directory.mkdir(parents=True, exist_ok=True)
    for name, data in seeds().items():
        (directory / name).write_bytes(data)
    return len(seeds())


def main(argv: list[str]) -> int:
    if argv[:1] == ["--seeds"]:
        count = write_seeds(Path(argv[1]))
        sys.stderr.write(f"{count} seeds written to {argv[1]}\n")
        return 0
    import atheris

    atheris.instrument_all()
    atheris.Setup([sys.argv[0], *argv], check)
    atheris.Fuzz()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
