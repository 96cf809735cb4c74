"""Pages for a browser: a sweep's ``report.html``, one episode's replay, a live session's view.

Every page is one self-contained file: its script and stylesheet (``assets/``, written
for this project, no libraries) are inlined once and its data embedded, gzip-compressed
and base64-encoded where it is large; it makes no network request but the live view's
own polling of the server it came from. The 3-D scene is drawn on a 2-D canvas (no
WebGL), so it renders the same in a headless browser.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import math
import re
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import replace_text
from ..errors import InputError
from .metrics import success
from .replay import Key, read_meshes, read_replays, stored_episodes
from .results import Results
from .statistics import (
    CONFIDENT,
    FAILURE_DEG,
    Calibration,
    calibration,
    calibration_groups,
    quartile_series,
    success_counts,
    wilson_interval,
)
from .stops import STOP_THRESHOLDS, RunStop, run_stops

__all__ = [
    "REPORT",
    "REPORT_REPLAYS",
    "episode_page",
    "live_page",
    "markdown_html",
    "report_data",
    "report_page",
    "write_episode_page",
    "write_report_page",
]

REPORT = "report.html"
#: Episodes whose replay report.html embeds at most; the others open with ``activetouch view``.
REPORT_REPLAYS = 200
#: Data larger than this (bytes of JSON) is embedded gzip-compressed.
COMPRESS_ABOVE = 20_000


# --- the page ---------------------------------------------------------------------------------


def _asset(name: str) -> str:
    return (files("activetouch.report") / "assets" / name).read_text(encoding="utf-8")


def _data_element(data: Any) -> str:
    """The page's data in a ``<script>`` element: JSON, or gzip + base64 when it is large."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    if len(text) <= COMPRESS_ABOVE:
        safe = text.replace("</", "<\\/")  # "</" would end the element early
        return f'<script type="application/json" id="at-data">{safe}</script>'
    packed = base64.b64encode(gzip.compress(text.encode("utf-8"), compresslevel=9, mtime=0)).decode("ascii")
    return (
        f'<script type="application/octet-stream" id="at-data" data-encoding="gzip+base64">{packed}</script>'
    )


def _page(title: str, body: str, data: Any, script: str) -> str:
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        # Nothing may load from anywhere: the page is its own world (and says so to the browser).
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
        "script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:; connect-src 'self'\">"
        f"<title>{html.escape(title)}</title><style>{_asset('page.css')}</style></head>\n"
        f"<body><main>{body}</main>\n{_data_element(data)}\n"
        f"<script>{_asset('viewer.js')}</script>\n<script>{_asset(script)}</script>\n"
        "</body></html>\n"
    )


# --- Markdown, the subset summary.md uses ----------------------------------------------------------


def _inline(text: str) -> str:
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", out)


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_html(text: str) -> str:
    """HTML of the Markdown summary.md is written in: headings, paragraphs, lists, tables,
    ``**bold**`` and ```code```; every table sortable on the page."""
    out: list[str] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        heading = re.match(r"^(#{1,4}) (.*)$", line)
        if heading:
            level, words = len(heading.group(1)), heading.group(2)
            out.append(f'<h{level} id="s-{_slug(words)}">{_inline(words)}</h{level}>')
            i += 1
        elif line.startswith("|"):
            block = []
            while i < len(lines) and lines[i].startswith("|"):
                block.append(lines[i])
                i += 1
            head = "".join(f"<th>{_inline(c)}</th>" for c in _cells(block[0]))
            rows = "".join(
                "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in _cells(row)) + "</tr>" for row in block[2:]
            )
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif line.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(lines[i][2:])}</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
        elif not line.strip():
            i += 1
        else:
            paragraph = []
            while i < len(lines) and lines[i].strip() and not re.match(r"^(#{1,4} |\||- )", lines[i]):
                paragraph.append(lines[i])
                i += 1
            out.append(f"<p>{_inline(' '.join(paragraph))}</p>")
    return "\n".join(out)


def _split_answer(markdown: str) -> tuple[str, str, str]:
    """summary.md as (its head, the Answer section, everything after)."""
    lines = markdown.splitlines()
    if "## Answer" not in lines:
        return markdown, "", ""
    start = lines.index("## Answer")
    end = next((k for k in range(start + 1, len(lines)) if lines[k].startswith("## ")), len(lines))
    return "\n".join(lines[:start]), "\n".join(lines[start:end]), "\n".join(lines[end:])


# --- report.html ----------------------------------------------------------------------------------


def _finite(value: float) -> float | None:
    return round(float(value), 4) if math.isfinite(value) else None


def _curves(results: Results) -> list[dict[str, Any]]:
    curves = []
    touches = results.touches
    for estimator in results.estimators:
        for policy in results.policies:
            rotation = quartile_series(results, "rotation_error_deg", policy, estimator)
            position = quartile_series(results, "position_error_m", policy, estimator) * 1e3
            floor = quartile_series(results, "crb_rotation_deg", policy, estimator)[1]
            rates, runs = [], []
            for touch in touches:
                wins, total = success_counts(results, policy, int(touch), estimator)
                runs.append(total)
                rates.append([_finite(v) for v in wilson_interval(wins, total)] + [wins, total])
            if not any(runs):
                continue
            curves.append(
                {
                    "estimator": estimator,
                    "policy": policy,
                    "touches": touches.tolist(),
                    "runs": runs,
                    "rotation": [[_finite(v) for v in col] for col in rotation.T],
                    "position_mm": [[_finite(v) for v in col] for col in position.T],
                    "floor": [_finite(v) for v in floor],
                    "success": rates,
                }
            )
    return curves


def _calibration_entry(policy: str, touch: int, cal: Calibration) -> dict[str, Any]:
    bins = []
    for low, high, count, mean_c, rate in cal.bins:
        _, lo, hi = wilson_interval(round(rate * count), count)
        bins.append([low, high, count, round(mean_c, 4), round(rate, 4), round(lo, 4), round(hi, 4)])
    return {"policy": policy, "touch": touch, "estimates": cal.estimates, "bins": bins}


def _calibration(results: Results) -> list[dict[str, Any]]:
    """Reliability per policy and touch count, with every policy pooled first: at a few runs a
    policy's bins hold a handful of estimates each, the pool several times more."""
    groups = {(p, t): cal for (scope, p, t), cal in calibration_groups(results).items() if scope == "all"}
    out = []
    for touch in sorted({t for _, t in groups}):
        policies = [p for p in results.policies if (p, touch) in groups]
        if len(policies) > 1:
            picked = [[results.select(p, touch, c, "hypotheses")[1] for p in policies] for c in _CALIBRATED]
            conf, rot, pos, nees = (np.concatenate(v) for v in picked)
            pooled = calibration(conf, success(rot, pos), rot, nees)
            out.append(_calibration_entry("all policies", touch, pooled))
        out += [_calibration_entry(p, touch, groups[(p, touch)]) for p in policies]
    return out


#: The columns a calibration is computed from.
_CALIBRATED = ("confidence", "rotation_error_deg", "position_error_m", "nees")


def _stop_entry(stop: RunStop | None) -> dict[str, Any]:
    """A run's stop for the page: its touch, its errors and whether it was a success."""
    if stop is None or not stop.stopped:
        return {"stop_touch": None}
    return {
        "stop_touch": stop.touch,
        "stop_rotation_deg": _finite(stop.rotation_error_deg),
        "stop_position_mm": _finite(stop.position_error_m * 1e3),
        "stop_success": stop.success,
    }


def _runs(results: Results, threshold: float = STOP_THRESHOLDS[0]) -> list[dict[str, Any]]:
    """One row per episode: its last touch's numbers, how often it was confident and wrong, and
    where it would have stopped at ``threshold``."""
    cols = results.columns
    keys = results.episode_keys
    groups: dict[Key, list[int]] = {}
    for row, key in enumerate(keys):
        groups.setdefault(key, []).append(row)
    confidence = cols.get("confidence", np.full(len(keys), math.nan))
    rotation = cols["rotation_error_deg"]
    wrong = np.nan_to_num(confidence, nan=0.0) >= CONFIDENT
    wrong &= rotation > FAILURE_DEG
    # Where a robot would have stopped: the first touch at the sweep's lowest stop threshold.
    stops = {(s.object, s.estimator, s.policy, s.run): s for s in run_stops(results, (threshold,))}
    runs: list[dict[str, Any]] = []
    for key, rows in groups.items():
        index = np.array(rows)
        last = index[np.argmax(cols["touch"][index])]
        conf = float(confidence[last])
        runs.append(
            {
                "object": key[0],
                "estimator": key[1],
                "policy": key[2],
                "run": key[3],
                "touches": int(cols["touch"][last]),
                "rotation_deg": _finite(rotation[last]),
                "floor_deg": _finite(cols["crb_rotation_deg"][last]),
                "position_mm": _finite(cols["position_error_m"][last] * 1e3),
                "adi_mm": _finite(cols["adi_m"][last] * 1e3),
                "confidence": None if math.isnan(conf) else round(conf, 3),
                "modes": None if math.isnan(cols["modes"][last]) else int(cols["modes"][last]),
                "misses": int(np.sum(cols["missed_rays"][index])),
                "success": bool(success(rotation[last], cols["position_error_m"][last])),
                "confident_wrong": int(np.sum(wrong[index])),
                **_stop_entry(stops.get(key)),
            }
        )
    for failed in results.failures:
        runs.append(
            {
                "object": failed["object"],
                "estimator": failed["estimator"],
                "policy": failed["policy"],
                "run": int(failed["run"]),
                "failure": failed["failure"],
            }
        )
    return runs


def _embedded(runs: list[dict[str, Any]], available: set[Key], limit: int) -> set[Key]:
    """The episodes whose replay the page holds: all of them, or ``limit`` with the worst first.

    Over the limit: the wrong stops and the confidently wrong runs (wrong stops first,
    then most confident touches), then the failed ones (largest rotation error first),
    then runs spread evenly over the rest.
    """
    keyed = [(r, (r["object"], r["estimator"], r["policy"], r["run"])) for r in runs if "failure" not in r]
    keyed = [(r, k) for r, k in keyed if k in available]
    if len(keyed) <= limit:
        return {k for _, k in keyed}
    # A wrong stop is the failure that matters most: those first, then the confidently wrong.
    wrong = sorted(
        (x for x in keyed if x[0]["confident_wrong"] or x[0].get("stop_success") is False),
        key=lambda x: (x[0].get("stop_success") is not False, -x[0]["confident_wrong"]),
    )
    failed = sorted(
        (x for x in keyed if not x[0]["confident_wrong"] and not x[0]["success"]),
        key=lambda x: -(x[0]["rotation_deg"] or 0.0),
    )
    # At least one of each kind where the limit allows any: a page of one replay shows the worst.
    chosen = [k for _, k in wrong[: max(1, limit // 2)]]
    chosen += [k for _, k in failed[: max(0, max(1, (3 * limit) // 4) - len(chosen))]]
    rest = [k for _, k in keyed if k not in set(chosen)]
    room = limit - len(chosen)
    if room > 0 and rest:
        chosen += [rest[i] for i in np.unique(np.linspace(0, len(rest) - 1, room).round().astype(int))]
    return set(chosen)


def report_data(
    results: Results, folder: Path, limit: int = REPORT_REPLAYS, stop_at: float = STOP_THRESHOLDS[0]
) -> dict[str, Any]:
    """What report.html draws: the curves, the calibration, every run (with its stop at
    ``stop_at``), and up to ``limit`` replays."""
    runs = _runs(results, stop_at)
    stored = stored_episodes(folder)
    keep = _embedded(runs, set(stored), limit)
    replays = read_replays(folder, keep)
    return {
        "limit": limit,
        "figures": {"curves": _curves(results), "calibration": _calibration(results)},
        "runs": runs,
        "replays": {"/".join(map(str, key)): replays[key] for key in replays if key in keep},
        "meshes": read_meshes(folder) if keep else {},
        "stored": len(stored),
        "stop_at": stop_at,
    }


def report_page(results: Results, folder: Path, markdown: str, limit: int = REPORT_REPLAYS) -> str:
    """report.html's text: the Answer, the figures, the runs with their replays, then the summary."""
    data = report_data(results, folder, limit)
    head, answer, rest = _split_answer(markdown)
    shown = len(data["replays"])
    if data["stored"] == 0:
        replays = (
            "This sweep stored no replays (it ran before version 0.6.0, or with <code>--no-replay</code>)."
        )
    elif shown < len(data["runs"]):
        replays = (
            f"The page holds {shown} of the {data['stored']} stored replays: the confidently wrong and "
            "failed runs first, then runs spread over the rest; the others open with "
            "<code>activetouch view</code>."
        )
    else:
        replays = "Every run's replay is on this page."
    body = (
        f"<header>{markdown_html(head)}</header>\n"
        f'<section class="at-answer" id="answer">{markdown_html(answer)}</section>\n'
        '<section id="figures"><h2>Figures</h2>'
        "<p>Hover a point for its run count and interval.</p>"
        '<div class="at-figures" id="figures-body"><p class="at-loading">Drawing the figures…</p></div>'
        '<div id="calibration-body"></div></section>\n'
        '<section id="runs"><h2>Runs</h2>'
        f"<p>Every episode at its last touch; red rows were confident (≥ {CONFIDENT:g}) and more than "
        f"{FAILURE_DEG:g}° off at some touch. <b>stop</b>: the first touch at confidence ≥ "
        f"{data['stop_at']:g}, where a robot would have acted, and its rotation error (bold red: not a "
        f"success). Click a run to replay it, from its stop where it has one. {replays}</p>"
        '<div id="replay" hidden></div><div id="runs-body"><p class="at-loading">Building the table of '
        "runs…</p></div></section>\n"
        f'<section id="details">{markdown_html(rest)}</section>'
    )
    title = head.splitlines()[0].lstrip("# ") if head else "activetouch report"
    return _page(title, body, data, "report.js")


def write_report_page(results: Results, out: Path, markdown: str) -> Path:
    """Write ``out/report.html`` from the results and the text of summary.md."""
    path = Path(out) / REPORT
    replace_text(path, report_page(results, Path(out), markdown))
    return path


# --- one episode, a live session ---------------------------------------------------------------


def _title(key: Key) -> str:
    return f"{key[0]} · {key[1]} · {key[2]} · run {key[3]}"


def episode_page(replay: dict[str, Any], mesh: dict[str, Any], title: str) -> str:
    """One episode's page: its scene with the slider, the numbers and their curves."""
    body = f'<h1>{html.escape(title)}</h1><div id="replay"></div>'
    return _page(title, body, {"replay": replay, "mesh": mesh, "title": title}, "episode.js")


def write_episode_page(folder: str | Path, key: Key, path: str | Path | None = None) -> Path:
    """Write one stored episode's page (default ``folder/replay/<object>-<estimator>-<policy>-<run>.html``).

    Raises
    ------
    InputError
        The folder stored no replays, or none of this episode (the message lists what it has).
    """
    out = Path(folder)
    if not (out / "results.csv").is_file():
        raise InputError(f"no results.csv in {out}: give the folder a sweep wrote")
    replays = read_replays(out, {key})
    if not replays and not stored_episodes(out):
        raise InputError(
            f"{out} stored no replays: rerun the sweep with activetouch 0.6.0 or later (without --no-replay)"
        )
    if key not in replays:
        stored = stored_episodes(out)
        objects = sorted({k[0] for k in stored})
        estimators = sorted({k[1] for k in stored})
        policies = sorted({k[2] for k in stored})
        runs = sorted({k[3] for k in stored})
        raise InputError(
            f"no replay of {_title(key)} in {out}; it has objects {', '.join(objects)}, estimators "
            f"{', '.join(estimators)}, policies {', '.join(policies)}, runs {runs[0]}-{runs[-1]}"
        )
    meshes = read_meshes(out)
    if key[0] not in meshes:
        raise InputError(f"{out}/replay/meshes.json has no mesh of {key[0]}; rerun the sweep")
    file = Path(path) if path is not None else out / "replay" / f"{key[0]}-{key[1]}-{key[2]}-{key[3]}.html"
    if file.is_dir():
        raise InputError(f"--out names a folder, {str(file)!r}; give a file such as run.html")
    if not file.parent.is_dir():
        raise InputError(f"--out: the folder {str(file.parent)!r} does not exist")
    replace_text(file, episode_page(replays[key], meshes[key[0]], _title(key)))
    return file


def live_page(
    title: str, scene: dict[str, Any], mesh: dict[str, Any], scene_url: str, interval_ms: int
) -> str:
    """A live session's page: the scene now, fetched again from ``scene_url`` as touches arrive."""
    body = f'<h1>{html.escape(title)}</h1><p class="at-status" id="status">live</p><div id="replay"></div>'
    data = {"scene": scene, "mesh": mesh, "title": title, "scene_url": scene_url, "interval_ms": interval_ms}
    return _page(title, body, data, "live.js")
