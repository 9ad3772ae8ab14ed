"""Bad rigs are refused with one clear line; a rig for another mesh is refused, one for the same
mesh with moved vertices runs with a warning (issue 10: never lose or garble a user's files).

Each bad rig is a real rig of the bundled face (labelled once per session by conftest's
``labelled("fixture")``, plus its regions, FaceDefTables and rotations) with one value broken
the way a hand edit or another tool breaks it. Every case is checked through the Python API
(:func:`autofdp.io.rigfile.read_rig`, ``autofdp.animate.animation.animate``) and through the
command line.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import math
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURE_FACE, labelled

import autofdp.io.rigfile
from autofdp.animate.animation import animate
from autofdp.animate.fapfile import read_fap
from autofdp.cli import main
from autofdp.errors import RigError
from autofdp.io.mesh import load_mesh
from autofdp.io.rigfile import dumps_rig, read_rig, write_rig
from autofdp.workflow import DEMO_FAP, add_animation_data

N = 2121  # vertices of the bundled face: valid ids are 0..2120


@pytest.fixture(scope="module")
def rig() -> dict:
    """The bundled face's rig as `autofdp label` writes it (with regions and tables)."""
    mesh, labels = labelled("fixture")
    rig = copy.deepcopy(labels)
    add_animation_data(mesh, rig)
    assert len(mesh.vertices) == N
    return json.loads(dumps_rig(rig))  # exactly what the file holds


@pytest.fixture(autouse=True)
def _fresh_warnings(monkeypatch) -> None:
    """The once-per-process warnings start afresh in every test."""
    monkeypatch.setattr(autofdp.io.rigfile, "_WARNED", set(), raising=False)


def _set(path: tuple, value):
    def mutate(rig: dict) -> None:
        *parents, last = path
        node = rig
        for key in parents:
            node = node[key]
        node[last] = value
    return mutate


def _shorten(path: tuple):
    def mutate(rig: dict) -> None:
        node = rig
        for key in path:
            node = node[key]
        node.pop()
    return mutate


def _delete(path: tuple):
    def mutate(rig: dict) -> None:
        *parents, last = path
        node = rig
        for key in parents:
            node = node[key]
        del node[last]
    return mutate


#: name -> (how to break the rig, what the message must contain after the file name).
CASES = {
    "fapu is a list": (_set(("fapu",), [6.3, 0.9, 4.9, 2.1, 5.0, 1e-5]),
                       "fapu must be an object, got [6.3"),
    "fdp is a list": (_set(("fdp",), [{"vertex": 1, "position": [0, 0, 0]}]),
                      "fdp must be an object, got [{"),
    "mesh is a string": (_set(("mesh",), "astronaut_face.obj"),
                         'mesh must be an object, got "astronaut_face.obj"'),
    "mesh has no vertex count": (_delete(("mesh", "vertices")), "mesh has no 'vertices'"),
    "frame axis zero": (_set(("frame", "y"), [0, 0, 0]),
                        "frame.y must be a unit vector, got [0, 0, 0]"),
    "frame axes not orthogonal": (_set(("frame", "y"), [1.0, 0.0, 0.0]),
                                  "frame.x, frame.y, frame.z must be orthogonal"),
    "radians_per_unit a string": (_set(("rotations", "3", "radians_per_unit"), "1e-5"),
                                  'rotations["3"].radians_per_unit must be a finite number > 0, '
                                  'got "1e-5"'),
    "ES0 infinite": (_set(("fapu", "ES0"), math.inf),
                     "fapu.ES0 must be a finite number > 0, got Infinity"),
    "MNS0 negative": (_set(("fapu", "MNS0"), -1.5),
                      "fapu.MNS0 must be a finite number > 0, got -1.5"),
    "FAPU true": (_set(("fapu", "MW0"), True), "fapu.MW0 must be a finite number > 0, got true"),
    "version true": (_set(("version",), True), "rig version true is not supported"),
    "vertex id true": (_set(("fdp", "2.1", "vertex"), True),
                       'fdp["2.1"].vertex must be an integer vertex id in 0..2120, got true'),
    "vertex id float": (_set(("fdp", "2.1", "vertex"), 12.0),
                        'fdp["2.1"].vertex must be an integer vertex id in 0..2120, got 12.0'),
    "vertex id past the end": (_set(("fdp", "2.1", "vertex"), N),
                               'fdp["2.1"].vertex must be an integer vertex id in 0..2120, '
                               "got 2121"),
    "NaN in an FDP position": (_set(("fdp", "2.1", "position", 1), math.nan),
                               'fdp["2.1"].position[1] must be a finite number, got NaN'),
    "unknown FDP": (_set(("fdp", "99.1"), {"vertex": 1, "position": [0, 0, 0]}),
                    'fdp: key "99.1" must be an MPEG-4 feature point id'),
    "NaN in a motion row": (_set(("facedeftables", "4", "motion", 5, 2), math.nan),
                            'facedeftables["4"].motion[5][2] must be a finite number, got NaN'),
    "true in a motion row": (_set(("facedeftables", "4", "motion", 7, 0), True),
                             'facedeftables["4"].motion[7][0] must be a finite number, got true'),
    "table vertex out of range": (_set(("facedeftables", "4", "vertices", 3), 99999),
                                  'facedeftables["4"].vertices[3] must be an integer vertex id '
                                  "in 0..2120, got 99999"),
    "region vertex negative": (_set(("regions", "2.2", "vertices", 0), -1),
                               'regions["2.2"].vertices[0] must be an integer vertex id in '
                               "0..2120, got -1"),
    "region weight above 1": (_set(("regions", "2.2", "weights", 2), 7.0),
                              'regions["2.2"].weights[2] must be a finite number in [0, 1], '
                              "got 7.0"),
    "rotation vertex float": (_set(("rotations", "48", "vertices", 1), 3.0),
                              'rotations["48"].vertices[1] must be an integer vertex id in '
                              "0..2120, got 3.0"),
    "motion shorter than vertices": (_shorten(("facedeftables", "4", "motion")),
                                     'facedeftables["4"].motion has'),
    "weights shorter than vertices": (_shorten(("rotations", "48", "weights")),
                                      'rotations["48"].weights has'),
    "region distances shorter": (_shorten(("regions", "2.2", "distances")),
                                 'regions["2.2"].distances has'),
    "unknown FAPU of a table": (_set(("facedeftables", "4", "unit"), "XX"),
                                'facedeftables["4"].unit must be one of ES, IRISD'),
    "interval border zero": (_set(("facedeftables", "31", "interval_border"), 0),
                             'facedeftables["31"].interval_border must be a finite number > 0, '
                             "got 0"),
    "interval above without its border": (_delete(("facedeftables", "31", "interval_border")),
                                          'facedeftables["31"].motion_above and interval_border '
                                          "must come together"),
    "FAP key out of range": (_set(("facedeftables", "99"), {"unit": "MNS", "vertices": [],
                                                            "motion": []}),
                             'facedeftables: key "99" must be a FAP number 3..68'),
}


def _bad_rig(rig: dict, case: str) -> dict:
    bad = copy.deepcopy(rig)
    CASES[case][0](bad)
    return bad


def _write(folder: Path, rig: dict, name: str = "face.rig.json") -> Path:
    path = folder / name
    path.write_text(json.dumps(rig, indent=1), encoding="utf-8")  # NaN/Infinity as Python writes
    return path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _copy_face(folder: Path, text: str | None = None) -> Path:
    """The bundled face (with its material and texture) in ``folder``, its OBJ text replaced."""
    for source in FIXTURE_FACE.parent.glob(FIXTURE_FACE.stem + ".*"):
        (folder / source.name).write_bytes(source.read_bytes())
    obj = folder / FIXTURE_FACE.name
    if text is not None:
        obj.write_text(text)
    return obj


def _permuted_obj() -> str:
    """The face with its ``v`` lines shuffled and the ``f`` lines renumbered to match: the same
    surface and vertex count, other vertex ids (another topology in file ids)."""
    lines = FIXTURE_FACE.read_text().splitlines()
    v_rows = [k for k, line in enumerate(lines) if line.startswith("v ")]
    perm = np.random.default_rng(10).permutation(len(v_rows))  # new line j = old vertex perm[j]
    new_id = np.empty_like(perm)
    new_id[perm] = np.arange(len(perm))
    out = list(lines)
    for j, k in enumerate(v_rows):
        out[k] = lines[v_rows[perm[j]]]
    for k, line in enumerate(lines):
        if line.startswith("f "):
            corners = []
            for token in line.split()[1:]:
                v, *rest = token.split("/")
                corners.append("/".join([str(new_id[int(v) - 1] + 1), *rest]))
            out[k] = "f " + " ".join(corners)
    return "\n".join(out) + "\n"


def _moved_obj() -> str:
    """The face 8 % wider: same faces and vertex ids, other positions (a new appearance)."""
    out = []
    for line in FIXTURE_FACE.read_text().splitlines():
        if line.startswith("v "):
            x, *rest = line.split()[1:]
            line = " ".join(["v", repr(1.08 * float(x)), *rest])
        out.append(line)
    return "\n".join(out) + "\n"


def run_cli(*args: str) -> tuple[int, str, str]:
    done = subprocess.run([sys.executable, "-m", "autofdp", *args], capture_output=True,
                          text=True, timeout=300)
    return done.returncode, done.stdout, done.stderr


def _one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


def _animate_cli(mesh: Path, rig: Path, *extra: str) -> tuple[int, str, str]:
    return run_cli("animate", str(mesh), str(rig), str(DEMO_FAP), "-o",
                   str(rig.parent / "out.mp4"), *extra)


# ----------------------------------------------------------------------------------------------
# The Python API


@pytest.mark.parametrize("case", CASES)
def test_read_rig_names_file_and_json_path(tmp_path: Path, rig: dict, case: str) -> None:
    path = _write(tmp_path, _bad_rig(rig, case))
    with pytest.raises(RigError) as caught:
        read_rig(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ")
    assert CASES[case][1] in message
    assert "\n" not in message


def test_the_real_rig_is_valid(tmp_path: Path, rig: dict) -> None:
    assert read_rig(_write(tmp_path, rig)) == rig


def test_the_rig_records_the_topology(rig: dict) -> None:
    faces = load_mesh(FIXTURE_FACE).faces  # file-order triangles, file vertex ids
    assert rig["mesh"]["topology"] == autofdp.io.rigfile.topology_sha256(faces)
    assert autofdp.io.rigfile.topology_sha256(faces[::-1]) != rig["mesh"]["topology"]


@pytest.mark.parametrize("case", ["fapu is a list", "radians_per_unit a string", "ES0 infinite",
                                  "vertex id float", "NaN in a motion row",
                                  "weights shorter than vertices", "frame axis zero"])
def test_animate_refuses_a_bad_rig_dict(tmp_path: Path, rig: dict, case: str) -> None:
    mesh = load_mesh(FIXTURE_FACE)
    sheet = tmp_path / "sheet.png"
    with pytest.raises(RigError, match="^rig: ") as caught:
        animate(mesh, _bad_rig(rig, case), read_fap(DEMO_FAP), sheet=sheet)
    assert CASES[case][1] in str(caught.value)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["face.rig.json", Path("face.rig.json"), [1, 2], None])
def test_animate_refuses_a_rig_that_is_not_a_dict(value) -> None:
    with pytest.raises(RigError, match="a rig is a JSON object"):
        animate(load_mesh(FIXTURE_FACE), value, read_fap(DEMO_FAP), sheet="unused.png")


def test_write_rig_refuses_bad_values_and_writes_nothing(tmp_path: Path, rig: dict) -> None:
    target = tmp_path / "face.rig.json"
    with pytest.raises(RigError, match=r"fapu\.ES0"):
        write_rig(_bad_rig(rig, "ES0 infinite"), target)
    unreadable = copy.deepcopy(rig)
    unreadable["labelling"]["seconds"]["total"] = math.nan  # not checked, but not valid JSON
    with pytest.raises(RigError, match="cannot be written as JSON"):
        write_rig(unreadable, target)
    assert list(tmp_path.iterdir()) == []


def test_other_topology_is_refused(tmp_path: Path, rig: dict) -> None:
    path = _write(tmp_path, rig)
    mesh = load_mesh(_copy_face(tmp_path, _permuted_obj()))
    assert len(mesh.vertices) == N  # the count alone would accept it
    with pytest.raises(RigError, match="other faces or another vertex order") as caught:
        autofdp.io.rigfile.check_mesh_matches(read_rig(path), mesh, str(path))
    assert str(caught.value).startswith(f"{path}: ") and "autofdp label" in str(caught.value)
    with pytest.raises(RigError, match="another vertex order"):
        animate(mesh, rig, read_fap(DEMO_FAP), sheet=tmp_path / "sheet.png")


def test_moved_vertices_run_with_one_warning(tmp_path: Path, rig: dict, caplog) -> None:
    mesh = load_mesh(_copy_face(tmp_path, _moved_obj()))
    caplog.set_level(logging.WARNING, logger="autofdp.io.rigfile")
    autofdp.io.rigfile.check_mesh_matches(rig, mesh, "face.rig.json")
    autofdp.io.rigfile.check_mesh_matches(rig, mesh, "rig")  # the CLI's load, then animate(): one
    assert [r.getMessage() for r in caplog.records] == [
        f"face.rig.json: {mesh.path} is not the file this rig was labelled from: same faces and "
        "vertex ids, other positions; animating it with the FAPU and regions measured on the "
        f"labelled shape (relabel it with `autofdp label {mesh.path}` if its proportions changed)"
    ]


def test_a_rig_from_before_the_topology_hash(tmp_path: Path, rig: dict, caplog) -> None:
    old = copy.deepcopy(rig)
    del old["mesh"]["topology"]
    caplog.set_level(logging.WARNING, logger="autofdp.io.rigfile")
    check = autofdp.io.rigfile.check_mesh_matches
    check(old, load_mesh(FIXTURE_FACE), "old.rig.json")  # the same file: silent
    assert caplog.records == []
    check(old, load_mesh(_copy_face(tmp_path, _moved_obj())), "old.rig.json")
    assert len(caplog.records) == 1 and "predates the topology check" in caplog.records[0].msg


def test_another_vertex_count_says_both_counts(tmp_path: Path, rig: dict) -> None:
    other = copy.deepcopy(rig)
    other["mesh"]["vertices"] = 5000
    other["mesh"]["sha256"] = "0" * 64
    with pytest.raises(RigError, match=f"a mesh of 5000 vertices, .* has {N}; relabel"):
        autofdp.io.rigfile.check_mesh_matches(other, load_mesh(FIXTURE_FACE), "face.rig.json")


# ----------------------------------------------------------------------------------------------
# The command line: one line, exit 2, nothing written, inputs untouched


def _cli_refuses(folder: Path, rig_text: str | None, obj_text: str | None, rig: dict, *,
                 in_process=None) -> tuple[int, str, dict, dict, Path]:
    """Run ``autofdp animate`` on a copy of the face and a rig: exit code, stderr, the folder's
    files (name -> sha256) before and after, the rig's path."""
    folder.mkdir()
    mesh = _copy_face(folder, obj_text)
    rig_path = folder / "face.rig.json"
    rig_path.write_text(rig_text if rig_text is not None else json.dumps(rig), encoding="utf-8")
    before = {p.name: _sha(p) for p in folder.iterdir()}
    if in_process is None:
        code, _, stderr = _animate_cli(mesh, rig_path)
    else:  # the same main() as the console script, without a new interpreter's 1 s start-up
        code = main(["animate", str(mesh), str(rig_path), str(DEMO_FAP), "-o",
                     str(folder / "out.mp4")])
        stderr = in_process.readouterr().err
    after = {p.name: _sha(p) for p in folder.iterdir()}
    return code, stderr, before, after, rig_path


def _assert_refused(case: str, result) -> None:
    code, stderr, before, after, rig_path = result
    line = _one_line(stderr)
    assert code == 2, (case, stderr)
    assert line.startswith(f"autofdp: RigError: {rig_path}: "), (case, line)
    assert CASES[case][1] in line, (case, line)
    assert after == before, case  # no out.mp4, no sheet, inputs byte-identical


@pytest.mark.parametrize("case", CASES)
def test_cli_refuses_each_bad_rig(tmp_path: Path, rig: dict, case: str, capsys) -> None:
    text = json.dumps(_bad_rig(rig, case), indent=1)
    _assert_refused(case, _cli_refuses(tmp_path / "c", text, None, rig, in_process=capsys))


def test_console_script_refuses_bad_rigs(tmp_path: Path, rig: dict) -> None:
    """A few of the cases in a real process (stderr as the user sees it, no traceback)."""
    cases = ["ES0 infinite", "vertex id true", "frame axis zero", "mesh is a string"]

    def one(k: int):
        text = json.dumps(_bad_rig(rig, cases[k]), indent=1)
        return _cli_refuses(tmp_path / f"case{k}", text, None, rig)

    with ThreadPoolExecutor(max_workers=2) as pool:
        for case, result in zip(cases, pool.map(one, range(len(cases))), strict=True):
            _assert_refused(case, result)


def test_cli_refuses_a_permuted_mesh(tmp_path: Path, rig: dict) -> None:
    code, stderr, before, after, rig_path = _cli_refuses(tmp_path / "p", None, _permuted_obj(),
                                                         rig)
    line = _one_line(stderr)
    assert code == 2
    assert line.startswith(f"autofdp: RigError: {rig_path}: the rig is for another mesh")
    assert "autofdp label" in line
    assert after == before


def test_cli_animates_moved_vertices_with_one_warning(tmp_path: Path, rig: dict) -> None:
    mesh = _copy_face(tmp_path, _moved_obj())
    rig_path = _write(tmp_path, rig)
    inputs = {p: _sha(p) for p in (mesh, rig_path)}
    code, _, stderr = _animate_cli(mesh, rig_path, "-q")
    line = _one_line(stderr)
    assert code == 0
    assert line.startswith(f"autofdp.io.rigfile: {rig_path}: {mesh} is not the file this rig was "
                           "labelled from: same faces and vertex ids")
    assert (tmp_path / "out.mp4").stat().st_size > 0
    assert {p: _sha(p) for p in inputs} == inputs
