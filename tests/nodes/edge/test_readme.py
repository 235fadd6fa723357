"""The README's parameter table is EdgeParams' (parameter_table), so the two cannot drift."""
from pathlib import Path

from rowpilot.nodes.edge.params import parameter_table

README = Path(__file__).resolve().parents[3] / "nodes" / "edge" / "README.md"


def test_readme_parameter_table_is_the_dataclasses():
    assert parameter_table() in README.read_text()
