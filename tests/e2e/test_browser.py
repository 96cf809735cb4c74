"""The pages in a real browser: headless Chromium (Debian's), driven by Playwright.

The report and an episode's page are opened from disk with every request outside
them refused and recorded; the live view is opened from a real server. Where no
Chromium is installed the tests skip, saying how to get one, except in CI, where
.ci/run installs it and a missing browser is a failure.
"""

from __future__ import annotations

import io
import os
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import activetouch as at
from activetouch.cli import main
from activetouch.experiment.config import ExperimentConfig
from activetouch.experiment.sweep import run_experiment
from activetouch.report.replay import read_replays
from activetouch.report.results import load_results
from activetouch.report.stops import run_stops
from activetouch.report.writer import write_report
from activetouch.sensors import SimulatedSensor
from tests.server import SPEC, TRUTH, Server

pytestmark = pytest.mark.slow

playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright is in the test extra")
httpx = pytest.importorskip("httpx")

#: The flags a headless Chromium needs in a closed network, as root, with no GPU.
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _chromium() -> str:
    found = (
        os.environ.get("ACTIVETOUCH_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    )
    if found:
        return found
    reason = "no Chromium: install Debian's (apt-get install chromium) or set ACTIVETOUCH_CHROMIUM"
    if os.environ.get("CI"):
        pytest.fail(f"{reason}; .ci/run installs it, so CI must have it")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    executable = _chromium()
    with playwright_api.sync_playwright() as p:
        launched = p.chromium.launch(executable_path=executable, args=FLAGS)
        yield launched
        launched.close()


class Watched:
    """A page whose console errors, uncaught exceptions and outside requests are recorded."""

    def __init__(self, browser: Any, allowed: str) -> None:
        self.page = browser.new_page(viewport={"width": 1280, "height": 1000})
        self.problems: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", lambda m: self.problems.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.problems.append(f"uncaught: {e}"))
        self.page.on("requestfailed", lambda r: self.problems.append(f"failed request: {r.url}"))

        def route(request_route: Any) -> None:
            url = request_route.request.url
            self.requests.append(url)
            if url.startswith(allowed) or url.startswith("data:"):
                request_route.continue_()
            else:
                self.problems.append(f"outside request: {url}")
                request_route.abort()

        self.page.route("**/*", route)

    def open(self, url: str) -> Any:
        self.page.goto(url)
        self.page.wait_for_selector("body[data-ready='1']", timeout=20_000)
        return self.page


def _wait(page: Any, expression: str, timeout: float = 10.0) -> None:
    """Until ``expression`` is true in the page (polled from here: the pages' policy forbids the
    evaluation of strings that Playwright's own wait would need)."""
    deadline = time.monotonic() + timeout
    while not page.evaluate(expression):
        if time.monotonic() > deadline:
            raise AssertionError(f"not true within {timeout} s: {expression}")
        time.sleep(0.1)


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _not_blank(png: bytes) -> None:
    """A picture with something on it: many colours, and a good share of pixels not the background."""
    pixels = _pixels(png)
    colours = len(np.unique(pixels.reshape(-1, 3), axis=0))
    drawn = np.mean(np.any(np.abs(pixels - pixels[0, 0]) > 16, axis=2))
    assert colours > 50 and drawn > 0.03, (colours, drawn)


def _changed(a: bytes, b: bytes) -> float:
    """Share of pixels that differ between two screenshots of one size."""
    pa, pb = _pixels(a), _pixels(b)
    assert pa.shape == pb.shape
    return float(np.mean(np.any(np.abs(pa - pb) > 8, axis=2)))


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    config = ExperimentConfig(
        object="potato", runs=2, touches=8, estimators=("hypotheses",), policies=("mi", "random"), seed=4
    )
    run_experiment(config, out)
    write_report(out)
    return out


def test_the_report_opens_offline_with_the_answer_first_and_its_tables_sort(
    browser: Any, sweep: Path
) -> None:
    page_url = (sweep / "report.html").as_uri()
    watched = Watched(browser, page_url)
    page = watched.open(page_url)
    answer = page.locator("#answer")
    assert answer.is_visible() and "Answer" in answer.inner_text()
    # The Answer is the page's first section.
    assert page.evaluate("document.querySelector('main section').id") == "answer"
    assert page.locator("#figures svg.at-chart").count() >= 3
    # The page says it is drawing until the script has drawn (the file itself says so), then not.
    raw = (sweep / "report.html").read_text(encoding="utf-8")
    assert "Drawing the figures…" in raw and "Building the table of runs…" in raw
    assert page.locator(".at-loading").count() == 0
    # Sorting the runs by rotation error, then the other way.
    header = page.locator("#runs-table th", has_text="rotation (°)")
    heads = "[...document.querySelectorAll('#runs-table th')]"
    column = page.evaluate(f"{heads}.findIndex(t => t.textContent.startsWith('rotation'))")
    rows = "[...document.querySelectorAll('#runs-table tbody tr')]"
    values = f"{rows}.map(r => parseFloat(r.cells[{column}].textContent))"
    header.click()
    ascending = page.evaluate(values)
    header.click()
    descending = page.evaluate(values)
    assert ascending == sorted(ascending) and descending == sorted(ascending, reverse=True)
    assert len(ascending) == 4
    # The summary's tables sort too.
    assert page.locator("#details table th.at-sortable").count() > 10
    _not_blank(page.screenshot())
    assert watched.problems == [], watched.problems
    assert all(url == page_url for url in watched.requests), watched.requests


def test_a_click_on_a_run_opens_its_replay_and_the_slider_moves_the_scene(browser: Any, sweep: Path) -> None:
    page_url = (sweep / "report.html").as_uri()
    watched = Watched(browser, page_url)
    page = watched.open(page_url)
    replay = read_replays(sweep)[("potato", "hypotheses", "mi", 1)]
    assert page.locator("#replay").is_hidden()
    page.locator("tr[data-run='potato/hypotheses/mi/1']").click()
    panel = page.locator("#replay")
    assert panel.is_visible() and panel.get_attribute("data-run") == "potato/hypotheses/mi/1"
    canvas = panel.locator("canvas")
    # It opens where a robot would have stopped (the first confidence >= 0.9), else at the end.
    stops = {(s.object, s.estimator, s.policy, s.run): s for s in run_stops(load_results(sweep), (0.9,))}

    def opened_at(key: tuple) -> str:
        stop = stops[key]
        return str(stop.touch) if stop.stopped else "8"

    assert canvas.get_attribute("data-contacts") == opened_at(("potato", "hypotheses", "mi", 1))
    stop_cell = page.locator("tr[data-run='potato/hypotheses/mi/1'] td").last.inner_text()
    stop = stops[("potato", "hypotheses", "mi", 1)]
    assert stop_cell == (f"touch {stop.touch}: {stop.rotation_error_deg:.2f}°" if stop.stopped else "–")
    slider = panel.locator("input.at-slider")
    slider.fill(str(len(replay["frames"]) - 1))
    assert canvas.get_attribute("data-contacts") == str(replay["frames"][-1]["contacts"]) == "8"
    at_end = canvas.screenshot()
    _not_blank(at_end)
    slider.fill("0")
    first = replay["frames"][0]["contacts"]
    assert canvas.get_attribute("data-contacts") == str(first) == "3"
    assert panel.locator("dl.at-numbers").get_attribute("data-contacts") == "3"
    at_start = canvas.screenshot()
    assert _changed(at_end, at_start) > 0.005
    # The numbers beside the scene are the frame's.
    assert f"{replay['frames'][0]['rotation_deg']:.2f}°" in panel.locator("dl.at-numbers").inner_text()
    # A point of the runs' scatter (confidence against error) opens its run too.
    page.locator("#figures circle[data-run='potato/hypotheses/random/0']").click()
    assert panel.get_attribute("data-run") == "potato/hypotheses/random/0"
    assert canvas.get_attribute("data-contacts") == opened_at(("potato", "hypotheses", "random", 0))
    assert watched.problems == [], watched.problems


def test_the_view_command_writes_a_page_that_replays_one_episode(
    browser: Any, sweep: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run.html"
    assert main(["view", str(sweep), "--policy", "random", "--run", "0", "--out", str(out)]) == 0
    watched = Watched(browser, out.as_uri())
    page = watched.open(out.as_uri())
    canvas = page.locator("canvas")
    assert canvas.get_attribute("data-contacts") == "8"
    page.locator("button[aria-label='previous touch']").click()
    assert canvas.get_attribute("data-contacts") == "7"
    assert "random" in page.locator("h1").inner_text()
    _not_blank(canvas.screenshot())
    assert watched.problems == [], watched.problems


def test_the_live_view_is_behind_the_token_and_follows_the_session(browser: Any, tmp_path: Path) -> None:
    token = tmp_path / "token"
    token.write_text("s3cret\n")
    server = Server(tmp_path / "state", "--token-file", str(token)).start()
    right = {"authorization": "Bearer s3cret"}
    try:
        with httpx.Client(timeout=60, headers=right) as client:
            sid = client.post(f"{server.url}/v1/sessions", json=SPEC).json()["id"]
            url = f"{server.url}/v1/sessions/{sid}"
            sensor = SimulatedSensor(at.ObjectModel.load("potato"), TRUTH, 0.002, np.random.default_rng(0))

            def touch() -> None:
                ray = client.get(f"{url}/next-touch").json()
                point = sensor.touch(ray["origin"], ray["direction"])
                kind, body = (
                    ("misses", {"origin": ray["origin"], "direction": ray["direction"]})
                    if point is None
                    else (
                        "contacts",
                        {"point": point.tolist(), "origin": ray["origin"], "direction": ray["direction"]},
                    )
                )
                assert client.post(f"{url}/{kind}", json=body).status_code == 200

            while client.get(f"{url}/estimate").json()["contacts"] < 4:
                touch()
            # Behind the token: a browser gives it in the address; nothing else does without the header.
            assert httpx.get(f"{url}/view").status_code == 401
            assert httpx.get(f"{url}/view?token=nope").status_code == 401
            assert httpx.get(f"{url}/scene?token=s3cret").status_code == 401
            watched = Watched(browser, server.url)
            page = watched.open(f"{url}/view?token=s3cret")
            canvas = page.locator("canvas")
            before = client.get(f"{url}/estimate").json()
            assert canvas.get_attribute("data-contacts") == str(before["contacts"])
            shot = canvas.screenshot()
            _not_blank(shot)
            revision = page.evaluate("document.body.dataset.revision")
            contacts = before["contacts"]
            while client.get(f"{url}/estimate").json()["contacts"] == contacts:
                touch()
            _wait(page, f"document.body.dataset.revision !== '{revision}'")
            _wait(page, f"document.querySelector('canvas').dataset.contacts === '{contacts + 1}'")
            assert _changed(shot, canvas.screenshot()) > 0.001
            # The view shows the touch proposed at this evidence, once it is asked for.
            client.get(f"{url}/next-touch")
            _wait(page, "document.querySelector('dl.at-numbers').textContent.includes('chosen ray')")
            # The frames seen since the page opened: the first, and the new touch with its proposal.
            assert page.evaluate("document.querySelector('input.at-slider').max") == "1"
            assert watched.problems == [], watched.problems
            assert all(u.startswith(server.url) for u in watched.requests)
    finally:
        server.stop()


def test_a_sweep_without_replays_says_so_when_a_run_is_clicked(browser: Any, tmp_path: Path) -> None:
    config = ExperimentConfig(
        object="potato", runs=1, touches=5, estimators=("hypotheses",), policies=("mi",)
    )
    out = run_experiment(config, tmp_path / "bare", replay=False).out
    write_report(out)
    watched = Watched(browser, (out / "report.html").as_uri())
    page = watched.open((out / "report.html").as_uri())
    page.locator("tr[data-run='potato/hypotheses/mi/0']").click()
    assert "stored no replays" in page.locator("#replay").inner_text()
    assert page.locator("#replay canvas").count() == 0
    assert watched.problems == [], watched.problems
