"""``formations --help`` and every ``formations <command> --help``: each command answers with its
own usage; the commands of deploy/commands/ print the help in tests/deploy/cli_help/ (at 100
columns), word for word, so that moving a parser between modules changes no option and no text.

After a deliberate change of a command's options, rewrite its file with
``COLUMNS=100 formations <command> --help > tests/deploy/cli_help/<command>.txt``."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.cli import PROCESSES, main

HELP = Path(__file__).resolve().parent / "cli_help"
COMMANDS = ["run", "report", "render", "sweep", "atlas", *PROCESSES, "keys", "ctl", "scenarios", "layout", "params"]
"""In the order the top-level help lists them."""


def _help(argv: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("COLUMNS", "100")
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 0, argv
    return capsys.readouterr().out


def test_the_top_level_help_lists_every_command(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    text = _help(["--help"], capsys, monkeypatch)
    assert text.startswith("usage: formations [-h] COMMAND ...")
    listed = [line.split()[0] for line in text.splitlines() if line.startswith("    ") and line[4] != " "]
    assert listed == COMMANDS


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_answers_help_with_its_usage(
    command: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert _help([command, "--help"], capsys, monkeypatch).startswith(f"usage: formations {command} ")


@pytest.mark.parametrize("path", sorted(HELP.glob("*.txt")), ids=lambda p: p.stem)
def test_a_commands_help_is_word_for_word_its_file(
    path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert _help([path.stem, "--help"], capsys, monkeypatch) == path.read_text()


def test_every_command_of_deploy_commands_has_a_help_file() -> None:
    assert {p.stem for p in HELP.glob("*.txt")} == set(COMMANDS) - {"keys", "ctl", *PROCESSES}
