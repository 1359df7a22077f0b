"""The README's two commands: pasted as written they set up and run; CI runs the second."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _two_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    section = text.split("## The two commands", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 2, "the section must hold exactly two ```sh blocks"
    commands = [b.strip() for b in blocks]
    for c in commands:
        assert "\n" not in c, f"one command per block, one line: {c!r}"
    return commands


def test_first_command_is_an_install_step_then_flexobs_demo():
    first, _ = _two_commands()
    install, sep, job = first.partition(" && ")
    assert sep and job == "flexobs demo", first
    assert re.fullmatch(r"python3 -m pip install (-e )?\S+", install), install


def test_second_command_is_a_line_of_ci_run():
    _, second = _two_commands()
    lines = [ln.strip() for ln in (REPO / ".ci" / "run").read_text().splitlines()]
    assert second in lines, "CI must run exactly the README's test command"


def test_the_readme_s_dask_environment_is_the_local_cluster_s():
    from flexobs.batch.runner import quiet_dask_environ

    text = (REPO / "README.md").read_text()
    block = text.split("export DASK_", 1)[1].split("```", 1)[0]
    assigned = dict(re.findall(r"(DASK_\w+)=(\S+)", "DASK_" + block))
    assert assigned == quiet_dask_environ()
