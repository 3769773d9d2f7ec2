"""The README stays true to the code."""

from __future__ import annotations

from agent.params import params_table_markdown
from tests.conftest import REPO


def test_that_the_readme_shows_the_current_exploration_defaults() -> None:
    assert params_table_markdown() in (REPO / "README.md").read_text()


def test_that_the_readme_shows_both_commands() -> None:
    text = (REPO / "README.md").read_text()
    assert "make demo" in text and "make test" in text
