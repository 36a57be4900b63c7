"""Fixtures of the web UI's tests."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.webui.support import chromium


@pytest.fixture
def browser() -> Iterator[Any]:
    """A headless Debian chromium for one test."""
    with chromium() as instance:
        yield instance
