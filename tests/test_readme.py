"""The README and the docs site stay true: the README's commands are the ones CI runs, it is
a front door that links only to pages that exist, and the docs' generated tables are current."""

import re
from pathlib import Path

from rover_driver.app.config_reference import markdown
from rover_driver.cli import reference as cli_reference
from rover_driver.links.can_codec import protocol_markdown

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
DOCS = ROOT / "docs"
#: the issue's bound on the front door
README_MAX_LINES = 300


def _shell_blocks() -> list[str]:
    return re.findall(r"```sh\n(.*?)```", README, flags=re.DOTALL)


def _generated(page: str, name: str) -> str:
    text = (DOCS / page).read_text(encoding="utf-8")
    start, end = f"<!-- {name}:start -->\n", f"<!-- {name}:end -->"
    return text[text.index(start) + len(start) : text.index(end)]


def test_the_readme_test_command_is_exactly_what_ci_runs() -> None:
    test_command = next(b.strip() for b in _shell_blocks() if "pytest" in b)
    ci_lines = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert test_command in ci_lines


def test_the_readme_demo_command_sets_up_and_runs_the_demo() -> None:
    demo_command = _shell_blocks()[0].strip()
    assert demo_command.startswith("python3 -m venv .venv && ")
    assert demo_command.endswith("rover-driver demo")


def test_the_readme_is_a_front_door_whose_links_exist() -> None:
    assert len(README.splitlines()) <= README_MAX_LINES
    targets = re.findall(r"\]\(((?!https?:)[^)#]+)(?:#[^)]*)?\)", README)
    assert "docs/images/demo.png" in targets  # the picture of a run
    missing = [t for t in targets if not (ROOT / t).exists()]
    assert missing == []


def test_every_docs_page_is_in_the_site_navigation() -> None:
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    pages = sorted(p.name for p in DOCS.glob("*.md"))
    assert pages and [p for p in pages if f" {p}" not in nav] == []


def test_the_config_reference_in_the_docs_is_current() -> None:
    assert _generated("configuration.md", "config-reference") == markdown(), (
        "docs/configuration.md is stale: paste `python -m rover_driver.app.config_reference`"
    )


def test_the_command_line_reference_in_the_docs_is_current() -> None:
    assert _generated("cli.md", "cli-reference") == cli_reference.markdown(), (
        "docs/cli.md is stale: paste `python -m rover_driver.cli.reference`"
    )


def test_the_can_protocol_tables_in_the_docs_are_current() -> None:
    assert _generated("can.md", "can-protocol") == protocol_markdown(), (
        "docs/can.md CAN tables are stale: paste `python -m rover_driver.links.can_codec`"
    )


def test_the_campaign_file_the_docs_show_is_the_shipped_one_verbatim() -> None:
    """Issue 27: the docs' campaign block showed `retries = 2`, which the file lacked."""
    text = (DOCS / "tuning.md").read_text(encoding="utf-8")
    start = text.index("```toml\nconfig = ") + len("```toml\n")
    shown = text[start : text.index("```", start)]
    shipped = (ROOT / "configs" / "campaigns" / "k3-eta.toml").read_text(encoding="utf-8")
    assert shipped.rstrip().endswith(shown.rstrip())


#: what docs/troubleshooting.md and docs/your-rover.md quote of the driver's messages: each
#: is in the code as quoted (the behaviour behind each has its own test)
QUOTED_MESSAGES = (
    "opening the link to the vehicle: ",
    "giving up on the link: ",
    "this kernel has no SocketCAN (socket(AF_CAN): address family not supported)",
    "does not exist (yet): is the autopilot plugged in and powered?",
    "is already in use by another process (another rover-driver, or its service?)",
    "this user may not open the device",
    "setpoints need about ",
    "than configured: measured delay",  # (the rover responds slower, or faster, ...)
    "and growing: the rover cannot follow the reference",
    "more than [trajectory] max_start_distance_m = ",
    "which this install does not have: pip install 'rover-driver[",
)


def test_the_messages_the_docs_quote_are_the_ones_the_code_prints() -> None:
    code = "\n".join(p.read_text(encoding="utf-8") for p in (ROOT / "rover_driver").rglob("*.py"))
    code = re.sub(r'"\s*\n\s*f?"', "", code)  # one string across implicitly joined lines
    assert [m for m in QUOTED_MESSAGES if m not in code] == []
    pages = ("troubleshooting.md", "your-rover.md")
    docs = " ".join(" ".join((DOCS / p).read_text(encoding="utf-8") for p in pages).split())
    assert [m for m in QUOTED_MESSAGES if m.strip() not in docs] == []
