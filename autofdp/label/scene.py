"""The mesh as labelling sees it: oriented, with one renderer and one ray caster for all views.

Labelling works on the mesh's connected surface (:func:`autofdp.io.mesh.check_surface`): a
triangle soup welded, duplicate triangles dropped, in file vertex ids. Once the face is found,
:meth:`LabelScene.keep_to_head` narrows the scene to the parts of that head, so that a second
head in the file is neither drawn nor hit by the geometric searches (ears, jaw, skull, tongue).
"""

from __future__ import annotations

import dataclasses
import logging
from functools import cached_property

import numpy as np
import trimesh

from autofdp.errors import MeshError
from autofdp.geometry.components import connected_parts
from autofdp.io.mesh import FaceMesh, SurfaceCheck
from autofdp.render.camera import Camera, framing_camera
from autofdp.render.raycast import SurfaceCaster
from autofdp.render.renderer import Renderer

logger = logging.getLogger(__name__)

#: A part belongs to the chosen head when the centre of its bounding box lies inside the face's
#: part's bounding box grown by this fraction of that box's diagonal (eyeballs, teeth, tongue
#: and lashes lie inside the head; another head beside it does not).
HEAD_MARGIN = 0.1


class LabelScene:
    """The oriented mesh with its renderer and ray caster, shared by every view.

    Attributes
    ----------
    vertices : (n, 3) float
        ``rotation @ mesh.vertices``: +Y up, the face toward +Z; file order.
    faces : (m', 3) int
        The triangles labelling works on, file vertex ids: :attr:`surface`'s, and after
        :meth:`keep_to_head` only the chosen head's. ``caster`` face ids index these.
    used : (u,) int
        Vertices that ``faces`` reference.
    surface : SurfaceCheck
        The mesh's connected surface.
    notes : list of str
        One line per repair or choice, for the rig's ``labelling.notes``.

    ``vertex_colors (n, 3)`` (file order, optional) draw the mesh in another look than the
    labelling's lit skin (:mod:`autofdp.render.shading`).

    Raises
    ------
    MeshError
        When the mesh is a triangle soup that cannot be welded into a surface.
    """

    def __init__(self, mesh: FaceMesh, rotation: np.ndarray, size: int,
                 vertex_colors: np.ndarray | None = None) -> None:
        surface = mesh.surface
        if not surface:
            raise MeshError(surface.problem)
        for note in surface.notes:
            logger.warning("%s: %s", mesh.path, note)
        self.mesh = mesh
        self.surface: SurfaceCheck = surface
        self.notes: list[str] = list(surface.notes)
        self.rotation = rotation
        self.vertices = mesh.vertices @ rotation.T
        self.faces = surface.faces
        self.used = np.unique(self.faces)
        self.size = size
        self.renderer = Renderer(render_view(mesh, surface) if surface.changed else mesh,
                                 size, size, vertex_colors)
        self.caster = SurfaceCaster(self.vertices, self.faces)
        self._drawn = self.vertices

    @cached_property
    def components(self) -> np.ndarray:
        """Connected part of each vertex, ``(n,) int`` (eyeballs, teeth... are separate).

        Computed once, on the whole surface (before :meth:`keep_to_head`), and shared by every
        stage that asks which part a point is on (skin, head parts, eyes, tongue, the rig).
        """
        return connected_parts(self.surface.faces, len(self.vertices))

    @cached_property
    def _used_tree(self):
        from scipy.spatial import cKDTree

        return cKDTree(self.vertices[self.used])

    def skin_part(self, points: np.ndarray) -> int:
        """The connected part (:attr:`components`) nearest most of ``points (k, 3)``: the skin.

        Eyeballs, teeth, eyelash strips and eye-occlusion films are parts of their own.
        """
        _, nearest = self._used_tree.query(np.asarray(points, float).reshape(-1, 3))
        return int(np.bincount(self.components[self.used[nearest]]).argmax())

    def head_parts(self, face_part: int) -> np.ndarray:
        """The connected parts of the head whose face is on part ``face_part``: ``(p,) int``.

        A part is the head's when the centre of its bounding box lies within the face part's
        bounding box grown by :data:`HEAD_MARGIN` of its diagonal.
        """
        labels, used = self.components, self.used
        count = int(labels.max()) + 1
        lo = np.full((count, 3), np.inf)
        hi = np.full((count, 3), -np.inf)
        np.minimum.at(lo, labels[used], self.vertices[used])
        np.maximum.at(hi, labels[used], self.vertices[used])
        present = np.isfinite(lo).all(axis=1)
        margin = HEAD_MARGIN * np.linalg.norm(hi[face_part] - lo[face_part])
        centre = np.where(present[:, None], 0.5 * (np.where(present[:, None], lo, 0.0)
                                                   + np.where(present[:, None], hi, 0.0)), np.inf)
        inside = present & np.all((centre >= lo[face_part] - margin)
                                  & (centre <= hi[face_part] + margin), axis=1)
        inside[face_part] = True
        return np.flatnonzero(inside)

    def keep_to_head(self, points: np.ndarray) -> int:
        """Narrow the scene to the head whose face is at ``points (k, 3)`` (working coordinates).

        The face's part is the one most of ``points`` are nearest (:meth:`skin_part`), so a
        point on an eyelash strip or an eye film does not stand for the head.

        ``faces``, ``used`` and ``caster`` keep only the head's parts (:meth:`head_parts`), and
        the other parts are no longer drawn. Returns how many parts were left out.
        """
        part = self.skin_part(points)
        keep = np.zeros(int(self.components.max()) + 1, bool)
        keep[self.head_parts(part)] = True
        on_head = keep[self.components[self.faces[:, 0]]]
        left_out = int((~keep[np.unique(self.components[self.used])]).sum())
        if left_out == 0:
            return 0
        self.faces = self.faces[on_head]
        self.used = np.unique(self.faces)
        self.caster = SurfaceCaster(self.vertices, self.faces)
        self.__dict__.pop("_used_tree", None)
        # Parts left out are drawn collapsed onto one point of the head: zero-area triangles.
        hidden = ~keep[self.components]
        self._drawn = self.vertices.copy()
        self._drawn[hidden] = self.vertices[self.used[0]]
        return left_out

    def narrowing(self) -> tuple:
        """What :meth:`keep_to_head` changes, to give back to :meth:`widen` (a face given up)."""
        return self.faces, self.used, self.caster, self._drawn

    def widen(self, narrowing: tuple) -> None:
        """Undo :meth:`keep_to_head` back to ``narrowing`` (:meth:`narrowing`'s)."""
        self.faces, self.used, self.caster, self._drawn = narrowing
        self.__dict__.pop("_used_tree", None)

    def render(self, camera: Camera) -> np.ndarray:
        """The oriented mesh seen by ``camera``: ``(h, w, 3) uint8``."""
        return self.renderer.draw(self._drawn, camera)

    def whole_view(self) -> Camera:
        """A camera on the +Z side looking at the whole mesh, +Y up."""
        return framing_camera(
            self.vertices[self.used], np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]),
            self.size, self.size, margin=1.05,
        )

    def close(self) -> None:
        self.renderer.close()


def render_view(mesh: FaceMesh, surface: SurfaceCheck) -> FaceMesh:
    """``mesh`` to draw as its welded surface: shaded smoothly across welded corners.

    The renderer sums face normals over the file's faces, so a soup drawn as loaded is shaded
    flat, triangle by triangle, and duplicate triangles fight for the same pixels. Here the
    render vertices are the distinct (welded vertex, UV) pairs of ``surface.faces``: the soup
    is drawn like the mesh it was exported from, split only where its texture is.

    Returns
    -------
    FaceMesh
        A copy of ``mesh`` (same file vertices) with a new ``render_mesh``,
        ``render_to_file`` and ``uv``.
    """
    old_faces = np.asarray(mesh.render_mesh.faces, np.int64)[surface.kept]
    corner = old_faces.ravel()
    key = [surface.rep[mesh.render_to_file[corner]]]
    if mesh.uv is not None:
        uv = np.ascontiguousarray(mesh.uv[corner], np.float64)
        key += [uv[:, 0].view(np.int64), uv[:, 1].view(np.int64)]
    _, pick, inverse = np.unique(np.stack(key, axis=1), axis=0, return_index=True,
                                 return_inverse=True)
    source = corner[pick]  # an old render vertex for each new one
    render_to_file = surface.rep[mesh.render_to_file[source]]
    faces = inverse.reshape(-1, 3)
    uv = None if mesh.uv is None else np.asarray(mesh.uv)[source]
    visual = None
    old_visual = mesh.render_mesh.visual
    if getattr(old_visual, "kind", None) == "vertex":
        visual = trimesh.visual.ColorVisuals(
            vertex_colors=np.asarray(old_visual.vertex_colors)[source])
    render_mesh = trimesh.Trimesh(mesh.vertices[render_to_file], faces, visual=visual,
                                  process=False)
    # The renderer sums normals over ``faces``: the welded ones, so the soup shades smoothly.
    return dataclasses.replace(mesh, faces=np.asarray(surface.faces, np.int64),
                               render_mesh=render_mesh, render_to_file=render_to_file, uv=uv)
