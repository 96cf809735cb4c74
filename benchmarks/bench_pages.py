"""The pages' sizes and the time to write them, and their screenshots for the docs.

``python benchmarks/bench_pages.py sizes DIR [DIR ...] [--repeats 5]``
    For each sweep folder: the sizes of results.csv, replay/, summary.md and report.html,
    what report.html carries (replays embedded, runs), and the median time to write
    summary.md's text and report.html (each timed ``repeats`` times in this process).

``python benchmarks/bench_pages.py scale DIR --runs 100 --out BIG``
    The page's size at a sweep of ``runs`` runs: DIR's episodes copied under new run
    numbers into BIG (their numbers repeat; only the sizes mean anything), then its
    report.html written and timed.

``python benchmarks/bench_pages.py shots DIR --run OBJ/ESTIMATOR/POLICY/RUN [--replays D2] --out docs/images``
    Screenshots in headless Chromium (``--chromium``, default /usr/bin/chromium): the
    report's top, the replay of that run at its last touch, and a live session's view
    from a real server with a few simulated touches.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size if path.exists() else 0


def sizes(folders: list[Path], repeats: int) -> None:
    from activetouch.report.pages import report_data, write_report_page
    from activetouch.report.results import load_results
    from activetouch.report.summary import summary_text

    print(
        "| sweep | episodes | rows | results.csv | replay/ | summary.md | report.html | replays in the page "
        "| summary text s | report.html s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for folder in folders:
        results = load_results(folder)
        text_times, page_times = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            text = summary_text(results)
            text_times.append(time.perf_counter() - start)
            start = time.perf_counter()
            write_report_page(results, folder, text)
            page_times.append(time.perf_counter() - start)
        data = report_data(results, folder)
        mb = [_size(folder / name) / 1e6 for name in ("results.csv", "replay", "summary.md", "report.html")]
        print(
            f"| {folder.name} | {len(data['runs'])} | {len(results.columns['run'])} | {mb[0]:.2f} MB | "
            f"{mb[1]:.2f} MB | {mb[2]:.3f} MB | {mb[3]:.2f} MB | "
            f"{len(data['replays'])} of {data['stored']} | "
            f"{statistics.median(text_times):.2f} | {statistics.median(page_times):.2f} |"
        )


def scale(folder: Path, runs: int, out: Path) -> None:
    import gzip
    import json
    import shutil

    from activetouch.experiment.storage import csv_block
    from activetouch.report.replay import EPISODES, read_replays
    from activetouch.report.rows import read_rows

    rows = read_rows(folder / "results.csv")
    have = 1 + max(int(r["run"]) for r in rows)
    copies = -(-runs // have)
    out.mkdir(parents=True, exist_ok=False)
    (out / "replay").mkdir()
    shutil.copy(folder / "replay" / "meshes.json", out / "replay" / "meshes.json")
    grown = [{**r, "run": str(int(r["run"]) + k * have)} for k in range(copies) for r in rows]
    (out / "results.csv").write_text(csv_block(grown, header=True), encoding="utf-8")
    replays = list(read_replays(folder).values())
    with gzip.open(out / "replay" / EPISODES, "wt", encoding="utf-8") as handle:
        for k in range(copies):
            for replay in replays:
                handle.write(
                    json.dumps({**replay, "run": replay["run"] + k * have}, separators=(",", ":")) + "\n"
                )
    sizes([out], 1)


def shots(folder: Path, run: str, out: Path, chromium: str, replays: Path | None) -> None:
    from playwright.sync_api import sync_playwright

    out.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=FLAGS)
        page = browser.new_page(viewport={"width": 1560, "height": 1150})
        page.goto((folder / "report.html").as_uri())
        page.wait_for_selector("body[data-ready='1']")
        page.screenshot(path=str(out / "report.png"))
        if replays is not None:
            page.goto((replays / "report.html").as_uri())
            page.wait_for_selector("body[data-ready='1']")
        page.set_viewport_size({"width": 1100, "height": 1150})  # the replay's own width
        page.locator(f"tr[data-run='{run}']").click()
        page.locator("#replay").screenshot(path=str(out / "replay.png"))
        print(f"wrote {out / 'report.png'}, {out / 'replay.png'}")
        _live(browser, out / "live.png")
        browser.close()


def _live(browser: Any, path: Path) -> None:
    """A real server, a session on the potato, six simulated touches, then its view."""
    import numpy as np

    sys.path.insert(0, str(Path(__file__).parent))
    import httpx
    from bench_service import INITIAL, TRUTH, start_server

    import activetouch as at
    from activetouch.files import pose_to_dict
    from activetouch.sensors import SimulatedSensor

    server, url = start_server()
    try:
        spec = {
            "mesh": "potato",
            "initial_pose": pose_to_dict(INITIAL),
            "prior": {"rotation_sd": 0.3, "translation_sd": 0.03},
            "criterion": "mi",
        }
        with httpx.Client(timeout=60) as client:
            sid = client.post(f"{url}/v1/sessions", json=spec).json()["id"]
            session = f"{url}/v1/sessions/{sid}"
            sensor = SimulatedSensor(at.ObjectModel.load("potato"), TRUTH, 0.002, np.random.default_rng(1))
            while client.get(f"{session}/estimate").json()["contacts"] < 6:
                ray = client.get(f"{session}/next-touch").json()
                point = sensor.touch(ray["origin"], ray["direction"])
                ends = {"origin": ray["origin"], "direction": ray["direction"]}
                if point is None:
                    client.post(f"{session}/misses", json=ends)
                else:
                    client.post(f"{session}/contacts", json={"point": point.tolist(), **ends})
            client.get(f"{session}/next-touch")
        page = browser.new_page(viewport={"width": 1100, "height": 700})
        page.goto(f"{session}/view")
        page.wait_for_selector("body[data-ready='1']")
        page.screenshot(path=str(path))
        print(f"wrote {path}")
    finally:
        server.terminate()
        server.wait(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sizes")
    s.add_argument("folders", nargs="+", type=Path)
    s.add_argument("--repeats", type=int, default=5)
    g = sub.add_parser("scale")
    g.add_argument("folder", type=Path)
    g.add_argument("--runs", type=int, default=100)
    g.add_argument("--out", type=Path, required=True)
    h = sub.add_parser("shots")
    h.add_argument("folder", type=Path)
    h.add_argument("--run", required=True, help="OBJECT/ESTIMATOR/POLICY/RUN")
    h.add_argument("--out", type=Path, default=Path("docs/images"))
    h.add_argument("--chromium", default="/usr/bin/chromium")
    h.add_argument("--replays", type=Path, default=None, help="the run's sweep, if not DIR")
    args = parser.parse_args()
    if args.command == "sizes":
        sizes(args.folders, args.repeats)
    elif args.command == "scale":
        scale(args.folder, args.runs, args.out)
    else:
        shots(args.folder, args.run, args.out, args.chromium, args.replays)


if __name__ == "__main__":
    main()
