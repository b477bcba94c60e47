"""Input that never crashes (issue "Hardening", item 3): mission files, plan files and CLI values.

A seeded, in-process fuzz test -- a few hundred mutations of missions/case1.yaml through
`a2g-isac plan` and of a small plan file through `a2g-isac export`, via ``sim.cli.main`` --
asserts: no exception escapes main, the exit code is 0, 1 or 2, an error is one stderr line of
at most 300 characters, and nothing is written on an error.  Planning is stubbed out (the
parser and validator are under test; ``benchmarks/fuzz_cli.py`` runs the same mutations through
the real CLI in subprocesses).  Then one unit test per reproduced case, with its message.

:func:`mission_mutations` and :func:`plan_mutations` are the generators both use.
"""

from __future__ import annotations

import json
import random
import re
from pathlib import Path

import pytest

from planner.errors import ScenarioError
from planner.plan import load_plan
from planner.safe_load import MAX_NODES, parse_yaml
from planner.scenario import load_scenario
from sim.cli import main

from .conftest import MISSIONS

CASE1 = (MISSIONS / "case1.yaml").read_bytes()
MAX_LINE = 300


# --- mutation generators ------------------------------------------------------------------------------
_VALUES = ["nan", ".nan", ".inf", "-.inf", "1e309", "1e-300", "5e-324", "-1", "0", "1e300", "''", "null", "[]", "{}",
           "[1, 2, 3]", "4294967296", "true", "!!int abc", "!!float x", "!!bool maybe", "!!timestamp x",
           "!!binary aGk=", "!!python/object:os.system x", "!!set {a}", "&a 1", "*undefined", "1:00", "0170",
           "yes", "no", "on", "off", "1_000", "0b101", "0o17", "0x1f", "2020-01-01", "~", "=", "'\\x00'",
           '"\\ud800"', '"\\udfff\\ud800"', '"\\ud83d\\ude00"', '"a\\nb"', '"\\x1b[31mred"', '"\\u202e"',
           "-0", "+5", ".5", "1.", "1e3", "[.inf, .nan]", "[[1, 2], [3, 4]]", "{x: 1}", "'" + "y" * 400 + "'"]
_KEYS = ['"bad\\nkey"', '"k\\x1bey"', '"\\u202ekey"', '"\\ud800"', "<<", "? [a, b]", "1", "null", "'" + "k" * 5000 + "'"]
_BAD_BYTES = [b"\xff", b"\xfe", b"\xc3\x28", b"\xed\xa0\x80", b"\xe9", b"\x80", b"\xf0\x9f\x98", b"\xc0\xaf"]
_CONTROL = [b"\x00", b"\x07", b"\x1b", b"\x7f", b"\xc2\x85", b"\xe2\x80\xa8", b"\t", b"\r", b"\x0b", b"\x0c"]
_BOMB = (b"lol0: &a0 [x, x, x, x, x, x, x, x, x, x]\n" + b"".join(
    b"lol%d: &a%d [%s]\n" % (i, i, b", ".join([b"*a%d" % (i - 1)] * 10)) for i in range(1, 9)))


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def _value_lines(lines):
    return [i for i, ln in enumerate(lines) if re.match(rb"^\s*[A-Za-z_]+:\s*\S", ln) and not ln.lstrip().startswith(b"#")]


def _replace_value(rng, data: bytes, value: bytes) -> bytes:
    lines = _lines(data)
    i = rng.choice(_value_lines(lines))
    key = lines[i].split(b":", 1)[0]
    lines[i] = key + b": " + value
    return b"\n".join(lines)


def _mission_mutation(rng: random.Random, kind: str, small: bool = False) -> bytes:
    d = CASE1
    if kind == "flip":
        b = bytearray(d)
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        return bytes(b)
    if kind == "truncate":
        return d[:rng.randrange(len(d))]
    if kind == "bigint":
        digits = rng.choice([309, 310, 400, 4300, 5000, 20000])
        return _replace_value(rng, d, (b"-" if rng.random() < 0.3 else b"") + b"1" + b"0" * digits)
    if kind == "deep":
        n = rng.choice([20, 33, 40, 500, 5000, 100000])
        if rng.random() < 0.7:
            return _replace_value(rng, d, b"[" * n + b"1" + b"]" * (n if rng.random() < 0.8 else 0))
        return d + b"\n" + b"".join(b"  " * i + b"k:\n" for i in range(min(n, 2000))) + b"  " * min(n, 2000) + b"k: 1\n"
    if kind == "alias":
        where = rng.random()
        if where < 0.4:
            return d + b"\n" + _BOMB
        if where < 0.7:
            return _BOMB + _replace_value(rng, d, b"*a8")
        return d + b"\nrec: &r [1, *r]\n"
    if kind == "dupkey":
        lines = _lines(d)
        if rng.random() < 0.4:  # a whole section again
            starts = [i for i, ln in enumerate(lines) if re.match(rb"^[a-z]+:\s*$", ln)]
            i = rng.choice(starts)
            j = next((k for k in range(i + 1, len(lines)) if lines[k] and not lines[k].startswith((b" ", b"#"))), len(lines))
            return b"\n".join(lines + lines[i:j])
        i = rng.choice(_value_lines(lines))
        return b"\n".join(lines[:i + 1] + [lines[i]] + lines[i + 1:])
    if kind == "nonutf8":
        if rng.random() < 0.15:
            return d.decode().encode(rng.choice(["utf-16", "utf-32", "latin-1", "cp1252"]))
        p = rng.randrange(len(d))
        return d[:p] + rng.choice(_BAD_BYTES) + d[p:]
    if kind == "surrogate":
        s = rng.choice(['"\\ud800"', '"\\udc00x"', '"\\ud800\\ud800"', '"\\ud83d\\ude00"', '"a\\uDFFFb"'])
        lines = _lines(d)
        i = next(k for k, ln in enumerate(lines) if ln.startswith(b"name:"))
        lines[i] = b"name: " + s.encode()
        return b"\n".join(lines)
    if kind == "key":
        lines = _lines(d)
        i = rng.choice(_value_lines(lines))
        indent = lines[i][: len(lines[i]) - len(lines[i].lstrip())]
        lines.insert(i, indent + rng.choice(_KEYS).encode() + b": 1")
        return b"\n".join(lines)
    if kind == "value":
        return _replace_value(rng, d, rng.choice(_VALUES).encode())
    if kind == "string":
        n = rng.choice([300, 5000, 10001, 200000, 1 << 20])
        return _replace_value(rng, d, b"'" + b"x" * n + b"'")
    if kind == "control":
        p = rng.randrange(len(d))
        return d[:p] + rng.choice(_CONTROL) + d[p:]
    if kind == "slots":
        t, dt = rng.choice([("10", "1e-300"), ("10", "5e-324"), ("3600", "0.5"), ("3600", "0.001"), ("10", "0.0001"),
                            ("1e-300", "1e-300"), ("3600", "1"), ("10", "1e300"), ("10", "3")])
        return d.replace(b"t_s: 10", b"t_s: " + t.encode()).replace(b"dt_s: 0.5", b"dt_s: " + dt.encode())
    if kind == "targets":
        k = rng.choice([10, 100, 1000] if small else [100, 5000, 40000])
        many = b"  targets_m: [" + b", ".join([b"[1, 2]"] * k) + b"]"
        lines = [ln for ln in _lines(d) if not re.match(rb"^    - \[", ln)]
        lines = [many if ln.startswith(b"  targets_m:") else ln for ln in lines]
        out = b"\n".join(lines)
        return out.replace(b"delta_ns: 2", b"delta_ns: 0") if rng.random() < 0.7 else out
    if kind == "shape":
        return rng.choice([b"", b"\n\n", b"# only a comment\n", b"- 1\n- 2\n", b"42\n", b"'text'\n", b"~\n",
                           b"a: 1\n---\nb: 2\n", b"{", b"[", b"name: [", b"\xef\xbb\xbf" + d, d + b"\n...\n", d * 2,
                           b"%YAML 1.1\n---\n" + d, b"!!map\n" + d])
    raise AssertionError(kind)


MISSION_KINDS = ("flip", "truncate", "bigint", "deep", "alias", "dupkey", "nonutf8", "surrogate", "key", "value",
                 "string", "control", "slots", "targets", "shape")


def _kinds(kinds, weights) -> list[str]:
    """One cycle of kinds, in turn: a kind of weight w appears w times (default 4)."""
    w = {k: (weights or {}).get(k, 4) for k in kinds}
    return [k for r in range(max(w.values())) for k in kinds if w[k] > r]


def mission_mutations(n: int, seed: int = 1, weights: dict | None = None, small: bool = False) -> list[tuple[str, bytes]]:
    """``n`` mutations of missions/case1.yaml, (kind, bytes), the kinds in turn (``weights``: how often
    each comes per cycle, default 4), seeded.  ``small``: no document beyond the node cap made of many
    targets (PyYAML takes about a second to reach it)."""
    rng = random.Random(seed)
    cycle = _kinds(MISSION_KINDS, weights)
    return [(k, _mission_mutation(rng, k, small)) for k in (cycle[i % len(cycle)] for i in range(n))]


_JSON_VALUES = ["NaN", "Infinity", "-Infinity", "1e999", '"x"', "null", "true", "[]", "{}", "1e308", "-0", "0",
                "-1", "1e-320", '"\\ud800"', '"' + "z" * 20000 + '"', "[[[[[[1]]]]]]", "4294967296", "1.5"]


def _json_number_spans(text: str):
    return [m.span() for m in re.finditer(r"(?<=[\s\[:,])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?=[\s,\]}])", text)]


def _plan_mutation(rng: random.Random, kind: str, base: bytes) -> bytes:
    text = base.decode()
    if kind == "flip":
        b = bytearray(base)
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        return bytes(b)
    if kind == "truncate":
        return base[:rng.randrange(len(base))]
    if kind in ("bigint", "value", "deep"):
        spans = _json_number_spans(text)
        a, b = rng.choice(spans)
        if kind == "bigint":
            new = ("-" if rng.random() < 0.3 else "") + "1" + "0" * rng.choice([309, 310, 400, 4300, 5000, 20000])
        elif kind == "value":
            new = rng.choice(_JSON_VALUES)
        else:
            n = rng.choice([33, 40, 900, 2000, 100000])
            new = "[" * n + "1" + "]" * n
        return (text[:a] + new + text[b:]).encode()
    if kind == "nonutf8":
        p = rng.randrange(len(base))
        return base[:p] + rng.choice(_BAD_BYTES) + base[p:]
    if kind == "surrogate":
        return text.replace('"name": "case1"', '"name": ' + rng.choice(['"\\ud800"', '"\\udc00x"', '"\\ud83d\\ude00"']),
                            1).encode()
    if kind == "dupkey":
        lines = text.split("\n")
        keyed = [i for i, ln in enumerate(lines) if re.match(r'^\s*"[^"]+": [^\[{]*,$', ln)]
        i = rng.choice(keyed)
        return "\n".join(lines[:i + 1] + [lines[i]] + lines[i + 1:]).encode()
    if kind == "key":
        lines = text.split("\n")
        keyed = [i for i, ln in enumerate(lines) if re.match(r'^\s*"[^"]+": ', ln)]
        i = rng.choice(keyed)
        key = rng.choice(['"bad\\nkey"', '"k\\u001bey"', '"' + "k" * 20000 + '"', '""'])
        lines[i] = re.sub(r'"[^"]+"', lambda m: key, lines[i], count=1)
        return "\n".join(lines).encode()
    if kind == "shape":
        return rng.choice([b"", b"[]", b'"x"', b"1", b"null", b"{", b"[" * 100000, b'{"a": 1, "a": 2}',
                           b"\xef\xbb\xbf" + base, base + b" x", base.decode().encode("utf-16")])
    raise AssertionError(kind)


PLAN_KINDS = ("flip", "truncate", "bigint", "value", "deep", "nonutf8", "surrogate", "dupkey", "key", "shape")


def plan_mutations(base: bytes, n: int, seed: int = 2, weights: dict | None = None) -> list[tuple[str, bytes]]:
    """``n`` mutations of the plan file ``base``, (kind, bytes), the kinds in turn as for missions, seeded."""
    rng = random.Random(seed)
    cycle = _kinds(PLAN_KINDS, weights)
    return [(k, _plan_mutation(rng, k, base)) for k in (cycle[i % len(cycle)] for i in range(n))]


def small_plan_json() -> str:
    """An FHF plan of case 1 shortened to N = 4 slots (one sensing slot per target): a 20 KB plan file."""
    from planner.schemes import get_scheme

    sc = load_scenario(MISSIONS / "case1.yaml").with_overrides({"timing.t_s": 5, "timing.dt_s": 1.25,
                                                                 "sensing.delta_ns": 1})
    return get_scheme("fhf").plan(sc).to_json()


# --- the in-process fuzz test ---------------------------------------------------------------------------
def _check_outcome(kind, data, rc, err, out: Path, exc):
    what = f"{kind} mutation {data[:120]!r}... ({len(data)} bytes)"
    assert exc is None, f"{what}: {type(exc).__name__} escaped main: {exc!s:.300}"
    assert rc in (0, 1, 2), f"{what}: exit code {rc}"
    lines = err.splitlines()  # a warning printed on stderr would show here as extra lines
    assert all(len(ln) <= MAX_LINE for ln in lines), f"{what}: a stderr line of {max(map(len, lines))} chars"
    if rc == 0:
        assert out.is_dir(), what
    else:
        assert len(lines) == 1 and lines[0].startswith("a2g-isac ") and ": error: " in lines[0], f"{what}: {err!r:.600}"
        assert not out.exists(), f"{what}: exit {rc} but {out} was written"


def _run(argv, capsys):
    capsys.readouterr()
    exc, rc = None, None
    try:
        rc = main(argv)
    except BaseException as e:  # noqa: BLE001 - anything escaping main is the failure under test
        exc = e
    return rc, capsys.readouterr().err, exc


@pytest.fixture
def stub_planning(monkeypatch):
    """`plan` validates the mission, then (instead of planning and plotting) writes one file to OUT."""
    import planner.cli

    def write(plans, out):
        out = Path(out)
        out.mkdir(parents=True)
        (out / "ok").write_text("planned\n")
        return [out / "ok"]

    monkeypatch.setattr(planner.cli, "run_schemes", lambda sc, names, log=None, while_waiting=None: [])
    monkeypatch.setattr(planner.cli, "write_outputs", write)
    monkeypatch.setattr(planner.cli, "format_summary", lambda plans: "")


# a warning would reach the user's stderr as extra lines: here it is an exception escaping main
@pytest.mark.filterwarnings("error")
def test_mutated_missions_never_crash(tmp_path, capsys, stub_planning):
    outcomes = {}
    # the kinds that make large documents (PyYAML: up to a second each) come less often, and smaller, here
    muts = mission_mutations(300, weights={"targets": 2, "deep": 2, "string": 2}, small=True)
    for i, (kind, data) in enumerate(muts):
        f, out = tmp_path / f"m{i}.yaml", tmp_path / f"out{i}"
        f.write_bytes(data)
        rc, err, exc = _run(["plan", str(f), "-o", str(out), "--scheme", "fhf", "--quiet"], capsys)
        _check_outcome(kind, data, rc, err, out, exc)
        f.unlink()
        outcomes.setdefault(kind, set()).add(rc)
    # every kind was exercised and most produce errors (the validator is what is under test)
    assert set(outcomes) == set(MISSION_KINDS)
    assert all(2 in rcs for k, rcs in outcomes.items() if k != "flip"), outcomes


@pytest.mark.filterwarnings("error")
def test_mutated_plan_files_never_crash(tmp_path, capsys):
    base = small_plan_json().encode()
    assert len(base) < 40000
    outcomes = {}
    for i, (kind, data) in enumerate(plan_mutations(base, 150)):
        f, out = tmp_path / f"p{i}.json", tmp_path / f"out{i}"
        f.write_bytes(data)
        rc, err, exc = _run(["export", str(f), "-o", str(out), "--format", "qgc-plan"], capsys)
        _check_outcome(kind, data, rc, err, out, exc)
        f.unlink()
        outcomes.setdefault(kind, set()).add(rc)
    assert set(outcomes) == set(PLAN_KINDS)
    assert all(2 in rcs for rcs in outcomes.values()), outcomes


# --- the reproduced cases, one by one --------------------------------------------------------------------
def _mission(tmp_path, data: bytes | str) -> Path:
    p = tmp_path / "m.yaml"
    p.write_bytes(data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data)
    return p


def _error(tmp_path, data) -> str:
    with pytest.raises(ScenarioError) as ei:
        load_scenario(_mission(tmp_path, data))
    msg = str(ei.value)
    assert "\n" not in msg and len(msg) <= 275, msg
    return msg


def _sub(old: str, new: str, *more: str) -> str:
    """case1.yaml with ``old`` replaced by ``new`` (and further old, new pairs)."""
    text = CASE1.decode()
    pairs = (old, new) + more
    for a, b in zip(pairs[::2], pairs[1::2]):
        assert a in text, a
        text = text.replace(a, b, 1)
    return text


@pytest.mark.parametrize("digits", [309, 310, 5000])
def test_huge_integer_is_out_of_range(tmp_path, digits):
    msg = _error(tmp_path, _sub("t_s: 10", "t_s: 1" + "0" * digits))
    assert msg.endswith(f"timing.t_s: got 'an integer of {digits + 1} digits at line 26'; allowed: a number in "
                        "[-1e308, 1e308] (it is out of range)"), msg


def test_integer_of_1e308_is_a_number_and_out_of_the_fields_range(tmp_path):
    msg = _error(tmp_path, _sub("t_s: 10", "t_s: 1" + "0" * 308))
    assert "timing.t_s: got " + "1" + "0" * 39 + "... (309 digits); allowed: a finite number in " \
           "(0, 3600] s" in msg


def test_non_utf8_file_is_one_line_naming_the_file(tmp_path):
    p = _mission(tmp_path, _sub("Canberra", "Canb\udce9rra").encode("utf-8", "surrogateescape"))
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    assert str(ei.value) == f"{p}: <file>: got 'byte 0xe9 at line 47, column 68 (not UTF-8)'; allowed: UTF-8 text"


def test_utf16_file_is_not_utf8(tmp_path):
    msg = _error(tmp_path, CASE1.decode().encode("utf-16"))
    assert "<file>: got 'byte 0xff at line 1, column 1 (not UTF-8)'; allowed: UTF-8 text" in msg


@pytest.mark.parametrize("depth", [33, 500, 100000])
def test_deep_nesting_is_refused_at_the_cap(tmp_path, depth):
    msg = _error(tmp_path, _sub("bob_m: [40, 60]", "bob_m: " + "[" * depth + "]" * depth))
    assert msg.endswith(": ground.bob_m[...]: got 'nesting deeper than 32 levels at line 15'; allowed: at most 32 "
                        "nested mappings or lists"), msg


def test_nesting_of_32_is_read(tmp_path):
    assert parse_yaml("a: " + "[" * 31 + "1" + "]" * 31)["a"] is not None
    # the file's mapping and ground are two levels: 30 lists make 32
    msg = _error(tmp_path, _sub("bob_m: [40, 60]", "bob_m: " + "[" * 30 + "]" * 30))
    assert "ground.bob_m: got [[[[" in msg and "allowed: [x, y]" in msg  # a value error, not a nesting one


def test_lone_surrogate_in_name_is_refused(tmp_path):
    msg = _error(tmp_path, _sub("name: case1", 'name: "\\ud800"'))
    assert msg.endswith("name: got 'a lone UTF-16 surrogate escape at line 2'; allowed: valid Unicode characters"), msg


@pytest.mark.parametrize("name", ['"a\\x1b[31mred"', '"two\\nlines"', '"nul\\0"', '"\\u202eevil"', "'" + "n" * 201 + "'"])
def test_name_is_one_short_printable_line(tmp_path, name):
    """The name reaches progress lines and plot titles: an ESC would reach the terminal."""
    msg = _error(tmp_path, _sub("name: case1", f"name: {name}"))
    assert ": name: got " in msg and msg.endswith("allowed: a string of at most 200 characters without control "
                                                  "characters (one line)"), msg


def test_surrogate_pair_escape_is_one_character(tmp_path):
    sc = load_scenario(_mission(tmp_path, _sub("name: case1", 'name: "\\ud83d\\ude00"')))
    assert sc.name == "\U0001f600"


@pytest.mark.parametrize("dt", ["1e-300", "5e-324", "0.001"])
def test_tiny_slot_length_is_the_slot_cap(tmp_path, dt):
    msg = _error(tmp_path, _sub("dt_s: 0.5", f"dt_s: {dt}"))
    assert f"timing.dt_s: got {float(dt)!r}; allowed: at least timing.t_s / 7200 = 0.00138889 s: N = T/dt is at " \
           "most 7200 slots (here T/dt = " in msg, msg


def test_slot_cap_holds_exactly(tmp_path):
    ok = load_scenario(_mission(tmp_path, _sub("t_s: 10", "t_s: 3600")))
    assert ok.n_slots == 7200  # an hour of the paper's 0.5 s slots
    msg = _error(tmp_path, _sub("t_s: 10", "t_s: 3600", "dt_s: 0.5", "dt_s: 0.4995"))
    assert "N = T/dt is at most 7200 slots (here T/dt = 7207.21" in msg


def test_alias_bomb_stops_at_the_node_cap(tmp_path):
    p = _mission(tmp_path, _BOMB + _sub("description: >-", "description: *a8\nx: >-").encode())
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert msg == (f"{p}: lol3[7]: got 'more than {MAX_NODES} values by line 4 (aliases expanded)'; allowed: at "
                   f"most {MAX_NODES} values, an alias counting its whole value at every use")


def test_small_aliases_are_fine(tmp_path):
    text = _sub("alice_end_m: [100, 0]", "alice_end_m: &end [100, 0]").replace("jack_end_m: [100, 0]", "jack_end_m: *end")
    sc = load_scenario(_mission(tmp_path, text))
    assert sc.jack_end_m.tolist() == [100.0, 0.0]


def test_recursive_alias_is_refused(tmp_path):
    msg = _error(tmp_path, _sub("targets_m:\n", "targets_m: &t [*t]\n  x:\n"))
    assert "ground.targets_m[0]: got 'an alias at line 19 inside its own anchor'" in msg, msg


def test_long_string_is_cut_in_the_message(tmp_path):
    msg = _error(tmp_path, _sub("gamma_dbm: -20", "gamma_dbm: '" + "x" * 9000 + "'"))
    assert "sensing.gamma_dbm: got 'xxxxxxxx" in msg and "...' (9000 chars); allowed: a finite number in [-200, 60] " \
           "dBm" in msg, msg


def test_string_beyond_the_cap_is_refused(tmp_path):
    msg = _error(tmp_path, _sub("name: case1", "name: '" + "x" * 10001 + "'"))
    assert msg.endswith("name: got 'a string of 10001 characters at line 2'; allowed: at most 10000 characters"), msg


def test_file_beyond_one_mib_is_refused(tmp_path):
    msg = _error(tmp_path, CASE1 + b"#" * (1 << 20))
    assert msg.endswith("<file>: got 'more than 1 MiB'; allowed: a mission file of at most 1 MiB"), msg


def test_newline_in_a_key_stays_on_one_line(tmp_path):
    msg = _error(tmp_path, _sub("  h_a_m: 120", '  "h_a\\n\\x1bm": 120'))
    assert msg.startswith(f"{tmp_path / 'm.yaml'}: uav.h_a\\n\\x1bm: got 120; allowed: one of the keys "), msg


def test_truncated_mission_does_not_plan_elsewhere(tmp_path):
    cut = CASE1[:CASE1.index(b"origin:")]
    msg = _error(tmp_path, cut)
    assert msg.endswith("origin.lat_deg: got '<missing>'; allowed: a value (Latitude of the local ENU origin (WGS-84). "
                        "Required in a mission file: where the mission flies has no default.)"), msg
    # the same dict built in code keeps its default (plan files carry the normalised, complete dict)
    import yaml

    from planner.scenario import scenario_from_dict

    assert scenario_from_dict(yaml.safe_load(cut)).origin_lat_deg == 36.6


def test_every_truncation_of_case1_is_refused_or_keeps_the_origin(tmp_path):
    """A cut anywhere: an error, or (a cut inside the last lines) the origin of the file."""
    for n in range(0, len(CASE1), 7):
        p = _mission(tmp_path, CASE1[:n])
        try:
            sc = load_scenario(p)
        except ScenarioError:
            continue
        assert n > CASE1.index(b"alt_m: 584") and (sc.origin_lat_deg, sc.origin_lon_deg) == (-35.363261, 149.16523)


def test_duplicate_section_names_both_lines(tmp_path):
    msg = _error(tmp_path, CASE1 + b"uav:\n  h_a_m: 130\n")
    assert msg.endswith("uav: got 'a second value at line 56 (the first is at line 5)'; allowed: each key at most once "
                        "in a mapping"), msg


def test_duplicate_key_hiding_an_invalid_first_value(tmp_path):
    msg = _error(tmp_path, _sub("  antennas: 4", "  antennas: 999\n  antennas: 4"))
    assert msg.endswith("radio.antennas: got 'a second value at line 30 (the first is at line 29)'; allowed: each key "
                        "at most once in a mapping"), msg


def test_sexagesimal_is_a_string(tmp_path):
    msg = _error(tmp_path, _sub("t_s: 10", "t_s: 1:00"))
    assert msg.endswith("timing.t_s: got '1:00'; allowed: a finite number in (0, 3600] s"), msg


def test_leading_zero_is_decimal(tmp_path):
    sc = load_scenario(_mission(tmp_path, _sub("alice_sysid: 1", "alice_sysid: 0170")))
    assert sc.alice_sysid == 170  # YAML 1.1 read 120 (octal)


@pytest.mark.parametrize("word", ["yes", "no", "on", "off", "y", "Yes", "NO"])
def test_yes_no_on_off_are_strings(tmp_path, word):
    msg = _error(tmp_path, _sub("home_at_seq0: false", f"home_at_seq0: {word}"))
    assert msg.endswith(f"mavlink.home_at_seq0: got {word!r}; allowed: true or false"), msg


@pytest.mark.parametrize("text, value", [("1e3", 1000.0), ("0o17", 15), ("0x1f", 31), ("1_000", "1_000"),
                                         ("2020-01-01", "2020-01-01"), ("TRUE", True), ("~", None), ("+5", 5)])
def test_yaml_12_core_schema(text, value):
    assert parse_yaml(f"a: {text}") == {"a": value}


@pytest.mark.parametrize("tag", ["!!int abc", "!!float x", "!!bool maybe", "!!timestamp x", "!!binary aGk=",
                                 "!!python/object:os.system x", "!!set {a}"])
def test_explicit_tags_are_errors_not_crashes(tmp_path, tag):
    msg = _error(tmp_path, _sub("t_s: 10", f"t_s: {tag}"))
    assert ("timing.t_s: got '!!" in msg or "<yaml>: got 'syntax error at line 26" in msg), msg


def test_merge_key_is_an_unknown_key(tmp_path):
    msg = _error(tmp_path, _sub("uav:\n", "uav:\n  <<: {h_a_m: 1}\n"))
    assert "uav.<<: got {'h_a_m': 1}; allowed: one of the keys" in msg, msg


def test_shipped_missions_and_figures_read_as_before():
    """The YAML 1.2 reader gives the shipped files exactly what PyYAML's safe_load gave them."""
    import yaml

    from planner.safe_load import load_yaml

    def strict(a, b):
        if type(a) is not type(b):
            return False
        if isinstance(a, dict):
            return list(a) == list(b) and all(strict(a[k], b[k]) for k in a)
        if isinstance(a, list):
            return len(a) == len(b) and all(strict(x, y) for x, y in zip(a, b))
        return a == b

    files = sorted(MISSIONS.glob("*.yaml")) + sorted((MISSIONS / "figures").glob("*.yaml"))
    assert len(files) >= 15
    for f in files:
        assert strict(load_yaml(f), yaml.safe_load(f.read_text())), f


def test_error_line_of_the_cli_is_short_and_single(tmp_path, capsys):
    p = _mission(tmp_path, _sub("  h_a_m: 120", '  "' + "k\\n" * 3000 + '": 120'))
    assert main(["plan", str(p), "-o", str(tmp_path / "out"), "--scheme", "fhf", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) <= 301 and err.startswith("a2g-isac plan: error: ")
    assert not (tmp_path / "out").exists()


# --- plan files ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def plan_text():
    return small_plan_json()


def _plan_error(tmp_path, data: bytes | str) -> str:
    p = tmp_path / "plan.json"
    p.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8", "surrogatepass"))
    from planner.errors import PlanFormatError

    with pytest.raises(PlanFormatError) as ei:
        load_plan(p)
    msg = str(ei.value)
    assert "\n" not in msg and len(msg) <= 275, msg
    return msg.replace(str(p), "PLAN")


def test_plan_with_a_5000_digit_integer(tmp_path, plan_text):
    msg = _plan_error(tmp_path, plan_text.replace('"version": 2', '"version": 1' + "0" * 5000, 1))
    assert msg == ("PLAN: <json>: got 'an integer of 5001 digits'; allowed: a number in [-1e308, 1e308] "
                   "(it is out of range)")


def test_plan_with_a_400_digit_integer_position(tmp_path, plan_text):
    doc = json.loads(plan_text)
    doc["slots"][0]["alice"]["x_m"] = 10**400
    msg = _plan_error(tmp_path, json.dumps(doc))
    assert msg == "PLAN: <json>: got 'an integer of 401 digits'; allowed: a number in [-1e308, 1e308] (it is out of range)"


@pytest.mark.parametrize("depth", [33, 5000, 100000])
def test_plan_nested_deeply(tmp_path, plan_text, depth):
    msg = _plan_error(tmp_path, plan_text.replace('"solver": {', '"solver": {"x": ' + "[" * depth + "]" * depth + ",", 1))
    assert msg.startswith("PLAN: <json>: got 'nesting deeper than 32 levels"), msg


def test_plan_not_utf8(tmp_path, plan_text):
    msg = _plan_error(tmp_path, plan_text.encode().replace(b'"case1"', b'"case\xff"', 1))
    assert msg.startswith("PLAN: <file>: got 'byte 0xff at line ") and msg.endswith("(not UTF-8)'; allowed: UTF-8 text")


def test_plan_duplicate_key_names_both_lines(tmp_path, plan_text):
    lines = plan_text.split("\n")
    i = next(k for k, ln in enumerate(lines) if ln.strip().startswith('"x_m"'))
    msg = _plan_error(tmp_path, "\n".join(lines[:i + 1] + [lines[i]] + lines[i + 1:]))
    assert msg == (f"PLAN: summary.x_m: got 'a second value at line {i + 2} (the first is at line {i + 1})'; "
                   "allowed: each key at most once in an object") or "x_m: got 'a second value at line" in msg, msg


def test_plan_lone_surrogate(tmp_path, plan_text):
    msg = _plan_error(tmp_path, plan_text.replace('"name": "case1"', '"name": "\\ud800"', 1))
    assert msg == "PLAN: scenario.name: got 'a lone UTF-16 surrogate escape'; allowed: valid Unicode characters"


@pytest.mark.parametrize("target", ["Infinity", "1e300", "2.5", "true", "100000000000000000000"])
def test_plan_target_that_is_no_index(tmp_path, plan_text, target):
    doc = json.loads(plan_text)
    text = json.dumps(doc).replace('"target": 1,', '"target": ' + target + ',', 1)
    msg = _plan_error(tmp_path, text)
    assert msg.startswith("slots[0].target: expected an integer or null, got "), msg


def test_plan_with_one_slot_too_many_keeps_its_message(tmp_path, plan_text):
    doc = json.loads(plan_text)
    doc["slots"].append(doc["slots"][-1])
    assert _plan_error(tmp_path, json.dumps(doc)) == "slots[4].n: expected 5"


def test_plan_file_round_trip_is_unchanged(tmp_path, plan_text):
    p = tmp_path / "plan.json"
    p.write_text(plan_text + "\n")
    assert load_plan(p).to_json() == plan_text


# --- CLI values ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv, needle", [
    (["upload", "P", "--alice", "udpout:127.0.0.1:9", "--timeout", "nan"], "--timeout: got nan; allowed: finite numbers"),
    (["upload", "P", "--alice", "udpout:127.0.0.1:9", "--item-timeout", "1e309"],
     "--item-timeout: got inf; allowed: finite numbers"),
    (["run", "M", "--speedup", "1e309"], "--speedup: got inf; allowed: finite numbers"),
    (["run", "M", "--speedup", "1e300"], "--speedup: got 1e+300; allowed: > 0 and <= 1000"),
    (["fly", "P", "--alice", "udpout:127.0.0.1:9", "--clock-rate", "1e300"], "--clock-rate: got 1e+300; allowed: > 0 and <= 1000"),
    (["vehicle", "--sysid", "1", "--connect", "udpin:127.0.0.1:9", "--speedup", "1e300"],
     "--speedup: got 1e+300; allowed: > 0 and <= 1000"),
    (["vehicle", "--sysid", "1", "--connect", "udpin:127.0.0.1:9", "--clock-epoch", "nan"],
     "--clock-epoch: got nan; allowed: finite numbers"),
    (["vehicle", "--sysid", "1", "--connect", "udpin:127.0.0.1:9", "--home", "1000,0,0"], "--home: got 1000,0,0; allowed"),
    (["figures", "--out", "O", "--jobs", "-1"], "--jobs: got -1; allowed: an integer >= 1"),
    (["figures", "--out", "O", "--jobs", "99999999999999999999"], "--jobs: got 99999999999999999999; allowed: an integer in "
                                                                  "[1, 256]"),
])
def test_cli_values_are_one_line_errors(tmp_path, capsys, argv, needle):
    argv = [str(MISSIONS / "case1.yaml") if a == "M" else str(tmp_path / "plan.json") if a == "P" else
            str(tmp_path / "o") if a == "O" else a for a in argv]
    if "-o" not in argv and argv[0] in ("run", "fly"):
        argv += ["-o", str(tmp_path / "o")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and len(err) <= 301, err
    assert not (tmp_path / "o").exists()


def test_non_finite_triple_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["vehicle", "--sysid", "1", "--connect", "udpin:127.0.0.1:9", "--start", "nan,0,0"])
    assert ei.value.code == 2
    assert "three comma-separated finite numbers" in capsys.readouterr().err


@pytest.mark.parametrize("text", ["null", "1", '"x"', "true", "[]", "[1, 2]"])
def test_a_plan_file_that_is_not_an_object_is_one_error_line(tmp_path, text):
    assert _plan_error(tmp_path, text) == "top level: expected a JSON object"
