"""Every ``guardian-policy`` command answers ``--help`` with its usage and exit status 0
(draccus and argparse format every field's docstring into the help, so a stray ``%`` in one
breaks it)."""

from __future__ import annotations

import pytest

from guardian_policy.cli import BENCHMARKS, PASSTHROUGH, main


@pytest.mark.parametrize("command", [*PASSTHROUGH, "demo", "play", "bench", *[f"bench {b}" for b in BENCHMARKS]])
def test_help_of_every_command(command, capsys):
    with pytest.raises(SystemExit) as done:
        main([*command.split(), "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert "usage" in out.lower() and len(out) > 100


@pytest.mark.parametrize("argv,message", [
    (["demo", "--episodes", "0"], "error: episodes must be positive. Got 0."),
    (["bench", "env", "canyon", "--steps", "0"], "error: steps and resets must be positive. Got steps=0"),
    (["play", "canyon", "--guardian", "no_such_policy"], "error: name_or_path must be a shipped policy name"),
])
def test_bad_arguments_print_one_error_line_and_exit_2(argv, message, capsys, tmp_path):
    """The argparse commands answer a bad value as the recipe commands do: ``error: ...``
    naming it, status 2, no traceback."""
    if argv[0] == "demo":
        argv = [*argv, "--out", str(tmp_path / "demo")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
