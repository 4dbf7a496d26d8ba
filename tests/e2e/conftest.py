"""Fixtures of the e2e tests shared by several files."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.e2e.devtools import NO_CHROMIUM, DevTools, chromium


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DevTools]:
    """Headless Chromium driven over the DevTools protocol, one per test module (skipped,
    with the reason, where Debian's chromium is not installed)."""
    exe = chromium()
    if exe is None:
        pytest.skip(NO_CHROMIUM)
    cdp = DevTools(exe, tmp_path_factory.mktemp("chromium") / "profile")
    yield cdp
    cdp.close()
