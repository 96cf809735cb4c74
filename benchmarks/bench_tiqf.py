"""Registration time and accuracy: TIQF against Kabsch and ICP.

Run ``python benchmarks/bench_tiqf.py`` (``--trials``, ``--json FILE``). Needs the
Stanford bunny (``ACTIVETOUCH_DATA_DIR`` or a download). Every number in a table
is a median over seeded trials measured in this run, so ratios compare like
with like on the same machine and load.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

import activetouch as at
from activetouch.geometry import quaternion as Q


def _quiet(fn: Callable[[], Any]) -> Any:
    """Run ``fn`` without CovarianceWarnings (the sweep counts them instead)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", at.CovarianceWarning)
        return fn()


def _timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def _deg(p: np.ndarray, q: np.ndarray) -> float:
    return float(np.degrees(Q.geodesic_angle(p, q)))


def _case(
    model: at.ObjectModel, rng: np.random.Generator, n: int, noise: float
) -> tuple[at.Pose, Any, Any, at.Pose]:
    q = Q.quaternion_from_rotation(Rotation.random(random_state=int(rng.integers(2**31))))
    true = at.Pose(q, rng.uniform(-0.2, 0.2, 3))
    local = model.surface_points[rng.choice(len(model.surface_points), n, replace=False)]
    scene = true.apply(local) + rng.normal(scale=noise, size=(n, 3))
    error = Rotation.from_euler("xyz", rng.uniform(-30, 30, 3), degrees=True)
    initial = at.Pose(
        Q.quaternion_from_rotation(error * Q.rotation_from_quaternion(q)),
        true.translation + rng.uniform(-0.05, 0.05, 3),
    )
    return true, local, scene, initial


def known(model: at.ObjectModel, trials: int, noise: float) -> list[dict[str, Any]]:
    rows = []
    for n in (15, 30):
        rng = np.random.default_rng(n)
        cases = [_case(model, rng, n, noise) for _ in range(trials)]
        methods: dict[str, Callable[[Any, Any], np.ndarray]] = {
            "kabsch (scipy align_vectors)": lambda o, s: Q.quaternion_from_rotation(
                Rotation.align_vectors(s - s.mean(0), o - o.mean(0))[0]
            ),
            "tiqf consecutive": lambda o, s: at.register(o, s).quaternion,
            "tiqf all pairs": lambda o, s: at.register(o, s, pairing="all").quaternion,
            "tiqf consecutive, carried, rho=1": lambda o, s: (
                _quiet(lambda: at.register(o, s, covariance_mode="carried", rho=1.0)).quaternion
            ),
        }
        for name, method in methods.items():
            errors, times = [], []
            for true, local, scene, _ in cases:
                method(local, scene)  # warm caches out of the timing
                q, dt = _timed(lambda m=method, o=local, s=scene: m(o, s))
                errors.append(_deg(q, true.quaternion))
                times.append(dt)
            rows.append(
                {
                    "points": n,
                    "method": name,
                    "median_s": float(np.median(times)),
                    "median_deg": float(np.median(errors)),
                }
            )
    return rows


def _trimesh_icp(model: at.ObjectModel, scene: np.ndarray, initial: at.Pose) -> np.ndarray:
    local = initial.inverse_apply(scene)
    matrix, _, _ = trimesh.registration.icp(
        local, model.mesh, max_iterations=100, reflection=False, scale=False
    )
    # matrix maps the initially-posed contacts onto the model: pose = initial ∘ matrix⁻¹.
    estimate = initial.matrix @ np.linalg.inv(matrix)
    return Q.quaternion_from_matrix(estimate[:3, :3])


def _open3d_icp(model: at.ObjectModel, scene: np.ndarray, initial: at.Pose) -> np.ndarray:
    import open3d as o3d

    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model.surface_points))
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(initial.inverse_apply(scene)))
    result = o3d.pipelines.registration.registration_icp(
        source, target, 0.05, np.eye(4), o3d.pipelines.registration.TransformationEstimationPointToPoint()
    )
    estimate = initial.matrix @ np.linalg.inv(result.transformation)
    return Q.quaternion_from_matrix(estimate[:3, :3])


def unknown(model: at.ObjectModel, trials: int, noise: float) -> list[dict[str, Any]]:
    rows = []
    methods: dict[str, Callable[[np.ndarray, at.Pose], np.ndarray]] = {
        "tiqf (plane, default)": lambda s, p: at.register_to_model(model, s, p).quaternion,
        "tiqf (sample)": lambda s, p: at.register_to_model(model, s, p, correspondence="sample").quaternion,
        "tiqf (exact)": lambda s, p: at.register_to_model(model, s, p, correspondence="exact").quaternion,
        "trimesh.registration.icp": lambda s, p: _trimesh_icp(model, s, p),
    }
    if importlib.util.find_spec("open3d") is not None:
        methods["open3d icp point-to-point"] = lambda s, p: _open3d_icp(model, s, p)
    model.closest_points(np.zeros((1, 3)))
    for n in (15, 30):
        rng = np.random.default_rng(100 + n)
        cases = [_case(model, rng, n, noise) for _ in range(trials)]
        for name, method in methods.items():
            errors, times = [], []
            for true, _, scene, initial in cases:
                q, dt = _timed(lambda m=method, s=scene, p=initial: m(s, p))
                errors.append(_deg(q, true.quaternion))
                times.append(dt)
            errors_arr = np.array(errors)
            rows.append(
                {
                    "contacts": n,
                    "method": name,
                    "median_s": float(np.median(times)),
                    "median_deg": float(np.median(errors_arr)),
                    "below_1deg": float(np.mean(errors_arr < 1.0)),
                }
            )
    return rows


def robustness(objects: list[str], trials: int) -> list[dict[str, Any]]:
    """Per object (0.15 m): TIQF against trimesh's ICP on the same inputs; TIQF convergence under noise."""
    rows = []
    for name in objects:
        model = at.ObjectModel.load(name, scale_to=0.15)
        rng = np.random.default_rng(200)
        cases = [_case(model, rng, 30, 0.0) for _ in range(trials)]
        tiqf = [_deg(at.register_to_model(model, s, p).quaternion, t.quaternion) for t, _, s, p in cases]
        icp = [_deg(_trimesh_icp(model, s, p), t.quaternion) for t, _, s, p in cases]
        noisy = [_case(model, rng, 30, 0.005) for _ in range(trials)]
        results = [_timed(lambda s=s, p=p, m=model: at.register_to_model(m, s, p)) for _, _, s, p in noisy]
        rows.append(
            {
                "object": model.name,
                "tiqf_below_1deg": float(np.mean(np.array(tiqf) < 1.0)),
                "icp_below_1deg": float(np.mean(np.array(icp) < 1.0)),
                "noisy_converged": float(np.mean([r.converged for r, _ in results])),
                "noisy_median_iterations": float(np.median([r.iterations for r, _ in results])),
                "noisy_median_s": float(np.median([dt for _, dt in results])),
            }
        )
    return rows


def rho_sweep(model: at.ObjectModel, trials: int) -> list[dict[str, Any]]:
    rows = []
    rng = np.random.default_rng(5)
    cases = [_case(model, rng, 15, 0.005) for _ in range(trials)]
    for covariance in ("iterated", "carried"):
        for rho in (1.0, 1e-1, 1e-2, 1e-3, 1e-4):
            errors, iterations, nees, failed, inflated = [], [], [], 0, 0
            for true, local, scene, _ in cases:
                try:
                    with warnings.catch_warnings(record=True) as caught:
                        warnings.simplefilter("always", at.CovarianceWarning)
                        r = at.register(local, scene, rho=rho, covariance_mode=covariance)
                except at.NumericalError:
                    failed += 1
                    continue
                inflated += any(issubclass(w.category, at.CovarianceWarning) for w in caught)
                errors.append(_deg(r.quaternion, true.quaternion))
                iterations.append(r.iterations)
                # NEES on the 3-D tangent space at the estimate (the 4th direction is the norm).
                err = Q.align_sign(true.quaternion, r.quaternion) - r.quaternion
                w, v = np.linalg.eigh(r.quaternion_covariance)
                tangent = v[:, :3]
                e = tangent.T @ err
                nees.append(float(e @ np.diag(1 / w[:3]) @ e))
            rows.append(
                {
                    "covariance": covariance,
                    "rho": rho,
                    "median_deg": float(np.median(errors)) if errors else float("nan"),
                    "median_iterations": float(np.median(iterations)) if iterations else float("nan"),
                    "median_nees_3d": float(np.median(nees)) if nees else float("nan"),
                    "failed": failed,
                    "covariance_inflated": inflated,
                }
            )
    return rows


def _table(rows: list[dict[str, Any]], baseline_key: str | None = None) -> str:
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + (" | time ratio |" if baseline_key else " |")]
    lines.append("|" + "---|" * (len(keys) + (1 if baseline_key else 0)))
    base: dict[Any, float] = {}
    for row in rows:
        group = row[baseline_key] if baseline_key else None
        base.setdefault(group, row["median_s"]) if baseline_key else None
        cells = [
            f"{v * 1e3:.3f} ms" if k == "median_s" else (f"{v:.3g}" if isinstance(v, float) else str(v))
            for k, v in row.items()
        ]
        if baseline_key:
            cells.append(f"{row['median_s'] / base[group]:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--json", help="also write the rows to this JSON file")
    parser.add_argument(
        "--objects",
        default="bunny,potato,crystal",
        help="comma list for the robustness table (names or mesh paths, scaled to 0.15 m)",
    )
    args = parser.parse_args()
    model = at.ObjectModel.load("bunny")
    print(f"# TIQF benchmark on {model}\n")
    results = {
        "known": known(model, args.trials, 0.005),
        "unknown": unknown(model, args.trials, 0.0),
        "rho_sweep": rho_sweep(model, args.trials),
        "robustness": robustness([o for o in args.objects.split(",") if o], args.trials),
    }
    print("## Known correspondences, 5 mm noise (ratio: time / first row of the same size)\n")
    print(_table(results["known"], "points"))
    print("\n## Unknown correspondences, ±30 deg / ±50 mm initial error, noise-free contacts\n")
    print(_table(results["unknown"], "contacts"))
    print("\n## rho sweep, known correspondences, 15 points, 5 mm noise\n")
    print(_table(results["rho_sweep"]))
    print(
        "\n## Robustness per object (0.15 m): 30 noise-free contacts from ±30 deg / ±50 mm, share below "
        "1 deg, TIQF against trimesh.registration.icp on the same inputs; and TIQF under 5 mm noise\n"
    )
    print(_table(results["robustness"]))
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)


if __name__ == "__main__":
    main()
