"""Export the rigged face as a GLB that three.js or Blender play without autofdp.

Layout of the file:

- one mesh (the render mesh: split at UV seams, with UVs and the texture when present) whose
  morph targets are the FAPs, named in ``mesh.extras.targetNames`` (``fap03_open_jaw``) -- the
  names three.js (``morphTargetDictionary``) and Blender (shape keys) show;
- **translational FAP** j: one target, the displacement at value **1024** (one FAPU). A frame's
  weight is ``value / 1024``: weights stay in about [-1, 1], inside Blender's shape-key slider
  range (-10..10), where value-1 targets would need weights in the hundreds;
- **rotational FAPs other than the head** (eyeballs 23-26, a jaw rotation): two targets each,
  ``..._sin`` = ``w (k x v)`` with weight ``sin(a)`` and ``..._vers`` = ``w^2 (k (k.v) - v)`` with
  weight ``1 - cos(a)`` (``a = value * radians_per_unit``, ``v = p - centre``). Rodrigues' formula
  is exactly this sum for a rigid part (``w = 1``: a real eyeball rotates exactly, with no
  shrinking), second-order accurate for partial weights. Two axes of one eye add instead of
  composing: an error of ``a_yaw * a_pitch * r`` (0.04 r at 0.2 rad each);
- **head FAPs 48-50**: a rotation animation of a parent node translated to the rig's pivot (the
  mesh node under it is translated back), quaternion per frame ``R_yaw R_pitch R_roll`` as
  :mod:`autofdp.animate.deform` composes them. This is exact when the head weights are 1 on every
  vertex; with a neck fall-off the whole mesh turns rigidly (logged);
- one animation: a ``weights`` channel (LINEAR) on the mesh node and, for the head, a
  ``rotation`` channel (LINEAR: glTF slerps quaternions) on the pivot node. Sampler times are
  ``frame_number / fps`` seconds, except where glTF cannot take them (negative, repeated or
  huge frame numbers: :func:`sampler_times`).

Morph targets are **sparse accessors** (glTF 2.0, "Sparse Accessors") wherever that is smaller:
only the vertices a target moves (value not exactly 0, so nothing is lost), each as a vertex
index and its value; a target that moves most of the mesh stays dense. A face's FAP or ARKit
target moves a small part of the head (the ICT head's 67 ARKit and viseme targets: 17 % of the
vertex slots), so the file shrinks about 4.5 times. three.js's ``GLTFLoader`` and Blender's
importer expand sparse accessors on load (docs/notes/arkit.md says what was checked).
"""

from __future__ import annotations

import io
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
from PIL import Image
from scipy.spatial.transform import Rotation as SciRotation

from autofdp.animate.deform import HEAD_FAPS, Deformer, Joint
from autofdp.geometry.normals import NormalOperator
from autofdp.io.output import write_atomic
from autofdp.resources import fap_table

logger = logging.getLogger(__name__)

#: Value of a translational FAP at morph weight 1 (one FAPU).
WEIGHT_UNIT = 1024.0

_FLOAT = pygltflib.FLOAT
_ARRAY = pygltflib.ARRAY_BUFFER
_INDEX = pygltflib.ELEMENT_ARRAY_BUFFER


@dataclass
class MorphSet:
    """Morph targets and their per-frame weights.

    Attributes
    ----------
    names : list of str
        One per target.
    targets : list of (k, 3) float32
        Displacements per render vertex, mesh units.
    weights : (f, t) float32
        Weight of every target in every frame.
    """

    names: list[str]
    targets: list[np.ndarray]
    weights: np.ndarray


def fap_label(fap: int) -> str:
    """``fap03_open_jaw``: the FAP number (two digits) and its Table C-1 name."""
    name = fap_table().get(fap, {}).get("name", "")
    return f"fap{fap:02d}_{name}" if name else f"fap{fap:02d}"


def build_morphs(deformer: Deformer, values: np.ndarray, to_file: np.ndarray) -> MorphSet:
    """Targets for the translational FAPs and the non-head rotations; weights per frame.

    Parameters
    ----------
    deformer : Deformer
    values : (f, 69) float
        FAP values per frame.
    to_file : (k,) int64
        Render vertex -> file vertex.
    """
    names, targets, columns = [], [], []
    for fap, delta in deformer.morph_targets().items():
        names.append(fap_label(fap))
        targets.append((delta * WEIGHT_UNIT)[to_file])
        columns.append(values[:, fap] / WEIGHT_UNIT)
    # A table's second interval: its own target, weighted by the value's negative part only.
    for fap, delta in deformer.morph_targets(below_zero=True).items():
        names.append(fap_label(fap) + "_negative")
        targets.append((delta * WEIGHT_UNIT)[to_file])
        columns.append(np.minimum(values[:, fap], 0.0) / WEIGHT_UNIT)
    # An interval above a positive border: weighted by how far the value is beyond it.
    borders = dict(zip(deformer.above_faps, deformer.borders.tolist(), strict=True))
    for fap, delta in deformer.morph_targets(above=True).items():
        names.append(fap_label(fap) + "_above")
        targets.append((delta * WEIGHT_UNIT)[to_file])
        columns.append(np.maximum(values[:, fap] - borders[fap], 0.0) / WEIGHT_UNIT)
    for joint in deformer.joints:
        if set(joint.faps) <= set(HEAD_FAPS):
            continue
        for rot in joint.rotations:
            sin_target, vers_target = _rotation_targets(deformer.neutral, joint, rot)
            angle = values[:, rot.fap] * rot.radians_per_unit
            names += [fap_label(rot.fap) + "_sin", fap_label(rot.fap) + "_vers"]
            targets += [sin_target[to_file], vers_target[to_file]]
            columns += [np.sin(angle), 1.0 - np.cos(angle)]
    weights = np.stack(columns, axis=1) if columns else np.zeros((len(values), 0))
    return MorphSet(names, targets, weights.astype(np.float32))


def _rotation_targets(neutral: np.ndarray, joint: Joint, rot) -> tuple[np.ndarray, np.ndarray]:
    """``w (k x v)`` and ``w^2 (k (k.v) - v)`` per file vertex (zero off the joint)."""
    v = neutral[joint.vertices].astype(np.float64) - rot.center
    k = rot.axis
    w = joint.weights.astype(np.float64)[:, None]
    sin_t = np.zeros(neutral.shape, np.float32)
    vers_t = np.zeros(neutral.shape, np.float32)
    sin_t[joint.vertices] = w * np.cross(k, v)
    vers_t[joint.vertices] = w**2 * (np.outer(v @ k, k) - v)
    return sin_t, vers_t


def head_quaternions(deformer: Deformer, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The head joint's rotation per frame as glTF quaternions, and its pivot.

    Returns
    -------
    quaternions : (f, 4) float32 or None
        ``[x, y, z, w]`` of ``R_yaw R_pitch R_roll``; None when the rig has no head rotation.
    pivot : (3,) float64 or None
    """
    for joint in deformer.joints:
        if not set(joint.faps) <= set(HEAD_FAPS):
            continue
        if joint.vertices.size != deformer.n or np.any(joint.weights != 1):
            # Documented in the README: glTF has no per-vertex rotation without a skin, so the
            # head node turns the whole mesh; the neck blend is in the MP4 and OBJ outputs only.
            logger.info(
                "head rotation has per-vertex weights; the GLB turns the whole mesh rigidly"
            )
        total = SciRotation.identity(len(values))
        for rot in joint.rotations:  # application order: later ones compose on the left
            rotvec = np.outer(values[:, rot.fap] * rot.radians_per_unit, rot.axis)
            total = SciRotation.from_rotvec(rotvec) * total
        return total.as_quat().astype(np.float32), joint.center
    return None, None


def sampler_times(frame_numbers: np.ndarray, fps: float) -> np.ndarray:
    """Keyframe times (s, float32) that glTF accepts: ``>= 0`` and strictly increasing.

    A frame's time is ``frame_number / fps`` (fap_format.md, section 5), which is what a file
    numbered from 0 or 1 gets. A file's frame numbers can break glTF's rule for a sampler's
    input (section 5.25 of the specification: strictly increasing, and never negative) in three
    ways, each handled with one warning:

    - **negative** numbers: the times start at 0 (``(n - n_0) / fps``), keeping the gaps;
    - numbers so large that float32 (the only component type glTF allows for times) cannot
      tell consecutive frames apart (above about 2**23 / fps s: a frame counter of a clock,
      not of the clip): the same shift to 0;
    - numbers that **repeat or go back** (visage's encoder allows both; frames are played in
      file order, as in the MP4), or gaps too wide for float32 even after the shift: the file
      order, ``k / fps``.

    Raises
    ------
    ValueError
        If ``fps`` is not a positive number for which ``k / fps`` is a valid time (a
        programming error: :func:`autofdp.animate.fapfile.read_fap` bounds the frame rate).
    """
    fps = float(fps)
    frames = np.asarray(frame_numbers, np.float64).reshape(-1)
    if frames.size == 0:
        return np.zeros(0, np.float32)
    if frames.size > 1 and np.any(np.diff(frames) <= 0):
        logger.warning("frame numbers repeat or go back; the GLB's keyframes follow the file "
                       "order, one every 1/%g s", fps)
        return _checked_times(np.arange(frames.size) / fps, fps)
    times = (frames / fps).astype(np.float32)
    if _valid_times(times):
        return times
    shifted = ((frames - frames[0]) / fps).astype(np.float32)
    if _valid_times(shifted):
        reason = "negative" if frames[0] < 0 else "too large for float32 times"
        logger.warning("frame numbers are %s (first %d); the GLB's keyframes start at 0 s",
                       reason, frames[0])
        return shifted
    logger.warning("frame numbers are too far apart for float32 times; the GLB's keyframes "
                   "follow the file order, one every 1/%g s", fps)
    return _checked_times(np.arange(frames.size) / fps, fps)


def _valid_times(times: np.ndarray) -> bool:
    """glTF's rule for an animation sampler's input: finite, >= 0, strictly increasing."""
    return bool(np.isfinite(times).all() and times[0] >= 0 and np.all(np.diff(times) > 0))


def _checked_times(times: np.ndarray, fps: float) -> np.ndarray:
    times = times.astype(np.float32)
    if not _valid_times(times):
        raise ValueError(f"fps {fps!r} gives no valid glTF keyframe times for {times.size} frames")
    return times


class _Blob:
    """The GLB's binary chunk: buffer views appended 4-byte aligned, accessors made for them."""

    def __init__(self, gltf: pygltflib.GLTF2, *, sparse: bool = True) -> None:
        self.gltf = gltf
        self.sparse = sparse
        self.parts: list[bytes] = []
        self.size = 0

    def view(self, data: bytes, target: int | None = None) -> int:
        pad = -self.size % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        self.gltf.bufferViews.append(
            pygltflib.BufferView(
                buffer=0, byteOffset=self.size, byteLength=len(data), target=target
            )
        )
        self.parts.append(data)
        self.size += len(data)
        return len(self.gltf.bufferViews) - 1

    def accessor(self, array: np.ndarray, kind: str, target: int | None = None,
                 bounds: bool = False) -> int:
        array = np.ascontiguousarray(array)
        component = pygltflib.UNSIGNED_INT if array.dtype == np.uint32 else _FLOAT
        count = array.shape[0] if kind != pygltflib.SCALAR or array.ndim == 1 else array.size
        accessor = pygltflib.Accessor(
            bufferView=self.view(array.tobytes(), target), componentType=component,
            count=int(count), type=kind,
        )
        if bounds:
            flat = array.reshape(int(count), -1)
            accessor.min = flat.min(axis=0).astype(float).tolist()
            accessor.max = flat.max(axis=0).astype(float).tolist()
        self.gltf.accessors.append(accessor)
        return len(self.gltf.accessors) - 1

    def morph_accessor(self, delta: np.ndarray, bounds: bool = False) -> int:
        """A morph target attribute (``(k, 3)``), sparse where that is smaller, else dense.

        Dense always when the blob was made with ``sparse=False``.

        Sparse (glTF 2.0, "Sparse Accessors": an accessor without a bufferView is zeros, and
        ``sparse`` writes the ``count`` listed vertices) stores only the vertices whose value is
        not exactly zero, so it is lossless: 2 (or 4) bytes of index + 12 of value per moved
        vertex against 12 per vertex dense. A target that moves nothing still lists one vertex
        (0, with value 0): the specification requires ``sparse.count >= 1``, and some loaders
        do not read a bufferView-less accessor without ``sparse``. ``min`` / ``max`` (required
        for a target's POSITION) are those of the whole target, the zeros included.
        """
        delta = np.ascontiguousarray(delta, np.float32)
        moved = np.flatnonzero(np.any(delta != 0, axis=1))
        if moved.size == 0:
            moved = np.zeros(1, np.int64)
        index_type = np.uint16 if len(delta) <= 0xFFFF else np.uint32
        sparse_bytes = moved.size * (np.dtype(index_type).itemsize + delta.itemsize * 3)
        if not self.sparse or sparse_bytes >= delta.nbytes:
            return self.accessor(delta, pygltflib.VEC3, _ARRAY, bounds=bounds)
        component = (pygltflib.UNSIGNED_SHORT if index_type is np.uint16
                     else pygltflib.UNSIGNED_INT)
        # Sparse views carry no `target` (the specification forbids it: they are not vertex
        # buffers a GPU binds, the loader expands them).
        indices = self.view(moved.astype(index_type).tobytes())
        values = self.view(delta[moved].tobytes())
        accessor = pygltflib.Accessor(
            bufferView=None, byteOffset=None, componentType=_FLOAT, count=len(delta),
            type=pygltflib.VEC3,
            sparse=pygltflib.Sparse(
                count=int(moved.size),
                indices=pygltflib.AccessorSparseIndices(bufferView=indices, byteOffset=None,
                                                        componentType=component),
                values=pygltflib.AccessorSparseValues(bufferView=values, byteOffset=None),
            ),
        )
        if bounds:
            accessor.min = delta.min(axis=0).astype(float).tolist()
            accessor.max = delta.max(axis=0).astype(float).tolist()
        self.gltf.accessors.append(accessor)
        return len(self.gltf.accessors) - 1

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def build_glb(
    mesh, deformer: Deformer, values: np.ndarray, frame_numbers: np.ndarray, fps: float,
    *, name: str = "autofdp face", sparse: bool = True,
) -> bytes:
    """The GLB file's bytes (see the module docstring for the layout).

    Parameters
    ----------
    mesh : FaceMesh
    deformer : Deformer
    values : (f, 69) float
        Low-level FAP values per frame.
    frame_numbers : (f,) int
    fps : float
    name : str
        Scene and animation name.
    sparse : bool
        Morph targets as sparse accessors where that is smaller (:meth:`_Blob.morph_accessor`);
        False writes every vertex of every target.
    """
    to_file = np.asarray(mesh.render_to_file, np.int64)
    faces = np.asarray(mesh.render_mesh.faces, np.uint32)
    positions = deformer.neutral[to_file]
    morphs = build_morphs(deformer, np.asarray(values, np.float64), to_file)
    quats, pivot = head_quaternions(deformer, np.asarray(values, np.float64))
    if not np.isfinite(morphs.weights).all() or (quats is not None
                                                 and not np.isfinite(quats).all()):
        # read_fap refuses such values with file:line; this guards other callers.
        raise ValueError("FAP values give non-finite morph weights or head rotations")

    gltf = pygltflib.GLTF2(asset=pygltflib.Asset(generator="autofdp", version="2.0"))
    blob = _Blob(gltf, sparse=sparse)
    attributes = pygltflib.Attributes(
        POSITION=blob.accessor(positions, pygltflib.VEC3, _ARRAY, bounds=True)
    )
    material = _material(gltf, blob, mesh, attributes)
    targets = [
        {"POSITION": blob.morph_accessor(t, bounds=True)} for t in morphs.targets
    ]
    primitive = pygltflib.Primitive(
        attributes=attributes, indices=blob.accessor(faces.ravel(), pygltflib.SCALAR, _INDEX),
        material=material, targets=targets or None, mode=pygltflib.TRIANGLES,
    )
    gltf.meshes.append(pygltflib.Mesh(
        name=name, primitives=[primitive],
        weights=[0.0] * len(targets) if targets else None,
        extras={"targetNames": morphs.names},
    ))
    face_node = pygltflib.Node(name="face", mesh=0)
    gltf.nodes.append(face_node)
    roots = [0]
    if quats is not None:
        face_node.translation = (-pivot).tolist()
        pivot_node = pygltflib.Node(name="head_pivot", translation=pivot.tolist(), children=[0])
        gltf.nodes.append(pivot_node)
        roots = [1]
    gltf.scenes.append(pygltflib.Scene(name=name, nodes=roots))
    gltf.scene = 0
    _animation(gltf, blob, morphs, quats, sampler_times(frame_numbers, fps), name)
    gltf.buffers.append(pygltflib.Buffer(byteLength=blob.size))
    gltf.set_binary_blob(blob.bytes())
    return b"".join(gltf.save_to_bytes())


def _material(gltf: pygltflib.GLTF2, blob: _Blob, mesh, attributes) -> int:
    """A textured material when the mesh has UVs and an image, else a plain skin colour."""
    pbr = pygltflib.PbrMetallicRoughness(
        baseColorFactor=[0.86, 0.70, 0.60, 1.0], metallicFactor=0.0, roughnessFactor=0.7
    )
    uv, texture = getattr(mesh, "uv", None), getattr(mesh, "texture", None)
    if uv is not None and texture is not None:
        st = np.asarray(uv, np.float32).copy()
        st[:, 1] = 1.0 - st[:, 1]  # OBJ v points up, glTF t points down the image
        attributes.TEXCOORD_0 = blob.accessor(st, pygltflib.VEC2, _ARRAY)
        png = io.BytesIO()
        Image.fromarray(np.asarray(texture, np.uint8)).save(png, format="PNG")
        gltf.images.append(pygltflib.Image(bufferView=blob.view(png.getvalue()),
                                           mimeType="image/png"))
        gltf.samplers.append(pygltflib.Sampler())
        gltf.textures.append(pygltflib.Texture(source=0, sampler=0))
        pbr.baseColorFactor = [1.0, 1.0, 1.0, 1.0]
        pbr.baseColorTexture = pygltflib.TextureInfo(index=0)
    gltf.materials.append(pygltflib.Material(name="skin", pbrMetallicRoughness=pbr,
                                             doubleSided=True))
    return 0


def _animation(gltf, blob: _Blob, morphs: MorphSet, quats, times: np.ndarray, name: str) -> None:
    if len(times) == 0 or (not morphs.names and quats is None):
        return
    time_acc = blob.accessor(times, pygltflib.SCALAR, bounds=True)
    samplers, channels = [], []
    if morphs.names:
        out = blob.accessor(morphs.weights.ravel(), pygltflib.SCALAR)
        samplers.append(pygltflib.AnimationSampler(input=time_acc, output=out,
                                                   interpolation="LINEAR"))
        channels.append(pygltflib.AnimationChannel(
            sampler=len(samplers) - 1, target=pygltflib.AnimationChannelTarget(node=0,
                                                                               path="weights")))
    if quats is not None:
        out = blob.accessor(quats, pygltflib.VEC4)
        samplers.append(pygltflib.AnimationSampler(input=time_acc, output=out,
                                                   interpolation="LINEAR"))
        channels.append(pygltflib.AnimationChannel(
            sampler=len(samplers) - 1, target=pygltflib.AnimationChannelTarget(node=1,
                                                                               path="rotation")))
    gltf.animations.append(pygltflib.Animation(name=name, samplers=samplers, channels=channels))


def write_glb(
    path: str | os.PathLike[str], mesh, deformer: Deformer, values: np.ndarray,
    frame_numbers: np.ndarray, fps: float,
) -> Path:
    """Build the GLB (:func:`build_glb`) and write it atomically; returns the path.

    Raises
    ------
    OutputError
        Unwritable destination (nothing is left behind).
    """
    data = build_glb(mesh, deformer, values, frame_numbers, fps, name=Path(path).stem)
    written = write_atomic(path, data)
    logger.info("wrote %s (%.1f MB)", path, len(data) / 1e6)
    return written


def build_target_glb(mesh, names: list[str], displacements: np.ndarray, *,
                     name: str = "autofdp face", sparse: bool = True) -> bytes:
    """A GLB of the neutral mesh with named morph targets and no animation.

    What avatar tools expect of a blend-shape head: one mesh whose targets are named in
    ``mesh.extras.targetNames`` (Blender's glTF importer makes them shape keys, three.js its
    ``morphTargetDictionary``), vertex normals with their change per target (``NORMAL`` in
    each target, so three.js shades a moved face right; Blender recomputes them), and the
    mesh's texture.

    Parameters
    ----------
    mesh : FaceMesh
    names : list of str
        One per target.
    displacements : (t, n, 3) float
        Per file vertex, mesh units, weight 1.
    name : str
        Scene and mesh name.
    sparse : bool
        Targets as sparse accessors where that is smaller (:meth:`_Blob.morph_accessor`; the
        ICT head's 67 targets: 10.7 MB instead of 47.8); False writes every vertex.
    """
    to_file = np.asarray(mesh.render_to_file, np.int64)
    faces = np.asarray(mesh.render_mesh.faces, np.uint32)
    neutral = np.asarray(mesh.vertices, np.float64)
    normal_of = NormalOperator(mesh.faces, len(neutral))
    base_normals = _unit_normals(normal_of(neutral))
    gltf = pygltflib.GLTF2(asset=pygltflib.Asset(generator="autofdp", version="2.0"))
    blob = _Blob(gltf, sparse=sparse)
    attributes = pygltflib.Attributes(
        POSITION=blob.accessor(neutral[to_file].astype(np.float32), pygltflib.VEC3, _ARRAY,
                               bounds=True),
        NORMAL=blob.accessor(base_normals[to_file], pygltflib.VEC3, _ARRAY),
    )
    material = _material(gltf, blob, mesh, attributes)
    targets = []
    for delta in np.asarray(displacements, np.float64):
        normals = _unit_normals(normal_of(neutral + delta))
        targets.append({
            "POSITION": blob.morph_accessor(delta[to_file], bounds=True),
            "NORMAL": blob.morph_accessor((normals - base_normals)[to_file]),
        })
    primitive = pygltflib.Primitive(
        attributes=attributes, indices=blob.accessor(faces.ravel(), pygltflib.SCALAR, _INDEX),
        material=material, targets=targets or None, mode=pygltflib.TRIANGLES,
    )
    gltf.meshes.append(pygltflib.Mesh(name=name, primitives=[primitive],
                                      weights=[0.0] * len(targets) if targets else None,
                                      extras={"targetNames": list(names)}))
    gltf.nodes.append(pygltflib.Node(name=name, mesh=0))
    gltf.scenes.append(pygltflib.Scene(name=name, nodes=[0]))
    gltf.scene = 0
    gltf.buffers.append(pygltflib.Buffer(byteLength=blob.size))
    gltf.set_binary_blob(blob.bytes())
    return b"".join(gltf.save_to_bytes())


def _unit_normals(normals: np.ndarray) -> np.ndarray:
    """float32 unit normals; a vertex no face uses gets +z (glTF requires unit NORMALs)."""
    normals = np.asarray(normals, np.float64).copy()
    length = np.linalg.norm(normals, axis=1)
    normals[length < 1e-12] = (0.0, 0.0, 1.0)
    return (normals / np.linalg.norm(normals, axis=1)[:, None]).astype(np.float32)
