"""Same mission file, same plan file, byte for byte: the fast scheme (and the flyable FHF paths
it starts from) do not depend on what the process planned before, nor on the process."""

import hashlib
import subprocess
import sys
from pathlib import Path

from planner.scenario import load_scenario
from planner.schemes import get_scheme

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "case1-flyable.yaml"

_SCRIPT = f"""
import hashlib
from planner.scenario import load_scenario
from planner.schemes import get_scheme
print(hashlib.sha256(get_scheme("fast").plan(load_scenario({str(MISSION)!r})).to_json().encode()).hexdigest())
"""


def _digest(plan) -> str:
    return hashlib.sha256(plan.to_json().encode()).hexdigest()


def test_fast_plan_is_byte_identical_across_history_and_processes():
    sc = load_scenario(MISSION)
    first = _digest(get_scheme("fast").plan(sc))
    get_scheme("fast").plan(load_scenario(ROOT / "missions" / "case2-flyable.yaml"))  # other shapes and data
    get_scheme("fhf").plan(load_scenario(ROOT / "missions" / "case2.yaml"))
    again = _digest(get_scheme("fast").plan(load_scenario(MISSION)))
    assert again == first
    out = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == first


def test_plan_file_has_no_wall_clock():
    plan = get_scheme("fast").plan(load_scenario(ROOT / "missions" / "case1.yaml"))
    text = plan.to_json()
    assert "wall_time" not in text and "stage_time" not in text
    assert plan.timing["wall_time_s"] > 0  # reported to the caller, not written
