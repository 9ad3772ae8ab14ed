"""Face landmarks with OpenCV DNN: MediaPipe's BlazeFace, face mesh and iris models.

The three TensorFlow Lite models of MediaPipe 0.10.14 (bundled in ``autofdp/models``, Apache-2.0)
run through ``cv2.dnn`` with the same pre- and post-processing as MediaPipe's graphs, so
MediaPipe itself is not a dependency:

1. BlazeFace short range finds the face box and six keypoints in a 128 x 128 letterboxed view.
2. The face-landmark model (192 x 192) runs on a square crop around the box, enlarged 1.5x and
   rotated so the eyes are horizontal; it gives 468 points with a relative depth.
3. It runs a second time on the crop MediaPipe's tracker would use: the landmarks' bounding box,
   enlarged 1.5x, rotated by the line from landmark 33 to 263. This pass is the one returned.
4. The iris model (64 x 64) runs on a crop 2.3x the eye width around each eye; the eye on the
   image's right (the face's left) is mirrored, since the model only knows the other eye.

Conventions
-----------
Image coordinates are pixels with the origin at the top-left corner, x to the right, y down; a
pixel centre is at integer + 0.5 (``docs/design.md``). Landmark ids follow MediaPipe: 0-467 the
face mesh, 468-472 the iris of the face's right eye (the viewer's left in a frontal view; 468 is
its centre), 473-477 the iris of the face's left eye (473 its centre). ``z`` is MediaPipe's
relative depth in the same pixel units as ``xy``, negative toward the camera, roughly zero at the
face's centre of mass.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from autofdp.detect.tflite import load_tflite
from autofdp.resources import model_path

logger = logging.getLogger(__name__)

__all__ = [
    "FaceLandmarks",
    "LandmarkDetector",
    "LANDMARK_COUNT",
    "MESH_COUNT",
    "RIGHT_IRIS",
    "LEFT_IRIS",
    "EYE_MODEL_LANDMARKS",
    "EYE_MODEL_POINTS",
    "landmark_confidence",
]

#: Number of landmarks returned: the 468-point mesh and 2 x 5 iris points.
LANDMARK_COUNT = 478
#: Number of face-mesh landmarks (ids 0-467).
MESH_COUNT = 468
#: Ids of the face's right iris (centre first), then its left iris.
RIGHT_IRIS = np.arange(468, 473)
LEFT_IRIS = np.arange(473, 478)

# name -> sha256 of the bundled models (autofdp/models/README.md says where they come from).
_MODELS = {
    "detector": (
        "face_detection_short_range.tflite",
        "bbff11cebd1eb27a1e004cae0b0e63ec8c551cbf34a4451148b4908b8db3eca8",
    ),
    "mesh": (
        "face_landmark.tflite",
        "1055cb9d4a9ca8b8c688902a3a5194311138ba256bcc94e336d8373a5f30c814",
    ),
    "iris": (
        "iris_landmark.tflite",
        "d1744d2a09c25f501d39eba4faff47e53ecca8852c5ce19bce8eeac39357521f",
    ),
}

#: Per model: the NCHW input shape and each output read below with its number of values.
_MODEL_IO = {
    "detector": ((1, 3, 128, 128), {"classificators": 896, "regressors": 896 * 16}),
    "mesh": ((1, 3, 192, 192), {"conv2d_21": 468 * 3, "conv2d_31": 1}),
    "iris": ((1, 3, 64, 64), {"output_eyes_contours_and_brows": 71 * 3, "output_iris": 5 * 3}),
}

#: Shifted and scaled copies of the landmark crop averaged by ``detect(augment=True)``:
#: (dx, dy) in crop sides, scale.
AUGMENT_CROPS = ((0.02, 0, 1), (-0.02, 0, 1), (0, 0.02, 1), (0, -0.02, 1), (0.014, 0.014, 1.04),
                 (-0.014, -0.014, 1.04), (0.014, -0.014, 0.96), (-0.014, 0.014, 0.96))

# BlazeFace short range (mediapipe/modules/face_detection/face_detection_short_range.pbtxt).
_DET_SIZE = 128
_DET_STRIDES = (8, 16, 16, 16)
_DET_SCORE_CLIP = 100.0
_DET_NMS_IOU = 0.3
#: Minimum detection score (sigmoid) for a face; MediaPipe's default is 0.5.
DETECTION_THRESHOLD = 0.5
# Face mesh (face_landmark_front_cpu.pbtxt, face_detection_front_detection_to_roi.pbtxt and
# face_landmark_landmarks_to_roi.pbtxt).
_MESH_SIZE = 192
_MESH_ROI_SCALE = 1.5
#: Minimum face-presence probability of the landmark model; MediaPipe's default is 0.5.
PRESENCE_THRESHOLD = 0.5
# Iris (iris_landmark_landmarks_to_roi.pbtxt, iris_landmark_left_and_right_*.pbtxt).
_IRIS_SIZE = 64
_IRIS_ROI_SCALE = 2.3
_EYE_CORNERS = ((33, 133), (362, 263))  # (image-left corner, image-right corner) per eye
#: Points of the iris model's eye contour output per eye.
EYE_MODEL_POINTS = 71
#: The face-mesh landmark each of the iris model's 71 eye points stands for, ``(2, 71)``: the
#: face's right eye (the model's own), then its left (the mirrored crop, mirrored back). Per eye:
#: the lid contour (9 lower from corner to corner, 7 upper), three halos around it, the brow.
#: MediaPipe's ``UpdateFaceLandmarksCalculator`` (iris_tracking) writes them over the mesh's.
EYE_MODEL_LANDMARKS = np.array([
    [33, 7, 163, 144, 145, 153, 154, 155, 133, 246, 161, 160, 159, 158, 157, 173,
     130, 25, 110, 24, 23, 22, 26, 112, 243, 247, 30, 29, 27, 28, 56, 190,
     226, 31, 228, 229, 230, 231, 232, 233, 244, 113, 225, 224, 223, 222, 221, 189,
     35, 124, 46, 53, 52, 65, 143, 111, 117, 118, 119, 120, 121, 128, 245, 156,
     70, 63, 105, 66, 107, 55, 193],
    [263, 249, 390, 373, 374, 380, 381, 382, 362, 466, 388, 387, 386, 385, 384, 398,
     359, 255, 339, 254, 253, 252, 256, 341, 463, 467, 260, 259, 257, 258, 286, 414,
     446, 261, 448, 449, 450, 451, 452, 453, 464, 342, 445, 444, 443, 442, 441, 413,
     265, 353, 276, 283, 282, 295, 372, 340, 346, 347, 348, 349, 350, 357, 465, 383,
     300, 293, 334, 296, 336, 285, 417],
])


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _ssd_anchors() -> np.ndarray:
    """Anchor centres of BlazeFace short range, ``(896, 2)`` float, normalised to [0, 1].

    MediaPipe's ``SsdAnchorsCalculator`` with 4 layers of strides 8, 16, 16, 16, aspect ratio 1,
    an interpolated scale (two anchors per layer and cell) and ``fixed_anchor_size``: layers with
    the same stride share a grid, so the 16 x 16 grid has 2 anchors per cell and the 8 x 8 grid 6.
    The anchor sizes are all 1 (the box regressors are in units of the input size).
    """
    centres = []
    layer = 0
    while layer < len(_DET_STRIDES):
        stride = _DET_STRIDES[layer]
        same = 0
        while layer < len(_DET_STRIDES) and _DET_STRIDES[layer] == stride:
            same += 2
            layer += 1
        grid = math.ceil(_DET_SIZE / stride)
        yy, xx = np.meshgrid(np.arange(grid), np.arange(grid), indexing="ij")
        cell = np.stack([(xx.ravel() + 0.5) / grid, (yy.ravel() + 0.5) / grid], axis=1)
        centres.append(np.repeat(cell, same, axis=0))
    return np.concatenate(centres)


def _check_image(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise ValueError(
            f"image must be a numpy array (h, w, 3) uint8 RGB, got {type(image).__name__}"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image must be (h, w, 3) uint8 RGB, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be (h, w, 3) uint8 RGB, got dtype {image.dtype}")
    if image.shape[0] < 16 or image.shape[1] < 16:
        raise ValueError(f"image must be at least 16 x 16 pixels, got shape {image.shape}")
    return np.ascontiguousarray(image)


@dataclass
class _Roi:
    """A rotated square crop of the image: centre (px), side (px), angle (rad, y down)."""

    centre: np.ndarray
    side: float
    angle: float

    def crop_to_image(self, size: int, flip: bool = False) -> np.ndarray:
        """Affine ``(2, 3)`` taking continuous crop coordinates (0..size) to image pixels."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        ex = np.array([c, s]) * (self.side / size)
        ey = np.array([-s, c]) * (self.side / size)
        if flip:
            ex = -ex
        origin = self.centre - (ex + ey) * (size / 2)
        return np.column_stack([ex, ey, origin])


def _roi_from_points(points: np.ndarray, left: np.ndarray, right: np.ndarray, scale: float) -> _Roi:
    """MediaPipe's ``DetectionsToRects`` + ``RectTransformation(square_long)`` on a point set.

    The centre is the centre of the points' axis-aligned box, the side its longer edge times
    ``scale``, the angle that of the line from ``left`` to ``right`` (image-left to image-right).
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    d = right - left
    return _Roi((lo + hi) / 2, float((hi - lo).max() * scale), math.atan2(d[1], d[0]))


def _warp(
    image: np.ndarray, roi: _Roi, size: int, flip: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Crop ``roi`` to ``(size, size, 3)`` uint8 (edge pixels replicated); return it and the affine.

    When the crop shrinks the image by more than 2x, the covered region is first reduced with
    area averaging so the bilinear warp does not alias.
    """
    affine = roi.crop_to_image(size, flip)
    shrink = roi.side / size
    src = image
    offset = np.zeros(2)
    factor = 1.0
    if shrink > 2.0:
        half = roi.side * 0.75  # covers the rotated square (half diagonal = 0.707 side)
        x0 = int(max(0, math.floor(roi.centre[0] - half)))
        y0 = int(max(0, math.floor(roi.centre[1] - half)))
        x1 = int(min(image.shape[1], math.ceil(roi.centre[0] + half)))
        y1 = int(min(image.shape[0], math.ceil(roi.centre[1] + half)))
        if x1 - x0 >= 2 and y1 - y0 >= 2:
            factor = shrink / 1.5
            w = max(1, round((x1 - x0) / factor))
            h = max(1, round((y1 - y0) / factor))
            src = cv2.resize(image[y0:y1, x0:x1], (w, h), interpolation=cv2.INTER_AREA)
            offset = np.array([x0, y0], float)
            factor_xy = np.array([(x1 - x0) / w, (y1 - y0) / h])
    # continuous crop -> continuous source, then to pixel indices (centres at integer + 0.5)
    m = affine.copy()
    if factor != 1.0:
        m[:, 2] -= offset
        m = m / factor_xy[:, None]
    # dst index j has continuous coordinate j + 0.5; src continuous p has index p - 0.5
    m_idx = m.copy()
    m_idx[:, 2] = m[:, 2] + 0.5 * (m[:, 0] + m[:, 1]) - 0.5
    crop = cv2.warpAffine(
        src,
        m_idx,
        (size, size),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return crop, affine


def _apply(affine: np.ndarray, xy: np.ndarray) -> np.ndarray:
    return xy @ affine[:, :2].T + affine[:, 2]


@dataclass
class FaceLandmarks:
    """The 478 landmarks of one face in one image, or a failed detection (falsy, with a reason).

    Attributes
    ----------
    xy : (478, 2) float64
        Image pixels, origin top-left (a pixel centre at integer + 0.5). Rows 0-467 are the face
        mesh, 468-472 the iris of the face's right eye (468 its centre, then the iris rim's
        image-right, top, image-left and bottom points), 473-477 the face's left eye (473 its
        centre, rim in the same order). Empty ``(0, 2)`` when detection failed.
    z : (478,) float64
        MediaPipe's relative depth, pixels (same scale as ``xy``), negative toward the camera.
    face_score : float
        BlazeFace detection score, 0-1.
    presence : float
        Face-presence probability of the landmark model on the final crop, 0-1.
    iris_valid : bool
        Whether both iris results passed the sanity checks (centre inside the eye opening,
        plausible iris size). When False, rows 468-477 hold a fallback estimate from the eyelid
        landmarks.
    box : (4,) float64
        Detection box ``x0, y0, x1, y1`` in image pixels.
    reason : str
        Why the detection failed; empty when it succeeded.
    eye_contours : (2, 71, 2) float64
        The iris model's 71 eye-contour and brow points per eye (face's right eye first), image
        pixels; not merged into the mesh (capture reads the lids from them).
    """

    xy: np.ndarray
    z: np.ndarray
    face_score: float
    presence: float
    iris_valid: bool
    box: np.ndarray
    reason: str = ""
    eye_contours: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)

    def __bool__(self) -> bool:
        return not self.reason

    @classmethod
    def none(
        cls, reason: str, *, face_score: float = 0.0, presence: float = 0.0, box=None
    ) -> FaceLandmarks:
        """A failed detection: falsy, empty arrays, carrying ``reason``."""
        return cls(
            xy=np.zeros((0, 2)),
            z=np.zeros(0),
            face_score=float(face_score),
            presence=float(presence),
            iris_valid=False,
            box=np.zeros(4) if box is None else np.asarray(box, float),
            reason=reason,
        )

    @property
    def pupils(self) -> np.ndarray:
        """``(2, 2)`` float: the face's right pupil (468) then its left pupil (473), pixels."""
        return self.xy[[468, 473]]


def _nms_weighted(boxes: np.ndarray, scores: np.ndarray, kps: np.ndarray, iou: float):
    """MediaPipe's weighted non-maximum suppression; returns the clusters best first.

    boxes (n, 4) x0 y0 x1 y1, scores (n,), kps (n, 6, 2). Each output is (box, score, kps),
    the box and keypoints averaged over the cluster weighted by score, the score the best one's.
    """
    order = np.argsort(-scores)
    boxes, scores, kps = boxes[order], scores[order], kps[order]
    out = []
    remaining = np.arange(len(scores))
    while remaining.size:
        b = boxes[remaining[0]]
        rest = boxes[remaining]
        ix0 = np.maximum(b[0], rest[:, 0])
        iy0 = np.maximum(b[1], rest[:, 1])
        ix1 = np.minimum(b[2], rest[:, 2])
        iy1 = np.minimum(b[3], rest[:, 3])
        inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
        area = (rest[:, 2] - rest[:, 0]) * (rest[:, 3] - rest[:, 1])
        union = (b[2] - b[0]) * (b[3] - b[1]) + area - inter
        overlap = inter / np.maximum(union, 1e-12)
        cluster = remaining[overlap > iou]
        if cluster.size == 0:
            cluster = remaining[:1]
        w = scores[cluster][:, None]
        box = (boxes[cluster] * w).sum(0) / w.sum()
        kp = (kps[cluster] * w[:, :, None]).sum(0) / w.sum()
        out.append((box, float(scores[remaining[0]]), kp))
        remaining = remaining[overlap <= iou]
        remaining = remaining[~np.isin(remaining, cluster)]
    return out


class LandmarkDetector:
    """MediaPipe's face detector, face mesh and iris models, loaded once.

    Parameters
    ----------
    detection_threshold : float
        Minimum BlazeFace score (0-1) for a face.
    presence_threshold : float
        Minimum face-presence probability (0-1) of the landmark model.

    Examples
    --------
    >>> detector = LandmarkDetector()
    >>> result = detector.detect(image)          # image: (h, w, 3) uint8 RGB
    >>> if result:
    ...     pupils = result.xy[[468, 473]]
    ... else:
    ...     print(result.reason)
    """

    def __init__(
        self,
        *,
        detection_threshold: float = DETECTION_THRESHOLD,
        presence_threshold: float = PRESENCE_THRESHOLD,
    ) -> None:
        self.detection_threshold = float(detection_threshold)
        self.presence_threshold = float(presence_threshold)
        self._det, self.engine = load_tflite(model_path(*_MODELS["detector"]),
                                             *_MODEL_IO["detector"])
        self._mesh, _ = load_tflite(model_path(*_MODELS["mesh"]), *_MODEL_IO["mesh"])
        self._iris, _ = load_tflite(model_path(*_MODELS["iris"]), *_MODEL_IO["iris"])
        self._anchors = _ssd_anchors()

    # ---------------------------------------------------------------- detection
    def _detections(self, image: np.ndarray):
        """All faces after NMS, best first: list of (box (4,), score, keypoints (6, 2)), pixels."""
        h, w = image.shape[:2]
        side = max(h, w)
        # letterbox: pad to a centred square (zeros), then shrink to 128 x 128
        ox, oy = (side - w) / 2, (side - h) / 2
        padded = cv2.copyMakeBorder(
            image,
            int(oy),
            side - h - int(oy),
            int(ox),
            side - w - int(ox),
            cv2.BORDER_CONSTANT,
            value=(0, 0, 0),
        )
        ox, oy = int(ox), int(oy)
        small = cv2.resize(padded, (_DET_SIZE, _DET_SIZE), interpolation=cv2.INTER_AREA)
        blob = (small.astype(np.float32) / 127.5 - 1.0).transpose(2, 0, 1)[None]
        self._det.setInput(blob)
        scores_raw, regs = self._det.forward(["classificators", "regressors"])
        scores = _sigmoid(np.clip(scores_raw.reshape(-1).astype(np.float64), -100, 100))
        best = float(scores.max())
        keep = np.flatnonzero(scores >= self.detection_threshold)
        if keep.size == 0:
            return [], best
        r = regs.reshape(-1, 16)[keep].astype(np.float64) / _DET_SIZE
        a = self._anchors[keep]
        cx = r[:, 0] + a[:, 0]
        cy = r[:, 1] + a[:, 1]
        bw, bh = r[:, 2], r[:, 3]
        boxes = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=1)
        kps = r[:, 4:16].reshape(-1, 6, 2) + a[:, None, :]
        found = _nms_weighted(boxes, scores[keep], kps, _DET_NMS_IOU)
        shift = np.array([ox, oy], float)
        out = []
        for box, score, kp in found:
            box_px = box * side - np.tile(shift, 2)
            out.append((box_px, score, kp * side - shift))
        return out, best

    def detect_face_box(self, image: np.ndarray) -> tuple[np.ndarray, float]:
        """The best face box alone (BlazeFace short range).

        Parameters
        ----------
        image : (h, w, 3) uint8
            RGB image.

        Returns
        -------
        box : (4,) float64
            ``x0, y0, x1, y1`` in image pixels; all zeros when no face scores above the threshold.
        score : float
            Its detection score (0-1); when no face is found, the best score seen (below the
            threshold).

        Raises
        ------
        ValueError
            If ``image`` is not ``(h, w, 3) uint8``.
        """
        image = _check_image(image)
        found, best = self._detections(image)
        if not found:
            return np.zeros(4), best
        return found[0][0], found[0][1]

    def detect_face_boxes(self, image: np.ndarray) -> tuple[list[tuple[np.ndarray, float]], float]:
        """Every face box BlazeFace finds (after non-maximum suppression), best score first.

        Parameters
        ----------
        image : (h, w, 3) uint8
            RGB image.

        Returns
        -------
        boxes : list of (box (4,) float64, score float)
            ``x0, y0, x1, y1`` in image pixels; empty when no face scores above the threshold.
        best : float
            The best detection score seen (also below the threshold).
        """
        image = _check_image(image)
        found, best = self._detections(image)
        return [(box, float(score)) for box, score, _ in found], best

    # ---------------------------------------------------------------- mesh
    def _run_mesh(self, image: np.ndarray, roi: _Roi) -> tuple[np.ndarray, np.ndarray, float]:
        crop, affine = _warp(image, roi, _MESH_SIZE)
        blob = (crop.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
        self._mesh.setInput(blob)
        raw, flag = self._mesh.forward(["conv2d_21", "conv2d_31"])
        pts = raw.reshape(MESH_COUNT, 3).astype(np.float64)
        xy = _apply(affine, pts[:, :2])
        z = pts[:, 2] * (roi.side / _MESH_SIZE)
        presence = float(_sigmoid(float(flag.reshape(-1)[0])))
        return xy, z, presence

    # ---------------------------------------------------------------- iris
    def _run_iris(self, image: np.ndarray, mesh_xy: np.ndarray, eye: int):
        """Iris of one eye: (5, 2) xy px, (5,) z px, (71, 2) contour xy px, ok flag."""
        a, b = _EYE_CORNERS[eye]
        p, q = mesh_xy[a], mesh_xy[b]
        roi = _roi_from_points(np.stack([p, q]), p, q, _IRIS_ROI_SCALE)
        flip = eye == 1  # the model knows the image-left eye (the face's right) only
        crop, affine = _warp(image, roi, _IRIS_SIZE, flip=flip)
        blob = (crop.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
        self._iris.setInput(blob)
        contour, iris = self._iris.forward(["output_eyes_contours_and_brows", "output_iris"])
        iris = iris.reshape(5, 3).astype(np.float64)
        if flip:
            # mirrored back, the rim points run the other way round; reorder them so both eyes
            # list centre, image-right, up, image-left, down (face_model_with_iris.obj's order)
            iris = iris[[0, 3, 2, 1, 4]]
        contour = contour.reshape(71, 3).astype(np.float64)
        xy = _apply(affine, iris[:, :2])
        z = iris[:, 2] * (roi.side / _IRIS_SIZE)
        return xy, z, _apply(affine, contour[:, :2]), roi.side

    # ---------------------------------------------------------------- public
    def detect(self, image: np.ndarray, augment: bool = False) -> FaceLandmarks:
        """Detect the most confident face and its 478 landmarks.

        Parameters
        ----------
        image : (h, w, 3) uint8
            RGB image (not BGR).
        augment : bool
            Average the face-mesh model over the crop and eight shifted or scaled copies of
            it (:data:`AUGMENT_CROPS`): points the face does not pin down (the outline of a
            bald head) then move less with small changes of the picture; 9 times the cost of
            the landmark pass.

        Returns
        -------
        FaceLandmarks
            Truthy with ``xy (478, 2)`` pixels and ``z (478,)`` on success; falsy with a
            ``reason`` when no face was found or the landmark model rejected the crop.

        Raises
        ------
        ValueError
            If ``image`` is not ``(h, w, 3) uint8``.
        """
        image = _check_image(image)
        found, best = self._detections(image)
        if not found:
            return FaceLandmarks.none(
                f"no face found (best detection score {best:.2f} < {self.detection_threshold})",
                face_score=best,
            )
        box, score, kp = found[0]
        # keypoint 0 is the face's right eye (image left), 1 its left eye
        roi = _roi_from_points(box.reshape(2, 2), kp[0], kp[1], _MESH_ROI_SCALE)
        xy, z, presence = self._run_mesh(image, roi)
        if presence < self.presence_threshold:
            return FaceLandmarks.none(
                f"the landmark model sees no face in the detected box (presence {presence:.2f})",
                face_score=score,
                presence=presence,
                box=box,
            )
        # second pass on the tracking ROI: landmarks' box x 1.5, rotated by the 33 -> 263 line
        roi2 = _roi_from_points(xy, xy[33], xy[263], _MESH_ROI_SCALE)
        xy2, z2, presence2 = self._run_mesh(image, roi2)
        if augment and presence2 >= self.presence_threshold:
            runs = [(xy2, z2, presence2)]
            for dx, dy, scale in AUGMENT_CROPS:
                shifted = _Roi(roi2.centre + np.array([dx, dy]) * roi2.side, roi2.side * scale,
                               roi2.angle)
                runs.append(self._run_mesh(image, shifted))
            runs = [r for r in runs if r[2] >= self.presence_threshold]
            xy2 = np.mean([r[0] for r in runs], axis=0)
            z2 = np.mean([r[1] for r in runs], axis=0)
            presence2 = float(np.mean([r[2] for r in runs]))
        if presence2 >= self.presence_threshold:
            xy, z, presence = xy2, z2, presence2
        else:
            logger.debug(
                "second landmark pass rejected (presence %.2f); keeping the first", presence2
            )

        return self._with_iris(image, xy, z, score, presence, np.asarray(box, float))

    def track(self, image: np.ndarray, previous: FaceLandmarks) -> FaceLandmarks:
        """The face's landmarks on the crop the previous frame's landmarks give, no detector run.

        MediaPipe's tracking: the landmark model runs once on the previous landmarks' box,
        enlarged 1.5x and rotated by the line from landmark 33 to 263 (the crop of the second
        pass of :meth:`detect`), then the iris model on each eye. A face that moved out of the
        crop gets a low presence score: the result is then falsy and the caller detects again.

        Parameters
        ----------
        image : (h, w, 3) uint8
            RGB image (the next frame).
        previous : FaceLandmarks
            A successful detection or track on the previous frame (``xy (478, 2)`` px).

        Returns
        -------
        FaceLandmarks
            Truthy on success (``face_score`` is the previous one, ``box`` the landmarks' box);
            falsy with a ``reason`` when the landmark model sees no face in the crop.
        """
        image = _check_image(image)
        if not previous:
            raise ValueError("track() needs a successful previous detection")
        mesh_xy = previous.xy[:MESH_COUNT]
        roi = _roi_from_points(mesh_xy, mesh_xy[33], mesh_xy[263], _MESH_ROI_SCALE)
        xy, z, presence = self._run_mesh(image, roi)
        box = np.concatenate([xy.min(axis=0), xy.max(axis=0)])
        if presence < self.presence_threshold:
            return FaceLandmarks.none(
                f"the landmark model lost the face (presence {presence:.2f})",
                face_score=previous.face_score, presence=presence, box=box,
            )
        return self._with_iris(image, xy, z, previous.face_score, presence, box)

    def _with_iris(self, image: np.ndarray, xy: np.ndarray, z: np.ndarray, score: float,
                   presence: float, box: np.ndarray) -> FaceLandmarks:
        """The 468 mesh points ``xy (468, 2)``, ``z (468,)`` completed by the iris model."""
        all_xy = np.zeros((LANDMARK_COUNT, 2))
        all_z = np.zeros(LANDMARK_COUNT)
        all_xy[:MESH_COUNT] = xy
        all_z[:MESH_COUNT] = z
        iris_ok = True
        contours = []
        for eye, ids in enumerate((RIGHT_IRIS, LEFT_IRIS)):
            ixy, iz, cxy, side = self._run_iris(image, xy, eye)
            contours.append(cxy)
            ok = _iris_plausible(ixy, xy, eye)
            if not ok:
                iris_ok = False
                ixy = _iris_fallback(xy, eye)
                iz = np.zeros(5)
            # iris depth: the eye opening's mean depth plus the model's offsets from its centre
            ring = _EYE_OPENING[eye]
            all_xy[ids] = ixy
            all_z[ids] = z[ring].mean() + (iz - iz[0])
        if not iris_ok:
            logger.debug("iris model result implausible; pupils estimated from the eyelids")
        return FaceLandmarks(
            xy=all_xy,
            z=all_z,
            face_score=score,
            presence=presence,
            iris_valid=iris_ok,
            box=box,
            eye_contours=np.stack(contours),
        )


# Eye openings of the face mesh (MediaPipe's FACEMESH_RIGHT_EYE / LEFT_EYE contour ids).
_EYE_OPENING = (
    np.array([33, 7, 163, 144, 145, 153, 154, 155, 133, 173, 157, 158, 159, 160, 161, 246]),
    np.array([362, 382, 381, 380, 374, 373, 390, 249, 263, 466, 388, 387, 386, 385, 384, 398]),
)


def _iris_plausible(iris_xy: np.ndarray, mesh_xy: np.ndarray, eye: int) -> bool:
    """Iris centre inside the eye's box (slightly enlarged), diameter 20-80 % of the eye width."""
    a, b = _EYE_CORNERS[eye]
    width = float(np.linalg.norm(mesh_xy[b] - mesh_xy[a]))
    if not np.isfinite(iris_xy).all() or width <= 0:
        return False
    ring = mesh_xy[_EYE_OPENING[eye]]
    lo, hi = ring.min(0), ring.max(0)
    margin = 0.15 * width
    c = iris_xy[0]
    if (c < lo - margin).any() or (c > hi + margin).any():
        return False
    diameter = float(np.linalg.norm(iris_xy[1:] - c, axis=1).mean()) * 2
    return 0.2 * width <= diameter <= 0.8 * width


def _iris_fallback(mesh_xy: np.ndarray, eye: int) -> np.ndarray:
    """Iris estimate from the eye opening: centre = its mean, radius 0.2 eye width, (5, 2) px."""
    a, b = _EYE_CORNERS[eye]
    c = mesh_xy[_EYE_OPENING[eye]].mean(0)
    r = 0.2 * float(np.linalg.norm(mesh_xy[b] - mesh_xy[a]))
    return c + np.array([[0, 0], [r, 0], [0, -r], [-r, 0], [0, r]])


def landmark_confidence(
    landmarks: FaceLandmarks, image_shape: tuple[int, ...] | None = None
) -> np.ndarray:
    """Per-landmark confidence in [0, 1] for a detection.

    The product of the landmark model's face-presence probability and a facing term: how squarely
    the landmark surface (the 468 points with their depth, triangulated once in the face's own
    frontal plane so a turned face keeps the same topology) faces the camera at each point.
    Points on a cheek turned away from the camera, whose positions the model can only guess,
    and the grazing face outline count less. Points outside the image get 0; the iris points
    get 0.3 of their eye's value when ``iris_valid`` is False.

    Parameters
    ----------
    landmarks : FaceLandmarks
        A detection; a failed one gives an empty array.
    image_shape : tuple, optional
        ``(h, w, ...)`` of the image, to zero the points outside it.

    Returns
    -------
    (478,) float64
        Confidence of each landmark, or ``(0,)`` for a failed detection.
    """
    from scipy.spatial import Delaunay

    if not landmarks:
        return np.zeros(0)
    # camera-space points: x right, y down, z away from the camera (pixels)
    pts = np.column_stack([landmarks.xy[:MESH_COUNT], landmarks.z[:MESH_COUNT]])
    # the face's frame: x along the eye line (33 -> 263), y down the face (10 -> 152)
    ex = pts[263] - pts[33]
    ex /= np.linalg.norm(ex)
    ey = pts[152] - pts[10]
    ey -= ex * (ey @ ex)
    ey /= np.linalg.norm(ey)
    forward = -np.cross(ex, ey)  # out of the face, toward the camera for a frontal face
    frontal = (pts - pts.mean(axis=0)) @ np.stack([ex, ey]).T
    tri = Delaunay(frontal).simplices
    # drop the long sliver triangles Delaunay adds across the concave parts of the outline
    f = frontal[tri]
    edge = np.linalg.norm(f - np.roll(f, 1, axis=1), axis=2).max(axis=1)
    tri = tri[edge < 4 * np.median(edge)]
    # wind every triangle the same way in the frontal plane, then take 3D normals
    f = frontal[tri]
    d1, d2 = f[:, 1] - f[:, 0], f[:, 2] - f[:, 0]
    flip = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    n = np.cross(pts[tri[:, 1]] - pts[tri[:, 0]], pts[tri[:, 2]] - pts[tri[:, 0]])
    if (n @ forward).sum() < 0:
        n = -n
    normals = np.zeros((MESH_COUNT, 3))
    for k in range(3):
        np.add.at(normals, tri[:, k], n)
    norm = np.linalg.norm(normals, axis=1)
    # the camera looks along +z: a surface facing it has a normal along -z
    facing = np.where(norm > 0, -normals[:, 2] / np.maximum(norm, 1e-12), 0.0)
    # a surface tilted by up to ~45 deg keeps full confidence, then it falls to 0 at 90 deg
    mesh_conf = np.clip(facing / math.cos(math.radians(45)), 0.0, 1.0)
    conf = np.empty(LANDMARK_COUNT)
    conf[:MESH_COUNT] = mesh_conf
    for eye, ids in enumerate((RIGHT_IRIS, LEFT_IRIS)):
        conf[ids] = mesh_conf[_EYE_OPENING[eye]].mean() * (1.0 if landmarks.iris_valid else 0.3)
    conf *= landmarks.presence
    if image_shape is not None:
        h, w = image_shape[:2]
        inside = (
            (landmarks.xy[:, 0] >= 0)
            & (landmarks.xy[:, 0] <= w)
            & (landmarks.xy[:, 1] >= 0)
            & (landmarks.xy[:, 1] <= h)
        )
        conf[~inside] = 0.0
    return conf
