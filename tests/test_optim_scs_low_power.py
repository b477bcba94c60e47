"""Low-power corners of the SCS phase that used to end in a false "solver failed".

* P13's start (the SC beams plus the least sensing power) may miss Gamma; the SCA loop
  must not fall back to it in a slot just because its rate is higher.
* With P_a = 10-15 dBm Alice alone cannot reach Gamma = -20 dBm from 120 m (P_a M / H^2 <
  Gamma): Jack's AN must, and extracting his rank-one beam from the SDR solution can lose
  the part aimed at the target; the extracted beams are then repaired, not rejected.
"""

import pytest

from planner.schemes import get_scheme


@pytest.mark.parametrize("over", [
    {"radio.p_a_max_dbm": 15, "timing.t_s": 8},
    {"radio.p_a_max_dbm": 10, "radio.antennas": 2, "timing.t_s": 8},
])
def test_proposed_meets_gamma_where_alice_alone_cannot(case1, over):
    sc = case1.with_overrides(over)
    assert sc.p_a_max_w * sc.antennas / sc.h_a_m**2 < sc.gamma_w  # Alice alone cannot sense from above
    plan = get_scheme("proposed").plan(sc)
    assert plan.violations() == []
    assert plan.min_sensing_margin_db >= -1e-6  # zeta >= Gamma in every sensing slot (the model's numbers)
    fhf_bf = get_scheme("fhf_bf").plan(sc)
    assert plan.asr_bps_hz > fhf_bf.asr_bps_hz > 0
