"""A conservative sphere model of the robot for fast batched collision checks.

Every link with collision geometry in ``model.urdf`` is covered by a few spheres fixed in
its link frame, so that a configuration is collision-free against a signed distance field
``d`` when ``d(center) > radius`` for every sphere.  The spheres are conservative: every
point of a link's collision geometry lies inside the union of that link's spheres; they
bulge out of it by about ``max_error`` at most (meshes: by roughly that much, see
``build_link_spheres``).

* capsules (the hand's phalanges, ``<capsule radius length>`` along the link z): equal
  spheres centred on the axis, the first and last on the end points of the cylinder part;
* boxes (the palm): a grid of spheres, one per cell, of the cell's half-diagonal;
* meshes (the iiwa links): points of the mesh (vertices and surface samples) are cut
  into slabs along the mesh's principal axis, one enclosing sphere per slab, with as many
  slabs as it takes for no sphere to exceed its slab's cross-section by ``max_error``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from regrasp_common.core.errors import InvalidInputError, ModelError
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.robot_model import RobotModel
from regrasp_common.core.se3 import FloatArray, Pose
from regrasp_common.core.unique import unique_first_inverse

_MAX_SPHERES_PER_MESH = 8
_MAX_GRID_CELLS_PER_AXIS = 8
_MESH_SAMPLES = 4000
_PAD = 1e-6
"""Added to every radius [m], so that points exactly on a sphere count as inside."""
_CACHE_VERSION = 1
_FRAME_CHUNK = 1024
"""Configurations per product in ``sphere_centers_from_frames``."""
logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinkSpheres:
    """Spheres attached to robot links, sorted by link index."""

    link_indices: np.ndarray
    """(S,) int: index of each sphere's link in ``model.link_names``."""
    centers: FloatArray
    """(S, 3) sphere centres in their link frames [m]."""
    radii: FloatArray
    """(S,) sphere radii [m]."""

    def __post_init__(self) -> None:
        links = np.asarray(self.link_indices)
        centers = np.asarray(self.centers, dtype=np.float64)
        radii = np.asarray(self.radii, dtype=np.float64)
        if links.ndim != 1 or not np.issubdtype(links.dtype, np.integer):
            raise InvalidInputError(f"link_indices must be a 1-D int array, got {links.dtype} {links.shape}")
        s = links.shape[0]
        if centers.shape != (s, 3) or radii.shape != (s,):
            raise InvalidInputError(
                f"need centers ({s}, 3) and radii ({s},), got {centers.shape} and {radii.shape}")
        if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(radii)) and np.all(radii > 0)):
            raise InvalidInputError("centers must be finite and radii finite and positive")
        if s and (np.any(np.diff(links) < 0) or links[0] < 0):
            raise InvalidInputError("link_indices must be non-negative and sorted")
        links = links.astype(np.int64)
        for array in (links, centers, radii):
            array.setflags(write=False)
        object.__setattr__(self, "link_indices", links)
        object.__setattr__(self, "centers", centers)
        object.__setattr__(self, "radii", radii)

    @property
    def count(self) -> int:
        """Number of spheres S."""
        return int(self.link_indices.shape[0])

    def of_link(self, link_index: int) -> tuple[FloatArray, FloatArray]:
        """Centres (k, 3) and radii (k,) of one link's spheres, in its frame."""
        mask = self.link_indices == link_index
        return self.centers[mask], self.radii[mask]


def sphere_centers_from_frames(frames: ArrayLike, spheres: LinkSpheres) -> FloatArray:
    """World sphere centres (N, S, 3) from link frames (N, L, 4, 4) (``Kinematics.forward``)."""
    t = np.asarray(frames, dtype=np.float64)
    if t.ndim != 4 or t.shape[2:] != (4, 4):
        raise InvalidInputError(f"frames must have shape (N, L, 4, 4), got {t.shape}")
    if spheres.count and int(spheres.link_indices[-1]) >= t.shape[1]:
        raise InvalidInputError("spheres refer to links beyond the frames given")
    n = t.shape[0]
    out = np.empty((n, spheres.count, 3))
    links, starts, _ = unique_first_inverse(spheres.link_indices)
    stops = np.append(starts[1:], spheres.count)
    for link, start, stop in zip(links, starts, stops):
        local = np.ones((4, stop - start))
        local[:3] = spheres.centers[start:stop].T
        # (4·rows, 4) @ (4, s) in blocks of _FRAME_CHUNK configurations: small enough for
        # OpenBLAS to stay on one thread (its threads cost more CPU than they save here).
        for first in range(0, n, _FRAME_CHUNK):
            last = min(n, first + _FRAME_CHUNK)
            frame = t[first:last, link]
            world = (frame.reshape((last - first) * 4, 4) @ local).reshape(last - first, 4, stop - start)
            out[first:last, start:stop] = world[:, :3].transpose(0, 2, 1)
    return out


def sphere_centers(kin: Kinematics, q: ArrayLike, spheres: LinkSpheres) -> FloatArray:
    """World sphere centres (N, S, 3) [m] for configurations q (N, 21) or (21,) [rad]."""
    return sphere_centers_from_frames(kin.forward(q), spheres)


# ---------------------------------------------------------------------- construction


def build_link_spheres(model: RobotModel, *, max_error: float = 0.01,
                       links: tuple[str, ...] | None = None) -> LinkSpheres:
    """Cover the collision geometry of ``model.urdf`` with spheres.

    Args:
        model: the robot; geometry is read from its URDF ``<collision>`` elements
            (mesh paths are absolute; ``scale`` honoured).
        max_error: outward error allowed [m]: capsules and boxes are covered exactly with
            spheres that bulge at most this much; meshes get as many slab spheres (at most
            8) as it takes for none to exceed its slab's cross-section radius by more.
        links: names of the links to cover (default: every link with collision geometry).

    Returns:
        The spheres, sorted by link index.

    The cover is a deterministic function of the URDF, the mesh files it names, the
    arguments and this module's code; it is cached on disk under
    ``object_model.default_cache_dir()`` keyed by a hash of all of them (the iiwa meshes
    take ~1 s of CPU to cover), so a changed mesh or a changed algorithm builds it anew.
    """
    if not np.isfinite(max_error) or max_error <= 0:
        raise InvalidInputError(f"max_error must be positive, got {max_error}")
    cache_file = _cache_file(model, max_error, links)
    if cache_file is not None and cache_file.is_file():
        try:
            with np.load(cache_file) as data:
                return LinkSpheres(data["link_indices"], data["centers"], data["radii"])
        except (OSError, KeyError, ValueError, InvalidInputError) as error:
            logger.warning("ignoring a bad cached sphere cover %s: %s", cache_file, error)
    spheres = _build_link_spheres(model, max_error=max_error, links=links)
    if cache_file is not None:
        try:
            cache_file.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=cache_file.parent, suffix=".npz", delete=False) as tmp:
                np.savez(tmp, link_indices=spheres.link_indices, centers=spheres.centers, radii=spheres.radii)
            os.replace(tmp.name, cache_file)
        except OSError as error:
            logger.warning("cannot cache the sphere cover in %s: %s", cache_file.parent, error)
    return spheres


def _cache_file(model: RobotModel, max_error: float, links: tuple[str, ...] | None) -> Path | None:
    """Where the cover of these inputs is cached (None if a mesh file cannot be read)."""
    from regrasp_common.core.object_model import default_cache_dir

    digest = hashlib.sha256(f"v{_CACHE_VERSION}|{max_error!r}|{links!r}|".encode())
    digest.update(Path(__file__).read_bytes())
    digest.update(model.urdf.encode())
    try:
        for mesh in sorted({m.get("filename", "") for m in ET.fromstring(model.urdf).iter("mesh")}):
            digest.update(mesh.encode())
            digest.update(Path(mesh).read_bytes())
    except OSError:
        return None
    return default_cache_dir() / f"link_spheres-{digest.hexdigest()[:20]}.npz"


def _build_link_spheres(model: RobotModel, *, max_error: float, links: tuple[str, ...] | None) -> LinkSpheres:
    if not np.isfinite(max_error) or max_error <= 0:
        raise InvalidInputError(f"max_error must be positive, got {max_error}")
    index = {name: i for i, name in enumerate(model.link_names)}
    wanted = set(model.link_names if links is None else links)
    unknown = wanted - set(index)
    if unknown:
        raise InvalidInputError(f"unknown links {sorted(unknown)}")
    root = ET.fromstring(model.urdf)
    link_ids: list[int] = []
    centers: list[FloatArray] = []
    radii: list[FloatArray] = []
    for element in root.findall("link"):
        name = element.get("name", "")
        if name not in wanted:
            continue
        for collision in element.findall("collision"):
            c, r = _cover_collision(collision, max_error, name)
            link_ids.extend([index[name]] * len(r))
            centers.append(c)
            radii.append(r)
    if not link_ids:
        return LinkSpheres(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0))
    order = np.argsort(np.array(link_ids), kind="stable")
    return LinkSpheres(np.array(link_ids)[order], np.concatenate(centers)[order],
                       np.concatenate(radii)[order])


def _origin(collision: ET.Element) -> Pose:
    origin = collision.find("origin")
    if origin is None:
        return Pose.identity()
    xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
    return Pose.from_xyz_rpy(xyz, rpy)


def _cover_collision(collision: ET.Element, max_error: float, link: str) -> tuple[FloatArray, FloatArray]:
    geometry = collision.find("geometry")
    if geometry is None or len(geometry) == 0:
        raise ModelError(f"link {link}: collision without geometry")
    shape = geometry[0]
    origin = _origin(collision)
    if shape.tag == "capsule":
        centers, radii = capsule_spheres(float(shape.get("radius", 0)), float(shape.get("length", 0)),
                                         max_error=max_error)
    elif shape.tag == "cylinder":
        # A cylinder lies inside the capsule of the same radius and length.
        centers, radii = capsule_spheres(float(shape.get("radius", 0)), float(shape.get("length", 0)),
                                         max_error=max_error)
    elif shape.tag == "sphere":
        centers, radii = np.zeros((1, 3)), np.array([float(shape.get("radius", 0))])
    elif shape.tag == "box":
        size = np.array([float(v) for v in shape.get("size", "0 0 0").split()])
        centers, radii = box_spheres(size, max_error=max_error)
    elif shape.tag == "mesh":
        scale = np.array([float(v) for v in shape.get("scale", "1 1 1").split()])
        points = mesh_points(shape.get("filename", ""), scale=scale)
        centers, radii = point_cloud_spheres(points, max_error=max_error)
    else:
        raise ModelError(f"link {link}: unsupported collision geometry {shape.tag!r}")
    return origin.transform_points(centers), radii + _PAD


def capsule_spheres(radius: float, length: float, *, max_error: float) -> tuple[FloatArray, FloatArray]:
    """Spheres (k, 3), (k,) covering a capsule along z centred at the origin.

    ``length`` [m] is the cylinder part (the URDF/pybullet convention); the fewest equal
    spheres on the axis whose radius exceeds ``radius`` by at most ``max_error``.
    """
    if radius <= 0 or length < 0:
        raise ModelError(f"bad capsule radius {radius} / length {length}")
    if length / 2 <= max_error:
        return np.zeros((1, 3)), np.array([radius + length / 2])
    # Spacing d between centres: R = sqrt(r^2 + (d/2)^2) <= r + max_error.
    d_max = 2.0 * np.sqrt((radius + max_error) ** 2 - radius ** 2)
    count = int(np.ceil(length / d_max)) + 1
    z = np.linspace(-length / 2, length / 2, count)
    spacing = length / (count - 1)
    centers = np.zeros((count, 3))
    centers[:, 2] = z
    return centers, np.full(count, np.sqrt(radius ** 2 + (spacing / 2) ** 2))


def box_spheres(size: ArrayLike, *, max_error: float) -> tuple[FloatArray, FloatArray]:
    """Grid spheres (k, 3), (k,) covering a box of full extents ``size`` (3,) centred at the origin.

    One sphere per grid cell, of the cell's half-diagonal; the grid is the smallest
    (fewest cells, then tightest) whose spheres bulge at most ``max_error`` beyond the
    box faces (a cell sphere exceeds its cell by half-diagonal - smallest half-extent).
    Falls back to the tightest grid of at most 8 cells per axis.
    """
    extents = np.asarray(size, dtype=np.float64)
    if extents.shape != (3,) or np.any(extents <= 0):
        raise ModelError(f"bad box size {extents}")
    best: tuple[float, float, tuple[int, int, int]] | None = None
    fallback: tuple[float, tuple[int, int, int]] | None = None
    n = range(1, _MAX_GRID_CELLS_PER_AXIS + 1)
    for counts in ((a, b, c) for a in n for b in n for c in n):
        half = extents / np.array(counts) / 2
        bulge = float(np.linalg.norm(half) - half.min())
        if bulge <= max_error:
            key = (float(np.prod(counts)), bulge, counts)
            if best is None or key[:2] < best[:2]:
                best = key
        if fallback is None or bulge < fallback[0]:
            fallback = (bulge, counts)
    assert fallback is not None
    counts = best[2] if best is not None else fallback[1]
    half = extents / np.array(counts) / 2
    axes = [np.linspace(-e / 2 + h, e / 2 - h, k) for e, h, k in zip(extents, half, counts)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid, np.full(grid.shape[0], float(np.linalg.norm(half)))


def mesh_points(filename: str, *, scale: ArrayLike = (1.0, 1.0, 1.0),
                samples: int = _MESH_SAMPLES, seed: int = 0) -> FloatArray:
    """Vertices plus ``samples`` area-uniform surface points (M, 3) of a mesh file [m]."""
    try:
        mesh = trimesh.load(filename, force="mesh")
    except (OSError, ValueError) as exc:
        raise ModelError(f"cannot load mesh {filename!r}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.vertices) == 0:
        raise ModelError(f"mesh {filename!r} is empty")
    points = [np.asarray(mesh.vertices, dtype=np.float64)]
    if len(mesh.faces) and samples > 0:
        surface, _ = trimesh.sample.sample_surface(mesh, samples, seed=seed)
        points.append(np.asarray(surface, dtype=np.float64))
    return np.concatenate(points) * np.asarray(scale, dtype=np.float64)


def _enclosing_sphere(points: FloatArray) -> tuple[FloatArray, float]:
    """A small sphere containing every point: the better of the box centre and Badoiu-Clarkson."""
    candidates = [(points.min(axis=0) + points.max(axis=0)) / 2]
    center = candidates[0].copy()
    for i in range(1, 64):
        far = points[np.argmax(np.sum((points - center) ** 2, axis=1))]
        center = center + (far - center) / (i + 1)
    candidates.append(center)
    radii = [float(np.sqrt(np.max(np.sum((points - c) ** 2, axis=1)))) for c in candidates]
    k = int(np.argmin(radii))
    return candidates[k], radii[k]


def _slab_spheres(points: FloatArray, axis: FloatArray, count: int) -> tuple[FloatArray, FloatArray, float]:
    """Enclosing spheres of ``count`` equal slabs along ``axis``, and their largest lateral excess [m]."""
    t = points @ axis
    edges = np.linspace(t.min(), t.max(), count + 1)
    labels = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, count - 1)
    centers, radii, excess = [], [], 0.0
    for label in range(count):
        slab = points[labels == label]
        if slab.shape[0] == 0:
            continue
        center, radius = _enclosing_sphere(slab)
        offset = slab - center
        lateral = offset - np.outer(offset @ axis, axis)
        excess = max(excess, radius - float(np.sqrt(np.max(np.sum(lateral ** 2, axis=1)))))
        centers.append(center)
        radii.append(radius)
    return np.array(centers), np.array(radii), excess


def point_cloud_spheres(points: ArrayLike, *, max_error: float,
                        max_spheres: int = _MAX_SPHERES_PER_MESH) -> tuple[FloatArray, FloatArray]:
    """Spheres (k, 3), (k,) whose union contains every point (M, 3).

    The points are cut into k equal slabs along their principal axis and each slab gets its
    (approximately minimal) enclosing sphere; k is the smallest count at which no sphere
    exceeds its slab's cross-section radius (the largest distance of a slab point from the
    axis through the sphere's centre) by more than ``max_error`` [m], at most
    ``max_spheres`` (then the count with the smallest excess).  Sphere ends bulge further
    past a flat end face; at the iiwa's joints that bulge lies inside the neighbouring link.
    """
    cloud = np.asarray(points, dtype=np.float64)
    if cloud.ndim != 2 or cloud.shape[1] != 3 or cloud.shape[0] == 0 or not np.all(np.isfinite(cloud)):
        raise InvalidInputError(f"points must be a finite (M, 3) array, got {cloud.shape}")
    if max_spheres < 1:
        raise InvalidInputError("max_spheres must be >= 1")
    _, _, vt = np.linalg.svd(cloud - cloud.mean(axis=0), full_matrices=False)
    axis = vt[0]
    best: tuple[float, FloatArray, FloatArray] | None = None
    for count in range(1, max_spheres + 1):
        centers, radii, excess = _slab_spheres(cloud, axis, count)
        if best is None or excess < best[0]:
            best = (excess, centers, radii)
        if excess <= max_error:
            return centers, radii
    assert best is not None
    return best[1], best[2]
