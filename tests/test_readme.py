"""The README stays true: its commands are the ones CI runs, its generated tables current."""

import re
from pathlib import Path

from rover_driver.app.config_reference import markdown
from rover_driver.links.can_codec import protocol_markdown

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _shell_blocks() -> list[str]:
    return re.findall(r"```sh\n(.*?)```", README, flags=re.DOTALL)


def _generated(name: str) -> str:
    start, end = f"<!-- {name}:start -->\n", f"<!-- {name}:end -->"
    return README[README.index(start) + len(start) : README.index(end)]


def test_the_readme_test_command_is_exactly_what_ci_runs() -> None:
    test_command = next(b.strip() for b in _shell_blocks() if "pytest" in b)
    ci_lines = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert test_command in ci_lines


def test_the_readme_demo_command_sets_up_and_runs_the_demo() -> None:
    demo_command = _shell_blocks()[0].strip()
    assert demo_command.startswith("python3 -m venv .venv && ")
    assert demo_command.endswith("rover-driver demo")


def test_the_config_reference_in_the_readme_is_current() -> None:
    assert _generated("config-reference") == markdown(), (
        "README config reference is stale: paste `python -m rover_driver.app.config_reference`"
    )


def test_the_can_protocol_tables_in_the_readme_are_current() -> None:
    assert _generated("can-protocol") == protocol_markdown(), (
        "README CAN tables are stale: paste `python -m rover_driver.links.can_codec`"
    )
