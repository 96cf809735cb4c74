"""The slice check: the Laplace tails against the objective's own slices."""

from __future__ import annotations

import math

import numpy as np
import pytest

import activetouch as at
from activetouch.estimation.bank_options import HypothesesOptions
from activetouch.estimation.evidence import make_touches
from activetouch.estimation.hypotheses import HypothesisFilter
from activetouch.estimation.likelihood import Likelihood
from activetouch.estimation.modes import Mode
from activetouch.estimation.prior import PosePrior
from activetouch.estimation.slices import (
    SLICE_STEPS,
    TOLERANCE_STEPS,
    Slices,
    _segments,
    probe_slices,
    slice_grid,
    widened_sd,
)
from activetouch.geometry import so3
from tests.helpers import pose_from_rotvec, touch_randomly

TOL_R, TOL_T = math.radians(5.0), 0.005


def _random_covariance(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    sd = np.array([0.02, 0.01, 0.005, 0.002, 0.001, 0.0005])
    return (q * sd**2) @ q.T


def test_a_segment_is_the_integral_of_the_exponential_of_a_linear_cost() -> None:
    # Against a fine trapezoid rule: steep, shallow, flat and falling segments, and costs
    # far from zero on either side.
    grid = np.array([[0.0, 0.3, 0.5, 1.5, 2.0, 2.2]])
    cost = np.array([[0.0, 4.0, 4.0, 3.0, 40.0, -2.0]])
    seg = _segments(grid, cost)[0]
    for k in range(5):
        x = np.linspace(grid[0, k], grid[0, k + 1], 200001)
        f = np.interp(x, grid[0], cost[0])
        assert seg[k] == pytest.approx(np.trapezoid(np.exp(-f), x), rel=1e-6)


def test_the_grid_reaches_the_tolerance_where_it_says() -> None:
    rng = np.random.default_rng(3)
    rot = so3.exp(rng.normal(size=(1, 3)))[0]
    centroid = np.array([0.02, -0.01, 0.03])
    grid = slice_grid(_random_covariance(rng), rot, centroid, TOL_R, TOL_T)
    assert np.all(grid.live)
    u = np.array([0.1, 0.2, 0.3])
    origin = u - rot @ centroid
    for k in range(6):
        step = grid.reach[k] * grid.vectors[:, k]
        turned = so3.exp(step[None, :3])[0] @ rot
        angle = so3.angle(turned @ rot.T)
        moved = np.linalg.norm(u + step[3:] - turned @ centroid - origin)
        # First order: one of the two meets its tolerance, the other stays within its own.
        assert max(angle / TOL_R, moved / TOL_T) == pytest.approx(1.0, abs=0.01)
        # Every listed step is a point of the grid, on both sides, and 0 is the middle.
        points = np.concatenate(
            [np.asarray(SLICE_STEPS) * grid.sd[k], np.asarray(TOLERANCE_STEPS) * grid.reach[k]]
        )
        for p in points:
            assert np.min(np.abs(grid.grid[k] - p)) < 1e-15 and np.min(np.abs(grid.grid[k] + p)) < 1e-15
        assert grid.grid[k, grid.grid.shape[1] // 2] == 0.0


def _grid_for(sd: float, reach: float) -> np.ndarray:
    side = np.sort(np.concatenate([np.asarray(SLICE_STEPS) * sd, np.asarray(TOLERANCE_STEPS) * reach]))
    return np.concatenate([-side[::-1], [0.0], side])[None]


def test_a_quadratic_slice_leaves_the_deviation_and_a_wider_one_is_found() -> None:
    sd, reach = np.array([1.0]), np.array([2.5])
    grid = _grid_for(1.0, 2.5)
    same = widened_sd(grid, 0.5 * grid**2, sd, reach)
    assert same[0] == 1.0
    # A Gaussian objective 1.7 times as wide: the bisection finds its width (the same grid).
    wide = widened_sd(grid, 0.5 * (grid / 1.7) ** 2, sd, reach)
    assert wide[0] == pytest.approx(1.7, rel=1e-6)
    # Never narrowed: a steeper slice, or a cliff, keeps the Laplace width.
    assert widened_sd(grid, 2.0 * grid**2, sd, reach)[0] == 1.0
    assert widened_sd(grid, np.where(np.abs(grid) > 1.0, 50.0, 0.5 * grid**2), sd, reach)[0] == 1.0


def test_a_plateau_beyond_the_core_moves_the_mass_out_of_the_tolerance() -> None:
    # The objective rises as the Gaussian near the mode, then stays 0.1 nat up out to
    # twice the tolerance on one side (a contact at the edge of a flat).
    sd, reach = np.array([1.0]), np.array([20.0])
    grid = _grid_for(1.0, 20.0)
    rise = np.where(grid < -1.0, 0.1, 0.5 * grid**2)
    wide = widened_sd(grid, rise, sd, reach)
    assert wide[0] > 10.0
    # The widened Gaussian's mass beyond the tolerance is the plateau's share of the line:
    # by a fine numeric integral of the same piecewise-linear slice.
    x = np.linspace(grid[0, 0], grid[0, -1], 400001)
    f = np.interp(x, grid[0], rise[0])
    share = np.trapezoid(np.where(np.abs(x) > 20.0, np.exp(-f), 0.0), x) / np.trapezoid(np.exp(-f), x)
    g = np.interp(x, grid[0], 0.5 * (grid[0] / wide[0]) ** 2)
    gaussian = np.trapezoid(np.where(np.abs(x) > 20.0, np.exp(-g), 0.0), x) / np.trapezoid(np.exp(-g), x)
    assert gaussian == pytest.approx(share, rel=1e-4)


def test_seeds_are_the_points_flatter_than_the_gaussian() -> None:
    rot = np.repeat(np.eye(3)[None], 4, axis=0)
    u = np.arange(12.0).reshape(4, 3)
    # Near the mode (not beyond), beyond and flat, beyond and steep, below the mode.
    rise = np.array([0.1, 0.5, 8.0, -3.0])
    beyond = np.array([False, True, True, False])
    slices = Slices(rot, u, rise, beyond, ())
    _, seeds = slices.seeds()
    assert seeds.tolist() == [u[1].tolist(), u[3].tolist()]


def test_the_slices_are_the_objective_along_the_covariances_directions(potato: at.ObjectModel) -> None:
    truth = pose_from_rotvec([0.2, -0.4, 0.1], [0.0, 0.05, 0.1])
    contacts, origins, directions, _ = touch_randomly(potato, truth, 12, 0.001, seed=2)
    touches = make_touches(contacts, origins, directions, noise=0.001)
    prior = PosePrior.uniform(truth, math.radians(20), 0.03)
    like = Likelihood(potato, prior, touches, HypothesesOptions())
    cov = _random_covariance(np.random.default_rng(0)) * 0.01
    mode = Mode(truth.quaternion, truth.translation, cov, 0.0, 0.0, 1.0)
    slices = probe_slices(like, [mode], TOL_R, TOL_T)
    grid = slice_grid(cov, truth.rotation, potato.centroid, TOL_R, TOL_T)
    centre = truth.translation + truth.rotation @ potato.centroid
    base = like.system(truth.rotation[None], centre[None], use_rays=True).cost[0]
    k, j = 4, 3  # direction 4, a step out of the middle
    step = grid.grid[k, j] * grid.vectors[:, k]
    rot = so3.exp(step[None, :3]) @ truth.rotation
    cost = like.system(rot, (centre + step[3:])[None], use_rays=True).cost[0]
    points = grid.grid.shape[1]
    assert slices.rise[k * points + j] == pytest.approx(cost - base, abs=1e-9)
    assert slices.rise[k * points + points // 2] == 0.0


def test_the_slice_check_never_raises_the_confidence_and_leaves_a_quadratic_basin(
    potato: at.ObjectModel,
) -> None:
    # Many contacts about a smooth part: the objective is quadratic out to the tolerance,
    # and the check leaves the confidence within a few thousandths; across updates it is
    # never above the Laplace one.
    truth = pose_from_rotvec([0.3, 0.1, -0.2], [0.01, 0.0, 0.12])
    start = pose_from_rotvec([0.35, 0.15, -0.2], list(truth.translation + 0.01))
    prior = PosePrior.uniform(start, math.radians(30), 0.05)
    off = HypothesesOptions(slice_search=False, slice_confidence=False)
    on = HypothesesOptions(slice_search=False)
    banks = [HypothesisFilter(potato, prior, o, seed=1) for o in (off, on)]
    contacts, origins, directions, _ = touch_randomly(potato, truth, 25, 0.002, seed=7)
    confidences = []
    for n in (8, 12, 18, 25):
        touches = make_touches(contacts[:n], origins[:n], directions[:n], noise=0.002)
        a, b = (bank.update(touches) for bank in banks)
        assert b.confidence <= a.confidence + 1e-12
        confidences.append((a.confidence, b.confidence))
    laplace, sliced = confidences[-1]
    assert laplace > 0.9
    assert sliced == pytest.approx(laplace, abs=0.01)
