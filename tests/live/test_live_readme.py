"""The live README's parameter table is the Params dataclass."""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from rowpilot.drivers.live.node import Params

README = Path(__file__).resolve().parents[2] / "drivers" / "live" / "README.md"


def test_readme_table_is_params():
    rows = re.findall(r"^\| (\w+) \| ([^|]*) \|", README.read_text().split("## Parameters", 1)[1].split("##", 1)[0], re.M)
    table = {name: value.strip() for name, value in rows if name != "name" or value.strip() != "default"}
    fields = {f.name: str(f.default) for f in dataclasses.fields(Params)}
    assert table == fields
