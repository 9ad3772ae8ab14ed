"""Tests of autofdp.detect.landmarks on real renders and photos with a geometric ground truth.

Ground truths:
* the MediaPipe canonical mesh (``../shared``), whose vertex i IS landmark i, rendered with a
  known perspective camera: the detected landmarks are compared with the projected vertices;
* its iris variant's iris disks (vertices 468-477), drawn dark, for the pupils;
* the project's demo face ``autofdp/data/demo/astronaut_face.obj`` (vertex i < 468 is landmark i
  as detected on the photo it was built from), rendered frontally and turned;
* exact image transformations of the astronaut photo (rotation, scaling, padding), under which
  the landmarks must move with the image.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pyrender
import pytest
import skimage.data
import trimesh

from autofdp.detect.landmarks import (
    LANDMARK_COUNT,
    FaceLandmarks,
    LandmarkDetector,
    _ssd_anchors,
    landmark_confidence,
)

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
CANONICAL = SHARED / "corpus" / "meshes" / "mediapipe_canonical"
FIXTURE = ROOT / "autofdp" / "data" / "demo" / "astronaut_face.obj"

needs_shared = pytest.mark.skipif(not CANONICAL.is_dir(), reason="../shared corpus not present")

# Tolerances (pixels on 512 x 512 renders in which the face is ~330 px tall), measured once and
# given a margin. The canonical mask is untextured and has no eyes, so the landmark model places
# the eyes and brows ~10 px lower than the mesh has them: a median of 5-6.5 px over the views
# below is the model's own disagreement with the mask, not a pipeline error.
CANONICAL_MEDIAN_PX = 8.5  # measured 5.1 frontal, 5.4-6.5 at yaw +-30 / pitch +-20 deg
PUPIL_PX = 4.5  # measured 0.7 frontal, up to 3.1 at yaw 30 deg (the far eye)
FIXTURE_FRONT_MEDIAN_PX = 2.5  # measured 1.7
FIXTURE_TURNED_MEDIAN_PX = 6.0  # measured 2.4-4.0 at yaw +-30 or pitch +-20 deg
# Exact image transforms: the landmarks must follow the image.
TRANSFORM_MEDIAN_PX = 1.5  # measured 0.5-0.7 (rotations 25-60 deg), 0.1 (x2, x3 scaling)

VIEWS = [(0, 0), (30, 0), (-30, 0), (0, 20), (0, -20)]


@pytest.fixture(scope="module")
def detector() -> LandmarkDetector:
    return LandmarkDetector()


@pytest.fixture(scope="module")
def astronaut() -> np.ndarray:
    return skimage.data.astronaut()


@pytest.fixture(scope="module")
def astronaut_landmarks(detector, astronaut) -> FaceLandmarks:
    return detector.detect(astronaut)


def _rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    return rx @ ry


def _render(parts, *, yaw=0.0, pitch=0.0, size=512, yfov=0.5, centre=None, textured=False):
    """Render trimesh meshes turned by yaw/pitch (deg) with a perspective camera on +Z.

    parts: list of (trimesh.Trimesh, rgb or None). Returns the image (size, size, 3) uint8 and a
    function projecting (n, 3) mesh points to (n, 2) pixels (origin top-left).
    """

    rot = _rotation(yaw, pitch)
    allv = np.concatenate([np.asarray(m.vertices) for m, _ in parts])
    if centre is None:
        centre = (allv.max(0) + allv.min(0)) / 2
    vr = (allv - centre) @ rot.T
    extent = float((vr.max(0) - vr.min(0))[:2].max())
    dist = extent / 2 / np.tan(yfov / 2) / 0.8 + float(vr[:, 2].max())
    scene = pyrender.Scene(ambient_light=[0.2, 0.2, 0.2], bg_color=[0.3, 0.35, 0.4, 1.0])
    for mesh, rgb in parts:
        m = mesh.copy()
        m.vertices = (np.asarray(mesh.vertices) - centre) @ rot.T
        if rgb is None:
            scene.add(pyrender.Mesh.from_trimesh(m, smooth=True))
        else:
            m = trimesh.Trimesh(m.vertices, m.faces, process=False)
            mat = pyrender.MetallicRoughnessMaterial(
                baseColorFactor=[*rgb, 1.0], metallicFactor=0.0, roughnessFactor=0.8
            )
            scene.add(pyrender.Mesh.from_trimesh(m, material=mat, smooth=True))
    cam = np.eye(4)
    cam[2, 3] = dist
    scene.add(pyrender.PerspectiveCamera(yfov=yfov, aspectRatio=1.0), pose=cam)
    # a light from the camera's side, tilted 0.4 rad from above (untextured shapes need shading)
    light = np.eye(4)
    if not textured:
        t = 0.4
        light[1:3, 1:3] = [[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]]
    scene.add(pyrender.DirectionalLight(color=[1.0, 1.0, 1.0], intensity=2.5), pose=light)
    renderer = pyrender.OffscreenRenderer(size, size)
    try:
        color, _ = renderer.render(scene)
    finally:
        renderer.delete()
    focal = size / 2 / np.tan(yfov / 2)

    def project(points: np.ndarray) -> np.ndarray:
        p = (np.asarray(points, float) - centre) @ rot.T
        depth = dist - p[:, 2]
        return np.column_stack(
            [size / 2 + focal * p[:, 0] / depth, size / 2 - focal * p[:, 1] / depth]
        )

    return np.ascontiguousarray(color[:, :, :3]), project


@pytest.fixture(scope="module")
def canonical_with_iris():
    mesh = trimesh.load(CANONICAL / "face_model_with_iris.obj", process=False)
    v = np.asarray(mesh.vertices)
    face = trimesh.Trimesh(v, mesh.faces[:898], process=False)
    # the 8 iris triangles, lifted 0.05 (cm) off the eye so they do not z-fight with it
    iv = v.copy()
    iv[468:, 2] += 0.05
    iris = trimesh.Trimesh(iv, mesh.faces[898:], process=False)
    return face, iris, v


# ---------------------------------------------------------------------------- canonical mesh
@needs_shared
@pytest.mark.parametrize(("yaw", "pitch"), VIEWS)
def test_canonical_render_matches_projected_vertices(detector, canonical_with_iris, yaw, pitch):
    face, iris, v = canonical_with_iris
    centre = (v[:468].max(0) + v[:468].min(0)) / 2
    parts = [(face, (0.85, 0.65, 0.52)), (iris, (0.15, 0.1, 0.08))]
    image, project = _render(parts, yaw=yaw, pitch=pitch, centre=centre)
    lm = detector.detect(image)
    assert lm, lm.reason
    truth = project(v)
    err = np.linalg.norm(lm.xy - truth, axis=1)
    assert np.median(err[:468]) < CANONICAL_MEDIAN_PX
    # the pupils against the projected iris centres 468 (face's right) and 473 (face's left)
    assert err[468] < PUPIL_PX and err[473] < PUPIL_PX, err[[468, 473]]
    assert lm.iris_valid


@needs_shared
def test_canonical_iris_rim_order(detector, canonical_with_iris):
    """The 4 rim points follow face_model_with_iris.obj: image-right, top, image-left, bottom."""
    face, iris, v = canonical_with_iris
    centre = (v[:468].max(0) + v[:468].min(0)) / 2
    image, project = _render([(face, (0.85, 0.65, 0.52)), (iris, (0.15, 0.1, 0.08))], centre=centre)
    lm = detector.detect(image)
    truth = project(v)
    err = np.linalg.norm(lm.xy[468:] - truth[468:], axis=1)
    assert err.max() < 4.0, err  # measured max 2.4 px (the top point is under the lid)


# ---------------------------------------------------------------------------- fixture face
def test_fixture_front(detector):
    mesh = trimesh.load(FIXTURE, process=False, maintain_order=True)
    image, project = _render([(mesh, None)], textured=True)
    lm = detector.detect(image)
    assert lm, lm.reason
    err = np.linalg.norm(lm.xy[:468] - project(mesh.vertices[:468]), axis=1)
    assert np.median(err) < FIXTURE_FRONT_MEDIAN_PX
    assert lm.face_score > 0.8 and lm.presence > 0.9 and lm.iris_valid


@pytest.mark.parametrize(("yaw", "pitch"), VIEWS[1:])
def test_fixture_turned(detector, yaw, pitch):
    """The demo face must be found when turned by +-30 deg yaw or +-20 deg pitch."""
    mesh = trimesh.load(FIXTURE, process=False, maintain_order=True)
    image, project = _render([(mesh, None)], yaw=yaw, pitch=pitch, textured=True)
    lm = detector.detect(image)
    assert lm, lm.reason
    err = np.linalg.norm(lm.xy[:468] - project(mesh.vertices[:468]), axis=1)
    assert np.median(err) < FIXTURE_TURNED_MEDIAN_PX


@pytest.mark.parametrize("yaw", [30, -30])
def test_confidence_drops_on_the_far_cheek(detector, yaw):
    """Turned by +yaw the face's left cheek (454, 323...) turns away from the camera."""
    mesh = trimesh.load(FIXTURE, process=False, maintain_order=True)
    image, _ = _render([(mesh, None)], yaw=yaw, textured=True)
    conf = landmark_confidence(detector.detect(image), image.shape)
    right = conf[[234, 93, 132, 58, 127, 205]].mean()  # the face's right cheek and outline
    left = conf[[454, 323, 361, 288, 356, 425]].mean()  # its mirror images
    near, far = (right, left) if yaw > 0 else (left, right)
    assert far < 0.3 < 0.6 < near, (near, far)  # measured near 0.74-0.78, far 0.11-0.12
    assert conf[4] > 0.9  # the nose tip faces the camera


# ---------------------------------------------------------------------------- the photo
def test_astronaut_layout(astronaut_landmarks):
    lm = astronaut_landmarks
    assert lm and lm.reason == ""
    assert lm.xy.shape == (LANDMARK_COUNT, 2) and lm.z.shape == (LANDMARK_COUNT,)
    assert lm.xy.dtype == np.float64
    assert lm.face_score > 0.8 and lm.presence > 0.9 and lm.iris_valid
    xy = lm.xy
    # left to right in the image: face's right eye outer 33, inner 133, left eye inner 362, 263
    assert xy[33, 0] < xy[133, 0] < xy[362, 0] < xy[263, 0]
    assert xy[468, 0] < xy[473, 0]  # 468 = the face's right pupil, on the image's left
    # each pupil inside its eye's corners, and the nose tip (4) below the eyes, above the lips (0)
    assert xy[33, 0] < xy[468, 0] < xy[133, 0] and xy[362, 0] < xy[473, 0] < xy[263, 0]
    assert xy[[33, 263], 1].max() < xy[4, 1] < xy[0, 1] < xy[152, 1]
    # interpupillary / outer-canthal distance: 0.684 measured; adult faces 0.6-0.75
    ipd = np.linalg.norm(xy[468] - xy[473])
    assert 0.6 < ipd / np.linalg.norm(xy[33] - xy[263]) < 0.75
    # the nose tip is the closest point to the camera among the mesh centre line's
    assert lm.z[4] < lm.z[[10, 152, 168, 0, 17]].min()
    # the detection box holds the eyes, nose and mouth
    x0, y0, x1, y1 = lm.box
    inner = xy[[33, 263, 4, 61, 291]]
    assert ((inner[:, 0] > x0) & (inner[:, 0] < x1) & (inner[:, 1] > y0) & (inner[:, 1] < y1)).all()


def test_astronaut_deterministic(detector, astronaut, astronaut_landmarks):
    again = detector.detect(astronaut)
    np.testing.assert_array_equal(again.xy, astronaut_landmarks.xy)


@pytest.mark.parametrize("angle", [25.0, -40.0])
def test_in_plane_rotation_follows_image(detector, astronaut, astronaut_landmarks, angle):
    """The ROIs are rotated by the eye line: a rolled photo gives the rolled landmarks."""
    m = cv2.getRotationMatrix2D((256.0, 256.0), angle, 1.0)  # pixel-index coordinates
    rolled = cv2.warpAffine(astronaut, m, (512, 512), borderMode=cv2.BORDER_REPLICATE)
    lm = detector.detect(rolled)
    assert lm, lm.reason
    expected = (astronaut_landmarks.xy - 0.5) @ m[:, :2].T + m[:, 2] + 0.5
    err = np.linalg.norm(lm.xy - expected, axis=1)
    assert np.median(err) < TRANSFORM_MEDIAN_PX
    assert err[[468, 473]].max() < 2.0  # measured 0.35 / 0.73 px


def test_scaling_follows_image(detector, astronaut, astronaut_landmarks):
    """x3 upscaled photo: the 192-px crop shrinks the face > 2x (the area-averaged path)."""
    big = cv2.resize(astronaut, None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC)
    lm = detector.detect(big)
    assert lm, lm.reason
    err = np.linalg.norm(lm.xy / 3 - astronaut_landmarks.xy, axis=1)
    assert np.median(err) < TRANSFORM_MEDIAN_PX  # in original pixels; measured 0.07


def test_non_square_image(detector, astronaut, astronaut_landmarks):
    """Letterboxing: grey padded on top, the landmarks shift by the padding."""
    padded = cv2.copyMakeBorder(astronaut, 150, 0, 0, 0, cv2.BORDER_CONSTANT, value=(128, 128, 128))
    lm = detector.detect(padded)
    assert lm, lm.reason
    err = np.linalg.norm(lm.xy - [0, 150] - astronaut_landmarks.xy, axis=1)
    assert np.median(err) < TRANSFORM_MEDIAN_PX  # measured 0.46


def test_detect_face_box(detector, astronaut, astronaut_landmarks):
    box, score = detector.detect_face_box(astronaut)
    assert box.shape == (4,) and score == pytest.approx(astronaut_landmarks.face_score)
    np.testing.assert_allclose(box, astronaut_landmarks.box)
    assert 60 < box[2] - box[0] < 140  # the face is ~95 px wide in the 512 px photo


def test_landmark_confidence(astronaut, astronaut_landmarks):
    conf = landmark_confidence(astronaut_landmarks, astronaut.shape)
    assert conf.shape == (LANDMARK_COUNT,)
    assert ((conf >= 0) & (conf <= 1)).all()
    assert np.median(conf) > 0.9  # a frontal face: nearly all points face the camera
    assert landmark_confidence(FaceLandmarks.none("x")).shape == (0,)


# ---------------------------------------------------------------------------- failures
@pytest.mark.parametrize("kind", ["grey", "coffee"])
def test_no_face_is_falsy_with_reason(detector, kind):
    if kind == "grey":
        image = np.full((480, 640, 3), 128, np.uint8)
    else:
        image = skimage.data.coffee()
    lm = detector.detect(image)
    assert not lm
    assert "no face" in lm.reason and lm.xy.shape == (0, 2)
    box, score = detector.detect_face_box(image)
    assert (box == 0).all() and score < 0.5


@pytest.mark.parametrize(
    ("image", "expected"),
    [
        (np.zeros((64, 64), np.uint8), r"\(64, 64\)"),
        (np.zeros((64, 64, 4), np.uint8), r"\(64, 64, 4\)"),
        (np.zeros((64, 64, 3), np.float32), "float32"),
        (np.zeros((8, 8, 3), np.uint8), r"\(8, 8, 3\)"),
    ],
)
def test_bad_input_raises(detector, image, expected):
    with pytest.raises(ValueError, match=expected):
        detector.detect(image)
    with pytest.raises(ValueError, match=expected):
        detector.detect_face_box(image)


def test_ssd_anchors_layout():
    anchors = _ssd_anchors()
    assert anchors.shape == (896, 2)
    # 16 x 16 grid, 2 anchors a cell, then 8 x 8 grid, 6 a cell; centres at (i + 0.5) / grid
    np.testing.assert_allclose(anchors[0], anchors[1])
    np.testing.assert_allclose(anchors[0], [0.5 / 16, 0.5 / 16])
    np.testing.assert_allclose(anchors[2], [1.5 / 16, 0.5 / 16])
    np.testing.assert_allclose(anchors[512:518], np.tile([0.5 / 8, 0.5 / 8], (6, 1)))
    np.testing.assert_allclose(anchors[-1], [7.5 / 8, 7.5 / 8])
