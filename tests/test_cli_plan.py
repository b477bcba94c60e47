"""`a2g-isac plan`: outputs, printed ASR = model on the file, one-line errors with exit code 2."""

import json
import re
import subprocess
import sys

import pytest
import yaml

from planner.plan import load_plan
from sim.cli import main

from .conftest import MISSIONS


def test_plan_writes_plans_table_and_plots(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["plan", str(MISSIONS / "case1.yaml"), "-o", str(out), "--scheme", "fhf",
                 "--scheme", "single_uav", "--quiet"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["plan-fhf.json", "plan-single_uav.json", "secrecy-rates.png", "summary.csv", "trajectories.png"]
    printed = capsys.readouterr().out
    for scheme in ("fhf", "single_uav"):
        plan = load_plan(out / f"plan-{scheme}.json")
        row = re.search(rf"^{scheme}\s+([0-9.]+)", printed, re.M)
        assert row, printed
        # the printed ASR is the model evaluated on the file's own positions and beams
        assert float(row.group(1)) == pytest.approx(plan.asr_bps_hz, abs=5e-5)
        assert json.loads((out / f"plan-{scheme}.json").read_text())["asr_bps_hz"] == plan.asr_bps_hz
    assert (out / "trajectories.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _mission(tmp_path, edit):
    d = yaml.safe_load((MISSIONS / "case1.yaml").read_text())
    edit(d)
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


BAD = {
    "wrong type": (lambda d: d["radio"].update(antennas="four"), "radio.antennas"),
    "negative power": (lambda d: (d["radio"].pop("p_j_max_dbm"), d["radio"].update(p_j_max_w=-0.5)), "radio.p_j_max_w"),
    "unknown key": (lambda d: d["timing"].update(speed=3), "timing.speed"),
    "N_s > N": (lambda d: d["sensing"].update(delta_ns=6), "sensing.delta_ns"),
    "unreachable end": (lambda d: d["uav"].update(alice_end_m=[500, 0]), "uav.alice_end_m"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_mission_one_line_exit_2_nothing_written(tmp_path, capsys, case):
    edit, key = BAD[case]
    out = tmp_path / "out"
    rc = main(["plan", str(_mission(tmp_path, edit)), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and key in err and "allowed" in err, err
    assert not out.exists()


def test_unknown_scheme_is_a_user_error(tmp_path, capsys):
    rc = main(["plan", str(MISSIONS / "case1.yaml"), "-o", str(tmp_path / "o"), "--scheme", "nope"])
    assert rc == 2 and "--scheme: got 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_console_script_no_traceback(tmp_path):
    """Through a real process: the message, exit code 2, no traceback."""
    p = _mission(tmp_path, BAD["wrong type"][0])
    r = subprocess.run([sys.executable, "-m", "sim.cli", "plan", str(p), "-o", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "radio.antennas: got 'four'" in r.stderr


@pytest.mark.parametrize("cmd", [[], ["plan"]])
def test_help_everywhere(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        main(cmd + ["--help"])
    assert e.value.code == 0
    assert "usage: a2g-isac" in capsys.readouterr().out
