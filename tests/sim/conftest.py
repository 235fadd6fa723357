import dataclasses

import cv2
import pytest

from rowpilot.sim import make_field, rig_preset


@pytest.fixture(scope="session", autouse=True)
def _one_thread():
    cv2.setNumThreads(1)   # the machine is shared; keep the sim tests on one core


@pytest.fixture(scope="session")
def cotton():
    return make_field("cotton", seed=0)


@pytest.fixture(scope="session")
def beet():
    return make_field("beet", seed=0)


@pytest.fixture(scope="session")
def rig_cotton():
    return rig_preset("seed000", 640, 360)


@pytest.fixture(scope="session")
def rig_beet():
    # the seed 004 rig, its depth range cut to 6 m to keep the rasterised field small for tests
    return dataclasses.replace(rig_preset("seed004", 640, 360), max_range_m=6.0)
