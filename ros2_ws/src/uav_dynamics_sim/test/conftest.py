import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from isac_common.vehicle import VehicleParams  # noqa: E402
from uds_test_helpers import P2_X0  # noqa: E402


@pytest.fixture
def params():
    return VehicleParams()


@pytest.fixture
def p2_x0():
    return P2_X0.copy()
