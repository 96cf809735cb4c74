"""The exact swept ball against Bullet's: the same rays, the distribution of the difference.

``python benchmarks/bench_bullet_agreement.py [--rays 10000] [--radii 0.005,0.01]``

For each radius, ``--rays`` rays split evenly over the objects (0.15 m, a random pose
each), drawn from the faces of each object's bounding box grown by 3 cm plus the
radius. Each ray is swept by :meth:`ObjectModel.cast` (``radius=r``) and by the Bullet
fingertip (:class:`activetouch.sensors.bullet.BulletSensor.first_contact`). Reported:
how often they disagree on hit or miss, the travel's difference (Bullet minus ours, mm)
in quantiles, and the angle between Bullet's contact normal and the offset surface's.
Needs the ``physics`` extra. Writes JSON with ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

import activetouch as at
from activetouch.geometry.quaternion import quaternion_from_rotation
from activetouch.planning.candidates import box_rays
from activetouch.sensors.bullet import BulletSensor

QUANTILES = (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99)


def agreement(objects: list[str], radius: float, rays: int, seed: int) -> dict[str, object]:
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    travel_diff, angles, disagree, grazing, total, hits = [], [], 0, [], 0, 0
    start = time.perf_counter()
    for k, name in enumerate(objects):
        model = at.ObjectModel.load(name, scale_to=0.15)
        pose = at.Pose(
            quaternion_from_rotation(Rotation.random(random_state=seed + k)), rng.uniform(-0.2, 0.2, 3)
        )
        sensor = BulletSensor(model, pose, 0.0, np.random.default_rng(0), probe_radius=radius)
        count = rays // len(objects) + (1 if k < rays % len(objects) else 0)
        origins, directions = box_rays(model.bounds, 0.03 + radius, pose, count, rng)
        ours = model.intersect(origins, directions, pose, radius=radius)
        for i in range(count):
            lam, normal = sensor.first_contact(origins[i], directions[i])
            theirs = math.isfinite(lam)
            total += 1
            if theirs != bool(ours.hit[i]):
                disagree += 1
                # How close the ray came: the exact ball's clearance, where Bullet saw a touch.
                grazing.append(float(ours.hit[i]))
                continue
            if theirs:
                hits += 1
                travel_diff.append(lam - float(ours.distances[i]))
                assert normal is not None
                cosine = float(np.clip(normal @ ours.normals[i], -1.0, 1.0))
                angles.append(math.degrees(math.acos(cosine)))
        sensor.close()
    diff_mm = np.array(travel_diff) * 1e3
    return {
        "radius_m": radius,
        "rays": total,
        "both_hit": hits,
        "hit_or_miss_disagree": disagree,
        "disagree_ours_hit": int(sum(grazing)),
        "travel_difference_mm_quantiles": {str(q): float(np.quantile(diff_mm, q)) for q in QUANTILES},
        "travel_difference_mm_mean": float(diff_mm.mean()),
        "abs_travel_difference_mm_max": float(np.abs(diff_mm).max()),
        "normal_angle_deg_quantiles": {str(q): float(np.quantile(angles, q)) for q in QUANTILES},
        "seconds": time.perf_counter() - start,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", type=int, default=10_000)
    parser.add_argument("--radii", default="0.005,0.01")
    parser.add_argument("--objects", default="bunny,potato,spot,teapot")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    objects = args.objects.split(",")
    results = [agreement(objects, float(r), args.rays, args.seed) for r in args.radii.split(",")]
    for row in results:
        q = row["travel_difference_mm_quantiles"]
        a = row["normal_angle_deg_quantiles"]
        print(
            f"r = {row['radius_m'] * 1e3:g} mm: {row['rays']} rays, {row['both_hit']} touched in both, "
            f"{row['hit_or_miss_disagree']} disagree on hit/miss; Bullet - ours (mm): "
            f"median {q['0.5']:+.4f}, 1-99 % [{q['0.01']:+.4f}, {q['0.99']:+.4f}], "
            f"max |.| {row['abs_travel_difference_mm_max']:.4f}; normals: median {a['0.5']:.3f} deg, "
            f"99 % {a['0.99']:.3f} deg ({row['seconds']:.0f} s)"
        )
    if args.out:
        with open(args.out, "w", encoding="utf-8") as handle:
            json.dump({"objects": objects, "results": results}, handle, indent=2)


if __name__ == "__main__":
    main()
