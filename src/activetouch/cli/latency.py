"""Decision-latency benchmarks of the planner (``activetouch bench``), and the timing helpers they share.

For each candidate count, one decision is timed ``repetitions`` times: the batched
planner (with its phases) and, in the same run, the same decision with the
look-ahead and scoring done by a plain Python loop over candidates.
"""

from __future__ import annotations

import math
import platform
import time
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .._jit import acceleration
from ..estimation import quaternion_filter
from ..estimation.information import information_rows
from ..estimation.quaternion_filter import pseudo_measurement_matrix
from ..estimation.tiqf import RegistrationResult, register_to_model
from ..geometry.pose import Pose
from ..geometry.quaternion import (
    align_sign,
    quaternion_from_rotation,
    rotation_from_quaternion,
)
from ..objects.model import ObjectModel
from ..planning.criteria import get_criterion
from ..planning.hits import hit_probability
from ..planning.models import GaussianModel
from ..planning.planner import NextBestTouch
from ..planning.proposal import PHASES

__all__ = [
    "BareEmbree",
    "RayRecorder",
    "decision_latency",
    "loop_decision",
    "mixture_latency",
    "paper_start",
]


class RayRecorder:
    """Records every ray batch a model casts, by entry point, while in a ``with`` block.

    ``cast`` batches (the candidates' first hits, the test of fit) are kept in the
    object frame, as the ray caster sees them; ``first_triangles`` batches (the
    estimator's hypotheses, the hit probabilities) already are.
    """

    def __init__(self, model: ObjectModel) -> None:
        self.model = model
        self.batches: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"cast": [], "first_triangles": []}

    def __enter__(self) -> RayRecorder:
        model, cast, first = self.model, self.model.cast, self.model.first_triangles

        def record_cast(
            origins: np.ndarray, directions: np.ndarray, pose: Pose | None = None, *, radius: float = 0.0
        ) -> Any:
            if pose is None:
                self.batches["cast"].append((origins.copy(), directions.copy()))
            else:
                rot = pose.rotation
                self.batches["cast"].append(((origins - pose.translation) @ rot, directions @ rot))
            return cast(origins, directions, pose, radius=radius)

        def record_first(origins: np.ndarray, directions: np.ndarray, *, radius: float = 0.0) -> Any:
            self.batches["first_triangles"].append((origins.copy(), directions.copy()))
            return first(origins, directions, radius=radius)

        model.cast = record_cast  # type: ignore[method-assign]
        model.first_triangles = record_first  # type: ignore[method-assign]
        return self

    def __exit__(self, *exc: object) -> None:
        del self.model.cast, self.model.first_triangles

    def clear(self) -> None:
        """Forget the batches recorded so far."""
        for batches in self.batches.values():
            batches.clear()

    def rays(self, kind: str | None = None) -> int:
        """Rays recorded (of one entry point, or all)."""
        kinds = [kind] if kind is not None else list(self.batches)
        return sum(len(o) for k in kinds for o, _ in self.batches[k])


class BareEmbree:
    """The mesh in an Embree scene of its own: the cost of a ray cast with nothing around it.

    ``seconds(batches)`` casts the same batches, in the same calls, with nothing but
    the float32 conversion Embree needs: the limit a phase's ray casting is
    measured against.
    """

    def __init__(self, model: ObjectModel) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self.scene, model.vertices[model.faces].astype(np.float32))

    def first_triangles(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """The first triangle each object-frame ray hits (-1: none), shape (n,)."""
        return np.asarray(self.scene.run(origins.astype(np.float32), directions.astype(np.float32)))

    def seconds(self, batches: list[tuple[np.ndarray, np.ndarray]]) -> float:
        """Wall time of casting ``batches`` (object frame), one Embree call each."""
        start = time.perf_counter()
        for origins, directions in batches:
            self.first_triangles(origins, directions)
        return time.perf_counter() - start


def paper_start(truth_seed: int, rng: np.random.Generator) -> tuple[Pose, Pose]:
    """A uniform true orientation at the origin and the paper's ±30 deg / ±50 mm initial estimate."""
    truth = Pose(quaternion_from_rotation(Rotation.random(random_state=truth_seed)), np.zeros(3))
    error = Rotation.from_euler("xyz", rng.uniform(-30, 30, 3), degrees=True)
    initial = Pose(
        quaternion_from_rotation(error * rotation_from_quaternion(truth.quaternion)),
        rng.uniform(-0.05, 0.05, 3),
    )
    return truth, initial


def _situation(model: ObjectModel, contacts: int, seed: int) -> tuple[RegistrationResult, np.ndarray]:
    """A registration mid-episode: noisy contacts from a perturbed start."""
    rng = np.random.default_rng(seed)
    q = quaternion_from_rotation(Rotation.random(random_state=seed))
    true = Pose(q, np.zeros(3))
    local = model.surface_points[rng.choice(len(model.surface_points), contacts, replace=False)]
    points = true.apply(local) + rng.normal(scale=0.005, size=local.shape)
    error = Rotation.from_rotvec(rng.normal(scale=0.2, size=3))
    start = Pose(
        quaternion_from_rotation(error * rotation_from_quaternion(q)), rng.normal(scale=0.02, size=3)
    )
    return register_to_model(model, points, start), points


def loop_decision(
    planner: NextBestTouch,
    estimate: RegistrationResult,
    contacts: np.ndarray,
    rng: np.random.Generator,
    prior: Any = None,
) -> int:
    """The planner's decision with look-ahead and scoring in a Python loop over candidates."""
    if isinstance(planner.scoring, GaussianModel):
        return _loop_decision_6d(planner, estimate, contacts, rng, prior)
    cands = planner.candidates(estimate.pose, rng)
    score = get_criterion(planner.criterion, alpha=planner.alpha)
    last = len(contacts) - 1
    best, best_score = 0, -math.inf
    for k in range(len(cands)):
        h = pseudo_measurement_matrix(
            cands.contacts[k] - contacts[last], cands.model_points[k] - estimate.model_points[last]
        )[None]
        x, cov, _ = quaternion_filter.update_information(
            estimate.quaternion, estimate.quaternion_covariance, h, planner.tiqf_options.rho
        )
        value = float(
            score(
                align_sign(x, estimate.quaternion), cov, estimate.quaternion, estimate.quaternion_covariance
            )
        )
        if value > best_score:
            best, best_score = k, value
    return best


def _loop_decision_6d(
    planner: NextBestTouch,
    estimate: RegistrationResult,
    contacts: np.ndarray,
    rng: np.random.Generator,
    prior: Any,
) -> int:
    """The 6-D decision one candidate at a time: explicit posterior, registry score, one hit test each.

    The choice among the shortlist follows the planner's own hit rule.
    """
    pose = estimate.pose
    cands = planner.candidates(pose, rng)
    score = get_criterion(planner.criterion, alpha=planner.alpha)
    info = planner.gaussian.information(pose, contacts, prior)
    cov = np.asarray(np.linalg.inv(info), dtype=np.float64)
    u = pose.translation + pose.rotation @ planner.model.centroid
    values = np.empty(len(cands))
    for k in range(len(cands)):
        g = information_rows(cands.contacts[k : k + 1], cands.normals[k : k + 1], u)[0] / planner.noise
        post = np.asarray(np.linalg.inv(info + np.outer(g, g)), dtype=np.float64)
        values[k] = float(score(np.zeros(6), post, np.zeros(6), cov))
    rule = planner.hit_rule
    short = rule.shortlisted(values)
    probability = np.array(
        [
            hit_probability(
                planner.model, pose, cov, cands.origins[k : k + 1], cands.directions[k : k + 1], rule.samples
            )[0]
            for k in short
        ]
    )
    return rule.choose(short, values[short], probability)[0]


def _decision_rays(
    model: ObjectModel,
    planner: NextBestTouch,
    estimate: Any,
    points: np.ndarray,
    seed: int,
    prior: Any,
    decisions: int = 10,
) -> dict[str, Any]:
    """Rays per phase of a few (untimed) decisions, and a bare Embree cast of the same batches.

    The decisions' batches are cast in turn, once to warm the scene, then once more
    timed: each timed cast follows a different batch, as in the planner. Replaying
    one batch over and over would find the tree nodes its rays visit still in the
    core's cache, which no decision does: on the bunny a replayed batch of 2,200
    candidate rays took about 0.36 ms, a different batch each time about 0.48 ms.
    """
    if model.ray_backend != "embree":
        return {}
    recorded = []
    for k in range(decisions):
        with RayRecorder(model) as recorder:
            planner.propose(estimate, points, np.random.default_rng(seed + k), prior=prior)
        recorded.append({kind: list(batches) for kind, batches in recorder.batches.items()})
    bare = BareEmbree(model)
    out: dict[str, Any] = {}
    # The candidates' first hits go through cast, the hit probabilities through first_triangles.
    for phase, kind in (("raycast", "cast"), ("hits", "first_triangles")):
        rays = [sum(len(o) for o, _ in batches[kind]) for batches in recorded]
        out[f"{phase}_rays"] = int(np.median(rays))
        if not rays[0]:
            out[f"{phase}_bare_s"] = 0.0
            continue
        for batches in recorded:
            bare.seconds(batches[kind])
        out[f"{phase}_bare_s"] = float(np.median([bare.seconds(batches[kind]) for batches in recorded]))
    return out


def decision_latency(
    model: ObjectModel,
    candidate_counts: list[int],
    *,
    criterion: str = "kl",
    belief: str = "tiqf",
    repetitions: int = 30,
    contacts: int = 10,
    seed: int = 0,
    loop_budget_s: float = 20.0,
    progress: Any = None,
) -> dict[str, Any]:
    """Median decision time per candidate count, per phase, and of the plain loop.

    Parameters
    ----------
    model : ObjectModel
    candidate_counts : list of int
    criterion : str
    belief : {"tiqf", "6d"}
        What the criterion scores (see :class:`~activetouch.planning.planner.NextBestTouch`).
    repetitions : int
        Timed decisions per count for the batched planner.
    contacts : int
        Contacts already registered when the decision is made.
    seed : int
    loop_budget_s : float
        The plain loop is repeated ``repetitions`` times or as often as fits this
        many seconds per count, at least 3 times (it is slow by design).
    progress : callable, optional
        Called with a short text after each count.

    Returns
    -------
    dict
        JSON-ready: the machine, the model, and per count ``median_s``,
        ``<phase>_median_s`` for each phase, ``loop_median_s``, ``loop_repetitions``
        and ``speedup`` (loop over batched).
    """
    from ..estimation.prior import PosePrior
    from ..planning.options import PlannerOptions

    estimate, points = _situation(model, contacts, seed)
    needs_prior = NextBestTouch(
        model, criterion, 1, options=PlannerOptions(belief=belief)
    ).scoring.needs_prior
    prior = PosePrior(estimate.pose, 0.3, 0.03) if needs_prior else None
    results: dict[str, Any] = {}
    for count in candidate_counts:
        planner = NextBestTouch(model, criterion, count, options=PlannerOptions(belief=belief))
        rng = np.random.default_rng(seed)
        planner.propose(estimate, points, rng, prior=prior)  # warm caches (ray intersector, trees)
        totals: list[float] = []
        phases: dict[str, list[float]] = {name: [] for name in PHASES}
        for _ in range(repetitions):
            start = time.perf_counter()
            proposal = planner.propose(estimate, points, rng, prior=prior)
            totals.append(time.perf_counter() - start)
            for name in PHASES:
                phases[name].append(proposal.timings[name])
        loops: list[float] = []
        while len(loops) < repetitions and (len(loops) < 3 or sum(loops) < loop_budget_s):
            start = time.perf_counter()
            loop_decision(planner, estimate, points, rng, prior)
            loops.append(time.perf_counter() - start)
        median = float(np.median(totals))
        entry: dict[str, Any] = {"median_s": median}
        entry.update(_decision_rays(model, planner, estimate, points, seed, prior))
        entry.update({f"{name}_median_s": float(np.median(phases[name])) for name in PHASES})
        entry.update(
            {
                "loop_median_s": float(np.median(loops)),
                "loop_repetitions": len(loops),
                "speedup": float(np.median(loops)) / median,
                "rays_drawn": proposal.candidates.drawn,
            }
        )
        results[str(count)] = entry
        if progress is not None:
            progress(f"{count} candidates: {median * 1e3:.2f} ms")
    return {
        "object": model.name,
        "faces": len(model.faces),
        "criterion": criterion,
        "belief": belief,
        "repetitions": repetitions,
        "contacts": contacts,
        "ray_backend": model.ray_backend,
        "acceleration": acceleration(),
        "machine": {"processor": platform.machine(), "python": platform.python_version()},
        "results": results,
    }


def mixture_latency(
    model: ObjectModel,
    candidate_counts: list[int],
    *,
    repetitions: int = 30,
    contacts: int = 10,
    seed: int = 0,
    noise: float = 0.005,
    progress: Any = None,
) -> dict[str, Any]:
    """Median decision time of ``mi`` against ``dopt`` on the same belief, interleaved in the same run.

    The belief is the ``hypotheses`` estimate after ``contacts`` random touches (with
    their misses) from the paper's initial error, so it has the modes such a state has.
    """
    from ..estimation.hypotheses import HypothesisFilter
    from ..estimation.log import EvidenceLog
    from ..estimation.prior import PosePrior
    from ..planning.candidates import CandidateSampler
    from ..planning.planner import make_planner
    from ..sensors import SimulatedSensor, random_touch

    rng = np.random.default_rng(seed)
    truth, initial = paper_start(seed, rng)
    prior = PosePrior.uniform(initial, math.radians(30), 0.05)
    bank = HypothesisFilter(model, prior, seed=seed)
    sensor, sampler, log = (
        SimulatedSensor(model, truth, noise, rng),
        CandidateSampler(model, 1),
        EvidenceLog(),
    )
    while len(log.contacts) < contacts:
        pose = bank.result.pose if bank.result else initial
        if random_touch(sensor, sampler, pose, rng, log) is not None and len(log.contacts) >= 3:
            bank.update(log.touches(noise))
    belief = bank.result
    assert belief is not None
    results: dict[str, Any] = {}
    for count in candidate_counts:
        planners = {
            name: make_planner(model, name, count, belief="6d", noise=noise) for name in ("mi", "dopt")
        }
        times: dict[str, list[float]] = {name: [] for name in planners}
        for planner in planners.values():
            planner.propose(belief, log.contacts, np.random.default_rng(seed), prior=prior)  # warm caches
        for rep in range(repetitions):
            for name, planner in planners.items():
                start = time.perf_counter()
                planner.propose(belief, log.contacts, np.random.default_rng([seed, rep]), prior=prior)
                times[name].append(time.perf_counter() - start)
        mi, dopt = float(np.median(times["mi"])), float(np.median(times["dopt"]))
        results[str(count)] = {"mi_median_s": mi, "dopt_median_s": dopt, "ratio": mi / dopt}
        if progress is not None:
            progress(f"{count} candidates: mi {mi * 1e3:.1f} ms, dopt {dopt * 1e3:.1f} ms")
    return {
        "object": model.name,
        "contacts": contacts,
        "modes": len(belief.modes),
        "repetitions": repetitions,
        "ray_backend": model.ray_backend,
        "acceleration": acceleration(),
        "machine": {"processor": platform.machine(), "python": platform.python_version()},
        "results": results,
    }
