"""Warnings a far caller collects: each thread its own, and the warning still warns."""

from __future__ import annotations

import threading

import pytest

from activetouch import _notices as notices


def test_a_block_collects_its_threads_warnings_only() -> None:
    ready = threading.Barrier(2)
    got: dict[str, list[str]] = {}

    def work(name: str) -> None:
        with notices.collected() as notes:
            ready.wait()
            for k in range(3):
                notices.warn(f"{name} {k}", UserWarning)
            ready.wait()
        got[name] = list(notes)

    with pytest.warns(UserWarning):
        threads = [threading.Thread(target=work, args=(n,)) for n in ("a", "b")]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert got == {n: [f"UserWarning: {n} {k}" for k in range(3)] for n in ("a", "b")}


def test_blocks_nest_and_outside_nothing_is_kept() -> None:
    with pytest.warns(UserWarning):
        notices.warn("nobody listens", UserWarning)
        with notices.collected() as outer:
            notices.warn("outer", UserWarning)
            with notices.collected() as inner:
                notices.warn("inner", UserWarning)
            notices.warn("outer again", UserWarning)
    assert inner == ["UserWarning: inner"]
    assert outer == ["UserWarning: outer", "UserWarning: outer again"]


def test_a_repeated_note_reaches_the_open_block_without_warning_again(
    recwarn: pytest.WarningsRecorder,
) -> None:
    notices.repeat(["UserWarning: nobody listens"])  # no block: nothing kept, nothing raised
    with notices.collected() as notes:
        notices.repeat(["UnitsWarning: said at load"])
    assert notes == ["UnitsWarning: said at load"] and len(recwarn) == 0
