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
