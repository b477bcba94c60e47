import os
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


@pytest.fixture(scope="session")
def case1():
    from planner.scenario import load_scenario

    return load_scenario(MISSIONS / "case1.yaml")


@pytest.fixture(scope="session")
def case2():
    from planner.scenario import load_scenario

    return load_scenario(MISSIONS / "case2.yaml")


@pytest.fixture(scope="module")
def small(case1):
    """A small case-1 instance for optimiser tests: N = 6, M = 2, one sensing slot per target."""
    return case1.with_overrides({"timing.t_s": 3, "uav.alice_end_m": [50, 0], "uav.jack_end_m": [50, 0],
                                 "radio.antennas": 2, "sensing.delta_ns": 1})
