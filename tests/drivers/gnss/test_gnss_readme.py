"""The README's parameter tables are the dataclasses' (rowpilot.params.param_table), so they cannot drift."""
from pathlib import Path

from rowpilot.drivers.gnss.nmea import NmeaParams
from rowpilot.drivers.gnss.node import Params
from rowpilot.params import param_table

README = Path(__file__).resolve().parents[3] / "drivers" / "gnss" / "README.md"


def test_readme_parameter_tables_match_the_dataclasses():
    text = README.read_text()
    assert param_table(Params) in text
    assert param_table(NmeaParams) in text


def test_node_defaults_are_the_decoders():
    p = Params()
    n = p.nmea_params(1_700_000_000 * 10**9)
    d = NmeaParams()
    assert (n.position, n.require_checksum, n.max_sentence_bytes) == (d.position, d.require_checksum,
                                                                       d.max_sentence_bytes)
    assert n.rollover_pivot == "2014-01-21"  # 512 weeks before 2023-11-14
