"""Reading untrusted input files: mission and figure YAML, plan JSON.

One reader for every file a user hands the CLI.  It never lets a file crash the
program or make it run away: every problem is an :class:`InputError` (one line:
the key path or ``<file>``/``<yaml>``/``<json>``, what was found, what is allowed),
which the callers turn into their own error types (``ScenarioError``,
``FigureSpecError``, ``PlanFormatError``).

The limits (:data:`MAX_YAML_BYTES` and the others below, documented in docs/scenario.md):

- **Size**: a mission or figure file is at most 1 MiB (a real one is about 2 KB); a plan
  file at most :data:`MAX_PLAN_BYTES` (512 MiB: a plan of N = 7200 slots with M = 16
  antennas, the largest N and M, is about 340 MB).  Only that many bytes are ever read.
- **Encoding**: UTF-8.  Any other byte sequence is reported with its line and column.
- **Nesting**: at most :data:`MAX_DEPTH` nested mappings/lists (a mission needs 5).
- **Aliases** (YAML ``&a`` / ``*a``) are allowed -- ``jack_end_m: *end`` is a fair use --
  but the document *after* expanding them has at most :data:`MAX_NODES` values (an alias
  counts its whole target at every use), so a "billion laughs" bomb stops at once; an
  alias inside its own anchor (a recursive structure) is an error.
- **Strings**: at most :data:`MAX_STRING_CHARS` characters; escapes that give a lone
  UTF-16 surrogate (``"\\ud800"``) are an error (a valid pair is joined into its character).
- **Numbers**: an integer beyond +-1e308 (no float holds it) is "out of range".
- **Duplicate keys** are an error naming the key path and both lines (YAML and JSON);
  a second ``uav:`` section no longer silently replaces the first.
- **YAML 1.2 core schema**, not PyYAML's YAML 1.1: only ``true``/``false`` (any case as
  ``True``/``TRUE``) are booleans -- ``yes``, ``no``, ``on``, ``off`` stay strings; ``1:00``
  (1.1 sexagesimal) is a string; ``0170`` is 170 (1.1 read it as octal 120), ``0o17`` and
  ``0x1f`` are octal and hex; ``1e3`` is a float; ``1_000`` is a string; no timestamps,
  no ``<<`` merge keys, no ``!!binary``/``!!set``/``!!omap``/``!!pairs``/``!!timestamp``
  (unknown tags are an error).  The shipped missions read the same under both.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import yaml
from yaml.composer import Composer
from yaml.constructor import BaseConstructor, ConstructorError
from yaml.nodes import MappingNode, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import BaseResolver
from yaml.scanner import Scanner

from .errors import A2GError

__all__ = ["InputError", "read_text", "parse_yaml", "yaml_error_where", "load_yaml", "parse_json", "MAX_YAML_BYTES", "MAX_PLAN_BYTES",
           "MAX_DEPTH", "MAX_NODES", "MAX_STRING_CHARS", "MAX_ABS_NUMBER"]

MAX_YAML_BYTES = 1 << 20  # 1 MiB: mission and figure files
MAX_PLAN_BYTES = 512 << 20  # 512 MiB: plan files (N = 7200 slots with M = 16 antennas write about 340 MB)
MAX_DEPTH = 32  # nested mappings/lists (a mission uses 5, a plan file 6)
MAX_NODES = 10_000  # values in a YAML document after expanding aliases (a mission has about 100)
MAX_STRING_CHARS = 10_000
MAX_ABS_NUMBER = 1e308  # integers beyond this have no float: out of range
_INT_LIMIT = 10**308
_SURROGATE = re.compile("[\ud800-\udfff]")


class InputError(A2GError, ValueError):
    """A file that cannot be read safely: ``path`` (key path, ``<file>``, ``<yaml>`` or ``<json>``),
    ``value`` (what was found) and ``allowed``, as in :class:`planner.errors.ScenarioError`."""

    def __init__(self, path: str, value, allowed: str):
        self.path, self.value, self.allowed = path, value, allowed
        super().__init__(f"{path}: got {value!r}; allowed: {allowed}")


# --- bytes -> text --------------------------------------------------------------------------------------
def read_text(path: str | Path, max_bytes: int = MAX_YAML_BYTES, what: str = "file") -> str:
    """The file as text: at most ``max_bytes`` bytes, UTF-8, newlines as ``Path.read_text`` gives them.

    OSError (missing, unreadable, a directory) propagates for the caller's own message."""
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except ValueError:  # an embedded NUL byte in the path
        raise InputError("<file>", str(path), "a file path without NUL characters") from None
    if len(data) > max_bytes:
        raise InputError("<file>", f"more than {_size(max_bytes)}", f"a {what} of at most {_size(max_bytes)}")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        col = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        raise InputError("<file>", f"byte 0x{data[e.start]:02x} at line {line}, column {col} (not UTF-8)",
                         "UTF-8 text") from None
    if "\r" in text:  # universal newlines, as Path.read_text
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text


def _size(n: int) -> str:
    return f"{n >> 20} MiB" if n % (1 << 20) == 0 else f"{n} bytes"


# --- YAML -------------------------------------------------------------------------------------------------
class _Resolver(BaseResolver):
    """The YAML 1.2 core schema's implicit types (https://yaml.org/spec/1.2.2/#1032-tag-resolution)."""


_Resolver.add_implicit_resolver("tag:yaml.org,2002:null", re.compile(r"^(?:~|null|Null|NULL|)$"), ["~", "n", "N", ""])
_Resolver.add_implicit_resolver("tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                                list("tTfF"))
_INT_RE = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_Resolver.add_implicit_resolver("tag:yaml.org,2002:int", _INT_RE, list("-+0123456789"))
_FLOAT_RE = re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
_Resolver.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_RE, list("-+0123456789."))


def _where(node) -> str:
    """The key path of a composed node (``uav.alice_end_m[1]``), or "" at the top."""
    parts = []
    while node is not None:
        parent, label = getattr(node, "_a2g_at", (None, None))
        if label is not None:
            parts.append(label)
        node = parent
    out = ""
    for p in reversed(parts):
        out += p if (p.startswith("[") or not out) else "." + p
    return out


def _line(node) -> int:
    return node.start_mark.line + 1


class _Constructor(BaseConstructor):
    """YAML 1.2 core types only; duplicate keys, long strings, lone surrogates and huge numbers refused."""

    yaml_constructors = {}

    def _fail(self, node, value, allowed):
        raise InputError(_where(node) or "<yaml>", value, allowed)

    def construct_null(self, node):
        self.construct_scalar(node)
        return None

    def construct_bool(self, node):
        v = self.construct_scalar(node)
        if v not in ("true", "True", "TRUE", "false", "False", "FALSE"):
            self._fail(node, f"!!bool {_cut(v)} at line {_line(node)}", "true or false")
        return v.lower() == "true"

    def construct_int(self, node):
        v = self.construct_scalar(node)
        if not _INT_RE.match(v):
            self._fail(node, f"!!int {_cut(v)} at line {_line(node)}", "an integer")
        digits = v.lstrip("+-")
        if digits.startswith(("0o", "0x")):
            n = int(digits[2:], 8 if digits[1] == "o" else 16) if len(digits) < 1100 else None
        else:
            n = int(digits) if len(digits.lstrip("0")) <= 309 else None
        if n is None or n > _INT_LIMIT:
            self._fail(node, f"an integer of {len(digits)} digits at line {_line(node)}",
                       "a number in [-1e308, 1e308] (it is out of range)")
        return -n if v.startswith("-") else n

    def construct_float(self, node):
        v = self.construct_scalar(node)
        if not _FLOAT_RE.match(v) and not _INT_RE.match(v):
            self._fail(node, f"!!float {_cut(v)} at line {_line(node)}", "a number")
        low = v.lower()
        if low.endswith(".inf"):
            return float("-inf") if low.startswith("-") else float("inf")
        if low == ".nan":
            return float("nan")
        if low.lstrip("+-").startswith(("0o", "0x")):
            return float(self.construct_int(node))
        return float(v)

    def construct_str(self, node):
        v = self.construct_scalar(node)
        if len(v) > MAX_STRING_CHARS:
            self._fail(node, f"a string of {len(v)} characters at line {_line(node)}",
                       f"at most {MAX_STRING_CHARS} characters")
        if _SURROGATE.search(v):
            try:  # a surrogate pair written as two escapes is one character
                v = v.encode("utf-16", "surrogatepass").decode("utf-16")
            except UnicodeDecodeError:
                self._fail(node, f"a lone UTF-16 surrogate escape at line {_line(node)}",
                           "valid Unicode characters")
        return v

    def construct_seq(self, node):
        data = []
        yield data
        data.extend(self.construct_sequence(node))

    def construct_map(self, node):
        data = {}
        yield data
        if not isinstance(node, MappingNode):  # pragma: no cover - the tag says map
            raise ConstructorError(None, None, f"expected a mapping node, but found {node.id}", node.start_mark)
        first = {}
        for key_node, value_node in node.value:
            key = self.construct_object(key_node)
            try:
                seen = first.get(key)
            except TypeError:
                raise ConstructorError("while constructing a mapping", node.start_mark, "found unhashable key",
                                       key_node.start_mark) from None
            if seen is not None:
                self._fail(key_node, f"a second value at line {_line(key_node)} (the first is at line {_line(seen)})",
                           "each key at most once in a mapping")
            first[key] = key_node
            data[key] = self.construct_object(value_node)


for _tag, _fn in (("null", _Constructor.construct_null), ("bool", _Constructor.construct_bool),
                  ("int", _Constructor.construct_int), ("float", _Constructor.construct_float),
                  ("str", _Constructor.construct_str), ("seq", _Constructor.construct_seq),
                  ("map", _Constructor.construct_map)):
    _Constructor.add_constructor(f"tag:yaml.org,2002:{_tag}", _fn)
_Constructor.add_constructor(None, yaml.constructor.SafeConstructor.construct_undefined)


class _Composer(Composer):
    """Counts nesting and the values of the expanded document while composing, and stops at the caps."""

    def compose_document(self):
        self._depth, self._total, self._count, self._labels = 0, 0, {}, []
        return super().compose_document()

    def compose_node(self, parent, index):
        # where the node is (for messages): the key or index it is under
        label = index.value if isinstance(index, ScalarNode) else f"[{index}]" if isinstance(index, int) else None
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            node = super().compose_node(parent, index)
            n = self._count.get(id(node))
            if n is None:
                raise InputError(self._here(label), f"an alias at line {mark.line + 1} inside its own anchor",
                                 "aliases of complete, earlier values (no recursive structures)")
            self._add(n, mark, label)
            if self._depth + node._a2g_depth > MAX_DEPTH:
                self._too_deep(mark, label)
            return node
        event = self.peek_event()
        nested = isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent))
        if nested:
            self._depth += 1
            if self._depth > MAX_DEPTH:
                self._too_deep(event.start_mark, label)
        self._add(1, event.start_mark, label)
        self._labels.append(label)
        node = super().compose_node(parent, index)
        self._labels.pop()
        if nested:
            self._depth -= 1
        if label is None and isinstance(parent, MappingNode) and isinstance(node, ScalarNode):
            label = node.value  # a key: its own text
        node._a2g_at = (parent, label)
        if isinstance(node, SequenceNode):
            children = node.value
        elif isinstance(node, MappingNode):
            children = [c for kv in node.value for c in kv]
        else:
            children = ()
        self._count[id(node)] = 1 + sum(self._count[id(c)] for c in children)
        node._a2g_depth = (1 + max((c._a2g_depth for c in children), default=0)) if nested else 0
        return node

    def _here(self, label) -> str:
        parts = [p for p in self._labels + [label] if p is not None]
        out = ""
        for p in parts:
            out += p if (p.startswith("[") or not out) else "." + p
        return out or "<yaml>"

    def _add(self, n: int, mark, label) -> None:
        self._total += n
        if self._total > MAX_NODES:
            raise InputError(self._here(label), f"more than {MAX_NODES} values by line {mark.line + 1} (aliases "
                             "expanded)", f"at most {MAX_NODES} values, an alias counting its whole value at every use")

    def _too_deep(self, mark, label) -> None:
        where = re.sub(r"(?:\[\d+\]){2,}", "[...]", self._here(label))  # ground.bob_m[...]
        raise InputError(where, f"nesting deeper than {MAX_DEPTH} levels at line {mark.line + 1}",
                         f"at most {MAX_DEPTH} nested mappings or lists")


class _Loader(Reader, Scanner, Parser, _Composer, _Constructor, _Resolver):
    def __init__(self, stream):
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        _Composer.__init__(self)
        _Constructor.__init__(self)
        _Resolver.__init__(self)


def parse_yaml(text: str):
    """One YAML document (YAML 1.2 core schema, the caps above) as Python data.

    Raises :class:`InputError`, or ``yaml.YAMLError`` for a syntax error (with ``problem_mark``)."""
    loader = _Loader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def yaml_error_where(e: yaml.YAMLError, text: str | None = None) -> str:
    """"line L, column C" of a YAML syntax error (a reader error gives a position, not a mark)."""
    mark = getattr(e, "problem_mark", None)
    if mark is not None:
        return f"line {mark.line + 1}, column {mark.column + 1}"
    pos = getattr(e, "position", None)
    if isinstance(pos, int) and text is not None:
        line = text.count("\n", 0, pos) + 1
        col = pos - (text.rfind("\n", 0, pos) + 1) + 1
        char = getattr(e, "character", None)
        what = f" (character U+{ord(char):04X} is not allowed)" if isinstance(char, str) and len(char) == 1 else ""
        return f"line {line}, column {col}{what}"
    return "somewhere"


def load_yaml(path: str | Path, max_bytes: int = MAX_YAML_BYTES, what: str = "YAML file"):
    """:func:`read_text` + :func:`parse_yaml`."""
    return parse_yaml(read_text(path, max_bytes, what))


# --- JSON -------------------------------------------------------------------------------------------------
def _json_int(s: str) -> int:
    digits = s.lstrip("-")
    n = int(digits) if len(digits.lstrip("0")) <= 309 else None
    if n is None or n > _INT_LIMIT:
        raise InputError("<json>", f"an integer of {len(digits)} digits",
                         "a number in [-1e308, 1e308] (it is out of range)")
    return -n if s.startswith("-") else n


def _repeated(pairs) -> str | None:
    seen = set()
    for k, _ in pairs:
        if k in seen:
            return k
        seen.add(k)
    return None


def parse_json(text: str):
    """A JSON document as Python data, with the caps above (``NaN``/``Infinity`` are read as Python's json
    reads them: the plan checks refuse non-finite data where it matters).

    Raises :class:`InputError`, or ``json.JSONDecodeError`` for a syntax error."""
    dup = []  # the first object (in parse order) with a repeated key, and that key

    def pairs_hook(pairs):
        d = dict(pairs)
        if len(d) != len(pairs) and not dup:
            dup.append((d, _repeated(pairs)))
        return d

    try:
        doc = json.loads(text, parse_int=_json_int, object_pairs_hook=pairs_hook)
    except RecursionError:
        raise InputError("<json>", f"nesting deeper than {MAX_DEPTH} levels",
                         f"at most {MAX_DEPTH} nested arrays or objects") from None
    where = _check_json_tree(doc, dup[0][0] if dup else None)
    if dup:
        key = dup[0][1]
        raise InputError(f"{where}.{key}" if where else key, f"a second value{_json_repeat_lines(text)}",
                         "each key at most once in an object")
    return doc


def _check_json_tree(doc, find=None) -> str | None:
    """Nesting depth, string lengths and lone surrogates, iteratively (a deep document cannot recurse);
    returns the key path of the object ``find`` (None if absent)."""
    found = None
    stack = [(doc, 1, "")]
    while stack:
        x, depth, path = stack.pop()
        if x is find and find is not None:
            found = path
        if depth > MAX_DEPTH:
            raise InputError("<json>", f"nesting deeper than {MAX_DEPTH} levels at {path or 'the top'}",
                             f"at most {MAX_DEPTH} nested arrays or objects")
        if not isinstance(x, (dict, list)):  # a document that is one number, string or null
            continue
        items = x.items() if isinstance(x, dict) else enumerate(x)
        for k, v in items:
            sub = f"{path}[{k}]" if isinstance(k, int) else (f"{path}.{k}" if path else k)
            if isinstance(k, str):
                _check_json_str(k, sub)
            if isinstance(v, (dict, list)):
                stack.append((v, depth + 1, sub))
            elif isinstance(v, str):
                _check_json_str(v, sub)
    if isinstance(doc, str):
        _check_json_str(doc, "<json>")
    return found


def _check_json_str(s: str, path: str) -> None:
    if len(s) > MAX_STRING_CHARS:
        raise InputError(path, f"a string of {len(s)} characters", f"at most {MAX_STRING_CHARS} characters")
    if _SURROGATE.search(s):  # json joins valid pairs: these are lone
        raise InputError(path, "a lone UTF-16 surrogate escape", "valid Unicode characters")


class _RepeatAt(Exception):
    def __init__(self, start: int):
        self.start = start


def _json_repeat_lines(text: str) -> str:
    """" at line L (the first is at line F)" for the first object with a repeated key, found with the
    standard library's pure-Python parser (which reports positions); "" for files beyond 16 MiB."""
    if len(text) > (16 << 20):
        return ""
    import json.decoder
    import json.scanner

    dec = json.JSONDecoder()

    def parse_object(s_and_end, strict, scan_once, object_hook, object_pairs_hook, memo=None, *rest):
        def hook(pairs):
            if _repeated(pairs) is not None:
                raise _RepeatAt(s_and_end[1])
            return {}
        return json.decoder.JSONObject(s_and_end, strict, scan_once, object_hook, hook, memo, *rest)

    dec.parse_object = parse_object
    scan = json.scanner.py_make_scanner(dec)
    ws = json.decoder.WHITESPACE.match
    try:
        scan(text, ws(text, 0).end())
    except _RepeatAt as e:
        pos, first = ws(text, e.start).end(), {}
        while text[pos] == '"':  # the object's members, their values skipped
            key, end = json.decoder.scanstring(text, pos + 1)
            if key in first:
                line, line0 = text.count("\n", 0, pos) + 1, text.count("\n", 0, first[key]) + 1
                return f" at line {line} (the first is at line {line0})"
            first[key] = pos
            end = ws(text, ws(text, end).end() + 1).end()  # past ':'
            _, end = scan(text, end)
            end = ws(text, end).end()
            if text[end] != ",":
                break
            pos = ws(text, end + 1).end()
    except (RecursionError, ValueError, IndexError):  # pragma: no cover - the fast parse accepted the text
        pass
    return ""


def _cut(s: str, n: int = 40) -> str:
    return s if len(s) <= n else s[:n] + "..."
