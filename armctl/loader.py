"""One loader for every file armctl reads: configs, problem files, A2 scenes, calibrations, logs.

Why one: each reader used to open, decode and parse on its own, so a non-UTF-8 config was a
traceback in one place and a one-liner in another, `tolerance: 1e-4` a number in configs and a
string in problem files, and `solve /dev/zero` read until the kernel killed it. Here, in order:

1. bytes, at most a size limit (read one byte past it, never the whole file, so a device or a
   huge file costs nothing);
2. text: UTF-8 (a BOM is dropped); NUL bytes mean binary; any failure is one line with the byte
   offset;
3. the format: YAML 1.2 core-schema scalars (`1e-4`, `1e308`, `0x1F` are numbers; `yes`, `on`,
   `2024-01-01` and `1:20` stay strings as in YAML 1.2, not YAML 1.1's booleans, dates and
   base-60 integers), duplicate keys rejected with their line, aliases that would expand past a
   bound (a "billion laughs" file) rejected; JSON likewise; cycle logs as JSON lines or CSV.

Every failure is a `ConfigError` (exit 2) whose message starts with the file; callers add keys.
The formats themselves are documented in docs/reference.md.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

from armctl.errors import ConfigError

# A problem file, arm config or calibration is a few kB; 4 MiB is far past any real one and still
# parses in well under a second. A cycle log at 100 Hz grows ~50 kB/s: 256 MiB is over an hour.
MAX_DOCUMENT_BYTES = 4 * 1024 * 1024
MAX_LOG_BYTES = 256 * 1024 * 1024
# YAML aliases share nodes; a document whose tree, aliases expanded, has more values than this is
# an alias bomb, not an arm (every later walk, even an error message's repr, would be expanded).
MAX_EXPANDED_NODES = 100_000


def _size(n: int) -> str:
    return f"{n // (1024 * 1024)} MiB" if n >= 1024 * 1024 else f"{n} bytes"


def read_bytes(path: str | os.PathLike[str], *, limit: int = MAX_DOCUMENT_BYTES,
               what: str = "a file") -> bytes:
    """At most ``limit`` bytes of ``path``, or a one-line ConfigError (missing, a directory,
    unreadable, too large). ``what`` names the kind of file, with its article ("an arm config")."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            data = fh.read(limit + 1)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file; give the path of {what}") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory; give the path of {what}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read it ({exc.strerror or type(exc).__name__})") from None
    if len(data) > limit:
        raise ConfigError(f"{p}: larger than {_size(limit)}; that is not {what}")
    return data


def read_text(path: str | os.PathLike[str], *, limit: int = MAX_DOCUMENT_BYTES,
              what: str = "a file") -> str:
    """The file as text: UTF-8 (with or without a BOM), no NUL bytes, at most ``limit`` bytes."""
    data = read_bytes(path, limit=limit, what=what)
    nul = data.find(b"\0")
    if nul >= 0:
        raise ConfigError(f"{path}: binary data (a NUL byte at offset {nul}); {what} is text")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                          f"{exc.start}); save it as UTF-8") from None


# --- YAML -------------------------------------------------------------------------------------

_YAML_TAG = "tag:yaml.org,2002:"
# YAML 1.2 core schema (yaml.org/spec/1.2.2, 10.3.2): the only implicit scalar types.
_CORE = (
    ("null", r"^(?:~|null|Null|NULL|)$", list("~nN") + [""]),
    ("bool", r"^(?:true|True|TRUE|false|False|FALSE)$", list("tTfF")),
    ("int", r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$", list("-+0123456789")),
    ("float", r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
              r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$", list("-+0123456789.")),
)


class Yaml12Loader(yaml.SafeLoader):
    """PyYAML's SafeLoader with YAML 1.2 core-schema scalars and duplicate keys rejected.

    PyYAML implements YAML 1.1, where `1e-4` is a string (its float needs a dot), `on`/`no` are
    booleans and `1:20` is 80; configs for physical units are written as YAML 1.2 reads them.
    """

    yaml_implicit_resolvers: dict = {}
    expanded_limit = MAX_EXPANDED_NODES

    def get_single_data(self) -> Any:
        node = self.get_single_node()
        if node is None:
            return None
        if _expanded_size(node, {}, self.expanded_limit) > self.expanded_limit:
            raise yaml.YAMLError(f"aliases expand it past {self.expanded_limit:,} values")
        return self.construct_document(node)

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == _YAML_TAG + "merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, "a key must be a plain value, not a list or mapping",
                    key_node.start_mark) from None
            if first is not None:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} appears twice (first on line {first}); "
                    "keep one", key_node.start_mark)
            seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        text = str(self.construct_scalar(node))
        if text.startswith("0o"):
            return int(text[2:], 8)
        if text.startswith("0x"):
            return int(text[2:], 16)
        return int(text, 10)


for _name, _pattern, _first in _CORE:
    Yaml12Loader.add_implicit_resolver(_YAML_TAG + _name, re.compile(_pattern), _first)
Yaml12Loader.add_implicit_resolver(_YAML_TAG + "merge", re.compile(r"^(?:<<)$"), ["<"])
Yaml12Loader.add_constructor(_YAML_TAG + "int", Yaml12Loader.construct_yaml_int)
Yaml12Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                             Yaml12Loader.construct_yaml_map)


def _expanded_size(node: yaml.Node, memo: dict[int, int], limit: int) -> int:
    """How many nodes the tree has with every alias expanded (memoised: linear in the file)."""
    known = memo.get(id(node))
    if known is not None:
        return known
    memo[id(node)] = limit + 1  # a recursive alias (`&a [*a]`) counts as too large
    total = 1
    if isinstance(node, yaml.SequenceNode):
        total += sum(_expanded_size(child, memo, limit) for child in node.value)
    elif isinstance(node, yaml.MappingNode):
        total += sum(_expanded_size(k, memo, limit) + _expanded_size(v, memo, limit)
                     for k, v in node.value)
    memo[id(node)] = min(total, limit + 1)
    return memo[id(node)]


def parse_yaml(text: str, where: str) -> Any:
    """YAML text -> plain Python data; errors as one line with the line number."""
    try:
        return yaml.load(text, Loader=Yaml12Loader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.reader.ReaderError as exc:  # a control character YAML does not allow
        line = text.count("\n", 0, exc.position) + 1
        raise ConfigError(f"{where}: not valid YAML (line {line}: character "
                          f"{exc.character!r} is not allowed in YAML text)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).strip() or "syntax error"
        line = f"line {mark.line + 1}: " if mark is not None else ""
        problem = " ".join(str(problem).split())  # always one line
        raise ConfigError(f"{where}: not valid YAML ({line}{problem})") from None
    except RecursionError:
        raise ConfigError(f"{where}: not valid YAML (nested too deeply)") from None


# --- JSON -------------------------------------------------------------------------------------

def _unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


class _DuplicateKey(ValueError):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _line_of_duplicate(text: str, key: str) -> int | None:
    """The line of the second ``"key":`` when the key occurs exactly twice in the text (json's
    hook gets no positions; with more occurrences the line would be a guess, so none)."""
    hits = [m.start() for m in re.finditer(re.escape(json.dumps(key)) + r"\s*:", text)]
    return text.count("\n", 0, hits[1]) + 1 if len(hits) == 2 else None


def parse_json(text: str, where: str) -> Any:
    """JSON text -> plain Python data; duplicate keys rejected; errors as one line."""
    try:
        return json.loads(text, object_pairs_hook=_unique_pairs)
    except _DuplicateKey as exc:
        line = _line_of_duplicate(text, exc.key)
        at = f"line {line}: " if line is not None else ""
        raise ConfigError(f"{where}: not valid JSON ({at}key {exc.key!r} appears twice in one "
                          "object; keep one)") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except RecursionError:
        raise ConfigError(f"{where}: not valid JSON (nested too deeply)") from None


def load_yaml(path: str | os.PathLike[str], *, what: str = "a YAML file") -> Any:
    """A YAML file (None when it holds nothing)."""
    return parse_yaml(read_text(path, what=what), str(path))


def load_document(path: str | os.PathLike[str], *, what: str = "a problem file") -> Any:
    """A `.json` file as JSON, anything else as YAML (YAML 1.2 reads JSON too)."""
    text = read_text(path, what=what)
    if Path(path).suffix.lower() == ".json":
        return parse_json(text, str(path)) if text.strip() else None
    return parse_yaml(text, str(path))


# --- cycle logs --------------------------------------------------------------------------------

def _csv_value(text: str) -> Any:
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _column(name: str) -> tuple[str, list[int]]:
    """``target_0_1`` -> (``target``, [0, 1]): how `CycleLog` spreads lists over columns."""
    indices: list[int] = []
    while True:
        head, sep, tail = name.rpartition("_")
        if not (sep and head and tail.isdigit()):
            return name, indices
        indices.insert(0, int(tail))
        name = head


def _as_lists(tree: Any) -> Any:
    if isinstance(tree, dict):
        return [_as_lists(tree[i]) for i in sorted(tree)]
    return tree


def _unflatten(row: dict[str, str]) -> dict[str, Any]:
    """A CSV row of `CycleLog` back into its record: ``present_0, present_1`` -> ``present``,
    the ``note`` column (JSON: events, refusals, reasons) merged back in."""
    record: dict[str, Any] = {}
    nested: dict[str, dict] = {}
    for column, text in row.items():
        if column is None or column == "note" or text is None:
            continue
        name, indices = _column(column)
        if not indices:
            record[name] = _csv_value(text)
            continue
        node = nested.setdefault(name, {})
        for i in indices[:-1]:
            node = node.setdefault(i, {})
        node[indices[-1]] = _csv_value(text)
    for name, tree in nested.items():
        record[name] = _as_lists(tree)
    note = row.get("note") or ""
    if note:
        try:
            extra = json.loads(note)
        except json.JSONDecodeError:
            extra = None
        if isinstance(extra, dict):
            if "event" in extra:  # an event row: the note is the whole record
                return {"t": record.get("t"), **extra}
            record.update(extra)
    return record


def load_log(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The records of a cycle log armctl wrote (JSON lines, or CSV for a `.csv` path), oldest
    first. A torn last line (a crash mid-write) is dropped; an empty log, or one that is not a
    log, is one line naming the file and what it holds."""
    where = str(path)
    text = read_text(path, limit=MAX_LOG_BYTES, what="a cycle log")
    if not text.strip():
        raise ConfigError(f"{where}: the log is empty (no cycle was written; did the run start?)")
    if Path(path).suffix.lower() == ".csv":
        return list(_csv_records(text, where))
    lines = text.splitlines()
    records: list[dict[str, Any]] = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except (json.JSONDecodeError, RecursionError):
            if number == len(lines) and not text.endswith("\n"):
                break  # torn last line: the process died while writing it
            raise ConfigError(f"{where}: line {number} is not a JSON record; a cycle log has one "
                              "JSON object per line") from None
        if not isinstance(record, dict):
            raise ConfigError(f"{where}: line {number} is not a JSON object; a cycle log has one "
                              "JSON object per line")
        records.append(record)
    return records


def _csv_records(text: str, where: str) -> Iterator[dict[str, Any]]:
    torn = not text.endswith("\n")
    lines = text.splitlines(keepends=True)
    if torn:
        lines = lines[:-1]
    reader = csv.DictReader(io.StringIO("".join(lines)))
    try:
        header = reader.fieldnames or []
        if "t" not in header:
            raise ConfigError(f"{where}: no 't' column; not a cycle log armctl wrote")
        for row in reader:
            yield _unflatten(row)
    except csv.Error as exc:
        raise ConfigError(f"{where}: not valid CSV (line {reader.line_num}: {exc})") from None
