"""Shared fixtures. Tests run against the simulator by default; ``--hw-url URL`` targets a real robot."""

from __future__ import annotations

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--hw-url", default=None, help="device URL of a real B14r (hardware tests run only then)")


@pytest.fixture
def hw_url(request: pytest.FixtureRequest) -> str:
    url = request.config.getoption("--hw-url")
    if not url:
        pytest.skip("needs --hw-url")
    return str(url)
