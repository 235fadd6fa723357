from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[3].parent / "shared" / "data"


@pytest.fixture(scope="session")
def crbd_dir() -> Path:
    d = DATA / "crbd"
    if not (d / "GT data").is_dir():
        pytest.skip(f"CRBD not found: {d} (the shared data folder beside the checkout)")
    return d


@pytest.fixture(scope="session")
def bonirob_dir() -> Path:
    d = DATA / "bonirob" / "kinect"
    if not (d / "depth").is_dir():
        pytest.skip(f"BoniRob Kinect frames not found: {d}")
    return d
