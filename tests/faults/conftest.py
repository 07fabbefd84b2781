"""The fault suite's shared parts: the fuzzer modules (``import mavlink_fuzz, fuzz_targets``;
--import-mode=importlib puts no test folder on sys.path) and a guard failing a test when an
exception escaped into the event loop (a protocol callback that raised)."""

from __future__ import annotations

import asyncio
import importlib.util
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest


def load_fuzz_modules() -> None:
    """tests/faults/mavlink_fuzz.py and fuzz_targets.py as top-level modules (also used by
    tools/fuzz_mavlink.py)."""
    for name in ("mavlink_fuzz", "fuzz_targets"):
        if name in sys.modules:
            continue
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f"{name}.py"))
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)


load_fuzz_modules()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    for item in items:
        if here in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.faults)


@pytest.fixture
async def loop_errors() -> AsyncIterator[list[dict[str, Any]]]:
    """Exceptions the event loop caught during the test (must stay empty)."""
    loop = asyncio.get_running_loop()
    errors: list[dict[str, Any]] = []
    old = loop.get_exception_handler()
    loop.set_exception_handler(lambda _loop, ctx: errors.append(ctx))
    try:
        yield errors
    finally:
        loop.set_exception_handler(old)
