"""The README's parameter table is the dataclass's (rowpilot.params.param_table)."""
from pathlib import Path

from rowpilot.params import param_table
from rowpilot.nodes.fuser.params import FuserParams

README = Path(__file__).resolve().parents[3] / "nodes" / "fuser" / "README.md"


def test_readme_parameter_table_matches_the_dataclass():
    assert param_table(FuserParams) in README.read_text(), \
        f"regenerate the table between <!-- params --> markers in {README}:\n{param_table(FuserParams)}"
