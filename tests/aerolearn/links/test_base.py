"""links.base.wait_for: the one bounded poll the links wait with."""

from __future__ import annotations

import asyncio

import pytest

from aerolearn.core.errors import LinkError
from aerolearn.links.base import wait_for


def test_wait_for_returns_once_the_condition_holds() -> None:
    calls = {"n": 0}

    def cond() -> bool:
        calls["n"] += 1
        return calls["n"] >= 3

    asyncio.run(wait_for("link", cond, 5.0, "never", poll_s=0.001))
    assert calls["n"] == 3


def test_wait_for_timeout_names_what_and_the_state_that_kept_it_false() -> None:
    with pytest.raises(LinkError) as err:
        asyncio.run(wait_for("px4", lambda: False, 0.05, "did not reach the start pose",
                             poll_s=0.001, detail=lambda: "0.80 m from it"))
    text = str(err.value)
    assert "did not reach the start pose within 0.05 s" in text
    assert "(0.80 m from it)" in text


def test_wait_for_timeout_without_detail_has_no_parenthesis() -> None:
    with pytest.raises(LinkError) as err:
        asyncio.run(wait_for("px4", lambda: False, 0.02, "no telemetry", poll_s=0.001))
    assert str(err.value).endswith("no telemetry within 0.02 s")
