"""Update-latency benchmarks of the estimators (``activetouch bench``): TIQF and the bank,
a dense batch of contacts, and the bank from no orientation."""

from __future__ import annotations

import copy
import math
import platform
import time
from typing import Any

import numpy as np

from .._jit import acceleration
from ..estimation.tiqf import register_to_model
from ..objects.model import ObjectModel
from .latency import BareEmbree, RayRecorder, paper_start

__all__ = ["dense_update_latency", "global_update_latency", "update_latency"]


def update_latency(
    model: ObjectModel, contacts: int = 15, *, repetitions: int = 30, seed: int = 0, noise: float = 0.005
) -> dict[str, Any]:
    """Per-touch estimator update time, ``hypotheses`` against ``tiqf``, in the same run.

    Each repetition is a fresh seeded episode of random touches from the paper's
    initial error (±30 deg / ±50 mm): the ``hypotheses`` bank is updated touch by
    touch from the third contact, and the update at ``contacts`` contacts is timed;
    TIQF registers the same ``contacts`` contacts from the initial pose.

    Returns
    -------
    dict
        ``hypotheses_median_s``, ``tiqf_median_s``, their ``ratio``, the inputs and
        the machine.
    """
    from ..estimation.hypotheses import HypothesisFilter
    from ..estimation.log import EvidenceLog
    from ..estimation.prior import PosePrior
    from ..planning.candidates import CandidateSampler
    from ..sensors import SimulatedSensor, random_touch

    if isinstance(repetitions, bool) or not isinstance(repetitions, int) or repetitions < 1:
        from ..errors import InputError

        raise InputError(f"repetitions must be an integer >= 1; received {repetitions!r}")
    # The searches as a session that has run a while has them (ObjectModel.point_tree).
    model.prepare_search()
    bank_times, tiqf_times = [], []
    rays: list[int] = []
    calls: list[int] = []
    bare_times: list[float] = []
    bare = BareEmbree(model) if model.ray_backend == "embree" else None
    for rep in range(repetitions):
        rng = np.random.default_rng([seed, rep])
        truth, initial = paper_start(seed + rep, rng)
        sensor = SimulatedSensor(model, truth, noise, rng)
        sampler = CandidateSampler(model, 1)
        bank = HypothesisFilter(model, PosePrior.uniform(initial, math.radians(30), 0.05), seed=rep)
        log = EvidenceLog()
        while len(log.contacts) < contacts:
            pose = bank.result.pose if bank.result else initial
            if random_touch(sensor, sampler, pose, rng, log) is None or len(log.contacts) < 3:
                continue
            touches = log.touches(noise)
            twin = copy.copy(bank)  # the same update again, untimed, for its rays
            start = time.perf_counter()
            bank.update(touches)
            if len(log.contacts) == contacts:
                bank_times.append(time.perf_counter() - start)
                if bare is not None:
                    with RayRecorder(model) as recorder:
                        twin.update(touches)
                    rays.append(recorder.rays())
                    calls.append(sum(len(b) for b in recorder.batches.values()))
                    bare_times.append(bare.seconds([b for v in recorder.batches.values() for b in v]))
        points = log.contacts
        start = time.perf_counter()
        register_to_model(model, points, initial)
        tiqf_times.append(time.perf_counter() - start)
    h, t = float(np.median(bank_times)), float(np.median(tiqf_times))
    rays_cast: dict[str, Any] = {}
    if bare_times:
        rays_cast = {
            "rays_per_update": float(np.median(rays)),
            "ray_calls_per_update": float(np.median(calls)),
            "bare_embree_median_s": float(np.median(bare_times)),
            "bare_ratio": h / float(np.median(bare_times)),
        }
    return {
        "object": model.name,
        "contacts": contacts,
        "repetitions": repetitions,
        "hypotheses_median_s": h,
        "tiqf_median_s": t,
        "ratio": h / t,
        **rays_cast,
        "ray_backend": model.ray_backend,
        "acceleration": acceleration(),
        "machine": platform.machine(),
    }


def dense_update_latency(
    model: ObjectModel,
    counts: tuple[int, ...] = (10, 100, 1_000, 10_000),
    *,
    repetitions: int = 3,
    seed: int = 0,
    noise: float = 0.001,
    probe_radius: float = 0.0,
) -> dict[str, Any]:
    """One batch update of a fresh bank for each count of contacts, their checks included.

    What :meth:`TouchSession.add_contacts` costs (the session adds only its own unit
    check): the contacts are noisy first hits of seeded rays drawn at the truth (a
    tactile array's worth of touches, or a file's), validated into ``Touches`` and
    given to a fresh bank at the paper's initial error (±30 deg / ±50 mm).
    ``probe_radius``: a ball's centres, with the ball's model.

    Returns
    -------
    dict
        Per count, the median and worst time (s) over ``repetitions``; the inputs and
        the machine.
    """
    from ..estimation.hypotheses import HypothesisFilter
    from ..estimation.log import EvidenceLog
    from ..estimation.prior import PosePrior
    from ..planning.candidates import CandidateSampler
    from ..sensors import SimulatedSensor

    results: dict[str, Any] = {}
    warm = True  # one untimed update first: the compiled kernels' caches and the model's trees
    for count in counts:
        times = []
        for rep in range(repetitions):
            rng = np.random.default_rng([seed, count, rep])
            truth, initial = paper_start(seed + rep, rng)
            rays = CandidateSampler(model, count, probe_radius=probe_radius).draw(truth, rng)
            sensor = SimulatedSensor(model, truth, noise, rng, probe_radius=probe_radius)
            log = EvidenceLog()
            for o, d in zip(rays.origins, rays.directions, strict=True):
                log.add_contact(sensor.touch(o, d), None, o, d)
            prior = PosePrior.uniform(initial, math.radians(30), 0.05)
            for timed in (False, True) if warm else (True,):
                bank = HypothesisFilter(model, prior, seed=rep, probe_radius=probe_radius)
                fresh = EvidenceLog.from_dict(log.to_dict(), "benchmark")  # nothing validated yet
                start = time.perf_counter()
                bank.update(fresh.touches(noise))
                if timed:
                    times.append(time.perf_counter() - start)
            warm = False
        results[str(count)] = {"median_s": float(np.median(times)), "worst_s": float(np.max(times))}
    return {
        "object": model.name,
        "repetitions": repetitions,
        "probe_radius": probe_radius,
        "results": results,
        "ray_backend": model.ray_backend,
        "acceleration": acceleration(),
        "machine": platform.machine(),
    }


def global_update_latency(
    model: ObjectModel,
    contacts: tuple[int, ...] = (5, 15, 30),
    *,
    repetitions: int = 10,
    seed: int = 0,
    noise: float = 0.005,
    half_extent: float = 0.05,
) -> dict[str, Any]:
    """Per-touch ``hypotheses`` update with an unknown orientation beside the ±30 deg prior, same run.

    Each repetition draws a true pose and runs two banks on their own random
    touches aimed where their prior lets the object be: one with
    :meth:`PosePrior.unknown_orientation` (the centroid uniform in
    ``± half_extent``), one with the paper's ±30 deg / ±50 mm Gaussian. Every
    update from the third contact on is timed; the report has, per prior, the
    median and the worst update at each of ``contacts``, and the worst of all.
    """
    from ..estimation.hypotheses import HypothesisFilter
    from ..estimation.log import EvidenceLog
    from ..estimation.prior import PosePrior
    from ..planning.candidates import CandidateSampler
    from ..sensors import SimulatedSensor, random_touch

    if isinstance(repetitions, bool) or not isinstance(repetitions, int) or repetitions < 1:
        from ..errors import InputError

        raise InputError(f"repetitions must be an integer >= 1; received {repetitions!r}")
    model.prepare_search()
    last = max(contacts)
    times: dict[str, dict[int, list[float]]] = {k: {n: [] for n in contacts} for k in ("global", "local")}
    worst = {"global": 0.0, "local": 0.0}
    for rep in range(repetitions):
        rng = np.random.default_rng([seed, rep])
        truth, initial = paper_start(seed + rep, rng)
        centroid = truth.rotation @ model.centroid
        priors = {
            "global": PosePrior.unknown_orientation(
                centroid + rng.uniform(-1, 1, 3) * half_extent, half_extent
            ),
            "local": PosePrior.uniform(initial, math.radians(30), 0.05),
        }
        for kind, prior in priors.items():
            run_rng = np.random.default_rng([seed, rep, len(kind)])
            sensor, sampler, log = (
                SimulatedSensor(model, truth, noise, run_rng),
                CandidateSampler(model, 1),
                EvidenceLog(),
            )
            bank = HypothesisFilter(model, prior, seed=rep)
            while len(log.contacts) < last:
                if random_touch(sensor, sampler, prior, run_rng, log) is None or len(log.contacts) < 3:
                    continue
                touches = log.touches(noise)
                start = time.perf_counter()
                bank.update(touches)
                elapsed = time.perf_counter() - start
                worst[kind] = max(worst[kind], elapsed)
                if len(log.contacts) in times[kind]:
                    times[kind][len(log.contacts)].append(elapsed)
    return {
        "object": model.name,
        "repetitions": repetitions,
        "half_extent_m": half_extent,
        "results": {
            kind: {
                str(n): {"median_s": float(np.median(v)), "worst_s": float(np.max(v))}
                for n, v in rows.items()
            }
            | {"worst_s": worst[kind]}
            for kind, rows in times.items()
        },
        "ray_backend": model.ray_backend,
        "acceleration": acceleration(),
        "machine": platform.machine(),
    }
