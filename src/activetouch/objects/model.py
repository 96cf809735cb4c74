"""Object models: a triangle mesh with a surface sample, a k-d tree and a ray caster."""

from __future__ import annotations

import logging
import math
import threading
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import _notices as notices
from .._validation import as_points, as_positive, as_positive_int, check_probe_radius
from ..errors import InputError, MeshError, UnitsWarning
from ..geometry.pose import Pose
from . import ball_features, declared_symmetry, grid, kdtree, raycast, shapes, sphere_cast, symmetry
from .data import NAMED_MESHES, SHIPPED_BUNNY, bunny_path, file_sha256, named_mesh_path
from .mesh_arrays import check_faces, check_vertices, rescale
from .raycast import RayHits

__all__ = ["ObjectModel"]

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: The bunny the package ships (decimated; no download) and the full-resolution scan.
SHIPPED_BUNNY_NAME = "bunny"
FULL_BUNNY_NAME = "stanford-bunny"
# The point tree's use at which it gains its Delaunay graph (ObjectModel.point_tree).
LINK_AFTER = 150
#: An edge (ObjectModel.edge_distances): the surface turns by more than this many degrees,
#: looked for this far (m) from each sample.
EDGE_ANGLE_DEG = 20.0
EDGE_REACH = 0.02
EDGE_NEIGHBOURS = 300


class ObjectModel:
    """A rigid object known by its triangle mesh, in its own frame (metres).

    Parameters
    ----------
    vertices : array-like, shape (v, 3)
        Vertex positions, metres.
    faces : array-like of int, shape (f, 3)
        Triangles as vertex indices.
    name : str
        A label used in results and reports.
    n_samples : int
        Size of the dense surface sample used for correspondences (area-weighted,
        seeded); docs/method.md §2 uses at least 10,000.
    sample_seed : int
        Seed of that sample.
    ray_backend : {"auto", "embree", "triangle"}
        Ray caster; ``"auto"`` picks Embree where ``embreex`` is installed and
        reports the choice in :attr:`ray_backend`.

    Attributes
    ----------
    source : dict
        How to load the model again: ``{"mesh": name or absolute path, "scale_to": ...,
        "sha256": ...}`` (the file's hash) when it came from :meth:`load` or
        :meth:`from_file`; empty when built from arrays.
    area : float
        Surface area, square metres.
    centroid : ndarray, shape (3,)
        Area-weighted centroid of the surface, object frame, metres.

    Notes
    -----
    The k-d tree, the trimesh object and the ray intersector are built on first
    use and dropped when pickling, so sending a model to a worker process costs
    only its arrays.
    """

    def __init__(
        self,
        vertices: Any,
        faces: Any,
        *,
        name: str = "object",
        n_samples: int = 20_000,
        sample_seed: int = 0,
        ray_backend: str = "auto",
    ) -> None:
        self.vertices = check_vertices(vertices)
        self.faces = check_faces(faces, self.vertices.shape[0])
        self.name = str(name)
        self.n_samples = as_positive_int(n_samples, "n_samples", minimum=100)
        self.sample_seed = int(sample_seed)
        self.ray_backend = raycast.resolve_backend(ray_backend)
        triangles = self.vertices[self.faces]
        cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        doubled = np.linalg.norm(cross, axis=1)
        if not np.any(doubled > 0):
            raise MeshError(f"mesh {self.name!r} has no face of non-zero area")
        self.area = float(doubled.sum() / 2)
        longest = float(np.max(self.vertices.max(axis=0) - self.vertices.min(axis=0)))
        if not 0.005 <= longest <= 5.0:
            notices.warn(
                f"mesh {self.name!r} has a longest side of {longest:.4g}: implausible in metres for an "
                "object a robot touches (5 mm to 5 m); load it with scale_to=<longest side in metres>, "
                "e.g. scale_to=0.15 (--scale-to 0.15)",
                UnitsWarning,
                stacklevel=2,
            )
        self.centroid = (doubled @ triangles.mean(axis=1)) / doubled.sum()
        self._bounds = np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])
        self.surface_points, face = _sample_surface(triangles, doubled, self.n_samples, self.sample_seed)
        self.surface_normals = cross[face] / doubled[face, None]
        self.source: dict[str, Any] = {}
        # The user's declared symmetry (None: detect), and the group, found on first use.
        self.declared_symmetry: Any = None
        self._symmetry: symmetry.SymmetryGroup | None = None
        self._reset_caches()

    def _reset_caches(self) -> None:
        self._point_tree: kdtree.PointTree | None = None
        # Its own lock: the symmetry's detection searches the tree under the model's.
        self._tree_lock = threading.Lock()
        self._tree_uses = 0
        self._vertex_search: tuple[grid.PointGrid, kdtree.PointTree] | None = None
        self._mesh: Any = None
        self._ray_cache: tuple[Any, FloatArray, FloatArray] | None = None
        self._lock = threading.Lock()
        self._face_origins: FloatArray | None = None
        self._ball_features: ball_features.BallFeatures | None = None
        self._edge_distances: FloatArray | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in (
            "_point_tree",
            "_vertex_search",
            "_mesh",
            "_ray_cache",
            "_face_origins",
            "_ball_features",
            "_edge_distances",
        ):
            state[key] = None
        state["_tree_uses"] = 0
        del state["_lock"]
        del state["_tree_lock"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()
        self._tree_lock = threading.Lock()

    def __repr__(self) -> str:
        return (
            f"ObjectModel(name={self.name!r}, vertices={len(self.vertices)}, faces={len(self.faces)}, "
            f"extents={np.round(self.extents, 4).tolist()} m, ray_backend={self.ray_backend!r})"
        )

    # construction -------------------------------------------------------------------

    @classmethod
    def from_trimesh(cls, mesh: Any, **kwargs: Any) -> ObjectModel:
        """Model from a ``trimesh.Trimesh``."""
        faces = getattr(mesh, "faces", None)
        if faces is None or len(faces) == 0:
            raise MeshError(f"the mesh has no faces ({type(mesh).__name__}); a triangle mesh is needed")
        return cls(np.asarray(mesh.vertices), np.asarray(mesh.faces), **kwargs)

    @classmethod
    def from_file(cls, path: str | Path, *, scale_to: float | None = None, **kwargs: Any) -> ObjectModel:
        """Load a mesh file trimesh reads (PLY, OBJ, STL, OFF, GLB, ...).

        Parameters
        ----------
        path : str or Path
            The mesh file.
        scale_to : float, optional
            Rescale uniformly so that the longest side of the bounding box is
            this many metres (for CAD files in other units).
        **kwargs
            Passed to :class:`ObjectModel`.
        """
        import trimesh

        file = Path(path)
        if not file.is_file():
            raise MeshError(f"mesh file {str(file)!r} does not exist")
        try:
            mesh = trimesh.load(file, force="mesh", process=True)
        except Exception as exc:  # trimesh raises many types for bad files
            raise MeshError(f"cannot read mesh file {str(file)!r}: {type(exc).__name__}: {exc}") from None
        faces = getattr(mesh, "faces", None)
        if faces is None or len(faces) == 0:
            raise MeshError(f"mesh file {str(file)!r} holds no triangles (read as {type(mesh).__name__})")
        kwargs.setdefault("name", file.stem)
        vertices = np.asarray(getattr(mesh, "vertices", ()), dtype=np.float64)
        if scale_to is not None:
            vertices = rescale(vertices, as_positive(scale_to, "scale_to"))
        model = cls(vertices, np.asarray(faces), **kwargs)
        model.source = {"mesh": str(file.resolve()), "scale_to": scale_to, "sha256": file_sha256(file)}
        return model

    @classmethod
    def load(cls, source: str | Path, *, scale_to: float | None = None, **kwargs: Any) -> ObjectModel:
        """Load a model by name or path.

        Parameters
        ----------
        source : str or Path
            ``"bunny"`` (the Stanford bunny decimated to 20,834 faces, shipped in the
            package: no download), ``"stanford-bunny"`` (the full scan, 69,451 faces,
            see :func:`activetouch.objects.data.bunny_path`), ``"spot"`` or ``"teapot"``
            (found in the data folder), a built-in procedural object
            (:data:`activetouch.objects.shapes.BUILTIN`), or a mesh file.
        scale_to : float, optional
            Longest side of the bounding box after rescaling, metres.
        """
        key = str(source)
        if key in (SHIPPED_BUNNY_NAME, FULL_BUNNY_NAME):
            kwargs.setdefault("name", key)
            file = SHIPPED_BUNNY if key == SHIPPED_BUNNY_NAME else bunny_path()
            model = cls.from_file(file, scale_to=scale_to, **kwargs)
            model.source["mesh"] = key
            return model
        if key in NAMED_MESHES:
            kwargs.setdefault("name", key)
            return cls.from_file(named_mesh_path(key), scale_to=scale_to, **kwargs)
        if key in shapes.BUILTIN:
            vertices, faces = shapes.BUILTIN[key]()
            if scale_to is not None:
                vertices = rescale(vertices, as_positive(scale_to, "scale_to"))
            kwargs.setdefault("name", key)
            model = cls(vertices, faces, **kwargs)
            model.source = {"mesh": key, "scale_to": scale_to}
            return model
        if not Path(key).exists():
            names = ", ".join((SHIPPED_BUNNY_NAME, FULL_BUNNY_NAME, *NAMED_MESHES, *shapes.BUILTIN))
            raise MeshError(f"{key!r} is neither a known object ({names}) nor an existing mesh file")
        return cls.from_file(key, scale_to=scale_to, **kwargs)

    # symmetry -----------------------------------------------------------------------

    @property
    def symmetry(self) -> symmetry.SymmetryGroup:
        """The part's symmetry group: the declared one (:meth:`with_symmetry`), else detected.

        Detected on first use (:func:`~activetouch.objects.symmetry.detect_symmetry`,
        a fraction of a second) and kept, also when the model is sent to a worker.
        """
        if self._symmetry is None:
            with self._lock:
                if self._symmetry is None:
                    self._symmetry = declared_symmetry.symmetry_from(self.declared_symmetry, self)
        return self._symmetry

    def with_symmetry(self, declared: Any) -> ObjectModel:
        """This model with a declared symmetry group, which overrides detection.

        Parameters
        ----------
        declared : str or mapping or None
            ``"detect"`` or ``None`` (detect), ``"none"``, a short form such as
            ``"revolution:z"`` or ``"cylinder:z"``
            (:data:`~activetouch.objects.declared_symmetry.SHORT_FORMS`), or a BOP
            ``models_info.json`` entry (``symmetries_discrete``, 4x4 row-major with
            translations in mm; ``symmetries_continuous``, axis and offset in mm).

        Returns
        -------
        ObjectModel
            A copy sharing this model's arrays; the declaration is checked now.

        Raises
        ------
        InputError
            The declaration is not understood or does not keep the part's centroid.
        """
        state = self.__getstate__()
        state.update(declared_symmetry=None if declared in (None, "detect") else declared, _symmetry=None)
        model = ObjectModel.__new__(ObjectModel)
        model.__setstate__(state)
        model.symmetry  # noqa: B018 - checked now, where the user declared it
        return model

    # geometry -----------------------------------------------------------------------

    @property
    def bounds(self) -> FloatArray:
        """Axis-aligned bounding box in the object frame, shape (2, 3): min, max."""
        return self._bounds.copy()

    @property
    def extents(self) -> FloatArray:
        """Side lengths of the bounding box, metres, shape (3,)."""
        return self._bounds[1] - self._bounds[0]

    @property
    def face_normals(self) -> FloatArray:
        """Unit normals of the faces, object frame, shape (f, 3) (zero for degenerate faces)."""
        return self._ray_data()[2]

    @property
    def face_origins(self) -> FloatArray:
        """First vertex of every face, object frame, shape (f, 3), contiguous (built on first use)."""
        if self._face_origins is None:
            self._face_origins = np.ascontiguousarray(self._ray_data()[1][:, 0])
        return self._face_origins

    @property
    def mesh(self) -> Any:
        """The ``trimesh.Trimesh`` (built on first use)."""
        if self._mesh is None:
            import trimesh

            self._mesh = trimesh.Trimesh(self.vertices, self.faces, process=False)
        return self._mesh

    def nearest_vertex_distance(self, points: FloatArray) -> FloatArray:
        """Distance (m) from object-frame points ``(n, 3)`` to the nearest mesh vertex.

        Exact: a uniform grid over the vertices answers the points that lie within a
        cell side (about 3 mm on the bunny) of a vertex, the compiled k-d tree the
        others (:mod:`activetouch.objects.grid`); both several times faster than
        SciPy's tree on ADI's points.
        """
        if self._vertex_search is None:
            self._vertex_search = (
                grid.build_grid(self.vertices),
                kdtree.build_tree(self.vertices, np.zeros_like(self.vertices)),
            )
        points_grid, tree = self._vertex_search
        return np.sqrt(grid.nearest_distance2(points, points_grid, tree))

    @property
    def point_tree(self) -> kdtree.PointTree:
        """Flat k-d tree over :attr:`surface_points` for the compiled search (built on first use).

        On its ``LINK_AFTER``-th use the tree gains the sample's Delaunay graph
        (:func:`~activetouch.objects.kdtree.with_links`): the same answers, searches
        from a guess about twice as fast. The graph takes about a second to build, as
        long as some 150 estimator updates save, so a model that is used only briefly
        never pays for it; :meth:`prepare_search` builds it at once.
        """
        with self._tree_lock:
            tree = self._built_tree()
            self._tree_uses += 1
            if self._tree_uses == LINK_AFTER:
                self._point_tree = tree = kdtree.with_links(tree)
            return tree

    def _built_tree(self) -> kdtree.PointTree:
        """The point tree, built if it is not yet (the caller holds ``_tree_lock``)."""
        if self._point_tree is None:
            self._point_tree = kdtree.build_tree(self.surface_points, self.surface_normals)
        return self._point_tree

    def prepare_search(self) -> None:
        """Build the search structures now: the k-d tree and its Delaunay graph (about 1 s).

        A long-lived user (a service, a benchmark) pays the graph up front instead of
        at the :attr:`point_tree`'s ``LINK_AFTER``-th use; no answer changes.
        """
        with self._tree_lock:
            tree = self._built_tree()
            if self._tree_uses < LINK_AFTER:
                self._point_tree = kdtree.with_links(tree)
                self._tree_uses = LINK_AFTER

    @property
    def edge_distances(self) -> FloatArray:
        """Each surface sample's distance (m) to the nearest edge, shape (n_samples,).

        An edge is where the surface turns: the distance is to the nearest sample whose
        normal is more than ``EDGE_ANGLE_DEG`` from this one's, up to :attr:`edge_reach`
        (farther: ``inf``). Computed on first use (about a second for 20,000 samples).
        """
        if self._edge_distances is None:
            from scipy.spatial import cKDTree

            pts, nrm = self.surface_points, self.surface_normals
            pairs = cKDTree(pts).query_pairs(self.edge_reach, output_type="ndarray")
            turn = np.einsum("ij,ij->i", nrm[pairs[:, 0]], nrm[pairs[:, 1]]) < math.cos(
                math.radians(EDGE_ANGLE_DEG)
            )
            i, j = pairs[turn, 0], pairs[turn, 1]
            gap = np.linalg.norm(pts[i] - pts[j], axis=1)
            edge = np.full(len(pts), np.inf)
            np.minimum.at(edge, i, gap)
            np.minimum.at(edge, j, gap)
            self._edge_distances = edge
        return self._edge_distances

    @property
    def edge_reach(self) -> float:
        """How far (m) :attr:`edge_distances` looks: ``EDGE_REACH``, or on a small part the
        radius that holds about ``EDGE_NEIGHBOURS`` samples, so that the pairs stay few
        (16-18 mm on the built-in parts at 0.15 m, 3 mm on a 3 cm box)."""
        density = len(self.surface_points) / self.area
        return float(min(EDGE_REACH, math.sqrt(EDGE_NEIGHBOURS / (math.pi * density))))

    def edge_distance(self, points: FloatArray) -> FloatArray:
        """Distance (m) from object-frame surface points ``(n, 3)`` to the nearest edge, shape (n,).

        Read at each point's nearest surface sample (:attr:`edge_distances`), so exact to
        the sample's spacing.
        """
        tree = self.point_tree
        index, _ = kdtree.nearest(
            np.ascontiguousarray(points, dtype=np.float64), tree, np.full(len(points), -1, dtype=np.int64)
        )
        return self.edge_distances[tree.order[index]]

    def plane_offsets(self, points: FloatArray) -> FloatArray:
        """Signed distances (m) of object-frame points ``(n, 3)`` to their nearest sample's tangent plane.

        The point-to-plane distance the estimators use; exact nearest sample point
        (compiled k-d tree search), positive on the side the normal points to.
        """
        tree = self.point_tree
        index, _ = kdtree.nearest(points, tree, np.full(len(points), -1, dtype=np.int64))
        return np.asarray(
            np.einsum("ij,ij->i", points - tree.points[index], tree.normals[index]), dtype=np.float64
        )

    def closest_points(self, points: FloatArray, method: str = "sample") -> tuple[FloatArray, FloatArray]:
        """Closest model points to object-frame query points.

        Parameters
        ----------
        points : ndarray, shape (n, 3)
            Query points in the object frame, metres.
        method : {"sample", "plane", "exact"}
            ``"sample"``: nearest point of the dense surface sample (k-d tree);
            ``"plane"``: that point's tangent plane, the query projected onto it
            (removes the sample's quantisation at the cost of a dot product);
            ``"exact"``: the closest point on the triangles (slower).

        Returns
        -------
        closest : ndarray, shape (n, 3)
        distances : ndarray, shape (n,)
        """
        if method in ("sample", "plane"):
            # One k-d tree per model: the compiled one the estimators search (exact, ties to the
            # lowest sample index, as SciPy's; the tests compare them).
            tree = self.point_tree
            index, dist2 = kdtree.nearest(points, tree, np.full(len(points), -1, dtype=np.int64))
            nearest = tree.points[index]
            if method == "sample":
                return nearest, np.sqrt(dist2)
            normal = tree.normals[index]
            offset = np.einsum("ij,ij->i", points - nearest, normal)
            return points - offset[:, None] * normal, np.abs(offset)
        if method == "exact":
            import trimesh

            closest, distances, _ = trimesh.proximity.closest_point(self.mesh, points)
            return np.asarray(closest), np.asarray(distances)
        raise InputError(f"method must be 'sample', 'plane' or 'exact'; received {method!r}")

    def distance_to_surface(
        self, points: Any, pose: Pose | None = None, method: str = "sample"
    ) -> FloatArray:
        """Distance (m) of world points ``(n, 3)`` to the model posed at ``pose``."""
        pts = as_points(points, "points")
        local = pts if pose is None else pose.inverse_apply(pts)
        return self.closest_points(local, method=method)[1]

    # rays ---------------------------------------------------------------------------

    def _ray_data(self) -> tuple[Any, FloatArray, FloatArray]:
        ray_data = self._ray_cache
        if ray_data is None:
            # Built once, under the lock: sessions of a server share the model across threads.
            with self._lock:
                if self._ray_cache is None:
                    tri = self.vertices[self.faces]
                    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
                    length = np.linalg.norm(normals, axis=1, keepdims=True)
                    intersector = raycast.make_intersector(self.mesh, self.ray_backend)
                    self._ray_cache = (intersector, tri, normals / np.where(length > 0, length, 1.0))
                ray_data = self._ray_cache
        return ray_data

    def intersect(
        self, origins: Any, directions: Any, pose: Pose | None = None, *, radius: float = 0.0
    ) -> RayHits:
        """First hits of rays on the model, optionally posed.

        Parameters
        ----------
        origins : array-like, shape (n, 3)
            Ray origins, metres (world frame if ``pose`` is given).
        directions : array-like, shape (n, 3)
            Ray directions; normalised here.
        pose : Pose, optional
            Pose of the object; the rays are moved into the object frame, so the
            acceleration structure is built once per model.
        radius : float
            A ball of this radius (m) swept along each ray instead of a point
            (:meth:`cast`).

        Returns
        -------
        RayHits
            In ray order, in the frame of the rays.
        """
        o = as_points(origins, "origins")
        d = as_points(directions, "directions")
        if o.shape != d.shape:
            raise InputError(
                f"origins and directions must have the same shape; received {o.shape} and {d.shape}"
            )
        length = np.linalg.norm(d, axis=1)
        if np.any(length < 1e-12):
            raise InputError(f"directions must be non-zero; row {int(np.argmin(length))} is zero")
        return self.cast(o, d / length[:, None], pose, radius=check_probe_radius(radius))

    def cast(
        self, origins: FloatArray, directions: FloatArray, pose: Pose | None = None, *, radius: float = 0.0
    ) -> RayHits:
        """:meth:`intersect` for trusted arrays: finite origins and *unit* directions ``(n, 3)``.

        No validation and no normalisation, for the batched inner loops of the
        planner and the estimators; everything else should call :meth:`intersect`.

        ``radius > 0`` (metres) sweeps a ball of that radius along each ray instead
        (:meth:`sweep`): the locations are the ball's centre at first contact, the
        distances its travel, and :attr:`RayHits.normals` the offset surface's normals.
        """
        if radius > 0:
            return self._swept(origins, directions, pose, radius)
        intersector, _, normals = self._ray_data()
        if pose is None:
            return raycast.first_hits(intersector, self.face_origins, normals, origins, directions)
        rot = pose.rotation
        local = raycast.first_hits(
            intersector, self.face_origins, normals, (origins - pose.translation) @ rot, directions @ rot
        )
        return RayHits(
            local.hit, local.locations @ rot.T + pose.translation, local.triangles, local.distances
        )

    def _swept(
        self, origins: FloatArray, directions: FloatArray, pose: Pose | None, radius: float
    ) -> RayHits:
        if pose is None:
            found = self.sweep(origins, directions, radius)
            centres = origins + np.where(found.hit, found.distance, 0.0)[:, None] * directions
            return RayHits(
                found.hit, _nan_rows(centres, found.hit), found.triangle, found.distance, found.normal
            )
        rot = pose.rotation
        found = self.sweep((origins - pose.translation) @ rot, directions @ rot, radius)
        centres = origins + np.where(found.hit, found.distance, 0.0)[:, None] * directions
        return RayHits(
            found.hit, _nan_rows(centres, found.hit), found.triangle, found.distance, found.normal @ rot.T
        )

    def _features(self) -> ball_features.BallFeatures:
        """The mesh's features for the swept ball, gathered on first use."""
        features = self._ball_features
        if features is None:
            with self._lock:
                if self._ball_features is None:
                    self._ball_features = ball_features.ball_features(self.vertices, self.faces)
                features = self._ball_features
        return features

    def sweep(self, origins: FloatArray, directions: FloatArray, radius: float) -> sphere_cast.SphereHits:
        """A ball of ``radius`` (m) swept along object-frame rays (unit directions): its first contacts.

        Exact (faces, edges and vertices, :mod:`activetouch.objects.sphere_cast`); the
        features and their trees are gathered on first use. The point ray's first hit
        (the ray caster's, cheap) bounds each search: the ball touches by the time its
        centre reaches the surface, so only what lies before that hit is searched. It
        also tells the side a ray comes from: one that misses, or whose first hit faces
        it, starts outside, where a closed mesh's concave edges cannot be touched first.
        """
        features = self._features()
        point = self.cast(origins, directions)
        # A slack of the radius: the caster rounds to float32, the bound must not cut the contact.
        upper = np.where(point.hit, point.distances + radius, np.inf)
        # A ray that misses, or whose first hit faces it, starts outside a closed mesh.
        facing = np.einsum("ij,ij->i", self.face_normals[np.where(point.hit, point.triangles, 0)], directions)
        outside = ~point.hit | (facing < 0)
        return sphere_cast.sphere_cast(
            self.vertices, self.faces, origins, directions, radius, features, upper, outside
        )

    def touched(self, origins: FloatArray, directions: FloatArray, radius: float) -> NDArray[np.bool_]:
        """Whether a ball of ``radius`` (m) swept along each object-frame ray touches the mesh, shape (n,).

        :meth:`sweep`'s ``hit``, for less: a ray whose point ray hits is touched (the ball
        touches by the time its centre reaches the surface), and the others stop at the
        first contact they find. ``radius = 0``: the point ray's hits.
        """
        touched = self.first_triangles(origins, directions) >= 0
        rest = ~touched
        if radius > 0 and np.any(rest):
            # A ray that misses starts outside: a closed mesh's concave features cannot come first.
            found = sphere_cast.sphere_cast(
                self.vertices,
                self.faces,
                origins[rest],
                directions[rest],
                radius,
                self._features(),
                outside=np.ones(int(np.count_nonzero(rest)), dtype=bool),
                any_hit=True,
            )
            touched[rest] = found.hit
        return touched

    def hit_normals(self, hits: RayHits, pose: Pose) -> FloatArray:
        """World-frame unit normals ``(n, 3)`` of the triangles that :meth:`cast` at ``pose`` hit.

        A miss gets the first face's normal: mask the rows with ``hits.hit``. The rows
        are gathered with ``take``, the same rows as fancy indexing in a third of the time.
        A swept ball's hits carry their own normals (the offset surface's), returned as
        they are.
        """
        if hits.normals is not None:
            return hits.normals
        return np.take(self.face_normals, np.where(hits.hit, hits.triangles, 0), axis=0) @ pose.rotation.T

    def first_triangles(
        self, origins: FloatArray, directions: FloatArray, *, radius: float = 0.0
    ) -> NDArray[np.int64]:
        """Index of the first triangle each ray hits, ``-1`` for a miss, shape (n,).

        Object frame, trusted arrays with unit directions (see :meth:`cast`): the
        cheapest query, for scoring many poses at once (rays moved into the object
        frame of each pose). ``radius > 0``: the triangle a ball of that radius swept
        along the ray touches first.
        """
        if radius > 0:
            return np.asarray(self.sweep(origins, directions, radius).triangle)
        intersector = self._ray_data()[0]
        return np.asarray(intersector.intersects_first(origins, directions), dtype=np.int64)


def _nan_rows(points: FloatArray, keep: NDArray[np.bool_]) -> FloatArray:
    """``points`` with the rows that are not kept set to NaN (a miss has no location)."""
    return np.where(keep[:, None], points, np.nan)


def _sample_surface(
    triangles: FloatArray, doubled_area: FloatArray, count: int, seed: int
) -> tuple[FloatArray, NDArray[np.intp]]:
    """Uniform seeded sample of the surface: faces by area, points by barycentre."""
    rng = np.random.default_rng(seed)
    face = rng.choice(len(triangles), size=count, p=doubled_area / doubled_area.sum())
    u, v = rng.random((2, count))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    tri = triangles[face]
    points = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return points, face
