import pytest

from miner.phone import VirtualPhone


@pytest.fixture
def phone() -> VirtualPhone:
    return VirtualPhone()
