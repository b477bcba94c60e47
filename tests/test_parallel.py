"""fork_map: in order, the same as sequential, and a worker's failure raises the real exception here."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_SCRIPT = r"""
import hashlib, os, sys
from planner.parallel import can_fork, fork_map
from planner.errors import InfeasibleSensingError
assert can_fork()
pids = fork_map(lambda i: (i * i, os.getpid()), range(5), workers=2)
assert [v for v, _ in pids] == [0, 1, 4, 9, 16]
assert len({p for _, p in pids}) >= 2  # some ran in a child
def boom(i):
    if i == 2:
        raise InfeasibleSensingError(3, 1, 1e-6, 1e-5, "x")  # no plain pickling: re-run here
    return i
try:
    fork_map(boom, range(4), workers=2)
except InfeasibleSensingError as e:
    assert e.slot == 3
else:
    raise SystemExit("no exception")
from planner.outputs import run_schemes
from planner.scenario import load_scenario
sc = load_scenario(sys.argv[1])
par = run_schemes(sc, ["fast", "fhf", "single_uav"])
seq = [__import__("planner.schemes", fromlist=["get_scheme"]).get_scheme(n).plan(sc) for n in ("fast", "fhf", "single_uav")]
assert [p.to_json() for p in par] == [p.to_json() for p in seq]
print("ok")
"""


def test_fork_map_and_parallel_schemes_equal_sequential():
    out = subprocess.run([sys.executable, "-c", _SCRIPT, str(ROOT / "missions" / "case1.yaml")], capture_output=True,
                         text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-3000:]
