"""Capture: the filter, the head pose's signs, the expression FAPs' sides, gaps, and the CLI.

The CLI tests read ``fixtures/capture_face.mp4`` (built by ``fixtures/build_capture_video.py``
from the bundled face with autofdp's own animate: a neutral start, the jaw, then the head turning
to the face's own left by 0.3 rad; the clip is ``fixtures/capture_face.fap``).
"""

from __future__ import annotations

import numpy as np
import pytest

from autofdp.animate.fapfile import read_fap
from autofdp.capture.expression import (
    TURN_DEAD_ZONE,
    expression_faps,
    face_coordinates,
    turn_balanced,
)
from autofdp.capture.pose import RIGID_LANDMARKS, head_faps, neutral_face, similarity
from autofdp.capture.smoothing import one_euro
from autofdp.capture.take import CaptureOptions, faps_from_track
from autofdp.capture.tracking import LandmarkTrack
from autofdp.cli import main
from autofdp.fapu import AU
from tests.conftest import REPO

VIDEO = REPO / "fixtures" / "capture_face.mp4"
CLIP = REPO / "fixtures" / "capture_face.fap"


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i] = r[j, j] = c
    r[i, j], r[j, i] = -s, s
    return r


def _face(seed: int = 0) -> np.ndarray:
    """A fake neutral: 478 landmarks roughly where a frontal face has them (camera frame, px).

    Pupils, eye corners, lids and mouth corners at face-like places so that the face frame and
    the FAPU come out (ES0 60 px); the rest scattered over a 120 x 150 x 40 px box.
    """
    from autofdp.resources import read_table

    rng = np.random.default_rng(seed)
    p = rng.uniform([-60, -90, -20], [60, 60, 20], (478, 3))
    for row in read_table("mediapipe_symmetry.csv"):  # mirror-symmetric, like a face
        left = int(row["left"])
        if row["side"] == "pair":
            p[int(row["right"])] = p[left] * [-1, 1, 1]
        else:
            p[left, 0] = 0.0
    p[473], p[468] = [30, 0, 0], [-30, 0, 0]           # left, right pupil (left = +x)
    p[[362, 263]] = [[15, 0, 0], [45, 0, 0]]
    p[[133, 33]] = [[-15, 0, 0], [-45, 0, 0]]
    for top, bottom, x in ((386, 374, 30), (159, 145, -30)):
        p[top], p[bottom] = [x, 6, 2], [x, -6, 2]
    for ids, x in (((385, 387), 30), ((158, 160), -30)):
        p[list(ids)] = [x, 6, 2]
    for ids, x in (((380, 373), 30), ((144, 153), -30)):
        p[list(ids)] = [x, -6, 2]
    p[[291, 61]] = [[25, -70, 0], [-25, -70, 0]]
    p[2], p[13], p[14], p[152] = [0, -45, 15], [0, -66, 8], [0, -74, 8], [0, -110, 0]
    p[200] = [0, -95, 6]  # the chin's front, where FAP 3 is read
    return p


def test_one_euro_keeps_a_blink_and_removes_jitter():
    fps, f = 25.0, 200
    rng = np.random.default_rng(1)
    blink = np.zeros(f)
    blink[100:104] = [0.5, 1.0, 1.0, 0.5]  # a 0.16 s blink of one IRISD0
    noisy = blink + rng.normal(0, 0.02, f)  # 2 % of the iris of landmark jitter
    out = one_euro(noisy[:, None], np.ones(f, bool), fps)[:, 0]
    assert out[100:104].max() > 0.8, "the blink keeps 80 % of its depth"
    # at rest the jitter falls by more than half
    assert out[20:90].std() < 0.5 * noisy[20:90].std()


def test_one_euro_restarts_after_a_gap():
    values = np.r_[np.zeros(10), np.full(10, 5.0)][:, None]
    valid = np.ones(20, bool)
    valid[9:10] = False  # the face was lost just before the jump
    out = one_euro(values, valid, 25.0)
    assert out[10, 0] == 5.0  # a new start, not a glide from 0


def test_similarity_recovers_a_known_pose():
    model = _face()[None]
    r = _rot(1, 0.3) @ _rot(0, -0.2)
    target = 1.7 * model @ r.T + np.array([5.0, -3.0, 2.0])
    scale, rotation, translation = similarity(model, target)
    assert scale[0] == pytest.approx(1.7)
    assert np.allclose(rotation[0], r, atol=1e-9)
    assert np.allclose(translation[0], [5, -3, 2])


@pytest.mark.parametrize("fap, axis, angle", [(49, 1, 0.3), (48, 0, 0.2), (50, 2, 0.15),
                                              (49, 1, -0.25)])
def test_head_faps_signs(fap, axis, angle):
    # MPEG-4: yaw about y (+z to +x, the face's own left), pitch about x (+z to -y, down),
    # roll about z; one rotation at a time comes out in its own FAP only.
    neutral = neutral_face(_face()[None], np.array([True]), np.array([0]))
    assert np.allclose(neutral.frame.axes, np.eye(3), atol=1e-9)
    out = head_faps(_rot(axis, angle)[None], neutral.frame)[0]
    expected = {48: 0.0, 49: 0.0, 50: 0.0}
    expected[fap] = angle / AU
    assert np.allclose(out, [expected[48], expected[49], expected[50]], atol=1e-6)


def test_head_faps_composed_like_the_player():
    # the player turns R = R_yaw @ R_pitch @ R_roll (autofdp.animate.deform.ROTATION_ORDER)
    neutral = neutral_face(_face()[None], np.array([True]), np.array([0]))
    r = _rot(1, 0.4) @ _rot(0, 0.2) @ _rot(2, -0.1)
    assert np.allclose(head_faps(r[None], neutral.frame)[0] * AU, [0.2, 0.4, -0.1])


def _track(frames: np.ndarray, found: np.ndarray) -> LandmarkTrack:
    return LandmarkTrack(points=frames, found=found, iris_valid=found.copy(), detections=1,
                         size=(640, 480))


def test_left_blink_is_19_and_21_and_the_jaw_carries_the_lower_lip():
    base = _face()
    frames = np.repeat(base[None], 4, axis=0)
    frames[1, [386, 385, 387], 1] -= 12  # the face's LEFT upper lid shuts (one IRISD0)
    frames[2, [152, 200], 1] -= 10       # the chin drops (FAP 3 is read at 200) ...
    frames[2, 14, 1] -= 10               # ... and the lower lip with it
    take = faps_from_track(_track(frames, np.ones(4, bool)), 25.0, CaptureOptions(
        neutral_frame=0, smooth=False))
    v = take.stream.values
    assert v[1, 19] > 700 and v[1, 21] > 100  # the left lids close (19 upper, 21 lower)
    assert v[1, 20] == 0 and v[1, 22] == 0    # the right ones do not
    mns = take.neutral.fapu["MNS0"] / 1024
    assert v[2, 3] == pytest.approx(10 / mns, abs=1)  # open_jaw
    assert abs(v[2, 5]) <= 1  # the lower lip moved with the jaw only: FAP 5 is relative to it


def _eye_points(face: np.ndarray) -> np.ndarray:
    """The iris model's 71 points per eye where the face's mesh has them, ``(2, 71, 3)``."""
    from autofdp.detect.landmarks import EYE_MODEL_LANDMARKS

    return face[EYE_MODEL_LANDMARKS].copy()


def test_lids_read_from_the_iris_model_per_eye():
    # the iris model's contour shuts the face's LEFT eye; the mesh's lids stay where they were
    # (the face-mesh model barely moves them), so the FAPs must come from the eye points
    from autofdp.detect.landmarks import EYE_MODEL_LANDMARKS

    base = _face()
    frames = np.repeat(base[None], 3, axis=0)
    eyes = np.repeat(_eye_points(base)[None], 3, axis=0)
    upper = [k for k, i in enumerate(EYE_MODEL_LANDMARKS[1]) if i in (384, 385, 386, 387, 388)]
    eyes[1, 1, upper, 1] -= 12                     # frame 1: the left eye's upper lid, 1 IRISD0
    eyes[2] *= 1.5                                 # frame 2: the same eye, seen 1.5x larger
    eyes[2, :, :, 1] += 3                          # and moved: not a closing
    track = _track(frames, np.ones(3, bool))
    track.eye_points = eyes
    v = faps_from_track(track, 25.0, CaptureOptions(neutral_frame=0, smooth=False)).stream.values
    # the fake face's IRISD0 is its lids' 12 px: a full closing is 1024, 4/5 of it upper
    assert v[1, 19] == pytest.approx(0.8 * 1024, rel=0.15)   # left upper lid
    assert v[1, 21] == pytest.approx(0.2 * 1024, rel=0.15)   # left lower lid
    assert v[1, 20] == 0 and v[1, 22] == 0                   # the right eye stays open
    assert np.abs(v[2, 19:23]).max() <= 2                    # a larger eye is no closing


def _eye_image(opening: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 200 x 120 frame with two eyes: skin, and per eye an iris the lids show ``opening``
    (0 shut, 1 fully) of, a dark lash line at the upper lid; its eye points and iris centres."""
    image = np.full((120, 200, 3), 200, np.uint8)
    eyes = np.zeros((2, 71, 3))
    centres = np.zeros((2, 3))
    yy, xx = np.mgrid[:120, :200]
    for eye, cx in enumerate((60, 140)):
        cy, radius = 60, 8                       # an iris of 0.2 of the 40 px eye width
        lid = cy - radius + 2 * radius * (1 - opening[eye])  # the upper lid's row
        iris = ((xx - cx) ** 2 + (yy - cy) ** 2 <= radius ** 2) & (yy >= lid)
        image[iris] = (70, 50, 40)
        image[(np.abs(yy - lid) <= 1) & (np.abs(xx - cx) <= 20)] = 30  # the lashes
        eyes[eye, 0, :2], eyes[eye, 8, :2] = (cx - 20, -cy), (cx + 20, -cy)
        centres[eye, :2] = cx, -cy
    return image, eyes, centres


def test_iris_dark_share_falls_as_the_lid_covers_the_iris():
    from autofdp.capture.iris_shade import iris_dark_share

    shares = [iris_dark_share(*_eye_image((o, 1.0)))[0] for o in (1.0, 0.5, 0.0)]
    assert shares[0] > 0.8                      # the open iris fills the disc
    assert shares[0] > shares[1] > shares[2]    # the lid covers it
    assert shares[2] < 0.15 * shares[0]         # shut: the lash line only
    assert iris_dark_share(*_eye_image((0.0, 1.0)))[1] == pytest.approx(shares[0])  # per eye


def test_a_shut_eye_whose_contour_reads_half_open_reads_more_closed_with_the_iris_gone():
    # the iris model's contour says half closed in frames 1 and 2; in frame 2 the iris is gone
    # (shut): the lids read further closed there, and on that eye only
    from autofdp.capture.expression import EYE_MODEL_LOWER, EYE_MODEL_UPPER

    base = _face()
    frames = np.repeat(base[None], 3, axis=0)
    eyes = np.repeat(_eye_points(base)[None], 3, axis=0)
    eyes[:, :, EYE_MODEL_UPPER, 1], eyes[:, :, EYE_MODEL_LOWER, 1] = 6, -6  # 12 px open lids
    eyes[1:, 1, EYE_MODEL_UPPER, 1] = 0          # the left eye's contour: half closed
    track = _track(frames, np.ones(3, bool))
    track.eye_points = eyes
    track.iris_dark = np.array([[0.5, 0.5], [0.5, 0.25], [0.5, 0.0]])
    v = faps_from_track(track, 25.0, CaptureOptions(neutral_frame=0, smooth=False)).stream.values
    assert v[2, 19] > 1.3 * v[1, 19] > 0          # shut reads more closed than half
    assert v[2, 19] == pytest.approx(0.8 * 1024 * (0.5 + 1.0) / 2, rel=0.15)  # the two cues' mean
    assert v[:, 20].max() == 0                     # the right eye stays open
    # without an iris to see at rest (dark share 0 on the neutral) the contour alone is read
    track.iris_dark = np.zeros((3, 2))
    plain = faps_from_track(track, 25.0, CaptureOptions(neutral_frame=0, smooth=False))
    assert plain.stream.values[2, 19] == pytest.approx(0.8 * 1024 * 0.5, rel=0.15)


def test_expressions_are_read_in_the_head_frame():
    # the whole face turned and moved: no expression FAP may move
    base = _face()
    r = _rot(1, 0.35) @ _rot(0, 0.15)
    frames = np.stack([base, 0.9 * base @ r.T + [20, 10, 0]])
    take = faps_from_track(_track(frames, np.ones(2, bool)), 25.0,
                           CaptureOptions(neutral_frame=0, smooth=False))
    v = take.stream.values[1]
    assert v[49] == pytest.approx(35000, abs=5) and v[48] == pytest.approx(15000, abs=5)
    others = [f for f in take.stream.faps_used if f not in (48, 49, 50)]
    assert np.abs(v[others]).max() <= 1


def test_frames_without_a_face_are_masked_out_not_zero(tmp_path):
    base = _face()
    frames = np.repeat(base[None], 5, axis=0)
    found = np.array([True, True, False, True, True])
    frames[2] = np.nan
    take = faps_from_track(_track(frames, found), 25.0, CaptureOptions(neutral_frames=2))
    assert not take.stream.mask[2].any() and take.stream.mask[3].any()
    from autofdp.animate.fapfile import write_fap

    write_fap(take.stream, tmp_path / "gap.fap")
    back = read_fap(tmp_path / "gap.fap")
    assert back.n_frames == 5 and not back.mask[2].any()


def test_expression_faps_unit_is_the_neutral_fapu():
    base = _face()
    neutral = neutral_face(base[None], np.array([True]), np.array([0]))
    local = face_coordinates(base[None], neutral)
    moved = local.copy()
    moved[0, [336, 296], 1] += neutral.fapu["ENS0"] / 1024 * 100  # left inner brow up 100 ENS
    v = expression_faps(moved, local[0], neutral.fapu)[0]
    assert v[31] == pytest.approx(100) and v[32] == 0


def test_rigid_landmarks_leave_out_what_expressions_move():
    moved_by_faps = {152, 200, 13, 14, 386, 374, 159, 145, 336, 107, 291, 61, 10, 151}
    assert not moved_by_faps & set(RIGID_LANDMARKS.tolist())


# ---------------------------------------------------------------- the command


def test_cli_capture_writes_a_fap_file_that_fap_info_reads(tmp_path, capsys):
    out = tmp_path / "take.fap"
    assert main(["capture", str(VIDEO), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "frames" in err and f"wrote {out}" in err
    truth = read_fap(CLIP)
    take = read_fap(out)
    assert take.n_frames == truth.n_frames and take.mask[:, 49].all()
    # the head turns to the face's own left: positive yaw, the peak within 15 % of the truth's
    peak, true_peak = take.values[:, 49].max(), truth.values[:, 49].max()
    assert abs(peak - true_peak) < 0.15 * true_peak
    assert np.corrcoef(take.values[:, 49], truth.values[:, 49])[0, 1] > 0.95
    # the jaw opens in its own event (on this painted face the jaw reads low, and turning the
    # head reads as much: tests/test_capture_corpus.py checks the turn on a sculpted head)
    assert take.values[:, 3].max() > 50
    assert main(["fap-info", str(out)]) == 0
    assert "FAPs:" in capsys.readouterr().out


def test_cli_capture_neutral_frame_option(tmp_path, capsys):
    # the neutral is the one frame asked for (0-based), and the capture says so
    out = tmp_path / "k.fap"
    assert main(["capture", str(VIDEO), "-o", str(out), "--neutral-frame", "3"]) == 0
    printed = capsys.readouterr()
    assert "neutral: frames 3-3" in printed.out + printed.err
    assert read_fap(out).n_frames > 0


@pytest.mark.parametrize("args, message", [
    (["--neutral-frame", "100000"], "--neutral-frame 100000: the video has frames"),
    (["--neutral-frames", "0"], "--neutral-frames must be at least 1"),
])
def test_cli_capture_bad_neutral_is_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "x.fap"
    assert main(["capture", str(VIDEO), "-o", str(out), "-q", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_capture_refuses_its_input_and_bad_files(tmp_path, capsys):
    copy = tmp_path / "video.mp4"
    copy.write_bytes(VIDEO.read_bytes())
    before = copy.read_bytes()
    assert main(["capture", str(copy), "-o", str(copy)]) == 2
    assert "must end in .fap" in capsys.readouterr().err
    link = tmp_path / "same.fap"
    link.symlink_to(copy)
    assert main(["capture", str(copy), "-o", str(link)]) == 2
    assert "an input of this run" in capsys.readouterr().err
    assert copy.read_bytes() == before
    not_video = tmp_path / "notes.txt"
    not_video.write_text("hello")
    assert main(["capture", str(not_video), "-o", str(tmp_path / "a.fap")]) == 2
    err = capsys.readouterr().err
    assert "VideoError" in err and "not a video" in err and len(err.strip().splitlines()) == 1
    assert main(["capture", str(tmp_path / "missing.mp4"), "-o", str(tmp_path / "a.fap")]) == 2
    assert not (tmp_path / "a.fap").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "same.fap", "video.mp4"]


def test_cli_capture_video_without_a_face(tmp_path, capsys):
    import imageio_ffmpeg

    video = tmp_path / "blank.mp4"
    writer = imageio_ffmpeg.write_frames(str(video), (64, 48), fps=10, macro_block_size=16)
    writer.send(None)
    for _ in range(5):
        writer.send(np.full((48, 64, 3), 128, np.uint8).tobytes())
    writer.close()
    assert main(["capture", str(video), "-o", str(tmp_path / "a.fap"), "-q"]) == 2
    assert "no face found in any frame" in capsys.readouterr().err
    assert not (tmp_path / "a.fap").exists()


def test_the_outline_chin_sliding_is_not_the_jaw():
    # 152, the chin's bottom, is on the outline: when the head tilts back the model slides it
    # over the skin while the chin's front (200) stays; the jaw is read at the front
    base = _face()
    frames = np.repeat(base[None], 2, axis=0)
    frames[1, 152, 1] -= 10
    take = faps_from_track(_track(frames, np.ones(2, bool)), 25.0, CaptureOptions(
        neutral_frame=0, smooth=False))
    assert take.stream.values[1, 3] == 0


def test_cli_capture_csv_is_the_same_take_as_live_link_weights(tmp_path, capsys):
    from autofdp.animate.livelink import is_live_link, read_live_link

    fap, csv = tmp_path / "take.fap", tmp_path / "take.csv"
    assert main(["capture", str(VIDEO), "-o", str(fap), "--csv", str(csv)]) == 0
    err = capsys.readouterr().err
    assert f"wrote {fap}" in err and f"wrote {csv}" in err
    assert is_live_link(csv)
    take, arkit = read_fap(fap), read_live_link(csv)
    assert arkit.n_frames == take.n_frames
    # the jaw's own event shows in ARKit's jawOpen
    from autofdp.animate.arkit import ARKIT_NAMES

    jaw = arkit.weights[:, list(ARKIT_NAMES).index("jawOpen")]
    assert np.corrcoef(jaw, take.values[:, 3])[0, 1] > 0.9
    # a wrong kind of name is refused before any work, nothing written
    assert main(["capture", str(VIDEO), "-o", str(tmp_path / "b.fap"), "--csv",
                 str(tmp_path / "b.txt"), "-q"]) == 2
    assert not (tmp_path / "b.fap").exists()



def test_a_brow_is_read_against_its_own_eye():
    # a fit error that lifts one side of the face (brow and eye together) is not a brow raise;
    # the same brow lifted above a still eye is
    base = _face()
    frames = np.repeat(base[None], 3, axis=0)
    left_brow = [336, 296, 334, 300, 293]
    frames[1, left_brow + [362, 263], 1] += 3.0    # the left brow and its eye's corners
    frames[2, left_brow, 1] += 3.0                 # the left brow alone
    take = faps_from_track(_track(frames, np.ones(3, bool)), 25.0, CaptureOptions(
        neutral_frame=0, smooth=False))
    v = take.stream.values
    ens = take.neutral.fapu["ENS0"] / 1024
    raise_alone = 3.0 / ens
    for fap in (31, 33, 35):
        # the eye corners are among the fit's points, so the head moves by a share of them:
        # within a tenth of the raise
        assert abs(v[1, fap]) < 0.1 * raise_alone
        assert v[2, fap] == pytest.approx(raise_alone, rel=0.1)


def _turning_brows(n: int = 200):
    """A take's yaw (rad) and outer brows 35/36: both sides raised alike, slowly, under a head
    turning +-30 degrees at another pace, plus a view bias that lifts the near side."""
    t = np.arange(n)
    yaw = np.radians(30.0) * np.sin(2 * np.pi * t / 80)
    brows = 100.0 * np.sin(2 * np.pi * t / 57)
    values = np.zeros((n, 69))
    values[:, 35] = values[:, 36] = brows
    return yaw, values


def test_turn_balanced_takes_out_the_side_difference_that_follows_the_yaw():
    yaw, truth = _turning_brows()
    read = truth.copy()
    bias = -2.5 * np.degrees(yaw)  # the far side (the left when yaw > 0) reads low
    read[:, 35] += 0.5 * bias
    read[:, 36] -= 0.5 * bias
    out = turn_balanced(read, yaw)
    # what the yaw added is gone to within what the dead zone leaves of it (the bias is linear
    # in the whole yaw, the fit in the yaw beyond 5 degrees): a tenth of it
    assert np.abs(out[:, 35] - truth[:, 35]).max() < 0.1 * np.abs(bias).max()
    assert np.abs(out[:, 36] - truth[:, 36]).max() < 0.1 * np.abs(bias).max()
    np.testing.assert_allclose(out[:, 35] + out[:, 36], read[:, 35] + read[:, 36])
    others = [f for f in range(69) if f not in (35, 36)]
    np.testing.assert_array_equal(out[:, others], read[:, others])


def test_turn_balanced_keeps_a_frontal_take_and_a_one_sided_brow():
    yaw, values = _turning_brows()
    values[:, 35] += np.where(np.abs(yaw) < TURN_DEAD_ZONE, 80.0, 0.0)  # left brow, facing
    frontal = np.clip(yaw, -TURN_DEAD_ZONE, TURN_DEAD_ZONE)
    np.testing.assert_array_equal(turn_balanced(values, frontal), values)
    out = turn_balanced(values, yaw)
    facing = np.abs(yaw) < TURN_DEAD_ZONE
    # the raise is not tied to the yaw's sign: it stays, within a tenth
    np.testing.assert_allclose(out[facing, 35] - out[facing, 36], 80.0, atol=8.0)


def test_turn_balanced_is_continuous_in_the_yaw():
    yaw, values = _turning_brows()
    values[:, 35] += 30.0 * np.degrees(yaw) / 30.0  # some difference to balance
    edge = np.full(len(yaw), TURN_DEAD_ZONE)
    a = turn_balanced(values, np.where(np.abs(yaw) > TURN_DEAD_ZONE, yaw, edge))
    b = turn_balanced(values, np.where(np.abs(yaw) > TURN_DEAD_ZONE, yaw, edge * 1.001))
    assert np.abs(a - b).max() < 0.5  # no pop where a frame crosses the dead zone


def test_a_turned_head_does_not_read_as_the_lids_opening():
    # Seen turned, an eye's width shrinks and its opening does not: read in the image plane,
    # the still lids of this head turned by 0.5 rad read 131 at 19 / 20 and 33 at 21 / 22;
    # read in the head's frame, as the other expressions are, they stay.
    base = _face()
    turn = _rot(1, 0.5)
    frames = np.stack([base, base @ turn.T])
    eyes = np.stack([_eye_points(base), _eye_points(base) @ turn.T])
    track = _track(frames, np.ones(2, bool))
    track.eye_points = eyes
    v = faps_from_track(track, 25.0, CaptureOptions(neutral_frame=0, smooth=False)).stream.values
    assert v[1, 49] == pytest.approx(50000, abs=5)
    assert np.abs(v[1, 19:23]).max() <= 2, v[1, 19:23]
