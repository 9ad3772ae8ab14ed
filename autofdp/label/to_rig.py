"""The rig from the labels: each FDP's own vertex, positions in the user's mesh coordinates.

A point goes to the nearest corner of its triangle (or the vertex the geometry chose), onto the
skin when it landed on an eyelash strip or an eye film, and to a free vertex when another FDP
took its own; the face frame and FAPU are measured on the result.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from autofdp import __version__
from autofdp.fapu import FaceFrame, measure_fapu
from autofdp.io.rigfile import topology_sha256
from autofdp.label.fdp_map import FdpEstimate
from autofdp.label.scene import LabelScene
from autofdp.render.raycast import SurfaceCaster

#: Nearest vertices searched for a free one when two FDPs snapped to the same vertex.
FREE_VERTEX_CANDIDATES = 32


def assemble_rig(
    scene: LabelScene,
    estimates: dict[str, FdpEstimate],
    missing: dict[str, str],
    axes: np.ndarray,
    n_views: int,
    seconds: dict[str, float],
) -> dict:
    """Assemble the rig in the user's mesh coordinates (``axes (3, 3)``: working frame).

    ``seconds`` are the stages' timings, for ``labelling.seconds``.
    """
    mesh, rotation = scene.mesh, scene.rotation
    ids = sorted(estimates, key=fdp_sort_key)
    working = np.stack([estimates[i].point for i in ids])
    surface, face, bary = scene.caster.closest(working)
    # The FDP's vertex: the corner of its triangle it is closest to (the paper moves vertices);
    # a point the geometry put on a vertex (an opening's corner, a lip's side of the slit)
    # keeps that vertex, which may not be the nearest corner of the nearest triangle.
    vertex = scene.faces[face, np.argmax(bary, axis=1)]
    tree = cKDTree(scene.vertices[scene.used])
    distance, nearest = tree.query(working)
    exact = distance < 1e-7 * np.ptp(scene.vertices[scene.used], axis=0).max()
    vertex[exact] = scene.used[nearest[exact]]
    for k, fdp in enumerate(ids):
        if estimates[fdp].vertex is not None:
            vertex[k] = estimates[fdp].vertex
    # The skin is the connected part most points landed on; a point that snapped to an
    # eyelash strip or an eye-occlusion ring hovering over the skin (ICT, MakeHuman) moves to
    # the closest point of the skin instead, so its FAPs move the face (to the nearest skin
    # vertex, it jumped by 3.4 % of ES0 when the point fell on the ring in one labelling and
    # on the skin in the next). Pupils may be on an eyeball.
    labels = scene.components
    skin = np.bincount(labels[vertex]).argmax()
    skin_faces = scene.faces[labels[scene.faces[:, 0]] == skin]
    es0_guess = np.linalg.norm(working[ids.index("3.5")] - working[ids.index("3.6")]) if {
        "3.5", "3.6"} <= set(ids) else np.ptp(scene.vertices[scene.used], axis=0).max()
    off_skin = [k for k, fdp in enumerate(ids) if labels[vertex[k]] != skin
                and fdp not in ("3.5", "3.6") and not fdp.startswith("6.")]
    if off_skin:
        point, face, bary = SurfaceCaster(scene.vertices, skin_faces).closest(surface[off_skin])
        near = np.linalg.norm(point - surface[off_skin], axis=1) < 0.1 * es0_guess
        for k, p, f, b in zip(np.asarray(off_skin)[near], point[near], face[near], bary[near],
                              strict=True):
            vertex[k] = skin_faces[f, np.argmax(b)]
            surface[k] = p
    # Two FDPs on one vertex would move it by both their FAPs (on a low-poly mask the inner
    # upper and lower lip points can snap to the same corner). The head pivot 7.1 is inside
    # the head; it owns nothing.
    vertex = own_vertices(vertex, surface, np.array([estimates[i].confidence for i in ids]),
                          np.array([bool(estimates[i].interior) for i in ids]),
                          scene.vertices, scene.used, labels)
    to_mesh = rotation.T
    fdp_out: dict[str, dict] = {}
    for k, fdp in enumerate(ids):
        e = estimates[fdp]
        position = e.point if e.interior else surface[k]
        entry = {
            "vertex": int(vertex[k]),
            "position": [round(float(c), 7) for c in position @ to_mesh.T],
            "confidence": round(float(e.confidence), 3),
            "source": "auto",
            "method": e.method,
        }
        if e.interior:
            entry["interior"] = True
        if e.note:
            entry["note"] = e.note
        fdp_out[fdp] = entry
    positions = {i: np.asarray(v["position"]) for i, v in fdp_out.items()}
    frame = FaceFrame(0.5 * (positions["3.5"] + positions["3.6"]), axes @ rotation)
    shut = any("shut" in fdp_out.get(p, {}).get("note", "") for p in ("3.5", "3.6"))
    fapu, fapu_notes = measure_fapu(positions, frame, lids_open=not shut)
    return {
        "format": "autofdp-rig",
        "version": 1,
        "generator": f"autofdp {__version__}",
        "mesh": {
            "path": str(mesh.path),
            "sha256": mesh.sha256,
            "vertices": int(len(mesh.vertices)),
            "faces": int(len(mesh.faces)),
            "topology": topology_sha256(mesh.faces),
        },
        "frame": frame.as_dict(),
        "fapu": fapu,
        "fdp": fdp_out,
        "missing": dict(sorted(missing.items(), key=lambda kv: fdp_sort_key(kv[0]))),
        "labelling": {
            "orientation": rotation.tolist(),
            "views": int(n_views),
            "notes": [*scene.notes, *fapu_notes],
            "seconds": {k: round(v, 3) for k, v in seconds.items()},
        },
    }


def own_vertices(vertex: np.ndarray, points: np.ndarray, confidence: np.ndarray,
                 interior: np.ndarray, vertices: np.ndarray, used: np.ndarray,
                 parts: np.ndarray) -> np.ndarray:
    """Each FDP's vertex, no two on one: the less confident takes the nearest free vertex.

    The free vertex is looked for on the FDP's own part first: the nearest of any part can be
    an eyelash strip hovering over the lid, which the lid's FAPs then drag instead of the lid.

    Parameters
    ----------
    vertex : (k,) int
        The vertex each FDP snapped to.
    points : (k, 3) float
        The FDPs' surface points, the frame of ``vertices``.
    confidence : (k,) float
        The more confident FDP keeps a shared vertex.
    interior : (k,) bool
        Points inside the head (the pivot 7.1): they own no vertex.
    vertices : (n, 3) float
    used : (u,) int
        The vertices a face uses (the candidates).
    parts : (n,) int
        Connected part of each vertex.

    Returns
    -------
    (k,) int64
    """
    vertex = np.asarray(vertex, np.int64).copy()
    used = np.asarray(used, np.int64)
    tree = cKDTree(np.asarray(vertices)[used])
    taken: set[int] = set()
    for k in np.argsort(-np.asarray(confidence, float), kind="stable"):
        if interior[k]:
            continue
        if int(vertex[k]) in taken:
            _, near = tree.query(points[k], k=min(FREE_VERTEX_CANDIDATES, len(used)))
            free = [int(used[j]) for j in np.atleast_1d(near) if used[j] not in taken]
            own_part = [v for v in free if parts[v] == parts[vertex[k]]]
            if own_part or free:
                vertex[k] = (own_part or free)[0]
        taken.add(int(vertex[k]))
    return vertex


def fdp_sort_key(fdp: str) -> tuple[int, int]:
    group, index = fdp.split(".")
    return int(group), int(index)
