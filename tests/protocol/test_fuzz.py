"""The fuzz target of the C report parser: its oracle on the seed corpus, and a short run."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from protocol.errors import DecodeError
from protocol.fuzz import Mismatch, check, seeds

CORPUS = Path(__file__).parent / "fuzz_corpus"
DICTIONARY = Path(__file__).parent / "fuzz.dict"
RUN_S = 10


def test_the_seed_corpus_is_the_one_written() -> None:
    assert {path.name: path.read_bytes() for path in CORPUS.iterdir()} == seeds()


@pytest.mark.parametrize("name", sorted(seeds()))
def test_the_c_parser_agrees_with_the_reference_on_every_seed(name: str) -> None:
    check(seeds()[name])


def test_the_oracle_catches_a_parser_that_reads_a_refused_datagram(monkeypatch: pytest.MonkeyPatch) -> None:
    import protocol.fuzz as fuzz

    def refuse(data: bytes) -> object:
        raise DecodeError("refused")

    monkeypatch.setattr(fuzz, "decode_general", refuse)
    with pytest.raises(Mismatch):
        check(seeds()["s_all"])


@pytest.mark.skipif(importlib.util.find_spec("atheris") is None, reason="atheris is not installed")
def test_a_short_coverage_guided_run_finds_no_mismatch(tmp_path: Path) -> None:
    root = Path(__file__).parents[2]
    run = subprocess.run(
        [sys.executable, "-m", "protocol.fuzz", str(tmp_path), str(CORPUS), f"-dict={DICTIONARY}",
         f"-max_total_time={RUN_S}", "-print_final_stats=1"],
        cwd=root, env={**os.environ, "PYTHONPATH": str(root)}, capture_output=True, text=True,
        timeout=RUN_S + 60)
    assert run.returncode == 0, run.stderr[-4000:]
    assert "Done" in run.stderr and any(tmp_path.iterdir())
