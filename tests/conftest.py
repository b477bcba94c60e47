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
