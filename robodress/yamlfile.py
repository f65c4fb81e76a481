"""Reading the YAML files a user writes (tasks, hardware configs, calibrations), strictly.

PyYAML lets a repeated key silently win and fails deep inside a codec on a file that
is not UTF-8 text. :func:`read_yaml` refuses both in one :class:`ConfigError` that
names the file and, for a repeated key, the field: ``task.yaml: scene: key given twice
(lines 3 and 9)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from robodress.errors import ConfigError


def _field(path: list[str | int]) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _repeated_key(
    node: yaml.Node, at: list[str | int], seen_nodes: set[int] | None = None
) -> tuple[str, int, int] | None:
    """The first key given twice in one mapping under ``node``: (field, first line, line)."""
    seen_nodes = set() if seen_nodes is None else seen_nodes
    if id(node) in seen_nodes:  # an alias of a node already checked (or a recursive one)
        return None
    seen_nodes.add(id(node))
    if isinstance(node, yaml.MappingNode):
        seen: dict[str, int] = {}
        for key, value in node.value:
            if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                line = key.start_mark.line + 1
                if key.value in seen:
                    return _field([*at, key.value]), seen[key.value], line
                seen[key.value] = line
                found = _repeated_key(value, [*at, key.value], seen_nodes)
            else:
                found = _repeated_key(value, at, seen_nodes)
            if found:
                return found
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            found = _repeated_key(item, [*at, i], seen_nodes)
            if found:
                return found
    return None


def read_text(path: str | Path, what: str) -> str:
    """The UTF-8 text of ``path``, a ``what`` file (ConfigError if missing or not text)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(path, None, f"no such {what} file")
    data = path.read_bytes()
    if b"\0" in data:
        raise ConfigError(path, None, f"not a text file (a {what} file is YAML text)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(
            path, None, f"not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line})"
        ) from None


def read_yaml(path: str | Path, what: str) -> Any:
    """The YAML document in ``path``, a ``what`` file.

    Raises:
        ConfigError: The file is missing, not UTF-8 text, not valid YAML, or repeats a key
            in one mapping (the message names the field and both lines).
    """
    path = Path(path)
    text = read_text(path, what)
    try:
        loader = yaml.SafeLoader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            repeated = _repeated_key(node, [])
            if repeated:
                field, first, line = repeated
                raise ConfigError(path, field, f"key given twice (lines {first} and {line})")
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise ConfigError(path, None, f"not valid YAML: {' '.join(str(exc).split())}") from None
