"""The operator API's token: generated once into a .env file, kept there, read back as compose does."""

from __future__ import annotations

import stat
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import main
from app.settings import ServerSettings
from app.token_cli import TOKEN_VARIABLE, ensure_env_token, new_token, read_env_token, write_env_token

ROOT = Path(__file__).resolve().parents[2]


def test_a_new_token_is_random_and_one_the_server_accepts() -> None:
    first, second = new_token(), new_token()
    assert first != second
    assert ServerSettings(api_token=first).api_token == first


def test_the_token_is_written_once_to_a_file_only_its_owner_reads(tmp_path: Path) -> None:
    env = tmp_path / ".env"
    token, fresh = ensure_env_token(env)
    assert fresh and env.read_text() == f"{TOKEN_VARIABLE}={token}\n"
    assert stat.S_IMODE(env.stat().st_mode) == 0o600
    assert ensure_env_token(env) == (token, False)
    replaced, fresh = ensure_env_token(env, replace=True)
    assert fresh and replaced != token and read_env_token(env) == replaced


def test_the_other_lines_of_the_file_stay(tmp_path: Path) -> None:
    env = tmp_path / ".env"
    env.write_text("DUMBDRONE_DRONES=8\n# a comment\nDUMBDRONE_API_TOKEN=old-token-old-token\n")
    write_env_token(env, "new-token-new-token")
    assert env.read_text().splitlines() == ["DUMBDRONE_DRONES=8", "# a comment",
                                            "DUMBDRONE_API_TOKEN=new-token-new-token"]


@pytest.mark.parametrize("line", ["DUMBDRONE_API_TOKEN=abc", "export DUMBDRONE_API_TOKEN=abc",
                                  "DUMBDRONE_API_TOKEN = 'abc'", 'DUMBDRONE_API_TOKEN="abc"'])
def test_the_token_is_read_as_compose_writes_it(tmp_path: Path, line: str) -> None:
    env = tmp_path / ".env"
    env.write_text(f"OTHER=1\n{line}\n")
    assert read_env_token(env) == "abc"


def test_an_empty_or_missing_token_counts_as_none(tmp_path: Path) -> None:
    env = tmp_path / ".env"
    assert read_env_token(env) is None
    env.write_text("DUMBDRONE_API_TOKEN=\n")
    assert read_env_token(env) is None
    token, fresh = ensure_env_token(env)
    assert fresh and read_env_token(env) == token


def test_the_command_writes_then_keeps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    env = tmp_path / ".env"
    assert main(["token", "new", "--env", str(env)]) == 0
    assert "written to" in capsys.readouterr().err
    token = read_env_token(env)
    assert main(["token", "new", "--env", str(env)]) == 0
    assert "kept" in capsys.readouterr().err and read_env_token(env) == token
    assert main(["token", "new"]) == 0
    printed = capsys.readouterr().out.strip()
    assert len(printed) >= 16 and printed != token


def test_make_token_needs_nothing_beyond_the_standard_library(tmp_path: Path) -> None:
    """`make token` runs before anything is installed: the module loads no dependency."""
    probe = ("import sys, app.token_cli; "
             "print(sorted({m.split('.')[0] for m in sys.modules} & {'pydantic', 'numpy', 'numba', 'sim'}))")
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True,
                          timeout=60, check=True)
    assert done.stdout.strip() == "[]"
    env = tmp_path / ".env"
    subprocess.run([sys.executable, "-m", "app.token_cli", "new", "--env", str(env)], cwd=ROOT,
                   capture_output=True, timeout=60, check=True)
    assert read_env_token(env) is not None
