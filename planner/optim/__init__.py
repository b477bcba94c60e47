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

The ``fast`` scheme's modules (beyond the paper) need no cvxpy: :mod:`.fast_beams` (closed-form
beams and per-slot bounds), :mod:`.fast_search` (lattice programme and SCA on R*),
:mod:`.fast_socp` (its SOCPs, straight to Clarabel).  The names below are imported on first
use, so importing one of those does not pay for cvxpy's import (about 2 s).
"""

import importlib

_LAZY = {"ScBeamforming": ".beamforming", "ScsBeamforming": ".beamforming", "AliceTrajectory": ".trajectory",
         "JackTrajectory": ".trajectory", "run_bcd": ".bcd", "BcdResult": ".bcd", "scs_phase": ".scs",
         "ScsResult": ".scs"}

__all__ = list(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
