"""The editing model of ``autofdp review``: selection, moves, radii, undo/redo, save.

Plain Python and numpy, no GUI imports: the window (:mod:`autofdp.review.window`) is a thin layer
that turns keys and clicks into calls of :class:`ReviewModel` and draws what it reports, so every
edit is unit-tested without a display.

State. The rig is kept as the plain dict of the JSON file (:mod:`autofdp.io.rigfile`). An edit
never mutates an entry in place: it puts a *new* entry object into ``rig["fdp"]`` (and new region /
FaceDefTable / rotation entries from :func:`autofdp.rig.assemble.rebuild_fdp`, which returns the
rig's own objects for everything it did not rebuild). A command therefore records the rig's edited
top-level sections as shallow copies (dicts of references, a few hundred pointers) before and
after; undo and redo swap them back in. Untouched entries are the very objects read from the file,
so they serialise byte-identically on save, and undoing every edit restores the file exactly.

What an edit does *not* change: the face frame, the FAPU and the barriers' cut lines are those of
the labelled rig (moving 3.5 does not re-measure ES0: that would rescale every table). Relabel
with ``autofdp label --keep-manual`` to re-measure them around the manual points.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from autofdp.animate.deform import N_COLUMNS, Deformer
from autofdp.io.rigfile import write_rig
from autofdp.resources import fap_table

logger = logging.getLogger(__name__)

#: Confidence below which an FDP is flagged (red marker); as the overview picture.
LOW_CONFIDENCE = 0.4
#: The rig's sections an edit may replace; each command snapshots them.
EDITED_SECTIONS = ("fdp", "missing", "regions", "facedeftables", "rotations")

Status = Literal["auto", "manual", "missing"]
BuilderFactory = Callable[[np.ndarray, np.ndarray, dict], Any]
Rebuild = Callable[..., dict]


def fdp_sort_key(fdp_id: str) -> tuple[int, int]:
    """Numeric order of feature point ids: ``"2.10"`` after ``"2.9"``."""
    group, _, index = fdp_id.partition(".")
    return int(group), int(index or 0)


@dataclass(frozen=True)
class Command:
    """One undoable edit.

    Attributes
    ----------
    label : str
        What it did, for messages ("move 2.1 to vertex 120").
    fdp : str
        The feature point it edited (undo and redo select it again).
    before, after : dict of str to dict
        Shallow copies of the rig's :data:`EDITED_SECTIONS` around the edit.
    state : int
        Unique id of the state after the edit (what :attr:`ReviewModel.dirty` compares).
    """

    label: str
    fdp: str
    before: dict[str, dict]
    after: dict[str, dict]
    state: int


def _default_builder(vertices: np.ndarray, faces: np.ndarray, rig: dict) -> Any:
    from autofdp.rig.regions import RegionBuilder

    return RegionBuilder(vertices, faces, rig)


def _default_rebuild(builder: Any, rig: dict, fdp_id: str, radius: float | None = None) -> dict:
    from autofdp.rig.assemble import rebuild_fdp

    return rebuild_fdp(builder, rig, fdp_id, radius)


def _has_default_radius(fdp_id: str) -> bool:
    from autofdp.rig.regions import has_default_radius

    return has_default_radius(fdp_id)


class ReviewModel:
    """Edit a rig: select FDPs, move them to vertices, change region radii, undo, save.

    Parameters
    ----------
    vertices : (n, 3) float
        Neutral file-order mesh vertices, mesh units.
    faces : (m, 3) int
        Triangles into ``vertices``.
    rig : dict
        The rig as read by :func:`autofdp.io.rigfile.read_rig`; edited in place (sections replaced).
    path : Path, optional
        Where :meth:`save` writes by default (the rig file that was opened).
    builder_factory : callable, optional
        ``(vertices, faces, rig) -> builder`` with ``.build(fdp_id, radius)``; default
        :class:`autofdp.rig.regions.RegionBuilder`. Made on the first edit that rebuilds a region
        (its
        precomputation costs a few seconds on a large head, so opening the window stays fast).
    rebuild : callable, optional
        ``(builder, rig, fdp_id, radius) -> {"regions", "facedeftables", "rotations"}``; default
        :func:`autofdp.rig.assemble.rebuild_fdp`.
    has_radius : callable, optional
        ``fdp_id -> bool``: whether an FDP without a region in the rig gets one when edited;
        default :func:`autofdp.rig.regions.has_default_radius`.

    Attributes
    ----------
    rig : dict
        The current rig.
    selected : str or None
        The selected FDP id.
    path : Path or None
        The current save path (changed by save-as).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, rig: dict, *,
                 path: str | Path | None = None,
                 builder_factory: BuilderFactory | None = None,
                 rebuild: Rebuild | None = None,
                 has_radius: Callable[[str], bool] | None = None) -> None:
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"vertices must be (n, 3), got {self.vertices.shape}")
        self.rig = rig
        self.path = Path(path) if path is not None else None
        self.selected: str | None = None
        self._builder_factory = builder_factory or _default_builder
        self._rebuild = rebuild or _default_rebuild
        self._has_radius = has_radius or _has_default_radius
        self._builder: Any = None
        self._builder_cut: tuple = ()
        self._undo: list[Command] = []
        self._redo: list[Command] = []
        self._ids = itertools.count(1)
        self._saved_state = 0
        self._original = self._snapshot()
        self._used = np.flatnonzero(np.bincount(self.faces.ravel(), minlength=len(self.vertices)))
        self._preview_deformer: tuple[tuple, Deformer] | None = None

    # -- queries ------------------------------------------------------------------------------

    @property
    def fdp_ids(self) -> list[str]:
        """Every labelled and missing FDP id, in numeric order."""
        ids = set(self.rig["fdp"]) | set(self.rig.get("missing", {}))
        return sorted(ids, key=fdp_sort_key)

    def status(self, fdp_id: str) -> Status:
        """``"manual"`` (placed in review), ``"auto"`` (labelled) or ``"missing"``.

        Raises
        ------
        KeyError
            For an id the rig neither labels nor lists as missing.
        """
        entry = self.rig["fdp"].get(fdp_id)
        if entry is not None:
            return "manual" if entry.get("source") == "manual" else "auto"
        if fdp_id in self.rig.get("missing", {}):
            return "missing"
        raise KeyError(f"feature point {fdp_id} is not in the rig")

    def confidence(self, fdp_id: str) -> float | None:
        """The FDP's confidence in [0, 1]; None when it is missing."""
        entry = self.rig["fdp"].get(fdp_id)
        return None if entry is None else float(entry.get("confidence", 1.0))

    def low_confidence(self, fdp_id: str) -> bool:
        """Whether a labelled FDP's confidence is below :data:`LOW_CONFIDENCE` (missing: False)."""
        conf = self.confidence(fdp_id)
        return conf is not None and conf < LOW_CONFIDENCE

    def position(self, fdp_id: str) -> np.ndarray | None:
        """``(3,) float64`` the FDP's surface point, mesh units; None when missing."""
        entry = self.rig["fdp"].get(fdp_id)
        return None if entry is None else np.asarray(entry["position"], dtype=np.float64)

    def note(self, fdp_id: str) -> str:
        """The labeller's note, or why the FDP is missing ("" if none)."""
        entry = self.rig["fdp"].get(fdp_id)
        if entry is not None:
            return str(entry.get("note", ""))
        return str(self.rig.get("missing", {}).get(fdp_id, ""))

    def radius(self, fdp_id: str | None = None) -> float | None:
        """Region radius of the FDP (default the selected one), mesh units; None if no region."""
        fdp_id = fdp_id or self.selected
        region = self.rig.get("regions", {}).get(fdp_id) if fdp_id else None
        return None if region is None else float(region["radius"])

    def faps_for(self, fdp_id: str | None = None) -> list[int]:
        """FAPs whose Table C-1 ``fdp`` column names the point (default the selected), sorted."""
        fdp_id = fdp_id or self.selected
        return sorted(f for f, row in fap_table().items() if row["fdp"] == fdp_id)

    def region_weights(self, fdp_id: str | None = None) -> np.ndarray:
        """``(n,) float64`` the FDP's region weights per vertex (0 outside; all 0 if no region)."""
        weights = np.zeros(len(self.vertices))
        fdp_id = fdp_id or self.selected
        region = self.rig.get("regions", {}).get(fdp_id) if fdp_id else None
        if region is not None:
            weights[np.asarray(region["vertices"], dtype=np.int64)] = region["weights"]
        return weights

    def nearest_fdp(self, point: np.ndarray, max_distance: float | None = None) -> str | None:
        """The labelled FDP whose position is nearest ``point`` (a clicked marker).

        Parameters
        ----------
        point : (3,) float
            Mesh coordinates.
        max_distance : float, optional
            Mesh units; None when no FDP is that close.
        """
        ids = list(self.rig["fdp"])
        if not ids:
            return None
        positions = np.array([self.rig["fdp"][i]["position"] for i in ids], dtype=np.float64)
        dist = np.linalg.norm(positions - np.asarray(point, dtype=np.float64), axis=1)
        k = int(np.argmin(dist))
        if max_distance is not None and dist[k] > max_distance:
            return None
        return ids[k]

    def nearest_vertex(self, point: np.ndarray, candidates: np.ndarray | None = None) -> int:
        """The vertex nearest ``point`` among ``candidates`` (default: every vertex on a face).

        Parameters
        ----------
        point : (3,) float
            Mesh coordinates.
        candidates : (k,) int, optional
            Vertex ids to choose from (e.g. the three corners of a picked triangle).
        """
        ids = self._used if candidates is None else np.asarray(candidates, dtype=np.int64)
        dist = np.linalg.norm(self.vertices[ids] - np.asarray(point, dtype=np.float64), axis=1)
        return int(ids[int(np.argmin(dist))])

    def problems(self) -> list[str]:
        """FDPs to look at: missing or of low confidence, in numeric order."""
        return [i for i in self.fdp_ids if self.status(i) == "missing" or self.low_confidence(i)]

    def changed_fdps(self) -> list[str]:
        """FDPs whose entry differs from the opened rig's (moved or placed, not undone)."""
        before = self._original["fdp"]
        return [i for i in self.fdp_ids if self.rig["fdp"].get(i) is not before.get(i)]

    # -- selection ----------------------------------------------------------------------------

    def select(self, fdp_id: str | None) -> None:
        """Select an FDP (labelled or missing) by id; None clears the selection.

        Raises
        ------
        KeyError
            For an id the rig does not know.
        """
        if fdp_id is not None:
            self.status(fdp_id)  # raises KeyError for an unknown id
        self.selected = fdp_id

    def select_next(self, step: int = 1, *, problems_only: bool = False) -> str | None:
        """Select the next (``step=-1``: previous) FDP in numeric order, wrapping around.

        Parameters
        ----------
        step : int
            +1 next, -1 previous.
        problems_only : bool
            Cycle only through :meth:`problems` (missing or low confidence).

        Returns
        -------
        str or None
            The new selection (None if there is nothing to cycle through).
        """
        ids = self.problems() if problems_only else self.fdp_ids
        if not ids:
            return self.selected
        if self.selected in ids:
            k = (ids.index(self.selected) + step) % len(ids)
        else:
            # from an FDP outside the cycle, go to the first one after (or before) it
            order = [fdp_sort_key(i) for i in ids]
            here = fdp_sort_key(self.selected) if self.selected else None
            after = [j for j, key in enumerate(order) if here is None or key > here]
            k = (after[0] if after else 0) if step > 0 else ((after[0] - 1) if after else -1)
        self.selected = ids[k]
        return self.selected

    # -- edits --------------------------------------------------------------------------------

    def move_to_vertex(self, vertex_id: int, position: np.ndarray | None = None) -> bool:
        """Move the selected FDP to a vertex (places it when it was missing).

        The entry becomes ``{"vertex", "position", "confidence": 1.0, "source": "manual",
        "method": "manual"}`` (other keys kept, the labeller's ``note`` dropped); the FDP's
        region and the FaceDefTables/rotations of the FAPs it drives are rebuilt.

        Parameters
        ----------
        vertex_id : int
            File-order vertex the animation will move.
        position : (3,) float, optional
            The exact surface point clicked, mesh units; default the vertex's position.

        Returns
        -------
        bool
            False (nothing recorded) when the FDP is already exactly there.

        Raises
        ------
        ValueError
            No FDP is selected, or the vertex id is out of range.
        """
        fdp_id = self._require_selection()
        vertex_id = int(vertex_id)
        if not 0 <= vertex_id < len(self.vertices):
            raise ValueError(f"vertex {vertex_id} is outside 0..{len(self.vertices) - 1}")
        point = self.vertices[vertex_id] if position is None else np.asarray(position, float)
        old = self.rig["fdp"].get(fdp_id)
        new_position = [float(x) for x in point]
        if old is not None and old["vertex"] == vertex_id and old["position"] == new_position:
            return False
        entry = {k: v for k, v in (old or {}).items() if k != "note"}
        entry.update(vertex=vertex_id, position=new_position, confidence=1.0, source="manual",
                     method="manual")
        before = self._snapshot()
        self.rig["fdp"] = {**self.rig["fdp"], fdp_id: entry}
        if fdp_id in self.rig.get("missing", {}):
            self.rig["missing"] = {k: v for k, v in self.rig["missing"].items() if k != fdp_id}
        verb = "place" if old is None else "move"
        self._rebuild_selected(fdp_id, None)
        self._record(f"{verb} {fdp_id} at vertex {vertex_id}", fdp_id, before)
        return True

    def set_radius(self, radius: float) -> bool:
        """Set the selected FDP's region radius (mesh units) and rebuild its region and tables.

        Returns
        -------
        bool
            False when the radius is unchanged.

        Raises
        ------
        ValueError
            No FDP selected, the FDP is missing, the rig has no regions, or ``radius <= 0``.
        """
        fdp_id = self._require_selection()
        if fdp_id not in self.rig["fdp"]:
            raise ValueError(f"{fdp_id} is missing: place it (shift+click) before sizing it")
        if "regions" not in self.rig:
            raise ValueError("the rig has no regions (labelled with --no-regions); relabel it")
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be positive, got {radius}")
        old = self.radius(fdp_id)
        if old is not None and np.isclose(old, radius, rtol=1e-9, atol=0.0):
            return False
        before = self._snapshot()
        self._apply_rebuild(fdp_id, float(radius))
        new = self.radius(fdp_id)
        self._record(f"radius of {fdp_id} {old or 0:.4g} -> {new or 0:.4g}", fdp_id, before)
        return True

    def scale_radius(self, factor: float) -> bool:
        """Multiply the selected FDP's radius by ``factor`` (the +/- keys); see :meth:`set_radius`.

        Raises
        ------
        ValueError
            As :meth:`set_radius`, or the FDP has no region yet.
        """
        fdp_id = self._require_selection()
        radius = self.radius(fdp_id)
        if radius is None and fdp_id not in self.rig["fdp"]:
            raise ValueError(f"{fdp_id} is missing: place it (shift+click) before sizing it")
        if radius is None:
            raise ValueError(f"{fdp_id} has no influence region (it drives no FAP)")
        return self.set_radius(radius * factor)

    # -- undo / redo --------------------------------------------------------------------------

    @property
    def can_redo(self) -> bool:
        """Whether there is an undone edit to redo."""
        return bool(self._redo)

    def undo(self) -> Command | None:
        """Undo the last edit and select its FDP; None when there is nothing to undo."""
        if not self._undo:
            return None
        command = self._undo.pop()
        self._restore(command.before)
        self._redo.append(command)
        self.selected = command.fdp
        return command

    def redo(self) -> Command | None:
        """Redo the last undone edit and select its FDP; None when there is nothing to redo."""
        if not self._redo:
            return None
        command = self._redo.pop()
        self._restore(command.after)
        self._undo.append(command)
        self.selected = command.fdp
        return command

    @property
    def history(self) -> list[str]:
        """Labels of the edits that undo would revert, oldest first."""
        return [c.label for c in self._undo]

    # -- saving -------------------------------------------------------------------------------

    @property
    def dirty(self) -> bool:
        """Whether the rig differs from what was last saved (or opened)."""
        return self._state != self._saved_state

    def save(self, path: str | Path | None = None) -> Path:
        """Write the rig atomically (:func:`autofdp.io.rigfile.write_rig`).

        Parameters
        ----------
        path : str or Path, optional
            Save-as: write there and make it the save path from now on. Default :attr:`path`.

        Returns
        -------
        Path
            The file written.

        Raises
        ------
        ValueError
            No path given and the model has none.
        autofdp.errors.OutputError, autofdp.errors.RigError
            From :func:`autofdp.io.rigfile.write_rig` (nothing written, the model stays dirty).
        """
        target = Path(path) if path is not None else self.path
        if target is None:
            raise ValueError("no file to save to: give a path (save as)")
        written = write_rig(self.rig, target)
        self.path = target
        self._saved_state = self._state
        logger.info("saved %s (%d edits; changed FDPs: %s)", written, len(self._undo),
                    " ".join(self.changed_fdps()) or "none")
        return written

    # -- FAP preview --------------------------------------------------------------------------

    def preview(self, fap: int, value: float) -> np.ndarray:
        """Vertices deformed by one FAP, for the preview keys: what ``autofdp animate`` plays.

        The positions come from :class:`autofdp.animate.deform.Deformer` on the current rig,
        the deformation the animation path uses (FaceDefTables blended where regions overlap,
        then the jaw, eyeball and head rotations). It is made again after an edit, undo or
        redo changes the tables or rotations. A FAP with neither gives the neutral mesh.

        Parameters
        ----------
        fap : int
            FAP number (3-68).
        value : float
            FAP value in its unit (FAPU/1024 or AU).

        Returns
        -------
        (n, 3) float64
            File-order positions, mesh units (a new array): the neutral plus the animation's
            float32 displacement.
        """
        if value == 0 or not self.previewable(fap):
            return self.vertices.copy()
        values = np.zeros(N_COLUMNS)
        values[fap] = value
        deformer = self._deformer()
        # The animation's displacement on the exact neutral: vertices the FAP leaves alone stay
        # where they are, not at their float32 rounding.
        return self.vertices + (deformer.deform_frame(values) - deformer.neutral)

    def previewable(self, fap: int) -> bool:
        """Whether the rig has a FaceDefTable or rotation for ``fap``."""
        rotation = self.rig.get("rotations", {}).get(str(fap))
        return str(fap) in self.rig.get("facedeftables", {}) or (
            isinstance(rotation, dict) and "axis" in rotation)

    # -- internals ----------------------------------------------------------------------------

    @property
    def _state(self) -> int:
        return self._undo[-1].state if self._undo else 0

    def _require_selection(self) -> str:
        if self.selected is None:
            raise ValueError("no feature point selected (n/b to choose one, or click its marker)")
        return self.selected

    def _snapshot(self) -> dict[str, dict]:
        """Shallow copies of the edited sections (entries shared, never mutated)."""
        return {k: dict(self.rig[k]) for k in EDITED_SECTIONS if k in self.rig}

    def _restore(self, snapshot: Mapping[str, dict]) -> None:
        for key, section in snapshot.items():
            self.rig[key] = dict(section)

    def _record(self, label: str, fdp_id: str, before: dict[str, dict]) -> None:
        self._undo.append(Command(label, fdp_id, before, self._snapshot(), next(self._ids)))
        self._redo.clear()
        logger.info("%s", label)

    def _rebuild_selected(self, fdp_id: str, radius: float | None) -> None:
        """Rebuild the FDP's animation data if it has (or should have) a region."""
        if "regions" not in self.rig:
            logger.info("the rig has no regions; only %s's position is changed", fdp_id)
            return
        if fdp_id in self.rig["regions"] or self._has_radius(fdp_id):
            self._apply_rebuild(fdp_id, radius)

    def _cut_key(self) -> tuple:
        """Where the lip and eyelid cuts run: the vertices of the FDPs they pass through."""
        from autofdp.rig.regions import cut_waypoints

        return tuple(self.rig["fdp"].get(w, {}).get("vertex") for w in cut_waypoints())

    def _apply_rebuild(self, fdp_id: str, radius: float | None) -> None:
        # The builder's barrier cuts pass through the lip and eyelid points as they were when
        # it was made; once one of those has moved (by an edit, undo or redo) it is made anew,
        # so the cut follows the corrected point. Other regions are not rebuilt.
        if self._builder is None or self._builder_cut != self._cut_key():
            self._builder = self._builder_factory(self.vertices, self.faces, self.rig)
            self._builder_cut = self._cut_key()
        fresh = self._rebuild(self._builder, self.rig, fdp_id, radius)
        for key in ("regions", "facedeftables", "rotations"):
            if key in fresh and (key in self.rig or fresh[key]):
                self.rig[key] = fresh[key]

    def _deformer(self) -> Deformer:
        """The animation's deformer for the rig as it is now (kept while its sections are).

        Edits, undo and redo replace the rig's sections with new objects and never change one
        in place, so the sections themselves (held here, not their ids) say whether it is stale.
        """
        sections = tuple(self.rig.get(key) for key in ("fapu", "facedeftables", "rotations"))
        cached = self._preview_deformer
        if cached is None or any(a is not b for a, b in zip(cached[0], sections, strict=True)):
            cached = self._preview_deformer = (sections, Deformer(self.vertices, self.rig))
        return cached[1]
