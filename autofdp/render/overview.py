"""The overview picture of a labelled mesh: every FDP marked and numbered.

Three panels: the face's right profile, the front, the left profile. A point is drawn filled
where it is visible in that panel and as a ring where the surface hides it (ears from the front,
the head pivot 7.1 everywhere). Colour tells confidence: green >= 0.7, amber >= 0.4, red below.
The self-check's doubts (``labelling.doubts``) are listed in red under the title, and the points
they concern get a red ring around their marker.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from autofdp.fapu import FaceFrame, head_mask
from autofdp.io.mesh import FaceMesh
from autofdp.io.output import write_atomic
from autofdp.render.camera import Camera, framing_camera
from autofdp.render.raycast import SurfaceCaster
from autofdp.render.renderer import Renderer

GREEN, AMBER, RED = (40, 170, 60), (235, 150, 20), (220, 40, 40)


def confidence_colour(confidence: float) -> tuple[int, int, int]:
    """RGB marker colour for a confidence in [0, 1]."""
    return GREEN if confidence >= 0.7 else AMBER if confidence >= 0.4 else RED


def panel_cameras(
    vertices: np.ndarray, frame: FaceFrame, es0: float, size: int,
    points: np.ndarray | None = None,
) -> list[Camera]:
    """Right profile, front and left profile cameras around the face.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertices, mesh coordinates.
    frame : FaceFrame
    es0 : float
        Eye separation, mesh units (frames the head: about 4 ES0 wide).
    size : int
        Square panel size, pixels.
    points : (k, 3) float, optional
        Feature points the panels must hold too, mesh coordinates (an animal's ear tips stand
        above the head's box).
    """
    x, y, z = frame.axes
    pts = vertices[head_mask(vertices, frame, es0)]
    if points is not None and len(points):
        pts = np.vstack([pts, np.asarray(points, float)])
    return [framing_camera(pts, direction, y, size, size, margin=1.08)
            for direction in (x, -z, -x)]


def draw_overview(
    mesh: FaceMesh, rig: dict, path: str | Path, *, size: int = 720, title: str | None = None
) -> Path:
    """Render the overview PNG of ``rig`` on ``mesh`` and write it atomically to ``path``."""
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = float(rig["fapu"]["ES0"])
    ids = list(rig["fdp"])
    positions = np.array([rig["fdp"][i]["position"] for i in ids], float)
    caster = SurfaceCaster(mesh.vertices, mesh.faces)
    doubts = rig.get("labelling", {}).get("doubts", [])
    doubted = {fdp for doubt in doubts for fdp in doubt["fdps"]}
    panels = []
    with Renderer(mesh, size, size) as renderer:
        for camera in panel_cameras(mesh.vertices[np.unique(mesh.faces)], frame, es0, size,
                                    positions):
            image = np.ascontiguousarray(renderer.draw(None, camera))
            xy, _ = camera.project(positions)
            seen = caster.visible(camera, positions, tolerance=0.03 * es0)
            _draw_points(image, ids, xy, seen, [rig["fdp"][i]["confidence"] for i in ids],
                         doubted)
            panels.append(image)
    sheet = np.concatenate(panels, axis=1)
    header = np.full((44 + 22 * len(doubts), sheet.shape[1], 3), 255, np.uint8)
    for k, doubt in enumerate(doubts):
        line = f"DOUBT {doubt['code']}: {doubt['message']}"
        cv2.putText(header, line[:int(sheet.shape[1] / 7.5)], (10, 58 + 22 * k),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, RED, 1, cv2.LINE_AA)
    fapu = rig["fapu"]
    text = title or Path(rig["mesh"]["path"]).name
    text += (f"   {len(ids)} FDPs, {len(rig['missing'])} missing   ES0={fapu['ES0']:.4g} "
             f"MNS0={fapu['MNS0']:.4g} MW0={fapu['MW0']:.4g}   green>=0.7 amber>=0.4 red<0.4 "
             "confidence; ring = hidden in this view")
    cv2.putText(header, text, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    picture = np.concatenate([header, sheet], axis=0)
    ok, png = cv2.imencode(".png", cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return write_atomic(path, png.tobytes())


def _draw_points(
    image: np.ndarray, ids: list[str], xy: np.ndarray, seen: np.ndarray, confidence: list[float],
    doubted: set[str] = frozenset(),
) -> None:
    """Markers and numbers on one panel (in place), visible points on top; a red ring around
    the points in ``doubted``."""
    order = np.argsort(seen)  # hidden first, so visible markers are drawn over them
    for k in order:
        if not np.isfinite(xy[k]).all():
            continue
        centre = (int(round(xy[k, 0])), int(round(xy[k, 1])))
        colour = confidence_colour(confidence[k])
        if seen[k]:
            cv2.circle(image, centre, 4, colour, -1, cv2.LINE_AA)
            cv2.circle(image, centre, 4, (0, 0, 0), 1, cv2.LINE_AA)
        else:
            cv2.circle(image, centre, 4, colour, 1, cv2.LINE_AA)
        if ids[k] in doubted:
            cv2.circle(image, centre, 8, RED, 2, cv2.LINE_AA)
        if seen[k]:
            label_at = (centre[0] + 5, centre[1] - 4)
            cv2.putText(image, ids[k], label_at, cv2.FONT_HERSHEY_SIMPLEX, 0.33, (255, 255, 255),
                        2, cv2.LINE_AA)
            cv2.putText(image, ids[k], label_at, cv2.FONT_HERSHEY_SIMPLEX, 0.33, (0, 0, 0), 1,
                        cv2.LINE_AA)
