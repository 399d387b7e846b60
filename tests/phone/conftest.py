import pytest

from environments.phone import VirtualPhone


@pytest.fixture
def phone() -> VirtualPhone:
    return VirtualPhone()
