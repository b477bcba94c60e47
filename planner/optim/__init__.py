"""The paper's optimiser (Sections III-IV).

* :mod:`.beamforming`: SC beamforming (P6) and SCS beamforming (P13), SDR + SCA + rank-one
  penalty, each slot its own Clarabel problem (assembled directly, in an exact reduced basis);
  :mod:`.beam_blocks` runs them in watts, extracts the rank-one beams and keeps per-slot
  improvements only.
* :mod:`.trajectory`: Alice's (P8) and Jack's (P10) trust-region SCA with accept/reject
  on the model's ASR; :mod:`.gradients` is their linearisation (35)-(37), (45)-(47).
* :mod:`.bcd`: Algorithm 1; :mod:`.scs`: Algorithm 2 + P13.
* :mod:`.closed_form`: closed-form best responses (beyond the paper) used as a bound
  and as a warm start; :mod:`.sdr`: the real embedding and the normalised units;
  :mod:`.rates`: the model's rates for the accept tests; :mod:`.solve`: the Clarabel calls
  (fixed settings, a fresh solver per solve: plans depend on the mission only), status checks
  and statistics.
"""

from .bcd import BcdResult, run_bcd
from .beamforming import ScBeamforming, ScsBeamforming
from .scs import ScsResult, scs_phase
from .trajectory import AliceTrajectory, JackTrajectory

__all__ = ["ScBeamforming", "ScsBeamforming", "AliceTrajectory", "JackTrajectory", "run_bcd", "BcdResult",
           "scs_phase", "ScsResult"]
