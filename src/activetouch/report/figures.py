"""The report's figures, PNG and PDF, one row of panels per estimator.

* ``fig1_errors``: median position error, rotation error and ADI against touches
  (the paper's Fig. 1), interquartile bands for random and the best policy, each
  policy's median floor dotted on the rotation panel;
* ``fig2_adi_boxes``: ADI per policy at selected touch counts (the paper's Fig. 2);
* ``success_rate`` and ``success_by_object``: the share of runs with rotation < 5 deg
  and position < 5 mm against touches (Wilson bands per object);
* ``error_floor``: the median rotation error over the Cramér-Rao floor;
* ``reliability``: confidence deciles against the observed success rate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .metrics import SUCCESS_POSITION_M, SUCCESS_ROTATION_DEG, success
from .results import METRICS, SUMMARY_TOUCHES, Results
from .statistics import (
    CALIBRATION_TOUCHES,
    CONFIDENT,
    calibration_groups,
    median_or_nan,
    quartile_series,
    success_counts,
    wilson_interval,
)

__all__ = ["FIGURES"]


def _save(fig: Any, out: Path, stem: str) -> list[Path]:
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    fig.savefig(paths[0], dpi=150, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    return paths


class _Style(NamedTuple):
    """What the figures share: pyplot (on Agg), the touch counts, a colour per policy, a
    row of panels per estimator, and the policies whose spread is shaded."""

    plt: Any
    touches: NDArray[np.int64]
    colours: dict[str, Any]
    rows: int
    banded: list[str]


def _figure_setup(results: Results) -> _Style:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    palette = plt.get_cmap("tab10")
    colours = {policy: palette(i % 10) for i, policy in enumerate(results.policies)}
    touches = results.touches
    return _Style(plt, touches, colours, len(results.estimators), _banded_policies(results, touches))


def _errors_figure(results: Results, out: Path) -> list[Path]:
    """``fig1_errors``: median errors against touches, interquartile bands, the median floor."""
    plt, touches, colours, rows, banded = _figure_setup(results)
    written: list[Path] = []
    fig, axes = plt.subplots(rows, 3, figsize=(15, 4.2 * rows), squeeze=False)
    for line, estimator in zip(axes, results.estimators, strict=True):
        for ax, (column, label, units, scale) in zip(line, METRICS[:3], strict=False):
            for policy in results.policies:
                q1, median, q3 = quartile_series(results, column, policy, estimator) * scale
                style = "--" if policy == "random" else "-"
                ax.plot(touches, median, style, color=colours[policy], label=policy, lw=1.8, zorder=3)
                if policy in banded:
                    ax.fill_between(touches, q1, q3, color=colours[policy], alpha=0.15, lw=0, zorder=1)
                if column == "rotation_error_deg":
                    floor = [
                        median_or_nan(results.select(policy, int(t), "crb_rotation_deg", estimator)[1])
                        for t in touches
                    ]
                    ax.plot(touches, floor, ":", color=colours[policy], lw=1.2)
            ax.set_xlabel("number of touches")
            ax.set_ylabel(f"{label} ({units})")
            ax.set_title(
                f"{estimator} (dotted: median floor)" if column == "rotation_error_deg" else estimator
            )
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3)
        line[0].legend(frameon=False)
    fig.suptitle(
        f"{', '.join(results.objects)}: median over runs; bands: interquartile range of "
        f"{' and '.join(banded)}"
    )
    fig.tight_layout()
    written += _save(fig, out, "fig1_errors")
    plt.close(fig)
    return written


def _adi_figure(results: Results, out: Path) -> list[Path]:
    """``fig2_adi_boxes``: ADI per policy at the summary touch counts."""
    plt, touches, colours, rows, _ = _figure_setup(results)
    written: list[Path] = []
    selected = [t for t in SUMMARY_TOUCHES if t in set(touches.tolist())] or [int(touches[-1])]
    fig, axes = plt.subplots(
        rows, len(selected), figsize=(4.2 * len(selected), 4.2 * rows), squeeze=False, sharey="row"
    )
    for line, estimator in zip(axes, results.estimators, strict=True):
        for ax, touch in zip(line, selected, strict=False):
            data = [results.select(p, touch, "adi_m", estimator)[1] * 1e3 for p in results.policies]
            box = ax.boxplot(data, patch_artist=True)
            for patch, policy in zip(box["boxes"], results.policies, strict=False):
                patch.set_facecolor(colours[policy])
                patch.set_alpha(0.5)
            ax.set_xticks(range(1, len(results.policies) + 1), results.policies, rotation=35, ha="right")
            ax.axhline(10, color="grey", lw=0.8, ls=":")
            ax.set_title(f"{estimator}, {touch} touches")
            ax.set_ylabel("ADI (mm)")
            ax.grid(alpha=0.3, axis="y")
    fig.suptitle("ADI per policy (dotted: 1 cm)")
    fig.tight_layout()
    written += _save(fig, out, "fig2_adi_boxes")
    plt.close(fig)
    return written


def _success_figure(results: Results, out: Path) -> list[Path]:
    """``success_rate``: the success rate against touches."""
    plt, touches, colours, rows, _ = _figure_setup(results)
    written: list[Path] = []
    fig, axes = plt.subplots(1, rows, figsize=(6 * rows, 4.2), squeeze=False)
    for ax, estimator in zip(axes[0], results.estimators, strict=True):
        for policy in results.policies:
            rate = []
            for touch in touches:
                hits, total = success_counts(results, policy, int(touch), estimator)
                rate.append(100 * hits / total if total else math.nan)
            style = "--" if policy == "random" else "-"
            ax.plot(touches, rate, style, color=colours[policy], label=policy, lw=1.8)
        ax.set_xlabel("number of touches")
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-2, 102)
        ax.set_title(
            f"{estimator}: rotation < {SUCCESS_ROTATION_DEG:g} deg and position < "
            f"{SUCCESS_POSITION_M * 1e3:g} mm"
        )
        ax.grid(alpha=0.3)
        ax.legend(frameon=False)
    fig.tight_layout()
    written += _save(fig, out, "success_rate")
    plt.close(fig)
    return written


def _success_by_object_figure(results: Results, out: Path) -> list[Path]:
    """``success_by_object``: success against touches per object, with Wilson 95 % bands."""
    plt, touches, colours, rows, banded = _figure_setup(results)
    written: list[Path] = []
    objects = results.objects
    fig, axes = plt.subplots(
        rows, len(objects), figsize=(4.2 * len(objects), 3.8 * rows), squeeze=False, sharey=True
    )
    for line, estimator in zip(axes, results.estimators, strict=True):
        for ax, obj in zip(line, objects, strict=True):
            for policy in results.policies:
                bands = []
                for touch in touches:
                    _, rot = results.select(policy, int(touch), "rotation_error_deg", estimator, obj)
                    _, pos = results.select(policy, int(touch), "position_error_m", estimator, obj)
                    hits = int(np.sum(success(rot, pos)))
                    bands.append(wilson_interval(hits, len(rot)))
                share, lo, hi = (100 * np.array(b) for b in zip(*bands, strict=True))
                style = "--" if policy == "random" else "-"
                ax.plot(touches, share, style, color=colours[policy], label=policy, lw=1.8, zorder=3)
                if policy in banded:
                    ax.fill_between(touches, lo, hi, color=colours[policy], alpha=0.15, lw=0, zorder=1)
            ax.set_title(f"{obj}, {estimator}")
            ax.set_xlabel("number of touches")
            ax.set_ylim(-2, 102)
            ax.grid(alpha=0.3)
        line[0].set_ylabel("success rate (%)")
    axes[0][0].legend(frameon=False, fontsize=8)
    fig.suptitle(
        f"success (rotation < {SUCCESS_ROTATION_DEG:g} deg and position < {SUCCESS_POSITION_M * 1e3:g} mm); "
        f"bands: Wilson 95 % intervals of {' and '.join(banded)}"
    )
    fig.tight_layout()
    written += _save(fig, out, "success_by_object")
    plt.close(fig)
    return written


def _floor_figure(results: Results, out: Path) -> list[Path]:
    """``error_floor``: the error against the floor of the touches taken, pooled over objects."""
    plt, touches, colours, rows, _ = _figure_setup(results)
    from matplotlib.ticker import FuncFormatter, LogLocator

    written: list[Path] = []
    fig, axes = plt.subplots(1, rows, figsize=(6 * rows, 4.2), squeeze=False)
    for ax, estimator in zip(axes[0], results.estimators, strict=True):
        for policy in results.policies:
            to_floor = []
            for touch in touches:
                _, rot = results.select(policy, int(touch), "rotation_error_deg", estimator)
                _, bound = results.select(policy, int(touch), "crb_rotation_deg", estimator)
                to_floor.append(median_or_nan(rot / bound) if len(rot) else math.nan)
            style = "--" if policy == "random" else "-"
            ax.plot(touches, to_floor, style, color=colours[policy], label=policy, lw=1.5)
        ax.axhline(1.0, color="grey", lw=0.8, ls=":")
        ax.set_yscale("log")
        # Plain numbers on the log axis (1, 2, 5, 10), not 2x10^0.
        plain = FuncFormatter(lambda value, _: f"{value:g}")
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        ax.yaxis.set_minor_formatter(plain)
        ax.set_xlabel("number of touches")
        ax.set_ylabel("median rotation error / Cramér-Rao floor")
        ax.set_title(estimator)
        ax.grid(alpha=0.3, which="both")
        ax.legend(frameon=False, fontsize=8)
    fig.suptitle("how close each policy came to what its touches allowed (1: at the floor)")
    fig.tight_layout()
    written += _save(fig, out, "error_floor")
    plt.close(fig)
    return written


def _reliability_figure(results: Results, out: Path) -> list[Path]:
    """``reliability``: the confidence's deciles against the observed success rate (none without one)."""
    plt, _, colours, _, _ = _figure_setup(results)
    written: list[Path] = []
    groups = calibration_groups(results)
    touches_with = [t for t in CALIBRATION_TOUCHES if any(k[2] == t for k in groups)]
    if touches_with:
        fig, axes = plt.subplots(1, len(touches_with), figsize=(4.6 * len(touches_with), 4.4), squeeze=False)
        for ax, touch in zip(axes[0], touches_with, strict=True):
            ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls=":", label="calibrated")
            cals = {p: groups[("all", p, touch)] for p in results.policies if ("all", p, touch) in groups}
            # Marker area in proportion to the estimates in the bin, against the panel's fullest bin,
            # and the count written beside it: at a few runs most bins hold a handful.
            most = max((b[2] for cal in cals.values() for b in cal.bins), default=1)
            for policy, cal in cals.items():
                mean_c = [b[3] for b in cal.bins]
                rate = [b[4] for b in cal.bins]
                sizes = [6 + 150 * b[2] / most for b in cal.bins]
                style = "--" if policy == "random" else "-"
                ax.plot(mean_c, rate, style, color=colours[policy], lw=1.4, label=policy)
                ax.scatter(mean_c, rate, s=sizes, color=colours[policy], zorder=3, alpha=0.8)
                for x, y, b in zip(mean_c, rate, cal.bins, strict=True):
                    ax.annotate(
                        str(b[2]),
                        (x, y),
                        xytext=(4, 3),
                        textcoords="offset points",
                        fontsize=6.5,
                        color=colours[policy],
                    )
            ax.axvline(CONFIDENT, color="#d62728", lw=0.9, ls="--")
            ax.text(
                CONFIDENT - 0.01,
                0.02,
                f"confident ≥ {CONFIDENT:g}",
                color="#d62728",
                fontsize=7.5,
                ha="right",
                va="bottom",
            )
            ax.set_xlim(0, 1)
            ax.set_ylim(-0.02, 1.02)
            ax.set_aspect("equal")
            ax.set_xlabel("mean confidence in the decile")
            ax.set_ylabel("observed success rate")
            ax.set_title(f"{touch} touches")
            ax.grid(alpha=0.3)
        axes[0][0].legend(frameon=False, fontsize=8)
        fig.suptitle(
            "reliability of the confidence (hypotheses; numbers and marker area: estimates in the decile)"
        )
        fig.tight_layout()
        written += _save(fig, out, "reliability")
        plt.close(fig)
    return written


#: The figures of a report, in the order their files are listed.
FIGURES: tuple[Callable[[Results, Path], list[Path]], ...] = (
    _errors_figure,
    _adi_figure,
    _success_figure,
    _success_by_object_figure,
    _floor_figure,
    _reliability_figure,
)


def _banded_policies(results: Results, touches: NDArray[np.int64]) -> list[str]:
    """The policies whose spread a figure shades: random and the best at the last touch count.

    Shading every policy's band makes overlapping mud; the lines still show them all.
    """
    last = int(touches[-1])
    ranked = sorted(
        (
            median_or_nan(results.select(p, last, "rotation_error_deg", results.estimators[-1])[1]),
            p,
        )
        for p in results.policies
        if p != "random"
    )
    chosen = [ranked[0][1]] if ranked else []
    return chosen + (["random"] if "random" in results.policies else [])
