"""Strict YAML reading: a key given twice and text that is not UTF-8 are refused in one line."""

import pytest

from robodress.errors import ConfigError
from robodress.yamlfile import read_yaml


def write(tmp_path, text: str | bytes):
    path = tmp_path / "f.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a: 1\nb: 2\na: 3\n", "f.yaml: a: key given twice (lines 1 and 3)"),
        ("x:\n  - {t: 1, step: 1}\n  - {t: 2, step: 1, step: 2}\n", "f.yaml: x[1].step: key"),
        ("p:\n  q: {j: 1}\n  q: {j: 2}\n", "f.yaml: p.q: key given twice (lines 2 and 3)"),
        (b"a: caf\xe9\n", "f.yaml: not UTF-8 text (byte 0xe9 on line 1)"),
        (b"a: 1\n\x00\x01", "f.yaml: not a text file"),
        ("a: [1\nb: 2\n", "f.yaml: not valid YAML:"),
        ("a: 1\n---\nb: 2\n", "f.yaml: not valid YAML:"),
    ],
)
def test_refused(tmp_path, text, message):
    with pytest.raises(ConfigError) as err:
        read_yaml(write(tmp_path, text), "test")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_accepted(tmp_path):
    text = "base: &b {x: 1, y: 2}\nc:\n  <<: *b\n  x: 3\nd: [*b, *b]\nname: café\n"
    data = read_yaml(write(tmp_path, text), "test")
    assert data["c"] == {"x": 3, "y": 2} and data["d"] == [{"x": 1, "y": 2}] * 2
    assert data["name"] == "café"
    assert read_yaml(write(tmp_path, ""), "test") is None
    with pytest.raises(ConfigError, match="no such test file"):
        read_yaml(tmp_path / "missing.yaml", "test")
