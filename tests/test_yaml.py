"""The project's one YAML reader, and every document kind that uses it.

Each hostile document (alias bomb, duplicate key, Latin-1 byte, 5000 nested
brackets, .nan) must give the document's own error class of the project's
hierarchy, quickly, with a short message naming the source and the line.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from ehd_pipeline._yaml import MAX_DEPTH, read_yaml
from ehd_pipeline.errors import ConfigError, EhdError, FormatError, SceneError

REPO = Path(__file__).resolve().parents[1]

BOMB = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi")
)


def test_alias_bomb_is_refused_at_once():
    t0 = time.process_time()
    with pytest.raises(ConfigError, match=r"line 2.*alias \*a is not allowed") as err:
        read_yaml(BOMB)
    assert time.process_time() - t0 < 1.0
    assert len(str(err.value)) < 300 and "lol, lol" not in str(err.value)


def test_duplicate_key_names_both_lines():
    with pytest.raises(ConfigError, match=r"line 3.*duplicate key 'radius' \(first on line 1\)"):
        read_yaml("radius: 5e-6\nfluid: water\nradius: 1.0\n")
    with pytest.raises(ConfigError, match="duplicate key 'x'"):
        read_yaml("outer: {x: 1, x: 2}\n")


def test_latin1_byte_is_named():
    with pytest.raises(
        ConfigError,
        match=r"byte 0xe9 \(Latin-1 'é'\) at line 2, column 11 is "
        r"not UTF-8",
    ):
        read_yaml("a: 1\nfluid: caf\xe9\n".encode("latin-1"))


@pytest.mark.parametrize(
    "doc",
    [
        "[" * 5000 + "]" * 5000,
        "{a: " * 5000 + "}" * 5000,
        "".join("  " * i + "k:\n" for i in range(MAX_DEPTH + 5)),
    ],
)
def test_deep_nesting_is_refused(doc):
    t0 = time.process_time()
    with pytest.raises(ConfigError, match=f"deeper than {MAX_DEPTH}"):
        read_yaml(doc)
    assert time.process_time() - t0 < 1.0


def test_brackets_inside_strings_do_not_count():
    doc = "a: '" + "[" * 200 + '\'\nb: "{{{"  # [[[[\nc: [[1, 2]]\n'
    assert read_yaml(doc) == {"a": "[" * 200, "b": "{{{", "c": [[1, 2]]}


def test_numbers_nan_and_python_tags():
    assert read_yaml("a: 1e-6\nb: 1.0e6\nc: 5\nd: .5\n") == {"a": 1e-6, "b": 1e6, "c": 5, "d": 0.5}
    assert read_yaml("a: .nan\n")["a"] != read_yaml("a: .nan\n")["a"]  # allowed by default
    for text in ("a: .nan\n", "a: [1, -.inf]\n", "a: {b: .Inf}\n"):
        with pytest.raises(ConfigError, match="not a finite number"):
            read_yaml(text, finite=True)
    with pytest.raises(ConfigError, match="not valid YAML"):
        read_yaml("a: !!python/object/apply:os.system ['true']\n")


def test_error_class_is_the_callers():
    with pytest.raises(SceneError):
        read_yaml("a: *x\n", error=SceneError)
    with pytest.raises(FormatError):
        read_yaml(b"\xff", error=FormatError)


# -- every document kind -----------------------------------------------------
HOSTILE = {
    "bomb": BOMB.encode(),
    "dup": b"a: 1\na: 2\n",
    "latin1": "a: caf\xe9\n".encode("latin-1"),
    "deep": b"[" * 5000 + b"]" * 5000,
}


def _experiment(tmp_path, body: bytes) -> Path:
    folder = tmp_path / "exp"
    folder.mkdir(exist_ok=True)
    (folder / "experiment.yaml").write_bytes(body)
    return folder


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_every_reader_refuses_hostile_yaml(tmp_path, kind):
    from ehd_pipeline._commands.fit import _read_config
    from ehd_pipeline.feco.images import read_sidecar
    from ehd_pipeline.solver.scene import load_scene
    from ehd_pipeline.workflow.experiment import load_experiment

    body = HOSTILE[kind]
    p = tmp_path / "doc.yaml"
    p.write_bytes(body)
    readers = [
        (lambda: load_experiment(_experiment(tmp_path, body)), ConfigError),
        (lambda: _read_config(p), ConfigError),
        (lambda: load_scene(p), SceneError),
        (lambda: read_sidecar(p), ConfigError),
    ]
    for read, cls in readers:
        t0 = time.process_time()
        with pytest.raises(cls) as err:
            read()
        assert isinstance(err.value, EhdError)
        assert time.process_time() - t0 < 2.0
        assert len(str(err.value)) < 400


def test_experiment_nan_is_refused_by_key(tmp_path):
    from ehd_pipeline.workflow.experiment import load_experiment, validate_experiment

    src = (REPO / "raw_examples" / "afm_rigid_electrolyte" / "experiment.yaml").read_text()
    assert "viscosity:" in src
    folder = _experiment(tmp_path, src.replace("viscosity: 0.00089", "viscosity: .nan", 1).encode())
    with pytest.raises(ConfigError, match="not a finite number"):
        load_experiment(folder)
    # a mapping built in Python (fit --config merges) is checked too, naming the key
    with pytest.raises(ConfigError, match=r"fluid\.viscosity: nan is not a finite number"):
        validate_experiment(
            {
                "instrument": "afm",
                "fluid": {"viscosity": float("nan")},
                "runs": {"r": {"files": ["a.txt"]}},
            }
        )
