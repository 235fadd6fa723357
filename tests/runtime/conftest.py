import pytest

from rowpilot.bus import BusConfig, free_port, open_session


@pytest.fixture
def hub() -> BusConfig:
    """A hub session on a free port for the test's nodes to connect to; its BusConfig."""
    bus = BusConfig(hub=f"tcp/127.0.0.1:{free_port()}")
    s = open_session(bus, hub=True)
    yield bus
    s.close()
