"""Safe files: names that cannot leave the output directory, and sets of files written all or none
(`a2g-isac export`, `a2g-isac plan`, planner.outputs.FileSet)."""

import errno
import os
from pathlib import Path

import pytest

from planner.outputs import MAX_NAME_CHARS, FileSet, OutputError, safe_basename
from sim.cli import main

from .conftest import MISSIONS


def _tree(root: Path, skip: Path | None = None) -> dict:
    """Every path under root (except under skip) with its content or '<dir>'/'-> target'."""
    out = {}
    for p in sorted(root.rglob("*")):
        if skip is not None and (p == skip or skip in p.parents):
            continue
        if p.is_symlink():
            out[str(p.relative_to(root))] = f"-> {os.readlink(p)}"
        elif p.is_dir():
            out[str(p.relative_to(root))] = "<dir>"
        else:
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


@pytest.mark.parametrize("text, safe", [
    ("case1", "case1"), ("case2-flyable", "case2-flyable"), ("single_uav", "single_uav"), ("v1.2", "v1.2"),
    ("../../x", "x"), ("..", "mission"), ("", "mission"), ("/etc/passwd", "etc_passwd"), (".hidden", "hidden"),
    ("-rf", "rf"), ("a b\tc", "a_b_c"), ("a..b", "a_b"), ("a...b/..", "a_b__"), ("Ünïcode✈", "n_code_"),
    ("x" * 300, "x" * MAX_NAME_CHARS), ("nul\0byte", "nul_byte"), ("C:\\dir\\f", "C_dir_f"),
])
def test_safe_basename_rule(text, safe):
    assert safe_basename(text) == safe
    s = safe_basename(text)
    assert s and len(s) <= MAX_NAME_CHARS and ".." not in s and not s.startswith((".", "-"))
    assert os.path.basename(s) == s and all(c.isascii() and (c.isalnum() or c in "._-") for c in s)


# --- export ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def evil_plan(case2, tmp_path_factory):
    """case2 planned with FHF under the name ../../x, as a plan file."""
    from planner.schemes import get_scheme

    plan = get_scheme("fhf").plan(case2.with_overrides({"name": "../../x"}))
    assert plan.scenario.name == "../../x"
    path = tmp_path_factory.mktemp("plans") / "plan-fhf.json"
    path.write_text(plan.to_json())
    return path


@pytest.mark.parametrize("fmt, ext", [("qgc-plan", ".plan"), ("wpl", ".waypoints")])
def test_export_of_a_hostile_name_stays_inside_out(evil_plan, tmp_path, capsys, fmt, ext):
    out = tmp_path / "a" / "b" / "out"
    out.parent.mkdir(parents=True)
    (tmp_path / "a" / "keep.txt").write_text("mine")
    before = _tree(tmp_path)
    assert main(["export", str(evil_plan), "--format", fmt, "-o", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert [Path(p).name for p in printed] == [f"x-fhf-alice{ext}", f"x-fhf-jack{ext}"]
    assert sorted(p.name for p in out.iterdir()) == [f"x-fhf-alice{ext}", f"x-fhf-jack{ext}"]
    assert all(Path(p).resolve().parent == out.resolve() for p in printed)
    assert _tree(tmp_path, skip=out) == before  # nothing outside -o changed
    assert not (tmp_path / "x-fhf-alice.plan").exists() and not (tmp_path / "a" / "x-fhf-alice.plan").exists()


def test_symlink_inside_out_pointing_out_is_refused(evil_plan, tmp_path, capsys):
    out, victim = tmp_path / "out", tmp_path / "victim.txt"
    out.mkdir()
    victim.write_text("precious")
    (out / "x-fhf-jack.plan").symlink_to(victim)
    before = _tree(tmp_path)
    assert main(["export", str(evil_plan), "--format", "qgc-plan", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "x-fhf-jack.plan" in err and "outside" in err and "Traceback" not in err
    assert _tree(tmp_path) == before  # the symlink's target and -o are untouched, no alice file either


def test_failure_in_the_second_file_leaves_no_file(evil_plan, tmp_path, capsys, monkeypatch):
    write_text = Path.write_text

    def failing(self, *a, **kw):
        if self.name == "x-fhf-jack.plan":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return write_text(self, *a, **kw)

    monkeypatch.setattr(Path, "write_text", failing)
    new = tmp_path / "new" / "out"
    assert main(["export", str(evil_plan), "--format", "qgc-plan", "-o", str(new)]) == 1  # disk full: run time
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "x-fhf-jack.plan" in err and "No space left" in err
    assert list(tmp_path.iterdir()) == []  # neither the files nor the directories they would have needed
    # into an existing directory that already holds an older export: the old files stay as they were
    old = tmp_path / "old"
    old.mkdir()
    (old / "x-fhf-alice.plan").write_bytes(b"old alice")
    (old / "notes.txt").write_bytes(b"unrelated")
    before = _tree(tmp_path)
    assert main(["export", str(evil_plan), "--format", "qgc-plan", "-o", str(old)]) == 1
    assert _tree(tmp_path) == before


def test_failure_while_renaming_undoes_the_renames_of_this_call(evil_plan, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "x-fhf-alice.plan").write_bytes(b"old alice")
    (out / "x-fhf-jack.plan").write_bytes(b"old jack")
    before = _tree(tmp_path)
    rename = os.rename
    calls = []

    def failing(src, dst):
        calls.append((Path(src).name, Path(dst).name))
        if Path(dst) == out / "x-fhf-jack.plan" and not Path(src).name.startswith(".old."):
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        return rename(src, dst)

    monkeypatch.setattr(os, "rename", failing)
    assert main(["export", str(evil_plan), "--format", "qgc-plan", "-o", str(out)]) == 1
    assert ("x-fhf-alice.plan", "x-fhf-alice.plan") in calls  # the first file had been moved in
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "x-fhf-jack.plan" in err
    assert _tree(tmp_path) == before  # ... and is back to its old content; no temporaries left


def test_unusable_out_is_a_user_error(evil_plan, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert main(["export", str(evil_plan), "--format", "wpl", "-o", str(tmp_path / "file" / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a file" in err
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    assert main(["export", str(evil_plan), "--format", "wpl", "-o", str(tmp_path / "dangling")]) == 2
    assert "dangling symlink" in capsys.readouterr().err
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x-fhf-alice.waypoints").mkdir()
    assert main(["export", str(evil_plan), "--format", "wpl", "-o", str(tmp_path / "out")]) == 2
    assert "directory is in the way" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["dangling", "file", "out", "x-fhf-alice.waypoints"]


# --- FileSet ----------------------------------------------------------------------------------------
def test_file_set_new_directory_appears_whole_with_usual_modes(tmp_path):
    out = tmp_path / "p" / "q"
    with FileSet(out, ["a.txt", "b.txt"]) as fs:
        fs.write("a.txt", lambda t: t.write_text("A"))
        fs.write("b.txt", lambda t: t.write_text("B"))
        assert not out.exists()  # nothing visible until the set is complete
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt"]
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask
    assert (out / "a.txt").stat().st_mode & 0o777 == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.txt", "b.txt", "p", "q"]


def test_file_set_failure_removes_created_directories_and_keeps_others(tmp_path):
    (tmp_path / "keep").mkdir()
    with pytest.raises(OutputError, match="b.txt: cannot write \\(ValueError: boom\\)") as e:
        with FileSet(tmp_path / "keep" / "new" / "deeper", ["a.txt", "b.txt"]) as fs:
            fs.write("a.txt", lambda t: t.write_text("A"))
            fs.write("b.txt", lambda t: (_ for _ in ()).throw(ValueError("boom")))
    assert e.value.exit_code == 1
    assert [p.name for p in tmp_path.rglob("*")] == ["keep"]
    with pytest.raises(KeyboardInterrupt):  # an interrupt cleans up too
        with FileSet(tmp_path / "keep", ["a.txt"]) as fs:
            fs.write("a.txt", lambda t: t.write_text("A"))
            raise KeyboardInterrupt
    assert [p.name for p in tmp_path.rglob("*")] == ["keep"]
    with pytest.raises(OutputError, match="was not written"):
        with FileSet(tmp_path / "keep", ["a.txt"]):
            pass
    assert [p.name for p in tmp_path.rglob("*")] == ["keep"]


@pytest.mark.parametrize("name", ["../x", "a/b", ".hidden", "", ".."])
def test_file_set_takes_plain_names_only(tmp_path, name):
    with pytest.raises(OutputError, match="plain file name"):
        FileSet(tmp_path, [name])


# --- plan ---------------------------------------------------------------------------------------------
PLAN = ["plan", str(MISSIONS / "case1.yaml"), "--scheme", "fhf", "--quiet"]
SET = ["plan-fhf.json", "secrecy-rates.png", "summary.csv", "trajectories.png"]


def _broken_plot(*a, **kw):
    raise RuntimeError("the plot broke")


def test_failed_plan_leaves_no_directory_behind(tmp_path, capsys, monkeypatch):
    from planner import plots

    monkeypatch.setattr(plots, "plot_secrecy_rates", _broken_plot)
    out = tmp_path / "new" / "out"
    assert main(PLAN + ["-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "secrecy-rates.png" in err and "the plot broke" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_failed_plan_leaves_an_existing_directory_as_it_was(tmp_path, capsys, monkeypatch):
    from planner import plots

    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("unrelated")
    (out / "plan-fhf.json").write_text("an older plan")
    before = _tree(tmp_path)
    monkeypatch.setattr(plots, "plot_trajectories", _broken_plot)
    assert main(PLAN + ["-o", str(out)]) == 1
    assert "trajectories.png" in capsys.readouterr().err
    assert _tree(tmp_path) == before
    monkeypatch.undo()
    assert main(PLAN + ["-o", str(out)]) == 0  # and a good run adds the set, leaving the other file alone
    assert sorted(p.name for p in out.iterdir()) == sorted(SET + ["notes.txt"])
    assert (out / "notes.txt").read_text() == "unrelated" and (out / "plan-fhf.json").read_text() != "an older plan"
