"""Issue 10, FAP files and the GLB: odd frame numbers give a valid glTF animation, absurd values
are refused at read (file:line, before any output), a UTF-8 BOM is accepted, and a bad --wav is
reported before the render. The CLI cases: one stderr line, exit 2, no output, inputs unchanged.
"""

from __future__ import annotations

import codecs
import hashlib
import json
import os
import shutil
import subprocess
import wave
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from conftest import FIXTURE_FACE
from test_cli import _one_error_line, run_cli
from test_exports import sphere_mesh, synthetic_rig

from autofdp.animate.deform import Deformer
from autofdp.animate.fapfile import MAX_AU, MAX_FAPU, format_fap, read_fap, write_fap
from autofdp.animate.gltf import build_glb, sampler_times
from autofdp.animate.video import check_wav
from autofdp.errors import AudioError, FapFormatError

DEMO_FAP = FIXTURE_FACE.parent / "demo_talk.fap"
VALIDATE_JS = """
const fs = require('fs');
const validator = require('gltf-validator');
validator.validateBytes(new Uint8Array(fs.readFileSync(process.argv[1])), {maxIssues: 100})
  .then((report) => console.log(JSON.stringify(report.issues)),
        (error) => { console.error(String(error)); process.exit(1); });
"""


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def renumbered(path: Path, numbers) -> Path:
    """The demo clip with its frame numbers replaced by ``numbers`` (one per frame)."""
    stream = read_fap(DEMO_FAP)
    stream.frame_numbers = np.asarray(numbers, np.int64)[: stream.n_frames]
    path.write_text(format_fap(stream))
    return path


def with_value(path: Path, token: str, fap: int = 3) -> tuple[Path, int]:
    """The demo clip with FAP ``fap`` of its third frame set to ``token``; (path, its line)."""
    lines = DEMO_FAP.read_text().splitlines()
    stream = read_fap(DEMO_FAP)
    assert stream.mask[2, fap]
    row = 1 + 2 * 2 + 1  # header, two frames, the third frame's mask: 0-based value line index
    fields = lines[row].split()
    fields[1 + int(stream.mask[2, 3:fap].sum())] = token
    lines[row] = " ".join(fields)
    path.write_text("\n".join(lines) + "\n")
    return path, row + 1


# ----------------------------------------------------------------------------------------------
# GLB keyframe times


def assert_valid_times(times: np.ndarray) -> None:
    """glTF 2.0, section 5.25: a sampler's input is >= 0 and strictly increasing."""
    assert times.dtype == np.float32
    assert np.isfinite(times).all() and times[0] >= 0, times[:5]
    assert np.all(np.diff(times) > 0), times[:5]


@pytest.mark.parametrize("numbers, expected", [
    (np.arange(0, 20), np.arange(0, 20) / 25),  # Xface, Greta: frame_number / fps
    (np.arange(1, 21), np.arange(1, 21) / 25),  # VREng eyes.fap: kept, starts at 1/fps
    (np.arange(0, 40, 2), np.arange(0, 40, 2) / 25),  # gaps are kept
    (np.arange(-5, 15), np.arange(0, 20) / 25),  # negative: shifted to start at 0
    (np.arange(2**24, 2**24 + 20), np.arange(0, 20) / 25),  # collide in float32: shifted
    ([0, 1, 1, 2, 3], np.arange(5) / 25),  # repeated: file order
    ([0, 1, 2, 1, 2], np.arange(5) / 25),  # going back: file order
    ([0, 1, 2**30, 2**30 + 1], np.arange(4) / 25),  # collide even shifted: file order
])
def test_sampler_times_are_valid_gltf(numbers, expected):
    times = sampler_times(np.asarray(numbers), 25.0)
    assert_valid_times(times)
    np.testing.assert_allclose(times, expected, rtol=1e-6)


def _accessor(gltf: pygltflib.GLTF2, index: int) -> np.ndarray:
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
    return np.frombuffer(gltf.binary_blob(), np.float32, acc.count * width,
                         view.byteOffset + (acc.byteOffset or 0))


def check_glb_animation(data: bytes) -> None:
    """The animation's inputs are valid and their min/max say so (pygltflib reads the file)."""
    gltf = pygltflib.GLTF2.load_from_bytes(data)
    (animation,) = gltf.animations
    for sampler in animation.samplers:
        acc = gltf.accessors[sampler.input]
        times = _accessor(gltf, sampler.input)
        assert_valid_times(times)
        assert acc.min == [float(times.min())] and acc.max == [float(times.max())]
        assert acc.min[0] >= 0
        assert np.isfinite(_accessor(gltf, sampler.output)).all()


def _validator() -> tuple[str, dict] | None:
    """(node, env) when node and the npm package gltf-validator can be used, else None."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None:
        return None
    env = dict(os.environ)
    if npm is not None:
        root = subprocess.run([npm, "root", "-g"], capture_output=True, text=True,
                              check=False).stdout.strip()
        env["NODE_PATH"] = os.pathsep.join(p for p in (env.get("NODE_PATH"), root) if p)
    found = subprocess.run([node, "-e", "require.resolve('gltf-validator')"], env=env,
                           capture_output=True, check=False)
    return (node, env) if found.returncode == 0 else None


def khronos_errors(path: Path) -> list[dict]:
    node, env = _validator()
    done = subprocess.run([node, "-e", VALIDATE_JS, str(path)], env=env, capture_output=True,
                          text=True, check=True, timeout=120)
    issues = json.loads(done.stdout)
    return [m for m in issues["messages"] if m["severity"] == 0]  # 0 = error


ODD_NUMBERS = {
    "negative": np.arange(-40, 60),
    "huge": np.arange(2**24, 2**24 + 100),  # float32 cannot tell neighbours apart
    "repeated": np.repeat(np.arange(50), 2),
    "one-based": np.arange(1, 101),
}


@pytest.fixture(scope="module")
def sphere():
    mesh = sphere_mesh()
    return mesh, Deformer(mesh.vertices, synthetic_rig(mesh.vertices))


@pytest.mark.parametrize("case", sorted(ODD_NUMBERS))
def test_glb_from_odd_frame_numbers_is_valid(tmp_path, sphere, case):
    stream = read_fap(renumbered(tmp_path / f"{case}.fap", ODD_NUMBERS[case]))
    mesh, deformer = sphere
    data = build_glb(mesh, deformer, stream.values, stream.frame_numbers, stream.fps)
    check_glb_animation(data)
    if _validator() is not None:
        (tmp_path / "out.glb").write_bytes(data)
        assert khronos_errors(tmp_path / "out.glb") == []


@pytest.mark.skipif(_validator() is None, reason="node or gltf-validator (npm) not installed")
def test_khronos_validator_sees_the_old_fault(tmp_path, sphere):
    """The validator does catch negative times (so the test above can fail)."""
    mesh, deformer = sphere
    data = bytearray(build_glb(mesh, deformer, np.zeros((3, 69)), np.arange(3), 25.0))
    gltf = pygltflib.GLTF2.load_from_bytes(bytes(data))
    gltf.accessors[gltf.animations[0].samplers[0].input].min = [-1.0]
    gltf.save_binary(str(tmp_path / "bad.glb"))
    assert any(m["code"].startswith("ACCESSOR_") for m in khronos_errors(tmp_path / "bad.glb"))


# ----------------------------------------------------------------------------------------------
# Values, frame rates and frame numbers no face can take


@pytest.mark.parametrize("token, fap", [
    ("1e300", 3), ("-1e300", 3), (str(MAX_FAPU + 1), 3), ("1e300", 23), (str(MAX_AU + 1), 49),
])
def test_absurd_values_are_refused_with_file_and_line(tmp_path, token, fap):
    path, line = with_value(tmp_path / "absurd.fap", token, fap)
    with pytest.raises(FapFormatError) as caught:
        read_fap(path)
    message = str(caught.value)
    assert message.startswith(f"{path}:{line}: value of FAP {fap} (")
    assert token in message and "\n" not in message


@pytest.mark.parametrize("token, fap", [(str(MAX_FAPU), 3), (str(-MAX_FAPU), 3),
                                        (str(MAX_AU), 49), (str(-MAX_AU), 23)])
def test_values_at_the_limits_are_read(tmp_path, token, fap):
    path, _ = with_value(tmp_path / "edge.fap", token, fap)
    assert read_fap(path).values[2, fap] == float(token)


@pytest.mark.parametrize("header, words", [
    ("2.1 x 1e300 1", "fps"), ("2.1 x 1e-300 1", "fps"), ("2.1 x 5000 1", "fps"),
])
def test_absurd_frame_rates_are_refused(tmp_path, header, words):
    path = tmp_path / "rate.fap"
    path.write_text(f"{header}\n{' '.join(['0'] * 68)}\n0\n")
    with pytest.raises(FapFormatError, match=f"^{path}:1: header {words}"):
        read_fap(path)


def test_absurd_frame_number_is_refused(tmp_path):
    path = tmp_path / "number.fap"
    path.write_text(f"2.1 x 25 1\n{' '.join(['0'] * 68)}\n1e300\n")
    with pytest.raises(FapFormatError, match=f"^{path}:3: frame number is 1e300"):
        read_fap(path)


def test_writer_refuses_what_the_reader_refuses(tmp_path):
    stream = read_fap(DEMO_FAP)
    stream.values[4, 3] = 1e300
    with pytest.raises(ValueError, match="FAP 3"):
        write_fap(stream, tmp_path / "out.fap")
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------------------------
# Byte-order marks


def test_utf8_bom_is_accepted(tmp_path):
    path = tmp_path / "bom.fap"
    path.write_bytes(codecs.BOM_UTF8 + DEMO_FAP.read_bytes())
    stream, plain = read_fap(path), read_fap(DEMO_FAP)
    assert stream.version == "2.1" and stream.name == plain.name
    np.testing.assert_array_equal(stream.values, plain.values)
    # And with a comment line first (the BOM is then before the '#').
    path.write_bytes(codecs.BOM_UTF8 + b"# exported\r\n" + DEMO_FAP.read_bytes())
    assert read_fap(path).version == "2.1"


def test_utf16_is_refused_with_what_to_do(tmp_path):
    path = tmp_path / "wide.fap"
    path.write_bytes(DEMO_FAP.read_text().encode("utf-16"))
    with pytest.raises(FapFormatError, match=f"^{path}:1: .*UTF-16.*save it as UTF-8"):
        read_fap(path)


# ----------------------------------------------------------------------------------------------
# --wav


def write_wav(path: Path, seconds: float = 0.5, rate: int = 8000) -> Path:
    with wave.open(str(path), "wb") as handle:
        handle.setnchannels(1), handle.setsampwidth(2), handle.setframerate(rate)
        handle.writeframes(np.zeros(int(rate * seconds), "<i2").tobytes())
    return path


def _bad_wavs(folder: Path) -> dict[str, Path]:
    good = write_wav(folder / "good.wav").read_bytes()
    cases = {"missing": folder / "missing.wav", "folder": folder / "adir.wav"}
    cases["folder"].mkdir()
    contents = {
        "empty": b"", "text": b"hello, this is not audio\n", "short": b"RIFF\0\0",
        "mp3": b"ID3\x04\0\0\0\0\0\0" + bytes(200),
        "no-data": good[:36],  # RIFF header and fmt chunk, then nothing
        "empty-data": good[:44],  # a data chunk header and no samples
    }
    for name, data in contents.items():
        cases[name] = folder / f"{name}.wav"
        cases[name].write_bytes(data)
    return cases


WAV_WORDS = {"missing": "no such file", "folder": "folder", "empty": "empty",
             "text": "not a WAV", "short": "not a WAV", "mp3": "not a WAV",
             "no-data": "no audio data", "empty-data": "no audio data"}


@pytest.mark.parametrize("case", sorted(WAV_WORDS))
def test_check_wav_refuses_bad_files(tmp_path, case):
    path = _bad_wavs(tmp_path)[case]
    with pytest.raises(AudioError) as caught:
        check_wav(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and WAV_WORDS[case] in message, message
    assert "\n" not in message and "give" in message  # what to do


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads unreadable files")
def test_check_wav_unreadable(tmp_path):
    path = write_wav(tmp_path / "locked.wav")
    path.chmod(0)
    try:
        with pytest.raises(AudioError, match="cannot be read"):
            check_wav(path)
    finally:
        path.chmod(0o600)


def test_check_wav_accepts_a_wav_with_extra_chunks(tmp_path):
    assert check_wav(write_wav(tmp_path / "ok.wav")) == tmp_path / "ok.wav"
    data = (tmp_path / "ok.wav").read_bytes()
    # A LIST chunk (odd size, padded) between fmt and data, as many editors write.
    extra = b"LIST" + (5).to_bytes(4, "little") + b"INFOx\0"
    (tmp_path / "list.wav").write_bytes(data[:36] + extra + data[36:])
    check_wav(tmp_path / "list.wav")


def test_bad_wav_is_found_before_the_render(tmp_path, monkeypatch, sphere):
    import autofdp.animate.animation as pipeline

    def no_render(*_args, **_kwargs):
        raise AssertionError("rendered before checking the WAV")

    monkeypatch.setattr(pipeline, "_render_pass", no_render)
    mesh, _ = sphere
    wav = _bad_wavs(tmp_path)["text"]
    with pytest.raises(AudioError, match="not a WAV"):
        pipeline.animate(mesh, synthetic_rig(mesh.vertices), read_fap(DEMO_FAP),
                         video=tmp_path / "out.mp4", wav=wav)
    assert not (tmp_path / "out.mp4").exists()


# ----------------------------------------------------------------------------------------------
# The command line


@pytest.fixture(scope="module")
def rig_file(tmp_path_factory) -> Path:
    from autofdp.workflow import label_to_files

    path = tmp_path_factory.mktemp("rig") / "face.rig.json"
    label_to_files(FIXTURE_FACE, path, overview=False)
    return path


def _run_refused(tmp_path: Path, rig: Path, fap: Path, *extra: str) -> str:
    inputs = [FIXTURE_FACE, rig, fap, *(Path(e) for e in extra if Path(e).is_file())]
    before = {p: sha256(p) for p in inputs}
    listing = sorted(p.name for p in tmp_path.iterdir())
    out = tmp_path / "out"
    code, _, err = run_cli("animate", str(FIXTURE_FACE), str(rig), str(fap), "-o",
                           f"{out}.mp4", "--glb", f"{out}.glb", "--size", "64x48", "-q", *extra)
    line = _one_error_line(err)
    assert code == 2, err
    assert sorted(p.name for p in tmp_path.iterdir()) == listing  # nothing written or left
    assert {p: sha256(p) for p in inputs} == before
    return line


def test_cli_refuses_huge_fap_value_before_any_output(tmp_path, rig_file):
    fap, line_number = with_value(tmp_path / "huge.fap", "1e300")
    line = _run_refused(tmp_path, rig_file, fap)
    assert f"FapFormatError: {fap}:{line_number}: value of FAP 3" in line


def test_cli_refuses_bad_wav_before_any_output(tmp_path, rig_file):
    wav = tmp_path / "voice.wav"
    wav.write_bytes(b"this is text, not audio\n" * 100)
    line = _run_refused(tmp_path, rig_file, DEMO_FAP, "--wav", str(wav))
    assert f"AudioError: {wav}: is not a WAV file" in line


def test_cli_glb_from_negative_frame_numbers_is_valid(tmp_path, rig_file):
    fap = renumbered(tmp_path / "negative.fap", np.arange(-50, 50))
    glb = tmp_path / "talk.glb"
    code, _, err = run_cli("animate", str(FIXTURE_FACE), str(rig_file), str(fap),
                           "--glb", str(glb), "-q")
    assert code == 0, err
    check_glb_animation(glb.read_bytes())
    if _validator() is not None:
        assert khronos_errors(glb) == []
