"""The rig file: reading, validating and writing it (atomically), and matching it to its mesh.

The format is documented in the README ("The rig file") and ``docs/design.md``. A rig is kept
in memory as the plain dict that the JSON holds, so that every stage can add its keys and an
untouched key is written back byte-identical.

Every rig goes through :func:`validate_rig` once, where it enters autofdp: :func:`read_rig` (the
commands), :func:`write_rig`, and ``autofdp.animate.animation.animate`` (the Python API). A
problem is a
:class:`~autofdp.errors.RigError` naming the file and the JSON path of the bad value, e.g.
``face.rig.json: fapu.ES0 must be a finite number > 0, got Infinity``. The big arrays (region
and FaceDefTable rows, thousands each) are checked with numpy.

:func:`check_mesh_matches` then compares the rig with the mesh it is used on: the vertex count,
the file's sha256 and the mesh's *topology* (:func:`topology_sha256`, the faces in file order in
the file's own vertex ids). Other topology is refused; the same topology in another file (moved
vertices: the paper's "same topology, new appearance") runs with a warning.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import re
from collections.abc import Iterable, Sequence
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from autofdp.errors import RigError
from autofdp.io.output import write_atomic

logger = logging.getLogger(__name__)

FORMAT = "autofdp-rig"
VERSION = 1

#: Keys every rig has, from `autofdp label`.
REQUIRED = ("format", "version", "mesh", "frame", "fapu", "fdp", "missing")
#: Keys a rig handed to ``autofdp.animate.animation.animate`` must have (it may be built in Python).
ANIMATION_REQUIRED = ("frame", "fapu")
FAPU_KEYS = ("ES0", "IRISD0", "ENS0", "MNS0", "MW0", "AU")
#: Table C-1's unit names of a FaceDefTable (its ``unit``; the FAPU is ``unit + "0"``, or AU).
UNITS = ("ES", "IRISD", "ENS", "MNS", "MW", "AU")
#: How far the face frame's axes may be from unit length and from orthogonal (the labeller
#: writes them to double precision; this allows hand edits to a few decimals).
FRAME_TOLERANCE = 1e-3
#: How many characters of a bad value a message shows.
SHOWN = 60

_HEX64 = re.compile(r"[0-9a-f]{64}")
_FDP_ID = re.compile(r"[0-9]+\.[0-9]+")
#: (rig sha256, mesh sha256) pairs already warned about in this process: one warning each.
_WARNED: set[tuple[str, str]] = set()


# ----------------------------------------------------------------------------------------------
# Reading and writing


def read_rig(path: str | Path) -> dict:
    """Read and validate a rig file.

    Raises
    ------
    RigError
        Missing, unreadable, not JSON, or not a valid rig (:func:`validate_rig`).
    """
    path = Path(path)
    if not path.is_file():
        raise RigError(f"{path}: rig file not found (make one with `autofdp label MESH -o {path}`)")
    try:
        rig = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise RigError(f"{path}: cannot read the rig file ({exc})") from None
    except json.JSONDecodeError as exc:
        raise RigError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise RigError(f"{path}: not a rig (JSON nested too deeply)") from None
    return validate_rig(rig, str(path))


def dumps_rig(rig: dict) -> str:
    """The rig as JSON text: one FDP per line, long arrays on one line, so diffs stay readable.

    Raises
    ------
    RigError
        A value JSON cannot hold (NaN or infinity would make a file other readers refuse).
    """
    try:
        return json.dumps(rig, indent=1, sort_keys=False, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise RigError(f"rig: cannot be written as JSON ({exc})") from None


def write_rig(rig: dict, path: str | Path) -> Path:
    """Validate and write a rig atomically."""
    validate_rig(rig, str(path))
    return write_atomic(path, dumps_rig(rig))


# ----------------------------------------------------------------------------------------------
# The rig and its mesh


def topology_sha256(faces: np.ndarray) -> str:
    """The rig's ``mesh.topology``: sha256 of the faces in file order, in file vertex ids.

    Parameters
    ----------
    faces : (m, 3) int
        :attr:`autofdp.io.mesh.FaceMesh.faces`: triangles into the file-order vertices (not the
        render mesh, which trimesh splits at UV seams), in the file's order.

    Returns
    -------
    str
        Hex digest of the ids as little-endian int64, row-major. Reordering the ``v`` lines of
        an OBJ (and renumbering its ``f`` lines to match) changes it; moving vertices does not.
    """
    faces = np.ascontiguousarray(np.asarray(faces).reshape(-1, 3), dtype="<i8")
    return hashlib.sha256(faces.tobytes()).hexdigest()


def check_mesh_matches(rig: dict, mesh: Any, where: str) -> None:
    """Refuse a rig made for another mesh; warn once when the mesh file has changed.

    Parameters
    ----------
    rig : dict
        A validated rig. One without a ``mesh`` entry (built in Python for
        ``autofdp.animate.animation.animate``) is only checked by its vertex ids, in
        :func:`validate_rig`.
    mesh : FaceMesh
        Uses ``path``, ``sha256``, ``vertices`` and ``faces`` (file order).
    where : str
        The rig's file name, for messages.

    Raises
    ------
    RigError
        Another vertex count, or the same count with other topology (other faces, or the
        vertices in another order: the rig's ids would move the wrong points).

    Notes
    -----
    The same sha256 is the file that was labelled: accepted. The same topology in another file
    (moved vertices, the paper's "same topology, new appearance") is accepted with one warning:
    the FAPU and regions are still those measured on the labelled shape. A rig written before
    the topology hash existed has none: it is accepted when the vertex count matches, as
    before, with one warning that the vertex order could not be checked. Refusing it would
    break every older rig of a mesh whose vertices were since moved, which is the common case.
    """
    info = rig.get("mesh")
    if info is None:
        return
    n, name = len(mesh.vertices), getattr(mesh, "path", "the mesh")
    relabel = f"relabel it with `autofdp label {name}`"
    if info["vertices"] != n:
        raise RigError(f"{where}: the rig is for a mesh of {info['vertices']} vertices, {name} "
                       f"has {n}; {relabel}")
    if info["sha256"] == mesh.sha256:
        return
    topology = info.get("topology")
    if topology is not None and topology != topology_sha256(mesh.faces):
        raise RigError(f"{where}: the rig is for another mesh: {name} has the same {n} vertices "
                       "but other faces or another vertex order, so the rig's vertex ids would "
                       f"move the wrong points; {relabel}")
    if (info["sha256"], mesh.sha256) in _WARNED:
        return
    _WARNED.add((info["sha256"], mesh.sha256))
    if topology is None:
        logger.warning("%s: %s is not the file this rig was labelled from, and the rig predates "
                       "the topology check, so only its vertex count (%d) could be compared; if "
                       "the face animates torn, %s", where, name, n, relabel)
    else:
        logger.warning("%s: %s is not the file this rig was labelled from: same faces and vertex "
                       "ids, other positions; animating it with the FAPU and regions measured on "
                       "the labelled shape (%s if its proportions changed)", where, name, relabel)


def check_rig_for_mesh(rig: Any, mesh: Any, where: str = "rig") -> dict:
    """The Python API's check of a rig dict before animating ``mesh``: validate, then match.

    The rig needs only :data:`ANIMATION_REQUIRED` (one built in Python may have no ``mesh``
    entry; its ids are then bounded by ``mesh``'s vertex count); a rig from a file is checked
    in full as :func:`read_rig` does.

    Raises
    ------
    RigError
        As :func:`validate_rig` and :func:`check_mesh_matches`.
    """
    validate_rig(rig, where, required=ANIMATION_REQUIRED, n_vertices=len(mesh.vertices))
    check_mesh_matches(rig, mesh, where)
    return rig


# ----------------------------------------------------------------------------------------------
# Validation


def validate_rig(rig: Any, where: str = "rig", *, required: Sequence[str] = REQUIRED,
                 n_vertices: int | None = None) -> dict:
    """Check a rig's structure, types and values; return it unchanged.

    Parameters
    ----------
    rig : dict
        The rig as JSON holds it.
    where : str
        The file name (or ``"rig"``) that starts every message.
    required : sequence of str
        Top-level keys that must be present (:data:`REQUIRED`; ``animate`` asks only for
        :data:`ANIMATION_REQUIRED`). Every key that is present is checked in full.
    n_vertices : int, optional
        Vertex count that bounds the ids when the rig has no ``mesh.vertices``.

    Raises
    ------
    RigError
        ``"{where}: {json path} must be ..., got {value}"`` for the first problem found.
    """
    if not isinstance(rig, dict):
        hint = " (read it with autofdp.io.rigfile.read_rig)" if isinstance(rig, str | Path) else ""
        raise RigError(f"{where}: a rig is a JSON object (dict){hint}, got {_type(rig)}")
    for key in required:
        if key not in rig:
            raise RigError(f"{where}: missing key {key!r}; is this an autofdp rig file?")
    check = _Checker(where, n_vertices)
    if "format" in rig and rig["format"] != FORMAT:
        check.fail("format", f"must be {json.dumps(FORMAT)}", rig["format"])
    if "version" in rig and not (type(rig["version"]) is int and rig["version"] == VERSION):
        raise RigError(
            f"{where}: rig version {_shown(rig['version'])} is not supported (this autofdp reads "
            f"version {VERSION}); relabel the mesh with `autofdp label`"
        )
    if "generator" in rig:
        check.string(rig["generator"], "generator")
    if "mesh" in rig:
        check.mesh(rig["mesh"])
    for key, method in (("frame", check.frame), ("fapu", check.fapu), ("fdp", check.fdps),
                        ("missing", check.missing), ("regions", check.regions),
                        ("facedeftables", check.facedeftables), ("rotations", check.rotations),
                        ("animation_notes", check.notes), ("labelling", check.labelling)):
        if key in rig:
            method(rig[key])
    return rig


def _type(value: Any) -> str:
    names = {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
             int: "an integer", float: "a number", type(None): "null"}
    return names.get(type(value), type(value).__name__)


def _shown(value: Any) -> str:
    """A value as the JSON file spells it (``Infinity``, ``true``, ``"abc"``), shortened."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = f"{type(value).__name__} {value!r}"
    return text if len(text) <= SHOWN else text[: SHOWN - 3] + "..."


def _key(path: str, key: str) -> str:
    """JSON path of an entry of an object keyed by FDP or FAP: ``fdp["2.1"]``."""
    return f"{path}[{json.dumps(key)}]"


class _Checker:
    """The checks of :func:`validate_rig`; ``fail`` raises with the file and JSON path."""

    def __init__(self, where: str, n_vertices: int | None) -> None:
        self.where = where
        self.n = n_vertices

    def fail(self, path: str, what: str, value: Any) -> None:
        raise RigError(f"{self.where}: {path} {what}, got {_shown(value)}")

    # --- scalars

    def object(self, value: Any, path: str) -> dict:
        if not isinstance(value, dict):
            self.fail(path, "must be an object", value)
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            self.fail(path, "must be a string", value)
        return value

    def number(self, value: Any, path: str, *, low: float | None = None, low_open: bool = False,
               high: float | None = None) -> float:
        """A finite JSON number (not ``true``: bool is an int in Python) in [low, high]."""
        ok = type(value) in (int, float) and math.isfinite(value)
        if ok and low is not None:
            ok = value > low if low_open else value >= low
        if ok and high is not None:
            ok = value <= high
        if not ok:
            self.fail(path, "must be a finite number" + _range(low, low_open, high), value)
        return float(value)

    def vertex(self, value: Any, path: str) -> int:
        if type(value) is not int or value < 0 or (self.n is not None and value >= self.n):
            self.fail(path, f"must be an integer vertex id in {self._ids()}", value)
        return value

    def vector3(self, value: Any, path: str) -> np.ndarray:
        if not (isinstance(value, list) and len(value) == 3):
            self.fail(path, "must be [x, y, z], three finite numbers", value)
        for k, c in enumerate(value):
            self.number(c, f"{path}[{k}]")
        return np.asarray(value, dtype=np.float64)

    def fdp_id(self, value: Any, path: str) -> str:
        from autofdp.resources import fdp_points

        if not (isinstance(value, str) and _FDP_ID.fullmatch(value) and value in fdp_points()):
            self.fail(path, "must be an MPEG-4 feature point id such as \"2.1\"", value)
        return value

    def fap_key(self, key: Any, path: str) -> None:
        text = str(key) if type(key) in (int, str) else ""
        if not (text.isdigit() and text.isascii() and 3 <= int(text) <= 68):
            raise RigError(f"{self.where}: {path}: key {_shown(key)} must be a FAP number 3..68")

    def _ids(self) -> str:
        return f"0..{self.n - 1}" if self.n is not None else "0.. (the mesh's vertex count - 1)"

    # --- big arrays, with numpy

    def _list(self, value: Any, path: str, what: str) -> list:
        if not isinstance(value, list):
            self.fail(path, f"must be a list of {what}", value)
        return value

    def _types(self, values: list, allowed: tuple[type, ...], path: str, what: str) -> None:
        """Each item's exact type (so ``true`` and ``12.0`` are refused as vertex ids)."""
        if not set(map(type, values)) <= set(allowed):
            k = next(i for i, v in enumerate(values) if type(v) not in allowed)
            self.fail(f"{path}[{k}]", f"must be {what}", values[k])

    def vertex_ids(self, value: Any, path: str) -> np.ndarray:
        """``(k,) int64`` vertex ids, each an integer in ``0..n-1``."""
        what = f"an integer vertex id in {self._ids()}"
        values = self._list(value, path, "integer vertex ids")
        self._types(values, (int,), path, what)
        try:
            ids = np.asarray(values, dtype=np.int64).reshape(-1)
        except OverflowError:
            ids = np.asarray([min(max(v, -1), 2**62) for v in values], dtype=np.int64)
        bad = (ids < 0) | (ids >= self.n if self.n is not None else False)
        if bad.any():
            k = int(np.argmax(bad))
            self.fail(f"{path}[{k}]", f"must be {what}", values[k])
        return ids

    def numbers(self, value: Any, path: str, *, low: float | None = None,
                high: float | None = None) -> np.ndarray:
        """``(k,) float64`` finite numbers in [low, high]."""
        what = "a finite number" + _range(low, False, high)
        values = self._list(value, path, "finite numbers")
        self._types(values, (int, float), path, what)
        array = np.asarray(values, dtype=np.float64).reshape(-1)
        bad = ~np.isfinite(array)
        if low is not None:
            bad |= array < low
        if high is not None:
            bad |= array > high
        if bad.any():
            k = int(np.argmax(bad))
            self.fail(f"{path}[{k}]", f"must be {what}", values[k])
        return array

    def rows3(self, value: Any, path: str) -> np.ndarray:
        """``(k, 3) float64`` rows of three finite numbers."""
        rows = self._list(value, path, "[dx, dy, dz] rows")
        if not (set(map(type, rows)) <= {list} and set(map(len, rows)) <= {3}):
            k = next(i for i, r in enumerate(rows) if not (isinstance(r, list) and len(r) == 3))
            self.fail(f"{path}[{k}]", "must be [dx, dy, dz], three finite numbers", rows[k])
        flat = list(chain.from_iterable(rows))
        if not set(map(type, flat)) <= {int, float}:
            k = next(i for i, v in enumerate(flat) if type(v) not in (int, float))
            self.fail(f"{path}[{k // 3}][{k % 3}]", "must be a finite number", flat[k])
        array = np.asarray(flat, dtype=np.float64).reshape(-1, 3)
        bad = ~np.isfinite(array).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            c = int(np.argmax(~np.isfinite(array[k])))
            self.fail(f"{path}[{k}][{c}]", "must be a finite number", rows[k][c])
        return array

    def same_length(self, path: str, arrays: dict[str, np.ndarray]) -> None:
        first, *others = arrays
        for key in others:
            if len(arrays[key]) != len(arrays[first]):
                raise RigError(f"{self.where}: {path}.{key} has {len(arrays[key])} entries but "
                               f"{path}.{first} has {len(arrays[first])}; expected one per vertex")

    # --- sections

    def mesh(self, value: Any) -> None:
        info = self.object(value, "mesh")
        for key in ("sha256", "vertices"):
            if key not in info:
                raise RigError(f"{self.where}: mesh has no {key!r}; relabel the mesh with "
                               "`autofdp label`")
        if "path" in info:
            self.string(info["path"], "mesh.path")
        for key in ("sha256", "topology"):
            if key in info and not (isinstance(info[key], str) and _HEX64.fullmatch(info[key])):
                self.fail(f"mesh.{key}", "must be a sha256 (64 hex digits)", info[key])
        for key in ("vertices", "faces"):
            if key in info and not (type(info[key]) is int and info[key] >= 1):
                self.fail(f"mesh.{key}", "must be an integer >= 1", info[key])
        self.n = info["vertices"]

    def frame(self, value: Any) -> None:
        frame = self.object(value, "frame")
        vectors = {}
        for key in ("origin", "x", "y", "z"):
            if key not in frame:
                raise RigError(f"{self.where}: frame has no {key!r}; relabel the mesh")
            vectors[key] = self.vector3(frame[key], f"frame.{key}")
        axes = np.array([vectors["x"], vectors["y"], vectors["z"]])
        for k, key in enumerate("xyz"):
            if abs(np.linalg.norm(axes[k]) - 1.0) > FRAME_TOLERANCE:
                self.fail(f"frame.{key}", "must be a unit vector", frame[key])
        gram = axes @ axes.T
        if np.abs(gram - np.eye(3)).max() > FRAME_TOLERANCE or np.linalg.det(axes) < 0:
            raise RigError(f"{self.where}: frame.x, frame.y, frame.z must be orthogonal unit "
                           "vectors with z = x cross y; relabel the mesh or fix the frame")

    def fapu(self, value: Any) -> None:
        fapu = self.object(value, "fapu")
        for key in FAPU_KEYS:
            if key not in fapu:
                raise RigError(f"{self.where}: fapu has no {key}; relabel the mesh")
            self.number(fapu[key], f"fapu.{key}", low=0.0, low_open=True)

    def fdps(self, value: Any) -> None:
        for fdp, entry in self.object(value, "fdp").items():
            path = _key("fdp", fdp)
            self.fdp_id(fdp, f"fdp: key {json.dumps(fdp)}")
            entry = self.object(entry, path)
            for key in ("vertex", "position"):
                if key not in entry:
                    raise RigError(f"{self.where}: {path} has no {key!r}")
            self.vertex(entry["vertex"], f"{path}.vertex")
            self.vector3(entry["position"], f"{path}.position")
            if "confidence" in entry:
                self.number(entry["confidence"], f"{path}.confidence", low=0.0, high=1.0)
            if "source" in entry and entry["source"] not in ("auto", "manual"):
                self.fail(f"{path}.source", 'must be "auto" or "manual"', entry["source"])
            for key in ("method", "note"):
                if key in entry:
                    self.string(entry[key], f"{path}.{key}")
            if "interior" in entry and not isinstance(entry["interior"], bool):
                self.fail(f"{path}.interior", "must be true or false", entry["interior"])

    def missing(self, value: Any) -> None:
        for fdp, reason in self.object(value, "missing").items():
            self.fdp_id(fdp, f"missing: key {json.dumps(fdp)}")
            self.string(reason, _key("missing", fdp))

    def regions(self, value: Any) -> None:
        for fdp, entry in self.object(value, "regions").items():
            path = _key("regions", fdp)
            self.fdp_id(fdp, f"regions: key {json.dumps(fdp)}")
            entry = self.object(entry, path)
            self._need(entry, path, ("vertices", "weights"))
            if "vertex" in entry:
                self.vertex(entry["vertex"], f"{path}.vertex")
            if "radius" in entry:
                self.number(entry["radius"], f"{path}.radius", low=0.0, low_open=True)
            if "falloff" in entry:
                self.string(entry["falloff"], f"{path}.falloff")
            arrays = {"vertices": self.vertex_ids(entry["vertices"], f"{path}.vertices"),
                      "weights": self.numbers(entry["weights"], f"{path}.weights", low=0, high=1)}
            if "distances" in entry:
                arrays["distances"] = self.numbers(entry["distances"], f"{path}.distances", low=0)
            self.same_length(path, arrays)

    def facedeftables(self, value: Any) -> None:
        for fap, entry in self.object(value, "facedeftables").items():
            path = _key("facedeftables", fap)
            self.fap_key(fap, "facedeftables")
            entry = self.object(entry, path)
            self._need(entry, path, ("unit", "vertices", "motion"))
            if entry["unit"] not in UNITS:
                self.fail(f"{path}.unit", f"must be one of {', '.join(UNITS)}", entry["unit"])
            if "fdp" in entry:
                self.fdp_id(entry["fdp"], f"{path}.fdp")
            arrays = {"vertices": self.vertex_ids(entry["vertices"], f"{path}.vertices"),
                      "motion": self.rows3(entry["motion"], f"{path}.motion")}
            if "motion_negative" in entry:
                arrays["motion_negative"] = self.rows3(entry["motion_negative"],
                                                       f"{path}.motion_negative")
            if ("motion_above" in entry) != ("interval_border" in entry):
                self.fail(f"{path}.motion_above", "and interval_border must come together",
                          entry.get("motion_above", entry.get("interval_border")))
            if "motion_above" in entry:
                self.number(entry["interval_border"], f"{path}.interval_border", low=0.0,
                            low_open=True)
                arrays["motion_above"] = self.rows3(entry["motion_above"], f"{path}.motion_above")
            self.same_length(path, arrays)

    def rotations(self, value: Any) -> None:
        for fap, entry in self.object(value, "rotations").items():
            path = _key("rotations", fap)
            self.fap_key(fap, "rotations")
            entry = self.object(entry, path)
            self._need(entry, path, ("center", "axis", "vertices"))
            self.vector3(entry["center"], f"{path}.center")
            axis = self.vector3(entry["axis"], f"{path}.axis")
            if not np.linalg.norm(axis) > 1e-12:
                self.fail(f"{path}.axis", "must be a non-zero vector", entry["axis"])
            if "radians_per_unit" in entry:
                self.number(entry["radians_per_unit"], f"{path}.radians_per_unit", low=0.0,
                            low_open=True)
            if "fdp" in entry:
                self.fdp_id(entry["fdp"], f"{path}.fdp")
            if "kind" in entry:
                self.string(entry["kind"], f"{path}.kind")
            arrays = {"vertices": self.vertex_ids(entry["vertices"], f"{path}.vertices")}
            if "weights" in entry:
                arrays["weights"] = self.numbers(entry["weights"], f"{path}.weights", low=0,
                                                 high=1)
            self.same_length(path, arrays)

    def notes(self, value: Any) -> None:
        for key, note in self.object(value, "animation_notes").items():
            self.string(note, _key("animation_notes", key))

    def labelling(self, value: Any) -> None:
        # A record of the run; only its doubts are read back (the overview, review).
        labelling = self.object(value, "labelling")
        if "doubts" not in labelling:
            return
        for k, doubt in enumerate(self._list(labelling["doubts"], "labelling.doubts",
                                             "doubts")):
            path = f"labelling.doubts[{k}]"
            doubt = self.object(doubt, path)
            self._need(doubt, path, ("code", "message", "fdps"))
            for key in ("code", "message"):
                if not (isinstance(doubt[key], str) and doubt[key].strip()
                        and "\n" not in doubt[key]):
                    self.fail(f"{path}.{key}", "must be a one-line string", doubt[key])
            for j, fdp in enumerate(self._list(doubt["fdps"], f"{path}.fdps",
                                               "feature point ids")):
                self.fdp_id(fdp, f"{path}.fdps[{j}]")

    def _need(self, entry: dict, path: str, keys: Iterable[str]) -> None:
        for key in keys:
            if key not in entry:
                raise RigError(f"{self.where}: {path} has no {key!r}; relabel the mesh")


def _range(low: float | None, low_open: bool, high: float | None) -> str:
    if low is not None and high is not None:
        return f" in [{low:g}, {high:g}]"
    if low is not None:
        return f" {'>' if low_open else '>='} {low:g}"
    return f" <= {high:g}" if high is not None else ""
